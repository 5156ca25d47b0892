"""The annotation stage end to end on a few tiny demonstrations: selection rule, determinism,
truth grading, the C16 guard, the transformers backend in the loop, clear errors."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace

import pytest

import clcot_kit as ck
from clcot_kit.core import layout
from clcot_kit.demos.collect import raw_tasks, run_demo
from clcot_kit.demos.files import save_demos
from clcot_kit.hcot.annotate import select_steps
from clcot_kit.hcot.datasets import annotate_demo, annotate_folder, check_seen_only, make_annotator
from clcot_kit.hcot.qa import load_dataset, load_samples
from clcot_kit.sim.env import LOOK_DOWN, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT

BASE = ck.get_preset("tiny")
# co-occurrence keeps these tests free of the embedding model (tests/test_knowledge.py loads it)
PRESET = replace(
    BASE,
    annotate=replace(
        BASE.annotate, datasets=("hd70k", "hd35k_c16"), p2="cooccurrence", p3="cooccurrence",
        l1="cooccurrence",
    ),
)  # fmt: skip


@pytest.fixture(scope="module")
def demos():
    human, _ = raw_tasks(PRESET, "train")
    picked = [t for t in human if not t.planted][:4]
    return [run_demo(PRESET, t, frames_path=None, max_steps=60) for t in picked]


def _clean_folder(root, demos):
    seen = [d for d in demos if d.category in layout.SEEN_CATEGORIES]
    for name in ("hd70k", "hd50k", "hd35k"):
        save_demos(root / "demos" / "clean" / f"{name}.jsonl", demos)
    save_demos(root / "demos" / "clean" / "hd35k_c16.jsonl", seen)
    return root


def run_annotation(preset, root, variants):
    """The annotate stage's work on a hand-made clean folder (the stage itself would refuse it:
    no demos manifest upstream)."""
    return annotate_folder(preset, root / "demos" / "clean", root / "qa", variants)


def _files(root):
    return {
        p.relative_to(root): p.read_bytes() for p in sorted((root / "qa").rglob("*")) if p.is_file()
    }


def test_selection_rule_keeps_one_in_k_of_each_run():
    F, L, R = MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
    actions = [F] * 9 + [L] * 7 + [R] + [LOOK_DOWN, LOOK_DOWN] + [F, STOP]
    kept = select_steps(actions, keep_forward_every=4, keep_turn_every=3)
    assert kept == [0, 4, 8, 9, 12, 15, 16, 17, 18, 19, 20]
    assert select_steps(actions, 1, 1) == list(range(len(actions)))


def test_same_seed_gives_identical_bytes(tmp_path, demos):
    a = _clean_folder(tmp_path / "a", demos)
    b = _clean_folder(tmp_path / "b", demos)
    summary = run_annotation(PRESET, a, ("hcot", "pure_text"))
    run_annotation(PRESET, b, ("hcot", "pure_text"))
    files_a, files_b = _files(a), _files(b)
    assert files_a == files_b
    names = {str(p) for p in files_a}
    expected = {"qa/datasets.json", "qa/hcot/samples.jsonl", "qa/hcot/hd70k.internvl.jsonl"}
    assert expected | {"qa/pure_text/summary.json"} <= names
    assert any(n.endswith(".png") for n in names)
    assert summary["hcot"]["samples"]["hd70k"] == len(load_dataset(a / "qa", "hcot", "hd70k"))


def test_bytes_do_not_depend_on_the_hash_seed(tmp_path, demos):
    # set order changes with PYTHONHASHSEED; the text must not (two processes, two seeds)
    digests = []
    for hash_seed in ("1", "2"):
        root = _clean_folder(tmp_path / hash_seed / "tiny", demos)
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        code = ("import sys, clcot_kit as ck; from pathlib import Path; r = Path(sys.argv[1]); "
                "ck.hcot.datasets.annotate_folder(ck.get_preset('tiny'), r / 'demos' / 'clean', "
                "r / 'qa', ('hcot',))")  # fmt: skip
        cmd = [sys.executable, "-c", code, str(root)]
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        digests.append(_files(root))
    assert digests[0] == digests[1] and digests[0]


def test_variants_share_steps_labels_and_confidence(tmp_path, demos):
    root = _clean_folder(tmp_path, demos)
    run_annotation(PRESET, root, ("pure_text", "standard_cot", "hcot"))
    sets = {
        v: load_samples(root / "qa" / v / "samples.jsonl")
        for v in ("pure_text", "standard_cot", "hcot")
    }
    keys = {v: [(s.sample_id, s.action, s.confidence) for s in ss] for v, ss in sets.items()}
    assert keys["pure_text"] == keys["standard_cot"] == keys["hcot"]
    assert [len(s.conversation) for s in sets["hcot"][:1]] == [12]
    assert [len(s.conversation) for s in sets["pure_text"][:1]] == [2]
    for s in sets["hcot"]:
        assert ck.ACTION_NAMES[s.action] == s.conversation[-1]["value"]


def test_c16_holds_no_unseen_target(tmp_path, demos):
    root = _clean_folder(tmp_path, demos)
    run_annotation(PRESET, root, ("hcot",))
    targets = {s.target for s in load_dataset(root / "qa", "hcot", "hd35k_c16")}
    assert targets and not targets & set(layout.UNSEEN_CATEGORIES)
    fake = [replace(load_samples(root / "qa/hcot/samples.jsonl")[0], target="bed")]
    with pytest.raises(ValueError, match=r"unseen target\(s\) \['bed'\]"):
        check_seen_only(fake, root / "x.jsonl")


def test_truthful_annotators_get_perception_right(demos, tmp_path):
    cfg = replace(PRESET.annotate, p1="truth", p2="prior", p3="prior", l1="prior")
    preset = replace(PRESET, annotate=cfg, planner=replace(PRESET.planner, hallucination_rate=0.0))
    annotator = make_annotator(preset, tmp_path)
    graded = [notes for d in demos for _, notes in annotate_demo(annotator, d, preset)]
    assert graded and all(n.correct["P1"] for n in graded)
    # with true perception and no hallucination, L2 is right wherever the room was named right
    assert all(n.correct["L2"] for n in graded if n.correct["P2"])
    assert not any(n.hallucinated for n in graded)


def test_noisy_annotators_make_graded_mistakes(demos, tmp_path):
    preset = replace(PRESET, planner=replace(PRESET.planner, hallucination_rate=0.5))
    annotator = make_annotator(preset, tmp_path)
    graded = [notes for d in demos for _, notes in annotate_demo(annotator, d, preset)]
    hallucinated = [n for n in graded if n.hallucinated]
    # a random replacement can hit the true suggestion by chance, but rarely
    assert hallucinated and sum(n.correct["L2"] for n in hallucinated) < 0.3 * len(hallucinated)
    mean = lambda ns: sum(n.confidence for n in ns) / len(ns)  # noqa: E731
    honest = [n for n in graded if not n.hallucinated]
    assert mean(hallucinated) < mean(honest)  # the closed loop sees hallucinations


def test_transformers_backend_answers_in_the_loop(demos, tmp_path):
    from clcot_kit.hcot.hf_backend import save_tiny_causal_lm

    model = save_tiny_causal_lm(tmp_path / "tiny_lm")
    cfg = replace(PRESET.annotate, p2="transformers", l2="transformers", model_path=str(model))
    preset = replace(PRESET, annotate=cfg)
    annotator = make_annotator(preset, tmp_path)
    steps = list(annotate_demo(annotator, demos[0], preset))[:3]
    for _, notes in steps:
        assert set(notes.answers) == {"P1", "P2", "P3", "L1", "L2"}
        assert isinstance(notes.answers["L2"], str) and notes.answers["L2"]
        assert notes.alignment in ("agree", "compatible", "contradict")
        assert 0.0 <= notes.confidence <= 1.0
        if notes.suggestion is None:  # word salad parses to nothing, and nothing contradicts
            assert notes.alignment == "contradict" and notes.correct["L2"] is False


def test_missing_inputs_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match=r"hd70k.jsonl: no cleaned dataset 'hd70k' .*rerun clean"):
        run_annotation(PRESET, tmp_path, ("hcot",))
    cfg = replace(PRESET.annotate, l2="transformers")
    with pytest.raises(ValueError, match="model_path is empty"):
        make_annotator(replace(PRESET, annotate=cfg), tmp_path)


class _EchoModel:
    """Stands in for a model that answers each round with the kit's own sentence for the truth,
    and records what it was sent."""

    multimodal = True

    def __init__(self, annotator):
        self.annotator, self.sent, self.notes = annotator, [], None

    def answer(self, messages, image=None):
        self.sent.append((messages, image))
        from clcot_kit.hcot import sentences

        truth, phrases = self.notes.truth[:6], self.annotator.phrases
        question = messages[-1]["content"]
        if "Which objects" in question:
            return sentences.objects_text(truth, phrases)
        if "related" in question:
            prior = self.annotator.truth_knowledge
            rel = {d.category: prior.relevance(d.category, self.notes.target) for d in truth}
            return sentences.relevance_text(rel, self.notes.target, 0.5, phrases)
        return "I do not know"


def test_model_answers_in_the_kit_format_are_read_and_graded(demos, tmp_path, monkeypatch):
    from clcot_kit.hcot import annotate as an

    cfg = replace(PRESET.annotate, p1="transformers", p3="transformers")
    preset = replace(PRESET, annotate=cfg)
    annotator = an.Annotator(preset, make_annotator(PRESET, tmp_path).knowledge, model=object())
    model = annotator.model = _EchoModel(annotator)
    grabbed = {}
    real_perceive = an.Annotator._perceive

    def perceive(self, step):
        model.notes = grabbed["notes"] = step.notes
        return real_perceive(self, step)

    monkeypatch.setattr(an.Annotator, "_perceive", perceive)
    graded = [n for d in demos for _, n in annotate_demo(annotator, d, preset)]
    with_objects = [n for n in graded if n.truth]
    assert with_objects and all(n.correct["P1"] for n in with_objects)  # the truth, said in words
    assert all(n.correct["P3"] is None for n in with_objects)  # named objects have no box
    for messages, image in model.sent:
        assert image is not None and image.ndim == 3  # a VLM gets the frame every round
        assert not any("<image>" in m["content"] for m in messages)  # and no stray placeholder


def test_doorway_poses_take_the_nearest_room():
    from clcot_kit.hcot.annotate import room_of
    from clcot_kit.sim.world import get_world

    scene = get_world(ck.scene_ids(PRESET.splits)["train"][0], PRESET).scene
    room = scene.rooms[0]
    x, y = room.x1 + 0.05, 0.5 * (room.y0 + room.y1)  # just past the room's right wall
    if scene.room_at(x, y) < 0:
        assert room_of(scene, x, y) in {r.room_id for r in scene.rooms}
        nearest = min(
            scene.rooms, key=lambda r: max(r.x0 - x, 0, x - r.x1) + max(r.y0 - y, 0, y - r.y1)
        )
        assert room_of(scene, x, y) == nearest.room_id
    assert room_of(scene, *room.center) == room.room_id


def test_a_template_without_a_hidden_round_is_named(tmp_path, monkeypatch):
    import shutil

    from clcot_kit.hcot import prompts

    folder = tmp_path / "prompts"
    shutil.copytree(prompts.PROMPTS_DIR, folder)
    text = (folder / "hcot.toml").read_text()
    start = text.index('[[turns]]\nround = "P3"')
    end = text.index("[[turns]]", start + 5)
    (folder / "hcot.toml").write_text(text[:start] + text[end:])
    monkeypatch.setattr(prompts, "PROMPTS_DIR", folder)
    with pytest.raises(ValueError, match=r"hcot.toml: the hidden pass needs round\(s\) \['P3'\]"):
        make_annotator(PRESET, tmp_path)


def test_a_new_variant_file_gets_annotated(tmp_path, demos, monkeypatch):
    import json
    import shutil

    from clcot_kit.hcot import prompts

    folder = tmp_path / "prompts"
    shutil.copytree(prompts.PROMPTS_DIR, folder)
    text = (folder / "pure_text.toml").read_text()
    text = text.replace('name = "pure_text"', 'name = "polite"').replace("row = 1", "row = 4")
    (folder / "polite.toml").write_text(text.replace("Which action", "Please say which action"))
    monkeypatch.setattr(prompts, "PROMPTS_DIR", folder)  # the default folder of every loader
    assert prompts.variant_names()[-1] == "polite"
    root = _clean_folder(tmp_path / "run", demos)
    run_annotation(PRESET, root, ("polite", "pure_text"))
    polite = load_samples(root / "qa/polite/samples.jsonl")  # its name passes the sample check
    plain = load_samples(root / "qa/pure_text/samples.jsonl")
    assert polite and [s.variant for s in polite] == ["polite"] * len(polite)
    assert all("Please say which action" in s.conversation[0]["value"] for s in polite)
    assert [(s.sample_id, s.action, s.confidence) for s in polite] == [
        (s.sample_id, s.action, s.confidence) for s in plain
    ]
    summary = json.loads((root / "qa/polite/summary.json").read_text())
    assert summary["variant"] == "polite" and summary["datasets"]["hd70k"]["samples"] == len(polite)


def test_summary_counts_the_p2_fallback_per_dataset(tmp_path, demos):
    import json

    from clcot_kit.hcot import answerers as ans

    root = _clean_folder(tmp_path, demos)
    run_annotation(PRESET, root, ("hcot",))
    summary = json.loads((root / "qa/hcot/summary.json").read_text())
    assert {d["fallbacks"]["P2_unparsed"] for d in summary["datasets"].values()} == {0}

    @ans.register_knowledge_rounds("names_no_room")
    class NamesNoRoom:
        def __init__(self, context):
            pass

        def room(self, step, categories):
            return ans.RoomAnswer(None, {}, "I cannot tell")

    try:
        run_annotation(replace(PRESET, annotate=replace(PRESET.annotate, p2="names_no_room")),
                       root, ("hcot",))  # fmt: skip
    finally:
        ans.unregister_knowledge("names_no_room")
    summary = json.loads((root / "qa/hcot/summary.json").read_text())
    for name, counts in summary["datasets"].items():
        assert counts["fallbacks"] == {"P2_unparsed": counts["samples"]} and counts["samples"], name
        assert counts["error_rate"]["P2"] == 1.0  # naming no room is graded wrong
    assert summary["answerers"]["P2"] == "names_no_room"
