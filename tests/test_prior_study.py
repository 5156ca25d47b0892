"""The prior study: paired differences with bootstrap intervals, and the agents it compares."""

from __future__ import annotations

import pytest

import clcot_kit as ck
from clcot_kit.demos import prior_study as ps
from clcot_kit.demos.explorer import FrontierExplorer
from clcot_kit.demos.searcher import HumanLikeSearcher
from clcot_kit.sim.world import sample_episodes

PRESET = ck.get_preset("tiny")


def _rows(values, houses):
    return [
        {"episode_id": f"e{i}", "scene_id": h, "success": v, "spl": v}
        for i, (v, h) in enumerate(zip(values, houses, strict=True))
    ]


def test_paired_difference_mean_and_interval():
    houses = ["a", "a", "b", "b"]
    with_prior = _rows([1.0, 1.0, 1.0, 0.0], houses)
    without = _rows([0.0, 1.0, 0.0, 0.0], houses)
    d = ps.paired_difference(with_prior, without, "success", by_house=False, n_boot=500)
    assert d.mean == pytest.approx(0.5)
    assert 0.0 <= d.low <= 0.5 <= d.high <= 1.0
    assert (d.n_episodes, d.n_houses, d.by_house) == (4, 2, False)
    again = ps.paired_difference(with_prior, without, "success", by_house=False, n_boot=500)
    assert again == d  # same seed, same interval


def test_paired_difference_of_equal_agents_is_zero_wide():
    rows = _rows([1.0, 0.0, 1.0], ["a", "b", "c"])
    d = ps.paired_difference(rows, rows, "spl", by_house=True, n_boot=200)
    assert (d.mean, d.low, d.high) == (0.0, 0.0, 0.0)


def test_house_resampling_widens_the_interval_when_houses_differ():
    houses = ["a"] * 10 + ["b"] * 10
    with_prior = _rows([1.0] * 10 + [0.0] * 10, houses)
    without = _rows([0.0] * 20, houses)
    by_ep = ps.paired_difference(with_prior, without, "spl", by_house=False, n_boot=1000)
    by_house = ps.paired_difference(with_prior, without, "spl", by_house=True, n_boot=1000)
    assert by_house.high - by_house.low > by_ep.high - by_ep.low


def test_unpaired_rows_are_refused():
    a = _rows([1.0, 0.0], ["a", "a"])
    with pytest.raises(ValueError, match="same non-empty episodes"):
        ps.paired_difference(a, a[::-1])


def test_make_agent():
    assert isinstance(ps.make_agent("searcher_flat", PRESET), HumanLikeSearcher)
    assert ps.make_agent("searcher_flat", PRESET).config.prior == "flat"
    assert ps.make_agent("explorer_none", PRESET).config.prior == "none"
    assert isinstance(ps.make_agent("explorer_layout", PRESET), FrontierExplorer)
    with pytest.raises(ValueError, match="unknown agent 'oracle'"):
        ps.make_agent("oracle", PRESET)


def test_run_study_pairs_agents_on_the_same_episodes():
    episodes = sample_episodes(PRESET, ck.scene_ids(PRESET.splits)["val"][:1], 2, 0, prefix="v_")
    agents = ("explorer_layout", "explorer_none")
    results = ps.run_study(PRESET, episodes, agents)
    assert list(results) == list(agents)
    for rows in results.values():
        assert [r["episode_id"] for r in rows] == [e.episode_id for e in episodes]
        assert all(r["steps"] <= PRESET.task.max_steps for r in rows)
    assert ps.run_study(PRESET, episodes, agents) == results
    table = dict(ps.worth_table(results, by_house=False))
    assert "explorer_layout - explorer_none: SR points" in table
    assert "searcher_layout - searcher_flat: SR points" not in table
