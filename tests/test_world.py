from __future__ import annotations

import pytest

import clcot_kit as ck
from clcot_kit.world import sample_episodes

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


def test_edge_distance_is_measured_from_the_body():
    world = ck.get_world(ck.scene_ids(TINY.splits)["val"][0], TINY)
    box = world.scene.objects[0]
    x, y = box.x1 + TINY.agent.radius + 0.1, 0.5 * (box.y0 + box.y1)
    expected = min(b.distance_to(x, y) for b in world.targets(box.category)) - TINY.agent.radius
    assert world.edge_distance(box.category, x, y) == pytest.approx(expected)
    assert expected <= 0.1 + 1e-9
    with pytest.raises(ValueError, match="unknown category"):
        world.targets("dragon")
