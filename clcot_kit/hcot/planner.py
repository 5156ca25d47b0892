"""The L2 answerer: one step's perception -> a high-level suggestion (paper §III-C, Planning).

The paper asks GPT-3.5 "what next?" given the perception rounds; we use the rule a careful person
would follow, in this order:

1. the target is detected: `stop` if it is close (on any side: a near object's centre often falls
   in a side third of the image), else `approach_target` on its side;
2. a detected object is relevant to the target (P3 score at least `relevance_threshold`):
   `approach_object`, the most relevant one, on its side;
3. a wall or furniture blocks the way ahead (centre depth under `blocked_distance`): `turn_around`;
4. the room is a plausible place for the target (L1): `explore_room`, else `explore_another_room`.

A language model sometimes answers fluently and wrongly. With probability `hallucination_rate` the
planner replaces its suggestion with another kind drawn at random (a random side, a random object
when the kind needs one): these are the "hallucinated reasoning paths" the closed loop should catch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import PlannerConfig
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.prompts import SIDES, load_suggestions

__all__ = ["Suggestion", "suggest", "truthful_suggestion"]


@dataclass(frozen=True)
class Suggestion:
    kind: str
    """A kind of data/prompts/suggestions.toml."""
    side: str = ""
    """left, center or right for the approach kinds, else empty."""
    obj: str = ""
    """The object to approach (approach_object), else empty."""
    hallucinated: bool = False
    """True when the planner replaced its reasoned suggestion with a random one."""

    def key(self) -> tuple[str, str, str]:
        return (self.kind, self.side, self.obj)


def truthful_suggestion(
    detections: list[Detection],
    target: str,
    relevance: dict[str, float],
    plausible: bool,
    depth_ahead: float,
    cfg: PlannerConfig,
) -> Suggestion:
    """The rule of the module docstring, without hallucination."""
    targets = [d for d in detections if d.category == target]
    if targets:
        best = max(targets, key=lambda d: d.area)
        if best.distance <= cfg.stop_distance:
            return Suggestion("stop")
        return Suggestion("approach_target", side=best.side)
    relevant = [d for d in detections if relevance.get(d.category, 0.0) >= cfg.relevance_threshold]
    if relevant:
        best = max(relevant, key=lambda d: (relevance[d.category], d.area))
        return Suggestion("approach_object", side=best.side, obj=best.category)
    if depth_ahead < cfg.blocked_distance:
        return Suggestion("turn_around")
    return Suggestion("explore_room" if plausible else "explore_another_room")


def suggest(
    detections: list[Detection],
    target: str,
    relevance: dict[str, float],
    plausible: bool,
    depth_ahead: float,
    cfg: PlannerConfig,
    rng: np.random.Generator,
) -> Suggestion:
    """The reasoned suggestion, or with probability `cfg.hallucination_rate` a random other one.

    The rng is always drawn from the same number of times, so changing the rate does not reshuffle
    the rest of an annotation run."""
    reasoned = truthful_suggestion(detections, target, relevance, plausible, depth_ahead, cfg)
    roll, pick, side_pick, obj_pick = rng.random(4)
    if roll >= cfg.hallucination_rate:
        return reasoned
    kinds = [k for k in load_suggestions() if k != reasoned.kind]
    kind = kinds[int(pick * len(kinds))]
    needs_side = "{side}" in load_suggestions()[kind].phrase
    side = SIDES[int(side_pick * len(SIDES))] if needs_side else ""
    names = [c for c in layout.CATEGORIES if c != target]
    obj = names[int(obj_pick * len(names))] if kind == "approach_object" else ""
    return Suggestion(kind, side=side, obj=obj, hallucinated=True)


def depth_ahead(depth: np.ndarray) -> float:
    """Median depth (m) of the middle fifth of the image: how far the way straight ahead is free."""
    h, w = depth.shape
    return float(np.median(depth[2 * h // 5 : 3 * h // 5, 2 * w // 5 : 3 * w // 5 + 1]))
