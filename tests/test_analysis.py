"""Measuring demonstration sets: per-demo facts, comparisons, reweighting, house-level intervals."""

from __future__ import annotations

from dataclasses import replace

import pytest

import clcot_kit as ck
from clcot_kit.core.actions import MOVE_FORWARD, STOP
from clcot_kit.demos import analysis
from clcot_kit.demos.cleaning import SCENE_TYPES, scene_type
from clcot_kit.demos.collect import raw_tasks, run_demo, task_outcome

PRESET = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def searched():
    """Three valid tiny validation episodes, searched with the default config."""
    human, _ = raw_tasks(PRESET, "val")
    tasks = [t for t in human if not t.planted][:3]
    return tasks, analysis.run_searcher(PRESET, [t.episode for t in tasks])


def _row(scene="house_000", spl=0.5, success=True, **kw) -> analysis.DemoFacts:
    base = dict(
        demo_id=f"{scene}_{spl}", split="train", scene_id=scene, category="chair", n_rooms=4,
        floor_area=50.0, scene_type="compact", start_distance=3.0, steps=100, forward_steps=40,
        in_place_steps=59, opening_turns=12, opening_look_around=True, first_sight=30,
        path_length=6.0, success=success, spl=spl,
    )  # fmt: skip
    return analysis.DemoFacts(**{**base, **kw})


# ---- facts of real demonstrations -------------------------------------------------------------
def test_run_searcher_reproduces_the_collected_demonstrations(searched):
    tasks, demos = searched
    for task, demo in zip(tasks, demos, strict=True):
        collected = run_demo(PRESET, task, None)
        assert demo.actions == collected.actions
        assert demo.outcome == collected.outcome


def test_facts_add_up_and_follow_the_task_rules(searched):
    _, demos = searched
    rows = analysis.facts(demos, PRESET)
    assert len(rows) == len(demos)
    for demo, row in zip(demos, rows, strict=True):
        scene = ck.load_scene(demo.scene_id, PRESET)
        assert row.n_rooms == len(scene.rooms) and row.scene_type == scene_type(scene)
        assert row.floor_area == pytest.approx(sum(r.area for r in scene.rooms), abs=1e-3)
        stops = demo.actions.count(STOP)
        assert row.forward_steps + row.in_place_steps + stops == row.steps == demo.n_steps
        assert row.forward_steps == demo.actions.count(MOVE_FORWARD)
        outcome = task_outcome(demo, PRESET.task.max_steps)
        assert (row.success, row.spl) == (outcome["success"], outcome["spl"])
        assert row.start_distance == demo.episode.geodesic_distance
        if row.first_sight is not None:
            shown = demo.target_visible[row.first_sight]
            assert shown >= PRESET.task.min_visible_fraction
            assert all(v < PRESET.task.min_visible_fraction
                       for v in demo.target_visible[: row.first_sight])  # fmt: skip


def test_the_config_reaches_the_searcher(searched):
    tasks, _ = searched
    always = replace(PRESET.searcher, look_around_probability=1.0)
    rows = analysis.facts(analysis.run_searcher(PRESET, [t.episode for t in tasks], always), PRESET)
    assert all(r.opening_look_around and r.opening_turns >= 12 for r in rows)  # 12 x 30 degrees


def test_planted_starts_are_left_out_or_refused():
    preset = replace(PRESET, demos=replace(PRESET.demos, bad_start_rate=1.0))
    human, _ = raw_tasks(preset, "val")
    task = next(t for t in human if t.planted == ("unreachable_start",))
    demo = run_demo(preset, task, None)
    assert analysis.facts([demo], preset) == []
    with pytest.raises(ValueError, match="not a reachable start"):
        analysis.demo_facts(demo, preset)


def test_scene_types_by_split_lists_every_house_and_every_type():
    types = analysis.scene_types_by_split(PRESET)
    ids = ck.scene_ids(PRESET.splits)
    for split in ("train", "val"):
        assert list(types[split]) == list(SCENE_TYPES)  # empty types are kept
        houses = [h for group in types[split].values() for h in group]
        assert sorted(scene for scene, _ in houses) == sorted(ids[split])
    # tiny houses have 3-4 rooms: all compact
    assert all(not types[s]["medium"] and not types[s]["large"] for s in types)


# ---- comparing sets ---------------------------------------------------------------------------
def test_compare_means_and_table():
    rows = [
        _row("a", spl=0.8, first_sight=10, path_length=5.0),
        _row("b", spl=0.0, success=False, first_sight=None, path_length=20.0),
        _row("b", spl=0.4, first_sight=50, path_length=9.0, start_distance=5.0, steps=200),
    ]
    table = analysis.compare({"mine": rows, "none": []})
    assert list(table) == ["mine"]  # empty sets are skipped
    m = table["mine"]
    assert (m["demonstrations"], m["houses"]) == (3, 2)
    assert m["success"] == pytest.approx(2 / 3) and m["spl"] == pytest.approx(0.4)
    assert m["first_sight"] == 30  # median of the demos that saw a target
    assert m["excess_path"] == pytest.approx(((5.0 - 3.0) + (9.0 - 5.0)) / 2)  # successes only
    assert m["in_place_share"] == pytest.approx(3 * 59 / 400)
    text = analysis.format_comparison(table)
    assert "| SPL | 40.0% |" in text and "| houses | 2 |" in text


def test_by_group_and_distance_bins():
    rows = [_row(spl=1.0, start_distance=1.0), _row(spl=0.0, start_distance=1.5),
            _row(spl=0.5, start_distance=12.0)]  # fmt: skip
    groups = analysis.by_group(rows, "distance_bin")
    assert groups == {"0-2 m": {"n": 2, "mean": 0.5}, "9+ m": {"n": 1, "mean": 0.5}}
    assert analysis.distance_bin(2.0) == "2-4 m"  # a bin holds its lower edge
    assert analysis.distance_bins()[-1] == "9+ m"
    with pytest.raises(ValueError, match="not in the bins"):
        analysis.distance_bin(-1.0)
    with pytest.raises(ValueError, match="unknown grouping"):
        analysis.by_group(rows, "colour")
    with pytest.raises(ValueError, match="unknown metric"):
        analysis.by_group(rows, "scene_type", metric="colour")


def test_reweighted_uses_the_target_mix():
    rows = [_row(spl=1.0, scene_type="compact")] * 2 + [_row(spl=0.0, scene_type="medium")] * 2
    target = [_row(scene_type="compact")] * 3 + [_row(scene_type="medium")]
    result = analysis.reweighted(rows, target, "scene_type")
    assert result == {"mean": pytest.approx(0.75), "coverage": 1.0, "missing": []}
    target = target + [_row(scene_type="large")] * 4  # a group the rows lack
    result = analysis.reweighted(rows, target, "scene_type")
    assert result["mean"] == pytest.approx(0.75)
    assert (result["coverage"], result["missing"]) == (0.5, ["large"])
    with pytest.raises(ValueError, match="share no group"):
        analysis.reweighted(rows, [_row(scene_type="large")], "scene_type")


def test_house_bootstrap_resamples_houses():
    same = [_row("a", spl=0.3), _row("a", spl=0.5), _row("b", spl=0.4)]
    s = analysis.house_bootstrap(same)
    assert s.mean == pytest.approx(0.4) and s.low == pytest.approx(0.4)  # equal house means
    one = analysis.house_bootstrap([_row("a", spl=0.2), _row("a", spl=0.6)])
    assert one.low == one.high == pytest.approx(0.4)  # no spread between houses to measure
    spread = [_row(h, spl=v) for h, v in zip("abcd", (0.1, 0.3, 0.5, 0.7), strict=True)] * 5
    s = analysis.house_bootstrap(spread, seed=3)
    assert s.low < s.mean < s.high and s == analysis.house_bootstrap(spread, seed=3)
    with pytest.raises(ValueError, match="confidence"):
        analysis.house_bootstrap(spread, confidence=1.0)


def test_per_house_trend_and_step_parts():
    rows = [_row("a", spl=0.6, floor_area=40.0), _row("a", spl=0.4, floor_area=40.0),
            _row("b", spl=0.3, floor_area=80.0)]  # fmt: skip
    houses = analysis.per_house(rows)
    assert [(h["scene_id"], h["demos"], h["spl"]) for h in houses] == [("a", 2, 0.5), ("b", 1, 0.3)]
    slope, intercept = analysis.trend(houses)
    assert slope == pytest.approx(-0.005) and intercept == pytest.approx(0.7)
    with pytest.raises(ValueError, match="two values"):
        analysis.trend(houses[:1])
    parts = analysis.step_parts(rows)
    assert parts == {"opening look-around": 12, "other turns and tilts": 47, "forward": 40}
