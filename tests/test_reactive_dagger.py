"""DAgger on the reactive demonstrator (issue 12, §0): the shadowing harness and the rounds.

A shadowing demonstrator must say what it would do at the learner's states and nothing else
changes: fed its own actions back, it says them again; told a different action, its next
decision follows the state that action made. Each round adds the learner's steps labelled by the
demonstrator, and the same seed gives the same rounds.
"""

from __future__ import annotations

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD
from clcot_kit.demos.reactive import ReactiveDemonstrator
from clcot_kit.sim.agents import run_episodes
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.world import sample_episodes
from clcot_kit.training import behaviour as bh
from clcot_kit.training import learnability_models as lm
from clcot_kit.training import reactive_dagger as rd
from clcot_kit.training import reactive_study as rs

PRESET = ck.get_preset("tiny")
INPUTS = lm.InputSet("+actions+frames", k_actions=4, k_frames=4)
FAST = lm.TrainConfig(epochs=1)


@pytest.fixture(scope="module")
def episodes():
    return sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"], 2, 0, prefix="d_")


class Replay:
    """A 'learner' that plays a fixed list of actions (then forward)."""

    name = "replay"

    def __init__(self, actions: list[list[int]]) -> None:
        self.lists, self.index = actions, -1

    def reset(self, episode) -> None:
        self.index += 1
        self.queue = list(self.lists[self.index])

    def act(self, obs, info) -> int:
        return self.queue.pop(0) if self.queue else MOVE_FORWARD


def test_shadowing_its_own_actions_changes_nothing(episodes):
    _, actions, records = rs.play(PRESET, episodes, "val", size=16, progress=False)
    shadow = rd.shadow_play(PRESET, episodes, "val", Replay(actions), size=16, progress=False)
    assert shadow.said == actions
    assert shadow.taken == actions
    assert [r["success"] for r in shadow.records] == [r["success"] for r in records]
    assert [f.shape for f in shadow.frames] == [(len(a), 3, 16, 16) for a in actions]


def test_told_a_tilt_it_did_not_choose_it_levels_the_camera(episodes):
    env = ObjectNavEnv(PRESET, split="val")
    teacher = ReactiveDemonstrator()
    obs, info = env.reset(options={"episode": episodes[0]})
    teacher.reset(episodes[0], env)
    proposed = teacher.act(obs, info)
    assert proposed != LOOK_DOWN
    teacher.took(LOOK_DOWN)
    assert teacher.actions == [LOOK_DOWN] and teacher.pitch == -1
    obs, *_ = env.step(LOOK_DOWN)
    assert not np.isin(env.frame.instance, teacher.targets).any()  # so it is exploring
    assert teacher.act(obs, info) == LOOK_UP


def test_the_tilt_it_tracks_is_clamped_as_the_env_clamps_it(episodes):
    env = ObjectNavEnv(PRESET, split="val")
    teacher = ReactiveDemonstrator()
    obs, info = env.reset(options={"episode": episodes[0]})
    teacher.reset(episodes[0], env)
    limit = round(PRESET.agent.max_pitch / PRESET.agent.pitch_step)
    for _ in range(limit + 3):
        teacher.act(obs, info)
        teacher.took(LOOK_UP)
    assert teacher.pitch == limit


def test_blocked_share_from_poses_equals_the_replayed_figure(episodes):
    class Forward:
        name = "forward"

        def reset(self, episode) -> None:
            pass

        def act(self, obs, info) -> int:
            return MOVE_FORWARD

    trajectories = run_episodes(ObjectNavEnv(PRESET, split="val"), Forward(), episodes, False)
    share = rd.blocked_share(trajectories)
    assert share > 0.5  # walking straight, it meets a wall and stays there
    replayed = bh.behaviour(PRESET, trajectories)["move_forward that did not move (blocked)"]
    assert share == pytest.approx(replayed)


def test_rounds_add_the_learners_steps_labelled_by_the_demonstrator(episodes):
    first = rd.dagger(PRESET, episodes, INPUTS, 1, FAST, size=16, progress=False, split="val")
    assert len(first) == 2
    teacher_rows = first[0].rows
    assert first[0].agreement == 1.0
    learner = lm.ClassifierPolicy(first[0].model, "round 0")
    shadow = rd.shadow_play(PRESET, episodes, "val", learner, size=16, progress=False)
    assert first[1].rows == teacher_rows + sum(len(a) for a in shadow.taken)
    table = rs.teacher_table(episodes, shadow.frames, shadow.taken, shadow.said)
    np.testing.assert_array_equal(table.labels, np.concatenate(shadow.said))
    assert table.prev_actions[1, 0] == shadow.taken[0][0]  # the history is what was taken
    agree = np.mean(np.concatenate(shadow.taken) == np.concatenate(shadow.said))
    assert first[1].agreement == pytest.approx(agree)
    again = rd.dagger(PRESET, episodes, INPUTS, 1, FAST, size=16, progress=False, split="val")
    for a, b in zip(first, again, strict=True):
        assert a.rows == b.rows and a.collector_sr == b.collector_sr
        for x, y in zip(a.model.net.parameters(), b.model.net.parameters(), strict=True):
            assert torch_equal(x, y)


def torch_equal(x, y) -> bool:
    return bool((x == y).all())


def test_a_rounds_score_is_its_closed_loop_and_plots(episodes):
    rounds = rd.dagger(PRESET, episodes, INPUTS, 0, FAST, size=16, progress=False, split="val")
    score = rd.score_round(PRESET, rounds[0], episodes, "round 0")
    trajectories = rd.play_learner(PRESET, rounds[0].model, episodes, "round 0")
    steps = [len(t.actions) for t in trajectories]
    assert score.blocked == rd.blocked_share(trajectories)
    assert score.mean_steps == np.mean(steps)
    assert score.stopped == np.mean([s < PRESET.task.max_steps for s in steps])
    assert score.action_shares.sum() == pytest.approx(1.0)
    wins = [t.outcome["success"] for t in trajectories]
    assert score.summary.metrics["success"].mean == pytest.approx(np.mean(wins))
    fig = rd.plot_rounds({"rgb": [score, score]}, ceiling=0.5)
    assert len(fig.axes) == 2
    assert len(fig.axes[1].lines[0].get_xdata()) == 2
