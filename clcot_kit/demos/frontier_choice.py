"""Where the human-like searcher explores next: which frontier of its map, which room to check.

The searcher's episode loop (clcot_kit.demos.searcher) asks this module for a goal whenever it
explores; this module holds what goes into the answer, the searcher's beliefs about rooms:

- a frontier (clcot_kit.demos.egomap.Frontier: seen walkable floor next to unseen floor) scores
  `path length - semantic_weight * P(target | room type) + the room's guess error`. The room type
  is known once a glimpse of its floor was seen (the layout prior, data/, stands in for a
  person's common sense); before that the average over room types is used. The guess error is
  drawn once per room (`guess_noise`): a person's wrong beliefs about rooms stay wrong;
- with a target in sight but no seen way to it, a frontier scores `path + pending_gap_weight *
  its distance to that target` instead: the opening that leads towards what it saw;
- the cheapest frontier wins, except that now and then (`detour_rate`) a random one does, and a
  new one must beat the frontier already chosen by `switch_margin` (people commit to a
  direction);
- once nothing is left to explore, the most promising room seen from outside but never entered
  is checked.

Every random draw comes from the searcher's own per-episode generator, in the order the searcher
makes its choices, so a demonstration depends only on the seed and the episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from clcot_kit.core import layout
from clcot_kit.core.config_demos import SearcherConfig
from clcot_kit.demos.egomap import EgoMap, Frontier


@dataclass
class FrontierGoal:
    """The frontier the searcher chose last: where its exploring walks."""

    cells: np.ndarray
    """(H, W) bool: the frontier's cells."""
    room: int
    """The room the frontier leads into (its score's room), -1 if none."""
    field: np.ndarray
    """(H, W) distance (metres) to `cells` through the walkable floor seen when it was chosen."""


class FrontierChooser:
    """Chooses the searcher's exploration goals from its own map (`egomap`) and beliefs."""

    def __init__(
        self, config: SearcherConfig, rng: np.random.Generator, egomap: EgoMap, env, target: str
    ) -> None:
        self.config, self.rng, self.map, self.env, self.target = config, rng, egomap, env, target
        self.chosen: FrontierGoal | None = None
        """The frontier chosen last (kept while the searcher approaches a target, so a resumed
        search compares new frontiers with it); None while no frontier is left."""
        self.room_noise: dict[int, float] = {}
        """Room id -> its fixed guess error (metres), drawn the first time the room is scored."""
        self.visited = np.zeros(env.world.navgrid.shape, bool)
        """(H, W) frontier cells struck off because the searcher got there."""
        self.slivers = False
        """True once ordinary frontiers ran out and frontiers of any size count."""

    def choose(self, pending: set[int], force: bool = False) -> None:
        """Score the frontiers and set `chosen`: the best, a random one (`detour_rate`), or the
        one already chosen when the best does not beat it by `switch_margin` (unless `force`).
        `pending`: target instances in sight with no seen way to them."""
        cfg = self.config
        frontiers = [
            f
            for f in self.map.frontiers(1 if self.slivers else cfg.min_frontier_cells)
            if not self.visited[f.cells[:, 0], f.cells[:, 1]].all()
        ]
        if not frontiers:
            self.chosen = None
            return
        grid = self.env.world.navgrid.restricted(self.map.walkable())
        here = np.zeros(grid.shape, bool)
        here[grid.world_to_cell(*self.env.pose[:2])] = True
        from_here = grid.distance_field(_grow(here, grid))
        costs = np.array([self._score(f, from_here, pending) for f in frontiers])
        if not np.isfinite(costs).any():
            self.chosen = None
            return
        best = int(np.argmin(costs))
        if self.rng.random() < cfg.detour_rate:
            best = int(self.rng.choice(np.flatnonzero(np.isfinite(costs))))
        # scored even when forced: scoring a room draws its guess error the first time
        current = self._chosen_score(from_here)
        if not force and self.chosen is not None and costs[best] > current - cfg.switch_margin:
            return  # keep walking to the frontier already chosen
        goal = np.zeros(grid.shape, bool)
        goal[frontiers[best].cells[:, 0], frontiers[best].cells[:, 1]] = True
        self.chosen = FrontierGoal(goal, frontiers[best].room_id, grid.distance_field(goal))

    def mark_visited(self) -> None:
        """Strike off the frontier cells around the searcher (`visited_half_size`)."""
        grid, half = self.env.world.navgrid, self.config.visited_half_size
        xs, ys = grid.cell_centres()
        x, y = self.env.pose[:2]
        near_x, near_y = np.abs(xs - x) < half, np.abs(ys - y) < half
        self.visited[np.ix_(near_y, near_x)] = True

    def room_to_check(self, entered: set[int]) -> int | None:
        """The most promising room seen from outside but never `entered`."""
        rooms = sorted(self.map.rooms_seen - entered)
        if not rooms:
            return None
        weight = self.config.room_check_noise_weight
        return max(rooms, key=lambda r: self.room_value(r) - weight * self.room_noise.get(r, 0.0))

    def room_value(self, room: int) -> float:
        """P(target | room type) when the room's type has been glimpsed, else the average (and
        always the average with the flat prior, `SearcherConfig.prior`)."""
        seen = room in self.map.rooms_seen and self.config.prior == "layout"
        room_type = self.env.world.scene.rooms[room].room_type if seen else None
        return target_probability(room_type, self.target)

    def _score(self, frontier: Frontier, from_here: np.ndarray, pending: set[int]) -> float:
        path = float(from_here[frontier.cells[:, 0], frontier.cells[:, 1]].min())
        if pending:  # a target in sight: the frontier that leads towards it
            fx, fy = frontier.centre
            boxes = self.env.world.scene.boxes
            gap = min(math.hypot(fx - boxes[i - 1].center[0], fy - boxes[i - 1].center[1])
                      for i in sorted(pending))  # fmt: skip
            return path + self.config.pending_gap_weight * gap
        return self._room_score(path, frontier.room_id)

    def _room_score(self, path: float, room: int) -> float:
        cfg = self.config
        if room not in self.room_noise:
            self.room_noise[room] = float(self.rng.normal(0.0, cfg.guess_noise))
        return path - cfg.semantic_weight * self.room_value(room) + self.room_noise[room]

    def _chosen_score(self, from_here: np.ndarray) -> float:
        """The score of the frontier chosen last, on what of it is still walkable."""
        if self.chosen is None:
            return math.inf
        still = self.chosen.cells & self.map.walkable()
        if not still.any():
            return math.inf
        return self._room_score(float(from_here[still].min()), self.chosen.room)


def target_probability(room_type: str | None, target: str) -> float:
    """P(target | room type) from the layout prior (data/room_object_prior.csv); for an unknown
    room type (None) the average over the room types of data/rooms.csv."""
    prior = layout.OBJECT_PRIOR
    if room_type is not None:
        return prior.get(room_type, target).probability
    return float(np.mean([prior.get(t, target).probability for t in layout.ROOM_TYPES]))


def _grow(mask: np.ndarray, grid) -> np.ndarray:
    """A one-cell seed grown to its 3x3 neighbourhood (the pose may sit on a blocked cell)."""
    return ndimage.binary_dilation(mask, structure=np.ones((3, 3), bool)) & grid.navigable
