"""Measuring annotations against the simulator's truth: per-round errors, knowledge sources side
by side, and how well closed-loop confidence finds wrong samples (notebooks 03 and 04).

- `round_errors(samples)`: the share of wrong answers per H-CoT round.
- `compare_knowledge(preset, out, demos, names)`: the hidden pass with each knowledge source on the
  same steps and detections, and how often each is right.
- `reliability(confidence, correct, bins)`: per confidence bin, the share of right samples
  (a reliability diagram: a calibrated score lies on the diagonal).
- `roc_points(score, positive)`, `auroc` (clcot_kit.qa_datasets): separating wrong from right.
- `effective_dataset(confidence, wrong, alphas, betas)`: as the weight's alpha and beta move, the
  summed weight (the effective number of samples) and the share of it carried by wrong samples.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from clcot_kit.confidence import weight
from clcot_kit.config import Preset
from clcot_kit.demos import Demo
from clcot_kit.qa import Sample, error_rates
from clcot_kit.qa_datasets import annotate_demo, auroc, build_knowledge, make_annotator


def round_errors(samples: list[Sample]) -> dict[str, float | None]:
    """Round (P1..L2, all) -> share of samples whose answer was wrong (ungraded ones left out)."""
    return error_rates([s.correct for s in samples])


def compare_knowledge(
    preset: Preset, out: Path, demos: list[Demo], names: tuple[str, ...]
) -> dict[str, dict]:
    """Source name -> {"errors": per-round error rates, "samples": n, "auroc": ...} from running
    the hidden pass over `demos` with that source on P2, P3 and L1. Detections and hallucination
    draws are the same for every source (each step's generator is seeded by the step)."""
    knowledge = build_knowledge(preset, out, names)
    results = {}
    for name in names:
        cfg = replace(preset.annotate, p2=name, p3=name, l1=name)
        variant = replace(preset, annotate=cfg)
        annotator = make_annotator(variant, out, knowledge)
        notes = [n for d in demos for _, n in annotate_demo(annotator, d, variant)]
        errors = error_rates([n.correct for n in notes])
        c = np.array([n.confidence for n in notes])
        wrong = np.array([not n.correct["all"] for n in notes])
        results[name] = {"errors": errors, "samples": len(notes), "auroc": auroc(1 - c, wrong)}
    return results


def reliability(
    confidence: np.ndarray, correct: np.ndarray, bins: int = 10
) -> dict[str, np.ndarray]:
    """Equal-width confidence bins: centre, mean confidence, share correct, count (empty bins
    give NaN shares)."""
    confidence, correct = np.asarray(confidence, float), np.asarray(correct, bool)
    edges = np.linspace(0.0, 1.0, bins + 1)
    index = np.clip(np.digitize(confidence, edges[1:-1]), 0, bins - 1)
    count = np.bincount(index, minlength=bins)
    with np.errstate(invalid="ignore"):
        mean_c = np.bincount(index, weights=confidence, minlength=bins) / count
        share = np.bincount(index, weights=correct, minlength=bins) / count
    return {"centre": 0.5 * (edges[1:] + edges[:-1]), "confidence": mean_c, "correct": share,
            "count": count}  # fmt: skip


def expected_calibration_error(table: dict[str, np.ndarray]) -> float:
    """Count-weighted mean |share correct - mean confidence| over the non-empty bins."""
    used = table["count"] > 0
    gaps = np.abs(table["correct"][used] - table["confidence"][used])
    return float(np.sum(gaps * table["count"][used]) / table["count"][used].sum())


def roc_points(score: np.ndarray, positive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(false positive rate, true positive rate) at every threshold of `score`, from (0, 0)
    (scikit-learn's roc_curve, keeping every point so the curve can be drawn as steps)."""
    from sklearn.metrics import roc_curve

    fpr, tpr, _ = roc_curve(np.asarray(positive, bool), np.asarray(score, float),
                            drop_intermediate=False)  # fmt: skip
    return fpr, tpr


def effective_dataset(
    confidence: np.ndarray, wrong: np.ndarray, alphas: np.ndarray, betas: np.ndarray
) -> dict[str, np.ndarray]:
    """(len(alphas), len(betas)) grids: `size` = summed weight / number of samples (1 = every
    sample counts fully), `wrong_share` = the share of the summed weight on wrong samples (the
    noise the trainer still sees; unweighted it is the plain error rate)."""
    c, wrong = np.asarray(confidence, float), np.asarray(wrong, bool)
    size = np.zeros((len(alphas), len(betas)))
    wrong_share = np.zeros_like(size)
    for i, a in enumerate(alphas):
        for j, b in enumerate(betas):
            w = weight(c, float(a), float(b))
            size[i, j] = w.sum() / c.size
            wrong_share[i, j] = w[wrong].sum() / w.sum()
    return {"size": size, "wrong_share": wrong_share}
