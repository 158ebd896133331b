"""The tests of the assignments catch the mistakes they were written for, and accept correct variants.

A fast subset of ``benchmarks/mutation.py`` (which runs every mutant of every assignment and
prints the kill rates): the mistakes that once slipped through, each of which must now fail a
test cell, and correct implementations written differently from the solution, which must pass.
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation", ROOT / "benchmarks" / "mutation.py")
mutation = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mutation)

# (assignment, what the mistake is): each must be killed by a hidden test, which says so
ONCE_SURVIVED = [
    ("01-dps", "elite count floored"),
    ("02-score-function", "backward() instead of autograd.grad, f not detached"),
    ("02-score-function", "no baseline"),
    ("02-score-function", "no max subtraction (overflow)"),
    ("03-reinforce", "whole-episode weights"),
    ("04-baselines", "keys swapped"),
    ("04-baselines", "constant baseline fitted on the measured batch"),
    ("05-actor-critic", "actor not clipped"),
    ("05-actor-critic", "critic gradient leaking into the policy term"),
]

# (assignment, mistake, the test of the part it breaks): mistakes that scored full marks while a learning
# test was the only check of an update; each must now fail that part's test (visible or hidden), in words
ONCE_SCORED_FULL_MARKS = [
    ("08-trust-regions", "no advantage standardisation", "test_ppo_update"),
    ("08-trust-regions", "clip fraction inside the range", "test_ppo_update"),
    ("08-trust-regions", "no value loss", "test_ppo_update"),
    ("08-trust-regions", "one epoch", "test_ppo_update"),
    ("08-trust-regions", "update's ratio without the old log-probabilities", "test_ppo_update"),
    ("08-trust-regions", "ratio without the old log-probabilities", "test_clip"),
    ("09-pathwise", "no zero_grad", "test_actor_update"),
    ("09-pathwise", "Polyak xi swapped", "test_polyak_update"),
]

# (assignment, mistake, the only test cell it may fail): a later test that uses the broken function
# runs with the reference in its place, so the mistake costs its own points once
COSTS_ITS_OWN_POINTS_ONCE = [
    ("08-trust-regions", "clip with max", "test_clip"),
    ("09-pathwise", "no zero_grad", "test_actor_update"),
    ("09-pathwise", "Polyak update delegated to the reference", "test_polyak_update"),
]


def _find(table, name, what):
    (found,) = [m for m in table[name] if m[3] == what]
    return found


def _run(name, mutant):
    path = mutation.notebook_path(ROOT / "solutions", name)
    cells = mutation.after(mutation.mutate(mutation.code_cells(path), mutant), mutant[0])
    return mutation.run_isolated(cells, path.parent, timeout=900)


@pytest.mark.parametrize("name, what", ONCE_SURVIVED)
def test_a_mistake_that_once_passed_now_fails_a_hidden_test(name, what):
    verdict, cell, line = _run(name, _find(mutation.MUTANTS, name, what))
    assert verdict == "killed", f"{name}: the mistake {what!r} passes every test"
    assert "hidden test, " in line, f"{name}: {what!r} fails with {line!r}, not with a named hidden test"
    assert "###" not in line and "_ours" not in line  # the message is words, not the test's source


@pytest.mark.parametrize("name, what, cell", ONCE_SCORED_FULL_MARKS)
def test_a_mistake_that_once_scored_full_marks_fails_the_test_of_its_part(name, what, cell):
    verdict, failed, line = _run(name, _find(mutation.MUTANTS, name, what))
    assert (verdict, failed) == ("killed", cell), f"{name}: {what!r} gives {verdict} {failed}: {line}"
    assert "###" not in line and "_ours" not in line and "_reference" not in line, line


# (assignment, mistake, the test of the part it breaks): the mistakes students make most often in
# TD3's target and SAC's log-probability, each caught in the cell that grades its function
USUAL_MISTAKES = [
    ("10-td3-sac", "mean of the two critics", "test_td3_targets"),
    ("10-td3-sac", "one critic twice", "test_td3_targets"),
    ("10-td3-sac", "online actor", "test_td3_targets"),
    ("10-td3-sac", "noise not clipped", "test_td3_targets"),
    ("10-td3-sac", "no tanh correction", "test_squashed_log_prob"),
    ("10-td3-sac", "naive log(1 - tanh^2)", "test_squashed_log_prob"),
    ("10-td3-sac", "mean over the action's components", "test_squashed_log_prob"),
]


@pytest.mark.parametrize("name, what, cell", USUAL_MISTAKES)
def test_a_usual_mistake_fails_the_test_of_its_part_in_words(name, what, cell):
    verdict, failed, line = _run(name, _find(mutation.MUTANTS, name, what))
    assert (verdict, failed) == ("killed", cell), f"{name}: {what!r} gives {verdict} {failed}: {line}"
    assert "###" not in line and "_ours" not in line and "_ref" not in line, line


def test_the_surrogate_loss_without_detach_fails_a_visible_test():
    verdict, cell, line = _run("03-reinforce", _find(mutation.MUTANTS, "03-reinforce", "psi not detached"))
    assert (verdict, cell) == ("killed", "test_surrogate_loss"), line


@pytest.mark.parametrize("name, what", [(n, a[3]) for n, alts in mutation.ALTERNATIVES.items() for a in alts])
def test_a_correct_variant_passes_every_test(name, what):
    verdict, cell, line = _run(name, _find(mutation.ALTERNATIVES, name, what))
    assert verdict == "survived", f"{name}: the correct variant {what!r} fails {cell}: {line}"


def test_every_mutant_applies_to_its_solution_cell():
    for name, mutants in {**mutation.MUTANTS, **{f"{k} (alternatives)": v for k, v in mutation.ALTERNATIVES.items()}}.items():
        cells = mutation.code_cells(mutation.notebook_path(ROOT / "solutions", name.split(" ")[0]))
        for mutant in mutants:
            mutation.mutate(cells, mutant)  # raises unless the text occurs exactly once


@pytest.mark.parametrize("name, what, cell", COSTS_ITS_OWN_POINTS_ONCE)
def test_a_mistake_costs_the_points_of_its_own_test_only(name, what, cell):
    path = mutation.notebook_path(ROOT / "solutions", name)
    cells = mutation.mutate(mutation.code_cells(path), _find(mutation.MUTANTS, name, what))
    verdicts = mutation.run_isolated(cells, path.parent, timeout=1800, run=mutation.cell_verdicts)
    failed = {gid: line for gid, (verdict, line) in verdicts.items() if verdict == "failed"}
    assert list(failed) == [cell], f"{name}: {what!r} fails {failed}, not {cell} alone"
    # the message says what failed (a visible test may be the one that catches it), and quotes no test source
    assert failed[cell].strip() and "###" not in failed[cell], failed[cell]
