"""The demonstration record: round trips and field-by-field errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.files import save_frames
from clcot_kit.demos.record import Demo


def make_demo(k: int = 0, n_steps: int = 3, frames: dict | None = None) -> Demo:
    """A synthetic demo whose start cannot reach the goal at first (an inf distance)."""
    episode = EpisodeRecord(
        episode_id=f"train_house_003_{k:04d}",
        preset="tiny",
        scene_id="house_003",
        object_category="bed",
        start_position=(1.5, 2.25),
        start_heading=0.5,
        geodesic_distance=-1.0,
    )
    n = n_steps + 1
    return Demo(
        demo_id=f"train_house_003_{k:04d}",
        split="train",
        episode=episode,
        demonstrator="human_like",
        demonstrator_config={"curiosity": 0.3, "rooms": ["bedroom"]},
        seed=k,
        actions=[1] * (n_steps - 1) + [0],
        poses=[(1.5 + 0.25 * i, 2.25, 0.5, 0.0) for i in range(n)],
        distances=[math.inf] + [0.25 * (n - i) for i in range(1, n)],
        target_visible=[0.0] * (n - 1) + [0.125],
        success_if_stop=[False] * (n - 1) + [True],
        outcome={
            "success": True,
            "spl": 0.5,
            "soft_spl": 0.75,
            "distance_to_goal": 0.1,
            "path_length": 0.25 * (n_steps - 1),
            "collisions": 0,
            "steps": n_steps,
        },
        frames=frames,
        planted=["unreachable_start"],
    )


def frame_arrays(seed: int = 0, t: int = 4) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, size=(t, 8, 10, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 5.0, size=(t, 8, 10)).astype(np.float32)
    return rgb, depth


def write_demo_with_frames(root, k: int) -> Demo:
    rel = f"frames/train/demo_{k}.npz"
    save_frames(root / rel, *frame_arrays(seed=k))
    return make_demo(k, frames={"file": rel, "count": 4, "height": 8, "width": 10})


# ---- records -----------------------------------------------------------------------------------
def test_json_round_trip_keeps_inf_as_null():
    demo = make_demo()
    line = demo.to_json_line()
    d = json.loads(line)
    assert d["distances"][0] is None and d["schema_version"] == 1
    config = demo.demonstrator_config
    assert d["demonstrator"] == {"name": "human_like", "config": config, "seed": 0}
    assert list(d) == sorted(d)
    back = Demo.from_dict(d)
    assert back == demo
    assert back.distances[0] == math.inf
    assert (back.n_steps, back.success) == (3, True)
    assert (back.category, back.scene_id) == ("bed", "house_003")
    traj = back.to_trajectory()
    assert traj.agent == "human_like" and traj.actions == [1, 1, 0] and len(traj.poses) == 4


def test_unreachable_outcome_distance_round_trips():
    demo = make_demo()
    demo.outcome["distance_to_goal"] = math.inf
    d = json.loads(demo.to_json_line())
    assert d["outcome"]["distance_to_goal"] is None
    assert Demo.from_dict(d).outcome["distance_to_goal"] == math.inf


@pytest.mark.parametrize(
    "change, message",
    [
        ({"actions": [1, 7, 0]}, r"field 'actions' has \[7\]; allowed values are 0-5"),
        ({"split": "test"}, r"field 'split' has 'test'; allowed values are"),
        (
            {"poses": [[0, 0, 0, 0]] * 3},
            r"field 'poses' has 3 entries; expected len\(actions\) \+ 1 = 4",
        ),
        ({"target_visible": [0, 0, 0, 1.5]}, r"field 'target_visible\[3\]' has 1.5"),
        ({"success_if_stop": [0, 0, 0, 1]}, r"field 'success_if_stop\[0\]'"),
        ({"schema_version": 2}, r"field 'schema_version' has 2; supported: 1"),
        ({"demo_id": ""}, r"field 'demo_id'"),
        ({"frames": {"file": "x.npz"}}, r"field 'frames'"),
        ({"planted": "unreachable_start"}, r"field 'planted'"),
    ],
)
def test_bad_fields_are_named(change, message):
    d = {**make_demo().to_dict(), **change}
    with pytest.raises(ValueError, match=r"^demos.jsonl:12: " + message):
        Demo.from_dict(d, where="demos.jsonl:12")


def test_bad_nested_fields_are_named():
    d = make_demo().to_dict()
    d["outcome"]["spl"] = float("nan")
    with pytest.raises(ValueError, match=r"f:3: field 'outcome.spl' has nan"):
        Demo.from_dict(d, where="f:3")
    d = make_demo().to_dict()
    d["episode"]["scene_id"] = 7
    with pytest.raises(ValueError, match=r"f:3: field 'episode'.*'scene_id'"):
        Demo.from_dict(d, where="f:3")
    d = make_demo().to_dict()
    del d["outcome"]
    with pytest.raises(ValueError, match=r"f:3: missing field\(s\) \['outcome'\]"):
        Demo.from_dict(d, where="f:3")


def test_nan_is_refused_on_write():
    demo = make_demo()
    demo.target_visible[0] = float("nan")
    with pytest.raises(ValueError):
        demo.to_json_line()


# ---- frames ------------------------------------------------------------------------------------
