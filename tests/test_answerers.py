"""The answerer registries: today's names, a clear error for a bad one, one class and one
registration for a new answerer (used by the annotator on a real step), torch only when asked,
and the variants discovered from the prompts folder."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.core import layout
from clcot_kit.hcot import answerers as ans
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.annotate import Annotator
from clcot_kit.hcot.datasets import build_knowledge, check_annotate_config
from clcot_kit.sim.world import get_world

TINY = ck.get_preset("tiny")
ROOMS = tuple(layout.ROOM_TYPES)


def _preset(**annotate):
    return replace(TINY, annotate=replace(TINY.annotate, **annotate))


@pytest.fixture(scope="module")
def world():
    return get_world(ck.scene_ids(TINY.splits)["train"][0], TINY)


@pytest.fixture(scope="module")
def pose(world):
    """A pose whose frame shows a salient object (one P1 may not leave out): the first room centre
    and heading that sees one."""
    for room in world.scene.rooms:
        for heading in np.arange(4) * math.pi / 2:
            frame = world.camera.render(*room.center, heading, 0.0)
            truth = ck.hcot.detector.ground_truth(frame, world.scene)
            if any(t.area >= TINY.annotate.salient_area for t in truth):
                return (*room.center, float(heading), 0.0)
    raise AssertionError("no pose of the first tiny house sees a salient object")


# ---- names and errors ---------------------------------------------------------------------------
def test_todays_names_are_registered_per_kind():
    assert ans.PERCEPTION.names() == ("detector", "transformers", "truth")
    assert ans.KNOWLEDGE.names() == ("cooccurrence", "embedding", "prior", "transformers")
    assert ans.PLANNING.names() == ("planner", "transformers")
    assert ans.knowledge_source_names() == ("cooccurrence", "embedding", "prior")


@pytest.mark.parametrize(
    ("field", "message"),
    [
        ("p1", r"annotate.p1 = 'x' is not allowed \(one of detector, transformers, truth\)"),
        ("p2", r"annotate.p2 = 'x' is not allowed \(one of cooccurrence, embedding, prior, "
               r"transformers\)"),
        ("l1", r"annotate.l1 = 'x' is not allowed \(one of cooccurrence, embedding, prior, "),
        ("l2", r"annotate.l2 = 'x' is not allowed \(one of planner, transformers\)"),
    ],
)  # fmt: skip
def test_a_bad_answerer_name_is_named_with_the_allowed_ones(field, message):
    cfg = replace(TINY.annotate, **{field: "x"})
    with pytest.raises(ValueError, match=message):
        ans.check_answerers(cfg)
    with pytest.raises(ValueError, match=message):
        check_annotate_config(cfg)  # what the annotate stage runs first
    with pytest.raises(ValueError, match=message):
        Annotator(replace(TINY, annotate=cfg))


def test_the_annotate_stage_checks_variant_and_datasets_against_their_specs():
    check_annotate_config(TINY.annotate)  # the preset's own config passes
    with pytest.raises(ValueError, match="unknown variant 'cot'; allowed values: pure_text, "):
        check_annotate_config(replace(TINY.annotate, variant="cot"))
    bad = replace(TINY.annotate, datasets=("hd70k", "hd35k_c05"))
    message = r"annotate.datasets: no dataset 'hd35k_c05'; allowed values: hd70k, hd50k, hd35k, "
    with pytest.raises(ValueError, match=message + r"hd35k_c16 \(Table I's training rows"):
        check_annotate_config(bad)
    with pytest.raises(ValueError, match="annotate.export_dataset: no dataset 'hd7k'; allowed"):
        check_annotate_config(replace(TINY.annotate, export_dataset="hd7k"))


def test_a_name_is_registered_once():
    with pytest.raises(ValueError, match="knowledge answerer 'prior' is already registered"):
        ans.register_knowledge("prior")(lambda preset, cache_dir=None: None)
    with pytest.raises(ValueError, match="must be an identifier"):
        ans.register_planning("two words")


# ---- a new answerer: one class, one registration ------------------------------------------------
@pytest.fixture
def kitchen_only():
    @ans.register_knowledge("kitchen_only")
    class KitchenOnly:
        """Believes every room is the kitchen, and the target is only ever there."""

        name = "kitchen_only"

        def __init__(self, preset, cache_dir=None):
            self.preset = preset

        def room_given_objects(self, categories):
            return {r: float(r == "kitchen") for r in ROOMS}

        def target_in_room(self, target, room_type):
            return 0.9 if room_type == "kitchen" else 0.0

        def relevance(self, obj, target):
            return 1.0 if obj == target else 0.25

    yield KitchenOnly
    ans.unregister_knowledge("kitchen_only")
    assert "kitchen_only" not in ans.KNOWLEDGE.names()


def test_a_registered_knowledge_source_answers_a_real_step(kitchen_only, world, pose, tmp_path):
    assert "kitchen_only" in ans.KNOWLEDGE.names()
    assert "kitchen_only" in ans.knowledge_source_names()
    assert isinstance(build_knowledge(TINY, tmp_path, ("kitchen_only",))["kitchen_only"],
                      kitchen_only)  # fmt: skip
    preset = _preset(p2="kitchen_only", p3="kitchen_only", l1="kitchen_only")
    annotator = Annotator(preset)
    assert annotator.rounds["P2"] is annotator.rounds["L1"]  # one answerer for the three rounds
    target = "bed"
    notes, _ = annotator.annotate_step(world, target, pose, 1, np.random.default_rng(0))
    assert notes.detections and notes.room == "kitchen"
    assert notes.room_posterior["kitchen"] == 1.0 and "kitchen" in notes.answers["P2"]
    others = {c for c in notes.relevance if c != target}
    assert others and all(notes.relevance[c] == 0.25 for c in others)
    assert notes.plausible is True and notes.plausible_p == 0.9  # 0.9 >= plausible_threshold
    assert "kitchen" in notes.answers["L1"] and notes.fallbacks == []
    assert notes.correct["P2"] == (notes.true_room == "kitchen")
    assert annotator.answerers == {"P1": "detector", "P2": "kitchen_only", "P3": "kitchen_only",
                                   "L1": "kitchen_only", "L2": "planner"}  # fmt: skip


def test_registered_perception_and_planning_answerers_are_used(world, pose):
    @ans.register_perception("blind")
    class Blind:
        def __init__(self, context):
            pass

        def objects(self, step):
            return ans.ObjectsAnswer([], "nothing at all")

    @ans.register_planning("always_stop")
    class AlwaysStop:
        def __init__(self, context):
            pass

        def suggest(self, step, ahead):
            text = pr.render_suggestion(pr.load_suggestions()["stop"], step.target)
            return ans.SuggestionAnswer(pr.parse_suggestion(text), False, text)

    try:
        annotator = Annotator(_preset(p1="blind", l2="always_stop"))
        notes, _ = annotator.annotate_step(world, "bed", pose, 0, np.random.default_rng(0))
    finally:
        ans.PERCEPTION.remove("blind")
        ans.PLANNING.remove("always_stop")
    assert notes.detections == [] and notes.answers["P1"] == "nothing at all"
    assert notes.truth and notes.correct["P1"] is False  # it missed what is in view
    assert notes.suggestion["kind"] == "stop" and notes.alignment == "agree"  # action 0 is stop


def test_an_unparsed_room_falls_back_to_the_hallway_and_is_counted(world, pose):
    @ans.register_knowledge_rounds("shrugs")
    class Shrugs:
        """Names no room (as a model's free text may); knows nothing else either."""

        def __init__(self, context):
            pass

        def room(self, step, categories):
            return ans.RoomAnswer(None, {}, "no idea")

    try:
        annotator = Annotator(_preset(p2="shrugs"))
        notes, _ = annotator.annotate_step(world, "bed", pose, 1, np.random.default_rng(0))
    finally:
        ans.unregister_knowledge("shrugs")
    assert notes.room is None and notes.fallbacks == ["P2_unparsed"]
    assert ans.FALLBACK_ROOM in notes.answers["L1"]  # L1 (co-occurrence) judged the hallway
    assert notes.correct["P2"] is False


def test_transformers_answerers_load_torch_only_when_built(tmp_path):
    code = (
        "import sys\n"
        "import clcot_kit as ck\n"
        "from clcot_kit.hcot.datasets import make_annotator\n"
        "from pathlib import Path\n"
        f"a = make_annotator(ck.get_preset('tiny'), Path({str(tmp_path)!r}))\n"
        "assert a.model is None and 'torch' not in sys.modules, sorted(sys.modules)\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]
    with pytest.raises(ValueError, match="annotate.model_path is empty; a round is set to"):
        Annotator(_preset(l2="transformers"))


# ---- variants -----------------------------------------------------------------------------------
def test_variants_are_discovered_from_the_folder(tmp_path):
    assert pr.variant_names() == ("pure_text", "standard_cot", "hcot")  # Table V's rows
    folder = tmp_path / "prompts"
    shutil.copytree(pr.PROMPTS_DIR, folder)
    text = (folder / "standard_cot.toml").read_text()
    text = text.replace('name = "standard_cot"', 'name = "terse"').replace("row = 2", "row = 9")
    (folder / "terse.toml").write_text(text.replace("Think step by step", "Briefly"))
    assert pr.variant_names(folder) == ("pure_text", "standard_cot", "hcot", "terse")
    assert "Briefly" in pr.load_template("terse", folder).turns[0].question
    (folder / "terse.toml").unlink()
    assert pr.variant_names(folder) == pr.variant_names()  # a removed file is gone at once
