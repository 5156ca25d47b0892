"""Issue 12, §0, the second route: a demonstrator whose reason is in what the policy sees.

The searcher's label is not learnable from the frame and the last actions, and no classifier of
the learnability study navigates (clcot_kit.training.learnability_models: 0 SR in closed loop).
This study asks the same questions of the reactive demonstrator (clcot_kit.demos.reactive),
whose every action is a function of its frame, its last step and its last actions:

1. `teacher_table`: play it on episodes; per step the frame (downsampled as the study's), the
   last actions, the target and its action, in the study's `StudyTable`, so that `fit`,
   `predict` and `class_report` of the learnability study apply unchanged. The demonstrator's
   outcomes come back too (its own SR is the ceiling of an imitation).
2. The classifiers of the study's input sets, trained on its train-scene rows, are scored
   offline on held-out scenes and played in closed loop on the val episodes
   (`learnability_models.closed_loop`), where they see only `rgb`, `objectgoal` and their own
   past.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core import layout
from clcot_kit.core.config import Preset
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.reactive import ReactiveConfig, ReactiveDemonstrator
from clcot_kit.sim.agents import outcome_records
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.training.learnability import (
    DEFAULT_SIZE,
    StudyTable,
    assemble,
    frame_history,
    history,
    observed_frames,
)


def play(
    preset: Preset, episodes: Sequence[EpisodeRecord], split: str,
    config: ReactiveConfig | None = None, size: int = DEFAULT_SIZE, progress: bool = True,
    depth: bool = False,
) -> tuple[list[np.ndarray], list[list[int]], list[dict]]:  # fmt: skip
    """The demonstrator on each episode under the task's step limit: per episode its frames
    (steps, C, S, S) uint8 (the frame each action was chosen on; C = 4 with `depth`, see
    `learnability.observed_frames`), its actions, and the outcome records
    (`metrics.summarize`'s input)."""
    env = ObjectNavEnv(preset, split=split)
    agent = ReactiveDemonstrator(config)
    frames, actions, trajectories = [], [], []
    for episode in tqdm(episodes, desc="reactive", disable=not progress):
        obs, info = env.reset(options={"episode": episode})
        agent.reset(episode, env)
        seen, done = [], False
        while not done:
            seen.append(observed_frames([obs], size, depth)[0])
            obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
            done = terminated or truncated
        frames.append(np.stack(seen))
        actions.append(list(agent.actions))
        trajectories.append(env.trajectory)
    return frames, actions, outcome_records(trajectories)


def teacher_table(
    episodes: Sequence[EpisodeRecord], frames: list[np.ndarray], actions: list[list[int]],
    labels: list[list[int]] | None = None,
) -> StudyTable:  # fmt: skip
    """The study table of played episodes: one row per step, its history the actions taken, its
    label the action taken (or, given `labels`, the demonstrator's for that step: DAgger's rows,
    where a learner acted and the demonstrator only said what it would have done)."""
    labels = actions if labels is None else labels
    channels, size = frames[0].shape[1:3] if frames else (3, DEFAULT_SIZE)
    pad_row = np.zeros((1, channels, size, size), np.uint8)
    stacked = np.concatenate([*frames, pad_row]) if frames else pad_row
    pad = len(stacked) - 1
    rows: dict[str, list] = {k: [] for k in ("fi", "pa", "t", "y", "sc", "d", "st")}
    offset = 0
    for episode, acts, said in zip(episodes, actions, labels, strict=True):
        for step, action in enumerate(said):
            rows["fi"].append(frame_history(offset, step, pad))
            rows["pa"].append(history(acts, step))
            rows["t"].append(layout.category_id(episode.object_category))
            rows["y"].append(action)
            rows["sc"].append(episode.scene_id)
            rows["d"].append(episode.episode_id)
            rows["st"].append(step)
        offset += len(acts)
    return assemble(stacked, rows, [[] for _ in rows["y"]], [])
