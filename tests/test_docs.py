"""pgcourse.pseudocode: the pseudocode block of a docstring, which chapters print."""

import textwrap

import pytest

import pgcourse
from pgcourse.algos import ddpg


def _example():
    """Something.

    Pseudocode (one step)::

        for each step:
            act

            learn
        return

    Only the block above is pseudocode; this paragraph is not.
    """


def test_block_with_its_blank_lines_and_nothing_after_it():
    assert pgcourse.pseudocode(_example) == "for each step:\n    act\n\n    learn\nreturn"


def test_is_the_block_a_chapter_used_to_cut_out_by_hand():
    by_hand = ddpg.__doc__.split("Pseudocode::")[1].split("Only ``terminated``")[0]
    assert pgcourse.pseudocode(ddpg) == textwrap.dedent(by_hand).strip()


def _nested():
    """Something else.

    Pseudocode::

        for each step:
            act
            if warm:
                learn
    """


def test_lines_nested_under_the_first_keep_their_indentation():
    # the first line is the least indented one: SVG(1)'s block has this shape
    assert pgcourse.pseudocode(_nested) == "for each step:\n    act\n    if warm:\n        learn"


def test_a_docstring_without_pseudocode_is_an_error():
    with pytest.raises(ValueError, match="no 'Pseudocode::' block"):
        pgcourse.pseudocode(test_a_docstring_without_pseudocode_is_an_error)
