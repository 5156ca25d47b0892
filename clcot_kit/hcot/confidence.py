"""Closed-loop confidence (paper §III-D): how far to trust one annotated sample; its loss weight.

The paper parses the final suggestion out of each QA sequence, compares it with the human's action,
and combines the *semantic alignment* with the *visual detection certainty* into c in [0, 1]. Here:

- alignment of the suggestion with the human's action, from data/prompts/suggestions.toml:
  **agree** (the action carries the suggestion out: "approach the sofa on the left" and turn_left),
  **compatible** (a reasonable variant: move_forward first), **contradict** (anything else, e.g.
  turn_right, or stop while told to explore). A suggestion that could not be parsed contradicts:
  there is nothing to align.
- detection certainty: the *lowest* confidence among the detections the annotation used (P1),
  or `empty_view_certainty` when nothing was detected (an empty view is easy to get right, but
  says little). The lowest, not the mean: one misnamed object is enough to mislead every later
  round, and a mean over several clear objects would hide it.

    c = detection_weight * certainty + (1 - detection_weight) * alignment_score[alignment]

and the adaptive loss weight w = 1 / (1 + exp(-alpha (c - beta))) multiplies each sample's
cross-entropy in training (clcot_kit's trainer). alpha sets how sharp the cut is, beta where it is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.special import expit

from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.config import ConfidenceConfig
from clcot_kit.hcot.prompts import SuggestionKind, load_suggestions

ALIGNMENTS = ("agree", "compatible", "contradict")

__all__ = ["ALIGNMENTS", "alignment", "confidence", "detection_certainty", "weight"]


def alignment(
    suggestion: dict | None, action: int, kinds: dict[str, SuggestionKind] | None = None
) -> str:
    """agree / compatible / contradict of a parsed suggestion ({"kind", "side", ...}) with an action
    id; None (unparsed) or an unknown kind contradicts."""
    if not 0 <= action < len(ACTION_NAMES):
        raise ValueError(f"action {action!r} is not an action id 0..{len(ACTION_NAMES) - 1}")
    kinds = kinds or load_suggestions()
    if suggestion is None or suggestion.get("kind") not in kinds:
        return "contradict"
    kind = kinds[suggestion["kind"]]
    side = suggestion.get("side", "") if "" not in kind.agree else ""
    name = ACTION_NAMES[action]
    if name in kind.agree.get(side, ()):
        return "agree"
    if name in kind.compatible.get(side, ()):
        return "compatible"
    return "contradict"


def detection_certainty(confidences: Sequence[float], cfg: ConfidenceConfig) -> float:
    """The lowest detector confidence, or the config's certainty of an empty view."""
    if len(confidences) == 0:
        return cfg.empty_view_certainty
    return float(np.clip(np.min(confidences), 0.0, 1.0))


def confidence(certainty: float, aligned: str, cfg: ConfidenceConfig) -> float:
    """c in [0, 1] from detection certainty and alignment (module docstring), rounded to 1e-4."""
    if aligned not in ALIGNMENTS:
        raise ValueError(f"alignment {aligned!r}; allowed values: {', '.join(ALIGNMENTS)}")
    if not 0.0 <= certainty <= 1.0:
        raise ValueError(f"detection certainty {certainty!r} is not in [0, 1]")
    score = {"agree": 1.0, "compatible": cfg.compatible_score, "contradict": 0.0}[aligned]
    c = cfg.detection_weight * certainty + (1.0 - cfg.detection_weight) * score
    return round(float(c), 4)


def weight(c: float | np.ndarray, alpha: float, beta: float) -> float | np.ndarray:
    """The paper's adaptive loss weight 1 / (1 + exp(-alpha (c - beta))), elementwise (scipy's
    expit computes the same without overflowing for large alpha)."""
    w = expit(alpha * (np.asarray(c, float) - beta))
    return w if isinstance(c, np.ndarray) else float(w)
