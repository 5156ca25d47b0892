"""Demonstration throughput: steps collected per second, on one core and on all of them.

    make bench                      # runs this, updates RESULTS.md
    python benchmarks/demo_throughput.py --no-record

Collects the first validation tasks of the `small` preset with
`clcot_kit.demos.collect.collect_file`,
exactly as `python -m clcot_kit` does, once with one worker (in this process) and once with one
worker per core (spawned processes), each into its own temporary folder. A step is one action of
a demonstration (`Demo.n_steps`), so steps/s is comparable with the simulator's env steps/s.

Reported, for the human-like searcher and for the shortest-path oracle:
- steps/s and demos/s with 1 worker and with all workers, the speed-up (all / one) and the
  parallel efficiency (speed-up / cores): how well collection uses the machine;
- CPU ms per step of each run: near-equal figures with a poor speed-up mean the cores were busy
  with something else, not that collection scales badly;
- whether both runs wrote the same JSONL bytes (they must: files do not depend on the workers).
And the cost of one step split into parts, "ours against a bound": an env step alone (random
actions, the same preset) is the floor a demonstrator step cannot go below; the ratio
searcher-step / env-step says what the searcher, the per-step labels and the frame files add.
Saving frames (`demo_files.save_frames`) is timed on its own by re-saving the collected frames, and
the fixed costs a spawned worker pays (spawn + import, building a World) are timed apart.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from results_file import machine_stamp, publish, source_stamp  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.core.config import Preset  # noqa: E402
from clcot_kit.demos.collect import DemoTask, collect_file, raw_tasks  # noqa: E402
from clcot_kit.demos.files import load_frames, save_frames  # noqa: E402

HUMAN_TASKS = 40  # ~25 s per 1-worker measurement on a 2-core machine
ORACLE_TASKS = 76  # all of small's val oracle tasks: they are short (~40 steps)
ENV_STEPS = 2000


def timed_collection(preset: Preset, tasks: list[DemoTask], folder: Path, workers: int) -> dict:
    """Collect `tasks` into `folder/bench.jsonl`; wall and CPU seconds, demos, steps, the lines."""
    jsonl = folder / "bench.jsonl"
    cpu_before, start = _cpu_seconds(), time.perf_counter()
    collect_file(preset, tasks, jsonl, f"{len(tasks)} demos, {workers} worker(s)", workers=workers)
    seconds, cpu = time.perf_counter() - start, _cpu_seconds() - cpu_before
    demos = ck.load_demos(jsonl)
    return {
        "seconds": seconds,
        "cpu": cpu,
        "demos": len(demos),
        "steps": sum(d.n_steps for d in demos),
        "lines": jsonl.read_bytes().splitlines(),
        "jsonl": jsonl,
    }


def compare_workers(preset: Preset, tasks: list[DemoTask], scratch: Path, name: str) -> dict:
    """The same tasks collected with 1 worker and with every core, in fresh folders."""
    cores = os.cpu_count() or 1
    one = timed_collection(preset, tasks, scratch / f"{name}_1", workers=1)
    every = timed_collection(preset, tasks, scratch / f"{name}_{cores}", workers=cores)
    speedup = (every["steps"] / every["seconds"]) / (one["steps"] / one["seconds"])
    return {
        "one": one,
        "all": every,
        "cores": cores,
        "speedup": speedup,
        "efficiency": speedup / cores,
        "first_difference": _first_difference(one["lines"], every["lines"]),
    }


def _cpu_seconds() -> float:
    """User + system CPU time of this process and of its finished children (pool workers)."""
    usages = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    return sum(u.ru_utime + u.ru_stime for u in usages)


def _first_difference(one: list[bytes], every: list[bytes]) -> str:
    """'' when both runs wrote the same lines, else the first demo id (and field) that differs."""
    if one == every:
        return ""
    for a, b in zip(one, every, strict=False):  # a shorter file: counts below
        if a != b:
            x, y = json.loads(a), json.loads(b)
            return f"{x['demo_id']} ({', '.join(k for k in x if x[k] != y.get(k))})"
    return f"line counts {len(one)} vs {len(every)}"


def env_step_seconds(preset: Preset, steps: int = ENV_STEPS) -> float:
    """Seconds per env step with random actions (no stop, like a search), after a warm-up."""
    env = ck.ObjectNavEnv(preset=preset, split="val")
    env.reset(seed=0)
    actions = np.random.default_rng(0).choice([1, 1, 1, 2, 3, 4, 5], size=steps)

    def run(chunk: np.ndarray) -> None:
        for a in chunk:
            *_, truncated, _ = env.step(int(a))
            if truncated:
                env.reset(options={"episode": env.episode})

    run(actions[:200])  # warm up: numba compile, world caches
    start = time.perf_counter()
    run(actions)
    return (time.perf_counter() - start) / steps


def _started(_: int) -> int:
    return os.getpid()  # by the time this runs, the worker has imported this module (and ck)


def fixed_costs(preset: Preset, scene_id: str) -> tuple[float, float]:
    """Seconds to spawn a pool of one worker per core that has imported clcot_kit, and to build
    one scene's World: the costs every spawned worker pays before its first step (per scene)."""
    cores = os.cpu_count() or 1
    start = time.perf_counter()
    with mp.get_context("spawn").Pool(cores) as pool:
        pool.map(_started, range(cores), chunksize=1)
    spawn = time.perf_counter() - start
    start = time.perf_counter()
    ck.World.build(scene_id, preset)
    return spawn, time.perf_counter() - start


def save_frames_seconds(jsonl: Path, scratch: Path) -> tuple[float, int]:
    """Total seconds to re-save every collected demonstration's frames, and the frame count."""
    total, frames = 0.0, 0
    for i, demo in enumerate(ck.load_demos(jsonl)):
        rgb, depth = load_frames(jsonl.parent / demo.frames["file"])
        start = time.perf_counter()
        save_frames(scratch / f"resave_{i:04d}.npz", rgb, depth)
        total += time.perf_counter() - start
        frames += len(rgb)
    return total, frames


def warm_up(preset: Preset, tasks: list[DemoTask], scratch: Path) -> None:
    """One short demonstration first, so the 1-worker figure is steady state (numba compiled,
    modules imported); spawned workers pay that start-up inside their run, as a real collection
    does. Worlds are still built inside both measurements."""
    collect_file(preset, tasks, scratch / "warmup" / "bench.jsonl", "warm-up", workers=1)


def rows_for(name: str, r: dict) -> list[tuple[str, str]]:
    one, every, n = r["one"], r["all"], r["cores"]
    # what the parallel run spent beyond a perfect split: spawning, imports, worlds, stragglers
    overhead = f"{every['seconds'] - one['seconds'] / n:.1f}"
    same = f"NO: first at {r['first_difference']}" if r["first_difference"] else "yes"
    return [
        (f"{name}: demos / steps measured", f"{one['demos']} / {one['steps']:,}"),
        (f"{name}: steps/s, 1 worker", f"{one['steps'] / one['seconds']:,.0f}"),
        (f"{name}: steps/s, {n} workers", f"{every['steps'] / every['seconds']:,.0f}"),
        (f"{name}: demos/s, 1 worker", f"{one['demos'] / one['seconds']:.2f}"),
        (f"{name}: demos/s, {n} workers", f"{every['demos'] / every['seconds']:.2f}"),
        (f"{name}: speed-up {n} workers / 1", f"{r['speedup']:.2f}"),
        (f"{name}: parallel efficiency (speed-up / {n} cores)", f"{r['efficiency']:.2f}"),
        (f"{name}: parallel overhead, s ({n}-worker time - 1-worker time / {n})", overhead),
        (f"{name}: CPU ms per step, 1 worker", f"{1000 * one['cpu'] / one['steps']:.2f}"),
        (f"{name}: CPU ms per step, {n} workers", f"{1000 * every['cpu'] / every['steps']:.2f}"),
        (f"{name}: same JSONL bytes with 1 and {n} workers", same),
    ]


def cost_rows(human: dict, env_step: float, save_s: float, frames: int) -> list[tuple[str, str]]:
    one = human["one"]
    searcher_step = one["seconds"] / one["steps"]
    save_per_step = save_s / frames
    return [
        ("env step alone (random actions), ms", f"{1000 * env_step:.3f}"),
        ("human-like demo step (1 worker, all included), ms", f"{1000 * searcher_step:.3f}"),
        ("ratio human-like step / env step", f"{searcher_step / env_step:.2f}"),
        ("save_frames, ms per demo", f"{1000 * save_s / one['demos']:.1f}"),
        ("save_frames, ms per frame", f"{1000 * save_per_step:.3f}"),
        ("save_frames share of the 1-worker human-like time", f"{save_s / one['seconds']:.1%}"),
    ]


def measure(preset: Preset, n_human: int, n_oracle: int) -> list[tuple[str, str]]:
    """Run every measurement in a temporary folder; the table rows."""
    human_tasks, oracle_tasks = raw_tasks(preset, "val")
    human_tasks, oracle_tasks = human_tasks[:n_human], oracle_tasks[:n_oracle]
    with tempfile.TemporaryDirectory(prefix="demo_bench_") as tmp:
        scratch = Path(tmp)
        warm_up(preset, [oracle_tasks[-1]], scratch)
        env_step = env_step_seconds(preset)
        human = compare_workers(preset, human_tasks, scratch, "human")
        oracle = compare_workers(preset, oracle_tasks, scratch, "oracle")
        save_s, frames = save_frames_seconds(human["one"]["jsonl"], scratch)
        spawn_s, world_s = fixed_costs(preset, human_tasks[0].episode.scene_id)
    scenes = len({t.episode.scene_id for t in oracle_tasks})
    return [
        *rows_for("human-like", human),
        *rows_for("oracle", oracle),
        *cost_rows(human, env_step, save_s, frames),
        (f"spawn {os.cpu_count()} workers that import clcot_kit, s", f"{spawn_s:.2f}"),
        (f"build one World (per worker and scene; {scenes} scenes here), s", f"{world_s:.2f}"),
    ]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--no-record", action="store_true", help="print only; keep RESULTS.md")
    parser.add_argument("--human", type=int, default=HUMAN_TASKS, help="human-like tasks")
    parser.add_argument("--oracle", type=int, default=ORACLE_TASKS, help="oracle tasks")
    args = parser.parse_args()
    load_before, sources_before = os.getloadavg()[0], source_stamp()
    preset = ck.get_preset("small")
    rows = measure(preset, args.human, args.oracle)
    edited = sorted(k for k, v in source_stamp().items() if sources_before.get(k) != v)
    rows.append(("clcot_kit modules edited during the run", ", ".join(edited) or "none"))
    stamp = machine_stamp(
        f"OMP_NUM_THREADS=1, preset small ({preset.camera.height}x{preset.camera.width} RGB-D), "
        f"1-min load average at start {load_before:.2f}, after {os.getloadavg()[0]:.2f}"
    )
    publish("demo_throughput", "Demonstration throughput", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
