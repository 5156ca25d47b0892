"""Why do two demonstration sets score differently? Per-demonstration facts and their comparison.

The human-like searcher (clcot_kit.demos.searcher) was calibrated on validation episodes to the
paper's human row (Table III, "Humans"), yet its training demonstrations may score a different SPL.
SPL = success x d0 / max(d0, L) only prices walking (turns and tilts in place add nothing to L),
so a gap between two sets comes from where they walk: how far the starts are (d0), how big the
houses are (more rooms to try before the target shows up), and how often the searcher fails.
This module measures those per demonstration (`demo_facts`) and compares sets:

- `compare` / `format_comparison`: the means side by side (a markdown table);
- `by_group`: SPL (or any fact) per scene type, room count, start-distance bin, house;
- `reweighted`: one set's SPL with another set's mix of a grouping (post-stratification): "what
  would the training SPL be with validation's mix of scene types and start distances?";
- `per_house`, `trend`: one point per house (floor area against SPL) and the line through them;
- `step_parts`: where the steps go (opening look-around, other turns and tilts, forward moves);
- `scene_types_by_split`: which houses of a preset fall in each scene type;
- `house_bootstrap`: an interval that resamples houses, not episodes. Episodes of one house share
  its layout, so with a handful of houses the per-episode interval is too narrow;
- `run_searcher`: the searcher (any `SearcherConfig`) on a few episodes, without frames, for
  trying configurations in the notebook's exercises.

Facts are computed on the task's rules (a success after `preset.task.max_steps` is a failure, as
in `collect.summarize_raw`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.config import Preset
from clcot_kit.core.config_demos import SearcherConfig
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.cleaning import SCENE_TYPES, scene_type
from clcot_kit.demos.collect import task_outcome
from clcot_kit.demos.record import Demo
from clcot_kit.demos.rollout import DemoTask, run_demo
from clcot_kit.demos.searcher import HumanLikeSearcher
from clcot_kit.sim.house import load_scene, scene_ids
from clcot_kit.sim.metrics import MetricSummary

IN_PLACE = (TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN)
"""Actions that do not move the body: they cost steps but no path length, hence no SPL."""
DISTANCE_EDGES = (0.0, 2.0, 4.0, 6.0, 9.0)
"""Default start-distance bins (metres; the last bin is open-ended). Two-metre bins up to 6 m
hold tens of demonstrations each on `small`; longer starts are rarer, so they share wider bins."""


@dataclass(frozen=True)
class DemoFacts:
    """What one demonstration did, and in which house (one row of the comparison)."""

    demo_id: str
    split: str
    scene_id: str
    category: str
    n_rooms: int
    """Rooms of the house, hallway included (what `cleaning.scene_type` bins)."""
    floor_area: float
    """Sum of the rooms' floor areas, square metres."""
    scene_type: str
    """`compact`, `medium` or `large` (`cleaning.scene_type`)."""
    start_distance: float
    """Geodesic distance from the start to the nearest goal view point (d0), metres."""
    steps: int
    forward_steps: int
    in_place_steps: int
    """Turns and tilts (`IN_PLACE`)."""
    opening_turns: int
    """Turns before the first other action."""
    opening_look_around: bool
    """Whether those turns make a full circle (360° / `preset.agent.turn_angle` turns): the
    searcher's opening panorama."""
    first_sight: int | None
    """First step whose frame shows a target (task's `min_visible_fraction`); None if never."""
    path_length: float
    """Metres walked (L of SPL)."""
    success: bool
    """Success under the task's rules (`collect.task_outcome`)."""
    spl: float
    """SPL under the task's rules (0 for a failure)."""


def demo_facts(demo: Demo, preset: Preset) -> DemoFacts:
    """The facts of one demonstration with a valid start (its episode must reach the goal)."""
    d0 = demo.episode.geodesic_distance
    if not (math.isfinite(d0) and d0 > 0):
        raise ValueError(
            f"demo {demo.demo_id!r}: start distance {d0!r} is not a reachable start; leave out "
            "planted bad starts (`demo.planted`) before measuring"
        )
    scene = load_scene(demo.scene_id, preset)
    shown = [i for i, v in enumerate(demo.target_visible) if v >= preset.task.min_visible_fraction]
    turns = (TURN_LEFT, TURN_RIGHT)
    opening = next((i for i, a in enumerate(demo.actions) if a not in turns), demo.n_steps)
    outcome = task_outcome(demo, preset.task.max_steps)
    return DemoFacts(
        demo_id=demo.demo_id,
        split=demo.split,
        scene_id=demo.scene_id,
        category=demo.category,
        n_rooms=len(scene.rooms),
        floor_area=round(sum(r.area for r in scene.rooms), 3),
        scene_type=scene_type(scene),
        start_distance=float(d0),
        steps=demo.n_steps,
        forward_steps=sum(a == MOVE_FORWARD for a in demo.actions),
        in_place_steps=sum(a in IN_PLACE for a in demo.actions),
        opening_turns=opening,
        opening_look_around=opening >= round(360 / preset.agent.turn_angle),
        first_sight=shown[0] if shown else None,
        path_length=float(demo.outcome["path_length"]),
        success=bool(outcome["success"]),
        spl=float(outcome["spl"]),
    )


def facts(demos: Iterable[Demo], preset: Preset) -> list[DemoFacts]:
    """`demo_facts` of every demonstration with a valid start; planted bad starts are left out
    (their d0 is undefined, and `summarize_raw`'s "(valid starts)" rows leave them out too)."""
    return [demo_facts(d, preset) for d in demos if not d.planted]


# ---- comparing sets ---------------------------------------------------------------------------
COMPARED = (
    ("demonstrations", "demonstrations"),
    ("houses", "houses"),
    ("rooms", "rooms per house (mean over demos)"),
    ("floor_area", "floor area, m² (mean over demos)"),
    ("start_distance", "start distance d0, m (mean)"),
    ("steps", "steps (mean)"),
    ("forward_steps", "forward steps (mean)"),
    ("in_place_share", "turns and tilts, share of steps"),
    ("opening_look_around", "opening look-around (a full circle), share of demos"),
    ("first_sight", "first sight of a target, step (median)"),
    ("excess_path", "walked beyond d0 on successes, m (mean)"),
    ("success", "SR"),
    ("spl", "SPL"),
)
"""The rows of `compare`: key, label."""


def compare(sets: dict[str, Sequence[DemoFacts]]) -> dict[str, dict[str, float]]:
    """Per set (name -> facts), the means of `COMPARED` (key -> value); empty sets are skipped."""
    out = {}
    for name, rows in sets.items():
        if not rows:
            continue
        ok = [r for r in rows if r.success]
        sights = [r.first_sight for r in rows if r.first_sight is not None]
        out[name] = {
            "demonstrations": len(rows),
            "houses": len({r.scene_id for r in rows}),
            "rooms": _mean(r.n_rooms for r in rows),
            "floor_area": _mean(r.floor_area for r in rows),
            "start_distance": _mean(r.start_distance for r in rows),
            "steps": _mean(r.steps for r in rows),
            "forward_steps": _mean(r.forward_steps for r in rows),
            "in_place_share": sum(r.in_place_steps for r in rows) / sum(r.steps for r in rows),
            "opening_look_around": _mean(r.opening_look_around for r in rows),
            "first_sight": float(np.median(sights)) if sights else math.nan,
            "excess_path": _mean(r.path_length - r.start_distance for r in ok) if ok else math.nan,
            "success": _mean(r.success for r in rows),
            "spl": _mean(r.spl for r in rows),
        }
    return out


def format_comparison(table: dict[str, dict[str, float]]) -> str:
    """`compare`'s result as a markdown table, one column per set."""
    names = list(table)
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for key, label in COMPARED:
        cells = [_fmt(key, table[n][key]) for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fmt(key: str, value: float) -> str:
    if isinstance(value, int) or key in ("demonstrations", "houses"):
        return str(int(value))
    if math.isnan(value):
        return "–"
    if key in ("in_place_share", "opening_look_around", "success", "spl"):
        return f"{100 * value:.1f}%"
    return f"{value:.1f}"


def _mean(values: Iterable[float]) -> float:
    values = [float(v) for v in values]
    return sum(values) / len(values)


# ---- groups -----------------------------------------------------------------------------------
def distance_bin(d0: float, edges: Sequence[float] = DISTANCE_EDGES) -> str:
    """The label of the start-distance bin holding `d0`: '2-4 m', ..., '9+ m' for the last."""
    if not edges or list(edges) != sorted(edges) or d0 < edges[0]:
        raise ValueError(f"distance {d0!r} is not in the bins {list(edges)} (sorted, from 0)")
    i = int(np.searchsorted(edges, d0, side="right")) - 1
    if i == len(edges) - 1:
        return f"{edges[-1]:g}+ m"
    return f"{edges[i]:g}-{edges[i + 1]:g} m"


def distance_bins(edges: Sequence[float] = DISTANCE_EDGES) -> list[str]:
    """Every label of `distance_bin`, nearest first (for plot axes)."""
    return [distance_bin(e, edges) for e in edges]


Key = str | Callable[[DemoFacts], object]


def _key_fn(key: Key) -> Callable[[DemoFacts], object]:
    if callable(key):
        return key
    if key == "distance_bin":
        return lambda r: distance_bin(r.start_distance)
    names = [f.name for f in fields(DemoFacts)]
    if key not in names:
        raise ValueError(f"unknown grouping {key!r}; use a function or one of {names}")
    return lambda r: getattr(r, key)


def by_group(rows: Sequence[DemoFacts], key: Key, metric: str = "spl") -> dict[object, dict]:
    """Per group of `key` (a DemoFacts field, "distance_bin", or a function of a row): the count
    `n` and the `mean` of `metric` (a numeric DemoFacts field). Groups sorted by their key."""
    if metric not in {f.name for f in fields(DemoFacts)}:
        raise ValueError(f"unknown metric {metric!r}; use a numeric field of DemoFacts")
    fn = _key_fn(key)
    groups: dict[object, list[float]] = {}
    for r in rows:
        groups.setdefault(fn(r), []).append(float(getattr(r, metric)))
    return {k: {"n": len(v), "mean": _mean(v)} for k, v in sorted(groups.items())}


def reweighted(
    rows: Sequence[DemoFacts], target: Sequence[DemoFacts], key: Key, metric: str = "spl"
) -> dict:
    """The mean `metric` of `rows` if they had `target`'s mix of `key` groups: each group's mean in
    `rows`, weighted by its share of `target`. Target groups that `rows` lacks cannot be
    reweighted; they are left out and `coverage` (the target share that was covered) says how
    much. Returns {"mean", "coverage", "missing"}."""
    if not rows or not target:
        raise ValueError("reweighted needs demonstrations in both sets")
    mine = by_group(rows, key, metric)
    theirs = by_group(target, key, metric)
    covered = {k: g["n"] for k, g in theirs.items() if k in mine}
    if not covered:
        raise ValueError(f"the two sets share no group of {key!r}; nothing to reweight")
    total = sum(covered.values())
    mean = sum(mine[k]["mean"] * n for k, n in covered.items()) / total
    return {
        "mean": mean,
        "coverage": total / len(target),
        "missing": sorted(str(k) for k in theirs if k not in mine),
    }


def step_parts(rows: Sequence[DemoFacts]) -> dict[str, float]:
    """Where a demonstration's steps go, on average: the opening look-around, other turns and
    tilts, forward moves (and the final stop, the rest). Only forward moves lengthen L."""
    if not rows:
        raise ValueError("step_parts needs at least one demonstration")
    return {
        "opening look-around": _mean(r.opening_turns for r in rows),
        "other turns and tilts": _mean(r.in_place_steps - r.opening_turns for r in rows),
        "forward": _mean(r.forward_steps for r in rows),
    }


def per_house(rows: Sequence[DemoFacts]) -> list[dict]:
    """One dict per house: scene_id, split, n_rooms, floor_area, scene_type, demos, spl, success."""
    houses: dict[str, list[DemoFacts]] = {}
    for r in rows:
        houses.setdefault(r.scene_id, []).append(r)
    return [
        {
            "scene_id": scene,
            "split": group[0].split,
            "n_rooms": group[0].n_rooms,
            "floor_area": group[0].floor_area,
            "scene_type": group[0].scene_type,
            "demos": len(group),
            "spl": _mean(r.spl for r in group),
            "success": _mean(r.success for r in group),
        }
        for scene, group in sorted(houses.items())
    ]


def trend(houses: Sequence[dict], x: str = "floor_area", y: str = "spl") -> tuple[float, float]:
    """Least-squares line `y = slope * x + intercept` over houses (`per_house` rows, one point
    each, so a house with many demonstrations does not count more). Needs two x values."""
    xs = np.array([h[x] for h in houses], float)
    ys = np.array([h[y] for h in houses], float)
    if len(set(xs.tolist())) < 2:
        raise ValueError(f"a trend needs houses with at least two values of {x!r}, got {xs}")
    slope, intercept = np.polyfit(xs, ys, 1)
    return float(slope), float(intercept)


def house_bootstrap(
    rows: Sequence[DemoFacts],
    metric: str = "spl",
    n_boot: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> MetricSummary:
    """Mean of `metric` with a percentile interval that resamples whole houses (a cluster
    bootstrap): the answer to "would other houses of this kind score the same?". One house gives
    a zero-width interval: there is no spread between houses to measure."""
    if not rows:
        raise ValueError("house_bootstrap needs at least one demonstration")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    groups: dict[str, list[float]] = {}
    for r in rows:
        groups.setdefault(r.scene_id, []).append(float(getattr(r, metric)))
    sums = np.array([sum(v) for v in groups.values()])
    counts = np.array([len(v) for v in groups.values()])
    idx = np.random.default_rng(seed).integers(0, len(sums), size=(int(n_boot), len(sums)))
    means = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)  # a demo-weighted mean per resample
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return MetricSummary(float(sums.sum() / counts.sum()), float(low), float(high))


def scene_types_by_split(preset: Preset) -> dict[str, dict[str, list[tuple[str, int]]]]:
    """Per split (`train`, `val`), per scene type (every one of `cleaning.SCENE_TYPES`, empty
    ones kept so a missing type shows): its houses as (scene id, room count)."""
    out: dict[str, dict[str, list[tuple[str, int]]]] = {}
    for split in ("train", "val"):
        types: dict[str, list[tuple[str, int]]] = {t: [] for t in SCENE_TYPES}
        for scene_id in scene_ids(preset.splits)[split]:
            scene = load_scene(scene_id, preset)
            types[scene_type(scene)].append((scene_id, len(scene.rooms)))
        out[split] = types
    return out


# ---- trying searcher configurations -----------------------------------------------------------
def run_searcher(
    preset: Preset,
    episodes: Sequence[EpisodeRecord],
    config: SearcherConfig | None = None,
    seed: int | None = None,
) -> list[Demo]:
    """The human-like searcher with `config` on `episodes`, to the raw step limit and without
    frames: the demonstrations to pass to `facts`. `config=None` is what collection uses
    (`preset.searcher`), so with it the raw demonstrations of those episodes come back exactly.
    The searcher is seeded per episode from `seed` (default the preset's)."""
    config = config or preset.searcher
    seed = preset.seed if seed is None else seed
    demos = []
    for episode in episodes:
        split = episode.episode_id.split("_", 1)[0]
        task = DemoTask(episode.episode_id, split if split in ("train", "val") else "val",
                        episode, "human_like")  # fmt: skip
        demos.append(run_demo(preset, task, None, agent=HumanLikeSearcher(config, seed=seed)))
    return demos
