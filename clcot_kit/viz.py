"""Static pictures of a house with matplotlib: top-down maps, RGB-D frames, distance fields.

Two ways to draw the same top-down map:

- `plot_topdown` (here) draws it with matplotlib (vector patches, room labels, a legend) for
  notebooks and figures. It reproduces the paper's Fig. 3 convention: the agent's path in blue,
  the shortest path in green.
- `topdown_array` (in `clcot_kit.raster`, re-exported here) rasterises it with numpy alone into an
  (H, W, 3) uint8 image, fast enough for `env.render("rgb_array")` on every step.

Both use the same colours (`clcot_kit.raster`) and drawing order: door thresholds, room floors,
walls, furniture (lower boxes first), target outlines, navgrid overlay, paths, agent.

matplotlib is imported inside the plotting functions only, so importing this module stays cheap.
Poses are (x, y, heading[, pitch]) in metres and radians; heading 0 looks along +x and grows
counter-clockwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from clcot_kit.raster import (
    AGENT_COLOR,
    DEFAULT_AGENT_RADIUS,
    DOOR_COLOR,
    HEADING_COLOR,
    OUTSIDE_COLOR,
    PATH_COLOR,
    SHORTEST_PATH_COLOR,
    TARGET_COLOR,
    WALL_COLOR,
    as_pose,
    as_xy,
    check_target,
    door_rect,
    topdown_array,
)
from clcot_kit.scene import OBJECT, WALL, Scene

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [  # the palette and topdown_array live in clcot_kit.raster; re-exported here
    "AGENT_COLOR",
    "BLOCKED_RGBA",
    "DEFAULT_AGENT_RADIUS",
    "DOOR_COLOR",
    "HEADING_COLOR",
    "OUTSIDE_COLOR",
    "PATH_COLOR",
    "SHORTEST_PATH_COLOR",
    "TARGET_COLOR",
    "WALL_COLOR",
    "FrameLike",
    "NavGridLike",
    "plot_distance_field",
    "plot_topdown",
    "show_rgbd",
    "topdown_array",
]


BLOCKED_RGBA = (0.0, 0.0, 0.0, 0.35)  # navgrid overlay: dims cells the agent cannot occupy


class NavGridLike(Protocol):
    """What the pictures need from an occupancy grid (clcot_kit.geodesic provides one)."""

    navigable: np.ndarray  # (H, W) bool, rows index y
    origin: tuple[float, float]  # (x, y) of the corner of cell [0, 0]
    cell: float  # cell size, metres


class FrameLike(Protocol):
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres
    instance: np.ndarray  # (H, W) int32, box_id + 1


def _navgrid_parts(navgrid: NavGridLike) -> tuple[np.ndarray, float, float, float]:
    try:
        mask, (ox, oy), cell = np.asarray(navgrid.navigable), navgrid.origin, float(navgrid.cell)
    except (AttributeError, TypeError, ValueError):
        raise ValueError("navgrid needs .navigable (H, W) bool, .origin (x, y) and .cell") from None
    if mask.ndim != 2 or not cell > 0:
        raise ValueError(f"navgrid.navigable must be 2-D and cell > 0, got {mask.shape}, {cell}")
    return mask.astype(bool), float(ox), float(oy), cell


# ---- matplotlib -------------------------------------------------------------------------------
def _axes(ax: Axes | None, figsize=(7, 6)) -> Axes:
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize)
    return ax


def _rgb(color) -> tuple[float, float, float]:
    return tuple(c / 255.0 for c in color)


def _rect_collection(boxes, **kwargs):
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    patches = [Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1]) for b in boxes]
    return PatchCollection(patches, **kwargs)


def _draw_plan(ax: Axes, scene: Scene) -> None:
    """Doors, floors, walls and furniture as patch collections (one per layer, fast to draw)."""
    doors = [door_rect(d) for d in scene.doors]
    ax.add_collection(_rect_collection(doors, fc=_rgb(DOOR_COLOR), ec="none", zorder=0.5))
    rooms = [(r.x0, r.y0, r.x1, r.y1) for r in scene.rooms]
    floors = [_rgb(r.floor_color) for r in scene.rooms]
    ax.add_collection(_rect_collection(rooms, fc=floors, ec="none", zorder=1))
    walls = [(b.x0, b.y0, b.x1, b.y1) for b in scene.boxes if b.kind == WALL]
    ax.add_collection(_rect_collection(walls, fc=_rgb(WALL_COLOR), ec="none", zorder=2))
    objects = sorted(scene.objects, key=lambda b: b.z1)
    footprints = [(b.x0, b.y0, b.x1, b.y1) for b in objects]
    fills = [_rgb(b.color) for b in objects]
    edges = [_rgb(np.asarray(b.color) * 0.6) for b in objects]  # a darker shade: light outline
    ax.add_collection(_rect_collection(footprints, fc=fills, ec=edges, lw=0.6, zorder=3))


def _draw_room_labels(ax: Axes, scene: Scene) -> None:
    label_box = dict(fc="white", ec="none", alpha=0.6, pad=1)
    for room in scene.rooms:
        name = room.room_type.replace("_", " ")
        ax.text(*room.center, name, ha="center", va="center", fontsize=8, zorder=7, bbox=label_box)


def _draw_target(ax: Axes, scene: Scene, target: str) -> None:
    goals = scene.instances_of(target)
    outlines = [(b.x0, b.y0, b.x1, b.y1) for b in goals]
    red = _rgb(TARGET_COLOR)
    ax.add_collection(_rect_collection(outlines, fc="none", ec=red, lw=2.5, zorder=4))
    centers = np.array([b.center for b in goals])  # (K, 2)
    ax.scatter(
        *centers.T,
        marker="*",
        s=160,
        c=[red],
        edgecolors="white",
        linewidths=0.8,
        zorder=6,
        label=f"target: {target}",
    )


def _draw_navgrid(ax: Axes, navgrid: NavGridLike) -> None:
    mask, ox, oy, cell = _navgrid_parts(navgrid)
    # Dimming the blocked cells (not tinting the free ones) keeps floor colours true and shows the
    # agent-radius margin around walls and furniture as a dark halo.
    overlay = np.zeros((*mask.shape, 4))  # (H, W, RGBA), row 0 is the south edge
    overlay[~mask] = BLOCKED_RGBA
    extent = (ox, ox + mask.shape[1] * cell, oy, oy + mask.shape[0] * cell)
    ax.imshow(overlay, extent=extent, origin="lower", interpolation="nearest", zorder=3.5)


def _draw_agent(ax: Axes, agent_pose: Sequence[float], radius: float) -> None:
    from matplotlib.patches import Circle

    x, y, heading = as_pose(agent_pose)
    ax.add_patch(
        Circle((x, y), radius, fc=_rgb(AGENT_COLOR), ec="black", lw=0.8, zorder=8, label="agent")
    )
    dx, dy = 1.8 * radius * math.cos(heading), 1.8 * radius * math.sin(heading)
    ax.annotate(
        "",
        xy=(x + dx, y + dy),
        xytext=(x, y),
        zorder=9,
        arrowprops=dict(arrowstyle="-|>", color=_rgb(HEADING_COLOR), lw=1.5),
    )


def _finish_map(ax: Axes, scene: Scene) -> None:
    ax.set_xlim(-0.2, scene.width + 0.2)
    ax.set_ylim(-0.2, scene.depth + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_topdown(
    scene: Scene,
    ax: Axes | None = None,
    navgrid: NavGridLike | None = None,
    target: str | None = None,
    agent_pose: Sequence[float] | None = None,
    path: Sequence[Sequence[float]] | np.ndarray | None = None,
    shortest_path: Sequence[Sequence[float]] | np.ndarray | None = None,
    show_labels: bool = True,
    agent_radius: float = DEFAULT_AGENT_RADIUS,
) -> Axes:
    """Draw the floor plan with matplotlib and return the Axes (a new figure when `ax` is None).

    `target` names a category whose instances get a red outline and a star; `navgrid` dims the
    cells the agent's centre cannot occupy; `path` and `shortest_path` are (x, y) points or
    poses.
    """
    check_target(scene, target)
    ax = _axes(ax)
    _draw_plan(ax, scene)
    if show_labels:
        _draw_room_labels(ax, scene)
    if target is not None:
        _draw_target(ax, scene, target)
    if navgrid is not None:
        _draw_navgrid(ax, navgrid)
    for xy, color, label in (
        (shortest_path, SHORTEST_PATH_COLOR, "shortest path"),
        (path, PATH_COLOR, "agent path"),
    ):
        if xy is not None and len(xy) > 0:
            pts = as_xy(xy, label)
            ax.plot(*pts.T, color=_rgb(color), lw=2, zorder=5, label=label)
    if agent_pose is not None:
        _draw_agent(ax, agent_pose, agent_radius)
    _finish_map(ax, scene)
    if ax.get_legend_handles_labels()[1]:
        ax.legend(loc="best", fontsize=8, framealpha=0.85)
    ax.set_title(f"{scene.scene_id}" + (f" - find {target}" if target else ""))
    return ax


def show_rgbd(
    frame: FrameLike, ax: Sequence[Axes] | None = None, title: str | None = None
) -> tuple[Axes, Axes]:
    """RGB and depth side by side, depth with a colour bar in metres; returns (ax_rgb, ax_depth).

    `ax` may be a pair of Axes to draw into; by default a new 1x2 figure is made.
    """
    rgb, depth = np.asarray(frame.rgb), np.asarray(frame.depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"frame.rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"frame.depth must be (H, W) = {rgb.shape[:2]}, got {depth.shape}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    if len(ax) != 2:
        raise ValueError(f"show_rgbd draws into two Axes (RGB, depth), got {len(ax)}")
    ax_rgb, ax_depth = ax
    ax_rgb.imshow(rgb)
    ax_rgb.set_title(f"{title}: RGB" if title else "RGB")
    image = ax_depth.imshow(depth, cmap="viridis")
    ax_depth.set_title("depth")
    ax_depth.figure.colorbar(image, ax=ax_depth, label="depth (m)", fraction=0.046, pad=0.04)
    for a in (ax_rgb, ax_depth):
        a.set_xticks([])
        a.set_yticks([])
    return ax_rgb, ax_depth


def plot_distance_field(
    navgrid: NavGridLike, field: np.ndarray, ax: Axes | None = None, scene: Scene | None = None
) -> Axes:
    """Heat map of a geodesic distance field on the grid (unreachable = inf, left blank).

    With `scene`, walls are drawn dark and furniture outlined on top, for orientation.
    """
    import matplotlib

    mask, ox, oy, cell = _navgrid_parts(navgrid)
    field = np.asarray(field, dtype=float)
    if field.shape != mask.shape:
        raise ValueError(f"field shape {field.shape} must equal navgrid.navigable {mask.shape}")
    ax = _axes(ax)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad=(0, 0, 0, 0))  # invalid -> blank
    extent = (ox, ox + mask.shape[1] * cell, oy, oy + mask.shape[0] * cell)
    image = ax.imshow(
        np.ma.masked_invalid(field),
        cmap=cmap,
        extent=extent,
        origin="lower",
        interpolation="nearest",
        zorder=1,
    )
    ax.figure.colorbar(image, ax=ax, label="geodesic distance (m)", fraction=0.046, pad=0.04)
    if scene is not None:
        _draw_outlines(ax, scene)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def _draw_outlines(ax: Axes, scene: Scene) -> None:
    """Walls dark and furniture outlined, over a heat map, for orientation."""
    walls = [(b.x0, b.y0, b.x1, b.y1) for b in scene.boxes if b.kind == WALL]
    ax.add_collection(_rect_collection(walls, fc=_rgb(WALL_COLOR), ec="none", zorder=2))
    objects = [(b.x0, b.y0, b.x1, b.y1) for b in scene.boxes if b.kind == OBJECT]
    ax.add_collection(_rect_collection(objects, fc="none", ec="0.3", lw=0.6, zorder=2))
