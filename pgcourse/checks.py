"""Assertions for exercise test cells.

Every check fails with a message that says what is wrong and what to fix, and never prints the
expected values of a hidden test.  :func:`call_own` is how a test makes sure that a graded
function is the student's own work and not a call into the reference package.

**Each mistake costs its own points once.**  A test of a function that uses another graded
function (a training loop that calls the student's loss, an update that calls the student's
estimator) would otherwise lose its points for a mistake that an earlier test already charged.
So a test cell that passes ends with ``checks.passed("name")``, and a test that uses the function
``name`` runs inside :func:`stand_ins`, which puts the reference in its place for the duration of
that test when ``name`` did not pass its own test (and says so in the test's output).
"""

import contextlib
import functools
import inspect
import os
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
def case(description, hints=None, hidden=True):
    """Label the checks inside as the test of one case, described in words.

    Any failure inside becomes an ``AssertionError`` whose first line (all the feedback shows)
    starts with ``hidden test, <description>:`` (``<description>:`` for a visible test,
    ``hidden=False``), followed by the check's own message, or by the name and message of the
    error the student's code raised.  The test's source and expected values are never part of it::

        with checks.case("an unfinished last episode"):
            checks.assert_close(reward_to_go(r, 0.9, ends), expected, "reward_to_go")

    ``hints`` maps a piece of an error message to advice appended to it, for errors whose own
    words do not point at the mistake (PyTorch's "does not require grad" from a second derivative
    taken without ``create_graph=True``).
    """
    prefix = f"hidden test, {description}" if hidden else description
    try:
        yield
    except AssertionError as err:
        raise AssertionError(f"{prefix}: {_with_hint(_one_line(err), hints)}") from None
    except Exception as err:  # noqa: BLE001 - the student's code may raise anything
        message = _with_hint(f"{type(err).__name__}: {_one_line(err)}", hints)
        raise AssertionError(f"{prefix}: your code raised {message}") from None


def _with_hint(message, hints):
    for fragment, hint in (hints or {}).items():
        if fragment in message:
            return f"{message} ({hint})"
    return message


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


_PACKAGE = os.path.dirname(os.path.realpath(__file__)) + os.sep
_LIBRARY = tuple({os.path.realpath(p) + os.sep for p in (sys.prefix, sys.base_prefix)} | {_PACKAGE})


def _callers_code(frame):
    """The code of the nearest caller of ``frame`` that is not library code (torch's decorators,
    pgcourse itself): the student's function that called the reference.  None when that is
    :func:`call_own` itself, i.e. the function under test is the reference."""
    caller = frame.f_back
    while caller is not None:
        filename = os.path.realpath(caller.f_code.co_filename)
        if filename == os.path.realpath(__file__):
            return None
        if not filename.startswith(_LIBRARY):
            return caller.f_code
        caller = caller.f_back
    return None


# how many stand-ins (see ``stand_ins``) are running: the reference they call is not the student's doing
_standing_in = 0


@contextlib.contextmanager
def _watch_calls(code_objects, hits):
    """Record into ``hits`` (callee, caller) for every call that enters one of ``code_objects``."""
    previous = sys.getprofile()

    def profiler(frame, event, arg):
        if event == "call" and frame.f_code in code_objects and not _standing_in:
            hits.append((frame.f_code, _callers_code(frame)))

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
    so: delegating to the reference earns nothing for that part.  The message names the
    student's function that made the call (not the given code that called it), e.g.
    "polyak_update calls the reference" when a given training loop calls a delegating
    ``polyak_update``.
    """
    if not callable(student_fn):
        raise AssertionError(f"{student_fn!r} is not a function: define it in the answer cell above.")
    watched = set().union(set(), *(_code_objects(f) for f in forbidden))
    hits = []
    with _watch_calls(watched, hits):
        result = student_fn(*args, **kwargs)
    if hits:
        used = sorted({f"{pathlib.Path(c.co_filename).stem}.{c.co_qualname}" for c, _ in hits})
        callers = sorted({caller.co_name for _, caller in hits
                          if caller is not None and not caller.co_name.startswith("<")})
        name = " and ".join(callers) or getattr(student_fn, "__name__", "your function")
        raise AssertionError(
            f"{name} calls the reference implementation (pgcourse: {', '.join(used)}). "
            "This exercise asks you to write it yourself; this part earns no points."
        )
    return result


# --- each mistake costs its own points once ------------------------------------------------------

_passed = set()


def passed(name):
    """Record that the graded function ``name`` passed its own test (the last line of that test cell).

    A test cell stops at its first failed check, so the line is reached only when every check of
    the cell, visible and hidden, passed.
    """
    _passed.add(name)


def _stand_in(reference):
    """``reference`` wrapped so that :func:`call_own` does not count its calls as the student's."""

    @functools.wraps(reference)
    def stand_in(*args, **kwargs):
        global _standing_in
        _standing_in += 1
        try:
            return reference(*args, **kwargs)
        finally:
            _standing_in -= 1

    del stand_in.__wrapped__  # call_own must not see through it to the reference
    return stand_in


@contextlib.contextmanager
def stand_ins(namespace, references, keep_one=True):
    """Within the block, each function of ``references`` that did not pass its own test is the reference.

    ``namespace`` is the notebook's ``globals()``; ``references`` maps the names of graded
    functions the test uses to the reference implementations.  A name not recorded by
    :func:`passed` (its test failed, timed out or was not run) is bound to its reference for the
    duration of the block, so that the test scores the rest of the student's code and the mistake
    costs its points once; the test prints which functions were replaced.  With ``keep_one`` (for a
    test whose only student code is the functions in ``references``), a test whose every function
    would be replaced fails instead: nothing of the student's is left to test, and a blank notebook
    must not earn the points.  Everything is put back afterwards.
    """
    replaced = [name for name in references if name not in _passed]
    if keep_one and references and len(replaced) == len(references):
        raise AssertionError(
            f"{', '.join(replaced)} did not pass {'its' if len(replaced) == 1 else 'their'} own test, so none "
            "of your functions is left for this test to run; it scores 0. Fix the tests above first.")
    missing = object()  # a name the student never defined is removed again afterwards
    saved = {name: namespace.get(name, missing) for name in replaced}
    if replaced:
        print(f"{', '.join(replaced)} did not pass {'its' if len(replaced) == 1 else 'their'} own test: this test "
              "uses the reference in its place (a mistake costs its points once).")
    try:
        for name in replaced:
            namespace[name] = _stand_in(references[name])
        yield replaced
    finally:
        for name, value in saved.items():
            if value is missing:
                namespace.pop(name, None)
            else:
                namespace[name] = value
