"""Tests for clcot_kit.sim.raster (topdown_array) on a hand-built two-room house.

The house and the `pixel` helper are shared with tests/test_viz.py, which draws the same house
with matplotlib.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from clcot_kit.sim import raster
from clcot_kit.sim.scene import OBJECT, WALL, Box, Door, Room, Scene

BEDROOM_FLOOR = (200, 170, 120)
KITCHEN_FLOOR = (150, 190, 210)
BED_COLOR = (90, 60, 160)
CHAIR_COLOR = (160, 90, 40)


def _wall(i: int, x0: float, y0: float, x1: float, y1: float) -> Box:
    return Box(i, WALL, x0, y0, x1, y1, 0.0, 2.5, (200, 200, 200), (200, 200, 200))


def _object(i, category, cat_id, room, x0, y0, x1, y1, z1, color) -> Box:
    return Box(i, OBJECT, x0, y0, x1, y1, 0.0, z1, color, color, category, cat_id, room, "wall")


def make_scene() -> Scene:
    """An 8 m x 4 m house: bedroom (west) and kitchen (east), a 0.9 m door at x = 4, y 1.55-2.45."""
    walls = [
        _wall(0, 0.0, 0.0, 8.0, 0.1),
        _wall(1, 0.0, 3.9, 8.0, 4.0),
        _wall(2, 0.0, 0.0, 0.1, 4.0),
        _wall(3, 7.9, 0.0, 8.0, 4.0),
        _wall(4, 3.95, 0.1, 4.05, 1.55),
        _wall(5, 3.95, 2.45, 4.05, 3.9),
    ]
    objects = [
        _object(6, "bed", 6, 0, 0.3, 0.3, 2.3, 1.7, 0.6, BED_COLOR),
        _object(7, "chair", 0, 1, 5.0, 2.8, 5.5, 3.3, 0.9, CHAIR_COLOR),
        _object(8, "chair", 0, 1, 6.8, 0.4, 7.3, 0.9, 0.9, CHAIR_COLOR),
        _object(9, "table", 1, 1, 6.0, 2.6, 7.2, 3.6, 0.75, (120, 120, 60)),
    ]
    rooms = [
        Room(0, "bedroom", 0.1, 0.1, 3.95, 3.9, BEDROOM_FLOOR, (230, 220, 200)),
        Room(1, "kitchen", 4.05, 0.1, 7.9, 3.9, KITCHEN_FLOOR, (220, 230, 240)),
    ]
    doors = [Door(0, 1, 4.0, 1.55, 4.0, 2.45)]
    return Scene("test_house", 0, 8.0, 4.0, 2.5, rooms, doors, walls + objects)


def pixel(img: np.ndarray, x: float, y: float, px_per_m: float = 20) -> tuple[int, ...]:
    """Colour of the pixel whose centre is nearest (x, y), using the documented north-up layout."""
    row = img.shape[0] - 1 - math.floor(y * px_per_m)
    return tuple(int(v) for v in img[row, math.floor(x * px_per_m)])


@pytest.fixture
def scene() -> Scene:
    return make_scene()


# ---- topdown_array ----------------------------------------------------------------------------
def test_topdown_array_shape_and_static_colours(scene):
    img = raster.topdown_array(scene)
    assert img.shape == (80, 160, 3) and img.dtype == np.uint8
    assert pixel(img, 2.0, 2.8) == BEDROOM_FLOOR  # bedroom, clear of the bed
    assert pixel(img, 5.0, 1.5) == KITCHEN_FLOOR
    assert pixel(img, 4.0, 0.8) == raster.WALL_COLOR  # interior wall below the door
    assert pixel(img, 4.0, 2.0) == raster.DOOR_COLOR  # the door gap is not wall
    assert pixel(img, 1.3, 1.0) == BED_COLOR  # inside the bed footprint
    assert pixel(img, 0.05, 2.0) == raster.WALL_COLOR  # west exterior wall


def test_topdown_array_is_north_up(scene):
    # The bed is in the south-west: it must appear in the bottom-left quarter of the image.
    img = raster.topdown_array(scene)
    is_bed = np.all(img == BED_COLOR, axis=2)
    rows, cols = np.nonzero(is_bed)
    assert rows.min() > img.shape[0] // 2 and cols.max() < img.shape[1] // 2


def test_topdown_array_paths_and_agent(scene):
    path = [(1.0, 2.5), (3.0, 2.5), (5.0, 2.0)]
    shortest = [(1.0, 3.3), (3.5, 3.3)]
    img = raster.topdown_array(scene, agent_pose=(6.0, 1.5, 0.0), path=path, shortest_path=shortest)
    assert pixel(img, 2.0, 2.5) == raster.PATH_COLOR
    r, g, b = raster.PATH_COLOR
    assert b > 2 * max(r, g)  # the agent path is blue
    assert pixel(img, 2.0, 3.3) == raster.SHORTEST_PATH_COLOR
    assert (
        pixel(img, 5.92, 1.42) == raster.AGENT_COLOR
    )  # inside the 0.18 m disc, off the heading line
    assert pixel(img, 6.2, 1.5) == raster.HEADING_COLOR  # heading 0 points east
    assert pixel(img, 5.6, 1.5) == KITCHEN_FLOOR  # beyond the disc radius


def test_topdown_array_heading_counter_clockwise(scene):
    img = raster.topdown_array(scene, agent_pose=(6.0, 1.5, math.pi / 2))
    assert pixel(img, 6.0, 1.75) == raster.HEADING_COLOR  # heading pi/2 points north (+y)
    assert pixel(img, 6.0, 1.4) == raster.AGENT_COLOR  # south half of the disc


def test_topdown_array_target_outline(scene):
    img = raster.topdown_array(scene, target="chair")
    assert pixel(img, 5.25, 3.05) == CHAIR_COLOR  # the chair itself keeps its colour
    assert pixel(img, 4.97, 3.05) == raster.TARGET_COLOR  # just west of the chair: outline
    plain = raster.topdown_array(scene)
    assert pixel(plain, 4.97, 3.05) == KITCHEN_FLOOR
    assert pixel(img, 1.3, 1.78) == BEDROOM_FLOOR  # the bed (not a target) has no outline


def test_topdown_array_cached_background_is_not_modified(scene):
    first = raster.topdown_array(scene, path=[(1.0, 2.5), (3.0, 2.5)])
    second = raster.topdown_array(scene)
    assert pixel(first, 2.0, 2.5) == raster.PATH_COLOR
    assert pixel(second, 2.0, 2.5) == BEDROOM_FLOOR
    second[:] = 0  # the caller owns the returned array
    assert pixel(raster.topdown_array(scene), 2.0, 2.5) == BEDROOM_FLOOR


def test_thin_objects_keep_one_pixel(scene):
    # A 3 cm deep picture frame is thinner than a 5 cm pixel but must not vanish from the map.
    picture = _object(10, "picture", 2, 0, 1.0, 3.87, 1.6, 3.9, 1.8, (250, 0, 250))
    scene.boxes.append(picture)
    img = raster.topdown_array(scene)
    assert np.all(img == (250, 0, 250), axis=2).sum() == 12  # 0.6 m long = 12 px, 1 px deep


def test_topdown_array_scales_with_px_per_m(scene):
    img = raster.topdown_array(scene, px_per_m=10)
    assert img.shape == (40, 80, 3)
    assert pixel(img, 2.0, 2.8, px_per_m=10) == BEDROOM_FLOOR


def test_topdown_array_accepts_poses_as_path(scene):
    poses = np.array([[1.0, 2.5, 0.0, 0.0], [3.0, 2.5, 0.0, 0.0]])
    img = raster.topdown_array(scene, path=poses)
    assert pixel(img, 2.0, 2.5) == raster.PATH_COLOR


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"agent_pose": (1.0, 2.0)}, "agent_pose"),
        ({"agent_pose": (1.0, float("nan"), 0.0)}, "agent_pose"),
        ({"path": [1.0, 2.0, 3.0]}, "path"),
        ({"target": "sofa"}, "present: bed, chair, table"),
        ({"px_per_m": 0}, "px_per_m"),
    ],
)
def test_topdown_array_bad_input(scene, kwargs, message):
    with pytest.raises(ValueError, match=message):
        raster.topdown_array(scene, **kwargs)


def test_import_does_not_load_matplotlib():
    # the env renders every step with topdown_array; it must not pay matplotlib's import time
    code = "import sys, clcot_kit.sim.raster, clcot_kit.sim.viz; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
