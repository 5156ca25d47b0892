"""Tests for clcot_kit.viz on a hand-built two-room house (Agg backend, nothing written to disk)."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from test_raster import make_scene  # noqa: E402  (the same hand-built house)

from clcot_kit import raster, viz  # noqa: E402
from clcot_kit.scene import Scene  # noqa: E402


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


def test_viz_reexports_the_raster_map():
    # code written against the one-module viz keeps working: `from clcot_kit.viz import ...`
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
