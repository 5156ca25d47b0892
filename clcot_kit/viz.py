"""Static pictures of a house: top-down maps, RGB-D frames and geodesic distance fields.

Two ways to draw the same top-down map:

- `plot_topdown` draws it with matplotlib (vector patches, room labels, a legend) for notebooks and
  figures. It reproduces the paper's Fig. 3 convention: the agent's path in blue, the shortest path
  in green.
- `topdown_array` rasterises it with numpy alone into an (H, W, 3) uint8 image, fast enough for
  `env.render("rgb_array")` on every step. The static part (floors, walls, furniture) is drawn once
  per scene and cached; each call copies it and adds the agent and paths. Image row 0 is the north
  edge (largest y), so the picture is oriented like `plot_topdown`. Pixel (row r, column c) has its
  centre at x = (c + 0.5) / px_per_m, y = (H - r - 0.5) / px_per_m.

Drawing order (later covers earlier): door thresholds, room floors, walls, furniture (lower boxes
first, so a tall wardrobe covers the rug in front of it), target outlines, navgrid overlay,
paths, agent. Doors show as light gaps in the dark walls: the generator leaves the wall open there.

matplotlib is imported inside the plotting functions only, so code that just needs `topdown_array`
(the gymnasium env) does not pay matplotlib's import time. Poses are (x, y, heading[, pitch]) in
metres and radians; heading 0 looks along +x and grows counter-clockwise.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from clcot_kit.scene import OBJECT, WALL, Scene

if TYPE_CHECKING:
    from matplotlib.axes import Axes

WALL_COLOR = (45, 45, 50)
OUTSIDE_COLOR = (255, 255, 255)
DOOR_COLOR = (235, 230, 220)
TARGET_COLOR = (230, 30, 30)
PATH_COLOR = (20, 80, 230)  # agent path: blue (paper Fig. 3)
SHORTEST_PATH_COLOR = (20, 170, 40)  # shortest path: green
AGENT_COLOR = (255, 140, 0)
HEADING_COLOR = (20, 20, 20)
BLOCKED_RGBA = (0.0, 0.0, 0.0, 0.35)  # navgrid overlay: dims cells the agent cannot occupy
DEFAULT_AGENT_RADIUS = 0.18
# Metres a door threshold reaches either side of its segment; floors and walls drawn later trim it.
_DOOR_REACH = 0.15


class NavGridLike(Protocol):
    """What the pictures need from an occupancy grid (clcot_kit.geodesic provides one)."""

    navigable: np.ndarray  # (H, W) bool, rows index y
    origin: tuple[float, float]  # (x, y) of the corner of cell [0, 0]
    cell: float  # cell size, metres


class FrameLike(Protocol):
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres
    instance: np.ndarray  # (H, W) int32, box_id + 1


# ---- input checks -----------------------------------------------------------------------------
def _as_pose(agent_pose: Sequence[float]) -> tuple[float, float, float]:
    pose = np.asarray(agent_pose, dtype=float).ravel()
    if pose.size not in (3, 4) or not np.isfinite(pose).all():
        raise ValueError(f"agent_pose must be finite (x, y, heading[, pitch]), got {agent_pose!r}")
    return float(pose[0]), float(pose[1]), float(pose[2])


def _as_xy(path: object, name: str) -> np.ndarray:
    """(N, 2) float array from a sequence of (x, y) points or (x, y, heading, ...) poses."""
    xy = np.asarray(path, dtype=float)
    if xy.ndim != 2 or xy.shape[1] < 2 or not np.isfinite(xy[:, :2]).all():
        raise ValueError(f"{name} must be a sequence of finite (x, y) points, got shape {xy.shape}")
    return xy[:, :2]


def _check_target(scene: Scene, target: str | None) -> None:
    if target is not None and not scene.instances_of(target):
        raise ValueError(
            f"target {target!r} has no instance in scene {scene.scene_id}; "
            f"present: {', '.join(scene.categories_present())}"
        )


def _navgrid_parts(navgrid: NavGridLike) -> tuple[np.ndarray, float, float, float]:
    try:
        mask, (ox, oy), cell = np.asarray(navgrid.navigable), navgrid.origin, float(navgrid.cell)
    except (AttributeError, TypeError, ValueError):
        raise ValueError("navgrid needs .navigable (H, W) bool, .origin (x, y) and .cell") from None
    if mask.ndim != 2 or not cell > 0:
        raise ValueError(f"navgrid.navigable must be 2-D and cell > 0, got {mask.shape}, {cell}")
    return mask.astype(bool), float(ox), float(oy), cell


def _door_rect(door) -> tuple[float, float, float, float]:
    """The door segment thickened across its wall, (x0, y0, x1, y1)."""
    reach_x = _DOOR_REACH if door.x0 == door.x1 else 0.0  # a vertical segment crosses an x-wall
    reach_y = _DOOR_REACH if door.y0 == door.y1 else 0.0
    return door.x0 - reach_x, door.y0 - reach_y, door.x1 + reach_x, door.y1 + reach_y


# ---- numpy raster -----------------------------------------------------------------------------
class _Raster:
    """Maps metres to pixels for one image size; image rows run north to south."""

    def __init__(self, scene: Scene, px_per_m: float):
        if not (math.isfinite(px_per_m) and px_per_m > 0):
            raise ValueError(f"px_per_m must be a positive number, got {px_per_m!r}")
        self.ppm = float(px_per_m)
        self.height = max(1, math.ceil(scene.depth * self.ppm))
        self.width = max(1, math.ceil(scene.width * self.ppm))

    def _span(self, a: float, b: float, n: int) -> tuple[int, int]:
        """Pixels whose centres lie in [a, b); a thin box still gets the pixel under its middle."""
        i0, i1 = math.ceil(a * self.ppm - 0.5), math.ceil(b * self.ppm - 0.5)
        if i1 <= i0:
            i0 = math.floor(0.5 * (a + b) * self.ppm)
            i1 = i0 + 1
        return min(max(i0, 0), n), min(max(i1, 0), n)

    def rect(self, x0: float, y0: float, x1: float, y1: float) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1) pixel bounds of a box."""
        c0, c1 = self._span(x0, x1, self.width)
        q0, q1 = self._span(y0, y1, self.height)  # counted from the south edge
        return self.height - q1, self.height - q0, c0, c1

    def fill(self, img: np.ndarray, box_xy, color, edge_color=None) -> None:
        """Fill a box; with `edge_color`, a 1 px border of it when the box is 3+ px across."""
        r0, r1, c0, c1 = self.rect(*box_xy)
        if edge_color is None or min(r1 - r0, c1 - c0) < 3:  # thin things keep their own colour
            img[r0:r1, c0:c1] = color
        else:
            img[r0:r1, c0:c1] = edge_color
            img[r0 + 1 : r1 - 1, c0 + 1 : c1 - 1] = color

    def polyline(self, img: np.ndarray, xy: np.ndarray, color, thickness: int) -> None:
        """Draw connected segments by sampling them once per pixel of length."""
        pts = xy * self.ppm  # (N, 2) in pixel units, y up
        if len(pts) == 1:
            pts = np.repeat(pts, 2, axis=0)
        seg_len = np.hypot(*np.diff(pts, axis=0).T)
        n_samples = np.ceil(seg_len).astype(np.intp) + 1  # (N-1,), endpoints included
        seg = np.repeat(np.arange(len(seg_len)), n_samples)
        first = np.repeat(np.cumsum(n_samples) - n_samples, n_samples)
        t = (np.arange(seg.size) - first) / np.repeat(np.maximum(n_samples - 1, 1), n_samples)
        samples = pts[seg] + t[:, None] * (pts[seg + 1] - pts[seg])
        self._paint(img, samples, color, thickness)

    def _paint(self, img: np.ndarray, samples: np.ndarray, color, thickness: int) -> None:
        """Stamp a thickness x thickness square brush at each sample (S, 2) (pixel units, y up)."""
        half = (thickness - 1) // 2
        cols = np.floor(samples[:, 0]).astype(np.intp) - half  # brush's top-left corner
        rows = self.height - 1 - np.floor(samples[:, 1]).astype(np.intp) - half
        keep = (cols >= 0) & (cols <= self.width - thickness)
        keep &= (rows >= 0) & (rows <= self.height - thickness)
        corner = rows[keep] * self.width + cols[keep]  # flat pixel index, (S',)
        brush = (np.arange(thickness)[:, None] * self.width + np.arange(thickness)).ravel()
        img.reshape(-1, 3)[(corner[:, None] + brush).ravel()] = color

    def disc(self, img: np.ndarray, x: float, y: float, radius: float, color) -> None:
        cx, cy, rp = x * self.ppm, y * self.ppm, max(1.5, radius * self.ppm)
        c0, c1 = max(0, math.floor(cx - rp)), min(self.width, math.ceil(cx + rp) + 1)
        q0, q1 = max(0, math.floor(cy - rp)), min(self.height, math.ceil(cy + rp) + 1)
        dx = np.arange(c0, c1) + 0.5 - cx
        dy = np.arange(q0, q1) + 0.5 - cy
        inside = dx[None, :] ** 2 + dy[:, None] ** 2 <= rp * rp  # (rows counted from south, cols)
        block = img[self.height - q1 : self.height - q0, c0:c1]
        block[inside[::-1]] = color


def _draw_background(scene: Scene, raster: _Raster) -> np.ndarray:
    """Floors, doors, walls and furniture: everything that does not change during an episode."""
    img = np.empty((raster.height, raster.width, 3), np.uint8)
    img[:] = OUTSIDE_COLOR
    for door in scene.doors:
        raster.fill(img, _door_rect(door), DOOR_COLOR)
    for room in scene.rooms:
        raster.fill(img, (room.x0, room.y0, room.x1, room.y1), room.floor_color)
    for wall in (b for b in scene.boxes if b.kind == WALL):
        raster.fill(img, (wall.x0, wall.y0, wall.x1, wall.y1), WALL_COLOR)
    objects = sorted(scene.objects, key=lambda b: b.z1)
    for box in objects:
        edge = (np.asarray(box.color) * 0.6).astype(np.uint8)  # a darker shade: light outline
        raster.fill(img, (box.x0, box.y0, box.x1, box.y1), box.color, edge)
    img.setflags(write=False)
    return img


def _draw_targets(img: np.ndarray, raster: _Raster, scene: Scene, target: str) -> None:
    """A red frame around every instance of the target category (per call: targets change)."""
    border = max(2, round(raster.ppm / 10)) / raster.ppm
    for box in scene.instances_of(target):
        frame = (box.x0 - border, box.y0 - border, box.x1 + border, box.y1 + border)
        raster.fill(img, frame, TARGET_COLOR)
        raster.fill(img, (box.x0, box.y0, box.x1, box.y1), box.color)


_BACKGROUNDS: dict[tuple, tuple[weakref.ref, np.ndarray]] = {}
_MAX_BACKGROUNDS = 16


def _cached_background(scene: Scene, raster: _Raster) -> np.ndarray:
    """The static map of a scene, read-only; scenes are treated as immutable once drawn."""
    key = (id(scene), raster.ppm, len(scene.boxes), len(scene.rooms))
    hit = _BACKGROUNDS.get(key)
    if hit is not None and hit[0]() is scene:  # the weakref guards against a reused id()
        return hit[1]
    image = _draw_background(scene, raster)
    if len(_BACKGROUNDS) >= _MAX_BACKGROUNDS:
        _BACKGROUNDS.pop(next(iter(_BACKGROUNDS)))  # oldest first
    _BACKGROUNDS[key] = (weakref.ref(scene), image)
    return image


def topdown_array(
    scene: Scene,
    agent_pose: Sequence[float] | None = None,
    path: Sequence[Sequence[float]] | np.ndarray | None = None,
    shortest_path: Sequence[Sequence[float]] | np.ndarray | None = None,
    target: str | None = None,
    px_per_m: float = 20,
    agent_radius: float = DEFAULT_AGENT_RADIUS,
) -> np.ndarray:
    """The top-down map as a new (H, W, 3) uint8 image, H = ceil(depth * px_per_m), north up.

    Same content as `plot_topdown` without text: shortest path green, agent path blue, agent an
    orange disc of `agent_radius` with a dark heading line, target instances outlined in red.
    """
    _check_target(scene, target)
    raster = _Raster(scene, px_per_m)
    img = _cached_background(scene, raster).copy()
    if target is not None:
        _draw_targets(img, raster, scene, target)
    thickness = max(1, round(raster.ppm / 10))  # 2 px at 20 px/m
    for xy, color, name in (
        (shortest_path, SHORTEST_PATH_COLOR, "shortest_path"),
        (path, PATH_COLOR, "path"),
    ):
        if xy is not None and len(xy) > 0:
            raster.polyline(img, _as_xy(xy, name), color, thickness)
    if agent_pose is not None:
        x, y, heading = _as_pose(agent_pose)
        raster.disc(img, x, y, agent_radius, AGENT_COLOR)
        reach = 1.6 * agent_radius
        tip = (x + reach * math.cos(heading), y + reach * math.sin(heading))
        raster.polyline(img, np.array([(x, y), tip]), HEADING_COLOR, thickness)
    return img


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
    doors = [_door_rect(d) for d in scene.doors]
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

    x, y, heading = _as_pose(agent_pose)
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
    _check_target(scene, target)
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
            pts = _as_xy(xy, label)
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
        walls = [(b.x0, b.y0, b.x1, b.y1) for b in scene.boxes if b.kind == WALL]
        ax.add_collection(_rect_collection(walls, fc=_rgb(WALL_COLOR), ec="none", zorder=2))
        objects = [(b.x0, b.y0, b.x1, b.y1) for b in scene.boxes if b.kind == OBJECT]
        ax.add_collection(_rect_collection(objects, fc="none", ec="0.3", lw=0.6, zorder=2))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax
