"""The pgcourse command: train, release, check, grade, export.

    pgcourse train ALGO --env ENV --steps N --seed S --eval-every STEPS --stop-return R --out DIR
    pgcourse release [NAME ...]
    pgcourse check NOTEBOOK
    pgcourse grade SUBMISSIONS --assignment NAME --out DIR [--jobs N] [--redo] ...
    pgcourse export --assignment NAME --out DIR [--format canvas|moodle|csv --roster ROSTER.csv] ...

Each subcommand is a thin layer over a function of the package (pgcourse.algos,
pgcourse.grading); run "pgcourse COMMAND --help" for its options. A mistake in the command
line (an unknown algorithm, environment or assignment, a missing folder) ends with one line
saying what is wrong and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path


class UsageError(Exception):
    """A mistake in the command line; the message says what to do instead."""


def _positive(convert, kind, text):
    """``convert(text)``, which must be a number above 0; a mistake is argparse's one-line error."""
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {value:g}")
    return value


def positive_int(text: str) -> int:
    return _positive(int, "a whole number", text)


def positive_float(text: str) -> float:
    return _positive(float, "a number", text)


def known_algorithms() -> tuple[str, ...]:
    from .algos import ALGORITHMS

    return ALGORITHMS


def check_env_id(env_id: str) -> None:
    """Raise UsageError with gymnasium's own suggestion if ``env_id`` is not registered."""
    import gymnasium

    import pgcourse.envs  # noqa: F401  (registers the course's environments)

    try:
        gymnasium.spec(env_id)
    except gymnasium.error.Error as e:
        raise UsageError(f"unknown environment {env_id!r}: {str(e).splitlines()[0]}") from None


def cmd_train(args) -> int:
    from . import algos
    from .plotting import learning_curves

    if args.algo not in known_algorithms():
        raise UsageError(f"unknown algorithm {args.algo!r}; known algorithms: {', '.join(known_algorithms())}")
    module = algos.get(args.algo)
    env = args.env or getattr(module, "DEFAULT_ENV", None)
    if env is None:
        raise UsageError("give the environment with --env, e.g. --env CartPole-v1")
    check_env_id(env)
    # An algorithm with per-environment defaults (ppo on Pendulum-v1) picks them here.
    config = module.default_config(env) if hasattr(module, "default_config") else module.Config()
    changes = {"total_steps": args.steps} if args.steps is not None else {}
    if args.eval_every is not None:
        changes["eval_every_steps"] = args.eval_every
    if args.stop_return is not None:
        changes["stop_return"] = args.stop_return
    changes["progress"] = None if args.progress else False
    config = dataclasses.replace(config, **changes)
    _, history = module.train(env, config=config, seed=args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    history.to_csv(out / "history.csv", index=False)
    import matplotlib

    matplotlib.use("Agg")
    curves = {f"{args.algo} (seed {args.seed}), training episodes": [history]}
    ax = learning_curves(curves, x="step", y="mean_return")
    evaluated = "eval_return" in history
    if evaluated:  # the deterministic policy on fresh episodes, every --eval-every steps
        evals = history.dropna(subset=["eval_return"])
        ax.plot(evals["step"], evals["eval_return"], "o-", ms=3, label="evaluation")
        ax.legend()
    ax.set_title(f"{args.algo} on {env}")
    ax.figure.savefig(out / "learning_curve.png", dpi=120, bbox_inches="tight")
    finished = history["mean_return"].dropna()
    last = f"{finished.iloc[-1]:.1f}" if len(finished) else "n/a"
    last_eval = ""
    if evaluated:
        last_eval = f", last evaluation {history['eval_return'].dropna().iloc[-1]:.1f}"
    print(f"{len(history)} iterations, {int(history['step'].iloc[-1])} steps, last mean return {last}"
          f"{last_eval}; wrote {out / 'history.csv'} and {out / 'learning_curve.png'}")
    return 0


def solutions_folder(path: str) -> Path:
    """The instructor notebooks' folder, or UsageError saying how to point at it."""
    folder = Path(path)
    if not folder.is_dir():
        raise UsageError(f"no solutions folder at {folder.resolve()}: run this in the course repository, "
                         "or pass --solutions PATH (the folder of the instructor notebooks)")
    return folder


def known_assignment(solutions: Path, name: str) -> None:
    from .grading.course import assignment_names

    names = assignment_names(solutions)
    if name not in names:
        raise UsageError(f"unknown assignment {name!r}; the assignments in {solutions} are: {', '.join(names) or 'none'}")


def cmd_release(args) -> int:
    from .grading import release

    solutions = solutions_folder(args.solutions)
    for name in args.names:
        known_assignment(solutions, name)
    names = release(args.names or None, solutions=solutions, exercises=args.exercises)
    print(f"released {len(names)} assignment(s) into {args.exercises}/: {', '.join(names)}")
    return 0


def cmd_check(args) -> int:
    from .grading.check import NotebookError, check, format_results

    try:
        results = check(args.notebook, timeout=args.timeout)
    except NotebookError as e:
        raise UsageError(str(e)) from None
    print(format_results(results))
    return 0 if all(r.status == "PASS" for r in results) else 1


def cmd_grade(args) -> int:
    from .grading.classbook import Layout, SourceChanged
    from .grading.grade import Limits, grade
    from .grading.timing import REUSE_HOURS

    solutions = solutions_folder(args.solutions)
    known_assignment(solutions, args.assignment)
    if not Path(args.submissions).exists():
        raise UsageError(f"{args.submissions}: no such folder or zip file")
    limits = Limits(cell_timeout=args.cell_timeout, submission_timeout=args.submission_timeout,
                    memory_mb=args.memory_mb, max_output_chars=args.max_output_chars,
                    timeout_factor=args.timeout_factor)
    kwargs = {"zip_pattern": args.zip_pattern} if args.zip_pattern else {}
    try:
        grade(args.submissions, args.assignment, args.out, solutions=solutions, jobs=args.jobs,
              redo=args.redo, limits=limits, scheduler=args.scheduler,
              reuse_reference_hours=0 if args.remeasure else REUSE_HOURS, **kwargs)
    except SourceChanged as e:
        raise UsageError(str(e)) from None
    layout = Layout(Path(args.out))
    print(f"wrote {layout.grades}, {layout.report}, {layout.for_students}/ (to send) and {layout.instructor}/ (not to share)")
    return 0


def cmd_export(args) -> int:
    from .grading import export

    from .grading.lms import export_class

    try:
        rows = export(args.out, args.assignment)
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {len(rows)} rows to {Path(args.out) / 'grades.csv'} and the pages in {Path(args.out) / 'for-students'}/")
    done = export_class(args.out, args.assignment, rows, fmt=args.format, roster=args.roster, column=args.column,
                        missing=args.missing, output=args.output, submissions=args.submissions, due=args.due,
                        late_penalty=args.late_penalty)
    if args.due:
        late = [r["student"] for r in rows if float(r["penalty"]) > 0]
        print(f"late penalties ({args.late_penalty}, due {args.due}): {len(late)} students"
              + (": " + ", ".join(late) if late else ""))
    if done is not None:
        print(f"wrote {done.students} roster students to {done.path} ({args.format})")
        if done.missing:
            print(f"  no submission ({'0' if args.missing == 'zero' else 'empty cell'}): {', '.join(done.missing)}")
        if done.failed:
            print(f"  failed, 0 until you look (see report.html): {', '.join(done.failed)}")
        if done.not_in_roster:
            print(f"  WARNING graded but in no roster row, so not in {done.path.name}: {', '.join(done.not_in_roster)}")
    return 0


def train_defaults() -> str:
    """'reinforce: CartPole-v1, 100000 steps; ...' (imports the algorithms, hence torch)."""
    from . import algos

    parts = []
    for name in known_algorithms():
        module = algos.get(name)
        env = getattr(module, "DEFAULT_ENV", None)
        parts.append(f"{name}: {module.Config().total_steps} steps" + (f" on {env}" if env else ""))
    return "; ".join(parts)


class HelpFormatter(argparse.HelpFormatter):
    """Shows "(default: X)" after the options that have a default worth showing."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default not in (None, True, False, argparse.SUPPRESS) and "default" not in text:
            text += " (default: %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    """argparse, but a mistake is one line (no usage block): "pgcourse grade: error: ..."."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parser(full_help: bool = False) -> argparse.ArgumentParser:
    """The argument parser; ``full_help`` adds the algorithms' default step counts (imports torch)."""
    formatter = HelpFormatter
    p = Parser(prog="pgcourse", description="The pgcourse command: train, release, check, grade, export.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)

    algorithms = ", ".join(known_algorithms())
    t = sub.add_parser("train", help="train a reference algorithm and plot its learning curve",
                       description=f"Train a reference algorithm and plot its learning curve. Algorithms: {algorithms}.",
                       epilog=("Defaults of the algorithms: " + train_defaults() + ".") if full_help else None,
                       formatter_class=formatter)
    t.add_argument("algo", metavar="ALGO", help=f"one of: {algorithms}")
    t.add_argument("--env", help="gymnasium environment id, e.g. CartPole-v1 (default: the algorithm's own, if it has one)")
    t.add_argument("--steps", type=positive_int, help="environment steps (default: the algorithm's Config.total_steps)")
    t.add_argument("--seed", type=int, default=0, help="random seed")
    t.add_argument("--eval-every", type=positive_int, metavar="STEPS",
                   help="evaluate on fresh episodes every STEPS environment steps (Config.eval_every_steps)")
    t.add_argument("--stop-return", type=float, metavar="R",
                   help="stop once an evaluation reaches mean return R (Config.stop_return)")
    t.add_argument("--out", default="runs/latest", help="folder for history.csv and learning_curve.png")
    t.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    t.set_defaults(func=cmd_train)

    r = sub.add_parser("release", help="regenerate exercises/ from solutions/ with nbgrader", formatter_class=formatter)
    r.add_argument("names", nargs="*", help="assignments to release (default: all)")
    r.add_argument("--solutions", default="solutions", help="folder of the instructor notebooks")
    r.add_argument("--exercises", default="exercises", help="folder the student notebooks are written to")
    r.set_defaults(func=cmd_release)

    c = sub.add_parser("check", help="run a notebook and report the points its visible tests give",
                       formatter_class=formatter)
    c.add_argument("notebook", help="the .ipynb file to check")
    c.add_argument("--timeout", type=positive_int, default=120, help="seconds per cell")
    c.set_defaults(func=cmd_check)

    g = sub.add_parser("grade", help="autograde SUBMISSIONS/<student>/<assignment>/*.ipynb or an LMS zip",
                       formatter_class=formatter)
    g.add_argument("submissions", help="a folder of student folders, or a zip file")
    g.add_argument("--assignment", required=True, help="the assignment to grade, e.g. 03-reinforce")
    g.add_argument("--out", required=True, help="folder for grades.csv, report.html, for-students/ (the feedback to send) "
                                                "and instructor/ (the class gradebook, never to share)")
    g.add_argument("--solutions", default="solutions", help="folder of the instructor notebooks")
    g.add_argument("--jobs", type=positive_int, help="submissions graded at once (default: the number of cores)")
    g.add_argument("--redo", action="store_true", help="grade every submission again, not only new or changed ones")
    g.add_argument("--cell-timeout", type=positive_float, default=30,
                   help="the least time a cell gets, in seconds; a cell gets more if the instructor notebook needs it "
                        "(see --timeout-factor)")
    g.add_argument("--timeout-factor", type=positive_float, default=4,
                   help="a cell's limit is this many times the instructor notebook's time for it, measured at the "
                        "start of a run (or the measurement of the last 24 h on this machine, see --remeasure)")
    g.add_argument("--remeasure", action="store_true",
                   help="time the instructor notebook again even if a measurement of the last 24 h on this machine, "
                        "for the same solutions, --jobs and limits, exists")
    g.add_argument("--submission-timeout", type=positive_float, default=600,
                   help="the least time a whole submission gets, in seconds")
    g.add_argument("--memory-mb", type=positive_int, default=4096, help="memory limit of a student's kernel, in MB")
    g.add_argument("--max-output-chars", type=positive_int, default=20_000,
                   help="characters of output kept per cell in the graded notebook and the feedback")
    g.add_argument("--zip-pattern", help="regular expression with groups student_id and file_id "
                   "for the file names in an LMS zip (default: STUDENT_NOTEBOOK.ipynb)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="grade on a Dask cluster: its scheduler's address (tcp://host:8786) or scheduler file; "
                        "--jobs is then the workers' business (default: grade on this machine)")
    g.set_defaults(func=cmd_grade)

    e = sub.add_parser("export", help="rewrite grades.csv and feedback after manual grading", formatter_class=formatter)
    e.add_argument("--assignment", required=True, help="the graded assignment")
    e.add_argument("--out", required=True, help="the output folder of pgcourse grade")
    e.add_argument("--format", choices=("canvas", "moodle", "csv"),
                   help="also write the file this LMS's gradebook import reads (needs --roster)")
    e.add_argument("--roster", help="CSV: column student (submission folder) and the LMS ids "
                   "(name, lms_id, sis_user_id, sis_login_id, section, id_number, email)")
    e.add_argument("--column", help="the assignment's column title in the LMS file (default: the assignment; "
                   "Canvas: 'NAME (ID)' as in a Canvas export updates that assignment)")
    e.add_argument("--missing", choices=("zero", "empty"), default="zero",
                   help="what a roster student with no submission gets: 0, or an empty cell")
    e.add_argument("--output", help="the LMS file (default: OUT/ASSIGNMENT-FORMAT.csv)")
    e.add_argument("--submissions", help="the submissions folder, for its timestamp.txt files (late penalties)")
    e.add_argument("--due", help="due date, e.g. '2026-12-15 23:59:00 UTC' (late penalties)")
    e.add_argument("--late-penalty", default="none",
                   help="none, zero, or P%%/day or P%%/hour of the maximum per started day or hour late")
    e.set_defaults(func=cmd_export)
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    full_help = argv[:1] == ["train"] and ("-h" in argv or "--help" in argv)
    args = parser(full_help).parse_args(argv)
    if args.command in ("release", "check", "grade", "export"):  # they read notebooks
        from .grading.course import skip_iri_grammar

        skip_iri_grammar()
    try:
        return args.func(args)
    except UsageError as e:
        print(f"pgcourse {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, NotADirectoryError, PermissionError, ValueError) as e:
        if os.environ.get("PGCOURSE_DEBUG"):
            raise
        print(f"pgcourse {args.command}: error: {str(e).splitlines()[0] if str(e) else type(e).__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pgcourse {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
