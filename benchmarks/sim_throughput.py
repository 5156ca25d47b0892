"""Simulator throughput: our env against MiniGrid, in one run, on this machine.

    make bench                      # installs minigrid, runs this, updates RESULTS.md
    python benchmarks/sim_throughput.py --no-record

Measures (one process, one thread): env steps/s with RGB-D at 128x128 and 480x640, resets/s,
house generation time, geodesic distance-field time; and MiniGrid-MultiRoom-N6-v0 with
RGBImgPartialObsWrapper (egocentric RGB, its closest analogue) stepping random actions. Prints our
rate, theirs and the ratio. The goal (issue 2) is >= 3,000 steps/s at 128x128 RGB-D.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from results_file import machine_stamp, publish  # noqa: E402

import clcot_kit as ck  # noqa: E402
from clcot_kit.sim.house import generate_house  # noqa: E402

STEPS = 5000


def _rate(fn, n: int) -> float:
    start = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - start)


def env_steps_per_second(height: int, width: int, steps: int = STEPS) -> tuple[float, float]:
    base = ck.get_preset("small")
    preset = ck.get_preset("small", camera=replace(base.camera, height=height, width=width))
    env = ck.ObjectNavEnv(preset=preset, split="val")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    actions = rng.choice([1, 1, 1, 2, 3, 4, 5], size=steps)  # no stop: long episodes, like search

    def run(n):
        for a in actions[:n]:
            *_, truncated, _ = env.step(int(a))
            if truncated:
                env.reset(options={"episode": env.episode})

    run(200)  # warm up: numba compile, world caches
    steps_rate = _rate(run, steps)
    episode = env.episode
    resets = _rate(lambda n: [env.reset(options={"episode": episode}) for _ in range(n)], 200)
    return steps_rate, resets


def house_and_geodesic_times() -> dict[str, float]:
    out = {}
    for name in ("small", "paper"):
        preset = ck.get_preset(name)
        start = time.perf_counter()
        scenes = [generate_house(f"house_{i:03d}", 1000 + i, preset.house) for i in range(5)]
        out[f"house generation ({name}), ms"] = 1000 * (time.perf_counter() - start) / 5
        world = ck.World.build(ck.scene_ids(preset.splits)["val"][0], preset)
        cats = world.scene.categories_present()
        start = time.perf_counter()
        for c in cats:
            world.goal_field(c)
        out[f"distance field ({name}, {world.navgrid.shape[0]}x{world.navgrid.shape[1]}), ms"] = (
            1000 * (time.perf_counter() - start) / len(cats)
        )
        del scenes
    return out


def minigrid_steps_per_second(steps: int = STEPS) -> float:
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid envs)
    from minigrid.wrappers import RGBImgPartialObsWrapper

    env = RGBImgPartialObsWrapper(gym.make("MiniGrid-MultiRoom-N6-v0"))
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 3, size=steps)

    def run(n):
        for a in actions[:n]:
            _, _, terminated, truncated, _ = env.step(int(a))
            if terminated or truncated:
                env.reset()

    run(200)
    return _rate(run, steps)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--no-record", action="store_true", help="print only; keep RESULTS.md")
    args = parser.parse_args()
    ours_128, resets = env_steps_per_second(128, 128)
    ours_480, _ = env_steps_per_second(480, 640, steps=1000)
    theirs = minigrid_steps_per_second()
    rows = [
        ("env steps/s, RGB-D 128x128 (ours)", f"{ours_128:,.0f}"),
        ("env steps/s, RGB-D 480x640 (ours)", f"{ours_480:,.0f}"),
        ("resets/s, replayed episode (ours)", f"{resets:,.0f}"),
        ("MiniGrid-MultiRoom-N6 + RGBImgPartialObs steps/s (theirs)", f"{theirs:,.0f}"),
        ("ratio ours 128x128 RGB-D / MiniGrid RGB", f"{ours_128 / theirs:.2f}"),
        ("ratio ours 128x128 / goal of 3,000 steps/s", f"{ours_128 / 3000:.2f}"),
    ]
    rows += [(k, f"{v:.1f}") for k, v in house_and_geodesic_times().items()]
    stamp = machine_stamp("1 thread")
    publish("sim_throughput", "Simulator throughput", stamp, rows, not args.no_record)


if __name__ == "__main__":
    main()
