"""The object categories of `data/categories.csv`: their record, table and parser.

`clcot_kit.core.layout` reads the file with its checked CSV rows and hands them here; this module
knows the columns. A category's look is its colours, its surface pattern, how much its instances
vary, its height profile and its footprint (data/README.md documents every column). Categories of
one `look` share their colours on purpose: they are the look-alikes a detector must tell apart
by shape, size, pattern and room, as a detector must in photo-realistic frames.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass

RGB = tuple[int, int, int]
PLACEMENTS = ("wall", "center", "corner")
SPLITS = ("seen", "unseen")
PATTERNS = (
    "plain",
    "panels",
    "seams",
    "slats",
    "stripes",
    "weave",
    "tiles",
    "blotches",
    "frame",
    "plinth",
)
"""Surface patterns of object sides; the camera kernels use the index as the pattern's code
(clcot_kit.sim.camera_shading). `pattern_size` is the period in metres (the border width for
`frame`; the seam spacing for `plinth`)."""
PATTERNS_WITHOUT_SIZE = ("plain",)

CATEGORY_COLUMNS = tuple(
    (
        "id,name,split,look,side_r,side_g,side_b,top_r,top_g,top_b,vary,pattern,pattern_size,"
        "z0,z1,width_min,width_max,depth_min,depth_max,placements"
    ).split(",")
)
MAX_VARY = 0.5
"""Largest allowed `vary`: a spread of half the colour would make categories unrecognisable."""
MIN_PATTERN_SIZE = 0.02
"""Smallest pattern period, metres: finer than a pixel at 1 m it would only alias."""


@dataclass(frozen=True)
class Category:
    id: int
    """Habitat's ObjectNav category id (0-20)."""
    name: str
    split: str
    """`seen` (training targets) or `unseen` (the object-generalisation test targets)."""
    look: str
    """Look-alike group: categories with the same look share their colours (data/README.md)."""
    color: RGB
    """Side colour (the centre of its instances' colours)."""
    top_color: RGB
    """Colour of the top and bottom faces."""
    vary: float
    """Relative spread of an instance's colours around the category's (clcot_kit.sim.appearance)."""
    pattern: str
    """Surface pattern of the sides, one of PATTERNS."""
    pattern_size: float
    """Period of the pattern in metres (0 for `plain`)."""
    z0: float
    z1: float
    """Height profile in metres: the box spans z0..z1 above the floor."""
    width: tuple[float, float]
    """Range of the footprint side along the wall the object stands against, metres."""
    depth: tuple[float, float]
    """Range of the footprint side away from that wall, metres."""
    placements: tuple[str, ...]
    """Where it may stand: a subset of `wall`, `center`, `corner`."""


class CategoryTable(Mapping):
    """The categories by name (a Mapping: iteration yields names in id order, `in` tests names)
    and by id: `table[5]`."""

    def __init__(self, categories: tuple[Category, ...]):
        self._by_id = categories
        self._by_name = {c.name: c for c in categories}

    def __getitem__(self, key: str | int) -> Category:
        if isinstance(key, str):
            return self._by_name[key]
        return self._by_id[operator.index(key)]

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_name)

    def __len__(self) -> int:
        return len(self._by_id)

    def __contains__(self, key: object) -> bool:
        return key in self._by_name if isinstance(key, str) else False

    def looks(self) -> dict[str, tuple[str, ...]]:
        """Look-alike groups: look -> category names, in id order."""
        groups: dict[str, list[str]] = {}
        for c in self._by_id:
            groups.setdefault(c.look, []).append(c.name)
        return {look: tuple(names) for look, names in groups.items()}


def parse_categories(rows: Iterable) -> CategoryTable:
    """Categories from checked CSV rows (`clcot_kit.core.layout._Row`); ids must run 0, 1, ...

    Every bad value raises the row's ValueError naming file, line and field.
    """
    categories: list[Category] = []
    names: dict[str, int] = {}
    for row in rows:
        cid, name = row.integer("id"), row.text("name")
        if name in names:
            raise row.error("name", f"duplicate {name!r} (first on line {names[name]})")
        names[name] = row.lineno
        if cid != len(categories):
            raise row.error("id", f"ids must run 0, 1, 2, ... in order; expected {len(categories)}")
        categories.append(_category(row, cid, name))
    return CategoryTable(tuple(categories))


def _category(row, cid: int, name: str) -> Category:
    z0, z1 = row.span("z0", "z1", positive=False, strict=True)
    vary = row.number("vary", 0.0)
    if vary > MAX_VARY:
        raise row.error("vary", f"{vary} must be <= {MAX_VARY}")
    pattern = row.choice("pattern", PATTERNS)
    size = row.number("pattern_size", 0.0)
    if pattern not in PATTERNS_WITHOUT_SIZE and size < MIN_PATTERN_SIZE:
        raise row.error("pattern_size", f"{size} must be >= {MIN_PATTERN_SIZE} for {pattern!r}")
    return Category(
        id=cid,
        name=name,
        split=row.choice("split", SPLITS),
        look=row.text("look"),
        color=row.color("side"),
        top_color=row.color("top"),
        vary=vary,
        pattern=pattern,
        pattern_size=size if pattern not in PATTERNS_WITHOUT_SIZE else 0.0,
        z0=z0,
        z1=z1,
        width=row.span("width_min", "width_max", positive=True, strict=False),
        depth=row.span("depth_min", "depth_max", positive=True, strict=False),
        placements=row.choices("placements", PLACEMENTS),
    )
