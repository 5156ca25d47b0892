"""Closed-loop behaviour (issue 12, §0): the truth replayed beside what a policy did.

The oracle stops where a stop wins, so at its last step the replay must say the target is in
view and a stop would win, and its behaviour must count that stop as a right one. An agent that
walks into a wall must show its blocked forward moves. P1's answers are matched to the target by
name, in either spelling.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.actions import MOVE_FORWARD, STOP
from clcot_kit.demos.oracle import ShortestPathOracle
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.world import sample_episodes
from clcot_kit.training.behaviour import behaviour, names_target, replay_truth
from clcot_kit.training.plots import plot_behaviour

PRESET = ck.get_preset("tiny")


def _play(agent_act, episode, reset=None):
    env = ObjectNavEnv(PRESET, split="val")
    obs, info = env.reset(options={"episode": episode})
    if reset is not None:
        reset(episode, env)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent_act(obs, info))
        done = terminated or truncated
    return env.trajectory


@pytest.fixture(scope="module")
def oracle_runs():
    episodes = sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"], 2, 0, prefix="b_")
    runs = []
    for episode in episodes:
        oracle = ShortestPathOracle()
        runs.append(_play(oracle.act, episode, oracle.reset))
    return runs


def test_the_oracle_stops_where_the_replay_says_a_stop_wins(oracle_runs):
    for trajectory in oracle_runs:
        assert trajectory.outcome["success"] and trajectory.actions[-1] == STOP
        truth = replay_truth(PRESET, trajectory)
        assert len(truth.in_view) == len(trajectory.actions)
        assert truth.stop_wins[-1] and truth.in_view[-1]
    report = behaviour(PRESET, oracle_runs)
    assert report["stop chosen where it would have won"] > 0
    assert report["stop chosen elsewhere (a wrong stop)"] == 0.0
    assert report["episodes where a stop would have won at some step"] == 1.0
    assert sum(v for k, v in report.items() if k.startswith("action share")) == pytest.approx(1)
    fig = plot_behaviour({"oracle": report, "again": report})
    bars = [len(ax.patches) for ax in fig.axes]
    assert bars == [2 * 6, 2 * (len(report) - 6)]  # six actions; the rest, per policy


def test_walking_into_a_wall_shows_blocked_forward_moves(oracle_runs):
    episode = oracle_runs[0].episode
    walker = _play(lambda obs, info: MOVE_FORWARD, episode)
    truth = replay_truth(PRESET, walker)
    assert not truth.moved.all() and truth.moved[0]  # it moves, then hits something
    share = behaviour(PRESET, [walker])["move_forward that did not move (blocked)"]
    assert share == pytest.approx(float(np.mean(~truth.moved)))


def test_recognition_reads_the_first_answer(oracle_runs):
    trajectory = oracle_runs[0]
    target = trajectory.episode.object_category
    said = [f"I see a {target.replace('_', ' ')}.", "I see no objects, only floor and walls."]
    decisions = [
        SimpleNamespace(conversation=[{}, {"value": said[i % 2]}])
        for i in range(len(trajectory.actions))
    ]
    truth = replay_truth(PRESET, trajectory)
    report = behaviour(PRESET, [trajectory], [decisions])
    named = np.arange(len(decisions)) % 2 == 0
    assert report["P1 names the target: when in view (recall)"] == pytest.approx(
        named[truth.in_view].mean()
    )
    assert names_target("a chest of drawers", "chest_of_drawers")
    assert names_target("the chest_of_drawers", "chest_of_drawers")
    assert not names_target("a sofabed", "sofa")
