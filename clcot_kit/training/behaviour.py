"""What a policy did in closed loop, beside what it saw: why its SR is what it is (issue 12, §0).

An SR of 0 can mean a policy that never finds its target, one that finds it and does not know,
or one that knows and does not stop. `behaviour` tells these apart. It replays each trajectory
in a fresh environment; physics and rendering are deterministic, so the frames are the ones the
policy chose on. At every step it reads the simulator's truth, which the policy never sees:

- whether the target was in view (its pixels >= the task's `min_visible_fraction`);
- whether a stop would have succeeded there (`ObjectNavEnv.would_succeed`).

It lays these beside what the policy did. With the policy's chains it also checks whether the
first perception answer (P1, "which objects do you see") named the target, that is, recognition
in the chain itself.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from clcot_kit.core.actions import ACTION_NAMES, MOVE_FORWARD, STOP
from clcot_kit.core.config import Preset
from clcot_kit.core.records import Trajectory
from clcot_kit.hcot.prompts import name_pattern
from clcot_kit.sim.camera import visible_fraction
from clcot_kit.sim.env import ObjectNavEnv


@dataclass(frozen=True)
class StepTruth:
    """The truth at each step of one trajectory (the pose each action was chosen at)."""

    in_view: np.ndarray
    """(steps,) bool: the target covered at least the task's `min_visible_fraction`."""
    stop_wins: np.ndarray
    """(steps,) bool: calling stop here would have succeeded."""
    moved: np.ndarray
    """(steps,) bool: the agent's position changed (a blocked move_forward leaves it)."""


def replay_truth(
    preset: Preset, trajectory: Trajectory, split: str = "val", env: ObjectNavEnv | None = None
) -> StepTruth:
    """Replay `trajectory`'s actions and read, before each one, what the policy could not
    (`env`: an environment of `preset` and `split` to reuse; a new one by default)."""
    env = env or ObjectNavEnv(preset=preset, split=split)
    env.reset(options={"episode": trajectory.episode})
    ids = [box.box_id + 1 for box in env.world.targets(env.target)]
    least = preset.task.min_visible_fraction
    in_view, stop_wins = [], []
    for action in trajectory.actions:
        in_view.append(visible_fraction(env.frame, ids) >= least)
        stop_wins.append(env.would_succeed())
        env.step(action)
    return StepTruth(np.array(in_view, bool), np.array(stop_wins, bool), moved(trajectory))


def moved(trajectory: Trajectory) -> np.ndarray:
    """(steps,) bool: each action changed the agent's position (read from the poses alone)."""
    poses = np.asarray(trajectory.poses, dtype=float).reshape(-1, 4)
    return np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) > 1e-6


def names_target(answer: str, target: str) -> bool:
    """Whether an answer names the target ("chest of drawers" or "chest_of_drawers")."""
    return re.search(r"\b" + name_pattern(target) + r"\b", answer.lower()) is not None


def behaviour(
    preset: Preset, trajectories: Sequence[Trajectory], chains: Sequence[list] | None = None,
    split: str = "val",
) -> dict[str, float]:  # fmt: skip
    """Shares over all steps and episodes of `trajectories` (see the module docstring); the P1
    rows need `chains`, the policy's Decisions per step, one list per trajectory."""
    env = ObjectNavEnv(preset=preset, split=split)
    truths = [replay_truth(preset, t, split, env) for t in trajectories]
    actions = np.concatenate([np.asarray(t.actions, int) for t in trajectories])
    in_view = np.concatenate([x.in_view for x in truths])
    wins = np.concatenate([x.stop_wins for x in truths])
    moves = np.concatenate([x.moved for x in truths])
    forward = actions == MOVE_FORWARD
    out = {f"action share: {name}": float(np.mean(actions == i)) for i, name in
           enumerate(ACTION_NAMES)}  # fmt: skip
    out |= {
        "episodes with the target ever in view": _share(x.in_view.any() for x in truths),
        "episodes where a stop would have won at some step": _share(
            x.stop_wins.any() for x in truths
        ),
        "steps with the target in view": float(in_view.mean()),
        "steps where a stop would have won": float(wins.mean()),
        "stop chosen where it would have won": _mean(actions[wins] == STOP),
        "stop chosen elsewhere (a wrong stop)": _mean(actions[~wins] == STOP),
        "move_forward that did not move (blocked)": _mean(~moves[forward]),
    }
    if chains is not None:
        out |= _recognition(trajectories, chains, truths)
    return out


def _recognition(trajectories, chains, truths) -> dict[str, float]:
    """P1 naming the target, with the target in view (recall) and out of view (false alarms)."""
    named, seen = [], []
    for trajectory, decisions, truth in zip(trajectories, chains, truths, strict=True):
        target = trajectory.episode.object_category
        named += [names_target(d.conversation[1]["value"], target) for d in decisions]
        seen += list(truth.in_view[: len(decisions)])
    named_arr, seen_arr = np.array(named, bool), np.array(seen, bool)
    return {
        "P1 names the target: when in view (recall)": _mean(named_arr[seen_arr]),
        "P1 names the target: when not in view (false alarm)": _mean(named_arr[~seen_arr]),
    }


def _share(flags) -> float:
    flags = list(flags)
    return float(np.mean(flags)) if flags else float("nan")


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else float("nan")
