"""Measuring annotations against the simulator's truth: per-round errors, knowledge sources side
by side, and how well closed-loop confidence finds wrong samples (notebooks 03 and 04).

- `round_errors(samples)`: the share of wrong answers per H-CoT round.
- `annotate_notes(preset, out, demos)`: the hidden pass with a changed preset, nothing written.
- `compare_presets(presets, out, demos)`: per-round errors, AUROC and mean confidence of the
  hidden pass under each of several presets (one knob changed each).
- `compare_knowledge(preset, out, demos, names)`: the same with each knowledge source on P2, P3
  and L1, on the same steps and detections.
- `reliability(confidence, correct, bins)`: per confidence bin, the share of right samples
  (a reliability diagram: a calibrated score lies on the diagonal).
- `roc_points(score, positive)`, `auroc` (clcot_kit.hcot.datasets): separating wrong from right.
- `effective_dataset(confidence, wrong, alphas, betas)`: as the weight's alpha and beta move, the
  summed weight (the effective number of samples) and the share of it carried by wrong samples.
- `recompute_confidence(samples, cfg, alignments)`, `realign(samples, kinds)`: c under another
  ConfidenceConfig or suggestions table, from what each stored sample already says (no second
  annotation pass: c depends on nothing else).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from clcot_kit.core.config import ConfidenceConfig, Preset
from clcot_kit.demos.record import Demo
from clcot_kit.hcot.answer_context import StepNotes
from clcot_kit.hcot.confidence import alignment, confidence, weight
from clcot_kit.hcot.datasets import annotate_demo, auroc, build_knowledge, make_annotator
from clcot_kit.hcot.free_text import parse_objects
from clcot_kit.hcot.prompts import (
    SuggestionKind,
    load_phrases,
    load_template,
    parse_suggestion,
    phrase_pattern,
)
from clcot_kit.hcot.qa import Sample, error_rates, wrong_mask


def round_errors(samples: list[Sample]) -> dict[str, float | None]:
    """Round (P1..L2, all) -> share of samples whose answer was wrong (ungraded ones left out)."""
    return error_rates([s.correct for s in samples])


def annotate_notes(
    preset: Preset, out: Path, demos: list[Demo], knowledge: dict | None = None
) -> list[StepNotes]:
    """The hidden pass over the kept steps of `demos` with the preset's answerers and error
    models, nothing written: what a changed preset would annotate, to compare with the stored
    samples. Each step's generator is seeded by the step, so unchanged rounds answer the same."""
    annotator = make_annotator(preset, out, knowledge)
    return [notes for d in demos for _, notes in annotate_demo(annotator, d, preset)]


def compare_presets(
    presets: dict[str, Preset], out: Path, demos: list[Demo], knowledge: dict | None = None
) -> dict[str, dict]:
    """Label -> {"errors": per-round error rates, "samples": n, "auroc": AUROC of 1 - c for any
    wrong round, "confidence": mean c, "notes": the StepNotes} from the hidden pass over `demos`
    with each preset (an exercise's "change one knob, annotate again, compare")."""
    results = {}
    for label, preset in presets.items():
        notes = annotate_notes(preset, out, demos, knowledge)
        c = np.array([n.confidence for n in notes])
        results[label] = {
            "errors": error_rates([n.correct for n in notes]),
            "samples": len(notes),
            "auroc": auroc(1 - c, wrong_mask(notes, "any")),
            "confidence": float(c.mean()) if len(c) else None,
            "notes": notes,
        }
    return results


def compare_knowledge(
    preset: Preset, out: Path, demos: list[Demo], names: tuple[str, ...]
) -> dict[str, dict]:
    """`compare_presets` with each knowledge source on P2, P3 and L1 in turn. Detections and
    hallucination draws are the same for every source (each step's generator is seeded by the
    step), so only the knowledge differs."""
    knowledge = build_knowledge(preset, out, names)
    presets = {name: replace(preset, annotate=replace(preset.annotate, p2=name, p3=name, l1=name))
               for name in names}  # fmt: skip
    return compare_presets(presets, out, demos, knowledge)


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


def round_answers(samples: list[Sample], round_name: str) -> list[str]:
    """The answer one round (P1 ... L3) wrote in each sample's conversation, found through the
    sample's variant template (which turn that round is)."""
    turn_of: dict[str, int] = {}
    answers = []
    for s in samples:
        if s.variant not in turn_of:
            rounds = load_template(s.variant).rounds
            if round_name not in rounds:
                raise ValueError(
                    f"sample {s.sample_id}: variant {s.variant!r} has no {round_name} turn (its "
                    f"rounds: {', '.join(rounds)}); use the hcot samples, which show every round "
                    "(all variants share steps, labels and confidences)"
                )
            turn_of[s.variant] = rounds.index(round_name)
        answers.append(s.conversation[2 * turn_of[s.variant] + 1]["value"])
    return answers


def realign(samples: list[Sample], kinds: dict[str, SuggestionKind] | None = None) -> list[str]:
    """Each sample's alignment (agree / compatible / contradict) read again from its L2 answer
    with another suggestions table (`prompts.load_suggestions(folder)`; None: the default, which
    gives back the stored alignments)."""
    answers = round_answers(samples, "L2")
    return [alignment(parse_suggestion(text, kinds), s.action, kinds)
            for s, text in zip(samples, answers, strict=True)]  # fmt: skip


def recompute_confidence(
    samples: list[Sample], cfg: ConfidenceConfig, alignments: list[str] | None = None
) -> np.ndarray:
    """(n,) c of every sample under `cfg`, from its stored detection certainty and alignment (or
    `alignments`, e.g. from `realign`). A view whose P1 answer names no object takes
    `cfg.empty_view_certainty`, so that knob moves too; other certainties do not depend on cfg."""
    aligned = alignments if alignments is not None else [s.alignment for s in samples]
    if len(aligned) != len(samples):
        raise ValueError(f"{len(aligned)} alignments for {len(samples)} samples")
    empty = empty_views(samples)
    out = np.empty(len(samples))
    for k, (s, a) in enumerate(zip(samples, aligned, strict=True)):
        certainty = cfg.empty_view_certainty if empty[k] else s.detection_certainty
        out[k] = confidence(certainty, a, cfg)
    return out


def empty_views(samples: list[Sample]) -> np.ndarray:
    """(n,) bool: the samples whose P1 answer names no object (their certainty is the config's
    `empty_view_certainty`, not a detector's)."""
    placed = phrase_pattern(load_phrases()[("objects", "object")])
    # one object phrase settles it; only answers without one need the slower full parse
    return np.array([placed.search(text.lower()) is None and not parse_objects(text)
                     for text in round_answers(samples, "P1")], bool)  # fmt: skip
