"""Assertions for exercise test cells.

Every check fails with a message that says what is wrong and what to fix, and never prints the
expected values of a hidden test.  :func:`call_own` is how a test makes sure that a graded
function is the student's own work and not a call into the reference package.
"""

import contextlib
import inspect
import pathlib
import sys
import types

import numpy as np

try:
    import torch
except ImportError:  # pragma: no cover - torch is a dependency, but checks need not require it
    torch = None


def _as_numpy(x):
    if torch is not None and isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def assert_type(x, types_, name):
    """Fail unless ``x`` is an instance of ``types_`` (a type or a tuple of types)."""
    if not isinstance(x, types_):
        wanted = types_ if isinstance(types_, tuple) else (types_,)
        wanted = " or ".join(t.__module__.split(".")[0] + "." + t.__qualname__ for t in wanted)
        raise AssertionError(f"{name} should be a {wanted}, but it is a {type(x).__name__}.")


def assert_shape(x, shape, name):
    """Fail unless ``x`` has exactly the shape ``shape``."""
    actual = tuple(getattr(x, "shape", np.shape(x)))
    if actual != tuple(shape):
        raise AssertionError(f"{name} has shape {actual}, but it should have shape {tuple(shape)}.")


def assert_close(actual, expected, name, rtol=1e-5, atol=1e-8):
    """Fail unless ``actual`` matches ``expected`` in shape and, elementwise, within tolerances.

    The message tells how many entries are off and by how much, not what they should be.
    """
    a, e = _as_numpy(actual), _as_numpy(expected)
    if a.shape != e.shape:
        raise AssertionError(f"{name} has shape {a.shape}, but it should have shape {e.shape}.")
    try:
        a = a.astype(np.float64)
    except (TypeError, ValueError):
        raise AssertionError(f"{name} should hold numbers, but it holds {a.dtype} values.") from None
    if np.isnan(a).any() and not np.isnan(e).any():
        raise AssertionError(f"{name} contains NaN values.")
    bad = ~np.isclose(a, e.astype(np.float64), rtol=rtol, atol=atol)
    if bad.any():
        worst = np.max(np.abs(a - e)[bad])
        negated = np.allclose(a, -e.astype(np.float64), rtol=rtol, atol=atol)
        hint = ("It is the negative of what it should be: check the sign." if negated
                else "Check your formula against the definition.")
        raise AssertionError(
            f"{name} is wrong in {bad.sum()} of {bad.size} entries (largest absolute error {worst:.3g}). {hint}"
        )


def gradient_check(f, grad_f, x, eps=1e-6, rtol=1e-4, atol=1e-6, name="gradient"):
    """Compare ``grad_f(x)`` with central finite differences of the scalar function ``f`` at ``x``."""
    x = np.asarray(x, dtype=np.float64)
    numeric = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        step = np.zeros_like(x)
        step[i] = eps
        numeric[i] = (f(x + step) - f(x - step)) / (2 * eps)
    assert_close(grad_f(x), numeric, name, rtol=rtol, atol=atol)


@contextlib.contextmanager
def case(description):
    """Label the checks inside as the hidden test of one case, described in words.

    Any failure inside becomes an ``AssertionError`` whose first line (all the feedback shows)
    starts with ``hidden test, <description>:``, followed by the check's own message, or by the
    name and message of the error the student's code raised.  The test's source and expected
    values are never part of it::

        with checks.case("an unfinished last episode"):
            checks.assert_close(reward_to_go(r, 0.9, ends), expected, "reward_to_go")
    """
    try:
        yield
    except AssertionError as err:
        raise AssertionError(f"hidden test, {description}: {_one_line(err)}") from None
    except Exception as err:  # noqa: BLE001 - the student's code may raise anything
        raise AssertionError(
            f"hidden test, {description}: your code raised {type(err).__name__}: {_one_line(err)}"
        ) from None


def _one_line(err):
    text = " ".join(str(err).split())
    return text or "a check failed"


# --- is it the student's own code? -------------------------------------------------------------

def _code_objects(obj, seen=None):
    """All code objects that running ``obj`` (function, method, class or module) could enter."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return set()
    seen.add(id(obj))
    obj = inspect.unwrap(obj) if callable(obj) else obj
    if isinstance(obj, (types.FunctionType, types.MethodType)):
        return {getattr(obj, "__func__", obj).__code__}
    if isinstance(obj, (staticmethod, classmethod, property)):
        parts = [obj.__func__] if not isinstance(obj, property) else [obj.fget, obj.fset]
        return set().union(*(_code_objects(p, seen) for p in parts if p is not None))
    if isinstance(obj, type):
        return set().union(set(), *(_code_objects(v, seen) for v in vars(obj).values()))
    if isinstance(obj, types.ModuleType):
        found = set()
        for value in vars(obj).values():
            if getattr(value, "__module__", None) == obj.__name__:
                found |= _code_objects(value, seen)
        return found
    return set()


@contextlib.contextmanager
def _watch_calls(code_objects, hits):
    """Record into ``hits`` every call that enters one of ``code_objects``."""
    previous = sys.getprofile()

    def profiler(frame, event, arg):
        if event == "call" and frame.f_code in code_objects:
            hits.append(frame.f_code)

    sys.setprofile(profiler)
    try:
        yield
    finally:
        sys.setprofile(previous)


def call_own(student_fn, *args, forbidden=(), **kwargs):
    """Call ``student_fn(*args, **kwargs)`` and return its result, failing if it used the reference.

    ``forbidden`` lists reference functions, classes or modules of ``pgcourse`` that the exercise
    asks the student to write themselves.  If any of them runs during the call, however it was
    reached (an import alias, a wrapper, a copy of the function object), the test fails and says
    so: delegating to the reference earns nothing for that part.
    """
    if not callable(student_fn):
        raise AssertionError(f"{student_fn!r} is not a function: define it in the answer cell above.")
    watched = set().union(set(), *(_code_objects(f) for f in forbidden))
    hits = []
    with _watch_calls(watched, hits):
        result = student_fn(*args, **kwargs)
    if hits:
        used = sorted({f"{pathlib.Path(c.co_filename).stem}.{c.co_qualname}" for c in hits})
        name = getattr(student_fn, "__name__", "your function")
        raise AssertionError(
            f"{name} calls the reference implementation (pgcourse: {', '.join(used)}). "
            "This exercise asks you to write it yourself; this part earns no points."
        )
    return result
