"""The human-like searcher: a demonstrator that searches the way Habitat-Web's people did.

Habitat-Web (Ramrakhya et al., 2022) collected ObjectNav demonstrations from people and found
that they *search* rather than beeline: they look around in place first, peek into rooms, check
corners, guess which room holds the target from common sense, walk to the target once they see
it and stop beside it. Their SR and SPL are the paper's Table III "Humans" row, which
`demos/raw/demonstrators.md` prints beside the searcher's.

This demonstrator has no knowledge of where the target is. It sees only its frame (depth and
the objects visible in it) and knows its own pose; from these it keeps its own map
(clcot_kit.demos.egomap). Each step it first plays any queued **macro**: the opening look-around
(a full turn), a look-around on entering a new room, a hesitation (a glance aside and back, or
down and up), an aimless step. Otherwise it acts by its **mode** (`Mode`):

- `EXPLORE`: walk to the frontier chosen by clcot_kit.demos.frontier_choice (path length traded
  against P(target | room type) from the layout prior, plus seeded wrong beliefs and detours);
  on entering a room for the first time, maybe switch to `CHECK_ROOM`;
- `CHECK_ROOM`: walk to the middle of the room's seen floor, look around there, explore on;
- `APPROACH`: a visible target was noticed (each frame it shows, with `notice_probability`), or
  recalled (glimpsed `recall_after` steps ago), or remembered once nothing is left: walk to a
  spot beside it, turn to face it, tilt to see it, and stop. With no seen way to it yet, the
  target waits as *pending* (exploring then heads towards it) and the previous mode resumes.

When nothing is left to explore it goes back to a target it remembers, else checks a room only
looked into so far, else tries the narrow frontiers (a door seen edge-on), else looks around
again (`give_up_rechecks`); in the end it gives up and stops where it is (a failure).

Imperfection is seeded per episode (the seed and the episode id) and tuned in `SearcherConfig`
(`Preset.searcher`). `wrong_stop_rate` makes it take a look-alike (a stool for a chair, a
counter for a table) for the target now and then, and stop there. The defaults are calibrated
on validation episodes to the paper's human row (notebook 02 and benchmarks/RESULTS.md report
what we measured).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict
from enum import Enum

import numpy as np

from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.config import goal_reach
from clcot_kit.core.config_demos import SearcherConfig
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.egomap import EgoMap
from clcot_kit.demos.frontier_choice import FrontierChooser
from clcot_kit.demos.steering import descend, face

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


class Mode(Enum):
    """What the searcher does when no macro is queued (see the module docstring)."""

    EXPLORE = "explore"
    """Walking to the chosen frontier of its map."""
    CHECK_ROOM = "check_room"
    """Walking to the middle of a room's seen floor, to look around there."""
    APPROACH = "approach"
    """Walking to a noticed target, facing it and stopping beside it."""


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
            preset.camera.width, preset.camera.max_depth,
        )  # fmt: skip
        self.frontiers = FrontierChooser(cfg, self.rng, self.map, env, self.target)
        self.reach = goal_reach(preset.agent, preset.task)
        self.queue: deque[int] = deque()  # the macro being played
        self.full_turn = round(360 / preset.agent.turn_angle)  # turns in a look-around
        if self.rng.random() < cfg.look_around_probability:
            self.queue.extend([TURN_LEFT] * self.full_turn)
        self.confused = self.rng.random() < cfg.wrong_stop_rate  # takes look-alikes for it
        slow = self.rng.random() < cfg.slow_rate
        self.hesitation_rate = cfg.slow_hesitation_rate if slow else cfg.hesitation_rate
        self.mode = Mode.EXPLORE
        self.target_instance: int | None = None  # APPROACH: the instance walked to
        self.approach_field: np.ndarray | None = None  # APPROACH: distance field to beside it
        self.goal_actions = 0  # APPROACH: turns and tilts made beside it
        self.room_check: np.ndarray | None = None  # CHECK_ROOM: field to the room's middle
        self.rooms_entered: set[int] = set()
        self.glimpsed: dict[int, int] = {}  # target instance -> step it was first in view
        self.pending: set[int] = set()  # targets seen with no seen way to them yet
        self.steps = 0
        self.since_plan = 0  # steps since the frontiers were last scored
        self.rechecks = 0  # look-arounds made since nothing was left to explore

    def act(self, obs: dict, info: dict) -> int:
        env = self.env
        self.steps += 1
        self._recall()
        self._retry_pending()
        self.map.update(env.frame, env.pose)
        self._notice()
        if self.queue:
            return self.queue.popleft()
        if self.mode is Mode.APPROACH:
            return self._approach()
        pitch = env.pose[3]
        if abs(pitch) > 1e-6:  # level the camera before walking on
            return LOOK_DOWN if pitch > 0 else LOOK_UP
        if self.mode is Mode.CHECK_ROOM:
            return self._check_room()
        room = self._room_entered_to_check()
        if room is not None and self._start_room_check(room):
            return self._check_room()
        return self._exploring_step()

    def _exploring_step(self) -> int:
        """A hesitation, an aimless step (both queued as macros) or a step of exploring."""
        cfg, rng = self.config, self.rng
        if rng.random() < self.hesitation_rate:
            aside = rng.random() < cfg.glance_aside_share
            self.queue.extend([TURN_RIGHT, TURN_LEFT] if aside else [LOOK_DOWN, LOOK_UP])
            return self.queue.popleft()
        if rng.random() < cfg.wander_rate:
            turn = TURN_LEFT if rng.random() < 0.5 else TURN_RIGHT  # either side alike
            turns = int(rng.integers(0, cfg.wander_max_turns + 1))
            self.queue.extend([turn] * turns + [MOVE_FORWARD])
            return self.queue.popleft()
        return self._explore()

    # ---- noticing the target --------------------------------------------------------------------
    def _start_approach(self, instance: int, field: np.ndarray | None = None) -> None:
        """Walk to target `instance` from now on; `field` is the distance field to beside it
        when already known (else the approach computes it, or finds no seen way)."""
        self.mode = Mode.APPROACH
        self.target_instance, self.approach_field, self.goal_actions = instance, field, 0

    def _notice(self) -> None:
        if self.mode is Mode.APPROACH:
            return
        cfg, frame = self.config, self.env.frame
        ids, counts = np.unique(frame.instance, return_counts=True)
        wanted = {self.target}
        if self.confused:
            wanted |= set(LOOK_ALIKES.get(self.target, ()))
        boxes = self.env.world.scene.boxes
        for iid, n in zip(ids.tolist(), counts.tolist(), strict=True):
            # a pending target has no seen way to it yet: _retry_pending looks again, so
            # noticing it anew would only abandon the walk towards it, step after step
            if iid == 0 or iid in self.pending or boxes[iid - 1].category not in wanted:
                continue
            if n / frame.instance.size < cfg.notice_fraction:
                continue
            distance = max(boxes[iid - 1].distance_to(*self.env.pose[:2]), 1e-6)
            chance = cfg.notice_probability * min(1.0, (cfg.notice_distance / distance) ** 2)
            if self.rechecks:  # nothing left to explore: now it looks hard at everything
                chance = cfg.recheck_notice_probability
            self.glimpsed.setdefault(iid, self.steps)
            recalled = self.steps - self.glimpsed[iid] >= cfg.recall_after
            if recalled or self.rng.random() < chance:
                self._start_approach(iid)
                return

    def _recall(self) -> None:
        """Go back to a target glimpsed `recall_after` steps ago and not noticed since."""
        if self.mode is Mode.APPROACH:
            return
        for iid, step in self.glimpsed.items():
            if self.steps - step >= self.config.recall_after and iid not in self.pending:
                self._start_approach(iid)
                return

    def _retry_pending(self) -> None:
        """Targets seen with no seen floor leading to them: every few steps, look again."""
        if not self.pending or self.mode is Mode.APPROACH:
            return
        if self.steps % self.config.replan_every:
            return
        for iid in sorted(self.pending):
            field = self._instance_field(self.env.world.scene.boxes[iid - 1])
            if field is not None:
                self.pending.discard(iid)
                self._start_approach(iid, field)
                return

    # ---- approaching it -------------------------------------------------------------------------
    def _approach(self) -> int:
        env = self.env
        box = env.world.scene.boxes[self.target_instance - 1]
        if self.approach_field is None:
            self.approach_field = self._instance_field(box)
            if self.approach_field is None:  # no seen way to it yet: explore towards it
                self.pending.add(self.target_instance)
                self.target_instance = None
                if self.room_check is not None:  # resume the room check it interrupted
                    self.mode = Mode.CHECK_ROOM
                    return self._check_room()
                self.mode = Mode.EXPLORE
                return self._explore(replan=True)
        if box.distance_to(*env.pose[:2]) < self.reach - self.config.stop_margin:
            return self._finish_at(box)
        action = self._descend(self.approach_field)
        return self._finish_at(box) if action is None else action

    def _instance_field(self, box) -> np.ndarray | None:
        """Distance field to the spots beside one instance through seen floor only
        (`EgoMap.approach_field`); None while no seen floor leads there."""
        reach = self.reach - self.config.approach_margin
        return self.map.approach_field(box, reach, self.env.pose[:2])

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

    # ---- checking rooms -------------------------------------------------------------------------
    def _room_entered_to_check(self) -> int | None:
        """The room just entered for the first time, if the searcher decides to check it (never
        the room it starts in)."""
        row, col = self.env.world.navgrid.world_to_cell(*self.env.pose[:2])
        room = int(self.map.room_raster[row, col])
        if room < 0 or room in self.rooms_entered:
            return None
        first = not self.rooms_entered
        self.rooms_entered.add(room)
        if first or self.rng.random() >= self.config.room_look_probability:
            return None
        return room

    def _start_room_check(self, room: int) -> bool:
        """Switch to CHECK_ROOM for `room`; False (and no check) if no seen floor of it is
        reachable near its middle."""
        self.room_check = self._room_middle_field(room)
        if self.room_check is None:
            self.mode = Mode.EXPLORE
            return False
        self.mode = Mode.CHECK_ROOM
        return True

    def _room_middle_field(self, room: int) -> np.ndarray | None:
        """Distance field to the seen walkable cells near the middle of the room's seen floor
        (`room_middle_half_size`; the searcher knows only the part it has seen)."""
        grid, half = self.env.world.navgrid, self.config.room_middle_half_size
        walk = self.map.walkable()
        rows, cols = np.nonzero(walk & (self.map.room_raster == room))
        if rows.size == 0:
            return None
        cx, cy = grid.cell_to_world(float(rows.mean()), float(cols.mean()))
        xs, ys = grid.cell_centres()
        near = (np.abs(xs - cx)[None, :] < half) & (np.abs(ys - cy)[:, None] < half) & walk
        if not near.any():
            return None
        return grid.restricted(walk).distance_field(near)

    def _check_room(self) -> int:
        """A step towards the room's middle; there (or no closer), a look-around, then explore."""
        action = self._descend(self.room_check)
        if action is not None:
            return action
        self.room_check, self.mode = None, Mode.EXPLORE
        self.queue.extend([TURN_LEFT] * self.full_turn)
        return self.queue.popleft()

    # ---- exploring ------------------------------------------------------------------------------
    def _choose_frontier(self, force: bool = False) -> None:
        self.since_plan = 0
        self.frontiers.choose(self.pending, force)

    def _explore(self, replan: bool = False) -> int:
        """A step towards the chosen frontier, re-choosing every `replan_every` steps, when
        `replan` (the search resumes after an approach) or when the frontier is reached."""
        self.since_plan += 1
        if replan or self.frontiers.chosen is None or self.since_plan >= self.config.replan_every:
            self._choose_frontier(force=replan)
        for _ in range(self.config.frontier_tries):
            if self.frontiers.chosen is None:
                break
            action = self._descend(self.frontiers.chosen.field)
            if action is not None:
                return action
            # Reached the frontier (or cannot get closer): strike the spot off and pick another.
            self.frontiers.mark_visited()
            self._choose_frontier(force=True)
        return self._nothing_left()

    def _nothing_left(self) -> int:
        """No frontier left. Like a person: go back to a target glimpsed earlier, else walk into
        a room only looked into so far, else look around again; in the end, give up."""
        cfg = self.config
        remembered = [
            iid
            for iid, (category, _) in self.map.objects.items()
            if category == self.target and iid not in self.pending
        ]
        if remembered:
            self._start_approach(remembered[0])
            return self._approach()
        room = self.frontiers.room_to_check(self.rooms_entered)
        if room is not None:
            self.rooms_entered.add(room)  # checked once, not again
            if self._start_room_check(room):
                return self._check_room()
        if cfg.min_frontier_cells > 1 and not self.frontiers.slivers:
            # a door seen edge-on leaves only a sliver of frontier: try slivers before giving up
            self.frontiers.slivers = True
            self._choose_frontier(force=True)
            if self.frontiers.chosen is not None:
                return self._explore()
        if self.rechecks < cfg.give_up_rechecks:
            self.rechecks += 1
            self.queue.extend([TURN_LEFT] * (self.full_turn - 1))
            return TURN_LEFT
        return STOP  # give up where it stands

    def _descend(self, field: np.ndarray) -> int | None:
        """One step down `field` with this preset's step and turn (clcot_kit.demos.steering)."""
        world, agent = self.env.world, self.env.preset.agent
        return descend(
            world.navgrid, world.physics, field, self.env.pose,
            agent.forward_step, math.radians(agent.turn_angle),
        )  # fmt: skip
