"""Running the perception-gap study, printing and plotting it, and calibrating the annotator's
simulated detector from it (issue 11).

    >>> result = run_study(preset, PerceptionStudyConfig.tiny())     # doctest: +SKIP
    >>> print(format_table(result))                                   # doctest: +SKIP
    >>> plot_f1(result); plot_examples(result)                        # doctest: +SKIP
    >>> write_confusions(result.cnn, "data/detector_confusions.csv", source="...")  # doctest: +SKIP

`run_study` samples training-house and val-house frames, scores the colour lookup on the val
frames, trains the CNN on the training frames and scores it on the same val frames (held-out
scenes). `write_confusions` turns the CNN's held-out confusion table into
`data/detector_confusions.csv`: per category its miss rate (`confused_with` = `none`) and the rate
at which it is reported as each other category.
"""

from __future__ import annotations

import datetime
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from clcot_kit.core import layout
from clcot_kit.core.config import Preset
from clcot_kit.core.io import write_atomic
from clcot_kit.sim.perception import (
    NONE,
    FrameSet,
    PerceptionStudyConfig,
    colour_lookup,
    instances_from_semantic,
    sample_frames,
)
from clcot_kit.sim.perception_metrics import Tally

CONFUSION_FLOOR = 0.01
"""Confusion and miss rates below this are left out of the written table (noise of a few
instances)."""


@dataclass
class StudyResult:
    """What `run_study` measured. Semantic maps are (N, H, W) int16 category id + 1."""

    config: PerceptionStudyConfig
    val: FrameSet
    lookup: Tally
    cnn: Tally
    lookup_semantic: np.ndarray
    cnn_semantic: np.ndarray
    losses: list[float] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    """Wall time of each part: frames, lookup, training, prediction."""
    n_train: int = 0


def new_tally(cfg: PerceptionStudyConfig, shape: tuple[int, int]) -> Tally:
    """An empty tally with the study's IoU and minimum instance size in pixels for `shape`."""
    return Tally(cfg.iou_threshold, max(1, math.ceil(cfg.min_instance_area * shape[0] * shape[1])))


def score(semantic: np.ndarray, frames: FrameSet, cfg: PerceptionStudyConfig) -> Tally:
    """Score per-pixel category maps (N, H, W) against the frames' instance maps."""
    tally = new_tally(cfg, frames.depth.shape[1:])
    for i in range(len(frames)):
        predicted, categories = instances_from_semantic(semantic[i], frames.depth[i], cfg)
        tally.add(predicted, categories, frames.instance[i], frames.instance_category[i])
    return tally


def run_study(preset: Preset, cfg: PerceptionStudyConfig) -> StudyResult:
    """Frames, the lookup on val, the CNN trained on train and scored on val."""
    from clcot_kit.sim import perception_cnn  # loads torch

    clock = time.perf_counter()
    train = sample_frames(preset, "train", cfg.train_frames, cfg)
    val = sample_frames(preset, "val", cfg.val_frames, cfg)
    seconds = {"frames": time.perf_counter() - clock}
    clock = time.perf_counter()
    lookup = np.stack(
        [
            colour_lookup(val.rgb[i], val.depth[i], val.height[i], preset, cfg)
            for i in tqdm(range(len(val)), desc="colour lookup")
        ]
    )
    seconds["lookup"] = time.perf_counter() - clock
    clock = time.perf_counter()
    model, losses = perception_cnn.train_cnn(train, preset, cfg.cnn, cfg.seed)
    seconds["training"] = time.perf_counter() - clock
    clock = time.perf_counter()
    predicted = perception_cnn.predict_semantic(model, val, preset, cfg.cnn, cfg.depth_edge)
    seconds["prediction"] = time.perf_counter() - clock
    return StudyResult(
        cfg, val, score(lookup, val, cfg), score(predicted, val, cfg), lookup, predicted,
        losses, seconds, len(train),
    )  # fmt: skip


# ---- tables -------------------------------------------------------------------------------------
def category_rows(result: StudyResult) -> list[tuple[str, int, float, float, float, float]]:
    """Per category: name, required instances, lookup F1, CNN F1, lookup and CNN miss rate."""
    lf, cf = result.lookup.f1(), result.cnn.f1()
    lm, cm = result.lookup.miss_rate(), result.cnn.miss_rate()
    names = list(layout.CATEGORIES)
    return [
        (names[c], int(result.cnn.required()[c]), lf[c], cf[c], lm[c], cm[c])
        for c in range(len(names))
    ]


def format_table(result: StudyResult) -> str:
    """A markdown table of `category_rows`, with the macro means last."""
    lines = [
        "| category | instances | lookup F1 | CNN F1 | lookup miss | CNN miss |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, n, lf, cf, lm, cm in category_rows(result):
        lines.append(f"| {name} | {n} | {_f(lf)} | {_f(cf)} | {_f(lm)} | {_f(cm)} |")
    lines.append(
        f"| **mean** | {int(result.cnn.required().sum())} | {_f(result.lookup.mean_f1())} | "
        f"{_f(result.cnn.mean_f1())} | | |"
    )
    return "\n".join(lines)


def top_confusions(tally: Tally, k: int = 8) -> list[tuple[str, str, float, int]]:
    """The k largest off-diagonal confusion rates: (true, predicted, rate, count)."""
    names = [*layout.CATEGORIES, NONE]
    rates, counts = tally.confusion_rates(), tally.confusion
    pairs = [
        (names[t], names[p], float(rates[t, p]), int(counts[t, p]))
        for t in range(rates.shape[0])
        for p in range(rates.shape[1] - 1)
        if p != t and counts[t, p] > 0
    ]
    return sorted(pairs, key=lambda r: (-r[2], r[0], r[1]))[:k]


def _f(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.2f}"


# ---- the simulated detector's table -------------------------------------------------------------
def confusion_table_rows(
    tally: Tally, floor: float = CONFUSION_FLOOR
) -> list[tuple[str, str, float]]:
    """(category, confused_with, probability) rows: each category's miss rate (`none`) and its
    rates of being reported as another category, those >= `floor`, rounded to 0.001; categories
    with no true instance get no row."""
    names = [*layout.CATEGORIES, NONE]
    rates = tally.confusion_rates()
    rows = []
    for t in range(rates.shape[0]):
        if not np.isfinite(rates[t]).all():
            continue
        others = [p for p in range(rates.shape[1]) if p != t and rates[t, p] >= floor]
        for p in sorted(others, key=lambda p: (p != rates.shape[1] - 1, -rates[t, p], p)):
            rows.append((names[t], names[p], round(float(rates[t, p]), 3)))
    return rows


def write_confusions(tally: Tally, path: str | Path, source: str) -> Path:
    """Write `confusion_table_rows` as data/detector_confusions.csv, with a header comment naming
    `source` (the command and preset that measured it) and today's date."""
    header = [
        f"# Measured by {source} on {datetime.date.today()}: the held-out confusions of the",
        "# perception-gap CNN (clcot_kit/sim/perception_report.py); do not edit by hand, rerun it.",
        "# One row per (true category, reported category) pair; confused_with = none is the",
        "# category's miss rate. `probability` is ABSOLUTE: the share of one category's true",
        "# instances (at least min_instance_area of the frame) the CNN reported as `confused_with`",
        f"# (or missed), rates below {CONFUSION_FLOOR} left out. The simulated detector",
        "# (clcot_kit/hcot/detector.py) scales them by DetectorConfig.confusion_rate and",
        "# DetectorConfig.category_miss_rate; categories not listed are never confused.",
        "category,confused_with,probability",
    ]
    lines = header + [f"{c},{o},{p:g}" for c, o, p in confusion_table_rows(tally)]
    path = Path(path)
    write_atomic(path, "\n".join(lines) + "\n")
    return path
