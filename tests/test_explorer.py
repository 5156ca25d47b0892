"""The frontier explorer: perfect recognition, nearest frontier or prior-scored, deterministic."""

from __future__ import annotations

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.config_demos import ExplorerConfig
from clcot_kit.demos.explorer import FrontierExplorer
from clcot_kit.demos.frontier_choice import target_probability
from clcot_kit.sim.agents import run_episode
from clcot_kit.sim.world import sample_episodes

PRESET = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def episodes():
    return sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"], 3, 0, prefix="t_")


@pytest.fixture(scope="module")
def env():
    return ck.ObjectNavEnv(preset=PRESET, split="val")


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="ExplorerConfig.prior = 'flat'.*layout \\| none"):
        ExplorerConfig(prior="flat")
    with pytest.raises(ValueError, match="replan_every"):
        ExplorerConfig(replan_every=0)
    with pytest.raises(ValueError, match="semantic_weight"):
        ExplorerConfig(semantic_weight=-1.0)


def test_reset_without_env_is_explained(episodes):
    with pytest.raises(ValueError, match="needs an env"):
        FrontierExplorer().reset(episodes[0])


@pytest.mark.parametrize("prior", ["layout", "none"])
def test_runs_through_run_episode_and_is_deterministic(env, episodes, prior):
    explorer = FrontierExplorer(ExplorerConfig(prior=prior), env=env)
    first = [run_episode(env, explorer, ep) for ep in episodes]
    again = [run_episode(env, explorer, ep) for ep in episodes]
    assert [t.actions for t in first] == [t.actions for t in again]
    assert all(t.agent == f"explorer_{prior}" for t in first)
    # perfect recognition and no detours: it finds the target in these small houses
    assert sum(bool(t.outcome["success"]) for t in first) >= 2


def test_opening_look_around_is_a_full_turn(env, episodes):
    explorer = FrontierExplorer(env=env)
    trajectory = run_episode(env, explorer, episodes[0])
    turns = round(360 / PRESET.agent.turn_angle)
    assert trajectory.actions[:turns] == [ck.core.actions.TURN_LEFT] * turns


def test_cost_is_path_without_prior_and_prior_weighted_with_it(env, episodes):
    layout = FrontierExplorer(ExplorerConfig(prior="layout", semantic_weight=10.0), env=env)
    nearest = FrontierExplorer(ExplorerConfig(prior="none"), env=env)
    env.reset(options={"episode": episodes[0]})
    for agent in (layout, nearest):
        agent.reset(episodes[0])
        agent.map.update(env.frame, env.pose)
    frontier = nearest.map.frontiers(1)[0]
    from_here = np.zeros(env.world.navgrid.shape)
    from_here[frontier.cells[:, 0], frontier.cells[:, 1]] = 3.0
    assert nearest._cost(frontier, from_here) == 3.0
    room = env.world.scene.rooms[frontier.room_id]
    known = room.room_type if room.room_type != ck.core.config.HALLWAY else None
    p = target_probability(known, episodes[0].object_category)
    assert layout._cost(frontier, from_here) == pytest.approx(3.0 + 10.0 * (1.0 - p))
