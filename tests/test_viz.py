"""Tests for clcot_kit.viz on a hand-built two-room house (Agg backend, nothing written to disk)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from clcot_kit import viz  # noqa: E402
from clcot_kit.scene import OBJECT, WALL, Box, Door, Room, Scene  # noqa: E402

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


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def make_navgrid(scene: Scene, cell: float = 0.1, radius: float = 0.18) -> SimpleNamespace:
    """Cells whose centre is `radius` clear of every box (a stand-in for clcot_kit.geodesic)."""
    h, w = round(scene.depth / cell), round(scene.width / cell)
    ys, xs = (np.mgrid[0:h, 0:w] + 0.5) * cell  # rows index y
    navigable = np.ones((h, w), bool)
    for b in scene.boxes:
        inside_x = (xs > b.x0 - radius) & (xs < b.x1 + radius)
        navigable &= ~(inside_x & (ys > b.y0 - radius) & (ys < b.y1 + radius))
    return SimpleNamespace(navigable=navigable, origin=(0.0, 0.0), cell=cell)


# ---- topdown_array ----------------------------------------------------------------------------
def test_topdown_array_shape_and_static_colours(scene):
    img = viz.topdown_array(scene)
    assert img.shape == (80, 160, 3) and img.dtype == np.uint8
    assert pixel(img, 2.0, 2.8) == BEDROOM_FLOOR  # bedroom, clear of the bed
    assert pixel(img, 5.0, 1.5) == KITCHEN_FLOOR
    assert pixel(img, 4.0, 0.8) == viz.WALL_COLOR  # interior wall below the door
    assert pixel(img, 4.0, 2.0) == viz.DOOR_COLOR  # the door gap is not wall
    assert pixel(img, 1.3, 1.0) == BED_COLOR  # inside the bed footprint
    assert pixel(img, 0.05, 2.0) == viz.WALL_COLOR  # west exterior wall


def test_topdown_array_is_north_up(scene):
    # The bed is in the south-west: it must appear in the bottom-left quarter of the image.
    img = viz.topdown_array(scene)
    is_bed = np.all(img == BED_COLOR, axis=2)
    rows, cols = np.nonzero(is_bed)
    assert rows.min() > img.shape[0] // 2 and cols.max() < img.shape[1] // 2


def test_topdown_array_paths_and_agent(scene):
    path = [(1.0, 2.5), (3.0, 2.5), (5.0, 2.0)]
    shortest = [(1.0, 3.3), (3.5, 3.3)]
    img = viz.topdown_array(scene, agent_pose=(6.0, 1.5, 0.0), path=path, shortest_path=shortest)
    assert pixel(img, 2.0, 2.5) == viz.PATH_COLOR
    r, g, b = viz.PATH_COLOR
    assert b > 2 * max(r, g)  # the agent path is blue
    assert pixel(img, 2.0, 3.3) == viz.SHORTEST_PATH_COLOR
    assert pixel(img, 5.92, 1.42) == viz.AGENT_COLOR  # inside the 0.18 m disc, off the heading line
    assert pixel(img, 6.2, 1.5) == viz.HEADING_COLOR  # heading 0 points east
    assert pixel(img, 5.6, 1.5) == KITCHEN_FLOOR  # beyond the disc radius


def test_topdown_array_heading_counter_clockwise(scene):
    img = viz.topdown_array(scene, agent_pose=(6.0, 1.5, math.pi / 2))
    assert pixel(img, 6.0, 1.75) == viz.HEADING_COLOR  # heading pi/2 points north (+y)
    assert pixel(img, 6.0, 1.4) == viz.AGENT_COLOR  # south half of the disc


def test_topdown_array_target_outline(scene):
    img = viz.topdown_array(scene, target="chair")
    assert pixel(img, 5.25, 3.05) == CHAIR_COLOR  # the chair itself keeps its colour
    assert pixel(img, 4.97, 3.05) == viz.TARGET_COLOR  # just west of the chair: outline
    plain = viz.topdown_array(scene)
    assert pixel(plain, 4.97, 3.05) == KITCHEN_FLOOR
    assert pixel(img, 1.3, 1.78) == BEDROOM_FLOOR  # the bed (not a target) has no outline


def test_topdown_array_cached_background_is_not_modified(scene):
    first = viz.topdown_array(scene, path=[(1.0, 2.5), (3.0, 2.5)])
    second = viz.topdown_array(scene)
    assert pixel(first, 2.0, 2.5) == viz.PATH_COLOR
    assert pixel(second, 2.0, 2.5) == BEDROOM_FLOOR
    second[:] = 0  # the caller owns the returned array
    assert pixel(viz.topdown_array(scene), 2.0, 2.5) == BEDROOM_FLOOR


def test_thin_objects_keep_one_pixel(scene):
    # A 3 cm deep picture frame is thinner than a 5 cm pixel but must not vanish from the map.
    picture = _object(10, "picture", 2, 0, 1.0, 3.87, 1.6, 3.9, 1.8, (250, 0, 250))
    scene.boxes.append(picture)
    img = viz.topdown_array(scene)
    assert np.all(img == (250, 0, 250), axis=2).sum() == 12  # 0.6 m long = 12 px, 1 px deep


def test_topdown_array_scales_with_px_per_m(scene):
    img = viz.topdown_array(scene, px_per_m=10)
    assert img.shape == (40, 80, 3)
    assert pixel(img, 2.0, 2.8, px_per_m=10) == BEDROOM_FLOOR


def test_topdown_array_accepts_poses_as_path(scene):
    poses = np.array([[1.0, 2.5, 0.0, 0.0], [3.0, 2.5, 0.0, 0.0]])
    img = viz.topdown_array(scene, path=poses)
    assert pixel(img, 2.0, 2.5) == viz.PATH_COLOR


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
        viz.topdown_array(scene, **kwargs)


# ---- matplotlib -------------------------------------------------------------------------------
def test_plot_topdown_draws_everything(scene):
    ax = viz.plot_topdown(
        scene,
        navgrid=make_navgrid(scene),
        target="chair",
        agent_pose=(6.0, 1.5, 0.5),
        path=[(1.0, 2.5), (5.0, 2.0)],
        shortest_path=[(1.0, 2.5), (4.0, 2.0), (5.0, 2.0)],
    )
    texts = {t.get_text() for t in ax.texts}
    assert {"bedroom", "kitchen"} <= texts
    lines = {line.get_label(): line for line in ax.lines}
    assert np.allclose(lines["agent path"].get_color(), np.array(viz.PATH_COLOR) / 255)
    assert np.allclose(lines["shortest path"].get_color(), np.array(viz.SHORTEST_PATH_COLOR) / 255)
    star = next(c for c in ax.collections if c.get_label() == "target: chair")
    assert len(star.get_offsets()) == 2  # one star per chair
    assert len(ax.images) == 1  # the navigable overlay
    circles = [p for p in ax.patches if isinstance(p, matplotlib.patches.Circle)]
    assert len(circles) == 1 and circles[0].get_radius() == pytest.approx(0.18)
    assert ax.get_aspect() == 1.0
    assert ax.get_legend() is not None
    ax.figure.canvas.draw()  # the whole figure renders without error


def test_plot_topdown_into_given_axes_without_labels(scene):
    _, ax = plt.subplots()
    assert viz.plot_topdown(scene, ax=ax, show_labels=False) is ax
    assert not ax.texts
    walls = ax.collections[2]  # doors, floors, walls, furniture
    assert len(walls.get_paths()) == 6
    assert ax.get_xlim()[1] > scene.width


def test_navgrid_overlay_dims_blocked_cells(scene):
    grid = make_navgrid(scene)
    ax = viz.plot_topdown(scene, navgrid=grid)
    overlay = ax.images[0]
    assert overlay.get_extent() == pytest.approx([0.0, 8.0, 0.0, 4.0])
    alpha = np.asarray(overlay.get_array())[..., 3]  # (H, W), row 0 = south, like the grid
    assert (alpha[grid.navigable] == 0).all() and (alpha[~grid.navigable] > 0).all()
    assert alpha[round(1.0 / grid.cell), round(1.3 / grid.cell)] > 0  # under the bed: blocked


def test_show_rgbd(scene):
    depth = np.linspace(0.5, 5.0, 12 * 16, dtype=np.float32).reshape(12, 16)
    frame = SimpleNamespace(
        rgb=np.full((12, 16, 3), 128, np.uint8), depth=depth, instance=np.zeros((12, 16), np.int32)
    )
    ax_rgb, ax_depth = viz.show_rgbd(frame, title="step 3")
    assert ax_rgb.get_title() == "step 3: RGB"
    assert ax_depth.images[0].get_clim() == pytest.approx((0.5, 5.0))
    assert len(ax_depth.figure.axes) == 3  # RGB, depth and the colour bar
    assert ax_depth.figure.axes[2].get_ylabel() == "depth (m)"


def test_show_rgbd_bad_frame():
    frame = SimpleNamespace(
        rgb=np.zeros((12, 16, 3), np.uint8), depth=np.zeros((12, 15), np.float32), instance=None
    )
    with pytest.raises(ValueError, match="frame.depth"):
        viz.show_rgbd(frame)


def test_plot_distance_field_leaves_inf_blank(scene):
    grid = make_navgrid(scene)
    straight = np.hypot(*np.indices(grid.navigable.shape)) * grid.cell  # from the south-west corner
    field = np.where(grid.navigable, straight, np.inf)
    ax = viz.plot_distance_field(grid, field, scene=scene)
    data = ax.images[0].get_array()
    assert data.mask[~grid.navigable].all() and not data.mask[grid.navigable].any()
    rgba = ax.images[0].to_rgba(data)
    assert (rgba[~grid.navigable][:, 3] == 0).all()  # unreachable cells are transparent
    assert ax.images[0].get_extent() == pytest.approx([0.0, 8.0, 0.0, 4.0])
    with pytest.raises(ValueError, match="field shape"):
        viz.plot_distance_field(grid, field[:, :-1])
