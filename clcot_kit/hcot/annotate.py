"""The H-CoT generator (paper §III-C, §IV-B): one demonstration step -> one annotated QA sample.

For each kept step of a cleaned demonstration the generator re-renders the frame at the step's pose
and runs the H-CoT rounds, each answered by the answerer the config names for it
(clcot_kit.hcot.answerers holds the registries; the paper's model per round in brackets):

    P1 objects and their arrangement   perception: detector | truth | transformers  (Qwen-VL-Chat)
    P2 which room, from the objects    knowledge: a knowledge source | transformers (Qwen-7B)
    P3 each object's relevance         knowledge                                    (Qwen-7B)
    L1 is this room plausible          knowledge                                    (GPT-3.5-turbo)
    L2 what to do, at a high level     planning: planner | transformers             (GPT-3.5-turbo)
    L3 the action                      always the human's action: it is the training label

Then the closed loop (clcot_kit.hcot.confidence): the suggestion parsed from the L2 answer is
aligned with the human's action, and combined with P1's certainty into the sample's confidence.

Because the simulator knows the truth, every round is marked right or wrong: P1 against the
renderer's ground truth (misses of salient objects, false positives, confusions, side errors),
P2 against the room type the agent stands in (in a doorway, the nearest room), P3 against
whether a target instance shares the object's room in this house, L1 against whether this room
holds a target, and L2 against the suggestion the same planner makes from true perception and
the generator's prior, unhallucinated.

One fallback is taken, and counted: when P2's answer names no room type (a model's free text), the
step records `P2_unparsed` and L1 is asked about `FALLBACK_ROOM` (the hallway: every house has
one); each variant's summary.json counts these steps per dataset (`fallbacks`).

The hidden pass is always H-CoT; the variant (pure_text, standard_cot, hcot, or any other file of
data/prompts) only decides which of its answers the conversation shows. So the QA datasets of the
ablation share steps, images, labels and confidences, and differ in their text alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clcot_kit.core.actions import ACTION_NAMES, LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP
from clcot_kit.core.config import Preset
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.answerers import (
    FALLBACK_ROOM,
    PARSED_BOX,
    Dialogue,
    Step,
    StepNotes,
    answerer_names,
    build_answerers,
    build_context,
)
from clcot_kit.hcot.confidence import alignment, confidence, detection_certainty
from clcot_kit.hcot.detector import detection_errors, ground_truth
from clcot_kit.hcot.knowledge import KnowledgeSource, PriorKnowledge
from clcot_kit.hcot.planner import Suggestion, depth_ahead, truthful_suggestion
from clcot_kit.sim.camera import Frame
from clcot_kit.sim.world import World

HIDDEN_ROUNDS = ("P1", "P2", "P3", "L1", "L2")


def select_steps(actions: list[int], keep_forward_every: int, keep_turn_every: int) -> list[int]:
    """Steps that become samples: in each run of identical actions the first, then every k-th
    (k = keep_forward_every for move_forward, keep_turn_every for turns); stop and look
    up/down steps always (see AnnotateConfig)."""
    kept, run = [], 0
    for t, a in enumerate(actions):
        run = run + 1 if t > 0 and actions[t - 1] == a else 0
        if a in (STOP, LOOK_UP, LOOK_DOWN):
            every = 1
        else:
            every = keep_forward_every if a == MOVE_FORWARD else keep_turn_every
        if run % every == 0:
            kept.append(t)
    return kept


class Annotator:
    """Runs the hidden H-CoT pass with the answerers the preset's AnnotateConfig names.

    `knowledge` holds knowledge sources already built (name -> source; missing ones are built on
    demand, caching in `cache_dir`); `model` answers the rounds set to `transformers` (loaded from
    annotate.model_path when not given)."""

    def __init__(
        self,
        preset: Preset,
        knowledge: dict[str, KnowledgeSource] | None = None,
        model: object = None,
        cache_dir: str | Path | None = None,
    ) -> None:
        self.preset, self.cfg = preset, preset.annotate
        self.truth_knowledge = PriorKnowledge(preset.knowledge)
        self.phrases = pr.load_phrases()
        self.template = pr.load_template("hcot")  # the hidden pass asks H-CoT's questions
        missing = [r for r in HIDDEN_ROUNDS if r not in self.template.rounds]
        if missing:
            raise ValueError(f"{self.template.path}: the hidden pass needs round(s) {missing}")
        context = build_context(preset, knowledge, cache_dir, model)
        self.rounds = build_answerers(self.cfg, context)
        """Hidden round -> its answerer (clcot_kit.hcot.answerers)."""
        self.knowledge, self.model = context.knowledge, context.model
        self.answerers = answerer_names(self.cfg)
        """Hidden round -> the name of its answerer."""

    def annotate_step(
        self, world: World, target: str, pose: tuple, action: int, rng: np.random.Generator
    ) -> tuple[StepNotes, Frame]:
        """The hidden H-CoT pass at one pose, and the frame it saw."""
        x, y, heading, pitch = pose
        frame = world.camera.render(x, y, heading, pitch)
        truth = ground_truth(frame, world.scene, self.preset.detector.min_area)
        notes = StepNotes(target=target, action=int(action), detections=[], truth=truth)
        room_id = room_of(world.scene, x, y)
        notes.true_room = world.scene.rooms[room_id].room_type if room_id >= 0 else ""
        step = Step(self.preset, world, frame, notes, rng, self.phrases,
                    Dialogue(self._questions(target)), self.model)  # fmt: skip
        self._perceive(step)
        self._plan(step)
        self._grade(notes, world, room_id)
        notes.alignment = alignment(notes.suggestion, notes.action)
        notes.certainty = detection_certainty([d.confidence for d in notes.detections],
                                              self.preset.confidence)  # fmt: skip
        notes.confidence = confidence(notes.certainty, notes.alignment, self.preset.confidence)
        return notes, frame

    def _questions(self, target: str) -> dict[str, str]:
        # the dialogue carries no <image> placeholder: a VLM gets the frame with each question
        questions: dict[str, str] = {}
        for turn in self.template.turns:  # a round asked twice keeps its first question
            text = turn.question.format(target=target, actions=pr.allowed_actions_text())
            questions.setdefault(turn.round, text.replace("<image>\n", ""))
        return questions

    def _perceive(self, step: Step) -> None:
        notes = step.notes
        objects = self.rounds["P1"].objects(step)
        notes.detections = objects.detections
        step.say("P1", objects.text)
        cats = [d.category for d in notes.detections]
        room = self.rounds["P2"].room(step, cats)
        notes.room, notes.room_posterior = room.room, room.posterior
        step.say("P2", room.text)
        relevance = self.rounds["P3"].relevance(step, sorted(set(cats)))
        notes.relevance = relevance.relevance
        step.say("P3", relevance.text)

    def _plan(self, step: Step) -> None:
        notes = step.notes
        room = notes.room
        if room is None:  # P2 named no room type: L1 judges the fallback room, counted
            room = FALLBACK_ROOM
            notes.fallbacks.append("P2_unparsed")
        plausible = self.rounds["L1"].plausible(step, room)
        notes.plausible, notes.plausible_p = plausible.plausible, plausible.p
        step.say("L1", plausible.text)
        ahead = depth_ahead(step.frame.depth)
        suggestion = self.rounds["L2"].suggest(step, ahead)
        notes.suggestion, notes.hallucinated = suggestion.suggestion, suggestion.hallucinated
        step.say("L2", suggestion.text)
        notes.reasoned = self._truthful_plan(notes, ahead)

    def _truthful_plan(self, notes: StepNotes, ahead: float) -> Suggestion:
        # L2's reference: the same planner fed the truth (true objects, the true room) and the
        # generator's prior (general knowledge, not this house's layout), never hallucinating
        truth, target, prior = notes.truth, notes.target, self.truth_knowledge
        truth = truth[: self.preset.detector.max_detections]
        relevance = {d.category: prior.relevance(d.category, target) for d in truth}
        plausible = prior.target_in_room(target, notes.true_room or FALLBACK_ROOM)
        thr = self.preset.planner.plausible_threshold
        return truthful_suggestion(truth, target, relevance, plausible >= thr, ahead,
                                   self.preset.planner)  # fmt: skip

    # ---- truth -------------------------------------------------------------------------------
    def _grade(self, notes: StepNotes, world: World, room_id: int) -> None:
        scene = world.scene
        target_rooms = {b.room_id for b in scene.instances_of(notes.target)}
        notes.true_near = {d.box_id: scene.boxes[d.box_id].room_id in target_rooms
                           for d in notes.detections if d.box_id >= 0}  # fmt: skip
        notes.true_plausible = room_id >= 0 and room_id in target_rooms
        limit = self.preset.detector.max_detections
        notes.correct = {
            "P1": _p1_correct(notes, self.cfg.salient_area, limit),
            "P2": None if not notes.true_room else notes.room == notes.true_room,
            "P3": _p3_correct(notes, self.preset.planner.relevance_threshold),
            "L1": None if notes.plausible is None or room_id < 0
            else notes.plausible == notes.true_plausible,
            "L2": notes.suggestion is not None
            and (notes.suggestion["kind"], notes.suggestion["side"], notes.suggestion["obj"])
            == notes.reasoned.key(),
        }  # fmt: skip
        notes.correct["all"] = not any(v is False for v in notes.correct.values())


def room_of(scene, x: float, y: float) -> int:
    """The room containing (x, y); in a doorway (inside no room) the nearest room."""
    inside = scene.room_at(x, y)
    if inside >= 0 or not scene.rooms:
        return inside
    gap = lambda r: max(r.x0 - x, 0, x - r.x1) ** 2 + max(r.y0 - y, 0, y - r.y1) ** 2  # noqa: E731
    return min(scene.rooms, key=lambda r: (gap(r), r.room_id)).room_id


def _p1_correct(notes: StepNotes, salient_area: float, limit: int) -> bool:
    if any(d.box_id == PARSED_BOX for d in notes.detections):
        return _p1_text_correct(notes, salient_area, limit)
    # only the `limit` largest objects can be missed: a VLM naming six things may leave a seventh
    errors = detection_errors(notes.detections, notes.truth, limit=limit)
    areas = {t.box_id: t.area for t in notes.truth}
    salient_misses = [b for b in errors["missed_box_ids"] if areas[b] >= salient_area]
    wrong = errors["false_positives"] + errors["confusions"] + errors["side_errors"]
    return wrong == 0 and not salient_misses


def _p1_text_correct(notes: StepNotes, salient_area: float, limit: int) -> bool:
    # free text is graded by names: nothing named that is not in view, no salient object left out
    named = {d.category for d in notes.detections}
    in_view = {t.category for t in notes.truth}
    salient = {t.category for t in notes.truth[:limit] if t.area >= salient_area}
    return named <= in_view and salient <= named


def _p3_correct(notes: StepNotes, threshold: float) -> bool | None:
    graded = [d for d in notes.detections if d.box_id != PARSED_BOX and d.category != notes.target]
    if not graded and any(d.box_id == PARSED_BOX for d in notes.detections):
        return None  # a model's objects name no box, so their rooms are unknown
    for d in graded:
        said_near = notes.relevance.get(d.category, 0.0) >= threshold
        if said_near != notes.true_near.get(d.box_id, False):
            return False
    return True


def conversation_fields(notes: StepNotes) -> dict[str, str]:
    """The template fields of one step (prompts.TURN_FIELDS)."""
    a = notes.answers
    return {
        "target": notes.target,
        "objects": a.get("P1", ""),
        "room_sentence": a.get("P2", ""),
        "relevance_sentence": a.get("P3", ""),
        "plausible_sentence": a.get("L1", ""),
        "suggestion": a.get("L2", ""),
        "action": ACTION_NAMES[notes.action],
        "actions": pr.allowed_actions_text(),
    }
