"""The world's vocabulary, read from the CSV files in `data/`: object categories, room types, and
which objects live in which rooms.

Everything the house generator needs to know about the world (what a sofa looks like, how big a
bathroom is, how likely a fireplace is in a living room) lives in four spreadsheet-friendly files,
so an instructor can change the world without touching code (data/README.md documents every column):

- `categories.csv`  the 21 MP3D ObjectNav goal categories with Habitat's ids, the paper's
  seen / unseen split, and each category's box: colours, height, footprint, placements;
- `rooms.csv`  room types with sizes, floor and wall colours, how often a house has one;
- `room_object_prior.csv`  room type x category: probability of occurring, mean count;
- `room_adjacency.csv`  which room types are neighbours and how often they share a door.

Files are read once (cached) into frozen dataclasses. Lines starting with `#` are comments. A bad
value raises ValueError naming the file, the line and the field, so a typo in a spreadsheet is one
message away from being fixed:

    >>> from clcot_kit import layout
    >>> layout.CATEGORIES["sofa"].id, layout.CATEGORIES[5].name
    (5, 'sofa')
    >>> layout.UNSEEN_CATEGORIES
    ('bed', 'chest_of_drawers', 'plant', 'toilet', 'counter')
"""

from __future__ import annotations

import csv
import math
import operator
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

import numpy as np

from clcot_kit.core.layout_categories import (  # noqa: F401  (re-exported: layout.Category ...)
    CATEGORY_COLUMNS,
    PATTERNS,
    PLACEMENTS,
    RGB,
    SPLITS,
    Category,
    CategoryTable,
    parse_categories,
)

DATA_DIR = Path(__file__).resolve().parents[2] / "data"


# ---- typed records ------------------------------------------------------------------------------
@dataclass(frozen=True)
class RoomType:
    name: str
    size: tuple[float, float]
    """Range of each side length, metres (before clipping to the HouseConfig limits)."""
    floor_color: RGB
    wall_color: RGB
    p_in_house: float
    """Probability that a house has at least one room of this type."""
    max_count: int
    """Most rooms of this type in one house."""


@dataclass(frozen=True)
class PriorEntry:
    probability: float
    """Probability that the category occurs in a room of the type."""
    mean_count: float
    """Mean number of instances when it occurs (>= 1)."""


NEVER = PriorEntry(0.0, 0.0)


@dataclass(frozen=True)
class ObjectPrior:
    """The room type x category table; pairs that are not listed never occur."""

    entries: Mapping[tuple[str, str], PriorEntry]
    """(room type, category) -> entry."""

    def get(self, room_type: str, category: str) -> PriorEntry:
        return self.entries.get((room_type, category), NEVER)

    def for_room(self, room_type: str) -> tuple[tuple[str, PriorEntry], ...]:
        """(category, entry) pairs of one room type, in the file's order."""
        return tuple((c, e) for (r, c), e in self.entries.items() if r == room_type)


@dataclass(frozen=True)
class Adjacency:
    """Door probability between neighbouring room types (symmetric, 0 for unlisted pairs)."""

    pairs: Mapping[frozenset[str], float]

    def door_probability(self, a: str, b: str) -> float:
        return self.pairs.get(frozenset((a, b)), 0.0)


# ---- CSV reading with named errors --------------------------------------------------------------
class _Row:
    """One data line; every accessor raises a ValueError naming file, line and field."""

    def __init__(self, path: Path, lineno: int, values: dict[str, str]):
        self.path, self.lineno, self.values = path, lineno, values

    def error(self, field: str, problem: str) -> ValueError:
        return ValueError(f"{self.path}, line {self.lineno}, field '{field}': {problem}")

    def text(self, field: str) -> str:
        value = self.values[field].strip()
        if not value:
            raise self.error(field, "is empty")
        return value

    def number(self, field: str, minimum: float = -math.inf, strict: bool = False) -> float:
        raw = self.text(field)
        try:
            value = float(raw)
        except ValueError:
            raise self.error(field, f"{raw!r} is not a number") from None
        if not math.isfinite(value):
            raise self.error(field, f"{raw!r} is not a finite number")
        if value < minimum or (strict and value == minimum):
            raise self.error(field, f"{value} must be {'>' if strict else '>='} {minimum}")
        return value

    def integer(self, field: str, minimum: float = 0) -> int:
        value = self.number(field, minimum)
        if value != int(value):
            raise self.error(field, f"{value} is not a whole number")
        return int(value)

    def probability(self, field: str) -> float:
        value = self.number(field)
        if not 0.0 <= value <= 1.0:
            raise self.error(field, f"{value} is not a probability in [0, 1]")
        return value

    def color(self, prefix: str) -> RGB:
        channels = []
        for field in (f"{prefix}_r", f"{prefix}_g", f"{prefix}_b"):
            value = self.integer(field, minimum=-math.inf)  # so -5 reads "outside 0-255"
            if not 0 <= value <= 255:
                raise self.error(field, f"colour value {value} is outside 0-255")
            channels.append(value)
        return (channels[0], channels[1], channels[2])

    def span(self, low: str, high: str, positive: bool, strict: bool) -> tuple[float, float]:
        """Two columns forming a range: low >= 0 (> 0 if `positive`), low < high if `strict`,
        else low <= high."""
        a, b = self.number(low, 0.0, strict=positive), self.number(high, 0.0, strict=positive)
        if a > b or (strict and a == b):
            raise self.error(high, f"{low} ({a}) must be {'<' if strict else '<='} {high} ({b})")
        return (a, b)

    def choice(self, field: str, allowed: tuple[str, ...] | Mapping) -> str:
        value = self.text(field)
        if value not in allowed:
            raise self.error(field, f"unknown value {value!r}; allowed: {', '.join(allowed)}")
        return value

    def choices(self, field: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
        values = tuple(v.strip() for v in self.text(field).split("|"))
        for v in values:
            if v not in allowed:
                raise self.error(field, f"unknown value {v!r}; allowed: {'|'.join(allowed)}")
        if len(set(values)) != len(values):
            raise self.error(field, f"repeats a value in {'|'.join(values)}")
        return values


def _read_rows(path: Path, columns: tuple[str, ...]) -> Iterator[_Row]:
    """Data lines of a CSV file with exactly `columns` as its header (comments skipped)."""
    if not path.is_file():
        raise ValueError(f"{path}: data file not found")
    header_seen = False
    # utf-8-sig: a byte-order mark (what spreadsheet programs write) is read as nothing
    with path.open(newline="", encoding="utf-8-sig") as f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in next(csv.reader([line]))]
            if not header_seen:
                _check_header(path, lineno, cells, columns)
                header_seen = True
                continue
            if len(cells) != len(columns):
                raise ValueError(
                    f"{path}, line {lineno}: expected {len(columns)} values "
                    f"({', '.join(columns)}), got {len(cells)}"
                )
            yield _Row(path, lineno, dict(zip(columns, cells, strict=True)))
    if not header_seen:
        raise ValueError(f"{path}: no header line; expected: {','.join(columns)}")


def _check_header(path: Path, lineno: int, cells: list[str], columns: tuple[str, ...]) -> None:
    unknown = [c for c in cells if c not in columns]
    missing = [c for c in columns if c not in cells]
    if unknown or missing or tuple(cells) != columns:
        raise ValueError(
            f"{path}, line {lineno}: header must be {','.join(columns)}"
            + (f"; unknown column(s): {', '.join(unknown)}" if unknown else "")
            + (f"; missing column(s): {', '.join(missing)}" if missing else "")
        )


def _unique(row: _Row, field: str, key: object, seen: dict) -> None:
    if key in seen:
        raise row.error(field, f"duplicate {key!r} (first on line {seen[key]})")
    seen[key] = row.lineno


# ---- loaders ------------------------------------------------------------------------------------
_ROOM_COLUMNS = (
    "name,min_size,max_size,floor_r,floor_g,floor_b,wall_r,wall_g,wall_b,p_in_house,max_count"
).split(",")


def _path(path: str | Path | None, name: str) -> Path:
    return Path(path) if path is not None else DATA_DIR / name


@lru_cache(maxsize=8)
def load_categories(path: str | Path | None = None) -> CategoryTable:
    """Read `categories.csv` (columns: `clcot_kit.core.layout_categories`); ids must run 0, 1, 2,
    ... in file order (Habitat's ids)."""
    return parse_categories(_read_rows(_path(path, "categories.csv"), CATEGORY_COLUMNS))


@lru_cache(maxsize=8)
def load_room_types(path: str | Path | None = None) -> Mapping[str, RoomType]:
    """Read `rooms.csv` into name -> RoomType, in file order."""
    rooms: dict[str, RoomType] = {}
    seen: dict = {}
    for row in _read_rows(_path(path, "rooms.csv"), tuple(_ROOM_COLUMNS)):
        name = row.text("name")
        _unique(row, "name", name, seen)
        rooms[name] = RoomType(
            name=name,
            size=row.span("min_size", "max_size", positive=True, strict=False),
            floor_color=row.color("floor"),
            wall_color=row.color("wall"),
            p_in_house=row.probability("p_in_house"),
            max_count=row.integer("max_count", minimum=1),
        )
    return MappingProxyType(rooms)


@lru_cache(maxsize=8)
def load_room_object_prior(
    path: str | Path | None = None,
    categories_path: str | Path | None = None,
    rooms_path: str | Path | None = None,
) -> ObjectPrior:
    """Read `room_object_prior.csv`, checking names against the category and room files."""
    known_categories = load_categories(categories_path)
    known_rooms = load_room_types(rooms_path)
    entries: dict[tuple[str, str], PriorEntry] = {}
    seen: dict = {}
    columns = ("room_type", "category", "probability", "mean_count")
    for row in _read_rows(_path(path, "room_object_prior.csv"), columns):
        key = (row.choice("room_type", known_rooms), row.choice("category", known_categories))
        _unique(row, "category", key, seen)
        mean_count = row.number("mean_count", minimum=1.0)
        entries[key] = PriorEntry(row.probability("probability"), mean_count)
    return ObjectPrior(MappingProxyType(entries))


@lru_cache(maxsize=8)
def load_room_adjacency(
    path: str | Path | None = None, rooms_path: str | Path | None = None
) -> Adjacency:
    """Read `room_adjacency.csv` (symmetric pairs of room types with a door probability)."""
    known_rooms = load_room_types(rooms_path)
    pairs: dict[frozenset[str], float] = {}
    seen: dict = {}
    for row in _read_rows(
        _path(path, "room_adjacency.csv"), ("room_a", "room_b", "door_probability")
    ):
        a, b = row.choice("room_a", known_rooms), row.choice("room_b", known_rooms)
        if a == b:
            raise row.error("room_b", f"a room type cannot neighbour itself ({a!r})")
        _unique(row, "room_b", frozenset((a, b)), seen)
        pairs[frozenset((a, b))] = row.probability("door_probability")
    return Adjacency(MappingProxyType(pairs))


# ---- the loaded world (read at import, so a broken data file fails loudly and early) ------------
CATEGORIES: CategoryTable = load_categories()
SEEN_CATEGORIES: tuple[str, ...] = tuple(n for n, c in CATEGORIES.items() if c.split == "seen")
UNSEEN_CATEGORIES: tuple[str, ...] = tuple(n for n, c in CATEGORIES.items() if c.split == "unseen")
ROOM_TYPES: Mapping[str, RoomType] = load_room_types()
OBJECT_PRIOR: ObjectPrior = load_room_object_prior()
ROOM_ADJACENCY: Adjacency = load_room_adjacency()


def category_id(name: str) -> int:
    """Habitat id of a category name; ValueError listing the allowed names."""
    if not isinstance(name, str) or name not in CATEGORIES:
        raise ValueError(f"unknown category {name!r}; allowed values: {', '.join(CATEGORIES)}")
    return CATEGORIES[name].id


def category_name(category_id: int) -> str:
    """Category name of a Habitat id; ValueError listing the allowed ids."""
    try:
        index = operator.index(category_id)
    except TypeError:
        index = -1
    if not 0 <= index < len(CATEGORIES):
        raise ValueError(
            f"unknown category id {category_id!r}; allowed values: 0-{len(CATEGORIES) - 1}"
        )
    return CATEGORIES[index].name


def room_type(name: str) -> RoomType:
    """A room type by name; ValueError listing the allowed names."""
    if name not in ROOM_TYPES:
        raise ValueError(f"unknown room type {name!r}; allowed values: {', '.join(ROOM_TYPES)}")
    return ROOM_TYPES[name]


def prior_matrix() -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray]:
    """The prior as (room types, categories, (R, C) probability matrix), for plots and for
    knowledge sources that want the whole table at once."""
    rooms, names = tuple(ROOM_TYPES), tuple(CATEGORIES)
    matrix = np.array([[OBJECT_PRIOR.get(r, c).probability for c in names] for r in rooms])
    return rooms, names, matrix
