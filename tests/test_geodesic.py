"""Tests for clcot_kit.sim.geodesic on hand-built houses with known distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clcot_kit.core.config import AgentConfig, NavConfig
from clcot_kit.sim.geodesic import NavGrid, segments_cross_boxes
from clcot_kit.sim.scene import OBJECT, WALL, Box, Door, Room, Scene

AGENT, NAV = AgentConfig(), NavConfig()


def _wall(x0, y0, x1, y1) -> Box:
    return Box(0, WALL, x0, y0, x1, y1, 0.0, 2.5, (200, 200, 200), (200, 200, 200))


def _thing(category, cat_id, x0, y0, x1, y1, z0=0.0, z1=0.9) -> Box:
    return Box(0, OBJECT, x0, y0, x1, y1, z0, z1, (1, 2, 3), (4, 5, 6), category, cat_id, 0, "wall")


def _scene(width, depth, rooms, inner_boxes=(), doors=()) -> Scene:
    """A house with an exterior wall of 0.1 m around [0, width] x [0, depth]."""
    t = 0.1
    shell = [
        _wall(0, 0, width, t),
        _wall(0, depth - t, width, depth),
        _wall(0, 0, t, depth),
        _wall(width - t, 0, width, depth),
    ]
    boxes = [Box(i, *_fields(b)) for i, b in enumerate(shell + list(inner_boxes))]
    return Scene("test", 0, width, depth, 2.5, list(rooms), list(doors), boxes)


def _fields(b: Box) -> tuple:
    return (
        b.kind,
        b.x0,
        b.y0,
        b.x1,
        b.y1,
        b.z0,
        b.z1,
        b.color,
        b.top_color,
        b.category,
        b.category_id,
        b.room_id,
        b.placement,
    )


def _room(i, x0, y0, x1, y1, kind="living_room") -> Room:
    return Room(i, kind, x0, y0, x1, y1)


@pytest.fixture(scope="module")
def empty():
    """A 10 m x 8 m empty room (interior 0.1..9.9 x 0.1..7.9)."""
    scene = _scene(10.0, 8.0, [_room(0, 0.1, 0.1, 9.9, 7.9)])
    return scene, NavGrid.from_scene(scene, NAV, AGENT)


def _point_field(grid: NavGrid, x: float, y: float) -> np.ndarray:
    mask = np.zeros(grid.shape, bool)
    mask[grid.world_to_cell(x, y)] = True
    return grid.distance_field(mask)


def test_grid_geometry(empty):
    scene, grid = empty
    assert grid.shape == (160, 200) and grid.cell == 0.05 and grid.origin == (0.0, 0.0)
    assert grid.world_to_cell(1.02, 3.07) == (61, 20)  # rows index y
    assert grid.cell_to_world(61, 20) == pytest.approx((1.025, 3.075))
    assert grid.occupied[0, :].all() and grid.occupied[:, -1].all()
    assert not grid.occupied[80, 100]
    # navigable keeps the agent's radius off the wall: x = 0.1 + 0.18 is the first legal centre
    row = grid.navigable[80]
    first = int(np.argmax(row))
    assert 0.1 + AGENT.radius <= grid.cell_to_world(80, first)[0] <= 0.1 + AGENT.radius + 0.1


def test_navigable_cells_keep_the_radius_from_every_obstacle():
    chair = _thing("chair", 0, 3.03, 2.02, 3.51, 2.49)
    scene = _scene(6.0, 5.0, [_room(0, 0.1, 0.1, 5.9, 4.9)], [chair])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    rows, cols = np.nonzero(grid.navigable)
    obstacles = [b for b in scene.boxes]
    for r, c in zip(rows[::37], cols[::37], strict=True):
        x, y = grid.cell_to_world(r, c)
        assert min(b.distance_to(x, y) for b in obstacles) >= AGENT.radius
    assert grid.occupied[grid.world_to_cell(3.2, 2.2)]


def test_objects_above_the_agent_are_not_obstacles():
    picture = _thing("picture", 2, 2.0, 0.1, 3.0, 0.14, z0=1.2, z1=1.7)
    towel = _thing("towel", 12, 3.5, 0.1, 4.0, 0.15, z0=AGENT.height, z1=1.5)
    tv = _thing("tv_monitor", 13, 1.0, 2.0, 2.0, 2.1, z0=0.6, z1=1.2)
    scene = _scene(6.0, 5.0, [_room(0, 0.1, 0.1, 5.9, 4.9)], [picture, towel, tv])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    assert not grid.occupied[grid.world_to_cell(2.5, 0.12)]
    assert not grid.occupied[grid.world_to_cell(3.7, 0.12)]
    assert grid.occupied[grid.world_to_cell(1.5, 2.05)]


@pytest.mark.parametrize("angle", [0.0, 17.0, 30.0, 45.0, 63.0])
def test_straight_line_in_an_empty_room_is_euclidean(empty, angle):
    _, grid = empty
    start = (1.0, 1.0)
    field = _point_field(grid, *start)
    goal_centre = grid.cell_to_world(*grid.world_to_cell(*start))
    x = start[0] + 6.0 * math.cos(math.radians(angle))
    y = start[1] + 6.0 * math.sin(math.radians(angle))
    euclid = math.dist((x, y), goal_centre)
    assert grid.distance_at(field, x, y) == pytest.approx(euclid, rel=0.03)
    assert grid.distance_at(field, x, y) >= euclid - 1e-9  # never shorter than the straight line


def test_distance_around_a_wall_is_the_detour():
    # a partition at x = 5 from the south wall up to y = 6, leaving a gap at the north
    partition = _wall(4.95, 0.1, 5.05, 6.0)
    scene = _scene(10.0, 8.0, [_room(0, 0.1, 0.1, 9.9, 7.9)], [partition])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    field = _point_field(grid, 3.0, 2.0)
    d = grid.distance_at(field, 7.0, 2.0)
    corner = (5.0, 6.0 + AGENT.radius)  # the agent's centre rounds the wall's end here
    detour = math.dist((3.0, 2.0), corner) + math.dist(corner, (7.0, 2.0))
    assert d > 1.8 * math.dist((3.0, 2.0), (7.0, 2.0))
    assert d == pytest.approx(detour, rel=0.04)


def test_shortest_path_runs_from_the_start_to_the_goal(empty):
    _, grid = empty
    mask = grid.near_rects([(8.0, 6.0, 8.5, 6.5)], 0.38)
    field = grid.distance_field(mask)
    start = (1.234, 2.345)
    path = grid.shortest_path(field, *start)
    assert path.shape[1] == 2 and len(path) > 10
    assert tuple(path[0]) == start
    assert mask[grid.world_to_cell(*path[-1])]
    assert all(grid.navigable[grid.world_to_cell(x, y)] for x, y in path[1:])
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    assert length == pytest.approx(grid.distance_at(field, *start), abs=1e-6)


def test_unreachable_goal_gives_inf_and_an_empty_path():
    rooms = [_room(0, 0.1, 0.1, 4.95, 4.9), _room(1, 5.05, 0.1, 9.9, 4.9)]
    scene = _scene(10.0, 5.0, rooms, [_wall(4.95, 0.1, 5.05, 4.9)])  # no door between them
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    field = _point_field(grid, 2.0, 2.0)
    assert math.isinf(grid.distance_at(field, 7.0, 2.0))
    assert grid.shortest_path(field, 7.0, 2.0).shape == (0, 2)
    assert math.isfinite(grid.distance_at(field, 3.0, 3.0))
    assert not grid.room_connectivity_ok(scene)
    assert "2 components" in grid.connectivity_problems(scene)[0]


def test_door_joins_two_rooms():
    rooms = [_room(0, 0.1, 0.1, 4.95, 4.9), _room(1, 5.05, 0.1, 9.9, 4.9)]
    walls = [_wall(4.95, 0.1, 5.05, 2.0), _wall(4.95, 2.9, 5.05, 4.9)]
    scene = _scene(10.0, 5.0, rooms, walls, [Door(0, 1, 5.0, 2.0, 5.0, 2.9)])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    assert grid.room_connectivity_ok(scene)
    field = _point_field(grid, 2.0, 2.45)
    assert grid.distance_at(field, 8.0, 2.45) == pytest.approx(6.0, rel=0.02)


def test_distance_at_is_finite_at_a_pose_touching_a_wall(empty):
    _, grid = empty
    field = _point_field(grid, 5.0, 4.0)
    x = 0.1 + AGENT.radius  # the body touches the west wall: legal for the physics
    assert not grid.navigable[grid.world_to_cell(x, 4.0)]  # the conservative grid says blocked
    d = grid.distance_at(field, x, 4.0)
    assert math.isfinite(d) and d == pytest.approx(5.0 - x, rel=0.03)
    assert len(grid.shortest_path(field, x, 4.0)) > 2


def test_goal_mask_and_its_errors():
    sofa = _thing("sofa", 5, 2.0, 2.0, 4.0, 2.9)
    scene = _scene(6.0, 5.0, [_room(0, 0.1, 0.1, 5.9, 4.9)], [sofa])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    mask = grid.goal_mask(scene, "sofa", 0.38)
    rows, cols = np.nonzero(mask)
    assert rows.size > 0 and grid.navigable[mask].all()
    for r, c in zip(rows, cols, strict=True):
        assert sofa.distance_to(*grid.cell_to_world(r, c)) <= 0.38
    assert not grid.goal_mask(scene, "bed", 0.38).any()  # absent: empty mask, caller decides
    assert np.isinf(grid.distance_field(grid.goal_mask(scene, "bed", 0.38))).all()
    with pytest.raises(ValueError, match="unknown category 'couch'.*sofa"):
        grid.goal_mask(scene, "couch", 0.38)
    with pytest.raises(ValueError, match="reach"):
        grid.goal_mask(scene, "sofa", -1.0)
    with pytest.raises(ValueError, match="mask shape"):
        grid.distance_field(mask[:, 1:])


def test_goal_view_points_do_not_leak_through_a_wall():
    # two rooms split by a 0.1 m wall at x = 4.95..5.05 (door further south); a chair stands
    # 1 cm off the wall's west face, so the far side of the wall is within reach of it
    rooms = [_room(0, 0.1, 0.1, 4.95, 4.9), _room(1, 5.05, 0.1, 9.9, 4.9)]
    walls = [_wall(4.95, 0.1, 5.05, 1.0), _wall(4.95, 1.9, 5.05, 4.9)]
    chair = _thing("chair", 0, 4.5, 3.5, 4.94, 4.0)
    scene = _scene(10.0, 5.0, rooms, [*walls, chair], [Door(0, 1, 5.0, 1.0, 5.0, 1.9)])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    rect, reach = (4.5, 3.5, 4.94, 4.0), 0.38
    near = grid.near_rects([rect], reach)
    beyond = grid.world_to_cell(5.275, 3.725)  # 0.335 m from the chair, behind the wall
    assert near[beyond]  # distance alone would make it a goal
    mask = grid.goal_mask(scene, "chair", reach)
    rows, cols = np.nonzero(mask)
    assert rows.size > 20
    assert (grid.cell_centres()[0][cols] < 4.95).all()  # no goal cell east of the wall
    assert mask[grid.world_to_cell(4.725, 3.225)]  # south of the chair, same room: a goal
    assert mask[grid.world_to_cell(4.275, 3.725)]  # west of it: a goal
    assert np.array_equal(mask, grid.view_cells(rect, reach))


def test_goal_view_points_hidden_by_furniture_but_not_by_a_picture():
    # a cabinet between the agent and a sofa hides the sofa; a picture above the agent does not
    sofa = _thing("sofa", 5, 2.0, 2.0, 3.0, 2.1)
    cabinet = _thing("cabinet", 3, 2.0, 1.9, 3.0, 1.95)
    scene = _scene(6.0, 5.0, [_room(0, 0.1, 0.1, 5.9, 4.9)], [sofa, cabinet])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    hidden = grid.view_cells((2.0, 2.0, 3.0, 2.1), 0.38)
    assert not hidden[grid.world_to_cell(2.525, 1.675)]  # south, behind the cabinet
    assert hidden[grid.world_to_cell(2.525, 2.375)]  # north, in the open
    high = _thing("picture", 2, 2.0, 1.9, 3.0, 1.95, z0=1.2, z1=1.7)
    scene = _scene(6.0, 5.0, [_room(0, 0.1, 0.1, 5.9, 4.9)], [sofa, high])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    assert grid.view_cells((2.0, 2.0, 3.0, 2.1), 0.38)[grid.world_to_cell(2.525, 1.675)]


def test_segments_cross_boxes_by_hand():
    box = np.array([[0.9, -0.1, 1.1, 0.1]])
    starts = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.1], [0.0, 0.0], [1.0, -1.0], [0.0, -0.5]])
    ends = np.array([[2.0, 0.0], [0.9, 0.0], [2.0, 0.1], [0.8, 0.0], [1.0, 1.0], [1.4, 0.2]])
    # through it; ending on its face; along its face; short of it; through it across y;
    # a diagonal that passes through the corner's interior (at x = 1.0, y = 0.0)
    assert segments_cross_boxes(starts, ends, box).tolist() == [
        True, False, False, False, True, True
    ]  # fmt: skip
    corner = np.array([[1.0, 0.2]]), np.array([[1.2, 0.0]])  # touches only the corner (1.1, 0.1)
    assert not segments_cross_boxes(*corner, box)[0]
    assert segments_cross_boxes(starts, ends, np.zeros((0, 4))).tolist() == [False] * 6


def test_fields_are_cached_and_read_only(empty):
    _, grid = empty
    a = _point_field(grid, 4.0, 4.0)
    b = _point_field(grid, 4.0, 4.0)
    assert a is b and not a.flags.writeable
    assert np.isinf(a[~grid.navigable]).all() and np.isfinite(a[grid.navigable]).all()


def test_sample_navigable_is_seeded_and_on_navigable_cells(empty):
    _, grid = empty
    a = grid.sample_navigable(np.random.default_rng(3), 50)
    b = grid.sample_navigable(np.random.default_rng(3), 50)
    assert a.shape == (50, 2) and np.array_equal(a, b)
    assert all(grid.navigable[grid.world_to_cell(x, y)] for x, y in a)


def test_distance_field_on_a_20m_house():
    # Timing lives in benchmarks/sim_throughput.py; here only the 400x400 behaviour.
    scene = _scene(20.0, 20.0, [_room(0, 0.1, 0.1, 19.9, 19.9)], [_wall(9.95, 0.1, 10.05, 15.0)])
    grid = NavGrid.from_scene(scene, NAV, AGENT)
    assert grid.shape == (400, 400)
    _point_field(grid, 1.0, 1.0)  # builds the graph once
    field = _point_field(grid, 18.0, 1.0)
    assert math.isfinite(grid.distance_at(field, 1.0, 1.0))


def test_distance_at_reuses_an_answer_only_for_a_read_only_field(empty):
    _, grid = empty
    field = _point_field(grid, 1.0, 1.0)
    assert not field.flags.writeable  # distance fields are frozen, so an answer cannot go stale
    a, b = (5.0, 4.0), (6.0, 2.0)
    fresh = [grid._snap_fresh(field, *p)[0] for p in (a, b)]
    assert [grid.distance_at(field, *p) for p in (a, b, a)] == [fresh[0], fresh[1], fresh[0]]
    editable = field.copy()  # a writeable field is asked afresh every time
    before = grid.distance_at(editable, *a)
    editable += 1.0
    assert grid.distance_at(editable, *a) == pytest.approx(before + 1.0)
