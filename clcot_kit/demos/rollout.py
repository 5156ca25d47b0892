"""One demonstration rolled out: a demonstrator in ObjectNavEnv, recorded as a `Demo`.

`run_demo(preset, task, frames_path)` plays one `DemoTask` to the end with the demonstrator it
names (`make_demonstrator`: the human-like searcher configured by `Preset.searcher`, or the
shortest-path oracle) or with any agent given, and records what training needs beside the
trajectory: per pose, how much of the target is in view and whether a stop would succeed, and
the frames (every `DemoConfig.frame_stride`-th row and column). clcot_kit.demos.collect runs
it over every raw episode; a teleop recording replays through it with `ReplayAgent`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clcot_kit.core.config import Preset
from clcot_kit.core.manifest import file_sha256
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.files import save_frames
from clcot_kit.demos.oracle import ShortestPathOracle
from clcot_kit.demos.record import Demo
from clcot_kit.demos.searcher import HumanLikeSearcher
from clcot_kit.sim.camera import visible_fraction
from clcot_kit.sim.env import ObjectNavEnv

DEMONSTRATORS = ("human_like", "oracle")
"""The demonstrators a `DemoTask` may name (`make_demonstrator`)."""


def make_demonstrator(name: str, preset: Preset) -> HumanLikeSearcher | ShortestPathOracle:
    """A new demonstrator `name` for `preset`: the human-like searcher with `preset.searcher`, or
    the oracle, both seeded with the preset's seed."""
    if name == "human_like":
        return HumanLikeSearcher(preset.searcher, seed=preset.seed)
    if name == "oracle":
        return ShortestPathOracle(seed=preset.seed)
    raise ValueError(f"unknown demonstrator {name!r}; allowed values: {', '.join(DEMONSTRATORS)}")


@dataclass(frozen=True)
class DemoTask:
    """One demonstration to collect."""

    demo_id: str
    split: str
    episode: EpisodeRecord
    demonstrator: str
    """One of DEMONSTRATORS (or, for a replayed recording, the recording's agent name)."""
    planted: tuple[str, ...] = ()
    """Defects planted in the episode on purpose (documentation; cleaning never reads it)."""


_ENVS: dict[tuple, ObjectNavEnv] = {}  # per process: one env per preset


class ReplayAgent:
    """Plays back recorded actions (a teleop session) so they become a demonstration."""

    def __init__(self, actions: list[int], name: str = "teleop") -> None:
        self.actions, self.name = list(actions), name

    def config_dict(self) -> dict:
        return {"replayed_actions": len(self.actions)}

    def reset(self, episode: EpisodeRecord, env: ObjectNavEnv) -> None:
        self.step = 0

    def act(self, obs: dict, info: dict) -> int:
        if self.step >= len(self.actions):
            raise ValueError(
                f"the recording has {len(self.actions)} actions but its episode is not over; "
                "record until stop or the step limit"
            )
        self.step += 1
        return self.actions[self.step - 1]


def run_demo(
    preset: Preset,
    task: DemoTask,
    frames_path: Path | None,
    agent=None,
    max_steps: int | None = None,
) -> Demo:
    """Run one demonstration to the end; save its frames to `frames_path` (if given). `agent`
    defaults to `make_demonstrator(task.demonstrator, preset)`; `max_steps` to the preset's
    `demos.raw_max_steps`."""
    key = (preset, max_steps or preset.demos.raw_max_steps)
    if key not in _ENVS:
        _ENVS[key] = ObjectNavEnv(preset=preset, max_steps=key[1])
    env = _ENVS[key]
    agent = agent or make_demonstrator(task.demonstrator, preset)
    obs, info = env.reset(options={"episode": task.episode, "check_start": not task.planted})
    agent.reset(task.episode, env)
    stride = preset.demos.frame_stride
    targets = [b.box_id + 1 for b in env.world.targets(task.episode.object_category)]
    rgb, depth, visible, would = [], [], [], []

    def record() -> None:
        rgb.append(env.frame.rgb[::stride, ::stride].copy())
        depth.append(env.frame.depth[::stride, ::stride].copy())
        visible.append(round(visible_fraction(env.frame, targets), 5))
        would.append(bool(env.would_succeed()))

    record()
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        record()
        done = terminated or truncated
    frames = None
    if frames_path is not None:
        save_frames(frames_path, np.stack(rgb), np.stack(depth))
        frames = {
            "file": "",
            "count": len(rgb),
            "height": rgb[0].shape[0],
            "width": rgb[0].shape[1],
            "sha256": file_sha256(frames_path),  # so a resume or a reader can tell damage
        }
    trajectory = env.trajectory
    return Demo(
        demo_id=task.demo_id,
        split=task.split,
        episode=task.episode,
        demonstrator=task.demonstrator,
        demonstrator_config=agent.config_dict(),
        seed=preset.seed,
        actions=list(trajectory.actions),
        poses=[tuple(round(v, 5) for v in p) for p in trajectory.poses],
        distances=[round(d, 4) if math.isfinite(d) else math.inf for d in trajectory.distances],
        target_visible=visible,
        success_if_stop=would,
        outcome=_rounded(trajectory.outcome),
        frames=frames,
        planted=list(task.planted),
    )


def _rounded(outcome: dict) -> dict:
    # rounded so the JSON text does not depend on the last bits of float arithmetic
    return {
        k: (round(v, 5) if isinstance(v, float) and math.isfinite(v) else v)
        for k, v in outcome.items()
    }
