"""The human-like searcher: a demonstrator that searches the way Habitat-Web's people did.

Habitat-Web (Ramrakhya et al., 2022) collected ObjectNav demonstrations from people and found
that they *search* rather than beeline: they look around in place first, peek into rooms, check
corners, guess which room holds the target from common sense, walk to the target once they see
it and stop beside it. Their SPL was 42.5% at 93.7% success (paper Table II, "Humans").

This demonstrator has no knowledge of where the target is. It sees only its frame (depth and
the objects visible in it) and knows its own pose; from these it keeps its own map
(clcot_kit.egomap). Each step it:

1. plays any queued macro: the opening look-around (12 turns), a look-around on entering a new
   room, a hesitation (a glance aside and back, or down and up);
2. notices a visible target instance (each frame it shows, with `notice_probability`) and then
   walks to a spot beside it, turns to face it, tilts to see it, and stops;
3. otherwise explores: among the frontiers of its map (seen floor next to unseen floor) it picks
   the one with the lowest `path length - semantic_weight * P(target | room type)`, where the
   room type is known once a glimpse of its floor was seen (the layout prior, data/, stands in for
   a person's common sense), plus a fixed per-room error (`guess_noise`: wrong beliefs about
   rooms) and, now and then (`detour_rate`), a random choice;
4. gives up when nothing is left to explore (it stops where it is: a failure).

Imperfection is seeded per episode (the seed and the episode id) and tuned in `SearcherConfig`.
`wrong_stop_rate` makes it take a look-alike (a stool for a chair, a counter for a table) for the
target now and then, and stop there. The defaults are calibrated on validation episodes to the
paper's human row (notebook 02 and benchmarks/RESULTS.md report what we measured).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from clcot_kit import layout
from clcot_kit.egomap import EgoMap
from clcot_kit.env import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from clcot_kit.episodes import EpisodeRecord
from clcot_kit.steering import descend, face

# Look-alikes a person might take for the target at a glance (wrong stops).
LOOK_ALIKES = {
    "chair": ("stool", "seating"),
    "stool": ("chair", "seating"),
    "seating": ("sofa", "chair"),
    "sofa": ("seating", "bed"),
    "table": ("counter", "cabinet"),
    "counter": ("table", "cabinet"),
    "cabinet": ("chest_of_drawers", "counter"),
    "chest_of_drawers": ("cabinet",),
    "bed": ("sofa",),
    "picture": ("tv_monitor",),
    "tv_monitor": ("picture",),
    "cushion": ("towel", "clothes"),
    "towel": ("clothes", "cushion"),
    "clothes": ("towel",),
    "bathtub": ("shower",),
    "shower": ("bathtub",),
    "sink": ("counter",),
    "toilet": ("sink",),
    "plant": ("gym_equipment",),
    "fireplace": ("cabinet",),
    "gym_equipment": ("stool",),
}


@dataclass(frozen=True)
class SearcherConfig:
    """Behaviour and imperfection of the human-like searcher (seeded per episode)."""

    look_around_probability: float = 0.9
    """Chance of an opening panorama (12 turns in place); Habitat-Web saw most people do it."""
    room_look_probability: float = 0.3
    """Chance, on entering a room for the first time, of walking to its middle and looking
    around (checking the room)."""
    semantic_weight: float = 1.0
    """Metres of extra walking a person accepts per unit of P(target | room type): how strongly
    common sense steers the search. 0 gives plain nearest-frontier exploration."""
    guess_noise: float = 5.0
    """Std (metres) of a fixed per-room error on frontier scores: wrong guesses about rooms."""
    detour_rate: float = 0.5
    """Chance that a new exploration goal is a random frontier (detours, curiosity)."""
    switch_margin: float = 1.0
    """A new frontier must score this many metres better to abandon the current one (people
    commit to a direction instead of dithering)."""
    hesitation_rate: float = 0.01
    """Chance per exploring step of a hesitation: a glance aside and back, or down and up."""
    slow_rate: float = 0.02
    """Chance per episode of a slow, hesitant searcher (a hesitation on half the steps): some
    crowd workers dawdle, which is where the raw set's episodes over 500 steps come from."""
    notice_probability: float = 0.8
    """Chance per frame that a visible target is noticed."""
    notice_fraction: float = 0.002
    """Smallest share of the frame a target must cover to be noticed at all."""
    notice_distance: float = 1.0
    """Metres within which a visible target is noticed with `notice_probability`; beyond, the
    chance falls with the square of the distance (a far object is a few pixels), so people walk
    closer before they are sure."""
    wander_rate: float = 0.15
    """Chance per exploring step of an aimless step: a turn to a random side and a step forward."""
    wrong_stop_rate: float = 0.02
    """Chance per episode of taking a look-alike for the target (and stopping beside it)."""
    recall_after: int = 80
    """Steps after glimpsing a target without noticing it at which the searcher goes back to it
    ("wasn't there a towel in that room?")."""
    replan_every: int = 8
    """Steps between re-scoring the frontiers (the map grows as the searcher walks)."""
    give_up_rechecks: int = 2
    """Look-arounds tried once nothing is left to explore, before giving up and stopping."""
    max_goal_actions: int = 8
    """Turns and tilts tried beside the target before stopping anyway."""
    min_frontier_cells: int = 8
    """Frontier clusters of fewer cells (5 cm) are ignored: gaps between far rays, not openings
    (a doorway's frontier has ~11 cells)."""


class HumanLikeSearcher:
    """Searches without knowing where the target is; see the module docstring."""

    name = "human_like"

    def __init__(self, config: SearcherConfig | None = None, seed: int = 0) -> None:
        self.config = config or SearcherConfig()
        self.seed = int(seed)

    def config_dict(self) -> dict:
        return asdict(self.config)

    # ---- episode ------------------------------------------------------------------------------
    def reset(self, episode: EpisodeRecord, env) -> None:
        """Start an episode; `env` is read only for the frame, the pose and the scene's looks."""
        cfg, preset = self.config, env.preset
        self.env, self.target = env, episode.object_category
        self.rng = np.random.default_rng([self.seed, *episode.episode_id.encode()])
        world = env.world
        self.map = EgoMap(
            world.scene, world.navgrid, preset.camera.camera_height, preset.camera.hfov,
            preset.camera.width,
        )  # fmt: skip
        self.queue: deque[int] = deque()
        self.full_turn = round(360 / preset.agent.turn_angle)  # turns in a look-around
        if self.rng.random() < cfg.look_around_probability:
            self.queue.extend([TURN_LEFT] * self.full_turn)
        self.confused = self.rng.random() < cfg.wrong_stop_rate
        self.hesitation = 0.5 if self.rng.random() < cfg.slow_rate else cfg.hesitation_rate
        self.goal_instance: int | None = None
        self.given_up: set[int] = set()
        self.frontier_goal: np.ndarray | None = None  # (H, W) bool cells of the current frontier
        self.frontier_score = math.inf
        self.field: np.ndarray | None = None
        self.since_plan = 0
        self.rechecks = self.goal_actions = 0
        self.rooms_entered: set[int] = set()
        self.room_visit: np.ndarray | None = None  # field to the middle of a room being checked
        self.glimpsed: dict[int, int] = {}  # target instance -> step it was first in view
        self.pending: set[int] = set()  # targets seen with no seen way to them yet
        self.small_frontiers = False  # True once ordinary frontiers ran out
        self.steps = 0
        self.room_noise: dict[int, float] = {}
        self.visited = np.zeros(world.navgrid.shape, bool)  # (H, W) frontier spots already reached
        self.frontier_room = -1

    def act(self, obs: dict, info: dict) -> int:
        env = self.env
        self.steps += 1
        self._recall()
        self._retry_pending()
        self.map.update(env.frame, env.pose)
        self._notice()
        if self.queue:
            return self.queue.popleft()
        if self.goal_instance is not None:
            return self._approach()
        self._maybe_look_around_room()
        if self.queue:
            return self.queue.popleft()
        if self.rng.random() < self.hesitation:
            self.queue.extend(
                [TURN_RIGHT, TURN_LEFT] if self.rng.random() < 0.5 else [LOOK_DOWN, LOOK_UP]
            )
            return self.queue.popleft()
        if self.rng.random() < self.config.wander_rate:
            turn = TURN_LEFT if self.rng.random() < 0.5 else TURN_RIGHT
            self.queue.extend([turn] * int(self.rng.integers(0, 3)) + [MOVE_FORWARD])
            return self.queue.popleft()
        return self._explore()

    # ---- noticing the target --------------------------------------------------------------------
    def _notice(self) -> None:
        if self.goal_instance is not None:
            return
        cfg, frame = self.config, self.env.frame
        ids, counts = np.unique(frame.instance, return_counts=True)
        wanted = {self.target}
        if self.confused:
            wanted |= set(LOOK_ALIKES.get(self.target, ()))
        boxes = self.env.world.scene.boxes
        for iid, n in zip(ids.tolist(), counts.tolist(), strict=True):
            if iid == 0 or iid in self.given_up or boxes[iid - 1].category not in wanted:
                continue
            share = n / frame.instance.size
            box = boxes[iid - 1]
            distance = max(box.distance_to(*self.env.pose[:2]), 1e-6)
            chance = cfg.notice_probability * min(1.0, (cfg.notice_distance / distance) ** 2)
            if self.rechecks:  # nothing left to explore: now it looks hard at everything
                chance = 1.0
            if share < cfg.notice_fraction:
                continue
            self.glimpsed.setdefault(iid, self.steps)
            recalled = self.steps - self.glimpsed[iid] >= cfg.recall_after
            if recalled or self.rng.random() < chance:
                self.goal_instance, self.field, self.goal_actions = iid, None, 0
                return

    def _recall(self) -> None:
        """Go back to a target glimpsed `recall_after` steps ago and not noticed since."""
        if self.goal_instance is not None:
            return
        for iid, step in self.glimpsed.items():
            recall = self.steps - step >= self.config.recall_after
            if recall and iid not in self.given_up and iid not in self.pending:
                self.goal_instance, self.field, self.goal_actions = iid, None, 0
                return

    def _approach(self) -> int:
        env = self.env
        box = env.world.scene.boxes[self.goal_instance - 1]
        x, y = env.pose[:2]
        edge = box.distance_to(x, y) - env.preset.agent.radius
        if self.field is None:
            self.field = self._instance_field(box)
            if self.field is None:  # no seen way to it yet: explore towards it, retry later
                self.pending.add(self.goal_instance)
                self.goal_instance = None
                return self._explore()
        if edge < env.preset.task.success_distance - 0.02:
            return self._finish_at(box)
        action = self._descend(self.field)
        return self._finish_at(box) if action is None else action

    def _retry_pending(self) -> None:
        """Targets seen with no seen floor leading to them: every few steps, look again."""
        if not self.pending or self.goal_instance is not None:
            return
        if self.steps % self.config.replan_every:
            return
        for iid in sorted(self.pending):
            field = self._instance_field(self.env.world.scene.boxes[iid - 1])
            if field is not None:
                self.pending.discard(iid)
                self.goal_instance, self.field, self.goal_actions = iid, field, 0
                return

    def _instance_field(self, box) -> np.ndarray | None:
        """Distance field to the spots beside one instance through seen floor only (plus those
        spots: the object is in view, so is the floor at its foot, give or take its shadow);
        None while no seen floor leads there."""
        env = self.env
        reach = env.preset.agent.radius + env.preset.task.success_distance - 0.05
        grid = env.world.navgrid
        goal = grid.view_cells((box.x0, box.y0, box.x1, box.y1), reach)
        if not goal.any():
            return None
        seen_grid = grid.restricted(self.map.seen | goal)
        field = seen_grid.distance_field(goal)
        return field if math.isfinite(seen_grid.distance_at(field, *env.pose[:2])) else None

    def _finish_at(self, box) -> int:
        env, cfg = self.env, self.config
        self.goal_actions += 1
        visible = float((env.frame.instance == box.box_id + 1).mean())
        if (
            visible >= env.preset.task.min_visible_fraction
            or self.goal_actions > cfg.max_goal_actions
        ):
            return STOP
        return face(env.pose, box, env.preset)

    # ---- exploring ------------------------------------------------------------------------------
    def _maybe_look_around_room(self) -> None:
        if abs(self.env.pose[3]) > 1e-6:
            self.queue.append(LOOK_DOWN if self.env.pose[3] > 0 else LOOK_UP)
            return
        if self.room_visit is not None:
            self._walk_to_room_middle()
            return
        row, col = self.env.world.navgrid.world_to_cell(*self.env.pose[:2])
        room = int(self.map.room_raster[row, col])
        if room < 0 or room in self.rooms_entered:
            return
        first = not self.rooms_entered
        self.rooms_entered.add(room)
        if not first and self.rng.random() < self.config.room_look_probability:
            self.room_visit = self._room_middle_field(room)
            self._walk_to_room_middle()

    def _room_middle_field(self, room: int) -> np.ndarray | None:
        """Distance field to the seen walkable cells within 0.6 m of the middle of the room's
        seen floor (the searcher knows only the part it has seen)."""
        grid = self.env.world.navgrid
        walk = self.map.walkable()
        rows, cols = np.nonzero(walk & (self.map.room_raster == room))
        if rows.size == 0:
            return None
        cx, cy = grid.cell_to_world(float(rows.mean()), float(cols.mean()))
        xs, ys = grid.cell_centres()
        near = (np.abs(xs - cx)[None, :] < 0.6) & (np.abs(ys - cy)[:, None] < 0.6) & walk
        if not near.any():
            return None
        return grid.restricted(walk).distance_field(near)

    def _walk_to_room_middle(self) -> None:
        action = None
        if self.room_visit is not None:
            action = self._descend(self.room_visit)
        if action is not None:
            self.queue.append(action)
            return
        if self.room_visit is not None:  # arrived (or cannot get closer): look around
            self.queue.extend([TURN_LEFT] * self.full_turn)
        self.room_visit = None

    def _explore(self) -> int:
        self.since_plan += 1
        if self.field is None or self.since_plan >= self.config.replan_every:
            self._choose_frontier()
        for _ in range(2):
            if self.field is None:
                break
            action = self._descend(self.field)
            if action is not None:
                return action
            # Reached the frontier (or cannot get closer): strike the spot off and pick another.
            self._mark_visited()
            self._choose_frontier(force=True)
        return self._nothing_left()

    def _mark_visited(self) -> None:
        grid = self.env.world.navgrid
        xs, ys = grid.cell_centres()
        x, y = self.env.pose[:2]
        near_x, near_y = np.abs(xs - x) < 0.6, np.abs(ys - y) < 0.6
        self.visited[np.ix_(near_y, near_x)] = True

    def _nothing_left(self) -> int:
        """No frontier left. Like a person: go back to a target glimpsed earlier, else walk into
        a room only looked into so far, else look around again; in the end, give up."""
        remembered = [
            iid
            for iid, (category, _) in self.map.objects.items()
            if category == self.target and iid not in self.given_up and iid not in self.pending
        ]
        if remembered:
            self.goal_instance, self.field, self.goal_actions = remembered[0], None, 0
            return self._approach()
        room = self._room_to_check()
        if room is not None:
            self.rooms_entered.add(room)  # checked once, not again
            self.room_visit = self._room_middle_field(room)
            if self.room_visit is not None:
                self._walk_to_room_middle()
                return self.queue.popleft()
        if self.config.min_frontier_cells > 1 and not self.small_frontiers:
            # a door seen edge-on leaves only a sliver of frontier: try slivers before giving up
            self.small_frontiers = True
            self._choose_frontier(force=True)
            if self.field is not None:
                return self._explore()
        if self.rechecks < self.config.give_up_rechecks:
            self.rechecks += 1
            self.queue.extend([TURN_LEFT] * (self.full_turn - 1))
            return TURN_LEFT
        return STOP  # give up where it stands

    def _room_to_check(self) -> int | None:
        """The most promising room seen from outside but never entered."""
        rooms = sorted(self.map.rooms_seen - self.rooms_entered)
        if not rooms:
            return None
        return max(rooms, key=lambda r: self._room_value(r) - 0.1 * self.room_noise.get(r, 0.0))

    def _choose_frontier(self, force: bool = False) -> None:
        cfg = self.config
        self.since_plan = 0
        frontiers = [
            f
            for f in self.map.frontiers(1 if self.small_frontiers else cfg.min_frontier_cells)
            if not self.visited[f.cells[:, 0], f.cells[:, 1]].all()
        ]
        if not frontiers:
            self.field, self.frontier_goal = None, None
            return
        grid = self.env.world.navgrid.restricted(self.map.walkable())
        here = np.zeros(grid.shape, bool)
        here[grid.world_to_cell(*self.env.pose[:2])] = True
        from_here = grid.distance_field(_grow(here, grid))
        costs = np.array([self._score(f, from_here) for f in frontiers])
        if not np.isfinite(costs).any():
            self.field, self.frontier_goal = None, None
            return
        best = int(np.argmin(costs))
        if self.rng.random() < cfg.detour_rate:
            best = int(self.rng.choice(np.flatnonzero(np.isfinite(costs))))
        current = self._current_score(from_here)
        if not force and self.field is not None and costs[best] > current - cfg.switch_margin:
            return  # keep walking to the frontier already chosen
        goal = np.zeros(grid.shape, bool)
        goal[frontiers[best].cells[:, 0], frontiers[best].cells[:, 1]] = True
        self.frontier_room = frontiers[best].room_id
        self.frontier_goal, self.field = goal, grid.distance_field(goal)

    def _score(self, frontier, from_here: np.ndarray) -> float:
        path = float(from_here[frontier.cells[:, 0], frontier.cells[:, 1]].min())
        if self.pending:  # a target in sight: the frontier that leads towards it
            fx, fy = frontier.centre
            boxes = self.env.world.scene.boxes
            gap = min(math.hypot(fx - boxes[i - 1].center[0], fy - boxes[i - 1].center[1])
                      for i in sorted(self.pending))  # fmt: skip
            return path + 2.0 * gap
        return self._room_score(path, frontier.room_id)

    def _room_score(self, path: float, room: int) -> float:
        cfg = self.config
        if room not in self.room_noise:
            self.room_noise[room] = float(self.rng.normal(0.0, cfg.guess_noise))
        return path - cfg.semantic_weight * self._room_value(room) + self.room_noise[room]

    def _current_score(self, from_here: np.ndarray) -> float:
        if self.frontier_goal is None:
            return math.inf
        still = self.frontier_goal & self.map.walkable()
        if not still.any():
            return math.inf
        return self._room_score(float(from_here[still].min()), self.frontier_room)

    def _room_value(self, room: int) -> float:
        """P(target | room type) when the room's type has been glimpsed, else the average."""
        if room in self.map.rooms_seen:
            room_type = self.env.world.scene.rooms[room].room_type
            return layout.OBJECT_PRIOR.get(room_type, self.target).probability
        types = list(layout.ROOM_TYPES)
        return float(np.mean([layout.OBJECT_PRIOR.get(t, self.target).probability for t in types]))

    def _descend(self, field: np.ndarray) -> int | None:
        """One step down `field` with this preset's step and turn (clcot_kit.steering)."""
        world, agent = self.env.world, self.env.preset.agent
        return descend(
            world.navgrid, world.physics, field, self.env.pose,
            agent.forward_step, math.radians(agent.turn_angle),
        )  # fmt: skip


def _grow(mask: np.ndarray, grid) -> np.ndarray:
    """A one-cell seed grown to its 3x3 neighbourhood (the pose may sit on a blocked cell)."""
    from scipy import ndimage

    return ndimage.binary_dilation(mask, structure=np.ones((3, 3), bool)) & grid.navigable
