"""The paper's datasets (Table I) as one spec table: every stage looks names up here.

Cleaning writes one file per row (`demos/clean/<key>.jsonl`), annotation turns the training rows
into QA datasets, and evaluation reads the test rows. A name is never matched by its spelling
(`endswith("_c16")`): what a dataset holds is a field of its spec.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DatasetSpec:
    """One row of Table I."""

    name: str
    """The kit's name, as Table I's analogue prints it (HD-70k, ..., HD-35k-C05)."""
    key: str
    """File stem and QA dataset name: demos/clean/<key>.jsonl, `--dataset <key>`."""
    paper_name: str
    """The paper's name (MP3D-HD-70k, ...)."""
    split: str
    """Train or Test, as Table I says."""
    source: str
    """Which raw demonstrations it is cut from: `train` or `val`."""
    subset: int | None
    """Index into `SplitConfig.subset_sizes` (0 smallest: 35k, 1: 50k, 2: 70k) for training
    rows; None for Val (all validation scenes)."""
    categories: str
    """Which targets it keeps: `all`, `seen` (the 16 of C16) or `unseen` (the 5 of C05)."""
    paper_episodes: tuple[int | None, int | None]
    """(raw, cleaned) episode counts printed in Table I; None where it prints one number."""
    paper_targets: tuple[int | None, int | None]
    """(raw, cleaned) target counts printed in Table I."""
    paper_scenes: int
    """Scenes in the paper's row."""


DATASETS: tuple[DatasetSpec, ...] = (
    DatasetSpec("HD-70k", "hd70k", "MP3D-HD-70k", "Train", "train", 2, "all",
                (70176, 53827), (28, 21), 56),
    DatasetSpec("HD-50k", "hd50k", "MP3D-HD-50k", "Train", "train", 1, "all",
                (49778, 37925), (28, 21), 40),
    DatasetSpec("HD-35k", "hd35k", "MP3D-HD-35k", "Train", "train", 0, "all",
                (34641, 26517), (28, 21), 28),
    DatasetSpec("Val", "val", "MP3D-Val", "Test", "val", None, "all",
                (2195, 1148), (21, None), 11),
    DatasetSpec("HD-35k-C16", "hd35k_c16", "MP3D-HD-35k-C16", "Train", "train", 0, "seen",
                (None, 20595), (None, 16), 28),
    DatasetSpec("HD-35k-C05", "hd35k_c05", "MP3D-HD-35k-C05", "Test", "train", 0, "unseen",
                (None, 5922), (None, 5), 28),
)  # fmt: skip
"""Table I's rows in the paper's order (scene generalisation, then object generalisation)."""

BY_NAME = {d.name: d for d in DATASETS}
BY_KEY = {d.key: d for d in DATASETS}
TRAINING_KEYS = tuple(d.key for d in DATASETS if d.split == "Train")
"""The datasets a model can be trained on (and that annotation turns into QA data)."""


def dataset(name_or_key: str) -> DatasetSpec:
    """The spec of a dataset by its name (HD-35k-C16) or key (hd35k_c16), or a ValueError that
    lists the allowed keys."""
    found = BY_KEY.get(name_or_key) or BY_NAME.get(name_or_key)
    if found is None:
        raise ValueError(f"unknown dataset {name_or_key!r}; allowed values: {', '.join(BY_KEY)}")
    return found
