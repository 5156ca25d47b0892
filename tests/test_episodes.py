from __future__ import annotations

import json
from dataclasses import replace

import pytest

from clcot_kit.core.records import EpisodeRecord, Trajectory, load_episodes, save_episodes

RECORD = EpisodeRecord(
    episode_id="val_house_004_0000",
    preset="tiny",
    scene_id="house_004",
    object_category="bed",
    start_position=(1.5, 2.25),
    start_heading=0.5,
    geodesic_distance=3.2,
)


def test_round_trip(tmp_path):
    other = replace(RECORD, episode_id="val_house_004_0001", object_category="sink")
    path = save_episodes(tmp_path / "eps.jsonl", [RECORD, other])
    assert load_episodes(path) == [RECORD, other]
    traj = Trajectory(episode=RECORD, actions=[1, 2], poses=[(0, 0, 0, 0)] * 3, agent="t")
    assert Trajectory.load(traj.save(tmp_path / "t.json")).to_dict() == traj.to_dict()


def test_a_repeated_episode_id_is_refused_and_nothing_written(tmp_path):
    with pytest.raises(
        ValueError, match="eps.jsonl: episode id 'val_house_004_0000' appears twice"
    ):
        save_episodes(tmp_path / "eps.jsonl", [RECORD, RECORD])
    assert not (tmp_path / "eps.jsonl").exists()


def test_malformed_json_names_file_and_line(tmp_path):
    path = tmp_path / "eps.jsonl"
    path.write_text(json.dumps(RECORD.to_dict()) + "\n{not json\n")
    with pytest.raises(ValueError, match=r"eps.jsonl:2: not valid JSON"):
        load_episodes(path)


@pytest.mark.parametrize(
    "change, field",
    [
        ({"start_position": [1.0]}, "start_position"),
        ({"start_heading": "north"}, "start_heading"),
        ({"geodesic_distance": float("nan")}, "geodesic_distance"),
        ({"scene_id": 7}, "scene_id"),
        ({"schema_version": 9}, "schema_version"),
    ],
)
def test_bad_fields_are_named(tmp_path, change, field):
    path = tmp_path / "eps.jsonl"
    path.write_text(json.dumps({**RECORD.to_dict(), **change}) + "\n")
    with pytest.raises(ValueError, match=rf"eps.jsonl:1: field '{field}'"):
        load_episodes(path)


def test_missing_field_is_named(tmp_path):
    d = RECORD.to_dict()
    del d["object_category"]
    with pytest.raises(ValueError, match="missing field.*object_category"):
        EpisodeRecord.from_dict(d)


def test_trajectory_rejects_bad_actions_and_pose_count():
    d = Trajectory(episode=RECORD, actions=[1], poses=[(0, 0, 0, 0)] * 2).to_dict()
    with pytest.raises(ValueError, match="allowed values are 0-5"):
        Trajectory.from_dict({**d, "actions": [9]})
    with pytest.raises(ValueError, match="poses"):
        Trajectory.from_dict({**d, "poses": [[0, 0, 0, 0]]})


def test_atomic_write_leaves_no_temp_files(tmp_path):
    save_episodes(tmp_path / "a.jsonl", [RECORD])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.jsonl"]


@pytest.mark.parametrize(
    "change, field",
    [
        ({"poses": [1, 2]}, "poses"),
        ({"poses": [[0, 0, 0], [0, 0, 0, 0]]}, "poses"),
        ({"distances": ["x"]}, "distances"),
        ({"actions": [True]}, "actions"),
        ({"actions": "11"}, "actions"),
    ],
)
def test_malformed_trajectory_fields_are_named(change, field):
    d = Trajectory(episode=RECORD, actions=[1], poses=[(0, 0, 0, 0)] * 2).to_dict()
    with pytest.raises(ValueError, match=f"field '{field}'"):
        Trajectory.from_dict({**d, **change}, where="t.json")
