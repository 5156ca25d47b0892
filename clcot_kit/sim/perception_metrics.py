"""Instance-level scores of a detector against the renderer's instance map (issue 11).

`Tally.add` takes one frame's predicted instances (an (H, W) map of ids 1..K and the category of
each) and the true ones (`Frame.instance` and the scene's categories) and counts, per category:

- **hits**: a required true instance (at least `min_pixels`) matched one-to-one to a predicted
  instance of the same category with IoU >= `iou` (pairs taken best IoU first);
- **misses**: required true instances left unmatched (recall = hits / (hits + misses));
- **false positives**: predicted instances matched to no true instance of their category. A
  prediction whose best true instance is too small to be required (IoU >= `iou` with it, same
  category) is ignored: neither a hit nor a false positive.

And a confusion table: each required true instance -> the category of the predicted instance that
overlaps it best with IoU >= `iou` (any category), or `none`. F1 per category is
2 hits / (2 hits + misses + false positives); a category with no true instance and no prediction
has no F1 (NaN).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clcot_kit.core import layout

N_CATEGORIES = len(layout.CATEGORIES)


@dataclass
class Tally:
    """Counts over many frames. Arrays are indexed by category id (C = 21)."""

    iou: float = 0.5
    """IoU at which a prediction hits a true instance."""
    min_pixels: int = 1
    """Smallest required true instance, pixels."""
    hits: np.ndarray = field(default_factory=lambda: np.zeros(N_CATEGORIES, np.int64))
    misses: np.ndarray = field(default_factory=lambda: np.zeros(N_CATEGORIES, np.int64))
    false_positives: np.ndarray = field(default_factory=lambda: np.zeros(N_CATEGORIES, np.int64))
    confusion: np.ndarray = field(
        default_factory=lambda: np.zeros((N_CATEGORIES, N_CATEGORIES + 1), np.int64)
    )
    """(C, C + 1) true category -> predicted category; the last column is `none`."""

    def add(
        self,
        predicted: np.ndarray,
        predicted_category: np.ndarray,
        true: np.ndarray,
        true_category: np.ndarray,
    ) -> None:
        """One frame. `predicted`, `true`: (H, W) int instance ids (0 = nothing); the categories:
        (max id + 1,) category id + 1 per id (0 = not an object)."""
        if predicted.shape != true.shape:
            raise ValueError(f"predicted map {predicted.shape} and true map {true.shape} differ")
        gt_ids, gt_px = _ids(true, true_category)
        pr_ids, pr_px = _ids(predicted, predicted_category)
        inter = _intersections(true, gt_ids, predicted, pr_ids)  # (G, P)
        iou = inter / np.maximum(gt_px[:, None] + pr_px[None, :] - inter, 1)
        gt_cat, pr_cat = true_category[gt_ids] - 1, predicted_category[pr_ids] - 1
        required = gt_px >= self.min_pixels
        same = (gt_cat[:, None] == pr_cat[None, :]) & (iou >= self.iou)
        gt_hit, pr_hit = _match(np.where(same, iou, 0.0))
        ignored = (same & ~required[:, None]).any(axis=0) & ~pr_hit  # preds on small truths
        np.add.at(self.hits, gt_cat[gt_hit & required], 1)
        np.add.at(self.misses, gt_cat[~gt_hit & required], 1)
        np.add.at(self.false_positives, pr_cat[~pr_hit & ~ignored], 1)
        self._confuse(iou, gt_cat, pr_cat, required)

    def _confuse(self, iou, gt_cat, pr_cat, required) -> None:
        for g in np.flatnonzero(required):
            best = int(iou[g].argmax()) if iou.shape[1] else -1
            column = pr_cat[best] if best >= 0 and iou[g, best] >= self.iou else N_CATEGORIES
            self.confusion[gt_cat[g], column] += 1

    # ---- summaries ------------------------------------------------------------------------------
    def f1(self) -> np.ndarray:
        """(C,) F1 per category; NaN where a category has no true instance and no prediction."""
        denominator = 2 * self.hits + self.misses + self.false_positives
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(denominator > 0, 2 * self.hits / denominator, np.nan)

    def miss_rate(self) -> np.ndarray:
        """(C,) share of required true instances that no prediction overlaps (column `none`)."""
        total = self.confusion.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, self.confusion[:, -1] / total, np.nan)

    def confusion_rates(self) -> np.ndarray:
        """(C, C + 1) the confusion table as rows summing to 1 (NaN rows: no true instance)."""
        total = self.confusion.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, self.confusion / total, np.nan)

    def mean_f1(self) -> float:
        """Mean F1 over the categories that have one (macro average)."""
        scores = self.f1()
        return float(np.nanmean(scores)) if np.isfinite(scores).any() else float("nan")

    def required(self) -> np.ndarray:
        """(C,) required true instances per category."""
        return self.hits + self.misses


def _ids(instance: np.ndarray, category: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object ids present in an instance map (category > 0) and their pixel counts."""
    counts = np.bincount(instance.ravel(), minlength=len(category))
    if counts.size > len(category):
        raise ValueError(
            f"instance id {counts.size - 1} has no category "
            f"(the categories cover ids 0..{len(category) - 1})"
        )
    ids = np.flatnonzero((counts > 0) & (category > 0))
    return ids, counts[ids]


def _intersections(true, gt_ids, predicted, pr_ids) -> np.ndarray:
    """(G, P) pixels shared by every true and predicted instance."""
    both = (true > 0) & (predicted > 0)
    pairs = true[both].astype(np.int64) * (int(predicted.max()) + 1) + predicted[both]
    width = int(predicted.max()) + 1
    counts = np.bincount(pairs, minlength=(int(true.max()) + 1) * width)
    table = counts.reshape(-1, width)
    return table[np.ix_(gt_ids, pr_ids)].astype(np.float64)


def _match(score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching, best score first, of pairs with score > 0: (G,), (P,) bool."""
    gt_hit = np.zeros(score.shape[0], bool)
    pr_hit = np.zeros(score.shape[1], bool)
    order = np.argsort(-score, axis=None, kind="stable")
    for flat in order[: int((score > 0).sum())]:
        g, p = divmod(int(flat), score.shape[1])
        if not gt_hit[g] and not pr_hit[p]:
            gt_hit[g] = pr_hit[p] = True
    return gt_hit, pr_hit
