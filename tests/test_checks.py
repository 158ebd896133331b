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


def test_case_adds_the_hint_for_an_error_whose_words_do_not_point_at_the_mistake():
    hints = {"does not require grad": "create the graph of the first derivative"}
    with pytest.raises(AssertionError, match=r"^hidden test, a Gaussian policy: your code raised RuntimeError: element 0 "
                       r"of tensors does not require grad \(create the graph of the first derivative\)$"):
        with checks.case("a Gaussian policy", hints=hints):
            raise RuntimeError("element 0 of tensors does not require grad")
    with pytest.raises(AssertionError, match=r"^a visible case: your code raised KeyError: 'x'$"):
        with checks.case("a visible case", hints=hints, hidden=False):
            raise KeyError("x")


def own_polyak(x):
    return reference(x)


def given_loop(update, x):
    return update(x) + 1


def own_decorated_polyak(target, source, xi):
    import pgcourse.policies

    return pgcourse.policies.polyak_update(target, source, xi)  # wrapped in torch.no_grad()


def test_call_own_names_the_students_function_that_delegates_not_the_given_code_calling_it():
    with pytest.raises(AssertionError, match=r"^own_polyak calls the reference"):
        checks.call_own(given_loop, own_polyak, 3, forbidden=(reference,))
    import pgcourse.policies

    net = torch.nn.Linear(2, 2)
    with pytest.raises(AssertionError, match=r"^own_decorated_polyak calls the reference"):  # not torch's decorator
        checks.call_own(lambda: own_decorated_polyak(net, net, 0.5), forbidden=(pgcourse.policies.polyak_update,))
    with pytest.raises(AssertionError, match=r"^reference calls the reference"):  # the reference itself, aliased
        checks.call_own(reference, 3, forbidden=(reference,))


@pytest.fixture
def fresh_passes(monkeypatch):
    monkeypatch.setattr(checks, "_passed", set())


def test_stand_ins_replace_only_what_failed_its_own_test_and_put_it_back(fresh_passes, capsys):
    wrong_loss, own_update = (lambda x: -x), (lambda x: 10 * x)
    namespace = {"loss": wrong_loss, "update": own_update}
    checks.passed("update")
    with checks.stand_ins(namespace, {"loss": reference, "update": Reference().method}) as replaced:
        assert replaced == ["loss"]
        assert namespace["loss"](4) == 8 and namespace["update"] is own_update
        # the stand-in's use of the reference is not the student's: call_own lets it through
        assert checks.call_own(lambda x: namespace["loss"](x), 4, forbidden=(reference,)) == 8
    assert namespace["loss"] is wrong_loss
    assert "loss did not pass its own test" in capsys.readouterr().out


def test_stand_ins_leave_nothing_to_test_when_every_function_failed(fresh_passes):
    namespace = {"loss": None}
    with pytest.raises(AssertionError, match="scores 0"):
        with checks.stand_ins(namespace, {"loss": reference}):
            pass
    with checks.stand_ins(namespace, {"loss": reference}, keep_one=False):  # the test runs other own code
        assert namespace["loss"](1) == 2
    assert namespace == {"loss": None}
    namespace = {}
    with checks.stand_ins(namespace, {"loss": reference}, keep_one=False):
        assert namespace["loss"](1) == 2
    assert namespace == {}  # a name the student never defined stays undefined
