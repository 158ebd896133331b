"""The ``pgcourse`` command: train, release, check, grade, export.

::

    pgcourse train ALGO --env ENV --steps N --seed S --eval-every STEPS --stop-return R --out DIR
    pgcourse release [NAME ...]
    pgcourse check NOTEBOOK
    pgcourse grade SUBMISSIONS --assignment NAME --out DIR [--jobs N] [--redo] ...
    pgcourse export --assignment NAME --out DIR

Each subcommand is a thin layer over a function of the package (``pgcourse.algos``,
``pgcourse.grading``); run ``pgcourse COMMAND --help`` for its options.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path


def cmd_train(args) -> int:
    from . import algos
    from .plotting import learning_curves

    module = algos.get(args.algo)
    env = args.env or getattr(module, "DEFAULT_ENV", None)
    if env is None:
        print("error: give the environment with --env", file=sys.stderr)
        return 2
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


def cmd_release(args) -> int:
    from .grading import release

    names = release(args.names or None, solutions=args.solutions, exercises=args.exercises)
    print(f"released {len(names)} assignment(s) into {args.exercises}/: {', '.join(names)}")
    return 0


def cmd_check(args) -> int:
    from .grading.check import NotebookError, check, format_results

    try:
        results = check(args.notebook, timeout=args.timeout)
    except NotebookError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_results(results))
    return 0 if all(r.status == "PASS" for r in results) else 1


def cmd_grade(args) -> int:
    from .grading.classbook import SourceChanged
    from .grading.grade import Limits, grade

    limits = Limits(cell_timeout=args.cell_timeout, submission_timeout=args.submission_timeout,
                    memory_mb=args.memory_mb, max_output_chars=args.max_output_chars)
    kwargs = {"zip_pattern": args.zip_pattern} if args.zip_pattern else {}
    try:
        grade(args.submissions, args.assignment, args.out, solutions=args.solutions, jobs=args.jobs,
              redo=args.redo, limits=limits, **kwargs)
    except (FileNotFoundError, SourceChanged) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {Path(args.out) / 'grades.csv'} and {Path(args.out) / 'feedback'}/")
    return 0


def cmd_export(args) -> int:
    from .grading import export

    try:
        rows = export(args.out, args.assignment)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(rows)} rows to {Path(args.out) / 'grades.csv'} and the feedback pages")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pgcourse", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train a reference algorithm and plot its learning curve")
    t.add_argument("algo")
    t.add_argument("--env")
    t.add_argument("--steps", type=int, help="environment steps (Config.total_steps)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--eval-every", type=int, metavar="STEPS",
                   help="evaluate on fresh episodes every STEPS environment steps (Config.eval_every_steps)")
    t.add_argument("--stop-return", type=float, metavar="R",
                   help="stop once an evaluation reaches R (Config.stop_return)")
    t.add_argument("--out", default="runs/latest")
    t.add_argument("--no-progress", dest="progress", action="store_false")
    t.set_defaults(func=cmd_train)

    r = sub.add_parser("release", help="regenerate exercises/ from solutions/ with nbgrader")
    r.add_argument("names", nargs="*", help="assignments to release (default: all)")
    r.add_argument("--solutions", default="solutions")
    r.add_argument("--exercises", default="exercises")
    r.set_defaults(func=cmd_release)

    c = sub.add_parser("check", help="run a notebook and report which visible tests pass")
    c.add_argument("notebook")
    c.add_argument("--timeout", type=int, default=60, help="seconds per cell (default 60)")
    c.set_defaults(func=cmd_check)

    g = sub.add_parser("grade", help="autograde SUBMISSIONS/<student>/<assignment>/*.ipynb or an LMS zip")
    g.add_argument("submissions", help="a folder of student folders, or a zip file")
    g.add_argument("--assignment", required=True)
    g.add_argument("--out", required=True, help="folder for grades.csv, feedback/ and the class gradebook")
    g.add_argument("--solutions", default="solutions")
    g.add_argument("--jobs", type=int, help="submissions graded at once (default: number of cores)")
    g.add_argument("--redo", action="store_true", help="grade every submission again, not only new ones")
    g.add_argument("--cell-timeout", type=int, default=30, help="seconds per cell (default 30)")
    g.add_argument("--submission-timeout", type=int, default=600,
                   help="seconds for a whole submission (default 600)")
    g.add_argument("--memory-mb", type=int, default=4096, help="memory limit of a kernel (default 4096)")
    g.add_argument("--max-output-chars", type=int, default=20_000, help="output kept per cell")
    g.add_argument("--zip-pattern", help="regular expression with groups student_id and file_id "
                   "for the file names in an LMS zip (default: STUDENT_NOTEBOOK.ipynb)")
    g.set_defaults(func=cmd_grade)

    e = sub.add_parser("export", help="rewrite grades.csv and feedback after manual grading")
    e.add_argument("--assignment", required=True)
    e.add_argument("--out", required=True)
    e.set_defaults(func=cmd_export)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
