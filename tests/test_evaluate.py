"""Measuring annotations: reliability bins, ROC, the effective dataset, confidence recomputed from
stored samples (it must give back what the annotator stored), the hidden pass with a changed
preset."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core.actions import MOVE_FORWARD, STOP, TURN_LEFT
from clcot_kit.demos.collect import raw_tasks, run_demo
from clcot_kit.hcot import evaluate as qe
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.confidence import weight
from clcot_kit.hcot.datasets import annotate_demo, make_annotator, make_sample
from clcot_kit.hcot.qa import Sample

BASE = ck.get_preset("tiny")
# co-occurrence and the prior keep these tests free of the embedding model
PRESET = replace(
    BASE, annotate=replace(BASE.annotate, p2="cooccurrence", p3="cooccurrence", l1="cooccurrence")
)


@pytest.fixture(scope="module")
def demos():
    human, _ = raw_tasks(PRESET, "train")
    picked = [t for t in human if not t.planted][:2]
    return [run_demo(PRESET, t, frames_path=None, max_steps=40) for t in picked]


@pytest.fixture(scope="module")
def annotated(demos, tmp_path_factory):
    """(notes, samples) of the demos' kept steps: what the annotate stage would store."""
    out = tmp_path_factory.mktemp("run")
    annotator = make_annotator(PRESET, out)
    template = pr.load_template("hcot")
    notes, samples = [], []
    for demo in demos:
        for step, n in annotate_demo(annotator, demo, PRESET):
            notes.append(n)
            samples.append(make_sample(n, demo, step, template))
    return out, notes, samples


def _sample(objects: str, suggestion: str, action: int, certainty: float, aligned: str) -> Sample:
    """An hcot sample written with the kit's own template and phrases."""
    fields = {"target": "bed", "objects": objects, "room_sentence": "a bedroom",
              "relevance_sentence": "-", "plausible_sentence": "yes", "suggestion": suggestion,
              "action": ck.ACTION_NAMES[action], "actions": pr.allowed_actions_text()}  # fmt: skip
    cfg = PRESET.confidence
    return Sample(
        sample_id=f"d_s{action:04d}", variant="hcot", image="images/d/0000.png", target="bed",
        action=action, conversation=pr.render_conversation(pr.load_template("hcot"), fields),
        confidence=ck.hcot.confidence.confidence(certainty, aligned, cfg), alignment=aligned,
        detection_certainty=certainty, suggestion="", hallucinated=False,
        correct={"P1": True, "P2": True, "P3": True, "L1": True, "L2": True, "all": True},
        provenance={"demo_id": "d"},
    )  # fmt: skip


def test_reliability_bins_and_calibration_error():
    c = np.array([0.05, 0.15, 0.15, 0.95, 0.95])
    right = np.array([False, True, False, True, True])
    table = qe.reliability(c, right, bins=10)
    assert table["count"].tolist() == [1, 2, 0, 0, 0, 0, 0, 0, 0, 2]
    assert table["correct"][1] == 0.5 and np.isnan(table["correct"][5])
    # |0 - 0.05| * 1 + |0.5 - 0.15| * 2 + |1 - 0.95| * 2, over 5 samples
    assert qe.expected_calibration_error(table) == pytest.approx((0.05 + 0.7 + 0.1) / 5)


def test_roc_points_run_from_origin_to_one():
    fpr, tpr = qe.roc_points(np.array([0.9, 0.8, 0.3, 0.1]), np.array([True, False, True, False]))
    assert (fpr[0], tpr[0]) == (0.0, 0.0) and (fpr[-1], tpr[-1]) == (1.0, 1.0)
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)


def test_effective_dataset_matches_the_weight_by_hand():
    c = np.array([0.1, 0.4, 0.6, 0.9])
    wrong = np.array([True, True, False, False])
    grids = qe.effective_dataset(c, wrong, np.array([0.0, 10.0]), np.array([0.5]))
    assert grids["size"][0, 0] == pytest.approx(0.5)  # alpha 0 weighs everything 0.5
    assert grids["wrong_share"][0, 0] == pytest.approx(0.5)  # ... so the share is the error rate
    w = weight(c, 10.0, 0.5)
    assert grids["size"][1, 0] == pytest.approx(w.mean())
    assert grids["wrong_share"][1, 0] == pytest.approx(w[:2].sum() / w.sum())
    assert grids["wrong_share"][1, 0] < 0.5  # the wrong samples have the lower c here


def test_recompute_gives_back_the_stored_confidence_and_alignment(annotated):
    _, _, samples = annotated
    stored = np.array([s.confidence for s in samples])
    assert np.array_equal(qe.recompute_confidence(samples, PRESET.confidence), stored)
    assert qe.realign(samples) == [s.alignment for s in samples]


def test_recompute_moves_only_what_the_config_moves():
    kinds = pr.load_suggestions()
    seen = pr.load_phrases()[("objects", "object")].format(
        category="bed", side=pr.side_words("left"), distance="1.0"
    )
    nothing = pr.load_phrases()[("objects", "none")]
    explore = pr.render_suggestion(kinds["explore_room"], "bed")
    cfg = PRESET.confidence
    samples = [
        _sample(seen, explore, MOVE_FORWARD, 0.3, "agree"),
        _sample(nothing, explore, TURN_LEFT, cfg.empty_view_certainty, "compatible"),
    ]
    assert qe.empty_views(samples).tolist() == [False, True]
    trusting = replace(cfg, empty_view_certainty=1.0, detection_weight=1.0)
    assert qe.recompute_confidence(samples, trusting).tolist() == [0.3, 1.0]
    aligned = qe.realign(samples)
    assert aligned == ["agree", "compatible"]
    only_alignment = replace(cfg, detection_weight=0.0, compatible_score=0.0)
    assert qe.recompute_confidence(samples, only_alignment, aligned).tolist() == [1.0, 0.0]


def test_realign_reads_another_suggestions_table(tmp_path):
    text = (pr.PROMPTS_DIR / "suggestions.toml").read_text()
    block = text[text.index("[explore_room]") :]
    compatible = next(line for line in block.splitlines() if line.startswith("compatible"))
    (tmp_path / "suggestions.toml").write_text(text.replace(compatible, "compatible = []", 1))
    strict = pr.load_suggestions(str(tmp_path))
    explore = pr.render_suggestion(strict["explore_room"], "bed")
    samples = [_sample("a bed", explore, TURN_LEFT, 0.9, "compatible")]
    assert qe.realign(samples, strict) == ["contradict"]


def test_round_answers_name_a_variant_without_the_round():
    s = _sample("a bed", "stop", STOP, 0.9, "agree")
    assert qe.round_answers([s], "L3") == ["stop"]
    pure = replace(s, variant="pure_text", conversation=s.conversation[-2:])
    with pytest.raises(ValueError, match=r"d_s0000: variant 'pure_text' has no L2 turn"):
        qe.realign([pure])
    with pytest.raises(ValueError, match="1 alignments for 2 samples"):
        qe.recompute_confidence([s, s], PRESET.confidence, ["agree"])


def test_annotate_notes_is_the_hidden_pass_and_sources_differ_only_in_knowledge(annotated, demos):
    out, notes, _ = annotated
    again = qe.annotate_notes(PRESET, out, demos)
    assert [n.confidence for n in again] == [n.confidence for n in notes]
    assert [n.answers for n in again] == [n.answers for n in notes]
    compared = qe.compare_knowledge(PRESET, out, demos, ("cooccurrence", "prior"))
    assert set(compared) == {"cooccurrence", "prior"}
    assert compared["prior"]["samples"] == compared["cooccurrence"]["samples"] == len(notes)
    # the detections are the same for every source, so P1 is graded the same
    assert compared["prior"]["errors"]["P1"] == compared["cooccurrence"]["errors"]["P1"]
    assert compared["cooccurrence"]["errors"] == qe.round_errors(notes)
    kept = [n.confidence for n in compared["cooccurrence"]["notes"]]
    assert compared["cooccurrence"]["confidence"] == pytest.approx(np.mean(kept))
