"""Tests for clcot_kit.sim.metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clcot_kit.sim import metrics


# ---- per-episode measures ---------------------------------------------------------------------
def test_spl_success_and_failure():
    assert metrics.spl(True, 5.0, 8.0) == pytest.approx(0.625)  # 5 / max(5, 8)
    assert metrics.spl(False, 5.0, 8.0) == 0.0
    assert metrics.spl(True, 5.0, 5.0) == pytest.approx(1.0)


def test_spl_clips_paths_shorter_than_d0():
    # Stopping just inside the success radius can make L < d0: efficiency is capped at 1.
    assert metrics.spl(True, 5.0, 4.8) == pytest.approx(1.0)
    assert metrics.soft_spl(5.0, 0.0, 4.8) == pytest.approx(1.0)


def test_soft_spl_hand_values():
    assert metrics.soft_spl(4.0, 1.0, 6.0) == pytest.approx(0.5)  # (1 - 1/4) * 4/6
    assert metrics.soft_spl(4.0, 0.0, 4.0) == pytest.approx(1.0)
    assert metrics.soft_spl(4.0, 6.0, 3.0) == 0.0  # ended farther than it started: no negatives
    assert metrics.soft_spl(4.0, math.inf, 3.0) == 0.0  # unreachable end point


def test_success_needs_stop_visibility_and_distance():
    assert metrics.success(True, 0.1, True) is True
    assert metrics.success(False, 0.1, True) is False
    assert metrics.success(True, 0.1, False) is False
    assert metrics.success(True, 0.2, True) is False  # strict <, as habitat-lab
    assert metrics.success(True, 0.3, True, success_distance=0.5) is True
    assert metrics.success(True, math.inf, True) is False
    assert metrics.success(np.bool_(True), np.float32(0.05), 1) is True


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: metrics.spl(True, 0.0, 1.0), "geodesic_start"),
        (lambda: metrics.spl(True, -1.0, 1.0), "geodesic_start"),
        (lambda: metrics.spl(True, math.nan, 1.0), "geodesic_start"),
        (lambda: metrics.spl(True, math.inf, 1.0), "geodesic_start"),
        (lambda: metrics.spl(True, 2.0, -0.5), "path_length"),
        (lambda: metrics.spl("yes", 2.0, 1.0), "success"),
        (lambda: metrics.soft_spl(0.0, 1.0, 1.0), "geodesic_start"),
        (lambda: metrics.soft_spl(2.0, math.nan, 1.0), "geodesic_end"),
        (lambda: metrics.soft_spl(2.0, -1.0, 1.0), "geodesic_end"),
        (lambda: metrics.soft_spl(2.0, 1.0, math.nan), "path_length"),
        (lambda: metrics.success(True, -0.1, True), "distance"),
        (lambda: metrics.success(True, math.nan, True), "distance"),
        (lambda: metrics.success(2, 0.1, True), "called_stop"),
        (lambda: metrics.success(True, 0.1, None), "target_visible"),
        (lambda: metrics.success(True, 0.1, True, success_distance=0.0), "success_distance"),
        (lambda: metrics.spl(True, "far", 1.0), "geodesic_start"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_path_length():
    assert metrics.path_length([(0, 0), (3, 4), (3, 5)]) == pytest.approx(6.0)
    assert metrics.path_length([(1.0, 2.0, 0.3)]) == 0.0  # one pose, no displacement
    with pytest.raises(ValueError, match="positions"):
        metrics.path_length([1.0, 2.0])


# ---- aggregation ------------------------------------------------------------------------------
def make_records(n: int, seed: int = 1, categories=("chair", "bed", "toilet")) -> list[dict]:
    rng = np.random.default_rng(seed)
    records = []
    for i in range(n):
        d0, length = rng.uniform(1, 10), rng.uniform(1, 20)
        d_end = rng.uniform(0, 3)
        ok = bool(rng.random() < 0.4)
        records.append(
            {
                "object_category": categories[i % len(categories)],
                "success": ok,
                "spl": metrics.spl(ok, d0, length),
                "soft_spl": metrics.soft_spl(d0, d_end, length),
                "distance_to_goal": d_end,
            }
        )
    return records


def test_summarize_means_match_hand_values():
    records = [
        {"success": True, "spl": 0.625, "soft_spl": 0.625, "distance_to_goal": 0.1},
        {"success": False, "spl": 0.0, "soft_spl": 0.5, "distance_to_goal": 1.0},
    ]
    s = metrics.summarize(records, n_boot=200)
    assert s.n_episodes == 2
    assert s.metrics["success"].mean == pytest.approx(0.5)
    assert s.metrics["spl"].mean == pytest.approx(0.3125)
    assert s.metrics["soft_spl"].mean == pytest.approx(0.5625)
    assert s.metrics["distance_to_goal"].mean == pytest.approx(0.55)
    # Resamples of two episodes can only be all-success, all-failure or mixed.
    assert s.metrics["success"].low == 0.0 and s.metrics["success"].high == 1.0


def test_bootstrap_interval_contains_mean_and_is_deterministic():
    records = make_records(200)
    a = metrics.summarize(records, seed=7)
    b = metrics.summarize(records, seed=7)
    c = metrics.summarize(records, seed=8)
    assert a == b
    assert a.metrics["spl"].low != c.metrics["spl"].low  # the seed drives the resampling
    for m in a.metrics.values():
        assert m.low < m.mean < m.high


def test_bootstrap_interval_narrows_with_more_episodes():
    small = metrics.summarize(make_records(50), seed=0).metrics["success"]
    large = metrics.summarize(make_records(2000), seed=0).metrics["success"]
    # Width shrinks like 1/sqrt(n): 40x the episodes gives roughly a sixth of the width.
    assert (large.high - large.low) < 0.3 * (small.high - small.low)
    sr = np.mean([r["success"] for r in make_records(2000)])
    assert 1.96 * math.sqrt(sr * (1 - sr) / 2000) == pytest.approx(
        0.5 * (large.high - large.low), rel=0.15
    )  # matches the normal-approximation interval of a proportion


def test_summarize_single_episode_and_custom_metrics():
    s = metrics.summarize([{"spl": 0.4, "steps": 120}], metrics=("spl", "steps"), n_boot=10)
    assert (s.metrics["spl"].low, s.metrics["spl"].high) == pytest.approx((0.4, 0.4))
    assert s.metrics["steps"].mean == 120.0
    assert s.to_dict()["metrics"]["steps"] == {"mean": 120.0, "low": 120.0, "high": 120.0}


def test_summarize_bad_records():
    with pytest.raises(ValueError, match="at least one"):
        metrics.summarize([])
    with pytest.raises(ValueError, match="record 1: missing key 'spl'"):
        metrics.summarize([{"spl": 0.1}, {"success": True}], metrics=("spl",))
    with pytest.raises(ValueError, match="record 0: 'spl' must be a finite number"):
        metrics.summarize([{"spl": math.nan}], metrics=("spl",))
    with pytest.raises(ValueError, match="record 0: 'spl' must be a finite number"):
        metrics.summarize([{"spl": "0.5"}], metrics=("spl",))
    with pytest.raises(ValueError, match="n_boot"):
        metrics.summarize([{"spl": 0.5}], metrics=("spl",), n_boot=0)
    with pytest.raises(ValueError, match="metrics must be"):
        metrics.summarize([{"spl": 0.5}], metrics="spl")


def test_by_category_splits_correctly():
    records = make_records(90)
    groups = metrics.by_category(records, n_boot=100)
    assert list(groups) == ["bed", "chair", "toilet"]
    assert all(g.n_episodes == 30 for g in groups.values())
    chairs = [r for r in records if r["object_category"] == "chair"]
    assert groups["chair"].metrics["spl"].mean == pytest.approx(np.mean([r["spl"] for r in chairs]))
    assert groups["chair"] == metrics.summarize(chairs, n_boot=100)
    with pytest.raises(ValueError, match="object_category"):
        metrics.by_category([{"spl": 0.1}], metrics=("spl",))


def test_format_table_shows_percentages():
    records = [
        {"success": True, "spl": 0.625, "soft_spl": 0.625, "distance_to_goal": 0.1},
        {"success": False, "spl": 0.0, "soft_spl": 0.5, "distance_to_goal": 1.0},
    ]
    table = metrics.format_table(metrics.summarize(records, n_boot=50))
    lines = table.splitlines()
    assert lines[0] == "| episodes | N | SR (%) | SPL (%) | Soft SPL (%) | DTG (m) |"
    assert lines[2].startswith("| all | 2 | 50.0 [0.0, 100.0] | 31.2 [")
    assert "| 0.6 [" in lines[2]  # distance to goal stays in metres
    many = metrics.format_table(metrics.by_category(make_records(30), n_boot=50), label="target")
    row_names = [line.split(" | ")[0] for line in many.splitlines()[2:5]]
    assert row_names == ["| bed", "| chair", "| toilet"]
    with pytest.raises(ValueError, match="Summary"):
        metrics.format_table({})
