"""The agent body: exact moves, stops at contact, and never an overlap (fuzzed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clcot_kit.core.config import AgentConfig
from clcot_kit.sim.physics import CONTACT_MARGIN, AgentPhysics, is_obstacle
from clcot_kit.sim.scene import Box, Scene

AGENT = AgentConfig()
R = AGENT.radius


def make_scene(objects=(), size=(4.0, 4.0)) -> Scene:
    """A walled rectangle [0, w] x [0, d] plus objects given as (x0, y0, x1, y1, z0, z1)."""
    w, d, t = size[0], size[1], 0.1
    walls = [(-t, -t, w + t, 0), (-t, d, w + t, d + t), (-t, 0, 0, d), (w, 0, w + t, d)]
    boxes = [Box(i, "wall", *f, 0.0, 2.5, (128,) * 3, (128,) * 3) for i, f in enumerate(walls)]
    for *footprint, z0, z1 in objects:
        boxes.append(
            Box(
                len(boxes),
                "object",
                *footprint,
                z0,
                z1,
                (90,) * 3,
                (60,) * 3,
                "chair",
                0,
                0,
                "center",
            )
        )
    return Scene("test_physics", 0, w, d, 2.5, [], [], boxes)


def obstacle_array(scene: Scene) -> np.ndarray:
    """(N, 4) footprints of what blocks the agent (the rule of scene.py, not physics.py)."""
    blocking = [b for b in scene.boxes if b.is_obstacle(AGENT.height)]
    return np.array([[b.x0, b.y0, b.x1, b.y1] for b in blocking])


def distance_to_boxes(boxes: np.ndarray, x: float, y: float) -> np.ndarray:
    """Exact distance from a point to each axis-aligned rectangle (0 inside)."""
    dx = np.maximum(np.maximum(boxes[:, 0] - x, 0.0), x - boxes[:, 2])
    dy = np.maximum(np.maximum(boxes[:, 1] - y, 0.0), y - boxes[:, 3])
    return np.hypot(dx, dy)


def test_forward_in_open_space_moves_exactly_the_step():
    physics = AgentPhysics(make_scene(), AGENT)
    x, y, collided = physics.move(2.0, 2.0, 0.7, 0.25)
    assert not collided
    assert math.hypot(x - 2.0, y - 2.0) == pytest.approx(0.25, abs=1e-12)
    assert math.atan2(y - 2.0, x - 2.0) == pytest.approx(0.7, abs=1e-12)


@pytest.mark.parametrize("heading", [0.0, math.radians(30), math.radians(-60)])
def test_blocked_move_stops_at_contact(heading):
    physics = AgentPhysics(make_scene(), AGENT)
    x, y, collided = physics.move(4.0 - R - 0.1, 2.0, heading, 0.25)  # wall face at x = 4
    assert collided
    gap = (4.0 - x) - R
    assert 0.0 <= gap <= 0.002
    # straight on, it stops exactly the margin short of the wall
    if heading == 0.0:
        assert gap == pytest.approx(CONTACT_MARGIN, abs=1e-9)
        assert y == 2.0


def test_objects_above_the_agent_are_not_obstacles():
    picture = (1.0, 3.9, 2.0, 4.0, 1.2, 1.8)  # on the north wall, above 0.88 m
    table = (2.5, 1.5, 3.5, 2.5, 0.0, 0.75)
    physics = AgentPhysics(make_scene([picture, table]), AGENT)
    assert physics.is_free(1.5, 4.0 - R)  # under the picture, touching the wall
    assert not physics.is_free(3.0, 2.0)  # inside the table
    x, _, collided = physics.move(1.5, 2.0, 0.0, 1.0)  # walks into the table's side
    assert collided and 2.5 - x - R == pytest.approx(CONTACT_MARGIN, abs=1e-9)


def test_the_obstacle_rule():
    scene = make_scene(
        [(1, 1, 2, 2, 0.0, 0.4), (1, 3, 2, 3.1, 0.88, 1.2), (3, 3, 3.5, 3.1, 0.87, 1.2)]
    )
    wall, low, at_height, just_below = scene.boxes[0], *scene.boxes[4:]
    assert [b.is_obstacle(0.88) for b in (wall, low, at_height, just_below)] == [
        True, True, False, True
    ]  # fmt: skip
    assert not just_below.is_obstacle(0.5) and wall.is_obstacle(0.0)  # walls block any agent
    assert is_obstacle(at_height, AGENT) is False and is_obstacle(low, AGENT) is True


def test_is_free_and_clearance():
    physics = AgentPhysics(make_scene(), AGENT)
    assert physics.is_free(2.0, 2.0)
    assert physics.is_free(R, 2.0)  # exactly touching the west wall
    assert not physics.is_free(R - 0.01, 2.0)
    assert physics.clearance(1.0, 2.0) == pytest.approx(1.0 - R)
    assert physics.clearance(0.1, 2.0) == pytest.approx(0.1 - R)


@pytest.mark.parametrize("radius", [R, 0.25])  # 4 - 0.25 is exact: the gap is exactly 0.0
def test_starting_in_contact_with_a_wall(radius):
    """Centre exactly `radius` from the east wall: away and along work, into does not move."""
    physics = AgentPhysics(make_scene(), AgentConfig(radius=radius))
    x0, y0 = 4.0 - radius, 2.0
    assert physics.move(x0, y0, 0.0, 0.25) == (x0, y0, True)
    x, y, collided = physics.move(x0, y0, math.pi, 0.25)
    assert not collided and (x, y) == pytest.approx((x0 - 0.25, y0), abs=1e-12)
    x, y, collided = physics.move(x0, y0, math.pi / 2, 0.25)  # along the wall, still touching
    assert not collided and (x, y) == pytest.approx((x0, y0 + 0.25), abs=1e-12)


def test_starting_in_contact_with_a_corner():
    """Centre exactly `radius` from a box's corner, on its diagonal."""
    physics = AgentPhysics(make_scene([(2.0, 2.0, 2.5, 2.5, 0.0, 0.5)]), AGENT)
    x0 = y0 = 2.0 - R * math.sqrt(0.5)
    assert physics.move(x0, y0, math.pi / 4, 0.25) == (x0, y0, True)
    x, y, collided = physics.move(x0, y0, -3 * math.pi / 4, 0.25)
    assert not collided and math.hypot(x - x0, y - y0) == pytest.approx(0.25, abs=1e-12)


def random_scene(rng: np.random.Generator, index: int) -> Scene:
    size = (float(rng.uniform(2.5, 6.0)), float(rng.uniform(2.5, 6.0)))
    objects = []
    for _ in range(int(rng.integers(3, 12))):
        w, d = rng.uniform(0.1, 1.2, size=2)
        x0, y0 = rng.uniform(-0.05, size[0] - 0.1), rng.uniform(-0.05, size[1] - 0.1)
        z0 = 0.0 if rng.random() < 0.75 else float(rng.choice([0.5, 1.3]))
        objects.append((x0, y0, x0 + w, y0 + d, z0, z0 + 0.5))
    scene = make_scene(objects, size)
    scene.scene_id = f"fuzz_{index}"
    return scene


def random_free_point(rng: np.random.Generator, scene: Scene, boxes: np.ndarray):
    for _ in range(10_000):
        x, y = rng.uniform(0, scene.width), rng.uniform(0, scene.depth)
        if distance_to_boxes(boxes, x, y).min() >= R:
            return float(x), float(y)
    return None


def random_action(rng: np.random.Generator, heading: float) -> tuple[float, float]:
    """(new heading, distance to move); turns move 0."""
    u = rng.random()
    if u < 0.5:
        return heading, 0.25
    if u < 0.6:
        return heading, float(rng.uniform(0.0, 1.5))
    if u < 0.85:
        return heading + float(rng.choice([-1, 1])) * math.radians(30), 0.0
    if u < 0.95:
        return float(rng.uniform(-math.pi, math.pi)), 0.0
    return float(rng.integers(0, 4)) * math.pi / 2, 0.0  # axis-aligned: moves along walls


def test_fuzz_never_overlaps():
    rng = np.random.default_rng(7)
    actions = moves = collisions = scenes = 0
    while scenes < 24:
        scene = random_scene(rng, scenes)
        boxes = obstacle_array(scene)
        start = random_free_point(rng, scene, boxes)
        if start is None:
            continue
        scenes += 1
        physics = AgentPhysics(scene, AGENT)
        (x, y), heading = start, 0.0
        for _ in range(1000):
            heading, distance = random_action(rng, heading)
            actions += 1
            if distance == 0.0:
                continue
            nx, ny, collided = physics.move(x, y, heading, distance)
            moved = math.hypot(nx - x, ny - y)
            assert math.isfinite(nx) and math.isfinite(ny)
            assert moved <= distance + 1e-12
            assert collided or moved == pytest.approx(distance, abs=1e-12)
            assert distance_to_boxes(boxes, nx, ny).min() >= R - 1e-6, (scene.scene_id, nx, ny)
            x, y = nx, ny
            moves += 1
            collisions += collided
    assert actions >= 20_000 and moves > 0.5 * actions
    assert collisions > 1000  # the fuzz really pushes against walls and furniture


def test_bad_input_raises():
    physics = AgentPhysics(make_scene(), AGENT)
    with pytest.raises(ValueError, match="finite"):
        physics.move(math.nan, 2.0, 0.0, 0.25)
    with pytest.raises(ValueError, match="finite"):
        physics.is_free(1.0, math.inf)
    with pytest.raises(ValueError, match="radius"):
        AgentPhysics(make_scene(), AgentConfig(radius=0.0))
