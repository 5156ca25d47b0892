from __future__ import annotations

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.sim.env import MOVE_FORWARD, TURN_LEFT
from clcot_kit.sim.widgets import EpisodePlayer, Teleop, png_bytes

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


def test_key_map_covers_every_action_once():
    from clcot_kit.sim.widgets import KEYS, key_map

    rows = key_map()
    assert [a for _, a, _ in rows] == list(range(len(ck.ACTION_NAMES)))
    assert {k: a for k, a, _ in rows} == KEYS
    assert ("w", 1, "move_forward") in rows and ("x", 0, "stop") in rows


def test_teleop_buttons_name_their_keys_and_legend_lists_the_house():
    from clcot_kit.sim.widgets import legend_html

    env = ck.ObjectNavEnv(preset=TINY, split="val")
    teleop = Teleop(env, seed=0)
    panel = teleop.widget()
    buttons = [b.description for b in panel.children[0].children]
    assert buttons[:2] == ["stop [x]", "move_forward [w]"] and len(buttons) == 6
    legend = panel.children[-1].value
    assert legend == legend_html(env.world.scene)
    present = env.world.scene.categories_present()
    for name in present:
        assert f"</span>{name}" in legend
    assert legend.count("<span") == len(present)


def test_filmstrip_has_titled_columns_depth_scale_and_legend(tmp_path):
    import matplotlib

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    from clcot_kit.sim.widgets import FILMSTRIP_COLUMNS

    env = ck.ObjectNavEnv(preset=TINY, split="val")
    teleop = Teleop(env, seed=1)
    for action in [1, 2, 1, 5]:
        teleop.press(action)
    player = EpisodePlayer(teleop.save(tmp_path / "t.json"))
    fig = player.filmstrip(3)  # steps 0, 2, 4
    assert len(fig.axes) == 3 * 3 + 1  # three rows of RGB | depth | map, one depth colour bar
    assert tuple(ax.get_title() for ax in fig.axes[:3]) == FILMSTRIP_COLUMNS
    assert [fig.axes[3 * r].get_ylabel() for r in range(3)] == [
        "step 0\n(start)",
        "step 2\n(turn_left)",
        "step 4\n(look_down)",
    ]
    assert fig.axes[-1].get_ylabel() == "depth (m)"
    assert fig.axes[1].images[0].get_clim() == (TINY.camera.min_depth, TINY.camera.max_depth)
    names = [t.get_text() for t in fig.legends[0].get_texts()]
    assert sorted(names) == player.world.scene.categories_present()
    with pytest.raises(ValueError, match="out of range"):
        player.filmstrip([0, 5])
    plt.close("all")
