"""The frontier explorer: a classic systematic search, with or without a layout prior.

Where the human-like searcher (clcot_kit.demos.searcher) stands in for people, this agent stands
in for the modular baselines: it has perfect recognition (like the searcher it reads the
renderer's instance map, so a target covering `notice_fraction` of the frame is recognised at
once) and none of the human imperfections (no detours, hesitations, wrong stops). It builds the
same egocentric map (clcot_kit.demos.egomap), and each step it

1. plays the opening look-around (a full turn), if configured;
2. walks to a recognised target through seen floor, faces it and stops beside it (a target in
   sight with no seen way to it makes the frontiers nearest it win instead);
3. otherwise walks to a frontier, re-chosen every `replan_every` steps or once reached:
   - `prior="none"`: the nearest frontier (Yamauchi 1997);
   - `prior="layout"`: the lowest `path + semantic_weight * (1 - P(target | room type))`, the
     room type known once its floor was glimpsed (as in clcot_kit.demos.frontier_choice); a
     frontier of the hallway, or of no room, leads to rooms not seen yet and takes the prior's
     average over room types.
4. with no frontier left, it looks around again (`give_up_rechecks` times: a fresh view may show
   new frontiers), then stops where it is (a failure).

The interface is the demonstrators' (`reset(episode, env)`, `act(obs, info)`), and `reset(episode)`
also works when the env was given to the constructor, as `clcot_kit.sim.agents.run_episodes` calls
it. It draws no random numbers: an episode's actions depend only on the episode.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict

import numpy as np

from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, STOP, TURN_LEFT
from clcot_kit.core.config import HALLWAY, goal_reach
from clcot_kit.core.config_demos import ExplorerConfig
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.egomap import EgoMap, Frontier
from clcot_kit.demos.frontier_choice import target_probability
from clcot_kit.demos.steering import descend, face, follow_path

STUCK_DISTANCE = 0.3  # m: a greedy step stuck this far from its goal is stuck, not arrived
ESCAPE_STEPS = 6  # steps along the grid's path after getting stuck (the oracle's escape_steps)


class FrontierExplorer:
    """Frontier-based exploration with perfect recognition; see the module docstring."""

    def __init__(self, config: ExplorerConfig | None = None, env=None) -> None:
        self.config = config or ExplorerConfig()
        self.env = env
        self.name = f"explorer_{self.config.prior}"

    def config_dict(self) -> dict:
        return asdict(self.config)

    def reset(self, episode: EpisodeRecord, env=None) -> None:
        """Start an episode; `env` (or the constructor's) is read for the frame and the pose."""
        self.env = env or self.env
        if self.env is None:
            raise ValueError("FrontierExplorer needs an env: pass it to the constructor or reset")
        preset, world = self.env.preset, self.env.world
        cam = preset.camera
        self.target = episode.object_category
        self.map = EgoMap(
            world.scene, world.navgrid, cam.camera_height, cam.hfov, cam.width, cam.max_depth
        )
        self.reach = goal_reach(preset.agent, preset.task)
        self.turns = round(360 / preset.agent.turn_angle)  # a full turn in place
        look = self.turns if self.config.look_around else 0
        self.queue: deque[int] = deque([TURN_LEFT] * look)
        self.rechecks = 0  # look-arounds made because no frontier was left
        self.escape = 0  # steps left along the grid's path after a stuck greedy step
        self.escaped_from: tuple[int, int] | None = None  # the cell the last escape began in
        self.visited = np.zeros(world.navgrid.shape, bool)  # (H, W) frontier cells struck off
        self.goal_field: np.ndarray | None = None  # the chosen frontier's distance field
        self.target_box = None  # the instance being approached
        self.approach: np.ndarray | None = None  # distance field to beside it
        self.pending: set[int] = set()  # recognised targets with no seen way to them yet
        self.slivers, self.since_plan, self.goal_actions = False, 0, 0

    def act(self, obs: dict, info: dict) -> int:
        env = self.env
        self.map.update(env.frame, env.pose)
        self._recognise()
        if self.queue:
            return self.queue.popleft()
        if self.target_box is not None:
            return self._approach()
        pitch = env.pose[3]
        if abs(pitch) > 1e-6:  # level the camera: the map grows only from level frames
            return LOOK_DOWN if pitch > 0 else LOOK_UP
        return self._explore()

    # ---- the target ---------------------------------------------------------------------------
    def _recognise(self) -> None:
        """Pick the nearest target instance in view (or pending) with a seen way to it."""
        if self.target_box is not None:
            return
        frame, boxes = self.env.frame, self.env.world.scene.boxes
        ids, counts = np.unique(frame.instance, return_counts=True)
        share = counts / frame.instance.size
        seen = {
            int(i)
            for i, s in zip(ids.tolist(), share.tolist(), strict=True)
            if i and s >= self.config.notice_fraction and boxes[i - 1].category == self.target
        }
        x, y = self.env.pose[:2]
        for iid in sorted(seen | self.pending, key=lambda i: boxes[i - 1].distance_to(x, y)):
            field = self.map.approach_field(boxes[iid - 1], self._aim(), (x, y))
            if field is None:
                self.pending.add(iid)
                continue
            self.pending.discard(iid)
            self.target_box, self.approach, self.goal_actions = boxes[iid - 1], field, 0
            return

    def _aim(self) -> float:
        return self.reach - self.config.approach_margin

    def _approach(self) -> int:
        env, box = self.env, self.target_box
        if box.distance_to(*env.pose[:2]) < self.reach - self.config.stop_margin:
            return self._finish()
        action = self._descend(self.approach)
        return self._finish() if action is None else action

    def _finish(self) -> int:
        env, box = self.env, self.target_box
        self.goal_actions += 1
        visible = float((env.frame.instance == box.box_id + 1).mean())
        task = env.preset.task
        if visible >= task.min_visible_fraction or self.goal_actions > self.config.max_goal_actions:
            return STOP
        return face(env.pose, box, env.preset)

    # ---- exploring ----------------------------------------------------------------------------
    def _explore(self) -> int:
        self.since_plan += 1
        if self.goal_field is None or self.since_plan >= self.config.replan_every:
            self._choose()
        for _ in range(2):  # the chosen frontier may turn out reached: strike it off, choose again
            if self.goal_field is None:
                break
            action = self._descend(self.goal_field)
            if action is not None:
                return action
            self._mark_visited()
            self._choose()
        if self.rechecks < self.config.give_up_rechecks:  # a fresh view may show new frontiers
            self.rechecks += 1
            self.queue.extend([TURN_LEFT] * (self.turns - 1))
            return TURN_LEFT
        return STOP  # nothing left to explore: give up where it stands

    def _choose(self) -> None:
        """Set `goal_field` to the best frontier's distance field (None if none is left)."""
        self.since_plan = 0
        self.goal_field = None
        cfg = self.config
        for min_cells in (cfg.min_frontier_cells, 1):
            frontiers = [
                f
                for f in self.map.frontiers(1 if self.slivers else min_cells)
                if not self.visited[f.cells[:, 0], f.cells[:, 1]].all()
            ]
            if frontiers:
                break
            self.slivers = True  # ordinary frontiers ran out: slivers (a door seen edge-on)
        grid = self.env.world.navgrid.restricted(self.map.walkable())
        from_here = grid.distance_field(_here(grid, self.env.pose))
        costs = np.array([self._cost(f, from_here) for f in frontiers])
        if not np.isfinite(costs).any():
            return
        best = frontiers[int(np.argmin(costs))]
        goal = np.zeros(grid.shape, bool)
        goal[best.cells[:, 0], best.cells[:, 1]] = True
        self.goal_field = grid.distance_field(goal)

    def _cost(self, frontier: Frontier, from_here: np.ndarray) -> float:
        path = float(from_here[frontier.cells[:, 0], frontier.cells[:, 1]].min())
        if self.pending:  # a target in sight with no seen way: the opening nearest it
            boxes = self.env.world.scene.boxes
            fx, fy = frontier.centre
            return path + 2.0 * min(boxes[i - 1].distance_to(fx, fy) for i in self.pending)
        if self.config.prior == "none":
            return path
        return path + self.config.semantic_weight * (1.0 - self._value(frontier.room_id))

    def _value(self, room: int) -> float:
        """P(target | room type) of a glimpsed room; the average for the hallway or no room."""
        rooms = self.env.world.scene.rooms
        known = room >= 0 and room in self.map.rooms_seen and rooms[room].room_type != HALLWAY
        return target_probability(rooms[room].room_type if known else None, self.target)

    def _mark_visited(self) -> None:
        grid, half = self.env.world.navgrid, self.config.visited_half_size
        xs, ys = grid.cell_centres()
        x, y = self.env.pose[:2]
        self.visited[np.ix_(np.abs(ys - y) < half, np.abs(xs - x) < half)] = True

    def _descend(self, field: np.ndarray) -> int | None:
        """A step down `field`; when the greedy step is stuck short of the field's bottom (the
        body pressed into a corner the 5 cm grid passes), `ESCAPE_STEPS` steps along the grid's
        shortest path instead, as the oracle does. None once at the bottom."""
        world, agent, pose = self.env.world, self.env.preset.agent, self.env.pose
        step, turn = agent.forward_step, math.radians(agent.turn_angle)
        if self.escape > 0:
            self.escape -= 1
            return follow_path(world.navgrid, world.physics, field, pose, step, turn)
        action = descend(world.navgrid, world.physics, field, pose, step, turn)
        cell = world.navgrid.world_to_cell(*pose[:2])
        stuck = action is None and world.navgrid.distance_at(field, *pose[:2]) > STUCK_DISTANCE
        if stuck and cell != self.escaped_from:  # escape once per spot, then choose again
            self.escape, self.escaped_from = ESCAPE_STEPS, cell
            return follow_path(world.navgrid, world.physics, field, pose, step, turn)
        return action


def _here(grid, pose, window: int = 10) -> np.ndarray:
    """(H, W) bool: the pose's cell and its 3x3 neighbourhood on the grid's navigable floor; when
    none of those is navigable (the body pressed into a corner the 5 cm grid rounds away), the
    nearest navigable cell within `window` cells, so the search goes on from there."""
    mask = np.zeros(grid.shape, bool)
    r, c = grid.world_to_cell(*pose[:2])
    mask[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2] = True
    mask &= grid.navigable
    if mask.any():
        return mask
    r0, c0 = max(r - window, 0), max(c - window, 0)
    near = np.argwhere(grid.navigable[r0 : r + window + 1, c0 : c + window + 1])
    if len(near):
        dr, dc = near[np.argmin(((near - (r - r0, c - c0)) ** 2).sum(axis=1))]
        mask[r0 + dr, c0 + dc] = True
    return mask
