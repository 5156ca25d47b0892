"""The top-down map as a numpy image: fast enough to draw on every step of the environment.

`topdown_array` rasterises a house with numpy alone into an (H, W, 3) uint8 image, for
`env.render("rgb_array")` and the notebook widgets; `clcot_kit.sim.viz.plot_topdown` draws the same
map with matplotlib for figures. This module also holds what the two share: the colours of the
map (and which categories a map shows, `object_swatches`, for legends) and the checks of poses,
paths and targets.

The static part (floors, walls, furniture) is drawn once per scene and cached; each call copies it
and adds the agent and paths. Image row 0 is the north edge (largest y), so the picture is
oriented like `plot_topdown`. Pixel (row r, column c) has its centre at
x = (c + 0.5) / px_per_m, y = (H - r - 0.5) / px_per_m.

Drawing order (later covers earlier): door thresholds, room floors, walls, furniture (lower boxes
first, so a tall wardrobe covers the rug in front of it), target outlines, paths, agent. Doors
show as light gaps in the dark walls: the generator leaves the wall open there.

Poses are (x, y, heading[, pitch]) in metres and radians; heading 0 looks along +x and grows
counter-clockwise.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence

import numpy as np

from clcot_kit.sim.scene import WALL, Door, Scene

WALL_COLOR = (45, 45, 50)
OUTSIDE_COLOR = (255, 255, 255)
DOOR_COLOR = (235, 230, 220)
TARGET_COLOR = (230, 30, 30)
PATH_COLOR = (20, 80, 230)  # agent path: blue (paper Fig. 3)
SHORTEST_PATH_COLOR = (20, 170, 40)  # shortest path: green
AGENT_COLOR = (255, 140, 0)
HEADING_COLOR = (20, 20, 20)
DEFAULT_AGENT_RADIUS = 0.18
# Metres a door threshold reaches either side of its segment; floors and walls drawn later trim it.
_DOOR_REACH = 0.15


# ---- input checks (shared with clcot_kit.sim.viz) ------------------------------------------------
def as_pose(agent_pose: Sequence[float]) -> tuple[float, float, float]:
    """(x, y, heading) of a finite (x, y, heading[, pitch]) pose."""
    pose = np.asarray(agent_pose, dtype=float).ravel()
    if pose.size not in (3, 4) or not np.isfinite(pose).all():
        raise ValueError(f"agent_pose must be finite (x, y, heading[, pitch]), got {agent_pose!r}")
    return float(pose[0]), float(pose[1]), float(pose[2])


def as_xy(path: object, name: str) -> np.ndarray:
    """(N, 2) float array from a sequence of (x, y) points or (x, y, heading, ...) poses."""
    xy = np.asarray(path, dtype=float)
    if xy.ndim != 2 or xy.shape[1] < 2 or not np.isfinite(xy[:, :2]).all():
        raise ValueError(f"{name} must be a sequence of finite (x, y) points, got shape {xy.shape}")
    return xy[:, :2]


def check_target(scene: Scene, target: str | None) -> None:
    """ValueError listing the categories present when `target` has no instance in the scene."""
    if target is not None and not scene.instances_of(target):
        raise ValueError(
            f"target {target!r} has no instance in scene {scene.scene_id}; "
            f"present: {', '.join(scene.categories_present())}"
        )


def door_rect(door: Door) -> tuple[float, float, float, float]:
    """The door segment thickened across its wall, (x0, y0, x1, y1)."""
    reach_x = _DOOR_REACH if door.x0 == door.x1 else 0.0  # a vertical segment crosses an x-wall
    reach_y = _DOOR_REACH if door.y0 == door.y1 else 0.0
    return door.x0 - reach_x, door.y0 - reach_y, door.x1 + reach_x, door.y1 + reach_y


def object_swatches(scenes: Scene | Sequence[Scene]) -> list[tuple[str, tuple[int, int, int]]]:
    """(category, side colour) of every object category in one or several scenes, in id order.

    The colour is read from the boxes themselves (what the maps paint), not from data/."""
    scenes = [scenes] if isinstance(scenes, Scene) else list(scenes)
    seen: dict[str, tuple[int, tuple[int, int, int]]] = {}
    for box in (b for scene in scenes for b in scene.objects):
        seen.setdefault(box.category, (box.category_id, tuple(box.color)))
    order = sorted(seen.items(), key=lambda item: (item[1][0], item[0]))
    return [(name, color) for name, (_, color) in order]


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
        raster.fill(img, door_rect(door), DOOR_COLOR)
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
    check_target(scene, target)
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
            raster.polyline(img, as_xy(xy, name), color, thickness)
    if agent_pose is not None:
        x, y, heading = as_pose(agent_pose)
        raster.disc(img, x, y, agent_radius, AGENT_COLOR)
        reach = 1.6 * agent_radius
        tip = (x + reach * math.cos(heading), y + reach * math.sin(heading))
        raster.polyline(img, np.array([(x, y), tip]), HEADING_COLOR, thickness)
    return img
