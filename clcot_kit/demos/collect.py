"""Raw demonstration collection: the analogue of Habitat-Web's crowd-sourced MP3D-HD data.

`collect_demos(preset, out)` runs the human-like searcher (clcot_kit.demos.searcher, configured
by `Preset.searcher`) on every raw episode of the training and validation scenes, and the
shortest-path oracle (clcot_kit.demos.oracle) on the valid ones (one episode each:
clcot_kit.demos.rollout), writing under `out/demos/raw/`:

    train.jsonl, val.jsonl                 human-like demonstrations (the raw "MP3D-HD")
    oracle_train.jsonl, oracle_val.jsonl   oracle demonstrations of the same valid episodes
    frames/<file>/<demo_id>.npz            each demonstration's frames
    summary.json, demonstrators.md         counts, planted defects, SR / SPL beside the paper

The raw set keeps the defects of crowd-sourced data, for cleaning (clcot_kit.demos.cleaning) to
remove:
- failed trajectories (the searcher's own: wrong stops, giving up, running out of steps);
- planted bad starts (`DemoConfig.bad_start_rate`): half overlap a piece of furniture (not
  navigable), half stand inside a footprint (nothing is reachable from there), as episode files
  made on a navmesh with islands contain. From inside a footprint the searcher finds nothing and
  gives up; from an overlapping start it can often step clear and even succeed, as people did
  from slightly-off navmesh starts; cleaning removes both kinds all the same;
- episodes over the task's step cap: collection runs to `DemoConfig.raw_max_steps`, as people
  were not cut off.

Collection runs in parallel (`DemoConfig.workers`, 0 = every core) with a progress bar. It is a
stage of clcot_kit.core.stage: it writes into `demos/raw.staging/`, swapped in when complete, and
is resumable there. A demonstration's frames are written before its line, and the line records
their checksum. A restarted collection keeps the lines whose frames are intact
(clcot_kit.demos.files.DemoWriter drops a partial last line and repeated ids, naming the line) and
collects the rest; each file is then put back in task order. Every demonstration depends only on
the preset, its seed and its episode, so the files are the same whatever the number of workers
or interruptions.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import warnings
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core import faults
from clcot_kit.core.actions import STOP
from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.manifest import file_sha256
from clcot_kit.core.records import EpisodeRecord, Trajectory
from clcot_kit.core.stage import StageRun, run_stage
from clcot_kit.demos.files import DemoSet, DemoWriter, load_demos
from clcot_kit.demos.record import Demo
from clcot_kit.demos.rollout import DemoTask, ReplayAgent, make_demonstrator, run_demo
from clcot_kit.sim import metrics
from clcot_kit.sim.house import scene_ids
from clcot_kit.sim.world import World, get_world, sample_episodes

PAPER_HUMANS = {"success": 0.937, "spl": 0.425}  # paper Table III, "Humans"


# ---- planning the raw episodes -------------------------------------------------------------------
def raw_tasks(preset: Preset, split: str) -> tuple[list[DemoTask], list[DemoTask]]:
    """The human-like tasks of a split (some with planted bad starts) and the oracle tasks (the
    same episodes, valid starts only)."""
    per_scene = {"train": preset.demos.train_per_scene, "val": preset.demos.val_per_scene}[split]
    episodes = sample_episodes(
        preset, scene_ids(preset.splits)[split], per_scene, preset.seed, prefix=f"{split}_"
    )
    human, oracle = [], []
    for episode in episodes:
        # one generator per episode: planting does not change when episodes are added elsewhere
        rng = np.random.default_rng([preset.seed, *f"plant-{episode.episode_id}".encode()])
        planted: tuple[str, ...] = ()
        if rng.random() < preset.demos.bad_start_rate:
            kind = "non_navigable_start" if rng.random() < 0.5 else "unreachable_start"
            bad = plant_bad_start(get_world(episode.scene_id, preset), episode, kind, rng)
            if bad is not None:
                episode, planted = bad, (kind,)
        human.append(DemoTask(episode.episode_id, split, episode, "human_like", planted))
        if not planted:
            oracle.append(DemoTask(episode.episode_id, split, episode, "oracle"))
    return human, oracle


def plant_bad_start(
    world: World, episode: EpisodeRecord, kind: str, rng: np.random.Generator
) -> EpisodeRecord | None:
    """The episode with its start moved onto furniture: overlapping an edge by half the body
    (`non_navigable_start`) or at the middle of a footprint (`unreachable_start`)."""
    radius = world.preset.agent.radius
    boxes = [b for b in world.scene.objects if b.is_obstacle(world.preset.agent.height)]
    if kind == "unreachable_start":  # big enough that no floor cell is within snapping reach
        boxes = [b for b in boxes if min(b.x1 - b.x0, b.y1 - b.y0) >= 0.6]
    for i in rng.permutation(len(boxes)):
        box = boxes[int(i)]
        if kind == "unreachable_start":
            x, y = box.center
        else:  # just outside one side, so the body sticks half a radius into the box
            x = float(rng.uniform(box.x0, box.x1))
            y = box.y0 - 0.5 * radius if rng.random() < 0.5 else box.y1 + 0.5 * radius
        if world.scene.room_at(x, y) < 0 or _near_wall(world, x, y, radius):
            continue
        d0 = world.distance_to_goal(episode.object_category, x, y)
        if kind == "unreachable_start" and math.isfinite(d0):
            continue
        return replace(
            episode,
            start_position=(round(x, 4), round(y, 4)),
            geodesic_distance=round(d0, 4) if math.isfinite(d0) else -1.0,
        )
    return None


def _near_wall(world: World, x: float, y: float, radius: float) -> bool:
    walls = [b for b in world.scene.boxes if b.kind == "wall"]
    return min(b.distance_to(x, y) for b in walls) < radius


# ---- your own demonstrations -----------------------------------------------------------------
def demo_from_trajectory(
    trajectory: Trajectory, preset: Preset, demo_id: str, frames_dir: str | Path
) -> Demo:
    """A recorded trajectory (e.g. `Teleop.save`) replayed into a demonstration with per-step
    flags and frames, in the same format as the collected ones (split `teleop`). Its frames go
    to `frames_dir/<demo_id>.npz`; `frames.file` is relative to `frames_dir`'s parent folder, so
    add it to a JSONL file there with `add_demos`."""
    frames_dir = Path(frames_dir)
    task = DemoTask(demo_id, "teleop", trajectory.episode, trajectory.agent or "teleop")
    agent = ReplayAgent(trajectory.actions, name=task.demonstrator)
    actions = list(trajectory.actions)
    # a recording cut off by its step limit (no stop at the end) replays to the same length
    limit = None if actions and actions[-1] == STOP else max(len(actions), 1)
    demo = run_demo(preset, task, frames_dir / f"{demo_id}.npz", agent=agent, max_steps=limit)
    if demo.actions != list(trajectory.actions):
        raise ValueError(f"{demo_id}: replaying the recording did not reproduce its actions")
    demo.frames["file"] = f"{frames_dir.name}/{demo_id}.npz"
    return demo


def add_demos(jsonl: str | Path, demos: list[Demo]) -> Path:
    """Append demonstrations (e.g. your own teleop ones) to a demonstration file."""
    with DemoWriter(jsonl) as writer:
        for demo in demos:
            writer.append(demo)
    return Path(jsonl)


# ---- collecting a file -----------------------------------------------------------------------
def _work(args: tuple[Preset, DemoTask, str, str]) -> dict:
    preset, task, frames_abs, frames_rel = args
    try:
        demo = run_demo(preset, task, Path(frames_abs))
    except Exception as err:  # name the demo: a worker's traceback alone does not
        raise ValueError(
            f"demo {task.demo_id} ({task.episode.scene_id}, find {task.episode.object_category}, "
            f"{task.demonstrator}) failed: {type(err).__name__}: {err}"
        ) from err
    demo.frames["file"] = frames_rel
    return demo.to_dict()


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # two workers on two cores: no oversubscription


def collect_file(
    preset: Preset, tasks: list[DemoTask], jsonl: Path, desc: str, workers: int | None = None
) -> int:
    """Collect `tasks` into `jsonl`, resuming: lines already there whose frames are intact are
    kept, the rest collected; the file ends in task order. Returns how many were collected now.
    (Whether the file was made with the same preset is the stage's manifest's business.)"""
    frames_dir = jsonl.parent / "frames" / jsonl.stem
    with DemoWriter(jsonl) as writer:
        _check_resumable(preset, jsonl, tasks, writer.done_ids)
        _drop_damaged(writer)
        todo = [t for t in tasks if t.demo_id not in writer.done_ids]
        jobs = [
            (
                preset,
                t,
                str(frames_dir / f"{t.demo_id}.npz"),
                f"frames/{jsonl.stem}/{t.demo_id}.npz",
            )
            for t in todo
        ]
        n = workers if workers is not None else (preset.demos.workers or os.cpu_count() or 1)
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, unit="demo")
        try:  # the bar closed on Ctrl-C too, so the CLI's one-line message starts a fresh line
            if n <= 1 or len(jobs) <= 1:
                for d in map(_work, jobs):
                    _append(writer, d, bar)
            else:
                with mp.get_context("spawn").Pool(n, initializer=_init_worker) as pool:
                    for d in pool.imap(_work, jobs, chunksize=1):  # in order: files as for n = 1
                        _append(writer, d, bar)
        finally:
            bar.close()
        writer.reorder([t.demo_id for t in tasks])  # re-collected demos go back to their place
    return len(todo)


def _check_resumable(preset: Preset, jsonl: Path, tasks: list[DemoTask], done: set[str]) -> None:
    """Refuse to resume a file made differently: other episodes, another demonstrator config or
    seed, another frame size (the file would mix two datasets)."""
    if not done:
        return
    wanted = {t.demo_id: t for t in tasks}
    stride = preset.demos.frame_stride
    size = (-(-preset.camera.height // stride), -(-preset.camera.width // stride))
    configs = {  # one per demonstrator, not one per line
        name: make_demonstrator(name, preset).config_dict()
        for name in {t.demonstrator for t in tasks}
    }
    for demo in DemoSet(jsonl):
        task = wanted.get(demo.demo_id)
        same = (
            task is not None
            and demo.episode == task.episode
            and demo.demonstrator_config == configs[task.demonstrator]
            and demo.seed == preset.seed
            and (demo.frames is None or (demo.frames["height"], demo.frames["width"]) == size)
        )
        if not same:
            raise ValueError(
                f"{jsonl}: demo {demo.demo_id!r} was collected with another episode, "
                "demonstrator config, seed or frame size than this preset gives (changed "
                "config?); delete the folder or use another --out"
            )


def _append(writer: DemoWriter, d: dict, bar) -> None:
    writer.append(Demo.from_dict(d))
    faults.point("demos: line appended")
    bar.update()


def _drop_damaged(writer: DemoWriter) -> None:
    """Drop the lines whose frames file is missing or no longer matches its checksum (each named
    in a warning), so that those demos are collected again."""
    bad = {}
    for lineno, demo in writer.lines():
        frames = demo.frames
        if frames is not None:
            path = writer.path.parent / frames["file"]
            if not path.is_file():
                bad[demo.demo_id] = f"{lineno}: frames {frames['file']} are missing"
            elif frames.get("sha256") != file_sha256(path):
                bad[demo.demo_id] = f"{lineno}: frames {frames['file']} are damaged"
    for message in bad.values():
        warnings.warn(f"{writer.path}:{message}; collecting that demo again", stacklevel=3)
    writer.drop(set(bad))


def collect_demos(preset: Preset, out: Path, force: bool = False) -> dict:
    """The `demos` stage: the raw human-like and oracle demonstrations of both splits, into
    out/demos/raw/ (resumable; see clcot_kit.core.stage)."""
    return run_stage("demos", preset, out, partial(_collect_stage, preset), force=force)


def _collect_stage(preset: Preset, stage: StageRun) -> dict:
    raw = stage.staging
    tasks = {}
    for split in ("train", "val"):
        tasks[split], tasks[f"oracle_{split}"] = raw_tasks(preset, split)
    stage.expect({f"{name}.jsonl": len(t) for name, t in tasks.items()})
    collected = {}
    for name, todo in tasks.items():
        desc = name.replace("oracle_", "oracle ") if "oracle" in name else f"human {name}"
        collected[name] = collect_file(preset, todo, raw / f"{name}.jsonl", desc)
    summary = summarize_raw(preset, raw)
    write_atomic(raw / "summary.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    write_atomic(raw / "demonstrators.md", demonstrator_table(summary) + "\n")
    print(demonstrator_table(summary))
    return {"collected_now": collected, "files": {k: v["demos"] for k, v in summary.items()}}


# ---- what was collected ---------------------------------------------------------------------
def task_outcome(demo: Demo, max_steps: int) -> dict:
    """The demonstration scored under the task's rules: a success after `max_steps` is a failure."""
    ok = demo.success and demo.n_steps <= max_steps
    return {
        "success": ok,
        "spl": float(demo.outcome["spl"]) if ok else 0.0,
        "soft_spl": float(demo.outcome["soft_spl"]) if demo.n_steps <= max_steps else 0.0,
        "object_category": demo.category,
    }


def summarize_raw(preset: Preset, raw: Path) -> dict:
    """Counts, defect proportions and SR / SPL (task rules, 95% bootstrap intervals) per file.

    `<split> (valid starts)` leaves out the episodes whose start was planted bad: the searcher is
    calibrated on those (the paper's human row is measured on valid episodes too)."""
    summary = {}
    for name in ("train", "val", "oracle_train", "oracle_val"):
        demos = load_demos(raw / f"{name}.jsonl")
        if not demos:
            continue
        summary[name] = _file_summary(preset, demos)
        valid = [d for d in demos if not d.planted]
        if len(valid) < len(demos) and valid:
            summary[f"{name} (valid starts)"] = _file_summary(preset, valid)
    return summary


def _file_summary(preset: Preset, demos: list[Demo]) -> dict:
    steps = np.array([d.n_steps for d in demos])
    records = [task_outcome(d, preset.task.max_steps) for d in demos]
    stats = metrics.summarize(records, metrics=("success", "spl", "soft_spl"), seed=preset.seed)
    return {
        "demos": len(demos),
        "failed": sum(not d.success for d in demos),
        "planted": sum(bool(d.planted) for d in demos),
        "over_max_steps": int((steps > preset.task.max_steps).sum()),
        "steps_mean": round(float(steps.mean()), 1),
        "metrics": {
            k: [round(m.mean, 4), round(m.low, 4), round(m.high, 4)]
            for k, m in stats.metrics.items()
        },
    }


def demonstrator_table(summary: dict) -> str:
    """Markdown: SR and SPL of each demonstrator beside the paper's human row."""
    lines = [
        "| Demonstrations | Episodes | SR % [95% CI] | SPL % [95% CI] | Paper humans SR / SPL |",
        "|---|---:|---|---|---|",
    ]
    for name, s in summary.items():
        sr, spl = s["metrics"]["success"], s["metrics"]["spl"]
        lines.append(
            f"| {name} | {s['demos']} | {100 * sr[0]:.1f} [{100 * sr[1]:.1f}, {100 * sr[2]:.1f}] | "
            f"{100 * spl[0]:.1f} [{100 * spl[1]:.1f}, {100 * spl[2]:.1f}] | "
            f"{100 * PAPER_HUMANS['success']:.1f} / {100 * PAPER_HUMANS['spl']:.1f} |"
        )
    return "\n".join(lines)
