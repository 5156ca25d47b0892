"""Reading a model's free-text answers back into what the rounds need: objects with side and
distance (P1), relevance scores (P3), rooms and categories (P2, L1), yes / no (L1).

The kit's own answers are written from `data/prompts/phrases.toml` and parse back exactly; a real
(or a tiny random) model's answers are free text, so these parsers look for the phrases first and
fall back to the category and room names they mention.
"""

from __future__ import annotations

import re

from clcot_kit.core import layout
from clcot_kit.hcot.prompts import (
    SIDES,
    canonical_name,
    load_phrases,
    name_pattern,
    phrase_pattern,
    side_words,
)


def parse_objects(text: str) -> list[tuple[str, str, float]]:
    """(category, side, distance) of each P1 object phrase in `text`; a category named outside
    the phrase gets side "center" and distance inf (free text that names but does not place)."""
    lowered = text.lower()
    pattern = phrase_pattern(load_phrases()[("objects", "object")])
    placed = [(m.start(), m.groupdict()) for m in pattern.finditer(lowered)]
    found = []
    for _, g in placed:
        side = {side_words(s): s for s in SIDES}.get(g.get("side") or "", "center")
        distance = float(g["distance"]) if g.get("distance") else float("inf")
        found.append((canonical_name(g["category"]), side, distance))
    named = {c for c, _, _ in found}
    found += [(c, "center", float("inf")) for c in parse_categories(lowered) if c not in named]
    return found


def parse_relevance(text: str, categories) -> dict[str, float]:
    """Category -> relevance read from a P3 answer: the score written beside it if any, else 0 when
    its clause says "unlikely"/"not", else 1; categories not mentioned get 0."""
    out = {c: 0.0 for c in categories}
    for clause in re.split(r";|\n|\.(?=\s|$)", text.lower()):  # a decimal point is no full stop
        for c in parse_categories(clause):
            if c not in out:
                continue
            number = re.search(r"(\d+(?:\.\d+)?)", clause)
            if number and 0.0 <= float(number.group(1)) <= 1.0:
                out[c] = float(number.group(1))
            else:
                out[c] = 0.0 if re.search(r"\b(unlikely|not)\b", clause) else 1.0
    return out


def parse_names(text: str, names: tuple[str, ...] | list[str]) -> list[str]:
    """The names (categories or room types) mentioned in `text`, in order of first mention."""
    lowered = text.lower()
    hits = [(m.start(), n) for n in names
            for m in re.finditer(rf"\b{name_pattern(n)}\b", lowered)]  # fmt: skip
    seen: list[str] = []
    for _, name in sorted(hits):
        if name not in seen:
            seen.append(name)
    return seen


def parse_categories(text: str) -> list[str]:
    return parse_names(text, tuple(layout.CATEGORIES))


def parse_room(text: str) -> str | None:
    rooms = parse_names(text, tuple(layout.ROOM_TYPES))
    return rooms[0] if rooms else None


def parse_yes_no(text: str) -> bool | None:
    """True for an answer starting with yes, False for no (else the first yes/no word), or None."""
    words = re.findall(r"\b(yes|no)\b", text.lower())
    return None if not words else words[0] == "yes"
