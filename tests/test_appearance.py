"""Tests for clcot_kit.sim.appearance: instance colours, patterns and lighting of a house."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from clcot_kit.core import layout
from clcot_kit.core.config import get_preset
from clcot_kit.sim import appearance
from clcot_kit.sim.appearance import AppearanceConfig, dress, face_shades, light_factors
from clcot_kit.sim.camera import FACE_SHADE, Camera
from clcot_kit.sim.house import generate_house
from clcot_kit.sim.scene import OBJECT, Lighting

SMALL = get_preset("small")


@pytest.fixture(scope="module")
def house():
    return generate_house("house_001", 21, SMALL.house)


def test_instances_vary_around_their_category(house):
    by_category: dict[str, set] = {}
    for box in house.objects:
        cat = layout.CATEGORIES[box.category]
        ratio = np.array(box.color, float) / np.maximum(cat.color, 1)
        assert (ratio <= appearance.MAX_INSTANCE_FACTOR + 0.02).all(), box
        assert (box.pattern, box.pattern_size) == (cat.pattern, cat.pattern_size)
        by_category.setdefault(box.category, set()).add(box.color)
    many = [c for c, colors in by_category.items() if len(colors) > 1]
    assert many  # several instances of one category do not share one colour
    assert sum(b.color != layout.CATEGORIES[b.category].color for b in house.objects) > 0.8 * len(
        house.objects
    )


def test_no_variation_gives_the_category_colours(house):
    flat = dress(house, AppearanceConfig(vary_scale=0.0))
    for box in flat.objects:
        cat = layout.CATEGORIES[box.category]
        assert (box.color, box.top_color) == (cat.color, cat.top_color)


def test_dress_is_deterministic_and_changes_only_looks(house):
    again = generate_house("house_001", 21, SMALL.house)
    assert again.to_json() == house.to_json()
    other = dress(replace(house, seed=22))
    assert other.lighting != house.lighting
    geometry = [(b.x0, b.y0, b.x1, b.y1, b.z0, b.z1, b.category) for b in house.boxes]
    assert geometry == [(b.x0, b.y0, b.x1, b.y1, b.z0, b.z1, b.category) for b in other.boxes]
    walls = [b for b in house.boxes if b.kind != OBJECT]
    assert walls == [b for b in other.boxes if b.kind != OBJECT]  # walls keep their room colour


def test_lighting_lies_in_the_configured_ranges():
    cfg = AppearanceConfig()
    for seed in range(5):
        scene = generate_house("house_002", 100 + seed, SMALL.house)
        light = scene.lighting
        assert cfg.intensity[0] <= light.intensity <= cfg.intensity[1]
        assert light.tint[1] == 1.0 and abs(light.tint[0] - 1.0) <= cfg.warmth
        assert len(light.room_gain) == len(scene.rooms)
        assert all(cfg.room_gain[0] <= g <= cfg.room_gain[1] for g in light.room_gain)
        assert 0.0 <= light.key_azimuth <= 0.5 * math.pi


def test_face_shades_and_light_factors(house):
    assert np.allclose(face_shades(Lighting()), FACE_SHADE)
    turned = face_shades(Lighting(key_azimuth=0.5 * math.pi))
    assert np.allclose(turned, (FACE_SHADE[1], FACE_SHADE[0], *FACE_SHADE[2:]))
    room, boxes = light_factors(house)
    light = house.lighting
    base = np.array(light.tint) * light.intensity
    assert room.shape == (len(house.rooms) + 1, 3) and np.allclose(room[-1], base)
    obj = house.objects[0]
    assert np.allclose(boxes[obj.box_id], base * light.room_gain[obj.room_id])


def test_bad_config_raises(house):
    with pytest.raises(ValueError, match="AppearanceConfig"):
        dress(house, AppearanceConfig(intensity=(1.2, 0.8)))


def test_a_dressed_house_renders_the_same_bytes_twice(house):
    cfg = replace(SMALL.camera, height=48, width=64)
    obj = house.objects[0]
    room = house.rooms[obj.room_id]
    pose = (
        *room.center,
        math.atan2(obj.center[1] - room.center[1], obj.center[0] - room.center[0]),
    )
    first = Camera(house, cfg).render(*pose)
    second = Camera(generate_house("house_001", 21, SMALL.house), cfg).render(*pose)
    assert np.array_equal(first.rgb, second.rgb) and np.array_equal(first.depth, second.depth)
    assert np.array_equal(first.instance, second.instance)
    flat = Camera(house, replace(cfg, grain=0.0)).render(*pose)
    assert np.array_equal(flat.instance, first.instance) and not np.array_equal(flat.rgb, first.rgb)
