"""Low-level steering shared by the demonstrators: turn a distance field into the next action.

Both demonstrators decide *where* to go in their own way (the oracle knows the goal, the human-like
searcher guesses), then walk there the same way: down a geodesic distance field towards the chosen
cells. With Habitat's actions the agent can only face the headings its turns reach (360° over the
turn angle) and step a fixed length, so "follow the field" means: try a step along each of those
headings (the physics says
where each would end, blocked steps end at contact), look up the field at each end point, and
either step forward (if the current heading is as good as the best, within `slack`) or turn the
shorter way towards the best heading. Turns cost steps but no path length, so this keeps SPL as
high as the action space allows.
"""

from __future__ import annotations

import math

import numpy as np

from clcot_kit.core.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
from clcot_kit.core.config import Preset
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.physics import AgentPhysics
from clcot_kit.sim.scene import Box


def descend(
    navgrid: NavGrid,
    physics: AgentPhysics,
    field: np.ndarray,
    pose: tuple[float, float, float, float],
    step: float = 0.25,
    turn: float = math.radians(30.0),
    slack: float = 0.03,
) -> int | None:
    """The action that walks down `field` from `pose`, or None if no step along any of the
    reachable headings gets closer (the walker is at the field's bottom, or boxed in)."""
    here = navgrid.distance_at(field, *pose[:2])
    steps = step_ends(physics, pose, step, turn)
    ends = np.array([navgrid.distance_at(field, nx, ny) for nx, ny in steps])  # (K,) after
    best = int(np.argmin(ends))
    if not ends[best] < here - 1e-3:
        return None
    if ends[0] <= ends[best] + slack and ends[0] < here - 1e-3:
        return MOVE_FORWARD
    return _turn_for(best, len(steps))


def follow_path(
    navgrid: NavGrid,
    physics: AgentPhysics,
    field: np.ndarray,
    pose: tuple[float, float, float, float],
    step: float = 0.25,
    turn: float = math.radians(30.0),
    lookahead: float = 0.5,
) -> int:
    """The way out when `descend` is stuck (pressed into a corner the 5 cm grid passes but the
    exact body does not): among the headings whose step is not blocked, the one ending nearest
    a point of the grid's shortest path `lookahead` metres ahead. The choice depends only on the
    position, so turning towards it never flips back and forth."""
    x, y = pose[:2]
    path = navgrid.shortest_path(field, x, y)
    ahead = [p for p in path if math.hypot(p[0] - x, p[1] - y) >= lookahead]
    if not ahead:
        return TURN_LEFT
    gx, gy = ahead[0]
    steps = step_ends(physics, pose, step, turn)
    best, best_gap = None, math.inf
    for k, (nx, ny) in enumerate(steps):
        gap = math.hypot(gx - nx, gy - ny)
        if math.hypot(nx - x, ny - y) > 0.5 * step and gap < best_gap:
            best, best_gap = k, gap
    if best is None:
        return TURN_LEFT  # boxed in on every side: nothing better to try
    return MOVE_FORWARD if best == 0 else _turn_for(best, len(steps))


def step_ends(
    physics: AgentPhysics, pose: tuple[float, float, float, float], step: float, turn: float
) -> list[tuple[float, float]]:
    """Where a step along each reachable heading (heading + k * turn, k = 0, 1, ...) would end;
    a blocked step ends at contact."""
    x, y, heading, _ = pose
    k_turns = int(round(2 * math.pi / turn))
    return [physics.move(x, y, heading + k * turn, step)[:2] for k in range(k_turns)]


def _turn_for(k: int, k_turns: int) -> int:
    """The turn that brings heading k (of k_turns, counter-clockwise) ahead the shorter way."""
    return TURN_LEFT if k <= k_turns // 2 else TURN_RIGHT


def turn_towards(
    pose: tuple[float, float, float, float],
    point: tuple[float, float],
    tolerance: float = math.radians(15.0),
) -> int | None:
    """TURN_LEFT/TURN_RIGHT to face `point`, or None when already within `tolerance`."""
    x, y, heading, _ = pose
    error = _wrap(math.atan2(point[1] - y, point[0] - x) - heading)
    if abs(error) <= tolerance:
        return None
    return TURN_LEFT if error > 0 else TURN_RIGHT


def pitch_towards(
    pose: tuple[float, float, float, float],
    box: Box,
    camera_height: float,
    max_pitch: float,
    pitch_step: float,
) -> int | None:
    """LOOK_UP/LOOK_DOWN to bring a box's vertical middle towards the image centre, or None if
    the pitch is already the closest the pitch steps allow."""
    x, y, _, pitch = pose
    distance = max(box.distance_to(x, y), 0.05)
    wanted = math.atan2(0.5 * (box.z0 + box.z1) - camera_height, distance)
    wanted = float(np.clip(wanted, -max_pitch, max_pitch))
    if abs(wanted - pitch) <= 0.5 * pitch_step + 1e-6:
        return None
    return LOOK_UP if wanted > pitch else LOOK_DOWN


def face(
    pose: tuple[float, float, float, float],
    box: Box,
    preset: Preset,
    tolerance: float = math.radians(15.0),
) -> int:
    """Turn to face a box, then tilt towards it; once both are as good as the steps allow,
    TURN_LEFT (a small look aside: the caller's stop test decides when it is seen)."""
    agent = preset.agent
    action = turn_towards(pose, box.center, tolerance)
    if action is None:
        action = pitch_towards(
            pose, box, preset.camera.camera_height,
            math.radians(agent.max_pitch), math.radians(agent.pitch_step),
        )  # fmt: skip
    return TURN_LEFT if action is None else action


def nearest_point(box: Box, x: float, y: float) -> tuple[float, float]:
    """The point of a box's footprint nearest to (x, y) (the centre if inside)."""
    if box.distance_to(x, y) == 0.0:
        return box.center
    return (min(max(x, box.x0), box.x1), min(max(y, box.y0), box.y1))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi
