"""The kit's own answerers, one class per registered name (clcot_kit.hcot.answerers registers them).

| round (paper §IV-B's words) | paper's model | answerers here |
| --- | --- | --- |
| P1 subgoal detection | Qwen-VL-Chat | detector (a simulated VLM), truth, transformers |
| P2 semantic guesswork, P3 object-target association | Qwen-7B | a knowledge source, transformers |
| L1 scene-level reasoning | GPT-3.5-turbo | a knowledge source, transformers |
| L2 high-level action suggestion | GPT-3.5-turbo | planner (rules, hallucinating), transformers |

The knowledge sources (`cooccurrence`, `embedding`, `prior`: clcot_kit.hcot.knowledge) answer P2,
P3 and L1 with numbers, which `SourceRounds` turns into the sentences of phrases.toml. The
`Model*` answerers send the round's question to the annotator's model and parse its free text
back (clcot_kit.hcot.prompts), so a real model's answer feeds the next round as ours do.
"""

from __future__ import annotations

from pathlib import Path

from clcot_kit.core.config import Preset
from clcot_kit.hcot import free_text
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.answer_context import (
    BuildContext,
    ObjectsAnswer,
    PlausibleAnswer,
    RelevanceAnswer,
    RoomAnswer,
    Step,
    SuggestionAnswer,
    parsed_detection,
)
from clcot_kit.hcot.detector import SimulatedDetector
from clcot_kit.hcot.knowledge import CooccurrenceKnowledge, KnowledgeSource, PriorKnowledge
from clcot_kit.hcot.knowledge_embedding import EmbeddingKnowledge
from clcot_kit.hcot.planner import suggest
from clcot_kit.hcot.sentences import objects_text, plausible_text, relevance_text, room_text


# ---- P1 -----------------------------------------------------------------------------------------
class DetectorPerception:
    """P1 by the simulated VLM detector: misses, confusions, side errors, hallucinations."""

    def __init__(self, context: BuildContext) -> None:
        self.detector = SimulatedDetector(context.preset.detector)

    def objects(self, step: Step) -> ObjectsAnswer:
        found = self.detector.detect(step.frame, step.world.scene, step.rng)
        return ObjectsAnswer(found, objects_text(found, step.phrases))


class TruthPerception:
    """P1 from the renderer's truth: a perfect VLM, which still names only a few things."""

    def __init__(self, context: BuildContext) -> None:
        self.limit = context.preset.detector.max_detections

    def objects(self, step: Step) -> ObjectsAnswer:
        found = step.notes.truth[: self.limit]
        return ObjectsAnswer(found, objects_text(found, step.phrases))


class ModelPerception:
    """P1 by the model; the objects are read from its text (they name no box)."""

    def __init__(self, context: BuildContext) -> None:
        context.load_model()

    def objects(self, step: Step) -> ObjectsAnswer:
        text = step.ask("P1")
        return ObjectsAnswer([parsed_detection(*o) for o in free_text.parse_objects(text)], text)


# ---- P2, P3, L1 ---------------------------------------------------------------------------------
class SourceRounds:
    """P2, P3 and L1 answered from a knowledge source's numbers, in the kit's sentences."""

    def __init__(self, source: KnowledgeSource) -> None:
        self.source = source

    def room(self, step: Step, categories: list[str]) -> RoomAnswer:
        posterior = self.source.room_given_objects(categories)
        room = max(posterior, key=posterior.get)
        return RoomAnswer(room, posterior, room_text(categories, room, self.source, step.phrases))

    def relevance(self, step: Step, categories: list[str]) -> RelevanceAnswer:
        target = step.target
        scores = {c: round(self.source.relevance(c, target), 3) for c in categories}
        threshold = step.preset.planner.relevance_threshold
        return RelevanceAnswer(scores, relevance_text(scores, target, threshold, step.phrases))

    def plausible(self, step: Step, room: str) -> PlausibleAnswer:
        p = round(self.source.target_in_room(step.target, room), 3)
        yes = p >= step.preset.planner.plausible_threshold
        return PlausibleAnswer(yes, p, plausible_text(yes, room, step.target, p, step.phrases))


class ModelKnowledge:
    """P2, P3 and L1 by the model, parsed back: a room name, per-object scores, yes / no."""

    def __init__(self, context: BuildContext) -> None:
        context.load_model()

    def room(self, step: Step, categories: list[str]) -> RoomAnswer:
        text = step.ask("P2")
        return RoomAnswer(free_text.parse_room(text), {}, text)

    def relevance(self, step: Step, categories: list[str]) -> RelevanceAnswer:
        text = step.ask("P3")
        return RelevanceAnswer(free_text.parse_relevance(text, categories), text)

    def plausible(self, step: Step, room: str) -> PlausibleAnswer:
        text = step.ask("L1")
        return PlausibleAnswer(free_text.parse_yes_no(text), 0.0, text)


def prior_source(preset: Preset, cache_dir: Path | None = None) -> KnowledgeSource:
    """The generator's own prior: the upper bound on general knowledge."""
    return PriorKnowledge(preset.knowledge)


def cooccurrence_source(preset: Preset, cache_dir: Path | None = None) -> KnowledgeSource:
    """Counted from the preset's training scenes."""
    return CooccurrenceKnowledge.from_preset(preset, config=preset.knowledge)


def embedding_source(preset: Preset, cache_dir: Path | None = None) -> KnowledgeSource:
    """all-MiniLM-L6-v2's similarities; tables cached in cache_dir/embedding.json if given."""
    if cache_dir is None:
        return EmbeddingKnowledge(config=preset.knowledge)
    return EmbeddingKnowledge.cached(Path(cache_dir) / "embedding.json", preset.knowledge)


# ---- L2 -----------------------------------------------------------------------------------------
class PlannerSuggestion:
    """L2 by the rule-based planner (clcot_kit.hcot.planner), which sometimes hallucinates."""

    def __init__(self, context: BuildContext) -> None:
        self.config = context.preset.planner

    def suggest(self, step: Step, ahead: float) -> SuggestionAnswer:
        notes = step.notes
        s = suggest(notes.detections, step.target, notes.relevance, bool(notes.plausible), ahead,
                    self.config, step.rng)  # fmt: skip
        text = pr.render_suggestion(pr.load_suggestions()[s.kind], step.target, s.obj, s.side)
        # closed loop: the suggestion is parsed from what was written, as a model's would be
        return SuggestionAnswer(pr.parse_suggestion(text), s.hallucinated, text)


class ModelPlanning:
    """L2 by the model; its suggestion is parsed from the text."""

    def __init__(self, context: BuildContext) -> None:
        context.load_model()

    def suggest(self, step: Step, ahead: float) -> SuggestionAnswer:
        text = step.ask("L2")
        return SuggestionAnswer(as_episode_suggestion(pr.parse_suggestion(text), step.target),
                                False, text)  # fmt: skip


def as_episode_suggestion(parsed: dict | None, target: str) -> dict | None:
    """A model saying "approach the sofa" while looking for a bed means an object, not the
    target: the suggestion becomes approach_object."""
    if parsed and parsed["kind"] == "approach_target" and parsed["target"] != target:
        return {**parsed, "kind": "approach_object", "obj": parsed["target"], "target": target}
    return parsed
