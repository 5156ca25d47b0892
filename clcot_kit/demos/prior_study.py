"""What the layout prior is worth: the same agent with and without it on the same episodes.

Issue 11 asks for houses where knowing where things usually are pays off. This module measures it
with two pairs of agents, each pair differing only in the prior:

- the human-like searcher (clcot_kit.demos.searcher) with `SearcherConfig.prior` "layout" (its
  default) against "flat" (every room type equally promising);
- the frontier explorer (clcot_kit.demos.explorer) with `ExplorerConfig.prior` "layout" against
  "none" (nearest frontier).

Every agent runs on the same episodes under the task's rules (`task.max_steps`), so the difference
of a metric is paired per episode. `paired_difference` gives its mean and a percentile-bootstrap
interval; `by_house=True` resamples whole houses first and then episodes within them (a two-stage
cluster bootstrap: "would other houses of this kind show the same gain?"), `by_house=False`
resamples episodes only (the houses held fixed). The episodes are the validation demonstrations'
(`study_episodes`: `demos.val_per_scene` per val scene, valid starts), as collection samples them.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core.config import Preset
from clcot_kit.core.config_demos import ExplorerConfig
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.explorer import FrontierExplorer
from clcot_kit.demos.rollout import DemoTask, run_demo
from clcot_kit.demos.searcher import HumanLikeSearcher
from clcot_kit.sim.house import load_scene

AGENTS = ("searcher_layout", "searcher_flat", "explorer_layout", "explorer_none")
"""The agents of the study (`make_agent`)."""
PAIRS = (("searcher_layout", "searcher_flat"), ("explorer_layout", "explorer_none"))
"""(with prior, without): the comparisons the study reports."""


def make_agent(name: str, preset: Preset):
    """A fresh agent of the study: `searcher_<prior>` or `explorer_<prior>`."""
    kind, _, prior = name.partition("_")
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; allowed values: {', '.join(AGENTS)}")
    if kind == "searcher":
        return HumanLikeSearcher(replace(preset.searcher, prior=prior), seed=preset.seed)
    return FrontierExplorer(ExplorerConfig(prior=prior))


def study_episodes(preset: Preset, split: str = "val") -> list[EpisodeRecord]:
    """The split's raw demonstration episodes with valid starts (the oracle's tasks)."""
    from clcot_kit.demos.collect import raw_tasks  # collect imports much; only needed here

    return [t.episode for t in raw_tasks(preset, split)[1]]


def first_per_scene(episodes: list[EpisodeRecord], k: int | None) -> list[EpisodeRecord]:
    """The first `k` episodes of each scene, in order (all of them when k is None): a smaller
    study that still covers every house."""
    if k is None:
        return list(episodes)
    seen: dict[str, int] = {}
    out = []
    for e in episodes:
        seen[e.scene_id] = seen.get(e.scene_id, 0) + 1
        if seen[e.scene_id] <= k:
            out.append(e)
    return out


def run_one(preset: Preset, name: str, episode: EpisodeRecord) -> dict:
    """One agent on one episode under the task's step limit: its outcome record."""
    task = DemoTask(episode.episode_id, "val", episode, name)
    agent = make_agent(name, preset)
    demo = run_demo(preset, task, None, agent=agent, max_steps=preset.task.max_steps)
    scene = load_scene(episode.scene_id, preset)
    return {
        "episode_id": episode.episode_id,
        "scene_id": episode.scene_id,
        "object_category": episode.object_category,
        "success": float(demo.success),
        "spl": float(demo.outcome["spl"]),
        "steps": demo.n_steps,
        "start_distance": float(episode.geodesic_distance),
        "n_rooms": len(scene.rooms),
        "floor_area": round(sum(r.area for r in scene.rooms), 2),
    }


def _job(args: tuple[Preset, str, EpisodeRecord]) -> dict:
    return run_one(*args)


def run_study(
    preset: Preset,
    episodes: Sequence[EpisodeRecord],
    agents: Sequence[str] = AGENTS,
    workers: int = 1,
) -> dict[str, list[dict]]:
    """Every agent on every episode (in episode order; `workers` processes), with a progress
    bar, under the task's step limit."""
    jobs = [(preset, a, e) for a in agents for e in episodes]
    bar = tqdm(total=len(jobs), desc="prior study", unit="episode")
    try:
        if workers <= 1:
            rows = [_tick(bar, _job(j)) for j in jobs]
        else:
            with mp.get_context("spawn").Pool(workers, initializer=_init_worker) as pool:
                rows = [_tick(bar, r) for r in pool.imap(_job, jobs, chunksize=2)]
    finally:
        bar.close()
    n = len(episodes)
    return {a: rows[i * n : (i + 1) * n] for i, a in enumerate(agents)}


def _tick(bar, row: dict) -> dict:
    bar.update(1)
    return row


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@dataclass(frozen=True)
class Difference:
    """A paired difference of one metric (with prior minus without), with its interval."""

    mean: float
    low: float
    high: float
    n_episodes: int
    n_houses: int
    by_house: bool


def paired_difference(
    with_prior: Sequence[dict],
    without: Sequence[dict],
    metric: str = "spl",
    by_house: bool = True,
    n_boot: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> Difference:
    """Mean of `with_prior[i][metric] - without[i][metric]` over paired episodes, with a
    percentile-bootstrap interval; `by_house` resamples houses, then episodes within each."""
    ids = [r["episode_id"] for r in with_prior]
    if ids != [r["episode_id"] for r in without] or not ids:
        raise ValueError("paired_difference needs the same non-empty episodes in the same order")
    diff = np.array([a[metric] - b[metric] for a, b in zip(with_prior, without, strict=True)])
    houses = [r["scene_id"] for r in with_prior]
    groups = [np.flatnonzero(np.array(houses) == h) for h in sorted(set(houses))]
    means = _resampled_means(diff, groups if by_house else [np.arange(len(diff))], n_boot, seed)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return Difference(float(diff.mean()), float(low), float(high), len(diff), len(groups), by_house)


def _resampled_means(
    values: np.ndarray, groups: list[np.ndarray], n_boot: int, seed: int
) -> np.ndarray:
    """(n_boot,) means of two-stage resamples: groups with replacement, then members of each."""
    rng = np.random.default_rng(seed)
    out = np.empty(n_boot)
    for b in range(n_boot):
        k = len(groups)
        picked = groups if k == 1 else [groups[i] for i in rng.integers(k, size=k)]
        parts = [values[g[rng.integers(len(g), size=len(g))]] for g in picked]
        out[b] = np.concatenate(parts).mean()
    return out


def mean_of(rows: Sequence[dict], metric: str) -> float:
    return float(np.mean([r[metric] for r in rows]))


def worth_table(
    results: dict[str, list[dict]], by_house: bool = True, seed: int = 0
) -> list[tuple[str, str]]:
    """Rows (measure, value) of the study: SR and SPL of each agent, and each pair's paired
    differences with their 95% intervals, in percentage points."""
    rows = []
    for name, recs in results.items():
        rows.append((f"{name}: SR / SPL (%)", _pct(recs)))
    for a, b in PAIRS:
        if a not in results or b not in results:
            continue
        for metric, label in (("success", "SR"), ("spl", "SPL")):
            d = paired_difference(results[a], results[b], metric, by_house=by_house, seed=seed)
            rows.append(
                (
                    f"{a} - {b}: {label} points",
                    f"{100 * d.mean:+.1f} [{100 * d.low:+.1f}, {100 * d.high:+.1f}]",
                )
            )
    return rows


def _pct(recs: Sequence[dict]) -> str:
    return f"{100 * mean_of(recs, 'success'):.1f} / {100 * mean_of(recs, 'spl'):.1f}"


# ---- the train/val gap ------------------------------------------------------------------------
GAP_KEYS = ("n_rooms", "start_bin")
"""What the train/val SPL gap is reweighted by: the house's room count and the start distance
(bins of `analysis.DISTANCE_EDGES`)."""


def split_gap(train: Sequence[dict], val: Sequence[dict]) -> list[tuple[str, str]]:
    """Rows explaining an SPL gap between two sets of study rows: each set's SPL, SR, mean start
    distance, rooms and floor area, and the training SPL reweighted to validation's mix of
    `GAP_KEYS` (post-stratification; groups validation has and training lacks are left out)."""
    from clcot_kit.demos.analysis import distance_bin

    def key(r: dict) -> tuple:
        return (r["n_rooms"], distance_bin(r["start_distance"]))

    rows = []
    for metric, label, scale in (
        ("spl", "SPL (%)", 100), ("success", "SR (%)", 100), ("start_distance", "d0 (m)", 1),
        ("n_rooms", "rooms per house", 1), ("floor_area", "floor area (m2)", 1),
        ("steps", "steps", 1),
    ):  # fmt: skip
        rows.append((f"train / val {label}", f"{scale * mean_of(train, metric):.1f} / "
                                             f"{scale * mean_of(val, metric):.1f}"))  # fmt: skip
    groups: dict[tuple, list[float]] = {}
    for r in train:
        groups.setdefault(key(r), []).append(r["spl"])
    covered = [r for r in val if key(r) in groups]
    if covered:
        mean = np.mean([np.mean(groups[key(r)]) for r in covered])
        share = len(covered) / len(val)
        rows.append((
            "train SPL with val's mix of rooms and start distances (%)",
            f"{100 * mean:.1f} (covers {100 * share:.0f}% of val)",
        ))  # fmt: skip
    return rows
