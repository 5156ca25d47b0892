"""Prompt templates as data (data/prompts/*.toml): load, check, render a conversation, parse back.

A *variant* is any file of the prompts folder with `[[turns]]` tables (today pure_text.toml,
standard_cot.toml, hcot.toml): adding a variant is adding a file. It lists the turns of one
sample's conversation: per turn the answering `round`, a `question` and an `answer`, each a Python
format string over a fixed set of fields ({target}, {objects}, ...), and a `row`, its place in
Table V (1 pure text, 2 standard CoT, 3 H-CoT; `variant_names()` lists the variants in that order).
phrases.toml holds the sentence pieces the answers are made of, suggestions.toml the L2
suggestions. Instructors edit these files; the loader checks them and names the file, the turn and
the field of any mistake.

Rendering fills the fields from one step's annotation; parsing goes the other way, reading the
action, the suggestion, room names, categories and yes/no back out of any answer text (ours, or a
real model's, which is how a transformers backend's answers feed the next round).
"""

from __future__ import annotations

import re
import string
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from clcot_kit.core import layout
from clcot_kit.core.actions import ACTION_NAMES
from clcot_kit.core.io import read_text

PROMPTS_DIR = layout.DATA_DIR / "prompts"
VARIANT_KEYS = frozenset(("name", "description", "row", "turns"))
ROUNDS = ("P1", "P2", "P3", "L1", "L2", "L3", "CoT")
SIDES = ("left", "center", "right")
TURN_FIELDS = frozenset(
    ("target", "objects", "room_sentence", "relevance_sentence", "plausible_sentence")
    + ("suggestion", "action", "actions")
)
PHRASE_FIELDS = {
    ("sides", "left"): set(),
    ("sides", "center"): set(),
    ("sides", "right"): set(),
    ("objects", "object"): {"category", "side", "distance"},
    ("objects", "none"): set(),
    ("objects", "pair"): {"a", "b", "relation"},
    ("objects", "group"): {"a", "b"},
    ("room", "with_evidence"): {"evidence", "room", "p"},
    ("room", "without_evidence"): {"room", "p"},
    ("relevance", "likely"): {"obj", "target", "score"},
    ("relevance", "unlikely"): {"obj", "target", "score"},
    ("relevance", "none"): {"target"},
    ("plausible", "yes"): {"room", "target", "p"},
    ("plausible", "no"): {"room", "target", "p"},
}
QUESTION_FIELDS = frozenset(("target", "actions"))
SUGGESTION_FIELDS = {"target", "obj", "side"}


@dataclass(frozen=True)
class Turn:
    round: str
    """Which answerer writes the answer: P1-P3, L1-L3, or CoT (standard CoT's rationale)."""
    question: str
    answer: str


@dataclass(frozen=True)
class Template:
    name: str
    """The variant's name: its file's stem."""
    description: str
    turns: tuple[Turn, ...]
    path: Path
    row: int = 0
    """Its row of Table V (the order of `variant_names`)."""

    @property
    def rounds(self) -> tuple[str, ...]:
        return tuple(t.round for t in self.turns)


@dataclass(frozen=True)
class SuggestionKind:
    name: str
    phrase: str
    agree: dict[str, tuple[str, ...]]
    """Side ("" when the phrase has no {side}) -> action names that carry the suggestion out."""
    compatible: dict[str, tuple[str, ...]]
    """Side -> action names a person might reasonably take instead; all others contradict."""


# ---- loading ---------------------------------------------------------------------------------
def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(read_text(path))  # read_text drops a byte-order mark
    except FileNotFoundError:
        raise ValueError(f"{path}: prompt file not found") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML: {err}") from None


def _fields(text: object, where: str) -> set[str]:
    if not isinstance(text, str) or not text:
        raise ValueError(f"{where}: must be a non-empty string, got {text!r}")
    try:
        return {name for _, name, _, _ in string.Formatter().parse(text) if name is not None}
    except ValueError as err:
        raise ValueError(f"{where}: bad format string {text!r} ({err})") from None


def _check_fields(text: object, where: str, allowed: set[str] | frozenset[str]) -> None:
    unknown = _fields(text, where) - set(allowed)
    if unknown:
        raise ValueError(
            f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(allowed) or 'none'}"
        )


def variant_names(folder: str | Path | None = None) -> tuple[str, ...]:
    """The variants of the prompts folder (default data/prompts): every TOML file with
    `[[turns]]`, ordered by its `row` (Table V's order), each row used once."""
    folder = Path(folder or PROMPTS_DIR)
    files = sorted(folder.glob("*.toml"))
    signature = tuple((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in files)
    return _variant_rows(str(folder), signature)


@lru_cache(maxsize=16)
def _variant_rows(folder: str, signature: tuple) -> tuple[str, ...]:
    # cached by the files' names, times and sizes: a file added or edited is seen at once
    rows: dict[int, Path] = {}
    for name, _, _ in signature:
        path = Path(folder) / name
        data = _read_toml(path)
        if "turns" not in data:
            continue  # phrases.toml, suggestions.toml: not conversations
        row = _variant_row(data, path)
        if row in rows:
            raise ValueError(f"{path}: row = {row} is already {rows[row].name}'s; rows are unique")
        rows[row] = path
    return tuple(rows[r].stem for r in sorted(rows))


def _variant_row(data: dict, path: Path) -> int:
    row = data.get("row")
    if type(row) is not int or row < 1:
        raise ValueError(f"{path}: row = {row!r}; expected a whole number >= 1 (its Table V row)")
    unknown = set(data) - VARIANT_KEYS
    if unknown:
        raise ValueError(
            f"{path}: unknown key(s) {sorted(unknown)}; allowed: {', '.join(sorted(VARIANT_KEYS))}"
        )
    if data.get("name", path.stem) != path.stem:
        raise ValueError(f"{path}: name = {data['name']!r}; it must be the file's stem")
    return row


def check_variant(variant: str, folder: str | Path | None = None) -> None:
    """Raise ValueError listing the variants unless `variant` is one (`variant_names`)."""
    names = variant_names(folder)
    if variant not in names:
        raise ValueError(f"unknown variant {variant!r}; allowed values: {', '.join(names)}")


def load_template(variant: str, folder: str | Path | None = None) -> Template:
    """The conversation template of a variant, checked (see the module docstring)."""
    check_variant(variant, folder)
    path = Path(folder or PROMPTS_DIR) / f"{variant}.toml"
    data = _read_toml(path)
    raw_turns = data.get("turns")
    if not isinstance(raw_turns, list) or not raw_turns:
        raise ValueError(f"{path}: needs at least one [[turns]] table")
    turns = tuple(_turn(t, f"{path}: turn {i + 1}") for i, t in enumerate(raw_turns))
    if turns[-1].round != "L3" or "action" not in _fields(turns[-1].answer, str(path)):
        raise ValueError(f"{path}: the last turn must be round 'L3' with {{action}} in its answer")
    images = sum(t.question.count("<image>") for t in turns)
    if images != 1 or "<image>" not in turns[0].question:
        raise ValueError(f"{path}: <image> must appear exactly once, in the first question")
    description = str(data.get("description", ""))
    return Template(variant, description, turns, path, _variant_row(data, path))


def _turn(raw: object, where: str) -> Turn:
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: must be a table with round, question, answer")
    unknown = set(raw) - {"round", "question", "answer"}
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {sorted(unknown)}; allowed: answer, question, round"
        )
    if raw.get("round") not in ROUNDS:
        raise ValueError(
            f"{where}: round = {raw.get('round')!r}; allowed values: {', '.join(ROUNDS)}"
        )
    # questions are asked before the answers exist, so they may name only the task's fields
    _check_fields(raw.get("question"), f"{where}: question", QUESTION_FIELDS)
    _check_fields(raw.get("answer"), f"{where}: answer", TURN_FIELDS)
    return Turn(raw["round"], raw["question"], raw["answer"])


@lru_cache(maxsize=8)
def load_phrases(folder: str | None = None) -> dict[tuple[str, str], str]:
    """(section, key) -> phrase, every phrase of PHRASE_FIELDS present with only its fields."""
    path = Path(folder or PROMPTS_DIR) / "phrases.toml"
    data = _read_toml(path)
    phrases = {}
    for (section, key), allowed in PHRASE_FIELDS.items():
        text = data.get(section, {}).get(key)
        if text is None:
            raise ValueError(f"{path}: [{section}] is missing {key!r}")
        where = f"{path}: [{section}] {key}"
        _check_fields(text, where, allowed)
        missing = allowed - _fields(text, where)
        if missing and section != "objects":  # object phrases may leave out e.g. the distance
            raise ValueError(f"{where}: must use field(s) {sorted(missing)}")
        phrases[(section, key)] = text
    return phrases


@lru_cache(maxsize=8)
def load_suggestions(folder: str | None = None) -> dict[str, SuggestionKind]:
    """The L2 suggestion kinds of suggestions.toml, with their agree/compatible action sets."""
    path = Path(folder or PROMPTS_DIR) / "suggestions.toml"
    kinds = {}
    for name, raw in _read_toml(path).items():
        where = f"{path}: [{name}]"
        if not isinstance(raw, dict) or set(raw) != {"phrase", "agree", "compatible"}:
            raise ValueError(f"{where}: needs exactly the keys phrase, agree, compatible")
        _check_fields(raw["phrase"], f"{where} phrase", SUGGESTION_FIELDS)
        sides = SIDES if "side" in _fields(raw["phrase"], where) else ("",)
        agree = _action_sets(raw["agree"], sides, f"{where} agree")
        compatible = _action_sets(raw["compatible"], sides, f"{where} compatible")
        kinds[name] = SuggestionKind(name, raw["phrase"], agree, compatible)
    if not kinds:
        raise ValueError(f"{path}: defines no suggestions")
    return kinds


def _action_sets(raw: object, sides: tuple[str, ...], where: str) -> dict[str, tuple[str, ...]]:
    if sides == ("",):
        raw = {"": raw}
    elif not isinstance(raw, dict) or set(raw) != set(SIDES):
        raise ValueError(f"{where}: the phrase has {{side}}, so give a list per side {SIDES}")
    out = {}
    for side, names in raw.items():
        if not isinstance(names, list) or any(n not in ACTION_NAMES for n in names):
            raise ValueError(
                f"{where}: {names!r} must be a list of action names ({', '.join(ACTION_NAMES)})"
            )
        out[side] = tuple(names)
    return out


# ---- rendering -------------------------------------------------------------------------------
def render_conversation(template: Template, fields: dict[str, str]) -> list[dict[str, str]]:
    """InternVL-style turns [{"from": "human"|"gpt", "value": str}, ...] with `fields` filled in."""
    missing = set().union(*(_fields(t.question + t.answer, "") for t in template.turns)) - set(
        fields
    )
    if missing:
        raise ValueError(f"{template.path}: no value for field(s) {sorted(missing)}")
    conversation = []
    for turn in template.turns:
        conversation.append({"from": "human", "value": turn.question.format_map(fields)})
        conversation.append({"from": "gpt", "value": turn.answer.format_map(fields)})
    return conversation


def side_words(side: str) -> str:
    """How a side ("left", "center", "right") is said in answers (phrases.toml [sides])."""
    if side not in SIDES:
        raise ValueError(f"side {side!r} is not one of {SIDES}")
    return load_phrases()[("sides", side)]


def render_suggestion(kind: SuggestionKind, target: str, obj: str = "", side: str = "") -> str:
    return kind.phrase.format(target=target, obj=obj, side=side_words(side) if side else "")


def allowed_actions_text() -> str:
    return ", ".join(ACTION_NAMES)


# ---- parsing ---------------------------------------------------------------------------------
_ACTION_RE = re.compile(r"\b(" + "|".join(n.replace("_", "[_ ]") for n in ACTION_NAMES) + r")\b")


def parse_action(text: str) -> int | None:
    """The action id named last in `text` ("move forward" or "move_forward"), or None."""
    found = _ACTION_RE.findall(text.lower())
    return ACTION_NAMES.index(found[-1].replace(" ", "_")) if found else None


def reload() -> None:
    """Forget the loaded phrase and suggestion files (after editing them in a running notebook;
    variant files are re-read when they change)."""
    for cached in (load_phrases, load_suggestions, phrase_pattern, _variant_rows):
        cached.cache_clear()


def name_pattern(name: str) -> str:
    # models write "living room" as often as "living_room"
    return re.escape(name).replace("_", "[_ ]")


def _names_group(group: str, names) -> str:
    longest_first = sorted(names, key=len, reverse=True)  # "chest_of_drawers" before "chest"
    return f"(?P<{group}>" + "|".join(name_pattern(n) for n in longest_first) + ")"


@lru_cache(maxsize=64)
def phrase_pattern(phrase: str) -> re.Pattern:
    """A regex that finds `phrase` (a phrases.toml entry) in an answer, its fields as groups."""
    # The phrase itself, literal parts escaped, fields as named groups: an answer parses back to
    # what it was written with, whatever words surround it. Object fields match category names
    # only, so "approach the door" is not read as a target.
    cats = tuple(layout.CATEGORIES)
    groups = {f: _names_group(f, cats) for f in ("target", "obj", "category", "a", "b")}
    groups["side"] = "(?P<side>" + "|".join(re.escape(side_words(s)) for s in SIDES) + ")"
    groups["distance"] = r"(?P<distance>\d+(?:\.\d+)?)"
    groups["score"] = r"(?P<score>\d+(?:\.\d+)?)"
    parts = []
    for literal, name, _, _ in string.Formatter().parse(phrase):
        parts.append(re.escape(literal))
        if name is not None:
            parts.append(groups.get(name, r".+?"))
    return re.compile("".join(parts))


def canonical_name(name: str | None) -> str:
    return (name or "").replace(" ", "_")


def parse_suggestion(text: str, kinds: dict[str, SuggestionKind] | None = None) -> dict | None:
    """{"kind", "obj", "side", "target"} of the first suggestion phrase found in `text`, or None."""
    kinds = kinds or load_suggestions()
    best = None
    for kind in kinds.values():
        match = phrase_pattern(kind.phrase).search(text.lower())
        # earliest mention first; at the same place the longer (more specific) phrase wins
        rank = None if match is None else (match.start(), -len(match.group(0)))
        if rank is not None and (best is None or rank < best[0]):
            found = match.groupdict()
            side = {side_words(s): s for s in SIDES}.get(found.get("side") or "", "")
            best = (rank, {"kind": kind.name, "obj": canonical_name(found.get("obj")), "side": side,
                           "target": canonical_name(found.get("target"))})  # fmt: skip
    return None if best is None else best[1]
