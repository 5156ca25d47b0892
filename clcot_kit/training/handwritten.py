"""A hand-written ObjectNav policy that sees only the observation: the yardstick of issue 12, §0.

Why: a learned policy's SR means little alone. This one uses the same inputs the fine-tuned VLM
gets (`rgb`, `depth`, `gps`, `compass`, `objectgoal`), and no simulator truth: no `env.world`,
no instance map, no distances, and it never reads `info`. What it knows beyond the observation
is world knowledge a person has too: the camera's geometry, the category colours, heights and
sizes of `data/categories.csv`, the room floor colours of `data/rooms.csv` and the layout prior
(`core.layout.OBJECT_PRIOR`).

How, each step:

1. **Map** (`handwritten_map.ObsMap`): depth points between the floor and the body's height are
   obstacles, rays up to them are free floor, floor colours give room types; a forward move that
   did not move the agent (from `gps`) marks a bump ahead. The camera pitch is not observed, so
   the policy tracks it from its own look actions.
2. **Recognise**: `sim.perception.colour_lookup` labels pixels (on frames shrunk to ~64 px: it
   costs ~50 ms there), `instances_from_semantic` makes regions. The lookup cannot tell
   look-alikes apart (every upholstered thing comes out "chair"), so each region is re-voted
   among the categories of its look by the height of its top and bottom and its width, read from
   depth, against categories.csv. Regions taken for the target add evidence to their map cells.
3. **Decide**: a full look-around first; then walk (Dijkstra on the map) to the cells beside the
   best-evidenced target cluster, or else to the frontier whose path length minus
   `prior_weight` times P(target | the frontier's room type) is least. Beside the target: face
   it, tilt towards its height band, and stop if its look fills part of the frame; otherwise
   strike the cluster off and search on. Nothing left to explore: stop.

Deterministic: no random numbers at all.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from clcot_kit.core import layout
from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.config import Preset, get_preset
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.sim import perception
from clcot_kit.training import handwritten_map as hm
from clcot_kit.training.handwritten_map import look_group, region_shape, revote, shrink


@dataclass(frozen=True)
class HandwrittenConfig:
    """The yardstick policy's settings (distances in metres)."""

    cell: float = 0.1
    """Map cell. 10 cm resolves a 0.9 m door for a 0.18 m body and keeps Dijkstra a few ms."""
    map_extent: float = 30.0
    """Half side of the map around the start: more than any house of the presets."""
    floor_tolerance: float = 0.05
    """Points this close to the floor are floor, not obstacles."""
    min_hits: int = 1
    """Depth points in a cell that make it an obstacle (sensors are exact unless noise is on)."""
    inflate: float = 0.2
    """Cells closer than this to an obstacle are closed: the body's radius plus a little."""
    caution: float = 0.35
    """Cells closer than this to an obstacle cost `caution_cost` more: paths keep off walls."""
    caution_cost: float = 3.0
    """Extra cost per metre near obstacles."""
    unknown_cost: float = 0.5
    """Extra cost per metre through unknown cells (walkable: the floor at the feet is unseen)."""
    plan_margin: float = 2.0
    """Planning window: the known cells' bounding box plus this."""
    min_frontier_cells: int = 3
    """Smaller frontier clusters are ignored (specks behind furniture legs)."""
    prior_weight: float = 4.0
    """Metres of path a frontier's P(target | room type) of 1 is worth."""
    keep_bonus: float = 1.0
    """Metres the current frontier is favoured by, so the choice does not flip every step."""
    replan_every: int = 3
    """Steps between Dijkstra runs (each ~30 ms on a house-sized window); a bump replans now."""
    lookahead: float = 0.5
    """The path point steered at is this far ahead."""
    turn_tolerance: float = math.radians(17.0)
    """Heading error below which the agent walks on (just over half the 30° turn)."""
    detect_width: int = 64
    """Frames are shrunk to about this width for the colour lookup (a 128 px frame costs ~3x)."""
    detect_every: int = 2
    """While searching, recognise every this many steps (consecutive views overlap)."""
    min_region_share: float = 0.003
    """A region taken for the target must cover this share of the (shrunk) frame."""
    min_frames: int = 2
    """Frames a target cell must have been seen in before the policy walks to it."""
    min_ratio: float = 0.5
    """...and in at least this share of the recognised frames that had it in view: a look-alike
    re-voted as the target now and then is outvoted by the frames that saw it as something else."""
    max_top_error: float = 0.15
    """A region whose top (or, for raised objects, bottom) is farther than this from every
    candidate's height profile is no candidate at all (a bed's edge coloured like a fireplace)."""
    approach: float = 0.3
    """Centre to nearest target cell at which the policy is beside the target (reach 0.38)."""
    confirm_share: float = 0.008
    """Beside it, pixels of the target's look must cover this share of the frame to stop."""
    ban_radius: float = 0.6
    """A target cluster that fails its close look is struck off within this of the spot."""
    lookup: perception.PerceptionStudyConfig = field(
        default_factory=perception.PerceptionStudyConfig
    )
    """The lookup's own settings (colour distance, lighting gain, region splitting)."""


class HandwrittenPolicy:
    """`reset(episode)` / `act(obs, info)`, like `sim.agents.RandomAgent`; see the module doc."""

    name = "handwritten"

    def __init__(self, preset: str | Preset | None = None, config: HandwrittenConfig | None = None):
        self.preset = preset if isinstance(preset, Preset) else get_preset(preset)
        self.cfg = config or HandwrittenConfig()
        self.turn = math.radians(self.preset.agent.turn_angle)
        self.tilt = math.radians(self.preset.agent.pitch_step)

    def reset(self, episode: EpisodeRecord | None = None) -> None:
        """Forget everything; the episode record is not read (its start is the map's origin)."""
        self.map = hm.ObsMap(self.cfg, self.preset)
        self.queue: deque[int] = deque([TURN_LEFT] * round(2 * math.pi / self.turn))
        self.pitch, self.steps = 0.0, 0
        self.last: tuple[int, tuple[float, float, float]] | None = None
        self.frontier: tuple[int, int] | None = None  # map cell of the chosen frontier
        self.finish: dict | None = None  # beside the target: its point and the actions made
        self.rechecked = False
        self.planned: tuple | None = None  # (step, window, costs, distances, predecessors)
        self.bumped = False
        self.min_frames = self.cfg.min_frames  # lowered to 1 when nothing else is left
        self.look_share = 0.0  # share of the last recognised frame in the target's look
        self.stats = {"bumps": 0, "bans": 0, "detections": 0}

    # ---- the step --------------------------------------------------------------------------------
    def act(self, obs: dict, info: dict | None = None) -> int:
        """The next action from this observation alone (`info` is never read)."""
        gps, compass = obs["gps"], obs["compass"]
        pose = (float(gps[0]), -float(gps[1]), float(compass[0]))  # x forward, y left
        if self.last is None:
            self.target = layout.category_name(int(obs["objectgoal"][0]))
        self._check_bump(pose)
        rgb, depth = obs["rgb"], obs["depth"][..., 0]
        if abs(self.pitch) < 1e-6:
            self.map.update(rgb, depth, pose)
        if self.finish is not None or self.steps % self.cfg.detect_every == 0:
            self._recognise(rgb, depth, pose)
        action = self._decide(pose)
        self.steps += 1
        self.last = (action, pose)
        if action in (LOOK_UP, LOOK_DOWN):
            limit = math.radians(self.preset.agent.max_pitch)
            step = self.tilt if action == LOOK_UP else -self.tilt
            self.pitch = float(np.clip(self.pitch + step, -limit, limit))
        return action

    def _check_bump(self, pose: tuple[float, float, float]) -> None:
        self.bumped = False
        if self.last is None or self.last[0] != MOVE_FORWARD:
            return
        moved = math.hypot(pose[0] - self.last[1][0], pose[1] - self.last[1][1])
        self.bumped = moved < 0.5 * self.preset.agent.forward_step
        if self.bumped:
            self.map.bump(pose)
            self.stats["bumps"] += 1

    def _decide(self, pose: tuple[float, float, float]) -> int:
        if self.finish is not None:
            action = self._finish_step(pose)
            if action is not None:
                return action
        if abs(self.pitch) > 1e-6:
            return LOOK_DOWN if self.pitch > 0 else LOOK_UP
        if self.queue:
            return self.queue.popleft()
        win, cost, dist, pred = self._plan(pose)
        action = self._to_target(pose, win, dist, pred)
        if action is None:
            action = self._explore(pose, win, cost, dist, pred)
        return action if action is not None else self._nothing_left()

    def _plan(self, pose):
        """The planning window, its costs and Dijkstra from the agent, redone every
        `replan_every` steps or after a bump (in between, paths are followed from where the
        agent now is: a few 0.25 m steps change little)."""
        cached = self.planned
        if (
            cached is not None
            and not self.bumped
            and self.steps - cached[0] < self.cfg.replan_every
        ):
            return cached[1:]
        win = self.map.window(pose)
        cost = self.map.costs(win, pose)
        dist, pred = hm.shortest_paths(cost, self.map.local(win, pose))
        self.planned = (self.steps, win, cost, dist, pred)
        return win, cost, dist, pred

    # ---- recognition -----------------------------------------------------------------------------
    def _recognise(self, rgb: np.ndarray, depth: np.ndarray, pose) -> None:
        """Label the frame; add the target's regions to the map's evidence."""
        rgb, depth = shrink(rgb, depth, self.cfg.detect_width)
        self.look_share, target = self._target_pixels(rgb, depth)
        if self.finish is not None or abs(self.pitch) > 1e-6:
            return  # evidence comes from level frames only, as the looks it is compared with
        self.map.count_looks(pose)
        if not target.any():
            return
        x, y, _, _ = hm.project(depth, 0.0, pose, self.preset)
        valid = target & (depth < self.preset.camera.max_depth - 1e-3)
        rows, cols, ok = self.map.cells(x[valid], y[valid])
        r, c = np.unique(np.stack([rows[ok], cols[ok]]), axis=1)
        self.map.evidence[r, c] += 1.0
        self.map.looked[r, c] = np.maximum(self.map.looked[r, c], self.map.evidence[r, c])
        self.stats["detections"] += 1

    def _target_pixels(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[float, np.ndarray]:
        """(share of the frame in the target's look, (h, w) mask of regions re-voted target)."""
        pcfg = self.cfg.lookup
        height = perception.pixel_height(depth, self.pitch, self.preset)
        semantic = perception.colour_lookup(rgb, depth, height, self.preset, pcfg)
        regions, cats = perception.instances_from_semantic(semantic, depth, pcfg)
        group = look_group(self.target)
        in_look = np.isin(semantic, [layout.category_id(c) + 1 for c in group])
        mask = np.zeros(depth.shape, bool)
        for k in range(1, len(cats)):
            region = regions == k
            label = layout.category_name(int(cats[k]) - 1)
            if label not in group or region.mean() < self.cfg.min_region_share:
                continue
            shape = region_shape(region, depth, height, self.preset)
            if revote(label, shape, self.cfg.max_top_error) == self.target:
                mask |= region
        return float(in_look.mean()), mask

    # ---- going to the target ---------------------------------------------------------------------
    def _target_cells(self) -> np.ndarray:
        m = self.map
        seen_often = m.evidence >= self.cfg.min_ratio * m.looked
        return (m.evidence >= self.min_frames) & seen_often & ~m.banned

    def _to_target(self, pose, win, dist, pred) -> int | None:
        """Walk to the nearest spot beside a well-seen target, or start the close look there."""
        cells = self._target_cells()[win]
        if not cells.any():
            return None
        r, c = np.nonzero(cells)
        points = np.stack(self.map.centre(r + win[0].start, c + win[1].start), axis=1)
        gap = np.hypot(points[:, 0] - pose[0], points[:, 1] - pose[1])
        if gap.min() <= self.cfg.approach:
            self.finish = {"point": tuple(points[gap.argmin()]), "actions": 0}
            return self._finish_step(pose)
        near = ndimage.distance_transform_edt(~cells) * self.cfg.cell <= self.cfg.approach
        goal = np.where(near & np.isfinite(dist), dist, np.inf)
        if not np.isfinite(goal).any():
            return None  # no known way there yet: explore on (it stays in the evidence)
        return self._steer(pose, win, pred, np.unravel_index(goal.argmin(), goal.shape))

    def _finish_step(self, pose) -> int | None:
        """Beside the target: face it, tilt to its height band, stop once its look is in view;
        None (and the cluster struck off) when it is not."""
        f = self.finish
        f["actions"] += 1
        px, py = f["point"]
        error = _wrap(math.atan2(py - pose[1], px - pose[0]) - pose[2])
        if abs(error) > self.cfg.turn_tolerance and f["actions"] <= 4:
            return TURN_LEFT if error > 0 else TURN_RIGHT
        wanted = self._wanted_pitch(math.hypot(px - pose[0], py - pose[1]))
        if abs(wanted - self.pitch) > 0.5 * self.tilt and f["actions"] <= 8:
            return LOOK_UP if wanted > self.pitch else LOOK_DOWN
        if self.look_share >= self.cfg.confirm_share:
            return STOP
        rows, cols, _ = self.map.cells(np.array([px]), np.array([py]))
        k = int(round(self.cfg.ban_radius / self.cfg.cell))
        self.map.banned[rows[0] - k : rows[0] + k + 1, cols[0] - k : cols[0] + k + 1] = True
        self.finish = None
        self.stats["bans"] += 1
        return None

    def _wanted_pitch(self, distance: float) -> float:
        """The pitch step nearest the middle of the target's height band seen from here."""
        cat = layout.CATEGORIES[self.target]
        middle = 0.5 * (cat.z0 + min(cat.z1, 1.6))
        angle = math.atan2(middle - self.preset.camera.camera_height, max(distance, 0.2))
        limit = math.radians(self.preset.agent.max_pitch)
        return float(np.clip(round(angle / self.tilt) * self.tilt, -limit, limit))

    # ---- exploring -------------------------------------------------------------------------------
    def _explore(self, pose, win, cost, dist, pred) -> int | None:
        clusters = hm.frontier_clusters(self.map, win, cost)
        best, best_score = None, math.inf
        for cells in clusters:
            d = dist[cells[:, 0], cells[:, 1]]
            if not np.isfinite(d).any():
                continue
            goal = tuple(cells[d.argmin()])
            room = hm.room_near(self.map, win, cells)
            score = d.min() - self.cfg.prior_weight * self._room_prior(room)
            here = (goal[0] + win[0].start, goal[1] + win[1].start)
            if self.frontier is not None and self._same_frontier(cells, win):
                score -= self.cfg.keep_bonus
            if score < best_score:
                best, best_score = (goal, here), score
        if best is None:
            return None
        self.frontier = best[1]
        fx, fy = self.map.centre(*best[1])
        if math.hypot(fx - pose[0], fy - pose[1]) <= self.cfg.lookahead:  # reached: strike off
            self._visit(best[1])
            return TURN_LEFT
        return self._steer(pose, win, pred, best[0])

    def _same_frontier(self, cells: np.ndarray, win) -> bool:
        r, c = self.frontier[0] - win[0].start, self.frontier[1] - win[1].start
        return bool((np.abs(cells - (r, c)).max(axis=1) <= 2).any())

    def _visit(self, cell: tuple[int, int]) -> None:
        k = int(round(1.0 / self.cfg.cell))
        self.map.visited[cell[0] - k : cell[0] + k + 1, cell[1] - k : cell[1] + k + 1] = True
        self.frontier = None

    def _room_prior(self, room: int) -> float:
        if room < 0:
            return 0.0
        return layout.OBJECT_PRIOR.get(hm.ROOM_NAMES[room], self.target).probability

    def _nothing_left(self) -> int:
        """No target and no frontier: a second look-around, then weaker evidence, then stop."""
        if not self.rechecked:
            self.rechecked = True
            self.map.visited[:] = False
            self.queue.extend([TURN_LEFT] * (round(2 * math.pi / self.turn) - 1))
            return TURN_LEFT
        if self.min_frames > 1 and ((self.map.evidence >= 1) & ~self.map.banned).any():
            self.min_frames = 1
            return TURN_LEFT
        return STOP

    # ---- steering --------------------------------------------------------------------------------
    def _steer(self, pose, win, pred, goal: tuple[int, int]) -> int:
        """Turn towards, or step to, the path point `lookahead` ahead."""
        path = np.array(hm.trace(pred, (int(goal[0]), int(goal[1]))))
        px, py = self.map.centre(path[:, 0] + win[0].start, path[:, 1] + win[1].start)
        gap = np.hypot(px - pose[0], py - pose[1])
        rest = np.arange(len(gap)) >= gap.argmin()  # the path from the point nearest the agent
        far = np.flatnonzero(rest & (gap >= self.cfg.lookahead))
        k = far[0] if far.size else len(gap) - 1
        ahead = (px[k], py[k])
        error = _wrap(math.atan2(ahead[1] - pose[1], ahead[0] - pose[0]) - pose[2])
        if abs(error) > self.cfg.turn_tolerance:
            return TURN_LEFT if error > 0 else TURN_RIGHT
        if self.bumped:  # the same step from the same pose would be blocked again
            return TURN_LEFT if error >= 0 else TURN_RIGHT
        return MOVE_FORWARD


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


__all__ = ["HandwrittenConfig", "HandwrittenPolicy", "look_group", "revote"]
