"""What an answerer of the hidden H-CoT pass sees and returns (registered in hcot.answerers).

`StepNotes` is everything the pass finds at one step; `Step` is one step as an answerer sees it
(the frame, the world, the step's random generator, the notes of the rounds before, and `ask`,
which sends the `Dialogue` so far and the round's question to the annotator's model);
`BuildContext` is what answerers are built from. The three protocols say what each kind of
answerer does: `PerceptionAnswerer` (P1), `KnowledgeAnswerer` (P2, P3, L1), `PlanningAnswerer`
(L2), each returning one of the small answer records below (the values and the sentence).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from clcot_kit.core.config import Preset
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.knowledge import KnowledgeSource
from clcot_kit.hcot.planner import Suggestion
from clcot_kit.sim.camera import Frame
from clcot_kit.sim.world import World

FALLBACK_ROOM = "hallway"
"""The room L1 is asked about when P2's answer names no room type (a model's free text): the room
every house has. Each such step records the fallback `P2_unparsed` (StepNotes.fallbacks), and
summary.json counts them per dataset."""
FALLBACKS = ("P2_unparsed",)
"""The fallbacks the hidden pass may take, each counted in summary.json (`fallbacks`)."""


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
    fallbacks: list[str] = field(default_factory=list)
    """The fallbacks (FALLBACKS) this step took, e.g. P2_unparsed."""


PARSED_BOX = -2
"""box_id of an object read from a model's free-text P1 answer: it names no box, so its room (and
P3's truth) is unknown, unlike a simulated false positive (-1)."""


def parsed_detection(category: str, side: str, distance: float) -> Detection:
    """A detection read from a model's free-text P1: no box, no certainty of its own (0.5)."""
    return Detection(category, side, distance, 0.0, 0.5, PARSED_BOX, "", "")


# ---- what an answerer sees ---------------------------------------------------------------------
class Dialogue:
    """The hidden pass's conversation so far, as chat messages (what a model answerer is sent).
    `questions` maps each round to its question, the target filled in and without the <image>
    placeholder (a VLM gets the frame with every question instead)."""

    def __init__(self, questions: Mapping[str, str]) -> None:
        self.questions = dict(questions)
        self.messages: list[dict[str, str]] = []

    def pending(self, round_id: str) -> list[dict[str, str]]:
        """The messages so far and this round's question, to send to a model."""
        return [*self.messages, {"role": "user", "content": self.questions[round_id]}]

    def record(self, round_id: str, answer: str) -> None:
        self.messages += [{"role": "user", "content": self.questions[round_id]},
                          {"role": "assistant", "content": answer}]  # fmt: skip


@dataclass
class Step:
    """One step of the hidden pass, as its answerers see it."""

    preset: Preset
    world: World
    frame: Frame
    notes: StepNotes
    """What the rounds before found (target, truth, detections, room, ...)."""
    rng: np.random.Generator
    """This step's generator (seeded by preset seed, demo, step); draw in a fixed order."""
    phrases: dict
    """The sentence pieces of data/prompts/phrases.toml."""
    dialogue: Dialogue
    model: Any = None
    """The annotator's model (hf_backend.TransformersAnswerer or alike), for `ask`."""

    @property
    def target(self) -> str:
        return self.notes.target

    def ask(self, round_id: str) -> str:
        """The model's answer to this round's question after the conversation so far, with the
        frame (a text-only model ignores it), stripped of a final full stop."""
        if self.model is None:
            raise ValueError(f"round {round_id} asks a model, but the annotator has none")
        text = self.model.answer(self.dialogue.pending(round_id), self.frame.rgb)
        return text.strip().rstrip(".") or "(no answer)"

    def say(self, round_id: str, text: str) -> None:
        """Record a round's answer: in the notes and in the dialogue later rounds see."""
        self.notes.answers[round_id] = text
        self.dialogue.record(round_id, text)


@dataclass
class BuildContext:
    """What answerers are built from: the preset, the knowledge sources built so far (filled on
    demand by `make_source`, cached in `cache_dir`), and the model for `transformers` rounds
    (loaded on demand)."""

    preset: Preset
    make_source: Callable[[str, Preset, Path | None], KnowledgeSource]
    """answerers.make_knowledge: builds a registered source by name."""
    knowledge: dict[str, KnowledgeSource] = field(default_factory=dict)
    cache_dir: Path | None = None
    model: Any = None

    def source(self, name: str) -> KnowledgeSource:
        if name not in self.knowledge:
            self.knowledge[name] = self.make_source(name, self.preset, self.cache_dir)
        return self.knowledge[name]

    def load_model(self) -> Any:
        """The model (built once, from `annotate.model_path`, importing torch only now)."""
        if self.model is None:
            path = self.preset.annotate.model_path
            if not path:
                raise ValueError(
                    "annotate.model_path is empty; a round is set to 'transformers' (set it to a "
                    "local Hugging Face model folder)"
                )
            from clcot_kit.hcot.hf_backend import TransformersAnswerer  # torch loads only here

            self.model = TransformersAnswerer(path, seed=self.preset.seed)
        return self.model


# ---- the answers and the protocols --------------------------------------------------------------
@dataclass(frozen=True)
class ObjectsAnswer:
    detections: list[Detection]
    text: str


@dataclass(frozen=True)
class RoomAnswer:
    room: str | None
    """The room type named, or None when the answer names none (FALLBACK_ROOM follows)."""
    posterior: dict[str, float]
    """Over every room type, when the answerer has one; {} for free text."""
    text: str


@dataclass(frozen=True)
class RelevanceAnswer:
    relevance: dict[str, float]
    """Seen category -> [0, 1], how strongly it suggests the target is near."""
    text: str


@dataclass(frozen=True)
class PlausibleAnswer:
    plausible: bool | None
    """Whether the target could be in this room; None when the answer says neither."""
    p: float
    """The probability behind it (0 for free text)."""
    text: str


@dataclass(frozen=True)
class SuggestionAnswer:
    suggestion: dict | None
    """{"kind", "side", "obj", "target"} parsed from the text, or None."""
    hallucinated: bool
    """True when the answerer knows it replaced its reasoned suggestion (the planner does)."""
    text: str


class PerceptionAnswerer(Protocol):
    """P1: which objects are in view, and how they are arranged."""

    def objects(self, step: Step) -> ObjectsAnswer: ...


class KnowledgeAnswerer(Protocol):
    """P2 (room-level inference), P3 (object-level association), L1 (scene-level reasoning)."""

    def room(self, step: Step, categories: list[str]) -> RoomAnswer:
        """P2 from the categories P1 named (repeats kept)."""
        ...

    def relevance(self, step: Step, categories: list[str]) -> RelevanceAnswer:
        """P3 for each seen category (unique, sorted)."""
        ...

    def plausible(self, step: Step, room: str) -> PlausibleAnswer:
        """L1: could the target be in this room (P2's, or FALLBACK_ROOM)?"""
        ...


class PlanningAnswerer(Protocol):
    """L2: a high-level suggestion ("approach the sofa on the left")."""

    def suggest(self, step: Step, ahead: float) -> SuggestionAnswer:
        """`ahead`: metres free straight ahead (planner.depth_ahead of the frame)."""
        ...
