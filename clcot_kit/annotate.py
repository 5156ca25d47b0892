"""The H-CoT generator (paper §III-C, §IV-B): one demonstration step -> one annotated QA sample.

For each kept step of a cleaned demonstration the generator re-renders the frame at the step's pose
and runs the H-CoT rounds, each answered by the answerer the config names for it:

    P1 objects and their arrangement   detector (clcot_kit.detector) | truth | transformers
    P2 which room, from the objects    a knowledge source (clcot_kit.knowledge) | transformers
    P3 each object's relevance         a knowledge source | transformers
    L1 is this room plausible          a knowledge source | transformers
    L2 what to do, at a high level     planner (clcot_kit.planner) | transformers
    L3 the action                      always the human's action: it is the training label

Then the closed loop (clcot_kit.confidence): the suggestion parsed from the L2 answer is aligned
with the human's action, and combined with P1's certainty into the sample's confidence.

Because the simulator knows the truth, every round is marked right or wrong: P1 against the
renderer's ground truth (misses of salient objects, false positives, confusions, side errors),
P2 against the room type the agent stands in (in a doorway, the nearest room), P3 against
whether a target instance shares the object's room in this house, L1 against whether this room
holds a target, and L2 against the suggestion the same planner makes from true perception and
the generator's prior, unhallucinated.

The hidden pass is always H-CoT; the variant (pure_text, standard_cot, hcot) only decides which of
its answers the conversation shows. So the three QA datasets of the ablation share steps, images,
labels and confidences, and differ in their text alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clcot_kit import layout
from clcot_kit import prompts as pr
from clcot_kit.camera import Frame
from clcot_kit.confidence import alignment, confidence, detection_certainty
from clcot_kit.config import Preset
from clcot_kit.detector import Detection, SimulatedDetector, detection_errors, ground_truth
from clcot_kit.env import ACTION_NAMES, LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP
from clcot_kit.knowledge import KnowledgeSource, PriorKnowledge
from clcot_kit.planner import Suggestion, depth_ahead, suggest, truthful_suggestion
from clcot_kit.world import World

HIDDEN_ROUNDS = ("P1", "P2", "P3", "L1", "L2")
SEATS = {"chair": "chairs", "stool": "stools", "seating": "seating"}  # seat -> its plural
SURFACES = ("table", "counter")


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


@dataclass
class StepNotes:
    """Everything the hidden H-CoT pass found at one step (what the notebooks inspect)."""

    target: str
    action: int
    detections: list[Detection]
    truth: list[Detection]
    room_posterior: dict[str, float] = field(default_factory=dict)
    room: str | None = None
    true_room: str = ""
    relevance: dict[str, float] = field(default_factory=dict)
    true_near: dict[int, bool] = field(default_factory=dict)
    """box_id -> whether a target instance stands in that object's room."""
    plausible_p: float = 0.0
    plausible: bool | None = None
    true_plausible: bool = False
    suggestion: dict | None = None
    """Parsed from the L2 answer: {"kind", "side", "obj", "target"}, or None."""
    reasoned: Suggestion | None = None
    """The planner's suggestion from true perception (L2's truth)."""
    hallucinated: bool = False
    answers: dict[str, str] = field(default_factory=dict)
    """Round -> the sentence its answerer wrote (what fills the template's field)."""
    correct: dict[str, bool | None] = field(default_factory=dict)
    alignment: str = "contradict"
    certainty: float = 0.0
    confidence: float = 0.0


PARSED_BOX = -2
"""box_id of an object read from a model's free-text P1 answer: it names no box, so its room (and
P3's truth) is unknown, unlike a simulated false positive (-1)."""


class Annotator:
    """Runs the hidden H-CoT pass; `knowledge` maps source names to built sources, `model` is a
    clcot_kit.hf_backend.TransformersAnswerer for rounds set to `transformers`."""

    def __init__(
        self, preset: Preset, knowledge: dict[str, KnowledgeSource], model: object = None
    ) -> None:
        self.preset, self.cfg = preset, preset.annotate
        self.detector = SimulatedDetector(preset.detector)
        self.knowledge, self.model = knowledge, model
        self.truth_knowledge = PriorKnowledge(preset.knowledge)
        self.phrases = pr.load_phrases()
        self.template = pr.load_template("hcot")  # the hidden pass asks H-CoT's questions
        missing = [r for r in HIDDEN_ROUNDS if r not in self.template.rounds]
        if missing:
            raise ValueError(f"{self.template.path}: the hidden pass needs round(s) {missing}")
        rounds = {"P1": self.cfg.p1, "P2": self.cfg.p2, "P3": self.cfg.p3, "L1": self.cfg.l1}
        self.answerers = {**rounds, "L2": self.cfg.l2}
        if "transformers" in self.answerers.values() and model is None:
            raise ValueError(
                "annotate: a round is set to 'transformers' but no model was given "
                "(set annotate.model_path to a local Hugging Face model folder)"
            )
        for name in set(self.answerers.values()) - {"detector", "truth", "planner", "transformers"}:
            if name not in knowledge:
                raise ValueError(f"annotate: knowledge source {name!r} was not built")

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
        history: list[dict] = []
        self._perceive(notes, frame, world, history, rng)
        self._plan(notes, frame, history, rng)
        self._grade(notes, world, room_id)
        notes.alignment = alignment(notes.suggestion, notes.action)
        notes.certainty = detection_certainty([d.confidence for d in notes.detections],
                                              self.preset.confidence)  # fmt: skip
        notes.confidence = confidence(notes.certainty, notes.alignment, self.preset.confidence)
        return notes, frame

    # ---- perception rounds -------------------------------------------------------------------
    def _perceive(self, notes: StepNotes, frame, world: World, history: list, rng) -> None:
        target, image = notes.target, frame.rgb
        if self.answerers["P1"] == "transformers":
            text = self._ask("P1", notes, history, image)
            notes.detections = [_parsed_detection(*o) for o in pr.parse_objects(text)]
        else:
            if self.answerers["P1"] == "truth":  # a perfect VLM still names only a few things
                notes.detections = notes.truth[: self.preset.detector.max_detections]
            else:
                notes.detections = self.detector.detect(frame, world.scene, rng)
            self._say("P1", notes, history, objects_text(notes.detections, self.phrases))
        cats = [d.category for d in notes.detections]
        if self.answerers["P2"] == "transformers":
            notes.room = pr.parse_room(self._ask("P2", notes, history, image))
        else:
            source = self.knowledge[self.answerers["P2"]]
            notes.room_posterior = source.room_given_objects(cats)
            notes.room = max(notes.room_posterior, key=notes.room_posterior.get)
            self._say("P2", notes, history, room_text(cats, notes.room, source, self.phrases))
        unique = sorted(set(cats))
        if self.answerers["P3"] == "transformers":
            notes.relevance = pr.parse_relevance(self._ask("P3", notes, history, image), unique)
        else:
            source = self.knowledge[self.answerers["P3"]]
            notes.relevance = {c: round(source.relevance(c, target), 3) for c in unique}
            threshold = self.preset.planner.relevance_threshold
            text = relevance_text(notes.relevance, target, threshold, self.phrases)
            self._say("P3", notes, history, text)

    # ---- planning rounds ---------------------------------------------------------------------
    def _plan(self, notes: StepNotes, frame, history: list, rng) -> None:
        target, planner = notes.target, self.preset.planner
        if self.answerers["L1"] == "transformers":
            notes.plausible = pr.parse_yes_no(self._ask("L1", notes, history, frame.rgb))
        else:
            source = self.knowledge[self.answerers["L1"]]
            room = notes.room or "hallway"
            notes.plausible_p = round(source.target_in_room(target, room), 3)
            notes.plausible = notes.plausible_p >= planner.plausible_threshold
            text = plausible_text(notes.plausible, room, target, notes.plausible_p, self.phrases)
            self._say("L1", notes, history, text)
        ahead = depth_ahead(frame.depth)
        if self.answerers["L2"] == "transformers":
            text = self._ask("L2", notes, history, frame.rgb)
            notes.suggestion = _as_episode_suggestion(pr.parse_suggestion(text), target)
        else:
            s = suggest(notes.detections, target, notes.relevance, bool(notes.plausible), ahead,
                        planner, rng)  # fmt: skip
            notes.hallucinated = s.hallucinated
            kind = pr.load_suggestions()[s.kind]
            text = pr.render_suggestion(kind, target, s.obj, s.side)
            self._say("L2", notes, history, text)
            notes.suggestion = pr.parse_suggestion(text)  # closed loop: parse what was written
        notes.reasoned = self._truthful_plan(notes, ahead)

    def _truthful_plan(self, notes: StepNotes, ahead: float) -> Suggestion:
        # L2's reference: the same planner fed the truth (true objects, the true room) and the
        # generator's prior (general knowledge, not this house's layout), never hallucinating
        truth, target, prior = notes.truth, notes.target, self.truth_knowledge
        truth = truth[: self.preset.detector.max_detections]
        relevance = {d.category: prior.relevance(d.category, target) for d in truth}
        plausible = prior.target_in_room(target, notes.true_room or "hallway")
        thr = self.preset.planner.plausible_threshold
        return truthful_suggestion(truth, target, relevance, plausible >= thr, ahead,
                                   self.preset.planner)  # fmt: skip

    # ---- answers -----------------------------------------------------------------------------
    def _question(self, round_id: str, target: str) -> str:
        turn = next(t for t in self.template.turns if t.round == round_id)
        return turn.question.format(target=target, actions=pr.allowed_actions_text())

    def _say(self, round_id: str, notes: StepNotes, history: list, text: str) -> None:
        notes.answers[round_id] = text
        # the history carries no <image> placeholder: a VLM gets the frame with each question
        question = self._question(round_id, notes.target).replace("<image>\n", "")
        history += [{"role": "user", "content": question},
                    {"role": "assistant", "content": text}]  # fmt: skip

    def _ask(self, round_id: str, notes: StepNotes, history: list, image) -> str:
        question = self._question(round_id, notes.target).replace("<image>\n", "")
        messages = [*history, {"role": "user", "content": question}]
        text = self.model.answer(messages, image).strip().rstrip(".") or "(no answer)"
        self._say(round_id, notes, history, text)
        return text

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


def _as_episode_suggestion(parsed: dict | None, target: str) -> dict | None:
    # a model saying "approach the sofa" while looking for a bed means an object, not the target
    if parsed and parsed["kind"] == "approach_target" and parsed["target"] != target:
        return {**parsed, "kind": "approach_object", "obj": parsed["target"], "target": target}
    return parsed


def _parsed_detection(category: str, side: str, distance: float) -> Detection:
    # A model's free-text P1: no box, no certainty of its own (a neutral 0.5)
    return Detection(category, side, distance, 0.0, 0.5, PARSED_BOX, "", "")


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


# ---- answer sentences ---------------------------------------------------------------------------
def objects_text(detections: list[Detection], phrases: dict) -> str:
    """P1: each detection, then one arrangement sentence ("a table is centrally positioned with
    surrounding chairs", or how the two largest objects stand to each other)."""
    if not detections:
        return phrases[("objects", "none")]
    parts = [phrases[("objects", "object")].format(
        category=d.category, side=pr.side_words(d.side), distance=f"{d.distance:.1f}")
        for d in detections]  # fmt: skip
    arrangement = _arrangement(detections, phrases)
    return "; ".join(parts) + (f"; {arrangement}" if arrangement else "")


def _arrangement(detections: list[Detection], phrases: dict) -> str:
    cats = [d.category for d in detections]
    surfaces = [d for d in detections if d.category in SURFACES and d.side == "center"]
    seats = [c for c in cats if c in SEATS]
    if surfaces and len(seats) >= 2:
        seat = min(sorted(set(seats)), key=lambda c: -seats.count(c))  # most seen; ties by name
        return phrases[("objects", "group")].format(a=surfaces[0].category, b=SEATS[seat])
    if len(detections) < 2:
        return ""
    a, b = detections[0], detections[1]
    order = {"left": 0, "center": 1, "right": 2}
    if a.side != b.side:
        relation = "to the left of" if order[a.side] < order[b.side] else "to the right of"
    elif abs(a.distance - b.distance) > 1.0:
        relation = "in front of" if a.distance < b.distance else "behind"
    else:
        relation = "next to"
    return phrases[("objects", "pair")].format(a=a.category, b=b.category, relation=relation)


def room_text(cats: list[str], room: str, source: KnowledgeSource, phrases: dict) -> str:
    """P2: the room, with the (up to two) seen categories that favour it most as evidence."""
    p = f"{source.room_given_objects(cats)[room]:.2f}"
    alone = {c: source.room_given_objects([c])[room] for c in set(cats)}  # each on its own
    # sorted names first, then a stable sort by score: ties keep alphabetical order, so the text
    # does not depend on set order (which changes with PYTHONHASHSEED)
    support = sorted(sorted(alone), key=lambda c: -alone[c])
    support = [c for c in support if alone[c] > 1 / len(layout.ROOM_TYPES)]
    if not support:
        return phrases[("room", "without_evidence")].format(room=room, p=p)
    evidence = " and ".join(f"a {c}" for c in support[:2])
    return phrases[("room", "with_evidence")].format(evidence=evidence, room=room, p=p)


def relevance_text(relevance: dict[str, float], target: str, threshold: float, phrases) -> str:
    """P3: one phrase per seen category, most relevant first, each with its score."""
    if not relevance:
        return phrases[("relevance", "none")].format(target=target)
    ranked = sorted(relevance.items(), key=lambda kv: (-kv[1], kv[0]))
    return "; ".join(
        phrases[("relevance", "likely" if s >= threshold else "unlikely")].format(
            obj=c, target=target, score=f"{s:.2f}")
        for c, s in ranked)  # fmt: skip


def plausible_text(plausible: bool, room: str, target: str, p: float, phrases: dict) -> str:
    key = ("plausible", "yes" if plausible else "no")
    return phrases[key].format(room=room, target=target, p=f"{p:.2f}")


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
