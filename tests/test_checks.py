import numpy as np
import pytest
import torch

from pgcourse import checks


def reference(x):
    return 2 * x


class Reference:
    def method(self, x):
        return 3 * x


def test_call_own_passes_an_own_implementation_through():
    assert checks.call_own(lambda x: x + x, 4, forbidden=(reference,)) == 8


@pytest.mark.parametrize(
    "delegating",
    [
        lambda x: reference(x),
        lambda x, f=reference: f(x),  # an alias
        lambda x: (lambda y: reference(y))(x),  # a wrapper
        lambda x: Reference().method(x),
    ],
)
def test_call_own_catches_any_route_to_the_reference(delegating):
    with pytest.raises(AssertionError, match="reference implementation"):
        checks.call_own(delegating, 4, forbidden=(reference, Reference))


def test_call_own_restores_an_existing_profiler():
    import sys

    marker = lambda *a: None  # noqa: E731
    sys.setprofile(marker)
    try:
        checks.call_own(lambda: 1, forbidden=(reference,))
        assert sys.getprofile() is marker
    finally:
        sys.setprofile(None)


def test_call_own_watches_a_whole_module():
    import pgcourse.policies as module

    with pytest.raises(AssertionError, match="policies.mlp"):
        checks.call_own(lambda: module.mlp([2, 2]), forbidden=(module,))


def test_assert_close_messages_do_not_reveal_expected_values():
    with pytest.raises(AssertionError) as info:
        checks.assert_close(np.array([1.0, 2.0]), np.array([1.0, 123.456]), "G")
    assert "123" not in str(info.value) and "1 of 2" in str(info.value)
    with pytest.raises(AssertionError, match="shape"):
        checks.assert_close(torch.zeros(3), np.zeros(4), "G")
    checks.assert_close(torch.ones(2), np.ones(2), "G")


def test_shape_and_type():
    checks.assert_shape(np.zeros((2, 3)), (2, 3), "x")
    with pytest.raises(AssertionError, match=r"\(2, 3\)"):
        checks.assert_shape(np.zeros((3, 2)), (2, 3), "x")
    with pytest.raises(AssertionError, match="torch.Tensor"):
        checks.assert_type(np.zeros(2), torch.Tensor, "x")


def test_gradient_check():
    checks.gradient_check(lambda x: (x**2).sum(), lambda x: 2 * x, np.array([1.0, -2.0]))
    with pytest.raises(AssertionError):
        checks.gradient_check(lambda x: (x**2).sum(), lambda x: x, np.array([1.0, -2.0]))


def test_case_labels_a_hidden_failure_in_words_on_its_first_line():
    with pytest.raises(AssertionError) as info:
        with checks.case("an unfinished last episode"):
            checks.assert_close(np.array([1.0, 2.0]), np.array([1.0, 123.456]), "G")
    message = str(info.value)
    assert message.startswith("hidden test, an unfinished last episode: G is wrong in 1 of 2 entries")
    assert "\n" not in message and "123" not in message


def test_case_turns_an_error_of_the_student_code_into_a_labelled_failure():
    with pytest.raises(AssertionError, match=r"^hidden test, a \(T, N\) batch: your code raised IndexError: too far$"):
        with checks.case("a (T, N) batch"):
            raise IndexError("too\nfar")
    with checks.case("nothing wrong"):  # a passing case is silent
        checks.assert_close(1.0, 1.0, "x")


def test_assert_close_says_check_the_sign_for_a_negated_result():
    with pytest.raises(AssertionError, match="check the sign"):
        checks.assert_close(np.array([1.0, -2.0]), np.array([-1.0, 2.0]), "g")
    with pytest.raises(AssertionError) as info:
        checks.assert_close(np.array([1.0, 2.0]), np.array([-1.0, 3.0]), "g")
    assert "sign" not in str(info.value)
