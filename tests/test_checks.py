"""The shared argument check behind the trainers' and the planner's one-line errors."""

import pytest

from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.utils.checks import (
    check_fractions,
    check_non_negative,
    check_positive_floats,
    check_positive_ints,
    defaults_of,
)


@pytest.mark.parametrize("bad", [0, -3, 2.0, True, None, "8"])
def test_anything_but_a_positive_int_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"^algo\.epochs=.* must be a positive int$"):
        check_positive_ints("algo.", minibatches=4, epochs=bad)


def test_positive_ints_pass():
    check_positive_ints(horizon=1, population=500)


def test_the_planner_names_its_bad_argument():
    with pytest.raises(ValueError, match=r"^population=0 must be a positive int$"):
        ContextCEMPlanner(dynamics=None, reward_fn=None, action_low=[-1.0], action_high=[1.0], population=0)


def test_none_may_be_allowed_and_the_message_says_what_it_means():
    check_positive_ints(or_none="or null (all settings)", max_settings=None)
    with pytest.raises(ValueError, match=r"^max_settings=0 must be a positive int or null \(all settings\)$"):
        check_positive_ints(or_none="or null (all settings)", max_settings=0)
    with pytest.raises(ValueError, match=r"^max_settings=None must be a positive int$"):
        check_positive_ints(max_settings=None)


def test_a_caller_may_raise_its_own_value_error():
    class OptionError(ValueError):
        pass

    with pytest.raises(OptionError, match=r"^--stride=0 must be a positive int$"):
        check_positive_ints("--", error=OptionError, stride=0)


@pytest.mark.parametrize(
    ("check", "good", "bad", "message"),
    [
        (check_positive_floats, [1e-4, 3], [0.0, -1.0, float("nan"), True, "0.1"], "a number > 0"),
        (check_non_negative, [0.0, 2.5], [-1e-9, float("nan"), False, None], "a number >= 0"),
        (check_fractions, [0.0, 0.99, 1], [-0.1, 1.01, float("nan"), True], r"a number in \[0, 1\]"),
    ],
)
def test_the_number_checks_name_the_value_and_the_range(check, good, bad, message):
    for value in good:
        check("algo.", value=value)
    for value in bad:
        with pytest.raises(ValueError, match=rf"^algo\.value=.* must be {message}$"):
            check("algo.", value=value)


def test_defaults_of_fills_what_a_partial_leaves_out():
    def build(*, lr: float = 1e-3, gamma: float = 0.99, depth: int = 2) -> None: ...

    def check(*, lr: float, gamma: float) -> None: ...

    assert defaults_of(build, check, {"lr": 5.0}) == {"lr": 5.0, "gamma": 0.99}
