"""Furniture for a procedural house: categories drawn from the room prior, placed one by one.

Step 4 of `clcot_kit.sim.house` (its docstring has the whole recipe). Each room draws categories
from
`room_object_prior.csv` (counts times `furniture_fill`) and places them in order: the house's
featured categories first (in the room most likely to hold them), then the room's defining
categories (a bathroom's toilet), bulky before small. An object goes against a wall, in a corner
or in the centre, as its category allows, and a candidate position is rejected if it

- overlaps another object (objects keep `WALL_GAP` from walls and each other, so boxes never
  touch), or the strip in front of a door (`Embodiment.door_approach` deep);
- leaves a gap the agent only just squeezes through (`Embodiment.squeeze`): the physics would
  let the agent in, but the navigation grid might have no cell there;
- breaks the room's floor, checked on a small `NavGrid` of the room: one connected navigable
  region, every door reachable, every object approachable (a navigable cell within the goal
  reach with a clear line to it: `NavGrid.view_cells`).

An object that finds no place in `max_placement_tries` tries is left out. Every check is made for
one `Embodiment`: the preset's agent, grid and goal reach, so a preset with a wider body or a
stricter success distance gets houses verified for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from clcot_kit.core import layout
from clcot_kit.core.config import (
    DOOR_MARGIN,
    AgentConfig,
    HouseConfig,
    NavConfig,
    Preset,
    TaskConfig,
    goal_reach,
)
from clcot_kit.sim.geodesic import NavGrid, Rect, door_passage
from clcot_kit.sim.scene import OBJECT, Box, Door, Room

WALL_GAP = 0.01  # furniture stands 1 cm off walls and other furniture, so boxes never touch


@dataclass(frozen=True)
class Embodiment:
    """The body and grid a house is generated and verified for: everything a house depends on
    besides its HouseConfig and seed (so it is part of the scene cache's key)."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """The body: its radius keeps furniture apart, its height decides what it passes under."""
    nav: NavConfig = field(default_factory=NavConfig)
    """The grid the floor is checked on."""
    reach: float = goal_reach(AgentConfig(), TaskConfig())
    """An object must have a view point this close (`goal_reach`: radius + success distance)."""

    @classmethod
    def of(cls, preset: Preset) -> Embodiment:
        """The preset's agent, grid and goal reach: what `load_scene` verifies its houses for."""
        return cls(preset.agent, preset.nav, goal_reach(preset.agent, preset.task))

    @property
    def door_approach(self) -> float:
        """Furniture keeps a strip this deep clear inside each door."""
        return 2 * self.agent.radius + 0.4

    @property
    def center_margin(self) -> float:
        """A centre object leaves the agent room to pass between it and the walls."""
        return 2 * self.agent.radius + 0.15

    @property
    def squeeze(self) -> tuple[float, float]:
        """Gaps the body only just fits through (see `_squeezes`): made touching or wide."""
        diameter = 2 * self.agent.radius
        return (diameter - 0.02, diameter + 2 * self.nav.cell_size)


def furnish(
    rng: np.random.Generator,
    rooms: list[Room],
    doors: list[Door],
    walls: list[Box],
    featured: tuple[str, ...],
    cfg: HouseConfig,
    body: Embodiment | None = None,
) -> tuple[list[Box], list[str]]:
    """Objects for every room: featured categories first (in the room most likely to hold
    them), then each room's draws from the prior. Returns the objects and the featured
    categories that found no place."""
    body = body or Embodiment()
    prior = layout.OBJECT_PRIOR
    states = [_room_state(r, rooms, doors, walls, body) for r in rooms]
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


def approachable(grid: NavGrid, box: Box, reach: float) -> bool:
    """True if the box has a view point on `grid` (`NavGrid.view_cells`): a navigable cell
    within `reach` of its footprint with a clear line to it, not one behind a wall."""
    return bool(grid.view_cells(_rect(box), reach).any())


@dataclass
class _RoomState:
    """One room being furnished, with the local grid of what stands in it so far."""

    room: Room
    body: Embodiment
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
        body = self.body
        return NavGrid.from_boxes(self.walls + objects, inside, self.bounds(), body.nav, body.agent)

    def accepts(self, box: Box) -> bool:
        """Keep the room's floor connected, every door usable and every object approachable."""
        reach = self.body.reach
        if not box.is_obstacle(self.body.agent.height):  # the floor is unchanged: check the box
            return approachable(self.grid, box, reach)
        grid = self.grid_with(self.objects + [box])
        if grid.components()[1] != 1:
            return False
        if not all(grid.near_rects([p], 0.0).any() for p in self.passages):
            return False
        if not all(approachable(grid, b, reach) for b in self.objects + [box]):
            return False
        self.grid = grid
        return True


def _rect(b: Box) -> Rect:
    return (b.x0, b.y0, b.x1, b.y1)


def _overlaps(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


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


def _room_state(
    room: Room, rooms: list[Room], doors: list[Door], walls: list[Box], body: Embodiment
) -> _RoomState:
    mine = [d for d in doors if room.room_id in (d.room_a, d.room_b)]
    passages = [door_passage(d, rooms) for d in mine]
    state = _RoomState(
        room, body, [], passages, [_approach(p, body.door_approach) for p in passages]
    )
    state.walls = [w for w in walls if _overlaps(_rect(w), state.bounds())]
    state.grid = state.grid_with([])
    return state


def _approach(passage: Rect, depth: float) -> Rect:
    """The strip `depth` deep in front of a door (both sides) that furniture keeps clear."""
    x0, y0, x1, y1 = passage
    if x1 - x0 < y1 - y0:  # a door in a north-south wall: the approach runs along x
        return (x0 - depth, y0 - DOOR_MARGIN, x1 + depth, y1 + DOOR_MARGIN)
    return (x0 - DOOR_MARGIN, y0 - depth, x1 + DOOR_MARGIN, y1 + depth)


def _place(rng: np.random.Generator, state: _RoomState, category: str, cfg: HouseConfig) -> bool:
    """Try up to cfg.max_placement_tries positions for one object; keep the first that fits."""
    cat = layout.CATEGORIES[category]
    for _ in range(cfg.max_placement_tries):
        placement = cat.placements[int(rng.integers(len(cat.placements)))]
        w, d = round(rng.uniform(*cat.width), 2), round(rng.uniform(*cat.depth), 2)
        rect = _candidate(rng, state.room, placement, w, d, state.body.center_margin)
        if rect is None or any(_overlaps(rect, _rect(b), WALL_GAP) for b in state.objects):
            continue
        if any(_overlaps(rect, k) for k in state.keepouts):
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
        if box.is_obstacle(state.body.agent.height) and _squeezes(rect, state):
            continue
        if state.accepts(box):
            state.objects.append(box)
            return True
    return False


def _squeezes(rect: Rect, state: _RoomState) -> bool:
    """True if the footprint leaves a gap to a wall or an obstacle that the agent's body just fits
    through (`Embodiment.squeeze`): the physics would let it in, but the grid might have no cell
    centre there and give no distance. Such gaps are made touching or wide instead."""
    r, height = state.room, state.body.agent.height
    gaps = [rect[0] - r.x0, r.x1 - rect[2], rect[1] - r.y0, r.y1 - rect[3]]
    for b in state.objects:
        if b.is_obstacle(height):
            dx = max(b.x0 - rect[2], rect[0] - b.x1, 0.0)
            dy = max(b.y0 - rect[3], rect[1] - b.y1, 0.0)
            gaps.append(math.hypot(dx, dy))
    low, high = state.body.squeeze
    return any(low < g < high for g in gaps)


def _candidate(
    rng: np.random.Generator, room: Room, placement: str, w: float, d: float, center_margin: float
):
    """A footprint (x0, y0, x1, y1) of width w along a wall and depth d away from it, or None;
    a centre object keeps `center_margin` from the walls."""
    x0, y0, x1, y1 = room.x0 + WALL_GAP, room.y0 + WALL_GAP, room.x1 - WALL_GAP, room.y1 - WALL_GAP
    side = int(rng.integers(4))  # wall: 0 south, 1 north, 2 west, 3 east; corner: 2 bits
    along_x = side < 2 if placement == "wall" else bool(rng.random() < 0.5)
    fx, fy = (w, d) if along_x else (d, w)
    margin = center_margin if placement == "center" else 0.0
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
