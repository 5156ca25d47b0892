"""The shortest-path oracle: DivScene's kind of supervision, and the best SPL the actions allow.

It knows everything the simulator knows. It walks down the target category's geodesic distance
field (clcot_kit.demos.steering.descend) until its body edge is within the success distance of an
instance it can see, turns to face that instance, tilts the camera if the object sits above or
below the view, and calls stop once `env.would_succeed()` says a stop would count. Its path is
the geodesic shortest path as far as the forward steps and turns can follow it, so its SPL is the
ceiling for every agent in this action space (a little below 1: the steps zig-zag around corners).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from clcot_kit.core.actions import MOVE_FORWARD, STOP
from clcot_kit.core.config import goal_reach
from clcot_kit.core.records import EpisodeRecord
from clcot_kit.demos.steering import descend, face, follow_path, nearest_point, turn_towards
from clcot_kit.sim.env import ObjectNavEnv
from clcot_kit.sim.scene import Box


@dataclass(frozen=True)
class OracleConfig:
    """The oracle has no randomness; these only bound its patience at the goal."""

    face_tolerance: float = 15.0
    """Degrees: facing an instance this well is enough; half of Habitat's turn angle, the best
    that turning can do."""
    max_goal_actions: int = 8
    """Turns and tilts tried beside the target before stopping anyway (a stop that may fail is
    better than circling until the step limit)."""
    escape_steps: int = 6
    """Steps spent following the grid's shortest path after the greedy descent got stuck in a
    corner, before descending again (fewer and it walks straight back into the corner)."""


class ShortestPathOracle:
    """Follows the geodesic shortest path to the nearest view point, faces the target, stops."""

    name = "oracle"

    def __init__(self, config: OracleConfig | None = None, seed: int = 0) -> None:
        self.config = config or OracleConfig()
        self.seed = seed  # unused (the oracle is deterministic); kept for the common interface

    def config_dict(self) -> dict:
        return asdict(self.config)

    def reset(self, episode: EpisodeRecord, env: ObjectNavEnv) -> None:
        self.env = env
        self.goal_actions = self.escape_steps = 0

    def act(self, obs: dict, info: dict) -> int:
        env = self.env
        if env.would_succeed():
            return STOP
        world, pose = env.world, env.pose
        box = self._near_instance()
        if box is not None:
            return self._finish_at(box)
        field, step = world.goal_field(env.target), env.preset.agent.forward_step
        turn = math.radians(env.preset.agent.turn_angle)
        if self.escape_steps > 0:  # keep to the grid's path for a few steps, then descend again
            self.escape_steps -= 1
            return follow_path(world.navgrid, world.physics, field, pose, step, turn)
        action = descend(world.navgrid, world.physics, field, pose, step, turn)
        if action is not None:
            return action
        if env.distance_to_goal > 0.3:  # stuck in a corner far from the goal: follow the path
            self.escape_steps = self.config.escape_steps
            return follow_path(world.navgrid, world.physics, field, pose, step, turn)
        # At the field's bottom but not near enough (grid vs exact distance): edge closer.
        box = min(world.targets(env.target), key=lambda b: b.distance_to(*pose[:2]))
        return turn_towards(pose, nearest_point(box, *pose[:2])) or MOVE_FORWARD

    def _near_instance(self) -> Box | None:
        """The nearest target instance whose footprint is within the success distance."""
        env = self.env
        x, y = env.pose[:2]
        world = env.world
        row, col = world.navgrid.world_to_cell(x, y)
        h, w = world.navgrid.shape
        in_goal = 0 <= row < h and 0 <= col < w and world.goal_field(env.target)[row, col] == 0.0
        if not in_goal:  # a view point (line of sight), not just near through a wall
            return None
        reach = goal_reach(env.preset.agent, env.preset.task)
        near = [b for b in world.targets(env.target) if b.distance_to(x, y) < reach]
        return min(near, key=lambda b: b.distance_to(x, y)) if near else None

    def _finish_at(self, box: Box) -> int:
        env, cfg = self.env, self.config
        self.goal_actions += 1
        if self.goal_actions > cfg.max_goal_actions:
            return STOP
        return face(env.pose, box, env.preset, math.radians(cfg.face_tolerance))
