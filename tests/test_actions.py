"""Tests for clcot_kit.core.actions: the action vocabulary and the one check every stage uses."""

from __future__ import annotations

import re

import numpy as np
import pytest

from clcot_kit.core.actions import (
    ACTION_IDS,
    ACTION_NAMES,
    N_ACTIONS,
    STOP,
    TURN_RIGHT,
    action_name,
    check_action,
)

NAMES = "stop, move_forward, turn_left, turn_right, look_up, look_down"


def test_vocabulary_is_habitats_order():
    assert ACTION_NAMES == tuple(NAMES.split(", ")) and N_ACTIONS == 6
    assert (STOP, TURN_RIGHT) == (0, 3)
    assert all(ACTION_IDS[name] == i for i, name in enumerate(ACTION_NAMES))
    assert action_name(np.int64(4)) == "look_up"


@pytest.mark.parametrize("action", [0, 1, 5, np.int64(1), np.int32(2), np.uint8(5)])
def test_ints_and_integer_numpy_scalars_pass_as_plain_ints(action):
    checked = check_action(action)
    assert type(checked) is int and checked == int(action)


@pytest.mark.parametrize(
    "action, shown",
    [
        (0.7, "0.7"),  # int(0.7) would be STOP: the episode would end without a word
        (1.0, "1.0"),  # a whole float is still a float: the caller's type is wrong
        (float("nan"), "nan"),  # NaN and inf print as numbers, not as the strings 'nan', 'inf'
        (float("inf"), "inf"),
        (-float("inf"), "-inf"),
        (np.float64("nan"), "np.float64(nan)"),
        (np.array([1]), "array([1])"),
        (True, "True"),  # a bool is an int to Python, not an action
        (np.True_, "np.True_"),
        ("1", "'1'"),
        ("nan", "'nan'"),  # the string stays quoted, so it reads differently from the float
        (None, "None"),
        (6, "6"),
        (-1, "-1"),
    ],
)
def test_everything_else_is_refused_with_the_value_shown(action, shown):
    message = f"action must be an int in 0..5 ({NAMES}), got {shown}"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        check_action(action)
