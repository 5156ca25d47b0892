"""The action vocabulary of ObjectNav, in Habitat's order (paper §III-A, NOTES.md).

Every stage names actions through this module: the simulator executes them, the demonstrators
choose them, the prompts print them and the trainer predicts them. It sits in the bottom layer so
that annotation, prompts and confidence never import the simulator to learn what "turn_left" is.
"""

from __future__ import annotations

import numbers

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN = range(6)
ACTION_NAMES = ("stop", "move_forward", "turn_left", "turn_right", "look_up", "look_down")
"""Name of each action id: ACTION_NAMES[a] is what a prompt writes for action a."""
N_ACTIONS = len(ACTION_NAMES)
ACTION_IDS = {name: i for i, name in enumerate(ACTION_NAMES)}
"""Id of each action name (the inverse of ACTION_NAMES)."""


def check_action(action: object) -> int:
    """`action` as a plain int, or ValueError: only ints and integer numpy scalars in 0..5 pass.

    A float is refused rather than truncated (int(0.7) would be STOP, ending the episode), and so
    are bools, NaN, inf and arrays.
    """
    ok = isinstance(action, numbers.Integral) and not isinstance(action, bool)
    if ok and 0 <= int(action) < N_ACTIONS:
        return int(action)
    # repr, not str: NaN reads `nan` and the string "nan" reads `'nan'`, so they differ
    raise ValueError(
        f"action must be an int in 0..{N_ACTIONS - 1} ({', '.join(ACTION_NAMES)}), got {action!r}"
    )


def action_name(action: int) -> str:
    """The name of an action id (checked)."""
    return ACTION_NAMES[check_action(action)]
