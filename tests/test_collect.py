"""Raw collection: planted defects, per-step flags, parallel = serial, resume after a crash."""

from __future__ import annotations

import math
from dataclasses import asdict, replace

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.demos.collect import (
    add_demos,
    collect_file,
    demo_from_trajectory,
    raw_tasks,
    run_demo,
    task_outcome,
)
from clcot_kit.demos.files import DemoSet, load_frames
from clcot_kit.demos.rollout import make_demonstrator
from clcot_kit.sim.widgets import Teleop

PRESET = ck.get_preset("tiny")


def _bytes(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*.*"))}


def test_workers_and_resume_give_identical_files(tmp_path):
    human, _ = raw_tasks(PRESET, "val")
    serial = tmp_path / "serial" / "val.jsonl"
    assert collect_file(PRESET, human, serial, "serial", workers=1) == len(human)
    # a crash: the first four demos landed, the fifth's line was cut off mid-write
    resumed = tmp_path / "resumed" / "val.jsonl"
    collect_file(PRESET, human[:4], resumed, "first part", workers=1)
    fifth = serial.read_text().splitlines()[4]
    with open(resumed, "a") as f:
        f.write(fifth[: len(fifth) // 2])
    with pytest.warns(UserWarning, match="removed a partial line"):
        assert collect_file(PRESET, human, resumed, "resumed", workers=2) == len(human) - 4
    assert _bytes(serial.parent) == _bytes(resumed.parent)
    assert collect_file(PRESET, human, resumed, "again", workers=1) == 0  # nothing left to do


def test_planted_starts_are_really_bad_and_the_searcher_gives_up():
    preset = replace(PRESET, demos=replace(PRESET.demos, bad_start_rate=1.0))
    human, oracle = raw_tasks(preset, "val")
    kinds = [t.planted for t in human]
    assert ("non_navigable_start",) in kinds and ("unreachable_start",) in kinds
    assert oracle == []  # the oracle only runs valid starts
    for task in human:
        world = ck.get_world(task.episode.scene_id, preset)
        x, y = task.episode.start_position
        assert not world.physics.is_free(x, y)
        if task.planted == ("unreachable_start",):
            assert math.isinf(world.distance_to_goal(task.episode.object_category, x, y))
            assert task.episode.geodesic_distance == -1.0

    def far_from_targets(task) -> bool:  # a start planted beside a target could stop and succeed
        world = ck.get_world(task.episode.scene_id, preset)
        return world.edge_distance(task.episode.object_category, *task.episode.start_position) > 1

    task = next(t for t in human if t.planted == ("unreachable_start",) and far_from_targets(t))
    demo = run_demo(preset, task, frames_path=None)
    assert not demo.success and demo.n_steps < 100 and math.isinf(demo.distances[0])
    again = ck.Demo.from_dict(demo.to_dict())  # inf survives JSON as null
    assert math.isinf(again.distances[-1]) and again.planted == ["unreachable_start"]


def test_demo_records_flags_and_frames(tmp_path):
    _, oracle = raw_tasks(PRESET, "train")
    demo = run_demo(PRESET, oracle[0], frames_path=tmp_path / "f.npz")
    n = len(demo.poses)
    assert n == len(demo.actions) + 1 == len(demo.target_visible) == len(demo.success_if_stop)
    assert demo.success and demo.success_if_stop[-1] and not demo.success_if_stop[0]
    assert demo.target_visible[-1] >= PRESET.task.min_visible_fraction
    rgb, depth = load_frames(tmp_path / "f.npz")
    assert (
        rgb.shape == (n, PRESET.camera.height, PRESET.camera.width, 3)
        and depth.shape == rgb.shape[:3]
    )
    assert demo.demonstrator_config == make_demonstrator("oracle", PRESET).config_dict()


def test_task_rules_count_a_late_success_as_a_failure():
    _, oracle = raw_tasks(PRESET, "val")
    demo = run_demo(PRESET, oracle[0], frames_path=None)
    assert task_outcome(demo, max_steps=demo.n_steps)["success"]
    late = task_outcome(demo, max_steps=demo.n_steps - 1)
    assert not late["success"] and late["spl"] == 0.0


def test_teleop_recording_becomes_a_demo(tmp_path):
    env = ck.ObjectNavEnv(preset=PRESET, split="val", max_steps=PRESET.demos.raw_max_steps)
    pad = Teleop(env, seed=4)
    for action in (2, 2, 1, 1, 3, 1, 0):
        pad.press(action)
    recording = ck.Trajectory.load(pad.save(tmp_path / "me.json"))
    demo = demo_from_trajectory(recording, PRESET, "me_001", tmp_path / "teleop" / "frames")
    assert demo.split == "teleop" and demo.actions == [2, 2, 1, 1, 3, 1, 0]
    path = add_demos(tmp_path / "teleop" / "mine.jsonl", [demo])
    ds = DemoSet(path)
    assert ds.ids() == ["me_001"]
    rgb, _ = ds.frames(0)
    assert len(rgb) == 8 and np.array_equal(ds[0].poses, demo.poses)


def test_replay_that_does_not_reproduce_the_recording_is_refused(tmp_path):
    env = ck.ObjectNavEnv(preset=PRESET, split="val", max_steps=PRESET.demos.raw_max_steps)
    pad = Teleop(env, seed=4)
    pad.press(1)
    pad.press(0)  # stop: the episode is over
    recording = ck.Trajectory.load(pad.save(tmp_path / "short.json"))
    recording.actions = [1, 0, 1]  # edited by hand: actions after the stop cannot replay
    with pytest.raises(ValueError, match="did not reproduce"):
        demo_from_trajectory(recording, PRESET, "short", tmp_path / "frames")


def test_resuming_a_file_of_other_episodes_is_refused(tmp_path):
    human, _ = raw_tasks(PRESET, "val")
    jsonl = tmp_path / "val.jsonl"
    collect_file(PRESET, human[:2], jsonl, "first", workers=1)
    other = ck.get_preset("tiny", seed=5)
    with pytest.raises(ValueError, match="another episode"):
        collect_file(other, raw_tasks(other, "val")[0], jsonl, "other seed", workers=1)


def _tiny_demos_preset():
    """Tiny with one demo per scene and one worker: a demos stage in a few seconds."""
    return replace(
        PRESET, demos=replace(PRESET.demos, train_per_scene=1, val_per_scene=1, workers=1)
    )


def _interrupt_after(monkeypatch, n: int, label: str = "demos: line appended") -> None:
    """Ctrl-C at the n-th fault point `label` (what CLCOT_FAULT=demos:<k>:INT does)."""
    calls = []

    def point(name):
        calls.append(name)
        if calls.count(label) == n:
            raise KeyboardInterrupt

    monkeypatch.setattr(ck.core.faults, "point", point)


def test_teleop_cut_off_by_its_step_limit_still_converts(tmp_path):
    env = ck.ObjectNavEnv(preset=PRESET, split="val", max_steps=5)
    pad = Teleop(env, seed=4)
    for action in (2, 1, 1, 3, 1):  # the fifth action ends the episode by the limit, no stop
        pad.press(action)
    recording = ck.Trajectory.load(pad.save(tmp_path / "cut.json"))
    demo = demo_from_trajectory(recording, PRESET, "cut", tmp_path / "frames")
    assert demo.actions == [2, 1, 1, 3, 1] and not demo.success


def test_a_failing_worker_names_its_demo(tmp_path, monkeypatch):
    human, _ = raw_tasks(PRESET, "val")

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(ck.demos.collect, "run_demo", broken)
    with pytest.raises(ValueError, match=f"demo {human[0].demo_id} .*boom"):
        collect_file(PRESET, human[:2], tmp_path / "val.jsonl", "broken", workers=1)


def test_the_presets_searcher_config_makes_and_labels_the_demos(tmp_path):
    human, _ = raw_tasks(PRESET, "val")
    careful = replace(PRESET, searcher=replace(PRESET.searcher, look_around_probability=1.0))
    demo = run_demo(careful, human[0], frames_path=None)
    assert demo.demonstrator_config == asdict(careful.searcher)
    assert demo.actions[:12] == [2] * 12  # a full look-around first, as the config says
    jsonl = tmp_path / "val.jsonl"
    collect_file(PRESET, human[:1], jsonl, "default searcher", workers=1)
    with pytest.raises(ValueError, match="demonstrator config"):  # a file of another searcher
        collect_file(careful, human[:2], jsonl, "careful searcher", workers=1)


def test_an_interrupted_collection_resumes_but_not_with_another_searcher(tmp_path, monkeypatch):
    preset = _tiny_demos_preset()
    careful = replace(preset, searcher=replace(preset.searcher, look_around_probability=1.0))
    with monkeypatch.context() as m:
        _interrupt_after(m, 3)
        with pytest.raises(KeyboardInterrupt):
            ck.demos.collect.collect_demos(preset, tmp_path / "tiny")
    staging = tmp_path / "tiny" / "demos" / "raw.staging"
    kept = (staging / "train.jsonl").read_bytes()
    assert kept.count(b"\n") == 3 and not (tmp_path / "tiny" / "demos" / "raw").exists()
    with pytest.raises(ValueError, match=r"searcher.look_around_probability changed \(0.") as err:
        ck.demos.collect.collect_demos(careful, tmp_path / "tiny")
    assert "train: 3 of" in str(err.value) and "--force" in str(err.value)
    assert (staging / "train.jsonl").read_bytes() == kept  # refused: nothing touched
    summary = ck.demos.collect.collect_demos(preset, tmp_path / "tiny")  # the same preset resumes
    assert summary["collected_now"]["train"] == summary["files"]["train"] - 3
    assert not staging.exists() and (tmp_path / "tiny" / "demos" / "raw" / "manifest.json").exists()


def test_an_unknown_demonstrator_is_named():
    with pytest.raises(
        ValueError, match="unknown demonstrator 'robot'; allowed values: human_like"
    ):
        make_demonstrator("robot", PRESET)
