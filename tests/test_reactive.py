"""The reactive demonstrator (issue 12, §0's second route) and its study table.

Its action must follow from what a policy sees: the frame, whether the last step was blocked, the
last actions and its seeded coin. So: the same episode gives the same actions; it finds targets on
tiny; it stops only with the target in view; two agents that see the same observation with the
same past choose alike; the table's rows are the steps played, each labelled with the action
chosen on that row's frame.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.actions import STOP
from clcot_kit.demos.reactive import ReactiveDemonstrator
from clcot_kit.sim.camera import visible_fraction
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.world import sample_episodes
from clcot_kit.training import learnability as lb
from clcot_kit.training import learnability_models as lm
from clcot_kit.training import reactive_study as rs

PRESET = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def episodes():
    return sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"], 3, 0, prefix="r_")


@pytest.fixture(scope="module")
def played(episodes):
    return rs.play(PRESET, episodes, "val", size=16, progress=False)


def test_the_same_episode_gives_the_same_actions(episodes, played):
    _, actions, records = rs.play(PRESET, episodes[:2], "val", size=16, progress=False)
    assert actions == played[1][:2]
    assert [r["success"] for r in records] == [r["success"] for r in played[2][:2]]


def test_it_finds_targets_and_stops_only_with_the_target_in_view(episodes, played):
    _, actions, records = played
    assert sum(r["success"] for r in records) >= 1
    env = ObjectNavEnv(PRESET, split="val")
    for episode, acts in zip(episodes, actions, strict=True):
        if acts[-1] != STOP:
            continue
        env.reset(options={"episode": episode})
        for a in acts:
            env.step(a)
        targets = [b.box_id + 1 for b in env.world.targets(episode.object_category)]
        assert visible_fraction(env.frame, targets) >= PRESET.task.min_visible_fraction / 2


def test_same_observation_and_past_give_the_same_action(episodes):
    """The decision reads the observation, its past actions and its coin: two agents fed the
    same steps agree at every step (nothing else, e.g. a clock, enters)."""
    env = ObjectNavEnv(PRESET, split="val")
    a, b = ReactiveDemonstrator(), ReactiveDemonstrator()
    obs, info = env.reset(options={"episode": episodes[0]})
    a.reset(episodes[0], env)
    b.reset(episodes[0], env)
    for _ in range(60):
        first, second = a.act(obs, info), b.act(obs, info)
        assert first == second
        obs, _, terminated, truncated, info = env.step(first)
        if terminated or truncated:
            break


def test_the_table_rows_are_the_steps_played(episodes, played):
    frames, actions, _ = played
    table = rs.teacher_table(episodes, frames, actions)
    assert len(table) == sum(len(a) for a in actions)
    assert table.frames.shape == (len(table) + 1, 3, 16, 16)
    second = len(actions[0])  # the first row of episode 2
    assert table.labels[second] == actions[1][0]
    assert table.frame_index[second, 0] == second
    assert (table.frame_index[second, 1:] == len(table)).all()  # the pad row before the start
    assert table.prev_actions[second + 1, 0] == actions[1][0]
    assert table.prev_actions[second, 0] == lb.NONE
    np.testing.assert_array_equal(table.frames[second], frames[1][0])


def test_stop_weight_makes_a_rare_uncertain_stop_predicted():
    """Where stop is the label 30% of the time (after action 3), plain cross-entropy predicts
    forward there; a stop weight of 10 makes stop the better guess, and the model follows."""
    rng = np.random.default_rng(0)
    n = 800
    prev = rng.integers(0, 4, (n, lb.K_MAX))
    labels = np.where((prev[:, 0] == 3) & (rng.random(n) < 0.3), STOP, 1)
    frames = np.zeros((n + 1, 3, 8, 8), np.uint8)
    table = lb.StudyTable(
        frames=frames, frame_index=np.full((n, lb.K_MAX + 1), n), prev_actions=prev,
        targets=np.zeros(n, np.int64), labels=labels,
        scenes=np.array(["house_000"] * n, dtype=object),
        demo_ids=np.array([f"d{i // 20}" for i in range(n)], dtype=object),
        steps=np.arange(n) % 20, chain=[[] for _ in range(n)], vocab=[],
    )  # fmt: skip
    inputs, rows = lm.InputSet("+actions", k_actions=1, frame=False), np.arange(n)
    fast = lm.TrainConfig(epochs=12, lr=1e-2)
    after_3 = rows[prev[:, 0] == 3]
    plain = lm.predict(lm.fit(table, rows, inputs, fast), table, after_3).argmax(1)
    weighted = lm.fit(table, rows, inputs, replace(fast, stop_weight=10.0))
    assert (plain == STOP).mean() == 0.0
    assert (lm.predict(weighted, table, after_3).argmax(1) == STOP).mean() == 1.0
