"""Static pictures of a house with matplotlib: top-down maps, RGB-D frames, distance fields.

Two ways to draw the same top-down map:

- `plot_topdown` (here) draws it with matplotlib (vector patches, room labels, a legend) for
  notebooks and figures. It reproduces the paper's Fig. 3 convention: the agent's path in blue,
  the shortest path in green.
- `topdown_array` (in `clcot_kit.sim.raster`, re-exported here) rasterises it with numpy alone into
  an (H, W, 3) uint8 image, fast enough for `env.render("rgb_array")` on every step.

Both use the same colours (`clcot_kit.sim.raster`) and drawing order: door thresholds, room floors,
walls, furniture (lower boxes first), target outlines, navgrid overlay, paths, agent.

Any map, vector or raster, can carry a legend of object colours (`add_object_legend`, or
`object_legend=True`), and the goal view points of a target (`view_points=`). Pictures of camera
frames (`show_rgbd`, `show_depth` with one colour scale in metres, instance outlines, the pitch
approximation) live in `clcot_kit.sim.viz_frames` and are re-exported here; the filmstrip of a
trajectory (RGB | depth | map per step) is `EpisodePlayer.filmstrip` in `clcot_kit.sim.widgets`.

matplotlib is imported inside the plotting functions only, so importing this module stays cheap.
Poses are (x, y, heading[, pitch]) in metres and radians; heading 0 looks along +x and grows
counter-clockwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from clcot_kit.sim.raster import (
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
    object_swatches,
    topdown_array,
)
from clcot_kit.sim.scene import OBJECT, WALL, Scene
from clcot_kit.sim.viz_frames import (
    DEPTH_CMAP,
    FrameLike,
    depth_colorbar,
    outline_instances,
    plot_room_edges,
    project_points,
    show_depth,
    show_rgbd,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.legend import Legend

__all__ = [  # the palette and topdown_array live in clcot_kit.sim.raster, the frame pictures in
    # clcot_kit.sim.viz_frames; all re-exported here, so `viz.X` reaches every picture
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
    "DEPTH_CMAP",
    "VIEW_POINT_RGBA",
    "FrameLike",
    "NavGridLike",
    "add_object_legend",
    "depth_colorbar",
    "object_swatches",
    "outline_instances",
    "plot_distance_field",
    "plot_room_edges",
    "plot_topdown",
    "project_points",
    "show_depth",
    "show_rgbd",
    "topdown_array",
]


BLOCKED_RGBA = (0.0, 0.0, 0.0, 0.35)  # navgrid overlay: dims cells the agent cannot occupy
VIEW_POINT_RGBA = (0.85, 0.0, 0.85, 0.75)  # goal view points: magenta, unlike any floor or object


class NavGridLike(Protocol):
    """What the pictures need from an occupancy grid (clcot_kit.sim.geodesic provides one)."""

    navigable: np.ndarray  # (H, W) bool, rows index y
    origin: tuple[float, float]  # (x, y) of the corner of cell [0, 0]
    cell: float  # cell size, metres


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
        # clipped, so a map zoomed in with set_xlim / set_ylim does not spill labels outside
        style = dict(ha="center", va="center", fontsize=8, zorder=7, bbox=label_box, clip_on=True)
        ax.text(*room.center, name, **style)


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


def _draw_cells(ax: Axes, navgrid: NavGridLike, cells: np.ndarray, rgba, zorder: float) -> None:
    """Paint the grid cells where `cells` (H, W) is True in one colour, the rest transparent."""
    mask, ox, oy, cell = _navgrid_parts(navgrid)
    cells = np.asarray(cells, dtype=bool)
    if cells.shape != mask.shape:
        raise ValueError(f"cell mask shape {cells.shape} must equal navgrid.navigable {mask.shape}")
    overlay = np.zeros((*mask.shape, 4))  # (H, W, RGBA), row 0 is the south edge
    overlay[cells] = rgba
    extent = (ox, ox + mask.shape[1] * cell, oy, oy + mask.shape[0] * cell)
    ax.imshow(overlay, extent=extent, origin="lower", interpolation="nearest", zorder=zorder)


def _draw_navgrid(ax: Axes, navgrid: NavGridLike) -> None:
    # Dimming the blocked cells (not tinting the free ones) keeps floor colours true and shows the
    # agent-radius margin around walls and furniture as a dark halo.
    mask = _navgrid_parts(navgrid)[0]
    _draw_cells(ax, navgrid, ~mask, BLOCKED_RGBA, zorder=3.5)


def _draw_view_points(ax: Axes, navgrid: NavGridLike, view_points: np.ndarray) -> None:
    _draw_cells(ax, navgrid, view_points, VIEW_POINT_RGBA, zorder=4.5)
    # an empty polygon: draws nothing but gives the cells a legend entry like the paths have
    ax.fill([], [], fc=VIEW_POINT_RGBA, ec="none", label="view points")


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
    view_points: np.ndarray | None = None,
    object_legend: bool = False,
) -> Axes:
    """Draw the floor plan with matplotlib and return the Axes (a new figure when `ax` is None).

    `target` names a category whose instances get a red outline and a star; `navgrid` dims the
    cells the agent's centre cannot occupy; `view_points` (an (H, W) bool mask on `navgrid`, such
    as `navgrid.goal_mask(...)`) paints those cells magenta; `path` and `shortest_path` are (x, y)
    points or poses. `object_legend` adds the colour of every object category, right of the map.
    """
    check_target(scene, target)
    if view_points is not None and navgrid is None:
        raise ValueError("view_points is a mask on a grid: pass the navgrid it was computed on")
    ax = _axes(ax)
    _draw_plan(ax, scene)
    if show_labels:
        _draw_room_labels(ax, scene)
    if target is not None:
        _draw_target(ax, scene, target)
    if navgrid is not None:
        _draw_navgrid(ax, navgrid)
    if view_points is not None:
        _draw_view_points(ax, navgrid, view_points)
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
    if object_legend:
        add_object_legend(ax, scene)
    ax.set_title(f"{scene.scene_id}" + (f" - find {target}" if target else ""))
    return ax


# ---- legend of object colours -----------------------------------------------------------------
def add_object_legend(
    where: Any, scenes: Scene | Sequence[Scene], title: str = "objects", **kwargs
) -> Legend:
    """A legend of object colours (one entry per category present) on an Axes or a Figure.

    On an Axes it goes right of the plot and keeps a legend already there (paths, agent); on a
    Figure (a row of maps sharing one legend) it goes below the plots. `kwargs` go to `legend`.
    Works over any map, including a `topdown_array` image shown with `imshow`.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    swatches = object_swatches(scenes)
    handles = [Patch(fc=_rgb(c), ec=_rgb(np.asarray(c) * 0.6), label=n) for n, c in swatches]
    if isinstance(where, Figure):
        place = dict(loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=min(len(handles), 7))
    else:
        place = dict(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
        if where.get_legend() is not None:
            where.add_artist(where.get_legend())  # a second `legend` call would replace it
    options = dict(fontsize=8, title=title, title_fontsize=8, frameon=False, **place)
    return where.legend(handles=handles, **{**options, **kwargs})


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
