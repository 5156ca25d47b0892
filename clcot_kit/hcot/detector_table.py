"""The simulated detector's confusion table, `data/detector_confusions.csv` (data/README.md).

Rows are (category, confused_with, probability): the chance that one detection of `category` is
reported as `confused_with`, or, for `confused_with` = `none`, that it is missed. The table is
measured, not hand-set: `benchmarks/perception_gap.py --write-confusions` writes the held-out
confusions and misses of the perception-gap CNN (`clcot_kit.sim.perception_report`).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from clcot_kit.core import layout
from clcot_kit.core.layout import _read_rows, _unique

MISSED = "none"
"""The `confused_with` value of a category's miss-rate row in data/detector_confusions.csv."""


def load_confusions(path: str | Path | None = None) -> dict[str, tuple[tuple[str, float], ...]]:
    """Read data/detector_confusions.csv: category -> ((confused_with, probability), ...) in file
    order, every category present (unlisted ones map to ()), the `none` (miss) rows left out.
    Probabilities are absolute per-detection chances (before `DetectorConfig.confusion_rate`);
    each category's sum, its miss rate included, is <= 1."""
    table = _load_confusions(str(path) if path is not None else None)
    return {c: tuple((o, p) for o, p in pairs if o != MISSED) for c, pairs in table}


def load_miss_rates(path: str | Path | None = None) -> dict[str, float]:
    """Each category's miss rate from the `none` rows of data/detector_confusions.csv (0 when it
    has none), before `DetectorConfig.category_miss_rate` scales it."""
    table = _load_confusions(str(path) if path is not None else None)
    return {c: sum(p for o, p in pairs if o == MISSED) for c, pairs in table}


@lru_cache(maxsize=8)
def _load_confusions(path: str | None) -> tuple[tuple[str, tuple[tuple[str, float], ...]], ...]:
    file = Path(path) if path is not None else layout.DATA_DIR / "detector_confusions.csv"
    pairs: dict[str, list[tuple[str, float]]] = {name: [] for name in layout.CATEGORIES}
    seen: dict = {}
    for row in _read_rows(file, ("category", "confused_with", "probability")):
        category = row.choice("category", layout.CATEGORIES)
        other = row.choice("confused_with", (*layout.CATEGORIES, MISSED))
        if other == category:
            raise row.error("confused_with", f"a category cannot be confused with itself ({other})")
        _unique(row, "confused_with", (category, other), seen)
        pairs[category].append((other, row.probability("probability")))
        total = sum(p for _, p in pairs[category])
        if total > 1.0 + 1e-9:
            raise row.error("probability", f"the probabilities of {category!r} sum to {total} > 1")
    return tuple((c, tuple(p)) for c, p in pairs.items())
