"""Who answers each round of the hidden H-CoT pass: one registry per kind of round.

| kind | rounds | config fields | protocol | registry |
| --- | --- | --- | --- | --- |
| perception | P1 | `annotate.p1` | `PerceptionAnswerer` | `PERCEPTION` |
| knowledge | P2, P3, L1 | `annotate.p2`, `.p3`, `.l1` | `KnowledgeAnswerer` | `KNOWLEDGE` |
| planning | L2 | `annotate.l2` | `PlanningAnswerer` | `PLANNING` |

`PERCEPTION.names()` (and so on) lists what is registered; the built-ins are in
clcot_kit.hcot.builtin_answerers.

Adding an answerer is one class and one registration. A knowledge source answers with numbers
(clcot_kit.hcot.knowledge.KnowledgeSource) and the kit writes the sentences:

    @register_knowledge("kitchen_only")
    class KitchenOnly:
        name = "kitchen_only"
        def __init__(self, preset, cache_dir=None): ...
        def room_given_objects(self, categories): ...
        def target_in_room(self, target, room_type): ...
        def relevance(self, obj, target): ...

after which `annotate.p2 = "kitchen_only"` works, and `datasets.build_knowledge` builds it. A
perception or planning answerer is a class built from a `BuildContext` (`cls(context)`),
registered with `register_perception` / `register_planning`; what it is given and returns is in
clcot_kit.hcot.answer_context (re-exported here). The registries are the only lists of names: the
annotate stage checks its config against them (`check_answerers`) before it starts.

The built-in answerers (clcot_kit.hcot.builtin_answerers) are registered at the end of this
module; the `transformers` ones load the model, and torch with it, only when a round uses them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from clcot_kit.core.config import AnnotateConfig, Preset
from clcot_kit.hcot import builtin_answerers as builtin
from clcot_kit.hcot.answer_context import (  # noqa: F401  (re-exported: one place to import from)
    FALLBACK_ROOM,
    FALLBACKS,
    PARSED_BOX,
    BuildContext,
    Dialogue,
    KnowledgeAnswerer,
    ObjectsAnswer,
    PerceptionAnswerer,
    PlanningAnswerer,
    PlausibleAnswer,
    RelevanceAnswer,
    RoomAnswer,
    Step,
    StepNotes,
    SuggestionAnswer,
    parsed_detection,
)
from clcot_kit.hcot.knowledge import KnowledgeSource

# ---- the registries ----------------------------------------------------------------------------
Factory = Callable[[BuildContext], Any]
SourceBuilder = Callable[[Preset, Path | None], KnowledgeSource]


class Registry:
    """Answerer name -> factory (BuildContext -> answerer), for the config fields of one kind."""

    def __init__(self, kind: str, fields: tuple[str, ...]) -> None:
        self.kind, self.fields = kind, fields
        self._factories: dict[str, Factory] = {}
        self._owners: dict[str, str] = {}

    def add(self, name: str, factory: Factory, owner: object | None = None) -> None:
        """Register `name`. Registering it again from the same class or function (a re-run
        notebook cell) replaces it; from another is an error, so a built-in is never shadowed."""
        self.check_name(name)
        who = owner or factory
        owner_name = f"{getattr(who, '__module__', '')}.{getattr(who, '__qualname__', repr(who))}"
        if name in self._owners and self._owners[name] != owner_name:
            raise ValueError(
                f"{self.kind} answerer {name!r} is already registered (by {self._owners[name]})"
            )
        self._factories[name], self._owners[name] = factory, owner_name

    def check_name(self, name: object) -> None:
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"{self.kind} answerer name {name!r} must be an identifier")

    def remove(self, name: str) -> None:
        self._factories.pop(name, None)
        self._owners.pop(name, None)

    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self._factories))

    def check(self, field_name: str, value: object) -> None:
        if value not in self._factories:
            raise ValueError(
                f"annotate.{field_name} = {value!r} is not allowed "
                f"(one of {', '.join(self.names())})"
            )

    def build(self, name: str, context: BuildContext) -> Any:
        return self._factories[name](context)


PERCEPTION = Registry("perception", ("p1",))
KNOWLEDGE = Registry("knowledge", ("p2", "p3", "l1"))
PLANNING = Registry("planning", ("l2",))
REGISTRIES = (PERCEPTION, KNOWLEDGE, PLANNING)
ROUND_FIELDS = {"P1": "p1", "P2": "p2", "P3": "p3", "L1": "l1", "L2": "l2"}
"""Hidden round -> the AnnotateConfig field naming its answerer."""
_REGISTRY_OF = {f: r for r in REGISTRIES for f in r.fields}
_SOURCES: dict[str, SourceBuilder] = {}


def register_perception(name: str) -> Callable:
    """Class decorator: `cls(context)` builds a PerceptionAnswerer named `name` (annotate.p1)."""
    return _class_decorator(PERCEPTION, name)


def register_planning(name: str) -> Callable:
    """Class decorator: `cls(context)` builds a PlanningAnswerer named `name` (annotate.l2)."""
    return _class_decorator(PLANNING, name)


def register_knowledge_rounds(name: str) -> Callable:
    """Class decorator: `cls(context)` builds a KnowledgeAnswerer that writes its own sentences
    (as the `transformers` one does). For a knowledge source use `register_knowledge`."""
    return _class_decorator(KNOWLEDGE, name)


def _class_decorator(registry: Registry, name: str) -> Callable:
    registry.check_name(name)  # a bad name fails where it is written

    def decorator(cls):
        registry.add(name, cls)
        return cls

    return decorator


def register_knowledge(name: str) -> Callable:
    """Decorator of a knowledge source builder `(preset, cache_dir) -> KnowledgeSource` (a class
    whose __init__ takes them is one): the source `name` answers P2, P3 and L1 with the kit's
    sentences, and `make_knowledge(name, ...)` builds it."""

    KNOWLEDGE.check_name(name)

    def decorator(builder: SourceBuilder) -> SourceBuilder:
        KNOWLEDGE.add(name, lambda c: builtin.SourceRounds(c.source(name)), owner=builder)
        _SOURCES[name] = builder
        return builder

    return decorator


def unregister_knowledge(name: str) -> None:
    """Forget a registered knowledge source or knowledge answerer (a test's, a notebook's)."""
    KNOWLEDGE.remove(name)
    _SOURCES.pop(name, None)


def knowledge_source_names() -> tuple[str, ...]:
    """The registered knowledge sources (every knowledge answerer that is not free text)."""
    return tuple(sorted(_SOURCES))


def make_knowledge(
    name: str, preset: Preset, cache_dir: str | Path | None = None
) -> KnowledgeSource:
    """The knowledge source `name` for a preset (the embedding source caches its tables in
    `cache_dir/embedding.json` when a folder is given)."""
    if name not in _SOURCES:
        raise ValueError(
            f"unknown knowledge source {name!r}; allowed values: "
            f"{', '.join(knowledge_source_names())}"
        )
    return _SOURCES[name](preset, None if cache_dir is None else Path(cache_dir))


def check_answerers(cfg: AnnotateConfig) -> None:
    """Raise ValueError naming the field and the registered names when a round's answerer is
    unknown (`annotate.p2 = 'x' is not allowed (one of ...)`)."""
    for field_name, registry in _REGISTRY_OF.items():
        registry.check(field_name, getattr(cfg, field_name))


def answerer_names(cfg: AnnotateConfig) -> dict[str, str]:
    """Hidden round -> the name of its answerer (what summary.json records)."""
    return {r: getattr(cfg, f) for r, f in ROUND_FIELDS.items()}


def build_answerers(cfg: AnnotateConfig, context: BuildContext) -> dict[str, Any]:
    """Hidden round -> its answerer, built once per (kind, name): P2, P3 and L1 share one."""
    check_answerers(cfg)
    built: dict[tuple[str, str], Any] = {}
    rounds = {}
    for round_id, field_name in ROUND_FIELDS.items():
        registry, name = _REGISTRY_OF[field_name], getattr(cfg, field_name)
        key = (registry.kind, name)
        if key not in built:
            built[key] = registry.build(name, context)
        rounds[round_id] = built[key]
    return rounds


def build_context(
    preset: Preset,
    knowledge: dict[str, KnowledgeSource] | None = None,
    cache_dir: str | Path | None = None,
    model: Any = None,
) -> BuildContext:
    """A BuildContext that builds missing knowledge sources with `make_knowledge`."""
    folder = None if cache_dir is None else Path(cache_dir)
    return BuildContext(preset, make_knowledge, dict(knowledge or {}), folder, model)


# ---- the built-in answerers ----------------------------------------------------------------------
register_perception("detector")(builtin.DetectorPerception)
register_perception("truth")(builtin.TruthPerception)
register_perception("transformers")(builtin.ModelPerception)
register_knowledge("cooccurrence")(builtin.cooccurrence_source)
register_knowledge("embedding")(builtin.embedding_source)
register_knowledge("prior")(builtin.prior_source)
register_knowledge_rounds("transformers")(builtin.ModelKnowledge)
register_planning("planner")(builtin.PlannerSuggestion)
register_planning("transformers")(builtin.ModelPlanning)
