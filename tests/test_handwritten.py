"""The hand-written observation-only yardstick (clcot_kit.training.handwritten) on `tiny`."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clcot_kit.core.config import get_preset
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.sim.agents import RandomAgent, run_episode
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.house import scene_ids
from clcot_kit.sim.world import get_world, sample_episodes
from clcot_kit.training.handwritten import HandwrittenPolicy, look_group, revote

OBS_KEYS = {"rgb", "depth", "gps", "compass", "objectgoal"}


@pytest.fixture(scope="module")
def preset():
    return get_preset("tiny")


class RecordingObs(dict):
    """An observation that notes which keys are read."""

    def __init__(self, obs: dict, seen: set) -> None:
        super().__init__(obs)
        self.seen = seen

    def __getitem__(self, key):
        self.seen.add(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        self.seen.add(key)
        return super().get(key, default)


class ForbiddenInfo(dict):
    """An `info` that fails the test on any read."""

    def __getitem__(self, key):
        raise AssertionError(f"the policy read info[{key!r}]")

    def get(self, key, default=None):
        raise AssertionError(f"the policy read info.get({key!r})")

    def __contains__(self, key):
        raise AssertionError(f"the policy asked {key!r} in info")

    def __iter__(self):
        raise AssertionError("the policy iterated over info")


def run(env, policy, episode, steps: int, seen: set | None = None) -> list[int]:
    obs, _ = env.reset(options={"episode": episode})
    policy.reset(episode)
    actions = []
    for _ in range(steps):
        wrapped = RecordingObs(obs, seen) if seen is not None else obs
        actions.append(policy.act(wrapped, ForbiddenInfo()))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        if terminated or truncated:
            break
    return actions


def in_view_episode(preset) -> EpisodeRecord:
    """A start 0.8-1.4 m from a table, facing it with a clear line (truth used by the test only)."""
    for scene_id in scene_ids(preset.splits)["train"]:
        world = get_world(scene_id, preset)
        for box in world.targets("table"):
            cells = np.argwhere(
                world.navgrid.view_cells((box.x0, box.y0, box.x1, box.y1), 1.4)
                & ~world.navgrid.view_cells((box.x0, box.y0, box.x1, box.y1), 0.8)
            )
            for row, col in cells[:: max(1, len(cells) // 20)]:
                x, y = world.navgrid.cell_to_world(int(row), int(col))
                d0 = world.distance_to_goal("table", x, y)
                if not (world.physics.is_free(x, y) and 0.3 < d0 < 2.0):
                    continue
                cx, cy = box.center
                return EpisodeRecord(
                    "in_view", preset.name, scene_id, "table", (round(x, 4), round(y, 4)),
                    round(math.atan2(cy - y, cx - x), 4), round(d0, 4),
                )  # fmt: skip
    pytest.skip("no tiny house has a table with a clear start beside it")


def test_reads_only_observation_keys(preset):
    episode = sample_episodes(preset, scene_ids(preset.splits)["val"], 1, seed=0)[0]
    seen: set = set()
    run(ObjectNavEnv(preset, split="val"), HandwrittenPolicy(preset), episode, 20, seen)
    assert seen <= OBS_KEYS
    assert {"depth", "gps", "compass", "objectgoal"} <= seen


def test_map_matches_the_house(preset):
    """Obstacle cells mapped from depth + gps/compass lie on real walls or furniture."""
    episode = sample_episodes(preset, scene_ids(preset.splits)["val"], 1, seed=1)[0]
    env, policy = ObjectNavEnv(preset, split="val"), HandwrittenPolicy(preset)
    run(env, policy, episode, 12)  # the opening look-around
    rows, cols = np.nonzero(policy.map.hits > 0)
    assert len(rows) > 50 and policy.map.free.sum() > 200
    mx, my = policy.map.centre(rows, cols)
    (x0, y0), h0 = episode.start_position, episode.start_heading
    wx = x0 + mx * math.cos(h0) - my * math.sin(h0)  # map (forward, left) -> world
    wy = y0 + mx * math.sin(h0) + my * math.cos(h0)
    grid = env.world.navgrid
    r = np.clip(np.floor((wy - grid.origin[1]) / grid.cell).astype(int), 0, grid.shape[0] - 1)
    c = np.clip(np.floor((wx - grid.origin[0]) / grid.cell).astype(int), 0, grid.shape[1] - 1)
    near_obstacle = grid.clearance[r, c] < 0.15 + grid.cell
    outside = ~grid.inside[r, c]  # walls are outside every room's rectangle
    assert (near_obstacle | outside).mean() > 0.9


def test_stops_beside_a_target_in_view(preset):
    episode = in_view_episode(preset)
    env = ObjectNavEnv(preset, scenes=[episode.scene_id])
    actions = run(env, HandwrittenPolicy(preset), episode, 80)
    assert actions[-1] == 0, "it never called stop"
    assert env.succeeded


def test_same_episode_same_actions(preset):
    episode = sample_episodes(preset, scene_ids(preset.splits)["val"], 1, seed=2)[0]
    env = ObjectNavEnv(preset, split="val")
    first = run(env, HandwrittenPolicy(preset), episode, 40)
    second = run(env, HandwrittenPolicy(preset), episode, 40)
    assert first == second


def test_beats_the_random_agent(preset):
    episodes = sample_episodes(preset, scene_ids(preset.splits)["val"], 2, seed=3)
    env = ObjectNavEnv(preset, split="val", max_steps=100)
    ours = [run_episode(env, HandwrittenPolicy(preset), e).outcome for e in episodes]
    rand = [run_episode(env, RandomAgent(), e).outcome for e in episodes]
    assert sum(o["success"] for o in ours) > sum(o["success"] for o in rand)
    assert np.mean([o["soft_spl"] for o in ours]) > np.mean([o["soft_spl"] for o in rand])


def test_revote_tells_look_alikes_by_size():
    """The lookup calls every upholstered thing a chair; height and width decide."""
    assert set(look_group("sofa")) == {"chair", "sofa", "stool", "seating"}
    cut = {"cut_top": False, "cut_bottom": False, "cut_side": False}
    assert revote("chair", {**cut, "top": 0.85, "bottom": 0.0, "extent": 2.0}) == "sofa"
    assert revote("chair", {**cut, "top": 0.6, "bottom": 0.0, "extent": 0.45}) == "stool"
    assert revote("chair", {**cut, "top": 0.95, "bottom": 0.0, "extent": 0.6}) == "chair"
