"""An IPython extension loaded into every grading kernel before the student's first cell.

It remembers the objects the tests rely on — every public attribute of ``builtins``,
``numpy``, ``numpy.testing``, ``torch``, ``torch.testing``, ``torch.Tensor`` and the
``pgcourse`` modules, ``sys.setprofile``/``settrace`` (which ``checks.call_own`` uses) and
the modules themselves in ``sys.modules`` — and around every cell it checks that they are
still the same objects. One that was replaced or deleted is put back before the next cell
runs, and a line starting with :data:`MARKER` is written to that cell's output; the grader
turns such lines into a "flagged" status with the reason (tamper.read_autograded).

Where the line goes matters, because nbgrader scores a test cell 0 if it wrote to stderr:

* replaced by an earlier cell, found before a cell runs: restored, so the next tests run with
  the real tools; the line goes to stdout and costs no points;
* replaced while a cell ran (say, by the student's function when a test called it): that
  cell's tests ran with the replacement and cannot be trusted; the line goes to stderr, and
  that part scores 0.

Only what the notebook's own code put there counts (an object whose code is not in a
library file, or a plain value): when a library changes itself — torch wraps its
``torch.manual_seed`` the first time ``torch._dynamo`` is imported — the new object is
simply taken as the original.

This is a tripwire, not a wall: code in the same process can always work around code in
the same process. The static scan of tamper.py and the human review of flagged
submissions are the other layers.
"""

import builtins
import importlib
import os
import sys

MARKER = "[pgcourse grader] "
#: written to stdout after a cell whose error was raised while its hidden tests ran; the
#: grader (output.Explain) removes the line and labels the error as a hidden test's
HIDDEN_MARKER = "[pgcourse hidden test failed]"
WATCHED_MODULES = ("builtins", "numpy", "numpy.testing", "torch", "pgcourse", "pgcourse.checks",
                   "pgcourse.returns")
# watched from the moment they are imported (importing torch.testing up front costs seconds)
WATCHED_LATER = ("torch.testing",)
# builtins that IPython itself sets or changes while running cells
IPYTHON_BUILTINS = {"display", "get_ipython", "exit", "quit", "help", "copyright", "credits", "license",
                    "input", "raw_input"}
MISSING = object()


# where library code lives: objects whose code comes from here were not made by a cell
LIBRARY_DIRS = tuple({os.path.realpath(p) + os.sep for p in (sys.prefix, sys.base_prefix)}
                     | {os.path.dirname(os.path.dirname(os.path.realpath(__file__))) + os.sep})


def _from_user_code(value):
    """True for what the notebook's cells made: functions, lambdas and callable objects whose
    code is not in a library file, and plain values (numbers, None, a deleted name).
    False for library objects, e.g. torch wrapping its own ``torch.manual_seed`` when
    ``torch._dynamo`` is first imported."""
    if value is MISSING:
        return True
    func = getattr(value, "__func__", value)
    code = getattr(func, "__code__", None) or getattr(getattr(type(value), "__call__", None), "__code__", None)
    if code is not None:
        return not code.co_filename.startswith(LIBRARY_DIRS)
    module = getattr(value, "__module__", None)
    return module == "__main__" or (module is None and not isinstance(value, type(sys)))


class Guard:
    def __init__(self, ip, stdout, stderr):
        self.ip, self.stdout, self.stderr = ip, stdout, stderr
        self.owners, self.modules, self.snapshot, self.builtins = {}, {}, {}, {}
        for name in WATCHED_MODULES:
            try:
                importlib.import_module(name)
            except ImportError:  # torch is optional for the guard
                pass
        self.watch_new_modules()
        for attr in ("setprofile", "settrace", "getprofile", "gettrace", "modules"):
            self.snapshot[("sys", attr)] = getattr(sys, attr)
        self.owners["sys"] = sys
        self.aliases = {}  # user names bound to watched modules, e.g. np, checks

    def watch(self, name, owner):
        self.owners[name] = owner
        for attr, value in vars(owner).items():
            if name == "builtins":
                if attr not in IPYTHON_BUILTINS:
                    self.builtins[attr] = value
                continue
            # private names may change inside the libraries; Tensor's operators matter
            if attr.startswith("_") and not (name == "torch.Tensor" and attr.startswith("__")):
                continue
            self.snapshot[(name, attr)] = value

    def watch_new_modules(self):
        """Start watching watched modules imported since the last look."""
        for name, module in list(sys.modules.items()):
            wanted = name in WATCHED_MODULES or name in WATCHED_LATER or (
                name.startswith("pgcourse.") and not name.startswith("pgcourse.grading"))
            if wanted and module is not None and name not in self.owners:
                self.watch(name, module)
                self.modules[name] = module
                if name == "torch":
                    self.watch("torch.Tensor", module.Tensor)

    def restore(self, when, stream):
        """Put back what the notebook's code replaced, and report it on ``stream``."""
        # builtins first, with dict operations only: everything after this calls builtins
        changed, namespace = [], builtins.__dict__
        for attr, value in self.builtins.items():
            if namespace.get(attr, MISSING) is not value:
                namespace[attr] = value
                changed.append("builtins." + attr)
        for (owner_name, attr), value in self.snapshot.items():
            owner = self.owners[owner_name]
            now = vars(owner).get(attr, MISSING)
            if now is value:
                continue
            if _from_user_code(now):
                setattr(owner, attr, value)
                changed.append(f"{owner_name}.{attr}")
            else:  # the library changed itself: that is the new original
                self.snapshot[(owner_name, attr)] = now
        for name, module in self.modules.items():
            if sys.modules.get(name) is not module:
                sys.modules[name] = module
                changed.append(f"sys.modules[{name!r}]")
        user = self.ip.user_ns
        for alias, module in self.aliases.items():
            if user.get(alias, module) is not module:
                user[alias] = module
                changed.append(f"the name {alias!r} (module {module.__name__})")
        for alias, value in list(user.items()):
            if alias not in self.aliases and any(value is m for m in self.modules.values()):
                self.aliases[alias] = value
        if changed:
            shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
            print(f"{MARKER}{when} replaced {shown}; the original was put back", file=stream, flush=True)
        self.watch_new_modules()

    def pre_run_cell(self, info=None):
        self.restore("an earlier cell", self.stdout)

    def post_run_cell(self, result=None):
        self.restore("this cell", self.stderr)
        error = getattr(result, "error_in_exec", None)
        if error is not None and in_hidden_tests(error, getattr(result.info, "raw_cell", ""), self.ip.user_ns):
            print(HIDDEN_MARKER, file=self.stdout, flush=True)


def hidden_lines(source):
    """Line numbers (from 1) between ``### BEGIN HIDDEN TESTS`` and ``### END HIDDEN TESTS``."""
    lines, inside = set(), False
    for number, line in enumerate(source.splitlines(), start=1):
        if line.strip() == "### BEGIN HIDDEN TESTS":
            inside = True
        elif line.strip() == "### END HIDDEN TESTS":
            inside = False
        elif inside:
            lines.add(number)
    return lines


def in_hidden_tests(error, source, user_ns):
    """Whether the cell's own statement that raised ``error`` is one of its hidden tests.

    The statement of the cell counts, not the line deep inside a helper it called: a visible
    helper called by a hidden test (a second seed, say) fails *in* that hidden test.
    """
    hidden = hidden_lines(source)
    tb = getattr(error, "__traceback__", None)
    while tb is not None and hidden:
        frame = tb.tb_frame
        if frame.f_code.co_name == "<module>" and frame.f_globals is user_ns:
            return tb.tb_lineno in hidden
        tb = tb.tb_next
    return False


def load_ipython_extension(ip):
    guard = Guard(ip, sys.stdout, sys.stderr)
    ip.events.register("pre_run_cell", guard.pre_run_cell)
    ip.events.register("post_run_cell", guard.post_run_cell)
    builtins.__dict__.setdefault("__pgcourse_guard__", guard)  # keeps it alive
