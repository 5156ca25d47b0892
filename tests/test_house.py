"""Tests for clcot_kit.sim.house: room counts, determinism, reachability, no overlaps, coverage."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from clcot_kit.core import layout
from clcot_kit.core.config import AgentConfig, HouseConfig, NavConfig, get_preset, goal_reach
from clcot_kit.sim.furnish import approachable
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.house import (
    FEATURE_CYCLE,
    Embodiment,
    featured_categories,
    generate_house,
    load_scene,
    scene_ids,
    scene_seed,
)
from clcot_kit.sim.scene import Scene

TINY, SMALL, PAPER = (get_preset(n) for n in ("tiny", "small", "paper"))
AGENT, NAV = AgentConfig(), NavConfig()
REACH = AGENT.radius + 0.2
SQUEEZE = Embodiment().squeeze


@pytest.fixture(scope="module")
def houses() -> list[Scene]:
    """A mix: tiny and paper configs, several seeds, one forced 12-room house."""
    twelve = replace(PAPER.house, min_rooms=12, max_rooms=12)
    specs = [(f"house_{i:03d}", 100 + i, TINY.house) for i in range(4)]
    specs += [(f"house_{i:03d}", 200 + i, PAPER.house) for i in range(3)]
    specs += [("house_007", 7, twelve)]
    return [generate_house(*spec) for spec in specs]


def test_room_counts_within_config():
    for cfg in (TINY.house, SMALL.house, PAPER.house):
        counts = {len(generate_house("house_001", seed, cfg).rooms) for seed in range(4)}
        assert min(counts) >= cfg.min_rooms and max(counts) <= cfg.max_rooms
        assert len(counts) > 1  # the count varies with the seed


def test_twelve_rooms_generate():
    # Generation time is measured in benchmarks/sim_throughput.py, not asserted here.
    cfg = replace(PAPER.house, min_rooms=12, max_rooms=12)
    scene = generate_house("house_010", 3, cfg)
    assert len(scene.rooms) == 12 and scene.meta["counts"]["rooms"] == 12


def test_same_seed_same_bytes_different_seed_differs():
    a = generate_house("house_002", 11, SMALL.house).to_json()
    b = generate_house("house_002", 11, SMALL.house).to_json()
    c = generate_house("house_002", 12, SMALL.house).to_json()
    assert a == b and a != c
    assert Scene.from_json(a).to_json() == a


def test_structure_hallway_doors_and_walls(houses):
    for scene in houses:
        hallway = scene.rooms[0]
        assert hallway.room_type == "hallway"
        for room in scene.rooms:
            kind = layout.ROOM_TYPES[room.room_type]
            assert (room.floor_color, room.wall_color) == (kind.floor_color, kind.wall_color)
            if room.room_id:  # every room opens onto the hallway
                assert any({d.room_a, d.room_b} == {0, room.room_id} for d in scene.doors)
        walls = [b for b in scene.boxes if b.kind == "wall"]
        assert all(b.z0 == 0 and b.z1 == scene.wall_height for b in walls)
        assert {b.color for b in walls} <= {r.wall_color for r in scene.rooms}
        for d in scene.doors:
            assert max(d.x1 - d.x0, d.y1 - d.y0) == pytest.approx(HouseConfig().door_width)
            mid = ((d.x0 + d.x1) / 2, (d.y0 + d.y1) / 2)
            assert min(w.distance_to(*mid) for w in walls) >= 0.4  # the opening is open
        assert [b.box_id for b in scene.boxes] == list(range(len(scene.boxes)))
        assert 0 <= min(b.x0 for b in walls) and max(b.x1 for b in walls) <= scene.width + 1e-9


def test_kitchen_is_next_to_dining_or_living_room():
    checked = 0
    for i in range(8):
        scene = generate_house(f"house_{i:03d}", 50 + i, PAPER.house)
        kinds = [r.room_type for r in scene.rooms]
        if "kitchen" not in kinds or not {"dining_room", "living_room"} & set(kinds):
            continue
        kitchen = scene.rooms[kinds.index("kitchen")]
        neighbours = {
            r.room_type
            for r in scene.rooms
            if abs(r.y0 - kitchen.y0) < 1e-6 or abs(r.y1 - kitchen.y1) < 1e-6  # same row
            if min(abs(r.x0 - kitchen.x1), abs(kitchen.x0 - r.x1)) <= 0.11
        }
        assert neighbours & {"dining_room", "living_room"}, kinds
        checked += 1
    assert checked >= 3


def _overlap(a, b) -> bool:
    eps = 1e-9
    return a.x0 < b.x1 - eps and b.x0 < a.x1 - eps and a.y0 < b.y1 - eps and b.y0 < a.y1 - eps


def test_objects_never_overlap_each_other_or_walls(houses):
    for scene in houses:
        walls = [b for b in scene.boxes if b.kind == "wall"]
        objects = scene.objects
        assert len(objects) >= 2 * len(scene.rooms) - 2
        for i, a in enumerate(objects):
            assert not any(_overlap(a, b) for b in objects[i + 1 :] + walls), a
            room = scene.rooms[a.room_id]
            assert room.x0 <= a.x0 < a.x1 <= room.x1 and room.y0 <= a.y0 < a.y1 <= room.y1
            cat = layout.CATEGORIES[a.category]
            assert (a.category_id, a.z0, a.z1, a.pattern) == (cat.id, cat.z0, cat.z1, cat.pattern)
            # instance colours vary around the category's (data/categories.csv `vary`)
            assert np.allclose(a.color, cat.color, rtol=0.4, atol=2)
            assert a.placement in cat.placements


def _gap(a, b) -> float:
    return float(np.hypot(max(b.x0 - a.x1, a.x0 - b.x1, 0), max(b.y0 - a.y1, a.y0 - b.y1, 0)))


def test_no_gap_the_agent_only_just_squeezes_through(houses):
    for scene in houses:
        obstacles = [b for b in scene.objects if b.is_obstacle(AGENT.height)]
        for i, a in enumerate(obstacles):
            room = scene.rooms[a.room_id]
            gaps = [a.x0 - room.x0, room.x1 - a.x1, a.y0 - room.y0, room.y1 - a.y1]
            gaps += [_gap(a, b) for b in obstacles[i + 1 :] if b.room_id == a.room_id]
            assert not any(SQUEEZE[0] < g < SQUEEZE[1] for g in gaps), a


def test_every_pose_the_physics_allows_has_a_finite_distance(houses):
    rng = np.random.default_rng(0)
    for scene in houses[::2]:
        grid = NavGrid.from_scene(scene, NAV, AGENT)
        field = grid.distance_field(grid.goal_mask(scene, scene.objects[0].category, REACH))
        obstacles = [b for b in scene.boxes if b.is_obstacle(AGENT.height)]
        for room in scene.rooms:
            points = rng.uniform((room.x0, room.y0), (room.x1, room.y1), size=(150, 2))
            for x, y in points:
                if min(b.distance_to(x, y) for b in obstacles) >= AGENT.radius:
                    assert np.isfinite(grid.distance_at(field, x, y)), (scene.scene_id, x, y)


def test_every_room_reachable_and_every_object_approachable(houses):
    for scene in houses:
        grid = NavGrid.from_scene(scene, NAV, AGENT)
        assert grid.connectivity_problems(scene) == []
        hallway = scene.rooms[0]
        field = grid.distance_field(grid.near_rects([(*hallway.center, *hallway.center)], 0.5))
        for room in scene.rooms:
            inside = grid.near_rects([(room.x0, room.y0, room.x1, room.y1)], 0.0)
            assert inside.any() and np.isfinite(field[inside]).all(), room
        for category in scene.categories_present():
            goal = grid.goal_mask(scene, category, REACH)
            assert goal.any() and np.isfinite(field[goal]).all(), category


def _sees_without_a_wall(scene: Scene, category: str, points: np.ndarray) -> np.ndarray:
    """(n,) bool: some instance within REACH of each point has its nearest point in sight,
    checked by sampling every 1 cm along the segment for points strictly inside a wall."""
    walls = np.array([[b.x0, b.y0, b.x1, b.y1] for b in scene.boxes if b.kind == "wall"])
    seen = np.zeros(len(points), bool)
    t = np.linspace(0.0, 1.0, 41)[:, None, None]  # (41, 1, 1) segments are at most 0.38 m
    for b in scene.instances_of(category):
        nearest = np.clip(points, (b.x0, b.y0), (b.x1, b.y1))  # (n, 2)
        close = np.hypot(*(points - nearest).T) <= REACH
        samples = points + t * (nearest - points)  # (41, n, 2)
        x, y = samples[..., :1], samples[..., 1:]  # (41, n, 1) against (m,) walls
        inside = (walls[:, 0] < x) & (x < walls[:, 2]) & (walls[:, 1] < y) & (y < walls[:, 3])
        seen |= close & ~inside.any(axis=(0, 2))
    return seen


def test_no_goal_view_point_looks_through_a_wall(houses):
    hidden = 0  # cells the old rule (distance alone) admits behind a wall: the check can fail
    for scene in houses[:4]:
        grid = NavGrid.from_scene(scene, NAV, AGENT)
        xs, ys = grid.cell_centres()
        for category in scene.categories_present():
            rows, cols = np.nonzero(grid.goal_mask(scene, category, REACH))
            points = np.stack([xs[cols], ys[rows]], axis=1)
            assert _sees_without_a_wall(scene, category, points).all(), (scene.scene_id, category)
        for category in scene.categories_present():
            rects = [(b.x0, b.y0, b.x1, b.y1) for b in scene.instances_of(category)]
            rows, cols = np.nonzero(grid.near_rects(rects, REACH))
            points = np.stack([xs[cols], ys[rows]], axis=1)
            hidden += int((~_sees_without_a_wall(scene, category, points)).sum())
    assert hidden > 0


def test_categories_cover_the_training_scenes():
    for preset in (TINY, SMALL):
        present = set()
        for scene_id in scene_ids(preset.splits)["train"]:
            scene = load_scene(scene_id, preset)
            present |= set(scene.categories_present())
            assert scene.meta["featured_skipped"] == []
        assert present == set(layout.CATEGORIES), preset.name
        assert set(layout.UNSEEN_CATEGORIES) <= present


def test_featured_categories_cycle_through_all_21():
    groups = [featured_categories(f"house_{i:03d}") for i in range(FEATURE_CYCLE)]
    assert sorted(c for g in groups for c in g) == sorted(layout.CATEGORIES)
    assert featured_categories("house_004") == groups[0]
    assert featured_categories("my_house") == ()


def test_scene_ids_are_disjoint_and_nested():
    ids = scene_ids(PAPER.splits)
    assert ids["train"][:2] == ["house_000", "house_001"] and len(ids["train"]) == 56
    assert ids["val"][0] == "house_056" and len(ids["val"]) == 11
    assert not set(ids["train"]) & set(ids["val"])
    assert ids["train_28"] == ids["train"][:28] and ids["train_40"] == ids["train"][:40]
    assert ids["train_56"] == ids["train"]
    assert set(scene_ids(SMALL.splits)) == {"train", "val", "train_7", "train_10", "train_14"}
    with pytest.raises(ValueError, match="subset_sizes"):
        scene_ids(replace(SMALL.splits, subset_sizes=(20,)))


def test_scene_seeds_are_stable_and_distinct():
    seeds = [scene_seed(f"house_{i:03d}", SMALL.splits) for i in range(20)]
    assert len(set(seeds)) == 20
    assert seeds == [scene_seed(f"house_{i:03d}", SMALL.splits) for i in range(20)]
    assert scene_seed("house_000", replace(SMALL.splits, seed=1)) != seeds[0]


def test_load_scene_is_cached_and_checks_the_id():
    a = load_scene("house_001", TINY)
    assert load_scene("house_001", TINY) is a
    assert a.seed == scene_seed("house_001", TINY.splits)
    assert a.to_json() == generate_house("house_001", a.seed, TINY.house).to_json()
    with pytest.raises(ValueError, match="'house_006'.*'tiny'.*house_000 ... house_005"):
        load_scene("house_006", TINY)


def test_default_embodiment_is_the_default_agent_grid_and_reach():
    body = Embodiment.of(TINY)
    assert body == Embodiment() and body.reach == REACH
    assert SQUEEZE == pytest.approx((2 * AGENT.radius - 0.02, 2 * AGENT.radius + 0.1))
    assert Embodiment.of(PAPER) == Embodiment.of(SMALL) == body  # their houses are unchanged


def _problems_for(scene: Scene, preset) -> list:
    """What fails the generator's checks for the preset's body: connectivity, far objects."""
    grid = NavGrid.from_scene(scene, preset.nav, preset.agent)
    reach = goal_reach(preset.agent, preset.task)
    far = [b.box_id for b in scene.objects if not approachable(grid, b, reach)]
    return grid.connectivity_problems(scene) + far


def test_houses_are_verified_for_the_presets_body():
    """A wider agent gets houses made for it: the default houses fail its checks, its own pass."""
    wide = get_preset("tiny", agent=replace(TINY.agent, radius=0.24))
    failed = []
    for scene_id in ("house_001", "house_005"):
        own, default = load_scene(scene_id, wide), load_scene(scene_id, TINY)
        assert own is not default and own.seed == default.seed
        assert _problems_for(own, wide) == [], scene_id
        failed += _problems_for(default, wide)
    assert failed  # the default body's houses would not do: the check is not vacuous


def test_scene_cache_keys_on_what_the_house_depends_on():
    strict = get_preset("tiny", task=replace(TINY.task, success_distance=0.1))
    longer = get_preset("tiny", task=replace(TINY.task, max_steps=20))
    a = load_scene("house_000", TINY)
    assert load_scene("house_000", strict) is not a  # the goal reach changed: regenerated
    assert Embodiment.of(strict).reach == pytest.approx(AGENT.radius + 0.1)
    assert load_scene("house_000", longer) is a  # the episode length does not shape a house


def test_a_preset_whose_agent_cannot_pass_the_doors_fails_early():
    with pytest.raises(ValueError, match=r"house.door_width = 0.9 is not allowed \(> 0.97 m"):
        get_preset("tiny", agent=replace(TINY.agent, radius=0.4))
    with pytest.raises(ValueError, match="house.wall_height = 2.5 .* agent height 3.0 m"):
        get_preset("tiny", agent=replace(TINY.agent, height=3.0))


@pytest.mark.parametrize(
    "field, value",
    [
        ("min_rooms", 1),
        ("max_rooms", 2),  # below min_rooms (3 in tiny)
        ("max_rooms", 40),
        ("min_room_size", -1.0),
        ("max_room_size", 2.0),
        ("door_width", 0.3),
        ("hallway_width", 0.0),
        ("wall_thickness", 0.0),
        ("wall_height", 0.5),
        ("furniture_fill", -0.5),
        ("max_placement_tries", 0),
        ("furniture_fill", float("nan")),
    ],
)
def test_bad_house_config_names_the_field(field, value):
    cfg = replace(TINY.house, **{field: value})
    with pytest.raises(ValueError, match=f"house.{field}"):
        generate_house("house_000", 0, cfg)


def test_bad_seed_is_named():
    with pytest.raises(ValueError, match="seed"):
        generate_house("house_000", -1, TINY.house)


def test_furniture_fill_scales_the_objects():
    sparse = replace(SMALL.house, furniture_fill=0.3)
    full = [len(generate_house("house_005", s, SMALL.house).objects) for s in range(3)]
    few = [len(generate_house("house_005", s, sparse).objects) for s in range(3)]
    assert sum(few) < 0.7 * sum(full)
