"""Tests for clcot_kit.sim.viz on a hand-built two-room house (Agg backend, nothing written to
disk)."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from test_raster import BED_COLOR, CHAIR_COLOR, make_scene  # noqa: E402  (the same house)

from clcot_kit.sim import raster, viz  # noqa: E402
from clcot_kit.sim.scene import Scene  # noqa: E402


@pytest.fixture
def scene() -> Scene:
    return make_scene()


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def make_navgrid(scene: Scene, cell: float = 0.1, radius: float = 0.18) -> SimpleNamespace:
    """Cells whose centre is `radius` clear of every box (a stand-in for clcot_kit.sim.geodesic)."""
    h, w = round(scene.depth / cell), round(scene.width / cell)
    ys, xs = (np.mgrid[0:h, 0:w] + 0.5) * cell  # rows index y
    navigable = np.ones((h, w), bool)
    for b in scene.boxes:
        inside_x = (xs > b.x0 - radius) & (xs < b.x1 + radius)
        navigable &= ~(inside_x & (ys > b.y0 - radius) & (ys < b.y1 + radius))
    return SimpleNamespace(navigable=navigable, origin=(0.0, 0.0), cell=cell)


def test_viz_reexports_the_raster_map():
    # code written against the one-module viz keeps working: `from clcot_kit.sim.viz import ...`
    assert viz.topdown_array is raster.topdown_array
    assert viz.WALL_COLOR == raster.WALL_COLOR and viz.PATH_COLOR == (20, 80, 230)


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


# ---- view points and the legend of object colours ---------------------------------------------
def test_view_points_are_painted_on_their_cells(scene):
    grid = make_navgrid(scene)
    cells = np.zeros_like(grid.navigable)
    cells[5:8, 50:53] = True  # nine cells, about (5.1, 0.6) m
    ax = viz.plot_topdown(scene, navgrid=grid, view_points=cells)
    painted = np.asarray(ax.images[1].get_array())  # [0] dims blocked cells, [1] the view points
    assert np.array_equal(painted[..., 3] > 0, cells)
    assert painted[6, 51] == pytest.approx(viz.VIEW_POINT_RGBA)
    assert "view points" in [t.get_text() for t in ax.get_legend().get_texts()]
    with pytest.raises(ValueError, match="navgrid"):
        viz.plot_topdown(scene, view_points=cells)
    with pytest.raises(ValueError, match="cell mask shape"):
        viz.plot_topdown(scene, navgrid=grid, view_points=cells[:, :-1])


def test_object_swatches_list_the_categories_on_the_map(scene):
    # by category id (chair 0, table 1, bed 6), colours as the map paints them
    assert viz.object_swatches(scene) == [
        ("chair", CHAIR_COLOR),
        ("table", (120, 120, 60)),
        ("bed", BED_COLOR),
    ]
    other = make_scene()
    other.boxes = [b for b in other.boxes if b.category != "table"]
    assert [n for n, _ in viz.object_swatches([other])] == ["chair", "bed"]


def test_object_legend_on_a_map_keeps_the_path_legend(scene):
    ax = viz.plot_topdown(scene, target="chair", path=[(1.0, 2.5), (5.0, 2.0)], object_legend=True)
    legends = [a for a in ax.get_children() if isinstance(a, matplotlib.legend.Legend)]
    assert len(legends) == 2  # the path / target legend survived the second `legend` call
    objects = ax.get_legend()
    assert [t.get_text() for t in objects.get_texts()] == ["chair", "table", "bed"]
    assert objects.get_title().get_text() == "objects"
    faces = [h.get_facecolor()[:3] for h in objects.legend_handles]
    assert faces[2] == pytest.approx(np.array(BED_COLOR) / 255)


def test_object_legend_on_a_figure_is_the_union_of_its_maps(scene):
    other = make_scene()
    other.boxes = [b for b in other.boxes if b.category != "bed"]
    fig, axes = plt.subplots(1, 2)
    axes[0].imshow(raster.topdown_array(other))  # raster maps take the same legend
    viz.plot_topdown(scene, ax=axes[1])
    legend = viz.add_object_legend(fig, [other, scene])
    assert legend in fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["chair", "table", "bed"]


# ---- frames -----------------------------------------------------------------------------------
def test_show_depth_fixed_scale_and_obs_shape():
    fig, axes = plt.subplots(1, 2)
    near = np.full((6, 8, 1), 1.0, np.float32)  # obs["depth"] is (H, W, 1)
    image = viz.show_depth(axes[0], near, (0.5, 5.0), colorbar=False)
    assert image.get_clim() == (0.5, 5.0) and image.get_array().shape == (6, 8)
    assert len(fig.axes) == 2  # no colour bar asked for
    far = viz.show_depth(axes[1], np.full((6, 8), 4.0, np.float32), colorbar=False)
    # one scale: 1 m and 4 m get different colours although each image is constant
    assert not np.allclose(image.to_rgba(1.0), far.to_rgba(4.0))
    bar = viz.depth_colorbar(far, list(axes))
    assert bar.ax.get_ylabel() == "depth (m)" and len(fig.axes) == 3
    with pytest.raises(ValueError, match="depth_range"):
        viz.show_depth(axes[0], near, (5.0, 0.5))


def test_outline_instances_marks_the_object_pixels():
    _, ax = plt.subplots()
    instance = np.zeros((10, 10), np.int32)
    instance[2:5, 3:7] = 8
    instance[7:9, 1:3] = 9
    shown = viz.outline_instances(ax, instance, [8])
    assert shown.sum() == 12 and shown[3, 4] and not shown[8, 2]
    assert len(ax.collections) == 1  # one contour set
    assert not viz.outline_instances(ax, instance, [42]).any()  # nothing to outline: no warning


# ---- the pitch approximation ------------------------------------------------------------------
CAMERA = SimpleNamespace(width=64, height=48, hfov=79.0, camera_height=0.88)


def test_project_points_exact_and_kit_agree_at_zero_pitch():
    pose = (1.0, 2.0, 0.3, 0.0)
    pts = np.array([[3.0, 2.5, 0.0], [2.5, 1.2, 2.0], [4.0, 3.5, 0.88]])
    exact = viz.project_points(pts, pose, CAMERA, exact=True)
    kit = viz.project_points(pts, pose, CAMERA, exact=False)
    assert np.allclose(exact, kit)
    ahead = [1.0 + 2.0 * np.cos(0.3), 2.0 + 2.0 * np.sin(0.3), 0.88]  # on the optical axis
    assert viz.project_points([ahead], pose, CAMERA)[0] == pytest.approx([31.5, 23.5])
    behind = [1.0 - 2.0 * np.cos(0.3), 2.0 - 2.0 * np.sin(0.3), 0.0]
    assert np.isnan(viz.project_points([behind], pose, CAMERA)).all()


def test_project_points_differ_off_centre_when_pitched():
    pitch = np.radians(-30)  # one look_down
    pts = np.array([[3.0, 2.0, 0.0], [3.0, 0.8, 0.0]])  # straight ahead; 1.2 m to the right
    exact = viz.project_points(pts, (1.0, 2.0, 0.0, pitch), CAMERA, exact=True)
    kit = viz.project_points(pts, (1.0, 2.0, 0.0, pitch), CAMERA, exact=False)
    assert exact[0] == pytest.approx(kit[0])  # the centre column is exact at any pitch
    # the kit keeps the level camera's column; a pitched pinhole moves the point sideways
    assert kit[1, 0] - exact[1, 0] > 1.5 and exact[1, 1] == pytest.approx(kit[1, 1])
    assert exact[1, 0] > 31.5  # both put it right of centre


def test_kit_projection_matches_the_renderer(scene):
    from clcot_kit.core.config import CameraConfig
    from clcot_kit.sim.camera import Camera

    cfg = CameraConfig(height=48, width=64)
    pose = (3.3, 2.9, np.arctan2(1.0 - 2.9, 1.3 - 3.3), np.radians(-30))
    frame = Camera(scene, cfg).render(*pose)
    # points just inside the bed's two faces that look at the camera (north and east), mid-height
    s = np.linspace(0.1, 0.9, 9)
    north = np.column_stack([0.3 + 2.0 * s, np.full(9, 1.69), np.full(9, 0.3)])
    east = np.column_stack([np.full(9, 2.29), 0.3 + 1.4 * s, np.full(9, 0.3)])
    for exact, least in ((False, 1.0), (True, 0.0)):
        px = np.rint(viz.project_points(np.vstack([north, east]), pose, cfg, exact)).astype(int)
        on_bed = frame.instance[px[:, 1], px[:, 0]] == 7  # the bed is box 6
        assert on_bed.mean() >= least
    _, ax = plt.subplots()
    pixels = viz.plot_room_edges(ax, (0.1, 0.1, 3.95, 3.9), 2.5, pose, cfg, exact=False)
    assert pixels.shape == (8, 200, 2) and len(ax.lines) == 8
    assert ax.get_xlim() == (-0.5, 63.5) and ax.get_ylim() == (47.5, -0.5)
