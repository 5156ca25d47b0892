"""ObjectNav metrics (SR, SPL, Soft SPL) and their aggregation over episodes.

Per-episode measures follow habitat-lab's ObjectNav measures (Anderson et al. 2018; Datta et al.
2021), with `d0` the geodesic distance from the start to the goal, `dT` the geodesic distance when
the episode ends, and `L` the length of the path the agent actually walked (the sum of its per-step
Euclidean displacements, see `path_length`):

    success  S  = stop called  and  goal visible  and  dT < success_distance
    spl         = S * d0 / max(d0, L)
    soft_spl    = max(0, 1 - dT / d0) * d0 / max(d0, L)

The CL-CoTNav paper prints SPL as `1/N sum l_i / max(l_i, p_i)` and leaves out the factor `S_i`; its
text ("shortest path ... to a successful stop position") and habitat-lab both make a failed episode
score 0, which is what `spl` does. Soft SPL replaces the 0/1 success by the fraction of the start
distance the agent closed, so it rewards progress even without a stop action.

`summarize` averages any of these over a set of episodes and attaches a percentile-bootstrap 95%
interval: resample the episodes with replacement `n_boot` times, take the mean of each resample, and
report the 2.5th and 97.5th percentiles of those means. For a success rate p over n episodes the
interval's half-width is about 1.96 * sqrt(p (1 - p) / n) (+-4.8 points for p = 40%, n = 400),
which is why small differences between methods in a table should not be over-read. The
resampling uses a seeded numpy Generator, so the interval is reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_METRICS = ("success", "spl", "soft_spl", "distance_to_goal")

# How `format_table` shows each metric: column title, scale (rates as percentages, like the paper).
_DISPLAY = {
    "success": ("SR (%)", 100.0),
    "spl": ("SPL (%)", 100.0),
    "soft_spl": ("Soft SPL (%)", 100.0),
    "distance_to_goal": ("DTG (m)", 1.0),
}


# ---- per-episode measures ---------------------------------------------------------------------
def _check_distance(name: str, value: float, *, allow_inf: bool = False, positive: bool = False):
    """Return `value` as float, or raise a ValueError naming the argument."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if v < 0 or (positive and v == 0):
        need = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be {need} metres, got {value!r}")
    return v


def _check_flag(name: str, value: object) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer) and value in (0, 1):
        return bool(value)
    raise ValueError(f"{name} must be a bool, got {value!r}")


def _efficiency(d0: float, length: float) -> float:
    """d0 / max(d0, L): 1 for a shortest path, smaller for detours, never above 1."""
    return d0 / max(d0, length)


def spl(success: bool, geodesic_start: float, path_length: float) -> float:
    """Success weighted by path length: `S * d0 / max(d0, L)`.

    `geodesic_start` (d0) must be > 0: an episode that starts on the goal has no defined SPL
    (habitat divides by zero there; the episode sampler keeps starts `min_start_distance` away).
    A path shorter than d0 (possible when the agent stops just inside the success radius) is clipped
    to an efficiency of 1. Unlike the paper's printed formula, a failed episode scores 0.
    """
    s = _check_flag("success", success)
    d0 = _check_distance("geodesic_start", geodesic_start, positive=True)
    length = _check_distance("path_length", path_length)
    return _efficiency(d0, length) if s else 0.0


def soft_spl(geodesic_start: float, geodesic_end: float, path_length: float) -> float:
    """Soft SPL: `max(0, 1 - dT / d0) * d0 / max(d0, L)` (no stop action needed).

    `geodesic_end` (dT) may be infinite (goal unreachable from where the agent ended): progress 0.
    Ending farther away than the start also gives 0, not a negative score.
    """
    d0 = _check_distance("geodesic_start", geodesic_start, positive=True)
    d_end = _check_distance("geodesic_end", geodesic_end, allow_inf=True)
    length = _check_distance("path_length", path_length)
    progress = max(0.0, 1.0 - d_end / d0)
    return progress * _efficiency(d0, length)


def success(
    called_stop: bool, distance: float, target_visible: bool, success_distance: float = 0.2
) -> bool:
    """ObjectNav success: the agent called stop, sees the target, and `distance < success_distance`.

    The strict `<` is habitat-lab's; the 0.2 m default and the visibility condition are the paper's
    ("visible and within 0.2 m"; habitat measures 0.1 m to precomputed view points instead).
    `distance` may be infinite (unreachable), which is a failure.
    """
    stop = _check_flag("called_stop", called_stop)
    visible = _check_flag("target_visible", target_visible)
    d = _check_distance("distance", distance, allow_inf=True)
    radius = _check_distance("success_distance", success_distance, positive=True)
    return stop and visible and d < radius


def path_length(positions: Sequence[Sequence[float]] | np.ndarray) -> float:
    """L: the summed Euclidean length of the per-step displacements of (x, y[, ...]) positions."""
    xy = np.asarray(positions, dtype=float)
    if xy.ndim != 2 or xy.shape[1] < 2:
        raise ValueError(f"positions must be an (N, 2) array of x, y, got shape {xy.shape}")
    if not np.isfinite(xy[:, :2]).all():
        raise ValueError("positions must be finite numbers")
    return float(np.hypot(*np.diff(xy[:, :2], axis=0).T).sum())


# ---- aggregation over episodes ----------------------------------------------------------------
@dataclass(frozen=True)
class MetricSummary:
    """Mean of one metric over episodes and its bootstrap confidence interval."""

    mean: float
    low: float
    high: float


@dataclass(frozen=True)
class Summary:
    """Metrics of a set of episodes: `summary.metrics["spl"].mean`, `.low`, `.high`."""

    n_episodes: int
    metrics: dict[str, MetricSummary]
    confidence: float
    n_boot: int
    seed: int

    def to_dict(self) -> dict:
        """Plain nested dict (JSON-ready)."""
        return {
            "n_episodes": self.n_episodes,
            "confidence": self.confidence,
            "n_boot": self.n_boot,
            "seed": self.seed,
            "metrics": {k: vars(m).copy() for k, m in self.metrics.items()},
        }


def _metric_columns(records: list[Mapping], metrics: Sequence[str]) -> dict[str, np.ndarray]:
    """Pull each metric into a float array (N,), naming the episode and key of any bad value."""
    columns = {name: np.empty(len(records)) for name in metrics}
    for i, record in enumerate(records):
        for name in metrics:
            if name not in record:
                raise ValueError(f"record {i}: missing key {name!r}; it has {sorted(record)}")
            value = record[name]
            if isinstance(value, bool | np.bool_):
                value = float(value)
            is_number = isinstance(value, int | float | np.integer | np.floating)
            if not is_number or not np.isfinite(value):
                raise ValueError(f"record {i}: {name!r} must be a finite number, got {value!r}")
            columns[name][i] = value
    return columns


def _bootstrap_means(values: np.ndarray, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """Means of `n_boot` resamples of the rows of `values`: (N, M) -> (n_boot, M)."""
    n = values.shape[0]
    means = np.empty((n_boot, values.shape[1]))
    rows_per_chunk = max(1, 2_000_000 // n)  # bound the (rows, n) index array to ~16 MB
    for start in range(0, n_boot, rows_per_chunk):
        stop = min(n_boot, start + rows_per_chunk)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = values[idx].mean(axis=1)
    return means


def summarize(
    records: Iterable[Mapping],
    metrics: Sequence[str] = DEFAULT_METRICS,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
) -> Summary:
    """Mean and percentile-bootstrap interval of each metric over the episode `records`.

    Each record is a dict with (at least) the `metrics` keys; booleans count as 0/1. All metrics
    are resampled with the same episode indices, so their intervals come from the same resamples.
    Same records and seed give identical output.
    """
    records = list(records)
    if not records:
        raise ValueError("summarize needs at least one episode record, got none")
    if isinstance(metrics, str) or not metrics:
        raise ValueError(f"metrics must be a non-empty sequence of names, got {metrics!r}")
    if int(n_boot) < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    columns = _metric_columns(records, metrics)
    values = np.stack([columns[m] for m in metrics], axis=1)  # (N, M)
    means = _bootstrap_means(values, int(n_boot), np.random.default_rng(seed))
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(means, [tail, 100.0 - tail], axis=0)
    summaries = {
        m: MetricSummary(float(values[:, j].mean()), float(low[j]), float(high[j]))
        for j, m in enumerate(metrics)
    }
    return Summary(len(records), summaries, confidence, int(n_boot), seed)


def by_category(
    records: Iterable[Mapping],
    metrics: Sequence[str] = DEFAULT_METRICS,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
    key: str = "object_category",
) -> dict[str, Summary]:
    """`summarize` per target category (records grouped by `record[key]`), sorted by category."""
    groups: dict[str, list[Mapping]] = {}
    for i, record in enumerate(records):
        if key not in record:
            raise ValueError(f"record {i}: missing key {key!r}; it has {sorted(record)}")
        groups.setdefault(str(record[key]), []).append(record)
    return {
        name: summarize(groups[name], metrics, n_boot, seed, confidence) for name in sorted(groups)
    }


# ---- text table -------------------------------------------------------------------------------
def _cell(m: MetricSummary, scale: float) -> str:
    return f"{m.mean * scale:.1f} [{m.low * scale:.1f}, {m.high * scale:.1f}]"


def format_table(summary: Summary | Mapping[str, Summary], label: str = "episodes") -> str:
    """A markdown table: one row per summary, `mean [low, high]` per metric.

    Pass one `Summary` (one row, "all") or a mapping name -> Summary, such as the output of
    `by_category` or `{"random": s1, "oracle": s2}`. SR, SPL and Soft SPL are shown as percentages
    like the paper's tables; distance to goal in metres.
    """
    rows = {"all": summary} if isinstance(summary, Summary) else dict(summary)
    if not rows or not all(isinstance(s, Summary) for s in rows.values()):
        raise ValueError("format_table needs a Summary or a non-empty mapping name -> Summary")
    names = list(next(iter(rows.values())).metrics)
    titles = [_DISPLAY.get(n, (n, 1.0))[0] for n in names]
    pct = int(round(100 * next(iter(rows.values())).confidence))
    lines = [
        "| " + " | ".join([label, "N", *titles]) + " |",
        "|" + "---|" * (len(titles) + 2),
    ]
    for row_name, s in rows.items():
        if list(s.metrics) != names:
            raise ValueError(f"row {row_name!r} has metrics {list(s.metrics)}, expected {names}")
        cells = [_cell(s.metrics[n], _DISPLAY.get(n, (n, 1.0))[1]) for n in names]
        lines.append("| " + " | ".join([str(row_name), str(s.n_episodes), *cells]) + " |")
    lines.append(f"\nmean [{pct}% bootstrap interval]")
    return "\n".join(lines)
