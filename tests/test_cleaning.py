"""Cleaning and the Table I analogue, on synthetic demonstrations in real tiny-preset scenes."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

import clcot_kit.demos.cleaning as cleaning
import clcot_kit.demos.table_one as table_module
from clcot_kit.core.config import get_preset
from clcot_kit.core.datasets import DATASETS, dataset
from clcot_kit.core.layout import SEEN_CATEGORIES, UNSEEN_CATEGORIES
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.cleaning import (
    build_datasets,
    clean,
    clean_folder,
    defects,
    run_cleaning,
    scene_type,
)
from clcot_kit.demos.files import DemoSet, save_demos, save_frames
from clcot_kit.demos.record import Demo
from clcot_kit.demos.table_one import check_leakage, format_table_one, table_one
from clcot_kit.sim.world import get_world

TINY = get_preset("tiny")
HOUSE = "house_000"


# ---- building synthetic demonstrations --------------------------------------------------------
def make_demo(
    episode: EpisodeRecord,
    demo_id: str,
    n_steps: int = 12,
    success: bool = True,
    split: str = "train",
    planted: tuple[str, ...] = (),
) -> Demo:
    x, y = episode.start_position
    d0 = episode.geodesic_distance
    n_poses = n_steps + 1
    return Demo(
        demo_id=demo_id,
        split=split,
        episode=replace(episode, episode_id=demo_id),
        demonstrator="human_like",
        demonstrator_config={"synthetic": True},
        seed=0,
        actions=[1] * (n_steps - 1) + [0],
        poses=[(x, y, episode.start_heading, 0.0)] * n_poses,
        distances=[d0 if d0 >= 0 else math.inf] * n_poses,
        target_visible=[0.0] * n_poses,
        success_if_stop=[False] * n_steps + [success],
        outcome={
            "success": success,
            "spl": 0.5 * success,
            "soft_spl": 0.5,
            "path_length": 3.0,
            "distance_to_goal": 0.0 if success else 1.5,
            "collisions": 0,
            "steps": n_steps,
        },
        planted=list(planted),
    )


def good_demo(category: str, demo_id: str, scene: str = HOUSE, seed: int = 0, **kw) -> Demo:
    rng = np.random.default_rng([seed, *demo_id.encode()])
    episode = get_world(scene, TINY).sample_episode(category, rng, episode_id=demo_id)
    return make_demo(episode, demo_id, **kw)


def demo_at(x: float, y: float, category: str, demo_id: str, planted: tuple[str, ...]) -> Demo:
    episode = EpisodeRecord(demo_id, "tiny", HOUSE, category, (x, y), 0.0, -1.0)
    return make_demo(episode, demo_id, planted=planted)


def obstacles(world):
    height = TINY.agent.height
    return [b for b in world.scene.objects if b.is_obstacle(height)]


@pytest.fixture(scope="module")
def bad_starts():
    """A start inside the widest furniture box and a start overlapping a box's edge by r / 2."""
    world = get_world(HOUSE, TINY)
    widest = max(obstacles(world), key=lambda b: min(b.x1 - b.x0, b.y1 - b.y0))
    inside = widest.center
    r = TINY.agent.radius
    for box in obstacles(world):
        cx, cy = box.center
        for x, y in (
            (box.x0 - r / 2, cy),
            (box.x1 + r / 2, cy),
            (cx, box.y0 - r / 2),
            (cx, box.y1 + r / 2),
        ):
            if world.physics.clearance(x, y) < -0.05 and math.isfinite(
                world.distance_to_goal("chair", x, y)
            ):
                return inside, (x, y)
    raise AssertionError("no furniture edge with open floor beside it in house_000")


@pytest.fixture(scope="module")
def raw_with_defects(bad_starts):
    inside, edge = bad_starts
    cats = ["chair", "bed", "sink"]
    good = [good_demo(cats[i % 3], f"train_{HOUSE}_{i:04d}") for i in range(8)]
    cap = TINY.cleaning.max_steps
    good.append(good_demo("sink", f"train_{HOUSE}_0008", n_steps=cap))  # exactly at the cap: kept
    planted = [
        good_demo("chair", "bad_failed", success=False),
        demo_at(*inside, "chair", "bad_inside", ("non_navigable_start", "unreachable_start")),
        demo_at(*edge, "chair", "bad_edge", ("non_navigable_start",)),
        good_demo("bed", "bad_long", n_steps=501),
        good_demo("bed", "bad_one_over", n_steps=cap + 1),
    ]
    return good[:4] + planted + good[4:], good


# ---- scene types and defects ------------------------------------------------------------------
def test_scene_type_bins_houses_by_room_count():
    assert scene_type(get_world(HOUSE, TINY).scene) == "compact"  # 3 rooms
    bins = {n: scene_type(SimpleNamespace(rooms=[None] * n)) for n in (4, 7, 8, 9, 10, 14)}
    assert bins == {4: "compact", 7: "compact", 8: "medium", 9: "medium", 10: "large", 14: "large"}


def test_defects_are_found_from_the_world_not_from_planted(raw_with_defects):
    raw, _ = raw_with_defects
    found = {d.demo_id: defects(d, TINY) for d in raw if d.demo_id.startswith("bad")}
    assert found == {
        "bad_failed": ["failed"],
        "bad_inside": ["non_navigable_start", "unreachable_start"],
        "bad_edge": ["non_navigable_start"],
        "bad_long": ["over_max_steps"],
        "bad_one_over": ["over_max_steps"],
    }
    # planted is documentation only: a good demo that claims defects is still good, and a bad
    # demo without notes is still bad
    liar = replace(raw[0], planted=["non_navigable_start", "unreachable_start"])
    assert defects(liar, TINY) == []
    unmarked = {d.demo_id: defects(replace(d, planted=[]), TINY) for d in raw if d.planted}
    assert unmarked == {k: found[k] for k in ("bad_inside", "bad_edge")}


def test_defects_reject_a_demo_from_another_preset(raw_with_defects):
    demo = raw_with_defects[0][0]
    other = replace(demo, episode=replace(demo.episode, preset="small"))
    with pytest.raises(ValueError, match="preset 'small'"):
        defects(other, TINY)


def test_clean_removes_exactly_the_defective_demos(raw_with_defects):
    raw, good = raw_with_defects
    result = clean(raw, TINY)
    assert [d.demo_id for d in result.kept] == [d.demo_id for d in good]  # input order
    assert set(result.removed) == {
        "bad_failed",
        "bad_inside",
        "bad_edge",
        "bad_long",
        "bad_one_over",
    }
    assert result.reason_counts == {
        "failed": 1,
        "non_navigable_start": 2,
        "unreachable_start": 1,
        "over_max_steps": 2,
        "balance_class": 0,
        "balance_scene_type": 0,
    }
    assert result.categories_before == {"bed": 5, "chair": 6, "sink": 3}
    assert result.categories_after == {"bed": 3, "chair": 3, "sink": 3}
    assert result.scene_types_before == {"compact": 14, "large": 0, "medium": 0}
    assert result.scene_types_after == {"compact": 9, "large": 0, "medium": 0}


def test_clean_rejects_duplicate_ids(raw_with_defects):
    good = raw_with_defects[1]
    with pytest.raises(ValueError, match="appears twice"):
        clean([good[0], good[0]], TINY)


# ---- balancing --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def skewed():
    """12 chairs and 4 each of bed, sink, picture: the median class has 4, the cap is 1.5 x 4."""
    counts = {"chair": 12, "bed": 4, "sink": 4, "picture": 4}
    return [good_demo(c, f"{c}_{i:02d}") for c, n in counts.items() for i in range(n)]


def test_balancing_caps_an_over_represented_class(skewed):
    result = clean(skewed, TINY)
    assert result.caps["balance_class"] == 6
    assert result.categories_after == {"bed": 4, "chair": 6, "picture": 4, "sink": 4}
    dropped = [i for i, why in result.removed.items() if why == ["balance_class"]]
    assert len(dropped) == 6 and all(i.startswith("chair_") for i in dropped)
    assert result.reason_counts["balance_class"] == 6
    assert len(result.kept) + len(result.removed) == len(skewed)
    in_order = [d.demo_id for d in skewed if d.demo_id not in result.removed]
    assert [d.demo_id for d in result.kept] == in_order


def test_balancing_is_seeded(skewed):
    first = set(clean(skewed, TINY).removed)
    assert set(clean(skewed, TINY).removed) == first
    others = [set(clean(skewed, replace(TINY, seed=s)).removed) for s in range(1, 6)]
    assert any(o != first for o in others)  # 5 draws of 6 chairs in 12 (924 ways)


def test_balancing_caps_an_over_represented_scene_type(monkeypatch):
    # tiny houses are all compact; pretend house_001 is large to exercise the second cap
    real = cleaning.scene_type
    monkeypatch.setattr(
        cleaning, "scene_type", lambda s: "large" if s.scene_id == "house_001" else real(s)
    )
    cats = ["cushion", "picture", "sink", "stool"]
    demos = [good_demo(cats[i % 4], f"a_{i:02d}") for i in range(12)]
    demos += [good_demo(c, f"b_{c}", scene="house_001") for c in ("cushion", "picture")]
    result = clean(demos, TINY)
    assert result.reason_counts["balance_class"] == 0  # class counts 4, 4, 3, 3: cap 5
    assert result.caps["balance_scene_type"] == 10  # median of (12, 2) = 7, x 1.5
    assert result.scene_types_after == {"compact": 10, "large": 2, "medium": 0}
    dropped = [i for i, why in result.removed.items() if why == ["balance_scene_type"]]
    assert len(dropped) == 2 and all(i.startswith("a_") for i in dropped)


# ---- Table I datasets -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def raw_sets():
    train = [good_demo(c, f"train_h0_{c}_{i}") for c in ("bed", "chair", "sink") for i in (0, 1)]
    train += [good_demo("plant", "train_h0_plant"), good_demo("chair", "train_h0_x", success=False)]
    train += [good_demo(c, f"train_h1_{c}", scene="house_001") for c in ("sofa", "counter")]
    train += [good_demo(c, f"train_h2_{c}", scene="house_002") for c in ("sink", "bed")]
    val = [good_demo("chair", f"val_{i}", scene="house_004", split="val") for i in range(5)]
    val += [good_demo("bed", "val_bed", scene="house_004", split="val")]
    val += [good_demo("bed", "val_bad", scene="house_004", split="val", success=False)]
    return train, val


def ids(demos) -> set[str]:
    return {d.demo_id for d in demos}


def test_build_datasets_gives_nested_table_one_rows(raw_sets):
    train, val = raw_sets
    sets = build_datasets(train, val, TINY)
    assert list(sets) == ["HD-70k", "HD-50k", "HD-35k", "Val", "HD-35k-C16", "HD-35k-C05"]
    assert [len(s.scene_ids) for s in sets.values()] == [4, 3, 2, 2, 2, 2]
    assert [s.role for s in sets.values()] == ["Train"] * 3 + ["Test", "Train", "Test"]
    hd70, hd50, hd35 = sets["HD-70k"], sets["HD-50k"], sets["HD-35k"]
    assert (len(hd70.raw), len(hd50.raw), len(hd35.raw)) == (12, 12, 10)
    assert ids(hd35.cleaned) <= ids(hd50.cleaned) <= ids(hd70.cleaned)
    assert "train_h0_x" not in ids(hd70.cleaned)  # the failure
    c16, c05 = sets["HD-35k-C16"], sets["HD-35k-C05"]
    assert ids(c16.cleaned) | ids(c05.cleaned) == ids(hd35.cleaned)
    assert set(c16.targets_cleaned) <= set(SEEN_CATEGORIES)
    assert c05.targets_cleaned == ["bed", "counter", "plant"]
    # Val: the failure goes, the 5:1 chair majority stays (no balancing on the benchmark)
    assert ids(sets["Val"].cleaned) == {f"val_{i}" for i in range(5)} | {"val_bed"}
    assert sets["Val"].targets_raw == ["bed", "chair"]


def test_leakage_guards_raise(raw_sets):
    train, val = raw_sets
    with pytest.raises(ValueError, match="leakage.*house_004"):
        build_datasets(train + [val[0]], val, TINY)
    with pytest.raises(ValueError, match="leakage.*house_000"):
        build_datasets(train, val + [train[0]], TINY)
    sets = build_datasets(train, val, TINY)
    unseen = next(d for d in sets["HD-35k"].cleaned if d.category in UNSEEN_CATEGORIES)
    seen = next(d for d in sets["HD-35k"].cleaned if d.category in SEEN_CATEGORIES)
    sets["HD-35k-C16"].cleaned.append(unseen)
    with pytest.raises(ValueError, match=f"HD-35k-C16 holds categories \\['{unseen.category}'"):
        check_leakage(sets, TINY)
    sets = build_datasets(train, val, TINY)
    sets["HD-35k-C05"].raw.append(seen)
    with pytest.raises(ValueError, match="HD-35k-C05 holds categories"):
        check_leakage(sets, TINY)
    sets = build_datasets(train, val, TINY)
    sets["HD-50k"].scene_ids.append("house_005")
    with pytest.raises(ValueError, match="HD-50k holds validation scene"):
        check_leakage(sets, TINY)


def test_an_unknown_scene_is_named(raw_sets):
    train, val = raw_sets
    stray = replace(train[0], episode=replace(train[0].episode, scene_id="house_099"))
    with pytest.raises(ValueError, match="house_099"):
        build_datasets([stray], val, TINY)


def test_table_one_rows_match_the_sets_and_show_the_paper(raw_sets):
    sets = build_datasets(*raw_sets, TINY)
    rows = table_one(sets)
    for row, ds in zip(rows, sets.values(), strict=True):
        assert row["dataset"] == ds.name
        assert (row["episodes_raw"], row["episodes_cleaned"]) == (len(ds.raw), len(ds.cleaned))
        assert row["targets_cleaned"] == len(ds.targets_cleaned)
        assert row["paper_scenes"] == dataset(ds.name).paper_scenes
    text = format_table_one(rows)
    for number in (
        "70,176 (53,827)",
        "49,778 (37,925)",
        "34,641 (26,517)",
        "2,195 (1,148)",
        "| 20,595 |",
        "| 5,922 |",
        "28 (21)",
    ):
        assert number in text
    hd35 = next(line for line in text.splitlines() if "| HD-35k |" in line)
    assert f"| {len(sets['HD-35k'].raw)} ({len(sets['HD-35k'].cleaned)}) |" in hd35
    c05 = next(line for line in text.splitlines() if "| HD-35k-C05 |" in line)
    assert f"| {len(sets['HD-35k-C05'].cleaned)} | 3 |" in c05  # cleaned only, as in the paper
    assert text.count("|---") == 9 and "**Object generalization**" in text


# ---- the pipeline stage -----------------------------------------------------------------------
def write_raw(root, raw_sets):
    train, val = raw_sets
    raw_dir = root / "demos" / "raw"
    rel = f"frames/train/{train[0].demo_id}.npz"
    t = len(train[0].poses)  # one frame per pose, as collection writes them
    rgb = (np.arange(t * 4 * 4 * 3) % 256).astype(np.uint8).reshape(t, 4, 4, 3)
    save_frames(raw_dir / rel, rgb, np.full((t, 4, 4), 1.5, np.float32))
    framed = replace(train[0], frames={"file": rel, "count": t, "height": 4, "width": 4})
    save_demos(raw_dir / "train.jsonl", [framed, *train[1:]])
    save_demos(raw_dir / "val.jsonl", val)


def clean_raw(root):
    """The clean stage's work on a hand-made raw folder (the stage itself refuses raw files that
    no demos stage wrote: tests/test_stage.py)."""
    return clean_folder(TINY, root / "demos" / "raw", root / "demos" / "clean")


def clean_bytes(root) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "demos" / "clean").iterdir())}


def test_run_cleaning_writes_identical_bytes_and_valid_frames(tmp_path, raw_sets):
    write_raw(tmp_path / "a", raw_sets)
    summary = clean_raw(tmp_path / "a")
    first = clean_bytes(tmp_path / "a")
    assert set(first) == {
        "hd70k.jsonl",
        "hd50k.jsonl",
        "hd35k.jsonl",
        "val.jsonl",
        "hd35k_c16.jsonl",
        "hd35k_c05.jsonl",
        "table_one.md",
        "summary.json",
    }
    assert summary["cleaned"]["HD-70k"] == len(DemoSet(tmp_path / "a/demos/clean/hd70k.jsonl"))
    assert summary["removed_train"]["failed"] == 1
    written = json.loads((tmp_path / "a/demos/clean/summary.json").read_text())
    assert written["files"] == {d.name: f"{d.key}.jsonl" for d in DATASETS}
    clean_raw(tmp_path / "a")
    assert clean_bytes(tmp_path / "a") == first
    shutil.copytree(tmp_path / "a/demos/raw", tmp_path / "b/demos/raw")
    clean_raw(tmp_path / "b")  # another folder: no absolute paths in the outputs
    assert clean_bytes(tmp_path / "b") == first
    cleaned = DemoSet(tmp_path / "a/demos/clean/hd70k.jsonl")
    framed = next(i for i in range(len(cleaned)) if cleaned[i].frames is not None)
    rgb, depth = cleaned.frames(framed)
    assert rgb.shape[1:] == (4, 4, 3) and depth[0, 0, 0] == pytest.approx(1.5, abs=1e-3)


def test_rows_come_from_the_spec_table(monkeypatch, raw_sets):
    sets = build_datasets(*raw_sets, TINY)
    assert list(sets) == [d.name for d in DATASETS]
    for row, spec in zip(table_one(sets), DATASETS, strict=True):
        assert row["cleaned_only"] == (spec.paper_episodes[0] is None)
        object_row = row["group"] == "Object generalization"
        assert object_row == (spec.categories != "all")
    # a row added to the table (unseen targets of the middle subset) is cut like the others
    extra = replace(dataset("hd35k_c05"), name="HD-50k-C05", key="hd50k_c05", subset=1)
    monkeypatch.setattr(table_module, "DATASETS", (*DATASETS, extra))
    sets = build_datasets(*raw_sets, TINY)
    hd50 = sets["HD-50k"]
    assert ids(sets["HD-50k-C05"].cleaned) == {
        d.demo_id for d in hd50.cleaned if d.category in UNSEEN_CATEGORIES
    }
    assert sets["HD-50k-C05"].scene_ids == hd50.scene_ids


def test_run_cleaning_names_the_command_that_makes_the_raw_files(tmp_path, raw_sets):
    write_raw(tmp_path / "tiny", raw_sets)  # files, but no demos stage wrote them
    hint = f"python -m clcot_kit demos --preset tiny --out {tmp_path}"
    with pytest.raises(ValueError, match=f"`demos` has not been run in .*; run `{hint}` first"):
        run_cleaning(TINY, tmp_path / "tiny")
    assert not (tmp_path / "tiny/demos/clean").exists()


def test_run_cleaning_names_a_corrupted_raw_line(tmp_path, raw_sets):
    write_raw(tmp_path, raw_sets)
    path = tmp_path / "demos/raw/train.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:2] + ['{"demo_id": 3}\n'] + lines[2:]))
    with pytest.raises(ValueError, match="train.jsonl:3"):
        clean_raw(tmp_path)


def test_a_repeated_raw_line_is_named_with_its_first_line(tmp_path, raw_sets):
    write_raw(tmp_path, raw_sets)
    path = tmp_path / "demos/raw/train.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines + lines[1:2]))
    n = len(lines) + 1
    with pytest.raises(
        ValueError, match=rf"train.jsonl:{n}: demo id .* appears twice \(first at line 2\)"
    ):
        clean_raw(tmp_path)


def test_a_start_outside_the_house_is_not_navigable():
    preset = get_preset("tiny")
    demo = _outside_demo(preset)
    assert "non_navigable_start" in defects(demo, preset)


def _outside_demo(preset):
    world = get_world("house_000", preset)
    good = world.sample_episode(world.reachable_categories()[0], np.random.default_rng(0), "out")
    far = replace(good, start_position=(world.scene.width + 5.0, -5.0), geodesic_distance=-1.0)
    return Demo(
        demo_id="out", split="train", episode=far, demonstrator="human_like",
        demonstrator_config={}, seed=0, actions=[0], poses=[(0, 0, 0, 0)] * 2,
        distances=[math.inf] * 2, target_visible=[0.0] * 2, success_if_stop=[False] * 2,
        outcome={"success": False, "spl": 0.0, "soft_spl": 0.0, "distance_to_goal": math.inf,
                 "path_length": 0.0, "collisions": 0, "steps": 1},
    )  # fmt: skip
