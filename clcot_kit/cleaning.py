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

3. **Table I** (`build_datasets`, `table_one`). The full training set is cleaned once; the
   HD-35k/50k/70k analogues are its first k scenes, so the sets stay nested as in the paper
   (cleaning each subset on its own would balance each differently and break nesting).
   HD-35k-C16 / C05 split the cleaned HD-35k by target: the 16 seen classes to train on, the 5
   unseen ones to test object generalisation (in the paper 20,595 + 5,922 = 26,517 = cleaned
   HD-35k). Leakage guards make a validation scene in a training set, or a category on the wrong
   side of the seen/unseen split, an error rather than an inflated result.

`run_cleaning(preset, out)` does all of it on `out/demos/raw/{train,val}.jsonl` and writes
`out/demos/clean/`: one JSONL per dataset, `table_one.md` and `summary.json`, byte-identical for the
same inputs.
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

from clcot_kit import demo_files as demo_store
from clcot_kit.config import Preset
from clcot_kit.demos import Demo
from clcot_kit.episodes import write_atomic
from clcot_kit.house import load_scene, scene_ids
from clcot_kit.layout import SEEN_CATEGORIES, UNSEEN_CATEGORIES
from clcot_kit.scene import Scene
from clcot_kit.world import get_world

DEFECTS = ("failed", "non_navigable_start", "unreachable_start", "over_max_steps")
"""Defect names in the paper's order (the order `defects` reports them)."""
BALANCE_REASONS = ("balance_class", "balance_scene_type")
"""Removal reasons of the balancing step."""
REASONS = DEFECTS + BALANCE_REASONS
SCENE_TYPES = ("compact", "medium", "large")
"""The `scene_type` bins, smallest first."""

TABLE_ORDER = ("HD-70k", "HD-50k", "HD-35k", "Val", "HD-35k-C16", "HD-35k-C05")
FILE_NAMES = {"HD-70k": "hd70k.jsonl", "HD-50k": "hd50k.jsonl", "HD-35k": "hd35k.jsonl",
              "Val": "val.jsonl", "HD-35k-C16": "hd35k_c16.jsonl",
              "HD-35k-C05": "hd35k_c05.jsonl"}  # fmt: skip
"""Cleaned file name per dataset, in `out/demos/clean/`."""
SCENE_GENERALISATION = ("HD-70k", "HD-50k", "HD-35k", "Val")

# Table I of the paper, transcribed from the .tex. (raw, cleaned); None where the paper prints one
# number: C16/C05 give only the cleaned count, Val only one target count.
PAPER_TABLE_ONE: dict[str, dict] = {
    "HD-70k": {"dataset": "MP3D-HD-70k", "split": "Train", "scenes": 56,
               "episodes": (70176, 53827), "targets": (28, 21)},
    "HD-50k": {"dataset": "MP3D-HD-50k", "split": "Train", "scenes": 40,
               "episodes": (49778, 37925), "targets": (28, 21)},
    "HD-35k": {"dataset": "MP3D-HD-35k", "split": "Train", "scenes": 28,
               "episodes": (34641, 26517), "targets": (28, 21)},
    "Val": {"dataset": "MP3D-Val", "split": "Test", "scenes": 11,
            "episodes": (2195, 1148), "targets": (21, None)},
    "HD-35k-C16": {"dataset": "MP3D-HD-35k-C16", "split": "Train", "scenes": 28,
                   "episodes": (None, 20595), "targets": (None, 16)},
    "HD-35k-C05": {"dataset": "MP3D-HD-35k-C05", "split": "Test", "scenes": 28,
                   "episodes": (None, 5922), "targets": (None, 5)},
}  # fmt: skip

_BALANCE_STREAM = 0xBA1A  # separates the balancing generator from other users of preset.seed


# ---- defects ----------------------------------------------------------------------------------
def scene_type(scene: Scene) -> str:
    """Bin a house by its number of rooms (hallway included): compact <= 4, medium 5-7, large >= 8.

    MP3D scenes range from small apartments to mansions with dozens of regions; a model trained only
    on one kind meets a different search problem (few rooms to try vs. long corridors) in the other,
    so the paper balances across scene types. Room count is the simplest size measure a student
    can check on the floor plan."""
    n_rooms = len(scene.rooms)
    if n_rooms <= 4:
        return "compact"
    return "medium" if n_rooms <= 7 else "large"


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
@dataclass
class Dataset:
    """One row of Table I: a scene set, its raw and cleaned demonstrations."""

    name: str
    """`HD-70k`, `HD-50k`, `HD-35k`, `Val`, `HD-35k-C16` or `HD-35k-C05`."""
    role: str
    """`Train` or `Test` (Table I's Split column)."""
    scene_ids: list[str]
    """The scenes of the split (all of them, whether or not they hold a demonstration)."""
    raw: list[Demo]
    cleaned: list[Demo]
    cleaning: CleanResult
    """The cleaning run the cleaned demos come from (shared by every training row)."""

    @property
    def targets_raw(self) -> list[str]:
        """Distinct target categories among the raw demonstrations."""
        return sorted({d.category for d in self.raw})

    @property
    def targets_cleaned(self) -> list[str]:
        return sorted({d.category for d in self.cleaned})


def build_datasets(
    raw_train: Iterable[Demo], raw_val: Iterable[Demo], preset: Preset
) -> dict[str, Dataset]:
    """The six Table I rows, in the table's order (see the module docstring)."""
    raw_train, raw_val = list(raw_train), list(raw_val)
    ids = scene_ids(preset.splits)
    _check_scenes(raw_train, ids["train"], ids["val"], "raw training set")
    _check_scenes(raw_val, ids["val"], ids["train"], "raw validation set")
    sizes = sorted(preset.splits.subset_sizes)
    if len(sizes) != 3:
        raise ValueError(
            f"splits.subset_sizes {preset.splits.subset_sizes} must hold three sizes, the "
            f"analogues of MP3D-HD-35k/50k/70k"
        )
    train = clean(raw_train, preset)
    # Val is the benchmark: only broken episodes go. Balancing would change which episodes are
    # measured, so results would no longer compare with other runs on the same validation scenes.
    # (The paper does not say how 2,195 became 1,148; its target count stays 21, which fits.)
    val = clean(raw_val, preset, balance=False)
    rows: dict[str, Dataset] = {}
    for name, k in zip(("HD-35k", "HD-50k", "HD-70k"), sizes, strict=True):
        scenes = ids[f"train_{k}"]
        rows[name] = Dataset(
            name,
            "Train",
            scenes,
            _in_scenes(raw_train, scenes),
            _in_scenes(train.kept, scenes),
            train,
        )
    rows["Val"] = Dataset("Val", "Test", ids["val"], raw_val, val.kept, val)
    rows["HD-35k-C16"] = _by_category(rows["HD-35k"], "HD-35k-C16", "Train", SEEN_CATEGORIES)
    rows["HD-35k-C05"] = _by_category(rows["HD-35k"], "HD-35k-C05", "Test", UNSEEN_CATEGORIES)
    check_leakage(rows, preset)
    return {name: rows[name] for name in TABLE_ORDER}


def check_leakage(datasets: dict[str, Dataset], preset: Preset) -> None:
    """Raise ValueError if a validation scene is in a training row (or a training scene in Val),
    an unseen category is in HD-35k-C16, or a seen category is in HD-35k-C05."""
    ids = scene_ids(preset.splits)
    val_scenes, train_scenes = set(ids["val"]), set(ids["train"])
    for name, ds in datasets.items():
        forbidden = train_scenes if name == "Val" else val_scenes
        used = set(ds.scene_ids) | {d.scene_id for d in ds.raw + ds.cleaned}
        if used & forbidden:
            what = "training" if name == "Val" else "validation"
            raise ValueError(
                f"leakage: dataset {name} holds {what} scene(s) {sorted(used & forbidden)}"
            )
    for name, allowed in (("HD-35k-C16", SEEN_CATEGORIES), ("HD-35k-C05", UNSEEN_CATEGORIES)):
        if name not in datasets:
            continue
        ds = datasets[name]
        wrong = sorted({d.category for d in ds.raw + ds.cleaned} - set(allowed))
        if wrong:
            raise ValueError(
                f"leakage: dataset {name} holds categories {wrong}; allowed: {sorted(allowed)}"
            )


def _check_scenes(demos: list[Demo], allowed: list[str], forbidden: list[str], what: str) -> None:
    for demo in demos:
        if demo.scene_id in forbidden:
            raise ValueError(
                f"leakage: the {what} holds demo {demo.demo_id!r} in scene {demo.scene_id}, "
                f"which belongs to the other split"
            )
        if demo.scene_id not in allowed:
            raise ValueError(
                f"the {what} holds demo {demo.demo_id!r} in scene {demo.scene_id!r}; allowed "
                f"scenes: {allowed[0]} ... {allowed[-1]}"
            )


def _in_scenes(demos: list[Demo], scenes: list[str]) -> list[Demo]:
    wanted = set(scenes)
    return [d for d in demos if d.scene_id in wanted]


def _by_category(base: Dataset, name: str, role: str, categories: tuple[str, ...]) -> Dataset:
    keep = set(categories)
    raw = [d for d in base.raw if d.category in keep]
    cleaned = [d for d in base.cleaned if d.category in keep]
    return Dataset(name, role, list(base.scene_ids), raw, cleaned, base.cleaning)


# ---- Table I ----------------------------------------------------------------------------------
def table_one(datasets: dict[str, Dataset]) -> list[dict]:
    """One dict per Table I row (in the table's order): our counts beside the paper's."""
    rows = []
    for name in (n for n in TABLE_ORDER if n in datasets):
        ds, paper = datasets[name], PAPER_TABLE_ONE[name]
        rows.append({
            "group": "Scene generalization" if name in SCENE_GENERALISATION
            else "Object generalization",
            "split": ds.role,
            "dataset": name,
            "scenes": len(ds.scene_ids),
            "episodes_raw": len(ds.raw),
            "episodes_cleaned": len(ds.cleaned),
            "targets_raw": len(ds.targets_raw),
            "targets_cleaned": len(ds.targets_cleaned),
            # the paper gives C16 / C05 after cleaning only; so does our table
            "cleaned_only": name not in SCENE_GENERALISATION,
            "paper_dataset": paper["dataset"],
            "paper_scenes": paper["scenes"],
            "paper_episodes": list(paper["episodes"]),
            "paper_targets": list(paper["targets"]),
        })  # fmt: skip
    return rows


def format_table_one(rows: list[dict]) -> str:
    """A markdown table in Table I's layout, the paper's numbers in the columns on the right."""
    header = ["Split", "Dataset", "Scenes", "Episodes", "Targets",
              "Paper dataset", "Paper scenes", "Paper episodes", "Paper targets"]  # fmt: skip
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    group = None
    for row in rows:
        if row["group"] != group:
            group = row["group"]
            lines.append(f"| **{group}** |" + " |" * (len(header) - 1))
        raw_e = None if row["cleaned_only"] else row["episodes_raw"]
        raw_t = None if row["cleaned_only"] else row["targets_raw"]
        cells = [
            row["split"],
            row["dataset"],
            str(row["scenes"]),
            _raw_cleaned(raw_e, row["episodes_cleaned"]),
            _raw_cleaned(raw_t, row["targets_cleaned"]),
            row["paper_dataset"],
            str(row["paper_scenes"]),
            _raw_cleaned(*row["paper_episodes"]),
            _raw_cleaned(*row["paper_targets"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _raw_cleaned(raw: int | None, cleaned: int | None) -> str:
    """`70,176 (53,827)`; one number when the other is None."""
    if raw is None:
        return f"{cleaned:,}"
    return f"{raw:,}" if cleaned is None else f"{raw:,} ({cleaned:,})"


# ---- the pipeline stage -----------------------------------------------------------------------
def run_cleaning(preset: Preset, out: str | Path) -> dict:
    """Clean `out/demos/raw/{train,val}.jsonl` into `out/demos/clean/` (see the module docstring);
    return a short summary: cleaned count per dataset and removals per reason."""
    raw_dir, clean_dir = Path(out) / "demos" / "raw", Path(out) / "demos" / "clean"
    raw_train = list(demo_store.DemoSet(raw_dir / "train.jsonl", errors="raise"))
    raw_val = list(demo_store.DemoSet(raw_dir / "val.jsonl", errors="raise"))
    datasets = build_datasets(raw_train, raw_val, preset)
    for name, ds in datasets.items():
        # frames paths are relative to the raw folder; save_demos rewrites them for clean/
        demo_store.save_demos(clean_dir / FILE_NAMES[name], ds.cleaned, frames_root=raw_dir)
    rows = table_one(datasets)
    note = (
        f"# Table I analogue (preset `{preset.name}`)\n\n"
        "In parentheses: after cleaning (paper §IV-A). HD-35k-C16 / C05 give the cleaned count, "
        "as the paper does.\n\n"
    )
    write_atomic(clean_dir / "table_one.md", note + format_table_one(rows))
    train, val = datasets["HD-70k"].cleaning, datasets["Val"].cleaning
    summary = {
        "preset": preset.name,
        "seed": preset.seed,
        "max_steps": preset.cleaning.max_steps,
        "files": {name: FILE_NAMES[name] for name in datasets},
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
