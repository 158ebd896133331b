"""The similarity report on planted cases (tests/fixtures/similarity, see its README).

Each fixture file is one student's answers to 00-intro; it is put into the released notebook's
answer cells, so each student also keeps the template's signatures and docstrings.
"""

import copy
import json
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from pgcourse.grading import similarity

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "similarity"
TEMPLATE = ROOT / "exercises" / "00-intro" / "00-intro.ipynb"
STYLES = [f"style-{i:02d}" for i in range(1, 11)]


def sections(path: Path) -> dict[str, str]:
    """grade_id -> the cell source that a ``# %% grade_id`` line starts."""
    found, name = {}, None
    for line in path.read_text().splitlines(keepends=True):
        if line.startswith("# %% "):
            name = line[5:].strip()
            found[name] = ""
        elif name is not None:
            found[name] += line
    return found


def submission(name: str) -> dict:
    """The released notebook with the answer cells of fixture ``name``."""
    nb = json.loads(TEMPLATE.read_text())
    answers = sections(FIXTURES / f"{name}.py")
    for cell in nb["cells"]:
        grade_id = cell["metadata"].get("nbgrader", {}).get("grade_id")
        if cell["metadata"].get("nbgrader", {}).get("solution") and grade_id in answers:
            cell["source"] = answers.pop(grade_id).rstrip("\n")
    assert not answers, f"{name}: sections for no answer cell: {list(answers)}"
    return nb


@pytest.fixture(scope="module")
def codes():
    return {name: similarity.answer_code(submission(name)) for name in [*STYLES, "copy-of-03"]}


@pytest.fixture(scope="module")
def template():
    return similarity.answer_code(TEMPLATE)


@pytest.fixture(scope="module")
def all_scores(codes, template):
    """Every pair's score (threshold 0, no minimum length)."""
    return {(p.a, p.b): p.score for p in similarity.compare(codes, template, threshold=0.0, min_own_chars=0)}


def score(all_scores, a, b):
    return all_scores.get((min(a, b), max(a, b)), 0.0)


def test_answer_code_is_the_answer_cells_only(codes):
    code = codes["style-03"]
    assert "def play(observation)" in code and "def gridworld_policy" in code
    assert "assert" not in code and "import gymnasium" not in code  # test cells and imports left out


def test_disguised_copy_is_flagged_with_its_original(codes, template, all_scores):
    flagged = similarity.compare(codes, template)
    pairs = {(p.a, p.b) for p in flagged}
    assert ("copy-of-03", "style-03") in pairs
    assert score(all_scores, "copy-of-03", "style-03") >= similarity.DEFAULT_THRESHOLD + 0.3


def test_ten_independent_solutions_are_not_flagged(codes, template, all_scores):
    flagged = [p for p in similarity.compare(codes, template) if "copy-of-03" not in (p.a, p.b)]
    assert flagged == []
    worst = max(score(all_scores, a, b) for a, b in combinations(STYLES, 2))
    assert worst <= similarity.DEFAULT_THRESHOLD - 0.1, f"an independent pair scored {worst:.2f}"


def test_the_template_alone_matches_nothing(template):
    blank = {"a": template, "b": template, "c": template}
    assert similarity.compare(blank, template, threshold=0.0, min_own_chars=0) == []


def test_template_lines_do_not_count_toward_a_match(codes, template):
    # one real answer and the same answer with nothing else: the template lines they share are
    # not what makes them match, so a student who only kept the template matches nobody
    only_template = copy.deepcopy(codes)
    only_template["blank"] = template
    pairs = similarity.compare(only_template, template, threshold=0.0, min_own_chars=0)
    assert not [p for p in pairs if "blank" in (p.a, p.b)]


def test_section_shows_both_sides_and_says_it_is_no_finding(codes, template):
    pairs = similarity.compare(codes, template)
    page = similarity.html_section(pairs, len(codes))
    assert "a reason to look, not a finding" in page
    assert page.count("<pre>") == 2 * len(pairs) and "<mark>" in page
    assert "No pair reached the threshold" in similarity.html_section([], 3)


def _reference_checks(namespace):
    import gymnasium as gym

    import pgcourse  # noqa: F401  (registers the environments)
    from pgcourse.envs import gridworld
    from pgcourse.returns import reward_to_go

    rng = np.random.default_rng(0)
    for length in (1, 2, 7):
        rewards = rng.normal(size=length)
        for gamma in (0.0, 0.5, 0.99, 1.0):
            expected = reward_to_go(rewards, gamma)
            assert np.allclose(namespace["reward_to_go"](rewards, gamma), expected)
            assert np.isclose(namespace["discounted_return"](rewards, gamma), expected[0])
    env = gym.make("pgcourse/AliasedGridworld-v0", start_cell=0)
    rewards = namespace["run_episode"](env, lambda obs: gridworld.NORTH, seed=0)
    assert isinstance(rewards, np.ndarray) and rewards.shape == (100,) and rewards.dtype == np.float64
    assert namespace["run_episode"](gym.make("pgcourse/AliasedGridworld-v0", start_cell=2),
                                    lambda obs: gridworld.SOUTH, seed=0).tolist() == [1.0]
    expected = {0: gridworld.EAST, 4: gridworld.WEST, 2: gridworld.SOUTH}
    for cell in gridworld.CORRIDOR:
        probs = np.asarray(namespace["gridworld_policy"](gridworld.wall_bits(cell)), dtype=float)
        want = np.zeros(4)
        if cell in gridworld.ALIASED:
            want[[gridworld.EAST, gridworld.WEST]] = 0.5
        else:
            want[expected[cell]] = 1.0
        assert np.allclose(probs, want), (cell, probs)


@pytest.mark.parametrize("name", [*STYLES, "copy-of-03"])
def test_each_planted_solution_is_correct(name, codes):
    """The independent solutions are real answers (else "not flagged" would prove little)."""
    from pgcourse.envs import gridworld

    namespace = {"np": np, "gridworld": gridworld}
    exec(compile(codes[name], f"{name}.py", "exec"), namespace)
    _reference_checks(namespace)
