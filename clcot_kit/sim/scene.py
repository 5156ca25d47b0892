"""The scene data model: a house as rooms, doors and axis-aligned boxes.

Everything solid in a house (wall pieces and furniture) is one `Box`: an axis-aligned footprint
`[x0, x1] x [y0, y1]` in metres with a vertical extent `[z0, z1]`. One shape for everything keeps
physics (pymunk polygons), the camera (ray-box slabs) and the occupancy grid (rasterised
footprints) consistent with each other by construction.

Coordinates: x to the east, y to the north, z up, metres; the house occupies
`[0, width] x [0, depth]`. A heading of 0 looks along +x; headings grow counter-clockwise.

A `Scene` serialises to canonical JSON (`to_json`), so "same seed gives the same house" can be
checked byte for byte. `Scene.load(path)` reads such a file back and checks every field's type, so
a hand-edited house fails with the file and the field named (`rooms[2].x1`), not a KeyError.
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from clcot_kit.core.io import read_text

SCHEMA_VERSION = 2
"""2: objects carry a surface pattern and scenes a lighting (clcot_kit.sim.appearance)."""

# Box.kind values. Walls are full-height; objects carry an ObjectNav category.
WALL = "wall"
OBJECT = "object"


@dataclass(frozen=True)
class Room:
    room_id: int
    """Index of the room in `Scene.rooms`."""
    room_type: str
    """A room type name from `data/rooms.csv` (bedroom, kitchen, ...)."""
    x0: float
    y0: float
    x1: float
    y1: float
    """Interior rectangle in metres (inside the walls)."""
    floor_color: tuple[int, int, int] = (150, 150, 150)
    """Floor colour of this room type (data/rooms.csv), RGB 0-255."""
    wall_color: tuple[int, int, int] = (200, 200, 200)
    """Colour of the wall faces seen from inside this room, RGB 0-255."""

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


@dataclass(frozen=True)
class Door:
    room_a: int
    room_b: int
    """The two rooms the door joins (room ids)."""
    x0: float
    y0: float
    x1: float
    y1: float
    """The opening as an axis-aligned segment on the shared wall (one of the extents is zero)."""


@dataclass(frozen=True)
class Box:
    box_id: int
    """Index in `Scene.boxes`. Instance ids in rendered maps are `box_id + 1` (0 = no object)."""
    kind: str
    """`wall` or `object`."""
    x0: float
    y0: float
    x1: float
    y1: float
    """Footprint in metres, x0 < x1 and y0 < y1."""
    z0: float
    z1: float
    """Vertical extent in metres, 0 <= z0 < z1."""
    color: tuple[int, int, int]
    """Side colour, RGB 0-255."""
    top_color: tuple[int, int, int]
    """Colour of the top and bottom faces (a second tone makes categories easier to tell apart)."""
    category: str = ""
    """ObjectNav category name for objects, empty for walls."""
    category_id: int = -1
    """Habitat category id for objects (data/categories.csv), -1 for walls."""
    room_id: int = -1
    """Room the object stands in, -1 for walls."""
    placement: str = ""
    """How the object was placed: `wall`, `center` or `corner` (empty for walls)."""
    pattern: str = "plain"
    """Surface pattern of the sides, a name from `clcot_kit.core.layout.PATTERNS`."""
    pattern_size: float = 0.0
    """Period of the pattern, metres (0 for `plain`)."""

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    def is_obstacle(self, agent_height: float) -> bool:
        """True if the box blocks the agent's body: walls always do, and an object does unless
        it is mounted at or above the agent's height (a picture, a towel on a hook), which the
        agent passes under. Physics, the occupancy grid and the furniture checks all use this."""
        return self.kind == WALL or self.z0 < agent_height

    def distance_to(self, x: float, y: float) -> float:
        """Euclidean distance from a point to the footprint (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return float(np.hypot(dx, dy))


@dataclass(frozen=True)
class Lighting:
    """How a house is lit; the camera multiplies every colour by it. The default is neutral
    (hand-made scenes); `clcot_kit.sim.appearance.dress` draws one per house."""

    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Colour of the light: a factor per RGB channel (warm light: red above blue)."""
    intensity: float = 1.0
    """Overall brightness factor."""
    key_azimuth: float = 0.0
    """Direction the main light comes from, radians: faces turned toward it are brighter. At 0
    x-facing sides get the full side shade and y-facing sides the dimmer one (camera.FACE_SHADE)."""
    room_gain: tuple[float, ...] = ()
    """Brightness factor per room (`rooms[i]`), empty for all 1: some rooms are dimmer."""


@dataclass
class Scene:
    scene_id: str
    """Stable id, `house_000`, `house_001`, ..."""
    seed: int
    """Seed the generator used; regenerating with it gives the same bytes."""
    width: float
    depth: float
    """Extent of the house along x and y, metres."""
    wall_height: float
    """Ceiling height, metres."""
    rooms: list[Room]
    doors: list[Door]
    boxes: list[Box]
    """Walls first, then objects; `boxes[i].box_id == i`."""
    meta: dict = field(default_factory=dict)
    """Free-form generator information (config used, counts)."""
    lighting: Lighting = field(default_factory=Lighting)
    """The house's light (neutral unless dressed by clcot_kit.sim.appearance)."""

    # ---- views --------------------------------------------------------------------------
    @property
    def objects(self) -> list[Box]:
        return [b for b in self.boxes if b.kind == OBJECT]

    def instances_of(self, category: str) -> list[Box]:
        return [b for b in self.boxes if b.kind == OBJECT and b.category == category]

    def categories_present(self) -> list[str]:
        return sorted({b.category for b in self.objects})

    def room_at(self, x: float, y: float) -> int:
        """Room id containing the point, or -1 (inside a wall or outside)."""
        for r in self.rooms:
            if r.x0 <= x <= r.x1 and r.y0 <= y <= r.y1:
                return r.room_id
        return -1

    def box_array(self) -> np.ndarray:
        """(N, 6) float64 array of x0, y0, x1, y1, z0, z1 for every box."""
        return np.array([[b.x0, b.y0, b.x1, b.y1, b.z0, b.z1] for b in self.boxes], float)

    # ---- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["schema_version"] = SCHEMA_VERSION
        return d

    def to_json(self) -> str:
        """Canonical JSON (sorted keys, rounded floats): equal scenes give equal bytes."""
        return json.dumps(_rounded(self.to_dict()), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: object, where: str = "scene") -> Scene:
        """A scene from parsed JSON; bad input raises ValueError naming `where` and the field."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: a scene must be a JSON object, got {type(d).__name__}")
        version = d.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ValueError(
                f"{where}: field 'schema_version' is {version!r}; this kit reads version "
                f"{SCHEMA_VERSION}"
                + (
                    " (version 2 added patterns and lighting: rebuild the houses)"
                    if version == 1
                    else ""
                )
            )
        values = _fields_of(cls, d, where, "", optional=("schema_version",))
        if not isinstance(values.get("meta", {}), dict):
            raise ValueError(f"{where}: field 'meta' must be a JSON object")
        for name, kind in (("rooms", Room), ("doors", Door), ("boxes", Box)):
            values[name] = _records(kind, values[name], where, name)
        if "lighting" in values:
            values["lighting"] = _lighting(values["lighting"], len(values["rooms"]), where)
        for i, room in enumerate(values["rooms"]):
            if room.room_id != i:
                raise ValueError(f"{where}: field 'rooms[{i}].room_id' must be {i}")
        for i, box in enumerate(values["boxes"]):
            if box.box_id != i or box.kind not in (WALL, OBJECT):
                raise ValueError(
                    f"{where}: boxes[{i}] has box_id {box.box_id!r} and kind {box.kind!r}; "
                    f"expected box_id {i} and kind {WALL!r} or {OBJECT!r}"
                )
        return cls(**values)

    @classmethod
    def from_json(cls, text: str, where: str = "scene") -> Scene:
        """A scene from `to_json` text; `where` (a file name) prefixes every error."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(
                f"{where}:{err.lineno}: not valid JSON ({err.msg} at column {err.colno})"
            ) from None
        return cls.from_dict(data, where)

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read a house file (`runs/<preset>/houses/house_XXX.json`); errors name the file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"scene file {path} does not exist")
        return cls.from_json(read_text(path), where=str(path))


# ---- reading: each field checked against its annotation ----------------------------------------
def _fields_of(cls: type, d: object, where: str, prefix: str, optional=()) -> dict:
    """The dataclass fields of `cls` read from the JSON object `d`, each checked against its
    annotation (str, int, float, an RGB triple, or a list / dict left to the caller)."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: field '{prefix.rstrip('.')}' must be a JSON object")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(d) - set(known) - set(optional))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {[prefix + u for u in unknown]}")
    values = {}
    for name, f in known.items():
        if name not in d:
            if f.default is MISSING and f.default_factory is MISSING:
                raise ValueError(f"{where}: missing field '{prefix}{name}'")
            continue
        values[name] = _checked(d[name], f.type, where, prefix + name)
    return values


def _records(kind: type, items: object, where: str, name: str) -> list:
    """A list field of records (rooms, doors, boxes), each read by `_fields_of`."""
    if not isinstance(items, list):
        raise ValueError(f"{where}: field '{name}' must be a list, got {items!r:.60}")
    return [kind(**_fields_of(kind, x, where, f"{name}[{i}].")) for i, x in enumerate(items)]


def _lighting(d: object, n_rooms: int, where: str) -> Lighting:
    lighting = Lighting(**_fields_of(Lighting, d, where, "lighting."))
    gains = lighting.room_gain
    if gains and len(gains) != n_rooms:
        raise ValueError(
            f"{where}: field 'lighting.room_gain' has {len(gains)} values; expected one per room "
            f"({n_rooms}) or none"
        )
    factors = (*lighting.tint, lighting.intensity, *gains)
    if any(f < 0.0 for f in factors):
        raise ValueError(f"{where}: field 'lighting' has a negative factor: {factors}")
    return lighting


def _floats(value: object, n: int | None) -> tuple[float, ...] | None:
    """`value` as a tuple of finite numbers (exactly n of them unless n is None), else None."""
    if not isinstance(value, list | tuple) or (n is not None and len(value) != n):
        return None
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        return None
    if not all(math.isfinite(v) for v in value):
        return None
    return tuple(float(v) for v in value)


def _checked(value: object, annotation: str, where: str, name: str) -> object:
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if annotation == "str" and not isinstance(value, str):
        expected = "a string"
    elif annotation == "int" and not (number and isinstance(value, int)):
        expected = "an integer"
    elif annotation == "float" and not (number and math.isfinite(value)):
        expected = "a finite number"
    elif annotation == "tuple[int, int, int]":
        ok = isinstance(value, list | tuple) and len(value) == 3
        if ok and all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value
        ):
            return tuple(value)
        expected = "an RGB triple [r, g, b] of integers 0-255"
    elif annotation in ("tuple[float, float, float]", "tuple[float, ...]"):
        floats = _floats(value, 3 if annotation.count("float") == 3 else None)
        if floats is not None:
            return floats
        expected = "a list of 3 finite numbers" if "..." not in annotation else "a list of numbers"
    else:
        return value
    raise ValueError(f"{where}: field '{name}' must be {expected}, got {value!r:.60}")


def _rounded(value):
    """Round floats to 6 decimals (micrometres) so JSON bytes do not depend on float noise."""
    if isinstance(value, float):
        return round(value, 6)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v) for v in value]
    return value
