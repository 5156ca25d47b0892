"""Simulator throughput: our env against MiniGrid, in one run, on this machine.

    make bench                      # installs minigrid, runs this, updates RESULTS.md
    python benchmarks/sim_throughput.py --no-record

Measures (one process, one thread): env steps/s with RGB-D at 128x128 and 480x640, resets/s,
house generation time, geodesic distance-field time; and MiniGrid-MultiRoom-N6-v0 with
RGBImgPartialObsWrapper (egocentric RGB, its closest analogue) stepping random actions. Prints our
rate, theirs and the ratio. The goal (issue 2) is >= 3,000 steps/s at 128x128 RGB-D. Also the
cost of issue 11's looks: one house's frames rendered dressed and undressed, interleaved.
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
from clcot_kit.core import layout  # noqa: E402
from clcot_kit.sim.camera import Camera  # noqa: E402
from clcot_kit.sim.house import generate_house  # noqa: E402
from clcot_kit.sim.scene import Lighting  # noqa: E402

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


def render_costs(steps: int = 600) -> dict[str, float]:
    """Per-frame render time at 128x128 of one val house, dressed (issue 11's looks: instance
    colours, lighting, patterns, grain) and undressed (category colours, neutral light, plain,
    no grain), interleaved so machine load hits both alike; best of 8 rounds, CPU time."""
    preset = ck.get_preset("small")
    cfg = replace(preset.camera, height=128, width=128)
    env = ck.ObjectNavEnv(preset=preset, split="val")
    env.reset(seed=0)
    poses = []
    for a in np.random.default_rng(1).choice([1, 1, 1, 2, 3, 4, 5], size=steps):
        *_, truncated, _ = env.step(int(a))
        poses.append(env.pose)
        if truncated:
            env.reset(options={"episode": env.episode})
    scene = env.world.scene
    flat = replace(scene, boxes=[_undressed(b) for b in scene.boxes], lighting=Lighting())
    cams = {"dressed": Camera(scene, cfg), "undressed": Camera(flat, replace(cfg, grain=0.0))}
    frames = {k: c.new_frame() for k, c in cams.items()}
    best = dict.fromkeys(cams, float("inf"))
    for _ in range(8):
        for k, cam in cams.items():
            start = time.thread_time()
            for pose in poses:
                cam.render_into(frames[k], *pose)
            best[k] = min(best[k], (time.thread_time() - start) / len(poses))
    return {f"frame render 128x128, {k}, us": 1e6 * v for k, v in best.items()}


def _undressed(box):
    if box.kind != "object":
        return box
    cat = layout.CATEGORIES[box.category]
    return replace(box, color=cat.color, top_color=cat.top_color, pattern="plain", pattern_size=0.0)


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


def minigrid_steps_per_second(steps: int = STEPS) -> float | None:
    """MiniGrid's steps/s, or None if it is not installed (`make bench` installs it)."""
    try:
        import gymnasium as gym
        import minigrid  # noqa: F401  (registers the MiniGrid envs)
    except ImportError:
        return None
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
    ]
    if theirs is not None:
        rows += [
            ("MiniGrid-MultiRoom-N6 + RGBImgPartialObs steps/s (theirs)", f"{theirs:,.0f}"),
            ("ratio ours 128x128 RGB-D / MiniGrid RGB", f"{ours_128 / theirs:.2f}"),
        ]
    rows.append(("ratio ours 128x128 / goal of 3,000 steps/s", f"{ours_128 / 3000:.2f}"))
    rows += [(k, f"{v:.1f}") for k, v in render_costs().items()]
    rows += [(k, f"{v:.1f}") for k, v in house_and_geodesic_times().items()]
    stamp = machine_stamp("1 thread")
    if theirs is None:
        print("MiniGrid is not installed (make bench installs it): RESULTS.md is left unchanged")
    publish(
        "sim_throughput",
        "Simulator throughput",
        stamp,
        rows,
        record=not args.no_record and theirs is not None,
    )


if __name__ == "__main__":
    main()
