"""Knowledge sources: the "semantic guesswork" rounds of an H-CoT conversation, answered offline.

CL-CoTNav asks language models three kinds of common-sense question while it annotates a
trajectory (§III-C; §IV-B gives P2 and P3 to Qwen-7B, L1's scene-level reasoning to GPT-3.5-turbo):

- **room-level inference** (P2): "I see a TV and a sofa; which room am I in?"
  -> `room_given_objects(categories)`, a posterior over every room type;
- **object-level association** (P3): "a cushion is likely near a couch, not near a stove"
  -> `relevance(obj, target)`, how strongly seeing `obj` suggests the target is in the same room;
- **room plausibility** (L1): "could a toilet be in this bedroom?" -> `target_in_room(t, room)`.

Three interchangeable sources answer them, from most to least informed:

| source | knows | how |
| --- | --- | --- |
| `PriorKnowledge` | the generator's own table (`data/room_object_prior.csv`) | naive Bayes, exact |
| `CooccurrenceKnowledge` | what the *training* houses contain | counts + Laplace smoothing |
| `EmbeddingKnowledge` | English (all-MiniLM-L6-v2, a real pretrained model) | cosine similarity |

The prior is the upper bound on *general* knowledge (it is the table houses are drawn from); but
graded against particular houses, counts from those very houses can beat it (the generator's
other rules, room sizes and fill, shape what a house really holds), which notebook 03 shows for
P2 on the training houses. Co-occurrence is what a careful student would learn from the training
scenes; the embedding model is the honest stand-in for an LLM: it has never seen these houses, only
text. Every source reduces to the same four tables,
computed once, so a query is a lookup (microseconds):

    log_room_prior   (R,)    log P(room)
    log_evidence     (C, R)  log of how strongly seeing category c speaks for room r
    presence         (R, C)  target_in_room: P(c present | room r), in [0, 1]
    relevance        (C, C)  P(target in the same room | obj seen), diagonal 1

and the room posterior is `softmax(log_room_prior + sum of log_evidence rows of what was seen)`.
Each category counts once however often it was seen: the model is of *presence*, and a detector
that reports the same chair in three frames has not found three pieces of evidence. Categories
not seen are not evidence of absence (the camera sees a part of the room).

The embedding source lives in clcot_kit.hcot.knowledge_embedding (it loads torch when it embeds).
Sources are chosen by name through the registry of clcot_kit.hcot.answerers (`make_knowledge`,
`register_knowledge`): this module knows none of the names.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.stats import spearmanr

from clcot_kit.core import layout
from clcot_kit.core.config import KnowledgeConfig, Preset
from clcot_kit.sim.house import load_scene, scene_ids
from clcot_kit.sim.scene import Scene


class KnowledgeSource(Protocol):
    """What the annotation pipeline asks a knowledge source (module docstring)."""

    name: str

    def room_given_objects(self, categories: Sequence[str]) -> dict[str, float]:
        """Posterior over every room type (layout.ROOM_TYPES order, sums to 1) given the
        categories seen (possibly repeated, possibly empty -> the source's room prior)."""
        ...

    def target_in_room(self, target: str, room_type: str) -> float:
        """Plausibility in [0, 1] that the target is found in a room of this type."""
        ...

    def relevance(self, obj: str, target: str) -> float:
        """[0, 1]: how strongly seeing `obj` suggests the target is near (same room); 1 for
        obj == target."""
        ...


# ---- the shared table machinery -----------------------------------------------------------------
def _category_index(name: str) -> int:
    if not isinstance(name, str) or name not in layout.CATEGORIES:
        raise ValueError(
            f"unknown category {name!r}; allowed values: {', '.join(layout.CATEGORIES)}"
        )
    return layout.CATEGORIES[name].id


def _room_index(name: str) -> int:
    rooms = tuple(layout.ROOM_TYPES)
    if name not in rooms:
        raise ValueError(f"unknown room type {name!r}; allowed values: {', '.join(rooms)}")
    return rooms.index(name)


def _log_normalise(weights: np.ndarray) -> np.ndarray:
    return np.log(weights) - math.log(float(weights.sum()))


class TableKnowledge:
    """A knowledge source held as four tables (module docstring); subclasses fill them."""

    def __init__(
        self,
        name: str,
        log_room_prior: np.ndarray,
        log_evidence: np.ndarray,
        presence: np.ndarray,
        relevance: np.ndarray,
    ):
        self.name = name
        self.rooms: tuple[str, ...] = tuple(layout.ROOM_TYPES)
        self.categories: tuple[str, ...] = tuple(layout.CATEGORIES)
        n_rooms, n_categories = len(self.rooms), len(self.categories)
        shapes = {
            "log_room_prior": (log_room_prior, (n_rooms,)),
            "log_evidence": (log_evidence, (n_categories, n_rooms)),
            "presence": (presence, (n_rooms, n_categories)),
            "relevance": (relevance, (n_categories, n_categories)),
        }
        for field, (table, shape) in shapes.items():
            if np.shape(table) != shape:
                raise ValueError(f"{name}: {field} has shape {np.shape(table)}, expected {shape}")
        self._log_room_prior = np.asarray(log_room_prior, float)
        self._log_evidence = np.asarray(log_evidence, float)
        # Plain nested lists: a scalar lookup in a list is ~10x faster than numpy indexing.
        self._presence = np.clip(presence, 0.0, 1.0).tolist()
        relevance = np.clip(relevance, 0.0, 1.0)
        np.fill_diagonal(relevance, 1.0)  # seeing the target is the strongest sign of the target
        self._relevance = relevance.tolist()

    def room_given_objects(self, categories: Sequence[str]) -> dict[str, float]:
        if isinstance(categories, str):
            raise ValueError(
                f"categories must be a sequence of names, got the string {categories!r}"
            )
        seen = sorted({_category_index(c) for c in categories})  # sorted: a fixed summation order
        scores = self._log_room_prior + self._log_evidence[seen].sum(axis=0)  # (R,)
        weights = np.exp(scores - scores.max())
        return dict(zip(self.rooms, (weights / weights.sum()).tolist(), strict=True))

    def target_in_room(self, target: str, room_type: str) -> float:
        return self._presence[_room_index(room_type)][_category_index(target)]

    def relevance(self, obj: str, target: str) -> float:
        return self._relevance[_category_index(obj)][_category_index(target)]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


def _same_room_relevance(room_prior: np.ndarray, presence: np.ndarray) -> np.ndarray:
    """(C, C) P(t in the room | o in the room) = sum_r P(r | o) P(t | r), taking presences in a
    room as independent. P(r | o) is proportional to P(r) P(o | r)."""
    room_given_object = presence.T * room_prior  # (C, R)
    room_given_object /= room_given_object.sum(axis=1, keepdims=True)
    return room_given_object @ presence


# ---- 1. the generator's prior -------------------------------------------------------------------
class PriorKnowledge(TableKnowledge):
    """The upper bound: answers from the table the houses are generated from.

    Room frequencies are `p_in_house` of data/rooms.csv, normalised (a house has a bedroom more
    often than a gym); P(category | room) is `room_object_prior.csv`, floored for unlisted pairs
    in the posterior only (`target_in_room` stays 0 for pairs that never occur)."""

    def __init__(self, config: KnowledgeConfig | None = None):
        config = config or KnowledgeConfig()
        if not 0.0 < config.prior_floor < 1.0:
            raise ValueError(f"prior_floor must be in (0, 1), got {config.prior_floor}")
        _, _, presence = layout.prior_matrix()  # (R, C)
        room_prior = np.array([t.p_in_house for t in layout.ROOM_TYPES.values()], float)
        super().__init__(
            "prior",
            log_room_prior=_log_normalise(room_prior),
            log_evidence=np.log(np.maximum(presence, config.prior_floor)).T,
            presence=presence,
            relevance=_same_room_relevance(room_prior, presence),
        )


# ---- 2. counted from the training houses --------------------------------------------------------
@dataclass(frozen=True)
class RoomCounts:
    """What `CooccurrenceKnowledge` counted, kept so a notebook (or a test) can show the sums."""

    rooms_of_type: np.ndarray
    """(R,) number of rooms of each type."""
    rooms_with: np.ndarray
    """(R, C) rooms of type r holding at least one c."""
    rooms_holding: np.ndarray
    """(C,) rooms of any type holding at least one c."""
    rooms_holding_both: np.ndarray
    """(C, C) rooms holding at least one of each of the two categories."""


def count_rooms(scenes: Iterable[Scene]) -> RoomCounts:
    """Count room types and the categories present in each room (Box.room_id -> room type)."""
    rooms, categories = tuple(layout.ROOM_TYPES), tuple(layout.CATEGORIES)
    rooms_of_type = np.zeros(len(rooms), int)
    presence_rows: list[tuple[int, np.ndarray]] = []  # (room type index, (C,) 0/1 present)
    for scene in scenes:
        present = np.zeros((len(scene.rooms), len(categories)), int)
        for box in scene.objects:
            if not 0 <= box.room_id < len(scene.rooms):
                raise ValueError(
                    f"{scene.scene_id}: box {box.box_id} has room_id {box.room_id}; "
                    f"allowed: 0-{len(scene.rooms) - 1}"
                )
            present[box.room_id, _category_index(box.category)] = 1
        for room in scene.rooms:
            rooms_of_type[_room_index(room.room_type)] += 1
            presence_rows.append((_room_index(room.room_type), present[room.room_id]))
    types = np.array([t for t, _ in presence_rows], int)
    present = np.array([p for _, p in presence_rows], int).reshape(len(types), len(categories))
    rooms_with = np.zeros((len(rooms), len(categories)), int)
    np.add.at(rooms_with, types, present)
    return RoomCounts(rooms_of_type, rooms_with, present.sum(axis=0), present.T @ present)


class CooccurrenceKnowledge(TableKnowledge):
    """Answers counted from scenes: what a student learns from the training houses.

    With a = `laplace_alpha` (why smoothing: KnowledgeConfig.laplace_alpha):
    P(r) = (rooms of type r + a) / (rooms + R a); P(c | r) = (rooms of r with c + a) /
    (rooms of r + 2a); relevance(o, t) = (rooms with o and t + a) / (rooms with o + 2a), counted
    directly, so it keeps correlations a per-room-type model would lose."""

    def __init__(self, counts: RoomCounts, config: KnowledgeConfig | None = None):
        alpha = (config or KnowledgeConfig()).laplace_alpha
        if not alpha > 0:
            raise ValueError(
                f"laplace_alpha must be > 0 (a zero count would veto a room), got {alpha}"
            )
        self.counts = counts
        self.scene_ids: tuple[str, ...] = ()
        n = counts.rooms_of_type.astype(float)
        presence = (counts.rooms_with + alpha) / (n[:, None] + 2 * alpha)  # (R, C)
        relevance = (counts.rooms_holding_both + alpha) / (
            counts.rooms_holding[:, None] + 2 * alpha
        )
        super().__init__(
            "cooccurrence",
            log_room_prior=_log_normalise(n + alpha),
            log_evidence=np.log(presence).T,
            presence=presence,
            relevance=relevance,
        )

    @classmethod
    def from_scenes(
        cls, scenes: Sequence[Scene], config: KnowledgeConfig | None = None
    ) -> CooccurrenceKnowledge:
        source = cls(count_rooms(scenes), config)
        source.scene_ids = tuple(s.scene_id for s in scenes)
        return source

    @classmethod
    def from_preset(
        cls, preset: Preset, split: str = "train", config: KnowledgeConfig | None = None
    ) -> CooccurrenceKnowledge:
        """Counted from the preset's training scenes (`train` or a nested `train_<k>` subset);
        validation scenes are refused, since the pipeline measures against them."""
        ids = scene_ids(preset.splits)
        allowed = [s for s in ids if s.startswith("train")]
        if split not in allowed:
            raise ValueError(f"split {split!r} cannot be counted; allowed: {', '.join(allowed)}")
        leaked = sorted(set(ids[split]) & set(ids["val"]))
        if leaked:
            raise ValueError(f"training split {split!r} contains validation scenes {leaked}")
        return cls.from_scenes([load_scene(s, preset) for s in ids[split]], config)


# ---- tables for plots, agreement ----------------------------------------------------------------
def room_object_table(
    source: KnowledgeSource,
) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray]:
    """(room types, categories, (R, C) target_in_room), for a heat map."""
    rooms, categories = tuple(layout.ROOM_TYPES), tuple(layout.CATEGORIES)
    table = np.array([[source.target_in_room(c, r) for c in categories] for r in rooms])
    return rooms, categories, table


def relevance_table(source: KnowledgeSource) -> tuple[tuple[str, ...], np.ndarray]:
    """(categories, (C, C) relevance[obj, target]), for a heat map."""
    categories = tuple(layout.CATEGORIES)
    return categories, np.array([[source.relevance(o, t) for t in categories] for o in categories])


def _signature(rooms: tuple[str, ...], table: np.ndarray, size: int = 3) -> dict[str, list[str]]:
    """Each room type's `size` most likely categories: what 'you see a typical r' looks like."""
    categories = tuple(layout.CATEGORIES)
    return {
        r: [categories[i] for i in np.argsort(-table[k], kind="stable")[:size]]
        for k, r in enumerate(rooms)
    }


def agreement_with_prior(
    source: KnowledgeSource, prior: KnowledgeSource | None = None
) -> dict[str, float]:
    """How close a source is to the prior, in [0, 1] (rho in [-1, 1]):

    - `room_top1`: share of categories whose most plausible room (target_in_room) is the prior's;
    - `room_rho`: Spearman correlation of the (R, C) target_in_room tables;
    - `relevance_rho`: Spearman correlation of the off-diagonal relevance tables;
    - `single_object_top1`: share of categories c for which room_given_objects([c]) ranks the
      prior's most likely room first;
    - `room_recognition`: share of room types recognised (ranked first) from their three most
      likely categories under the prior."""
    prior = prior or PriorKnowledge()
    rooms, _, table = room_object_table(source)
    _, categories, truth = room_object_table(prior)
    _, relevance = relevance_table(source)
    _, true_relevance = relevance_table(prior)
    off = ~np.eye(len(categories), dtype=bool)

    def best_room(posterior: dict[str, float]) -> str:
        return max(posterior, key=posterior.__getitem__)

    singles = [
        best_room(source.room_given_objects([c])) == best_room(prior.room_given_objects([c]))
        for c in categories
    ]
    signature = _signature(rooms, truth)
    recognised = [best_room(source.room_given_objects(signature[r])) == r for r in rooms]
    numbers = {
        "room_top1": float(np.mean(table.argmax(0) == truth.argmax(0))),
        "room_rho": float(spearmanr(table.ravel(), truth.ravel()).statistic),
        "relevance_rho": float(spearmanr(relevance[off], true_relevance[off]).statistic),
        "single_object_top1": float(np.mean(singles)),
        "room_recognition": float(np.mean(recognised)),
    }
    return {k: round(v, 4) for k, v in numbers.items()}
