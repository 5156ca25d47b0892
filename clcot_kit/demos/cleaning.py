"""Dataset cleaning (paper §IV-A) and the analogue of the paper's Table I.

Crowd-sourced demonstrations are messy: some searchers give up, some episodes start where the
agent's body cannot stand, some wander for a very long time. The paper (§IV-A): "we remove failed
trajectories, filter non-navigable starting positions, and cap all episodes to a maximum length of
500 steps ... balanced across object classes and scene types". Here that is:

1. **Defects** (`defects`), checked from the data and the world, never from the collector's
   `planted` notes (those only document what was planted on purpose, so a test can compare):

   ==================== ===================================================================
   failed               the demonstrator did not succeed (`outcome["success"]` is false)
   non_navigable_start  the agent's body at the start overlaps an obstacle (`physics.is_free`)
   unreachable_start    no goal view point can be reached from the start (geodesic inf)
   over_max_steps       more than `preset.cleaning.max_steps` actions (the paper's 500 cap)
   ==================== ===================================================================

   Removing long episodes, rather than cutting them at 500 steps, is the reading that keeps every
   kept trajectory a complete success: a cut trajectory would end without reaching the target.

2. **Balancing** (`clean`). Without it the commonest targets (chairs, pictures) dominate training,
   and a model learns the class prior instead of searching. No group keeps more than
   `ratio x median group count`; the excess is dropped at random with a generator seeded from
   `preset.seed`. Object classes are capped first, then scene types (`scene_type`), one pass each.

3. **Table I** (`build_datasets`). Every row is a spec of clcot_kit.core.datasets.DATASETS: the
   raw split it is cut from, its subset of scenes, its categories. The full training set is
   cleaned once; a subset row keeps the cleaned demonstrations of its first k scenes
   (`SplitConfig.subset_sizes`), so the sets stay nested as in the paper (cleaning each subset on
   its own would balance each differently and break nesting). The category rows split the
   cleaned HD-35k by target: the seen classes to train on, the unseen ones to test object
   generalisation (in the paper C16 + C05 = cleaned HD-35k). clcot_kit.demos.table_one cuts the
   rows, guards them against leakage and lays them out as Table I.

`run_cleaning(preset, out)` (the `clean` stage) does all of it on `out/demos/raw/{train,val}.jsonl`
and writes `out/demos/clean/`: one JSONL per dataset, `table_one.md` and `summary.json`,
byte-identical for the same inputs. It refuses raw demonstrations that are unfinished, out of date
or damaged (clcot_kit.core.stage checks the demos manifest), and a demo id that appears twice
(naming `file:line`); `clean_folder` is the same work on any two folders, without the checks.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from statistics import median

import numpy as np

from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.core.stage import StageRun, run_stage
from clcot_kit.demos import files as demo_store
from clcot_kit.demos.record import Demo
from clcot_kit.demos.table_one import (
    Dataset,
    check_split_scenes,
    datasets_from,
    table_one,
    table_one_markdown,
)
from clcot_kit.sim.house import load_scene
from clcot_kit.sim.scene import Scene
from clcot_kit.sim.world import get_world

DEFECTS = ("failed", "non_navigable_start", "unreachable_start", "over_max_steps")
"""Defect names in the paper's order (the order `defects` reports them)."""
BALANCE_REASONS = ("balance_class", "balance_scene_type")
"""Removal reasons of the balancing step."""
REASONS = DEFECTS + BALANCE_REASONS
SCENE_TYPES = ("compact", "medium", "large")
"""The `scene_type` bins, smallest first."""

_BALANCE_STREAM = 0xBA1A  # separates the balancing generator from other users of preset.seed


# ---- defects ----------------------------------------------------------------------------------
def scene_type(scene: Scene) -> str:
    """Bin a house by its number of rooms (hallway included): compact <= 7, medium 8-9, large >= 10.

    MP3D scenes range from small apartments to mansions with dozens of regions; a model trained only
    on one kind meets a different search problem (few rooms to try vs. long corridors) in the other,
    so the paper balances across scene types. Room count is the simplest size measure a student
    can check on the floor plan. The bins split `small`'s 7-10-room houses into all three types
    (tiny's 3-4-room houses are all compact; paper's 7-14 span all three)."""
    n_rooms = len(scene.rooms)
    if n_rooms <= 7:
        return "compact"
    return "medium" if n_rooms <= 9 else "large"


def defects(demo: Demo, preset: Preset) -> list[str]:
    """The defects of one demonstration, in the paper's order (see DEFECTS); [] if it is clean."""
    episode = demo.episode
    if episode.preset != preset.name:
        raise ValueError(
            f"demo {demo.demo_id!r}: its episode was made with preset {episode.preset!r} but "
            f"cleaning runs with preset {preset.name!r} (the scene id alone does not fix the house)"
        )
    world = get_world(episode.scene_id, preset)
    x, y = episode.start_position
    found = []
    if not demo.success:
        found.append("failed")
    if not _on_floor(world, x, y) or not world.physics.is_free(x, y):
        found.append("non_navigable_start")
    if math.isinf(world.distance_to_goal(episode.object_category, x, y)):
        found.append("unreachable_start")
    if demo.n_steps > preset.cleaning.max_steps:
        found.append("over_max_steps")
    return found


def _on_floor(world, x: float, y: float) -> bool:
    """Inside a room or a doorway of the house: outside it nothing overlaps, yet it is no floor."""
    row, col = world.navgrid.world_to_cell(x, y)
    h, w = world.navgrid.shape
    return 0 <= row < h and 0 <= col < w and bool(world.navgrid.inside[row, col])


# ---- cleaning ---------------------------------------------------------------------------------
@dataclass
class CleanResult:
    """What `clean` kept and why it removed the rest."""

    kept: list[Demo]
    """Surviving demonstrations, in input order."""
    removed: dict[str, list[str]]
    """demo_id -> reasons: its defects (several possible), or one balancing reason."""
    reason_counts: dict[str, int]
    """Demonstrations per reason, every reason listed (a demo with two defects counts twice)."""
    categories_before: dict[str, int]
    categories_after: dict[str, int]
    """Demonstrations per target class, before cleaning and after (for the class-balance plot)."""
    scene_types_before: dict[str, int]
    scene_types_after: dict[str, int]
    """Demonstrations per scene type, before and after."""
    caps: dict[str, int]
    """The group size cap each balancing step used (absent when balancing was off)."""

    def to_summary(self) -> dict:
        """JSON-ready counts (no Demo objects)."""
        return {
            "n_raw": sum(self.categories_before.values()),
            "n_kept": len(self.kept),
            "n_removed": len(self.removed),
            "reason_counts": dict(self.reason_counts),
            "categories_before": dict(self.categories_before),
            "categories_after": dict(self.categories_after),
            "scene_types_before": dict(self.scene_types_before),
            "scene_types_after": dict(self.scene_types_after),
            "caps": dict(self.caps),
            "removed": {k: list(v) for k, v in sorted(self.removed.items())},
        }


def clean(demos: Iterable[Demo], preset: Preset, *, balance: bool = True) -> CleanResult:
    """Remove every demo with a defect, then (if `balance`) cap object classes and scene types."""
    demos = list(demos)
    _check_unique_ids(demos)
    removed: dict[str, list[str]] = {}
    kept = []
    for demo in demos:
        found = defects(demo, preset)
        if found:
            removed[demo.demo_id] = found
        else:
            kept.append(demo)
    scene_type_of = partial(_scene_type_of, preset=preset)
    caps: dict[str, int] = {}
    if balance:
        cfg = preset.cleaning
        rng = np.random.default_rng([preset.seed, _BALANCE_STREAM])
        steps = [
            ("balance_class", _category_of, cfg.class_balance_ratio),
            ("balance_scene_type", scene_type_of, cfg.scene_type_balance_ratio),
        ]
        for reason, key, ratio in steps:
            kept, dropped, caps[reason] = _cap_groups(kept, key, ratio, rng)
            removed.update({d.demo_id: [reason] for d in dropped})
    reason_counts = Counter(r for reasons in removed.values() for r in reasons)
    return CleanResult(
        kept=kept,
        removed=removed,
        reason_counts={r: reason_counts.get(r, 0) for r in REASONS},
        categories_before=_count(demos, _category_of),
        categories_after=_count(kept, _category_of, keys={d.category for d in demos}),
        scene_types_before=_count(demos, scene_type_of, keys=SCENE_TYPES),
        scene_types_after=_count(kept, scene_type_of, keys=SCENE_TYPES),
        caps=caps,
    )


def _cap_groups(
    demos: list[Demo], key: Callable[[Demo], str], ratio: float, rng: np.random.Generator
) -> tuple[list[Demo], list[Demo], int]:
    """Keep at most floor(ratio x median group size) per group; drop the excess at random."""
    groups: dict[str, list[int]] = {}
    for i, demo in enumerate(demos):
        groups.setdefault(key(demo), []).append(i)
    if not groups:
        return demos, [], 0
    # the small epsilon keeps e.g. 1.5 x 2 from flooring to 2 through float rounding
    cap = math.floor(ratio * median(len(m) for m in groups.values()) + 1e-9)
    drop: set[int] = set()
    for name in sorted(groups):  # sorted: the generator's draws do not depend on dict order
        members = groups[name]
        if len(members) > cap:
            order = rng.permutation(len(members))
            drop.update(members[j] for j in order[: len(members) - cap])
    kept = [d for i, d in enumerate(demos) if i not in drop]
    dropped = [d for i, d in enumerate(demos) if i in drop]
    return kept, dropped, cap


def _category_of(demo: Demo) -> str:
    return demo.category


def _scene_type_of(demo: Demo, preset: Preset) -> str:
    return scene_type(load_scene(demo.scene_id, preset))


def _count(
    demos: list[Demo], key: Callable[[Demo], str], keys: Iterable[str] = ()
) -> dict[str, int]:
    """Demonstrations per key, sorted; every one of `keys` appears (0 if absent), for plots."""
    counts = Counter(key(d) for d in demos)
    return {k: counts.get(k, 0) for k in sorted(set(counts) | set(keys))}


def _check_unique_ids(demos: list[Demo]) -> None:
    seen: set[str] = set()
    for demo in demos:
        if demo.demo_id in seen:
            raise ValueError(f"demo id {demo.demo_id!r} appears twice; ids must be unique")
        seen.add(demo.demo_id)


# ---- Table I datasets -------------------------------------------------------------------------
def build_datasets(
    raw_train: Iterable[Demo], raw_val: Iterable[Demo], preset: Preset
) -> dict[str, Dataset]:
    """The Table I rows of DATASETS, in the table's order (see the module docstring)."""
    raw = {"train": list(raw_train), "val": list(raw_val)}
    cleaned = clean_sources(raw, preset)
    return datasets_from(raw, {split: result.kept for split, result in cleaned.items()}, preset)


def clean_sources(raw: dict[str, list[Demo]], preset: Preset) -> dict[str, CleanResult]:
    """Clean each raw split once (`train`, `val`), after checking that its scenes are its own."""
    check_split_scenes(raw, preset)
    return {
        "train": clean(raw["train"], preset),
        # Val is the benchmark: only broken episodes go. Balancing would change which episodes
        # are measured, so results would no longer compare with other runs on the same scenes.
        # (The paper does not say how it cleaned MP3D-Val; its target count stays 21, which fits.)
        "val": clean(raw["val"], preset, balance=False),
    }


# ---- the pipeline stage -----------------------------------------------------------------------
def run_cleaning(preset: Preset, out: str | Path, force: bool = False) -> dict:
    """The `clean` stage: `out/demos/raw/` (complete, current and intact, or it refuses) cleaned
    into `out/demos/clean/` through clcot_kit.core.stage; returns a short summary."""
    out = Path(out)
    build = partial(_clean_stage, preset, out / "demos" / "raw")
    return run_stage("clean", preset, out, build, force=force)


def _clean_stage(preset: Preset, raw_dir: Path, stage: StageRun) -> dict:
    return clean_folder(preset, raw_dir, stage.staging)


def clean_folder(preset: Preset, raw_dir: Path, clean_dir: Path) -> dict:
    """Clean `raw_dir/{train,val}.jsonl` into `clean_dir` (see the module docstring): one JSONL
    per dataset, table_one.md, summary.json. Returns cleaned counts and removals per reason."""
    raw = {}
    for split in ("train", "val"):
        path = raw_dir / f"{split}.jsonl"
        if not path.is_file():
            raise ValueError(f"no raw demonstrations {path}")
        demo_set = demo_store.DemoSet(path, errors="raise")
        demo_set.check_unique()  # names file:line; clean() itself only sees demos
        raw[split] = list(demo_set)
    cleaned = clean_sources(raw, preset)
    datasets = datasets_from(raw, {split: result.kept for split, result in cleaned.items()}, preset)
    for ds in datasets.values():
        # frames paths are relative to the raw folder; save_demos rewrites them for clean/
        demo_store.save_demos(clean_dir / _file_name(ds), ds.cleaned, frames_root=raw_dir)
    rows = table_one(datasets)
    write_atomic(clean_dir / "table_one.md", table_one_markdown(rows, preset.name))
    train, val = cleaned["train"], cleaned["val"]
    summary = {
        "preset": preset.name,
        "seed": preset.seed,
        "max_steps": preset.cleaning.max_steps,
        "files": {ds.name: _file_name(ds) for ds in datasets.values()},
        "train": train.to_summary(),
        "val": val.to_summary(),
        "rows": rows,
    }
    write_atomic(clean_dir / "summary.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    return {
        "cleaned": {name: len(ds.cleaned) for name, ds in datasets.items()},
        "removed_train": train.reason_counts,
        "removed_val": {r: val.reason_counts[r] for r in DEFECTS},
    }


def _file_name(ds: Dataset) -> str:
    """The row's file in `demos/clean/`: its spec's key (what `--dataset` and QA data use)."""
    return f"{ds.spec.key}.jsonl"
