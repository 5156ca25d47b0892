"""Procedural houses: rooms along a hallway, doors, walls, and furniture drawn from a room prior.

`generate_house(scene_id, seed, cfg)` builds one house in five steps; every number comes from the
data files (clcot_kit.layout, data/README.md) or from `HouseConfig`:

    +---------+----------+---------+
    | bedroom D bathroom | office  |     north row
    +----D----+----D-----+---D-----+
    |            hallway           |     the spine (room 0)
    +----D---+-----D-----+---D-----+
    | living D  dining   D kitchen |     south row       D = door
    +--------+-----------+---------+

1. **Room types.** `min_rooms..max_rooms` rooms, one of them the hallway. The other types are
   drawn by `p_in_house`, commonest first (a small house gets a kitchen, bedroom and bathroom
   before a gym), then extra rooms in proportion to it, at most `max_count` of a type.
   Coverage bias: house number N *features* the categories whose id is N mod 4 (`FEATURE_CYCLE`);
   room types that can hold them are chosen first and they are placed first, so any four
   consecutive houses (each preset's training split) hold all 21 categories, the 5 unseen too.
2. **Arrangement.** Rooms are chained into neighbours by `room_adjacency.csv` (living - dining -
   kitchen - laundry, bedroom - bathroom - bedroom) and the chain is cut into two rows along a
   straight hallway, balancing the rows but cutting weak pairs before strong ones (the kitchen
   stays by the dining room). Every room has a door to the hallway, so every room is reachable;
   neighbours in a row may share a door too.
3. **Walls.** Each room is framed by four strips of half the wall thickness, cut open at doors,
   so a wall between two rooms is `wall_thickness` thick and each face has its own room's
   colour; exterior walls are one strip thick. Room sizes and doors snap to 5 cm.
4. **Furniture.** Each room draws categories from `room_object_prior.csv` (counts times
   `furniture_fill`) and places them, the room's defining categories first (a bathroom's toilet)
   and bulky before small: against a wall, in a corner or in the centre, as the category allows.
   A placement is rejected if it overlaps another object, blocks a door's approach, leaves a gap
   the agent only just squeezes through (`SQUEEZE`), or breaks
   the room's floor, checked on a local `NavGrid`: one connected navigable region, every door
   reachable, every object approachable (within agent radius + success distance).
5. **Verification.** The whole house is checked with `NavGrid.from_scene` (default agent, 5 cm
   cells): every room navigable, all navigable cells one component, every object approachable.
   Should that ever fail, the most recently placed objects are removed until it holds.

Same (scene_id, seed, cfg) gives the same `Scene.to_json()` bytes.
"""

from __future__ import annotations

import math
import re
import zlib
from collections import Counter
from dataclasses import asdict, dataclass, field, fields, replace
from functools import lru_cache

import numpy as np

from clcot_kit import layout
from clcot_kit.config import AgentConfig, HouseConfig, NavConfig, Preset, SplitConfig, TaskConfig
from clcot_kit.geodesic import NavGrid, Rect, door_passage
from clcot_kit.scene import OBJECT, WALL, Box, Door, Room, Scene

HALLWAY = "hallway"
FEATURE_CYCLE = 4
SNAP = 0.05  # room sizes and door positions snap to 5 cm: a floor plan on squared paper
_AGENT, _NAV = AgentConfig(), NavConfig()  # the embodiment every house is checked for
REACH = _AGENT.radius + TaskConfig().success_distance  # an object must be approachable this close
DOOR_MARGIN = 0.15  # door edge to room corner, metres
DOOR_APPROACH = 2 * _AGENT.radius + 0.4  # furniture keeps this deep a strip clear inside each door
CENTER_MARGIN = 2 * _AGENT.radius + 0.15  # a centre object leaves the agent room to pass the walls
SPLIT_PENALTY = 20.0  # metres of row imbalance worth separating a sure pair (kitchen | dining)
SQUEEZE = (2 * _AGENT.radius - 0.02, 2 * _AGENT.radius + 2 * _NAV.cell_size)  # gaps to avoid
WALL_GAP = 0.01  # furniture stands 1 cm off walls and other furniture, so boxes never touch


# ---- config checks ------------------------------------------------------------------------------
def check_house_config(cfg: HouseConfig) -> HouseConfig:
    """ValueError naming the field when a HouseConfig value cannot make a valid house."""
    if HALLWAY not in layout.ROOM_TYPES:
        raise ValueError(f"{layout.DATA_DIR / 'rooms.csv'} must define the room type {HALLWAY!r}")
    others = [t for n, t in layout.ROOM_TYPES.items() if n != HALLWAY and t.p_in_house > 0]
    capacity = 1 + sum(t.max_count for t in others)
    squeeze = 2 * (_AGENT.radius + _NAV.cell_size * (1 + math.sqrt(0.5)))  # agent on the grid
    rules = [
        ("min_rooms", cfg.min_rooms >= 2, ">= 2 (the hallway and one room)"),
        ("max_rooms", cfg.max_rooms >= cfg.min_rooms, f">= house.min_rooms ({cfg.min_rooms})"),
        ("max_rooms", cfg.max_rooms <= capacity, f"<= {capacity} (sum of max_count in rooms.csv)"),
        ("door_width", cfg.door_width > squeeze, f"> {squeeze:.2f} m so the agent fits through"),
        (
            "min_room_size",
            cfg.min_room_size >= cfg.door_width + 2 * DOOR_MARGIN,
            f">= door_width + {2 * DOOR_MARGIN} m so a door fits in every wall",
        ),
        ("max_room_size", cfg.max_room_size >= cfg.min_room_size, ">= house.min_room_size"),
        ("hallway_width", cfg.hallway_width > squeeze, f"> {squeeze:.2f} m so the agent fits"),
        ("wall_thickness", cfg.wall_thickness > 0, "> 0"),
        ("wall_height", cfg.wall_height > _AGENT.height, f"> the agent height {_AGENT.height} m"),
        ("furniture_fill", cfg.furniture_fill >= 0, ">= 0"),
        ("max_placement_tries", cfg.max_placement_tries >= 1, ">= 1"),
    ]
    for name in (f.name for f in fields(cfg)):
        value = getattr(cfg, name)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise ValueError(f"house.{name} = {value!r} must be a finite number")
    for name, ok, allowed in rules:
        if not ok:
            raise ValueError(f"house.{name} = {getattr(cfg, name)!r} is not allowed ({allowed})")
    return cfg


# ---- scene ids and seeds ------------------------------------------------------------------------
def scene_ids(splits: SplitConfig) -> dict[str, list[str]]:
    """`train` (house_000 ...), `val` (the next ids) and nested `train_<k>` (the first k)."""
    n_train, n_val = splits.n_train_scenes, splits.n_val_scenes
    if n_train < 1 or n_val < 0:
        raise ValueError(
            f"splits.n_train_scenes must be >= 1 and n_val_scenes >= 0, got {n_train}, {n_val}"
        )
    for k in splits.subset_sizes:
        if not 1 <= k <= n_train:
            raise ValueError(f"splits.subset_sizes: {k} is not in 1..{n_train}")
    train = [f"house_{i:03d}" for i in range(n_train)]
    ids = {"train": train, "val": [f"house_{i:03d}" for i in range(n_train, n_train + n_val)]}
    ids.update({f"train_{k}": train[:k] for k in splits.subset_sizes})
    return ids


def scene_seed(scene_id: str, splits: SplitConfig) -> int:
    """The generator seed of a scene: stable across runs, machines and Python versions."""
    entropy = [int(splits.seed), zlib.crc32(scene_id.encode())]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def load_scene(scene_id: str, preset: Preset) -> Scene:
    """The preset's scene `scene_id`, generated deterministically (cached; do not mutate it)."""
    ids = scene_ids(preset.splits)
    valid = ids["train"] + ids["val"]
    if scene_id not in valid:
        raise ValueError(
            f"unknown scene {scene_id!r} for preset {preset.name!r}; valid ids: "
            f"{valid[0]} ... {valid[-1]} ({len(valid)} scenes)"
        )
    return _cached_scene(scene_id, preset.house, preset.splits)


@lru_cache(maxsize=128)
def _cached_scene(scene_id: str, cfg: HouseConfig, splits: SplitConfig) -> Scene:
    return generate_house(scene_id, scene_seed(scene_id, splits), cfg)


def featured_categories(scene_id: str) -> tuple[str, ...]:
    """Categories house N must contain (ids = N mod FEATURE_CYCLE); none for other ids."""
    match = re.fullmatch(r"house_(\d+)", scene_id)
    if match is None:
        return ()
    n = int(match.group(1))
    return tuple(
        c for c, cat in layout.CATEGORIES.items() if cat.id % FEATURE_CYCLE == n % FEATURE_CYCLE
    )


# ---- generation ---------------------------------------------------------------------------------
def generate_house(scene_id: str, seed: int, cfg: HouseConfig) -> Scene:
    """One house; the same arguments give the same `to_json()` bytes."""
    check_house_config(cfg)
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    featured = featured_categories(scene_id)
    n_rooms = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    types = _choose_room_types(rng, n_rooms - 1, featured)
    rooms, doors = _arrange(rng, types, cfg)
    walls = _walls(rooms, doors, cfg)
    objects, skipped = _furnish(rng, rooms, doors, walls, featured, cfg)
    boxes = [replace(b, box_id=i) for i, b in enumerate(walls + objects)]
    width = max(b.x1 for b in walls)
    depth = max(b.y1 for b in walls)
    scene = Scene(scene_id, int(seed), width, depth, cfg.wall_height, rooms, doors, boxes)
    scene, removed = _verify(scene)
    scene.meta = {
        "generator": "clcot_kit.house",
        "house_config": asdict(cfg),
        "featured": list(featured),
        "featured_skipped": skipped,
        "objects_removed_by_verification": removed,
        "counts": {
            "rooms": len(rooms),
            "doors": len(doors),
            "walls": len(walls),
            "objects": len(scene.objects),
        },
    }
    return scene


def _choose_room_types(rng: np.random.Generator, n: int, featured: tuple[str, ...]) -> list[str]:
    """n non-hallway room types: first ones that can hold the featured categories, then each type
    with its p_in_house, then extra rooms in proportion to p_in_house (up to max_count)."""
    prior, types = layout.OBJECT_PRIOR, [t for t in layout.ROOM_TYPES.values() if t.name != HALLWAY]
    chosen: list[str] = []
    uncovered = [c for c in featured if prior.get(HALLWAY, c).probability == 0]
    while uncovered and len(chosen) < n:
        # most featured categories held; among those the commonest type; then file order
        score = [
            (sum(prior.get(t.name, c).probability > 0 for c in uncovered), t.p_in_house, -i)
            for i, t in enumerate(types)
        ]
        if max(score)[0] == 0:
            break
        best = types[-max(score)[2]].name
        chosen.append(best)
        uncovered = [c for c in uncovered if prior.get(best, c).probability == 0]
    for kind in sorted(types, key=lambda t: -t.p_in_house):  # common rooms first: small houses
        if rng.random() < kind.p_in_house and kind.name not in chosen and len(chosen) < n:
            chosen.append(kind.name)
    while len(chosen) < n:
        counts = Counter(chosen)
        weights = np.array([t.p_in_house * (counts[t.name] < t.max_count) for t in types])
        chosen.append(types[int(rng.choice(len(types), p=weights / weights.sum()))].name)
    return chosen


def _chain(rng: np.random.Generator, types: list[str]) -> list[str]:
    """Order rooms so that neighbours in room_adjacency.csv end up side by side."""
    order = list(layout.ROOM_TYPES)
    remaining = sorted(types, key=order.index)
    chains = []
    while remaining:
        chain = [remaining.pop(0)]
        while remaining:
            p = [layout.ROOM_ADJACENCY.door_probability(chain[-1], t) for t in remaining]
            if max(p) == 0:
                break
            chain.append(remaining.pop(int(np.argmax(p))))
        chains.append(chain[::-1] if rng.random() < 0.5 else chain)
    return [t for i in rng.permutation(len(chains)) for t in chains[i]]


def _snap(value: float) -> float:
    return round(round(value / SNAP) * SNAP, 6)


def _arrange(rng: np.random.Generator, types: list[str], cfg: HouseConfig):
    """Rooms (hallway first) in two rows along the hallway, and their doors."""
    seq = _chain(rng, types)
    sizes = []
    for t in seq:
        lo, hi = (
            min(max(s, cfg.min_room_size), cfg.max_room_size) for s in layout.ROOM_TYPES[t].size
        )
        sizes.append((_snap(rng.uniform(lo, hi)), _snap(rng.uniform(lo, hi))))
    cut = _balanced_cut(seq, [w for w, _ in sizes], cfg.wall_thickness)
    t, hw = cfg.wall_thickness, _snap(cfg.hallway_width)
    rows = [list(range(cut)), list(range(cut, len(seq)))]
    lengths = [sum(sizes[i][0] for i in row) + t * (len(row) - 1) for row in rows]
    length = max(lengths)
    rects: dict[int, Rect] = {}
    for side, row in enumerate(rows):
        x = _snap((length - lengths[side]) / 2)  # centre the shorter row on the hallway
        for i in row:
            w, d = sizes[i]
            y0, y1 = (-t - d, -t) if side == 0 else (hw + t, hw + t + d)
            rects[i] = (x, y0, x + w, y1)
            x += w + t
    dx, dy = t / 2, t / 2 - min(r[1] for r in rects.values())  # exterior walls start at 0
    rooms = [_room(0, HALLWAY, (0.0, 0.0, length, hw), dx, dy)]
    rooms += [_room(i + 1, seq[i], rects[i], dx, dy) for i in range(len(seq))]
    doors = [_door_between(rng, rooms[0], rooms[i + 1], cfg) for i in range(len(seq))]
    for row in rows:
        for a, b in zip(row, row[1:], strict=False):
            p = layout.ROOM_ADJACENCY.door_probability(seq[a], seq[b])
            if rng.random() < p:
                doors.append(_door_between(rng, rooms[a + 1], rooms[b + 1], cfg))
    return rooms, [d for d in doors if d is not None]


def _balanced_cut(seq: list[str], widths: list[float], t: float) -> int:
    """Rooms seq[:k] go south, seq[k:] north: the k that balances the rows' lengths, unless that
    separates neighbours that want a door (kitchen | dining room)."""
    if len(seq) == 1:
        return 1

    def cost(k: int) -> float:
        south, north = sum(widths[:k]) + t * k, sum(widths[k:]) + t * (len(seq) - k)
        affinity = layout.ROOM_ADJACENCY.door_probability(seq[k - 1], seq[k])
        return abs(south - north) + SPLIT_PENALTY * affinity**2  # weak pairs split first

    return min(range(1, len(seq)), key=cost)


def _room(room_id: int, name: str, rect: Rect, dx: float, dy: float) -> Room:
    kind = layout.ROOM_TYPES[name]
    x0, y0, x1, y1 = (round(v + s, 6) for v, s in zip(rect, (dx, dy, dx, dy), strict=True))
    return Room(room_id, name, x0, y0, x1, y1, kind.floor_color, kind.wall_color)


def _door_between(rng: np.random.Generator, a: Room, b: Room, cfg: HouseConfig) -> Door | None:
    """A door of cfg.door_width somewhere on the wall two rooms share (None if it is too short)."""
    vertical = a.x1 < b.x0 or b.x1 < a.x0  # the rooms are side by side along x
    if vertical:
        lo, hi, at = max(a.y0, b.y0), min(a.y1, b.y1), (min(a.x1, b.x1) + max(a.x0, b.x0)) / 2
    else:
        lo, hi, at = max(a.x0, b.x0), min(a.x1, b.x1), (min(a.y1, b.y1) + max(a.y0, b.y0)) / 2
    lo, hi = lo + DOOR_MARGIN, hi - DOOR_MARGIN - cfg.door_width
    if hi < lo:
        return None
    start = min(max(_snap(rng.uniform(lo, hi)), lo), hi)
    end = start + cfg.door_width
    at, start, end = round(at, 6), round(start, 6), round(end, 6)
    if vertical:
        return Door(a.room_id, b.room_id, at, start, at, end)
    return Door(a.room_id, b.room_id, start, at, end, at)


def _walls(rooms: list[Room], doors: list[Door], cfg: HouseConfig) -> list[Box]:
    """Half-thickness strips around every room, cut open where a door crosses them."""
    h, boxes = cfg.wall_thickness / 2, []
    for r in rooms:
        strips = [  # (rect, axis of the strip: 0 runs along x, 1 along y)
            ((r.x0 - h, r.y0 - h, r.x1 + h, r.y0), 0),
            ((r.x0 - h, r.y1, r.x1 + h, r.y1 + h), 0),
            ((r.x0 - h, r.y0, r.x0, r.y1), 1),
            ((r.x1, r.y0, r.x1 + h, r.y1), 1),
        ]
        for rect, axis in strips:
            for piece in _cut(rect, axis, doors, r.room_id):
                boxes.append(Box(0, WALL, *piece, 0.0, cfg.wall_height, r.wall_color, r.wall_color))
    return boxes


def _cut(rect: Rect, axis: int, doors: list[Door], room_id: int) -> list[Rect]:
    """Pieces of a wall strip left after removing the room's door openings that lie on it."""
    x0, y0, x1, y1 = rect
    gaps = []
    for d in doors:
        if room_id not in (d.room_a, d.room_b):
            continue
        if axis == 0 and d.y0 == d.y1 and y0 - 1e-6 <= d.y0 <= y1 + 1e-6:
            gaps.append((d.x0, d.x1))
        elif axis == 1 and d.x0 == d.x1 and x0 - 1e-6 <= d.x0 <= x1 + 1e-6:
            gaps.append((d.y0, d.y1))
    lo, hi = (x0, x1) if axis == 0 else (y0, y1)
    pieces, start = [], lo
    for g0, g1 in sorted(gaps) + [(hi, hi)]:
        if g0 - start > 1e-6:
            pieces.append((start, y0, g0, y1) if axis == 0 else (x0, start, x1, g0))
        start = max(start, g1)
    return pieces


@dataclass
class _RoomState:
    """One room being furnished, with the local grid of what stands in it so far."""

    room: Room
    walls: list[Box]
    passages: list[Rect]
    keepouts: list[Rect]
    objects: list[Box] = field(default_factory=list)
    grid: NavGrid | None = None

    def bounds(self) -> Rect:
        m = 0.6  # covers the walls and the neighbours' door jambs within the agent's reach
        return (self.room.x0 - m, self.room.y0 - m, self.room.x1 + m, self.room.y1 + m)

    def grid_with(self, objects: list[Box]) -> NavGrid:
        inside = [(self.room.x0, self.room.y0, self.room.x1, self.room.y1), *self.passages]
        return NavGrid.from_boxes(self.walls + objects, inside, self.bounds(), _NAV, _AGENT)

    def accepts(self, box: Box) -> bool:
        """Keep the room's floor connected, every door usable and every object approachable."""
        if box.z0 >= _AGENT.height:  # not an obstacle: only needs to be approachable itself
            return bool(self.grid.near_rects([_rect(box)], REACH).any())
        grid = self.grid_with(self.objects + [box])
        if grid.components()[1] != 1:
            return False
        if not all(grid.near_rects([p], 0.0).any() for p in self.passages):
            return False
        if not all(grid.near_rects([_rect(b)], REACH).any() for b in self.objects + [box]):
            return False
        self.grid = grid
        return True


def _rect(b: Box) -> Rect:
    return (b.x0, b.y0, b.x1, b.y1)


def _overlaps(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _furnish(rng, rooms, doors, walls, featured, cfg) -> tuple[list[Box], list[str]]:
    """Objects for every room: featured categories first (in the room most likely to hold
    them), then each room's draws from the prior. Returns the objects and the featured
    categories that found no place."""
    prior, states = layout.OBJECT_PRIOR, [_room_state(r, rooms, doors, walls) for r in rooms]
    wanted = [_draw_categories(rng, r.room_type, cfg.furniture_fill) for r in rooms]
    skipped = []
    for category in featured:
        hosts = sorted(
            (r for r in rooms if prior.get(r.room_type, category).probability > 0),
            key=lambda r: -prior.get(r.room_type, category).probability,
        )
        host = next((r for r in hosts if _place(rng, states[r.room_id], category, cfg)), None)
        if host is None:
            skipped.append(category)
        elif category in wanted[host.room_id]:
            wanted[host.room_id].remove(category)  # the featured one is one of the drawn instances
    for state, names in zip(states, wanted, strict=True):
        for category in names:
            _place(rng, state, category, cfg)
    return [b for s in states for b in s.objects], skipped


def _draw_categories(rng: np.random.Generator, room_type: str, fill: float) -> list[str]:
    """Categories to place in one room, in placing order: the room's defining categories first
    (a bathroom's toilet), bulky before small."""
    names = []
    for category, entry in layout.OBJECT_PRIOR.for_room(room_type):
        if rng.random() < entry.probability:
            scaled = (1 + rng.poisson(entry.mean_count - 1.0)) * fill
            names += [category] * int(scaled + (rng.random() < scaled % 1))  # random rounding

    def order(name: str) -> tuple[float, float]:
        cat = layout.CATEGORIES[name]
        return (-layout.OBJECT_PRIOR.get(room_type, name).probability, -cat.width[1] * cat.depth[1])

    return sorted(names, key=order)


def _room_state(room: Room, rooms: list[Room], doors: list[Door], walls: list[Box]) -> _RoomState:
    mine = [d for d in doors if room.room_id in (d.room_a, d.room_b)]
    passages = [door_passage(d, rooms) for d in mine]
    state = _RoomState(room, [], passages, [_approach(p) for p in passages])
    state.walls = [w for w in walls if _overlaps(_rect(w), state.bounds())]
    state.grid = state.grid_with([])
    return state


def _approach(passage: Rect) -> Rect:
    """The strip in front of a door (both sides) that furniture keeps clear."""
    x0, y0, x1, y1 = passage
    if x1 - x0 < y1 - y0:  # a door in a north-south wall: the approach runs along x
        return (x0 - DOOR_APPROACH, y0 - DOOR_MARGIN, x1 + DOOR_APPROACH, y1 + DOOR_MARGIN)
    return (x0 - DOOR_MARGIN, y0 - DOOR_APPROACH, x1 + DOOR_MARGIN, y1 + DOOR_APPROACH)


def _place(rng: np.random.Generator, state: _RoomState, category: str, cfg: HouseConfig) -> bool:
    """Try up to cfg.max_placement_tries positions for one object; keep the first that fits."""
    cat = layout.CATEGORIES[category]
    for _ in range(cfg.max_placement_tries):
        placement = cat.placements[int(rng.integers(len(cat.placements)))]
        w, d = round(rng.uniform(*cat.width), 2), round(rng.uniform(*cat.depth), 2)
        rect = _candidate(rng, state.room, placement, w, d)
        if rect is None or any(_overlaps(rect, _rect(b), WALL_GAP) for b in state.objects):
            continue
        if any(_overlaps(rect, k) for k in state.keepouts):
            continue
        if cat.z0 < _AGENT.height and _squeezes(rect, state):
            continue
        box = Box(
            0,
            OBJECT,
            *rect,
            cat.z0,
            cat.z1,
            cat.color,
            cat.top_color,
            category=cat.name,
            category_id=cat.id,
            room_id=state.room.room_id,
            placement=placement,
        )
        if state.accepts(box):
            state.objects.append(box)
            return True
    return False


def _squeezes(rect: Rect, state: _RoomState) -> bool:
    """True if the footprint leaves a gap to a wall or an obstacle that the agent's body just fits
    through (SQUEEZE): the physics would let it in, but the grid might have no cell centre there
    and give no distance. Such gaps are made touching or wide instead."""
    r = state.room
    gaps = [rect[0] - r.x0, r.x1 - rect[2], rect[1] - r.y0, r.y1 - rect[3]]
    for b in state.objects:
        if b.z0 < _AGENT.height:
            dx = max(b.x0 - rect[2], rect[0] - b.x1, 0.0)
            dy = max(b.y0 - rect[3], rect[1] - b.y1, 0.0)
            gaps.append(math.hypot(dx, dy))
    return any(SQUEEZE[0] < g < SQUEEZE[1] for g in gaps)


def _candidate(rng: np.random.Generator, room: Room, placement: str, w: float, d: float):
    """A footprint (x0, y0, x1, y1) of width w along a wall and depth d away from it, or None."""
    x0, y0, x1, y1 = room.x0 + WALL_GAP, room.y0 + WALL_GAP, room.x1 - WALL_GAP, room.y1 - WALL_GAP
    side = int(rng.integers(4))  # wall: 0 south, 1 north, 2 west, 3 east; corner: 2 bits
    along_x = side < 2 if placement == "wall" else bool(rng.random() < 0.5)
    fx, fy = (w, d) if along_x else (d, w)
    margin = CENTER_MARGIN if placement == "center" else 0.0
    lo_x, hi_x, lo_y, hi_y = x0 + margin, x1 - margin - fx, y0 + margin, y1 - margin - fy
    if hi_x < lo_x or hi_y < lo_y:
        return None
    free_x = min(max(round(rng.uniform(lo_x, hi_x), 2), lo_x), hi_x)
    free_y = min(max(round(rng.uniform(lo_y, hi_y), 2), lo_y), hi_y)
    if placement == "wall":
        px = free_x if side < 2 else (lo_x if side == 2 else hi_x)
        py = free_y if side >= 2 else (lo_y if side == 0 else hi_y)
    elif placement == "corner":
        px, py = (lo_x if side & 1 else hi_x), (lo_y if side & 2 else hi_y)
    else:
        px, py = free_x, free_y
    return (round(px, 6), round(py, 6), round(px + fx, 6), round(py + fy, 6))


def _verify(scene: Scene) -> tuple[Scene, int]:
    """Check the whole house on the agent's grid; drop objects until every check holds."""
    n_walls, removed = len(scene.boxes) - len(scene.objects), 0
    while True:
        grid = NavGrid.from_scene(scene, _NAV, _AGENT)
        problems = grid.connectivity_problems(scene)
        objects = scene.boxes[n_walls:]
        far = [i for i, b in enumerate(objects) if not grid.near_rects([_rect(b)], REACH).any()]
        if not problems and not far:
            return scene, removed
        if not objects:
            raise RuntimeError(f"{scene.scene_id}: the empty house fails its checks: {problems}")
        drop = set(far) if far and not problems else {len(objects) - 1}  # newest object first
        kept = [b for i, b in enumerate(objects) if i not in drop]
        scene.boxes = [replace(b, box_id=i) for i, b in enumerate(scene.boxes[:n_walls] + kept)]
        removed += len(drop)
