from __future__ import annotations

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.env import MOVE_FORWARD, TURN_LEFT
from clcot_kit.widgets import EpisodePlayer, Teleop, png_bytes

TINY = ck.get_preset("tiny")


def test_teleop_records_a_replayable_episode(tmp_path):
    env = ck.ObjectNavEnv(preset=TINY, split="val")
    teleop = Teleop(env, seed=0)
    for action in [MOVE_FORWARD, TURN_LEFT, MOVE_FORWARD, 0]:
        teleop.press(action)
    assert teleop.done
    teleop.press(MOVE_FORWARD)  # ignored after the end
    path = teleop.save(tmp_path / "drive.json")
    saved = ck.Trajectory.load(path)
    assert saved.actions == [1, 2, 1, 0] and saved.agent == "teleop"
    assert len(saved.poses) == 5
    # replaying the saved actions in the env gives the same poses
    env.reset(options={"episode": saved.episode})
    for action in saved.actions:
        env.step(action)
    assert [tuple(p) for p in env.trajectory.poses] == [tuple(p) for p in saved.poses]
    picture = teleop.picture()
    assert picture.dtype == np.uint8 and picture.shape[0] == TINY.camera.height
    assert png_bytes(picture)[:4] == b"\x89PNG"


def test_player_frames_and_range(tmp_path):
    env = ck.ObjectNavEnv(preset=TINY, split="val")
    teleop = Teleop(env, seed=1)
    for action in [1, 1, 3]:
        teleop.press(action)
    player = EpisodePlayer(teleop.save(tmp_path / "t.json"))
    assert len(player) == 4
    first, last = player.frame_at(0), player.frame_at(3)
    assert first.shape == last.shape and not np.array_equal(first, last)
    assert "step 3/3" in player.caption(3)
    with pytest.raises(ValueError, match="out of range"):
        player.frame_at(4)
    player.widget()  # builds without a browser
