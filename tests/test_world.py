from __future__ import annotations

import math

import numpy as np
import pytest

import clcot_kit as ck
from clcot_kit.sim.camera import Camera, visible_fraction
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.physics import AgentPhysics
from clcot_kit.sim.scene import Box, Room, Scene
from clcot_kit.sim.world import World, sample_episodes

TINY = ck.get_preset("tiny")


@pytest.fixture(scope="module")
def episodes():
    ids = ck.scene_ids(TINY.splits)
    return sample_episodes(TINY, ids["train"] + ids["val"], per_scene=5, seed=0)


def test_every_sampled_episode_is_solvable(episodes):
    task = TINY.task
    assert len(episodes) == 5 * (TINY.splits.n_train_scenes + TINY.splits.n_val_scenes)
    for ep in episodes:
        world = ck.get_world(ep.scene_id, TINY)
        x, y = ep.start_position
        assert world.physics.is_free(x, y)
        d = world.distance_to_goal(ep.object_category, x, y)
        assert task.min_start_distance <= d <= task.max_start_distance
        assert d == pytest.approx(ep.geodesic_distance, abs=1e-3)
        path = world.navgrid.shortest_path(world.goal_field(ep.object_category), x, y)
        assert len(path) >= 2
        end = world.distance_to_goal(ep.object_category, *path[-1])
        assert end < 0.1  # the path ends among the goal's view points
        # a stop at the path's end is within reach of a target instance
        assert world.edge_distance(ep.object_category, *path[-1]) < task.success_distance + 0.05
        _assert_target_in_sight(world, ep.object_category, *path[-1])


def _assert_target_in_sight(world, category: str, x: float, y: float) -> None:
    """From (x, y), facing the nearest point of the nearest instance: no wall in between, and
    the instance fills min_visible_fraction of the frame at one of the pitches -30, 0, +30."""
    target = min(world.targets(category), key=lambda b: b.distance_to(x, y))
    qx, qy = min(max(x, target.x0), target.x1), min(max(y, target.y0), target.y1)
    t = np.linspace(0.0, 1.0, 101)[:, None]  # every 4 mm at most; walls are 0.1 m thick
    sx, sy = (x + t * (qx - x)).T[0], (y + t * (qy - y)).T[0]
    for wall in (b for b in world.scene.boxes if b.kind == "wall"):
        inside = (wall.x0 < sx) & (sx < wall.x1) & (wall.y0 < sy) & (sy < wall.y1)
        assert not inside.any(), (world.scene.scene_id, category, (x, y), wall)
    heading = math.atan2(qy - y, qx - x)
    seen = [
        visible_fraction(world.camera.render(x, y, heading, math.radians(p)), [target.box_id + 1])
        for p in (-30.0, 0.0, 30.0)
    ]
    assert max(seen) >= world.preset.task.min_visible_fraction, (world.scene.scene_id, category)


def test_sampling_is_seeded_per_scene(episodes):
    ids = ck.scene_ids(TINY.splits)
    again = sample_episodes(TINY, ids["train"] + ids["val"], per_scene=5, seed=0)
    assert again == episodes
    # a scene's episodes do not depend on which other scenes are sampled with it
    alone = sample_episodes(TINY, ids["val"][:1], per_scene=5, seed=0)
    assert alone == [e for e in episodes if e.scene_id == ids["val"][0]]
    other = sample_episodes(TINY, ids["val"][:1], per_scene=5, seed=1)
    assert other != alone


def test_targets_limited_to_a_category_set():
    ids = ck.scene_ids(TINY.splits)["train"]
    seen = sample_episodes(TINY, ids, per_scene=6, seed=0, categories=ck.layout.SEEN_CATEGORIES)
    assert seen and all(e.object_category in ck.layout.SEEN_CATEGORIES for e in seen)


def _chairs_world() -> World:
    """A 6 m x 5 m room, two chairs: A on [2.0, 2.5] x [2.0, 2.4], B on [4.0, 4.4] x [1.0, 1.4]."""

    def box(i, kind, x0, y0, x1, y1, category="", cat_id=-1) -> Box:
        return Box(i, kind, x0, y0, x1, y1, 0.0, 0.9, (9, 9, 9), (9, 9, 9), category, cat_id)

    shell = [(0, 0, 6, 0.1), (0, 4.9, 6, 5), (0, 0, 0.1, 5), (5.9, 0, 6, 5)]
    boxes = [box(i, "wall", *r) for i, r in enumerate(shell)]
    boxes += [box(4, "object", 2.0, 2.0, 2.5, 2.4, "chair", 0)]
    boxes += [box(5, "object", 4.0, 1.0, 4.4, 1.4, "chair", 0)]
    room = Room(0, "living_room", 0.1, 0.1, 5.9, 4.9)
    scene = Scene("chairs", 0, 6.0, 5.0, 2.5, [room], [], boxes)
    navgrid = NavGrid.from_scene(scene, TINY.nav, TINY.agent)
    physics, camera = AgentPhysics(scene, TINY.agent), Camera(scene, TINY.camera)
    return World(TINY, scene, navgrid, physics, camera)


def test_edge_distance_is_measured_from_the_body():
    world = _chairs_world()  # the agent's radius is 0.18 m
    # 0.5 m east of chair A's east face: body edge 0.5 - 0.18 = 0.32 m away
    assert world.edge_distance("chair", 3.0, 2.2) == pytest.approx(0.32)
    # off chair A's north-east corner by (0.3, 0.4): 0.5 m to the footprint, again 0.32
    assert world.edge_distance("chair", 2.8, 2.8) == pytest.approx(0.32)
    # nearer to chair B (0.25 m south of its south face): the nearest instance counts
    assert world.edge_distance("chair", 4.2, 0.75) == pytest.approx(0.07)
    # touching: centre exactly one radius from chair A's west face
    assert world.edge_distance("chair", 1.82, 2.2) == pytest.approx(0.0, abs=1e-12)
    assert world.edge_distance("sofa", 3.0, 2.2) == math.inf  # no instance in the scene
    with pytest.raises(ValueError, match="unknown category"):
        world.targets("dragon")
