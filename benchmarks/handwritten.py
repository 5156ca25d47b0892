"""The hand-written observation-only yardstick (issue 12, §0) beside the human-like searcher.

    python benchmarks/handwritten.py                  # all 187 val episodes; updates RESULTS.md
    python benchmarks/handwritten.py --no-record --every 5 --no-searcher

Runs `clcot_kit.training.handwritten.HandwrittenPolicy` (rgb, depth, gps, compass and the goal
only) on the val episodes the prior study uses (`prior_study.study_episodes`: the val demos'
valid starts on `small`), under the task's 500-step limit, through the env's own loop. Prints SR
and SPL with 95% percentile-bootstrap intervals (`metrics.summarize`), the human-like searcher's
on the same episodes (`prior_study.run_study`), their paired differences (houses, then episodes
resampled), and why the policy failed. Only this evaluation reads the simulator's truth (whether
the target was ever in view, how far the stop was from it); the policy never does.

Failure causes: `stopped wrong` (stop called, not a success: beside a target it did not frame,
or at something else), `step limit, saw it` (the target was in view at some step: >=
`min_visible_fraction` of the frame), `step limit, never saw it`.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.demos import prior_study as ps  # noqa: E402
from clcot_kit.sim import metrics  # noqa: E402
from clcot_kit.sim.camera import visible_fraction  # noqa: E402
from clcot_kit.sim.env import ObjectNavEnv  # noqa: E402
from clcot_kit.training.handwritten import HandwrittenPolicy  # noqa: E402

NEAR = 1.0
"""Metres (body edge to footprint): a wrong stop this close to a target counts as "beside it"."""


def run_one(preset: ck.Preset, episode: ck.EpisodeRecord) -> dict:
    """The policy on one episode; its outcome row with the failure cause (truth read here only)."""
    env = ObjectNavEnv(preset, scenes=[episode.scene_id])
    policy = HandwrittenPolicy(preset)
    start = time.perf_counter()
    obs, info = env.reset(options={"episode": episode})
    policy.reset(episode)
    ids = [b.box_id + 1 for b in env.world.targets(episode.object_category)]
    saw, done = False, False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
        saw |= visible_fraction(env.frame, ids) >= preset.task.min_visible_fraction
        done = terminated or truncated
    edge = env.world.edge_distance(episode.object_category, *env.pose[:2])
    return {
        "episode_id": episode.episode_id,
        "scene_id": episode.scene_id,
        "object_category": episode.object_category,
        "success": float(info["success"]),
        "spl": float(info["spl"]),
        "steps": int(info["steps"]),
        "cause": cause(bool(info["success"]), env.called_stop, saw, edge),
        "seconds": time.perf_counter() - start,
        **{f"n_{k}": v for k, v in policy.stats.items()},
    }


def cause(success: bool, stopped: bool, saw: bool, edge: float) -> str:
    if success:
        return "success"
    if stopped:
        return "stopped wrong, beside a target" if edge <= NEAR else "stopped wrong, elsewhere"
    return "step limit, saw it" if saw else "step limit, never saw it"


def _job(args: tuple[ck.Preset, ck.EpisodeRecord]) -> dict:
    return run_one(*args)


def run_policy(preset: ck.Preset, episodes: list, workers: int) -> list[dict]:
    jobs = [(preset, e) for e in episodes]
    if workers <= 1:
        return [_report(i, len(jobs), _job(j)) for i, j in enumerate(jobs)]
    with mp.get_context("spawn").Pool(workers) as pool:
        return [_report(i, len(jobs), r) for i, r in enumerate(pool.imap(_job, jobs))]


def _report(i: int, n: int, row: dict) -> dict:
    print(
        f"[{i + 1}/{n}] {row['episode_id']} {row['object_category']}: {row['cause']}, "
        f"{row['steps']} steps, SPL {row['spl']:.2f}, {row['seconds']:.1f} s",
        flush=True,
    )
    return row


def interval(rows: list[dict], metric: str, seed: int) -> str:
    m = metrics.summarize(rows, (metric,), n_boot=2000, seed=seed).metrics[metric]
    return f"{100 * m.mean:.1f} [{100 * m.low:.1f}, {100 * m.high:.1f}]"


def table(rows: list[dict], searcher: list[dict] | None, seconds: float, seed: int) -> list:
    out = [("val episodes (houses)", f"{len(rows)} ({len({r['scene_id'] for r in rows})})")]
    for name, recs in (("handwritten", rows), ("searcher_layout", searcher)):
        if recs is not None:
            out.append((f"{name}: SR (%) [95%]", interval(recs, "success", seed)))
            out.append((f"{name}: SPL (%) [95%]", interval(recs, "spl", seed)))
    if searcher is not None:
        for metric, label in (("success", "SR"), ("spl", "SPL")):
            d = ps.paired_difference(rows, searcher, metric, by_house=True, seed=seed)
            value = f"{100 * d.mean:+.1f} [{100 * d.low:+.1f}, {100 * d.high:+.1f}]"
            out.append((f"handwritten - searcher_layout: {label} points (houses resampled)", value))
        ratio = np.mean([r["success"] for r in rows]) / np.mean([r["success"] for r in searcher])
        out.append(("handwritten SR / searcher SR", f"{ratio:.2f}"))
    causes = [r["cause"] for r in rows]
    for c in sorted(set(causes) - {"success"}):
        out.append(
            (f"failure: {c}", f"{causes.count(c)} ({100 * causes.count(c) / len(rows):.1f}%)")
        )
    out.append(("handwritten: mean steps", f"{np.mean([r['steps'] for r in rows]):.0f}"))
    out.append(("handwritten: bumps per episode", f"{np.mean([r['n_bumps'] for r in rows]):.1f}"))
    out.append(("handwritten: close looks failed per episode",
                f"{np.mean([r['n_bans'] for r in rows]):.2f}"))  # fmt: skip
    steps = sum(r["steps"] for r in rows)
    cpu = sum(r["seconds"] for r in rows)
    out.append(("handwritten: ms per step (one process)", f"{1000 * cpu / steps:.1f}"))
    out.append(("wall time of the whole run, s", f"{seconds:.0f}"))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-record", action="store_true", help="print only")
    parser.add_argument("--no-searcher", action="store_true", help="skip the searcher's run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--every", type=int, default=1, help="every k-th episode (default all)")
    args = parser.parse_args()
    preset = ck.get_preset("small")
    episodes = ps.study_episodes(preset, "val")[:: args.every]
    start = time.perf_counter()
    rows = run_policy(preset, episodes, args.workers)
    searcher = None
    if not args.no_searcher:
        searcher = ps.run_study(preset, episodes, ("searcher_layout",), args.workers)
        searcher = searcher["searcher_layout"]
    rows_out = table(rows, searcher, time.perf_counter() - start, preset.seed)
    stamp = machine_stamp(
        f"preset small, seed {preset.seed}, {args.workers} workers, every {args.every}. val "
        "episode; intervals: 2,000 bootstrap resamples, 95%"
    )
    record = not args.no_record
    publish("handwritten", "The hand-written observation-only yardstick", stamp, rows_out, record)


if __name__ == "__main__":
    main()
