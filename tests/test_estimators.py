"""One place per estimator: every algorithm the book numbers is implemented by exactly one function,
whose docstring says where the book derives it ("Book: Chapter N, Algorithm K" or
"Book: Chapter N, section LABEL"), and those references point at what the chapters contain."""

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pgcourse

BOOK = Path(__file__).resolve().parents[1] / "book"


def chapter_file(n):
    (path,) = BOOK.glob(f"{n:02d}-*.md")
    return path


def numbered_algorithms():
    """{(chapter, k)} for every "**Algorithm k**" the chapters define."""
    found = set()
    for path in BOOK.glob("[0-9][0-9]-*.md"):
        for k in re.findall(r"\*\*Algorithm (\d+)\*\*", path.read_text()):
            found.add((int(path.name[:2]), int(k)))
    return found


def package_functions():
    """Every function and method defined in the package (the grading tools aside)."""
    for info in pkgutil.walk_packages(pgcourse.__path__, "pgcourse."):
        if info.name.startswith(("pgcourse.grading", "pgcourse.cli")):
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if inspect.isfunction(obj) and obj.__module__ == module.__name__:
                yield f"{module.__name__}.{name}", obj
            elif inspect.isclass(obj) and obj.__module__ == module.__name__:
                for meth_name, meth in vars(obj).items():
                    if inspect.isfunction(meth):
                        yield f"{module.__name__}.{name}.{meth_name}", meth


def book_references(doc):
    """[(chapter, "Algorithm", k) or (chapter, "section", label)] from a docstring's Book: paragraph."""
    match = re.search(r"Book:(.*?)(?:\n\s*\n|$)", doc or "", re.S)
    if not match:
        return []
    text = " ".join(match.group(1).split())
    refs = []
    for chapter, body in re.findall(r"Chapter (\d+),(.*?)(?=Chapter \d+,|$)", text):
        refs += [(int(chapter), "Algorithm", int(k)) for k in re.findall(r"Algorithm (\d+)", body)]
        refs += [(int(chapter), "section", label) for label in re.findall(r"section ([\w-]+)", body)]
    return refs


REFERENCES = {name: book_references(fn.__doc__) for name, fn in package_functions()}


def test_every_numbered_algorithm_has_exactly_one_function():
    algorithms = numbered_algorithms()
    assert {(3, 1), (3, 2), (3, 3), (4, 4), (4, 5)} <= algorithms
    claims = {}
    for name, refs in REFERENCES.items():
        for chapter, kind, what in set(refs):
            if kind == "Algorithm":
                claims.setdefault((chapter, what), []).append(name)
    for key in sorted(algorithms):
        assert len(claims.get(key, [])) == 1, f"Chapter {key[0]}, Algorithm {key[1]}: {claims.get(key)}"
    assert set(claims) <= algorithms, f"docstrings cite algorithms the book does not number: {set(claims) - algorithms}"
    assert claims[(3, 1)] == ["pgcourse.returns.trajectory_returns"]
    assert claims[(4, 4)] == ["pgcourse.returns.normalize"]
    assert claims[(4, 5)] == ["pgcourse.returns.monte_carlo_advantages"]


def test_section_references_exist():
    for name, refs in REFERENCES.items():
        for chapter, kind, label in refs:
            if kind == "section":
                assert f"({label})=" in chapter_file(chapter).read_text(), f"{name}: no section {label} in Chapter {chapter}"


def test_the_estimators_name_where_the_book_derives_them():
    for name in ["pgcourse.returns.reward_to_go", "pgcourse.returns.gae", "pgcourse.returns.td_residuals",
                 "pgcourse.returns.n_step_returns", "pgcourse.score.optimal_constant_baseline",
                 "pgcourse.score.per_sample_scores", "pgcourse.baselines.step_scores",
                 "pgcourse.baselines.time_baseline", "pgcourse.algos.onpolicy.explained_variance"]:
        assert REFERENCES[name], f"{name} does not say where the book derives it"


def test_step_scores_are_computed_by_per_sample_scores():
    import torch

    from pgcourse import baselines, checks, score
    from pgcourse.policies import CategoricalMLP

    policy = CategoricalMLP(4, 2, hidden=(8,))
    entered = []
    with checks._watch_calls({score.per_sample_scores.__code__}, entered):
        baselines.step_scores(policy, torch.zeros(3, 4), torch.tensor([0, 1, 1]))
    assert entered, "baselines.step_scores has its own copy of the per-sample score"


def test_no_second_copy_of_an_estimator():
    from pgcourse import baselines, score
    from pgcourse.algos import a2c, onpolicy, vpg

    assert baselines.optimal_constant_baseline is score.optimal_constant_baseline
    assert "per_parameter" in inspect.signature(score.optimal_constant_baseline).parameters
    assert not hasattr(baselines, "normalize_returns")
    assert a2c.explained_variance is vpg.explained_variance is onpolicy.explained_variance
    names = {name.rsplit(".", 1)[-1] for name in REFERENCES}
    assert "_explained_variance" not in names and "episode_ids" not in names
