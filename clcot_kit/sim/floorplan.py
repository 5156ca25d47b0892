"""The floor plan of a procedural house: room types, rooms along a hallway, doors and walls.

Steps 1-3 of `clcot_kit.sim.house` (read its docstring for the whole recipe and a picture). In
short:

1. **Room types.** The hallway plus rooms drawn by `p_in_house` (`rooms.csv`), the types that
   can hold the house's featured categories first.
2. **Arrangement.** Rooms are chained so that neighbours in `room_adjacency.csv` sit side by
   side, and the chain is cut into a south and a north row along a straight hallway. Every room
   gets a door to the hallway; neighbours in a row may share one too.
3. **Walls.** Each room is framed by strips of half the wall thickness, cut open at its doors.

Everything snaps to `SNAP`, so the plan reads like one drawn on squared paper, and every
random choice comes from the generator passed in, in a fixed order (same seed, same plan).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import DOOR_MARGIN, HALLWAY, HouseConfig
from clcot_kit.sim.geodesic import Rect
from clcot_kit.sim.scene import WALL, Box, Door, Room

SNAP = 0.05  # room sizes and door positions snap to 5 cm: a floor plan on squared paper
SPLIT_PENALTY = 20.0  # metres of row imbalance worth separating a sure pair (kitchen | dining)


def floor_plan(
    rng: np.random.Generator, featured: tuple[str, ...], cfg: HouseConfig
) -> tuple[list[Room], list[Door], list[Box]]:
    """Rooms (the hallway is room 0), doors and wall boxes (box_id 0, renumbered by the caller)."""
    n_rooms = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    types = _choose_room_types(rng, n_rooms - 1, featured)
    rooms, doors = _arrange(rng, types, cfg)
    return rooms, doors, _walls(rooms, doors, cfg)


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
    sizes = _room_sizes(rng, seq, cfg)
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


def _room_sizes(
    rng: np.random.Generator, seq: list[str], cfg: HouseConfig
) -> list[tuple[float, float]]:
    """(width, depth) of each room, drawn from its type's size range clipped to the config's."""
    sizes = []
    for t in seq:
        lo, hi = (
            min(max(s, cfg.min_room_size), cfg.max_room_size) for s in layout.ROOM_TYPES[t].size
        )
        sizes.append((_snap(rng.uniform(lo, hi)), _snap(rng.uniform(lo, hi))))
    return sizes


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
