"""The rule-based answers' sentences: detections, room, relevance and plausibility in words.

The built-in answerers (clcot_kit.hcot.builtin_answerers) say what they found with these; every
phrase comes from data/prompts/phrases.toml (`phrases`, prompts.load_phrases), so the wording is
data and the parsers of clcot_kit.hcot.prompts read it back.
"""

from __future__ import annotations

from clcot_kit.core import layout
from clcot_kit.hcot import prompts as pr
from clcot_kit.hcot.detector import Detection
from clcot_kit.hcot.knowledge import KnowledgeSource

SEATS = {"chair": "chairs", "stool": "stools", "seating": "seating"}  # seat -> its plural
SURFACES = ("table", "counter")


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
