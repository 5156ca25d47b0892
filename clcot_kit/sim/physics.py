"""The agent's body: a circle that moves through a house of boxes without ever overlapping one.

Habitat moves its agent kinematically: an action proposes a new position, the navmesh decides how
far the body may go, and with `allow_sliding: False` (the MP3D ObjectNav setting) a blocked step
simply stops. We do the same with pymunk (a 2D physics library), using only its collision
queries: the space is never stepped, so no forces, no momentum, and none of the overlap that
pymunk's `collision_slop` allows when bodies are pushed into each other (NOTES.md).

The world, seen from above
--------------------------
- Every wall box and every object box that starts below the agent's height (`z0 < height`,
  `Box.is_obstacle`) is a static `pymunk.Poly` rectangle. Objects mounted higher (pictures,
  wall cabinets) are not obstacles: the agent passes under them. The occupancy grid
  (clcot_kit.sim.geodesic) uses the same rule, so what the planner thinks is free is what the body
  can reach.
- The agent is a circle of `AgentConfig.radius`.

A move
------
`move(x, y, heading, distance)` sweeps the circle along the segment from (x, y) to the target
with `Space.segment_query(start, end, radius)`. pymunk solves that as a ray against each box grown
by the radius (rounded corners included), so the first hit is exactly where the circle would
first touch something. A blocked move advances to that contact minus `CONTACT_MARGIN` along the
path and no further (no sliding along the wall). Two details make the guarantee hold for every
action sequence:

- A start already in contact (centre exactly `radius` from a wall) reports a hit at alpha = 0
  even when moving away or along the wall. Such a hit is ignored when the path does not go into
  the surface (direction . outward normal >= 0): a convex box cannot be re-entered that way.
- Whatever pymunk answered, the end point is checked with an exact point-to-box distance
  (`point_query_nearest`); if it would overlap, the agent stays where it was.

Never overlapping means the centre keeps at least `radius` (less 1e-9 m of rounding) from every
obstacle.
"""

from __future__ import annotations

import math

import pymunk

from clcot_kit.core.config import AgentConfig
from clcot_kit.sim.scene import Box, Scene

CONTACT_MARGIN = 1e-3
"""A blocked move stops this far (metres, along the path) before contact."""
TOLERANCE = 1e-9
"""Rounding allowance: a centre this much closer than `radius` still counts as touching."""
_OBSTACLE, _AGENT = 0b01, 0b10  # shape filter categories
_QUERY = pymunk.ShapeFilter(mask=_OBSTACLE)  # queries see obstacles, never the agent itself


def is_obstacle(box: Box, agent: AgentConfig) -> bool:
    """Walls always block; an object blocks unless it is mounted above the agent's height
    (`Box.is_obstacle`, the one place the rule is written)."""
    return box.is_obstacle(agent.height)


class AgentPhysics:
    """Collision-checked movement of one circular agent in one scene."""

    def __init__(self, scene: Scene, agent: AgentConfig) -> None:
        if not (math.isfinite(agent.radius) and agent.radius > 0.0):
            raise ValueError(f"AgentConfig.radius must be a positive number, got {agent.radius}")
        self.radius = float(agent.radius)
        self.obstacles: list[Box] = [b for b in scene.boxes if is_obstacle(b, agent)]
        self.space = pymunk.Space()
        for box in self.obstacles:
            shape = pymunk.Poly.create_box_bb(
                self.space.static_body, pymunk.BB(box.x0, box.y0, box.x1, box.y1)
            )
            shape.filter = pymunk.ShapeFilter(categories=_OBSTACLE)
            self.space.add(shape)
        # the body itself, for drawing and inspection; queries filter it out
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.shape = pymunk.Circle(self.body, self.radius)
        self.shape.filter = pymunk.ShapeFilter(categories=_AGENT)
        self.space.add(self.body, self.shape)

    def move(
        self, x: float, y: float, heading: float, distance: float
    ) -> tuple[float, float, bool]:
        """Move `distance` metres along `heading` (radians) from (x, y).

        Returns (new x, new y, collided). A blocked move stops `CONTACT_MARGIN` (along the path)
        before contact; if even that would overlap, the agent does not move.
        """
        x, y, heading, distance = _finite(x, y, heading, distance)
        if distance == 0.0:
            return x, y, False
        ux, uy = math.cos(heading), math.sin(heading)
        if distance < 0.0:  # a negative distance walks backwards
            ux, uy, distance = -ux, -uy, -distance
        alpha = self._first_contact(x, y, ux, uy, distance)
        collided = alpha is not None
        travel = distance if alpha is None else max(alpha * distance - CONTACT_MARGIN, 0.0)
        nx, ny = x + ux * travel, y + uy * travel
        if travel > 0.0 and not self._free(nx, ny):
            nx, ny, collided = x, y, True  # pymunk missed an overlap (e.g. the start overlapped)
        self.body.position = (nx, ny)
        return nx, ny, collided

    def _first_contact(self, x: float, y: float, ux: float, uy: float, distance: float):
        """Fraction of the path at the first contact that blocks it, or None if it is clear."""
        start, end = (x, y), (x + ux * distance, y + uy * distance)
        hit = self.space.segment_query_first(start, end, self.radius, _QUERY)
        if hit is None or not self._leaving_contact(hit, ux, uy, distance):
            return None if hit is None else hit.alpha
        # rare: the start touches a box we are moving away from; look past it at every hit
        hits = self.space.segment_query(start, end, self.radius, _QUERY)
        blocking = [h.alpha for h in hits if not self._leaving_contact(h, ux, uy, distance)]
        return min(blocking, default=None)

    @staticmethod
    def _leaving_contact(hit, ux: float, uy: float, distance: float) -> bool:
        """A hit at the very start whose surface the path does not go into (along or away)."""
        touching = hit.alpha * distance <= TOLERANCE
        # a path along the surface computes as dot ~ -1e-17; rounding is not heading inward
        return touching and hit.normal.x * ux + hit.normal.y * uy >= -1e-12

    def is_free(self, x: float, y: float) -> bool:
        """True if the agent's circle at (x, y) overlaps no obstacle (touching is allowed)."""
        return self._free(*_finite(x, y))

    def _free(self, x: float, y: float) -> bool:
        nearest = self.space.point_query_nearest((x, y), self.radius, _QUERY)
        return nearest is None or nearest.distance >= self.radius - TOLERANCE

    def clearance(self, x: float, y: float) -> float:
        """Gap between the agent's body at (x, y) and the nearest obstacle, metres.

        Negative when overlapping; infinite when the scene has no obstacles.
        """
        x, y = _finite(x, y)
        nearest = self.space.point_query_nearest((x, y), math.inf, _QUERY)
        return math.inf if nearest is None else nearest.distance - self.radius


def _finite(*values: float) -> tuple[float, ...]:
    out = tuple(map(float, values))
    if not math.isfinite(sum(out)):  # an inf or a nan anywhere makes the sum non-finite
        raise ValueError(f"AgentPhysics: pose values must be finite numbers, got {out}")
    return out
