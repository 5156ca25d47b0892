"""The analogue of the paper's Table I: its rows cut from the demonstrations, and its layout.

A row (`Dataset`) is a spec of the Table I spec table (clcot_kit.core.datasets.DATASETS: the raw
split it is cut from, its subset of scenes, its categories, the paper's numbers) with the scenes
and demonstrations it holds. `datasets_from` cuts every row from the raw and cleaned
demonstrations of its source split (clcot_kit.demos.cleaning cleans them); nothing is matched by
a dataset's name. The leakage guards (`check_split_scenes`, `check_leakage`) make a validation
scene in a training row, or a category on the wrong side of the seen/unseen split, an error
rather than an inflated result. `table_one` gives one dict per row (saved in
`demos/clean/summary.json`), `format_table_one` the markdown of `demos/clean/table_one.md`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from clcot_kit.core.config import Preset
from clcot_kit.core.datasets import DATASETS, DatasetSpec
from clcot_kit.core.layout import SEEN_CATEGORIES, UNSEEN_CATEGORIES
from clcot_kit.demos.record import Demo
from clcot_kit.sim.house import scene_ids

SCENE_GROUP, OBJECT_GROUP = "Scene generalization", "Object generalization"
"""Table I's two groups: rows that keep every target category test new scenes; rows split by
category (seen / unseen) test new objects."""


@dataclass
class Dataset:
    """One row of Table I: a spec, its scenes, its raw and cleaned demonstrations."""

    spec: DatasetSpec
    """Which row (clcot_kit.core.datasets): name, key, subset, categories, the paper's counts."""
    scene_ids: list[str]
    """The scenes of the row (all of them, whether or not they hold a demonstration)."""
    raw: list[Demo]
    cleaned: list[Demo]

    @property
    def name(self) -> str:
        """`HD-70k`, `HD-50k`, `HD-35k`, `Val`, `HD-35k-C16` or `HD-35k-C05`."""
        return self.spec.name

    @property
    def role(self) -> str:
        """`Train` or `Test` (Table I's Split column)."""
        return self.spec.split

    @property
    def targets_raw(self) -> list[str]:
        """Distinct target categories among the raw demonstrations."""
        return sorted({d.category for d in self.raw})

    @property
    def targets_cleaned(self) -> list[str]:
        return sorted({d.category for d in self.cleaned})


CATEGORY_SETS: dict[str, tuple[str, ...] | None] = {
    "all": None,
    "seen": SEEN_CATEGORIES,
    "unseen": UNSEEN_CATEGORIES,
}
"""The targets a row keeps, by its spec's `categories` (None: every category)."""


def datasets_from(
    raw: dict[str, list[Demo]], kept: dict[str, list[Demo]], preset: Preset
) -> dict[str, Dataset]:
    """Every row of DATASETS, in the table's order, cut from its source split's `raw` and
    cleaned (`kept`) demonstrations; the rows are checked for leakage."""
    n_subsets = 1 + max(d.subset for d in DATASETS if d.subset is not None)
    sizes = sorted(preset.splits.subset_sizes)
    if len(sizes) != n_subsets:
        names = [d.paper_name for d in sorted(DATASETS, key=_subset_order) if d.subset is not None]
        raise ValueError(
            f"splits.subset_sizes {preset.splits.subset_sizes} must hold {n_subsets} sizes, the "
            f"analogues of the training subsets {', '.join(dict.fromkeys(names))}"
        )
    ids = scene_ids(preset.splits)
    rows = {}
    for spec in DATASETS:
        scenes = _row_scenes(spec, ids, sizes)
        keep = _row_filter(spec, scenes)
        rows[spec.name] = Dataset(
            spec,
            scenes,
            [d for d in raw[spec.source] if keep(d)],
            [d for d in kept[spec.source] if keep(d)],
        )
    check_leakage(rows, preset)
    return rows


def _subset_order(spec: DatasetSpec) -> tuple[int, str]:
    return (-1 if spec.subset is None else spec.subset, spec.name)


def _row_scenes(spec: DatasetSpec, ids: dict[str, list[str]], sizes: list[int]) -> list[str]:
    """The scenes of a row: its source split's, or the first k training scenes of its subset."""
    if spec.subset is None:
        return list(ids[spec.source])
    if spec.source != "train":
        raise ValueError(f"dataset {spec.name}: a subset ({spec.subset}) needs source 'train'")
    return list(ids[f"train_{sizes[spec.subset]}"])


def _row_filter(spec: DatasetSpec, scenes: list[str]) -> Callable[[Demo], bool]:
    """Whether a demonstration of the row's source belongs to the row (its scenes, its targets)."""
    if spec.categories not in CATEGORY_SETS:
        raise ValueError(
            f"dataset {spec.name}: categories {spec.categories!r}; allowed values: "
            f"{', '.join(CATEGORY_SETS)}"
        )
    wanted, categories = set(scenes), CATEGORY_SETS[spec.categories]
    allowed = None if categories is None else set(categories)
    return lambda d: d.scene_id in wanted and (allowed is None or d.category in allowed)


def check_leakage(datasets: dict[str, Dataset], preset: Preset) -> None:
    """Raise ValueError if a validation scene is in a row cut from the training demonstrations
    (or a training scene in one cut from validation), an unseen category is in a `seen` row, or
    a seen category in an `unseen` row."""
    ids = scene_ids(preset.splits)
    val_scenes, train_scenes = set(ids["val"]), set(ids["train"])
    for name, ds in datasets.items():
        from_val = ds.spec.source == "val"
        forbidden = train_scenes if from_val else val_scenes
        used = set(ds.scene_ids) | {d.scene_id for d in ds.raw + ds.cleaned}
        if used & forbidden:
            what = "training" if from_val else "validation"
            raise ValueError(
                f"leakage: dataset {name} holds {what} scene(s) {sorted(used & forbidden)}"
            )
    for name, ds in datasets.items():
        allowed = CATEGORY_SETS.get(ds.spec.categories)
        if allowed is None:
            continue
        wrong = sorted({d.category for d in ds.raw + ds.cleaned} - set(allowed))
        if wrong:
            raise ValueError(
                f"leakage: dataset {name} holds categories {wrong}; allowed: {sorted(allowed)}"
            )


def check_split_scenes(raw: dict[str, list[Demo]], preset: Preset) -> None:
    """Raise ValueError if a raw split holds a demonstration of the other split's scenes (or of
    a scene the preset does not have)."""
    ids = scene_ids(preset.splits)
    _check_scenes(raw["train"], ids["train"], ids["val"], "raw training set")
    _check_scenes(raw["val"], ids["val"], ids["train"], "raw validation set")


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


def table_one(datasets: dict[str, Dataset]) -> list[dict]:
    """One dict per Table I row (in the order given): our counts beside the paper's."""
    rows = []
    for ds in datasets.values():
        spec = ds.spec
        rows.append({
            "group": SCENE_GROUP if spec.categories == "all" else OBJECT_GROUP,
            "split": ds.role,
            "dataset": ds.name,
            "scenes": len(ds.scene_ids),
            "episodes_raw": len(ds.raw),
            "episodes_cleaned": len(ds.cleaned),
            "targets_raw": len(ds.targets_raw),
            "targets_cleaned": len(ds.targets_cleaned),
            # where the paper gives the count after cleaning only (C16 / C05), so does our table
            "cleaned_only": spec.paper_episodes[0] is None,
            "paper_dataset": spec.paper_name,
            "paper_scenes": spec.paper_scenes,
            "paper_episodes": list(spec.paper_episodes),
            "paper_targets": list(spec.paper_targets),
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


def table_one_markdown(rows: list[dict], preset_name: str) -> str:
    """The text of `demos/clean/table_one.md`: a title, a note, the table."""
    note = (
        f"# Table I analogue (preset `{preset_name}`)\n\n"
        "In parentheses: after cleaning (paper §IV-A). HD-35k-C16 / C05 give the cleaned count, "
        "as the paper does.\n\n"
    )
    return note + format_table_one(rows)


def _raw_cleaned(raw: int | None, cleaned: int | None) -> str:
    """`70,176 (53,827)`; one number when the other is None."""
    if raw is None:
        return f"{cleaned:,}"
    return f"{raw:,}" if cleaned is None else f"{raw:,} ({cleaned:,})"
