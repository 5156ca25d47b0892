"""What the layout prior is worth on `small`'s houses (issue 11, point 3), measured in one run.

    python benchmarks/prior_worth.py                 # ~15 min on 2 cores; updates RESULTS.md
    python benchmarks/prior_worth.py --no-record --val-per-scene 10

Runs four agents on the same validation episodes (the val demonstrations' valid starts,
`prior_study.study_episodes`) under the task's 500-step limit: the human-like searcher with its
layout prior and with a flat one, the frontier explorer with the layout prior and without. Prints
SR / SPL of each and the paired differences (prior minus none) with 95% percentile-bootstrap
intervals, both resampling houses then episodes and resampling episodes only. Then the
searcher's train vs val SPL (`prior_study.split_gap`) and what the new houses cost: house
generation time, mean episode length, and seconds per searcher episode on these houses against
issue 10's houses (4-7 rooms) with issue 10's searcher defaults. Goals: the prior is worth >= 10
SPL points to the searcher and >= 10 SR points to the explorer; the searcher stays in the human
band (SR >= 90, SPL 35-50).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.demos import prior_study as ps  # noqa: E402
from clcot_kit.sim.house import generate_house  # noqa: E402

OLD_HOUSES = {"min_rooms": 4, "max_rooms": 7}
"""Issue 10's `small` houses, for the cost comparison."""
OLD_SEARCHER = {"semantic_weight": 1.0, "guess_noise": 5.0, "detour_rate": 0.5}
"""Issue 10's searcher defaults, for the cost comparison."""


def seconds_per_episode(preset: ck.Preset, episodes: list) -> float:
    start = time.perf_counter()
    ps.run_study(preset, episodes, ("searcher_layout",), workers=1)
    return (time.perf_counter() - start) / len(episodes)


def cost_rows(preset: ck.Preset, results: dict) -> list[tuple[str, str]]:
    old_house = replace(preset.house, **OLD_HOUSES)
    gen = {}
    for label, cfg in (("new", preset.house), ("issue-10", old_house)):
        start = time.perf_counter()
        for i in range(5):
            generate_house(f"house_{i:03d}", 1000 + i, cfg)
        gen[label] = 1000 * (time.perf_counter() - start) / 5
    rows = [
        (
            "house generation (small), new / issue-10 houses, ms",
            "{new:.0f} / {issue-10:.0f}".format(**gen),
        )
    ]
    for name, recs in results.items():
        rows.append((f"{name}: mean episode length, steps", f"{ps.mean_of(recs, 'steps'):.0f}"))
    old = replace(
        preset,
        house=old_house,
        searcher=replace(preset.searcher, **OLD_SEARCHER),
    )
    old_episodes = ps.first_per_scene(ps.study_episodes(old, "val"), 5)  # builds the worlds: warm
    new_episodes = ps.first_per_scene(ps.study_episodes(preset, "val"), 5)
    times = {"new": [], "old": []}
    for _ in range(2):  # alternated, the faster of two: other load on the machine comes and goes
        times["old"].append(seconds_per_episode(old, old_episodes))
        times["new"].append(seconds_per_episode(preset, new_episodes))
    new_s, old_s = min(times["new"]), min(times["old"])
    rows.append(
        (
            "searcher seconds per episode (worlds built), new / issue-10 houses, 5 val per scene",
            f"{new_s:.2f} / {old_s:.2f} = {new_s / old_s:.2f}x",
        )
    )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-record", action="store_true", help="print only")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--val-per-scene", type=int, default=None, help="default: all (50)")
    parser.add_argument("--train-per-scene", type=int, default=8)
    args = parser.parse_args()
    preset = ck.get_preset("small")
    val = ps.first_per_scene(ps.study_episodes(preset, "val"), args.val_per_scene)
    train = ps.first_per_scene(ps.study_episodes(preset, "train"), args.train_per_scene)
    results = ps.run_study(preset, val, ps.AGENTS, workers=args.workers)
    rows = [("val episodes (houses)", f"{len(val)} ({len({e.scene_id for e in val})})")]
    rows += ps.worth_table(results, by_house=True, seed=preset.seed)
    rows += [
        (f"{k} (episodes resampled, houses fixed)", v)
        for k, v in ps.worth_table(results, by_house=False, seed=preset.seed)
        if " - " in k
    ]
    train_rows = ps.run_study(preset, train, ("searcher_layout",), workers=args.workers)
    n_houses = len({e.scene_id for e in train})
    rows.append(("train episodes for the gap (houses)", f"{len(train)} ({n_houses})"))
    gap = ps.split_gap(train_rows["searcher_layout"], results["searcher_layout"])
    rows += [(f"searcher_layout {k}", v) for k, v in gap]
    rows += cost_rows(preset, results)
    stamp = machine_stamp(
        f"preset small, seed {preset.seed}, {args.workers} workers; intervals: 2,000 paired "
        "bootstrap resamples, 95%"
    )
    publish("prior_worth", "What the layout prior is worth", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
