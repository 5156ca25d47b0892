"""The egocentric RGB-D camera: a 2.5D renderer of axis-aligned boxes, compiled with numba.

Every solid thing in a scene is an axis-aligned box (`clcot_kit.sim.scene.Box`), the floor is z = 0
and
the ceiling z = wall_height. That is enough structure to render a frame column by column instead
of triangle by triangle, which is what makes a CPU step cheap.

Geometry
--------
A pinhole camera at height `cfg.camera_height`, W x H pixels, focal length
`fx = (W / 2) / tan(hfov / 2)` and `fy = fx` (square pixels).

1. **Columns.** Image column c gets one horizontal ray at azimuth `atan((c + 0.5 - W/2) / fx)`
   to the right of the heading (headings grow counter-clockwise, so the ray's world angle is
   `heading - azimuth`). The ray is intersected with every box footprint by a 2D slab test,
   giving the horizontal distances D_in, D_out where it enters and leaves the box. They are turned
   into forward (perpendicular) distances f = D cos(azimuth), which makes the image an exact
   pinhole projection at zero pitch. The nearest full-height wall ends the search: nothing
   behind it can be seen in that column.
2. **Rows.** Inside a column we work in the vertical plane (forward, up). Pixel row r has camera
   direction (1, v_r) with `v_r = (H/2 - r - 0.5) / fy`; the pitch theta (positive looks up)
   rotates it to `(a_r, b_r) = (cos theta - v_r sin theta, sin theta + v_r cos theta)`.
   A point at camera depth t is at forward a_r t and height h + b_r t, so a vertical face at
   forward distance F is hit at `t = F / a_r` and a horizontal plane at height z at
   `t = (z - h) / b_r`.
3. **Nearest surface.** Each pixel takes the nearest of the floor (z = 0), the ceiling
   (z = wall_height) and every box hit in its column, found by a 2D slab test of the ray
   (a_r, b_r) against the box's rectangle [f_in, f_out] x [z0, z1]. So a table top is seen from
   above when looking down, a picture's underside from below, and a low object does not hide the
   wall above its height. The slab test is solved face by face: the rows whose ray slope b/a lies
   between the slopes of a face's two edges enter the box through that face, so each face
   touches only the rows it covers (a z-buffer keeps the nearest).

**Approximation.** At non-zero pitch a real camera's columns are not vertical planes (keystone):
the horizontal direction of pixel (r, c) depends a little on r. We ignore that: every row of a
column uses the column's azimuth. The image is exact at zero pitch; when pitched, vertical edges
stay vertical instead of converging and straight floor and ceiling lines bend (notebook 01 draws
the kit's edges beside a true pinhole camera's at ±30°, the pitch look_up and look_down give).
Rows that look past straight up or down (a_r <= 0, possible at a steep pitch with a tall field of
view) see only the floor or ceiling.

Depth is the camera-axis depth t (Habitat's convention: distance along the optical axis, not
along the ray), clipped to [min_depth, max_depth].

Shading
-------
So that distance and shape read in the RGB image: faces are shaded by orientation (x-facing
sides, y-facing sides, tops and bottoms differ in brightness), and every colour is multiplied by
`1 / (1 + fog * t)`. The floor takes the colour of the room under the hit point
(`Room.floor_color`, with a faint `CHECKER_TILE` checker so motion reads), the ceiling is a light
neutral, a wall takes `Room.wall_color` of the room on the viewer's side (the hit point nudged
back toward the camera), objects take `Box.color` on their sides and `Box.top_color` on top and
bottom. Pixels showing an object carry its instance id `box_id + 1`; walls, floor and ceiling
carry 0.

Looks (`clcot_kit.sim.appearance`, issue 11): a generated house is *dressed*, so those colours
are already per-instance colours, and `Scene.lighting` multiplies every colour by the light of
its room (tint x intensity x room gain) and turns the two side shades toward the main light
(`FACE_SHADE` is the neutral case). Object sides carry the pattern of `Box.pattern` (seams,
panels, stripes, ...), and every surface a grain: each `GRAIN_CELL` cell is darkened by a fixed
hashed fraction up to `CameraConfig.grain`, so it sticks to the surface as the camera moves and
the same pose always gives the same bytes. Hand-made scenes (neutral lighting, plain boxes) with
`grain=0` render exactly the flat colours above, which the tests work out on paper.

Speed
-----
`import clcot_kit.sim.camera` does not import numba (importing it is slow): the per-pixel loops
live in `clcot_kit.sim.camera_kernels` and are compiled on the first render (once; numba caches
the machine code in `__pycache__`, so later processes only load it). A steady loop should
call `render_into` with a frame from `new_frame()`: it allocates nothing, which matters because
glibc hands large temporaries back to the OS and page-faults them in again on every frame.
`benchmarks/sim_throughput.py` measures a frame at each preset's size
(benchmarks/RESULTS.md). Most of the time goes into writing pixels a column at a time (a new cache
line per pixel); boxes cost little. The pixel loops are split over `camera_kernels` (geometry)
and `camera_shading` (colours, patterns, grain).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from clcot_kit.core.config import CameraConfig
from clcot_kit.core.layout_categories import MIN_PATTERN_SIZE
from clcot_kit.sim import appearance
from clcot_kit.sim import camera_kernels as kernels
from clcot_kit.sim.camera_shading import (
    BOX_INST,
    BOX_IS_WALL,
    BOX_OCCLUDER,
    BOX_PATTERN,
    CEILING_COLOR,
    CHECKER_SHADE,
    CHECKER_TILE,
    FACE_BOTTOM,
    FACE_SHADE,
    FACE_TOP,
    FACE_X,
    FACE_Y,
    GRAIN_CELL,
    ROOM_CELL,
    ROW_V,
    SCR_ORDER,
    WALL_NUDGE,
)
from clcot_kit.sim.scene import OBJECT, WALL, Scene

__all__ = [  # the shading constants live beside the kernels that use them; re-exported here
    "CEILING_COLOR",
    "CHECKER_SHADE",
    "CHECKER_TILE",
    "DEFAULT_FLOOR_COLOR",
    "DEFAULT_WALL_COLOR",
    "FACE_BOTTOM",
    "FACE_SHADE",
    "FACE_TOP",
    "FACE_X",
    "FACE_Y",
    "GRAIN_CELL",
    "ROOM_CELL",
    "WALL_NUDGE",
    "Camera",
    "Frame",
    "visible_fraction",
]

DEFAULT_FLOOR_COLOR = (150, 150, 150)
DEFAULT_WALL_COLOR = (200, 200, 200)
"""Used where a point lies in no room (scenes without rooms, e.g. hand-made test scenes)."""


@dataclass
class Frame:
    """One RGB-D observation plus the instance map."""

    rgb: np.ndarray
    """(H, W, 3) uint8."""
    depth: np.ndarray
    """(H, W) float32, metres along the optical axis, clipped to [min_depth, max_depth]."""
    instance: np.ndarray
    """(H, W) int32: box_id + 1 of the object seen, 0 for floor, wall and ceiling."""


class Camera:
    """Renders RGB-D frames of one scene; build once per scene, then call `render` per step."""

    def __init__(self, scene: Scene, cfg: CameraConfig) -> None:
        _check_config(scene, cfg)
        self.scene, self.cfg = scene, cfg
        self.fx = 0.5 * cfg.width / math.tan(0.5 * math.radians(cfg.hfov))
        self.fy = self.fx
        azimuth = np.arctan((np.arange(cfg.width) + 0.5 - 0.5 * cfg.width) / self.fx)  # (W,)
        self._cols = np.stack([np.cos(azimuth), np.sin(azimuth)], axis=1)  # (W, 2)
        optics = (self.fy, cfg.camera_height, scene.wall_height, cfg.fog, cfg.min_depth)
        self._optics = np.array([*optics, cfg.max_depth, cfg.grain])
        self._tables = _pack_scene(scene)
        n, rows = max(len(scene.boxes), 1), cfg.height
        rows_f = np.zeros((9, rows))  # per-image-row tables, see ROW_*
        rows_f[ROW_V] = (0.5 * rows - np.arange(rows) - 0.5) / self.fy
        box_si = np.zeros((6, n), np.int64)  # per-box scratch, see SCR_*
        box_si[SCR_ORDER, : len(scene.boxes)] = np.arange(len(scene.boxes))
        hit_rgb = np.zeros((n, 6, 3))  # the boxes hit in a column: face colours and more, HIT_*
        self._work = (rows_f, np.zeros((2, rows), np.int64), np.zeros((3, n)), box_si, hit_rgb)

    def new_frame(self) -> Frame:
        """An output frame of this camera's shape, for `render_into`."""
        h, w = self.cfg.height, self.cfg.width
        return Frame(
            rgb=np.zeros((h, w, 3), np.uint8),
            depth=np.zeros((h, w), np.float32),
            instance=np.zeros((h, w), np.int32),
        )

    def render(self, x: float, y: float, heading: float, pitch: float = 0.0) -> Frame:
        """A new frame seen from (x, y) at `heading` and `pitch` (radians, positive looks up)."""
        return self.render_into(self.new_frame(), x, y, heading, pitch)

    def render_into(
        self, frame: Frame, x: float, y: float, heading: float, pitch: float = 0.0
    ) -> Frame:
        """Render into an existing frame (allocates nothing) and return it."""
        pose = (float(x), float(y), float(heading), float(pitch))
        if not (math.isfinite(sum(pose)) and abs(pose[3]) < 0.5 * math.pi):
            raise ValueError(
                f"camera pose (x, y, heading, pitch) must be finite with |pitch| < pi/2, got {pose}"
            )
        _check_frame(frame, (self.cfg.height, self.cfg.width))
        kernels.ensure_compiled()  # the first render compiles (or loads the cache)
        kernels.render_entry(
            *self._tables, *self._work, self._cols, self._optics, *pose,
            frame.rgb, frame.depth, frame.instance,
        )  # fmt: skip
        return frame


def visible_fraction(frame: Frame, instance_ids: Iterable[int]) -> float:
    """Fraction of the frame's pixels that show any of `instance_ids` (box_id + 1 values)."""
    ids = np.fromiter(instance_ids, dtype=np.int64)
    if ids.size == 0:
        return 0.0
    return float(np.isin(frame.instance, ids).mean())


def _check_frame(frame: Frame, shape: tuple[int, int]) -> None:
    # other dtypes would make numba compile a second, slower-to-start version of the kernels
    expected = {"rgb": ((*shape, 3), np.uint8), "depth": (shape, np.float32)}
    expected["instance"] = (shape, np.int32)
    for name, (want_shape, want_dtype) in expected.items():
        array = getattr(frame, name)
        if array.shape != want_shape or array.dtype != want_dtype:
            raise ValueError(
                f"frame.{name} is {array.dtype}{list(array.shape)}; this camera renders "
                f"{np.dtype(want_dtype)}{list(want_shape)} (make frames with Camera.new_frame())"
            )


def _check_config(scene: Scene, cfg: CameraConfig) -> None:
    if cfg.height < 1 or cfg.width < 1:
        raise ValueError(f"CameraConfig height/width must be >= 1, got {cfg.height}x{cfg.width}")
    if not 0.0 < cfg.hfov < 180.0:
        raise ValueError(f"CameraConfig.hfov must be in (0, 180) degrees, got {cfg.hfov}")
    if not 0.0 <= cfg.min_depth < cfg.max_depth:
        raise ValueError(
            f"CameraConfig needs 0 <= min_depth < max_depth, got {cfg.min_depth}, {cfg.max_depth}"
        )
    if not 0.0 < cfg.camera_height < scene.wall_height:
        raise ValueError(
            f"CameraConfig.camera_height {cfg.camera_height} must lie between the floor and the "
            f"ceiling of scene {scene.scene_id} (0, {scene.wall_height})"
        )
    if cfg.fog < 0.0:
        raise ValueError(f"CameraConfig.fog must be >= 0, got {cfg.fog}")
    if not 0.0 <= cfg.grain <= 1.0:
        raise ValueError(f"CameraConfig.grain must be in [0, 1], got {cfg.grain}")


def _pack_scene(scene: Scene) -> tuple[np.ndarray, ...]:
    """The scene as the flat arrays the kernels read, lit by `scene.lighting`.

    box_f (N, 13): x0, y0, x1, y1, z0, z1, side rgb, top rgb, pattern size. box_i (N, 4): see
    BOX_*. raster (ny, nx) uint8: room index per ROOM_CELL cell. room_rgb (R + 1, 6): floor rgb,
    wall rgb, the last row being the colours of "no room". shades (4,): FACE_* brightness.
    """
    n = len(scene.boxes)
    geometry = scene.box_array().reshape(n, 6)
    colors = np.array([(*b.color, *b.top_color) for b in scene.boxes], float).reshape(n, 6)
    room_rgb = np.array(
        [(*r.floor_color, *r.wall_color) for r in scene.rooms]
        + [(*DEFAULT_FLOOR_COLOR, *DEFAULT_WALL_COLOR)],
        float,
    )
    _check_colors(scene, colors, room_rgb)
    room_light, box_light = appearance.light_factors(scene)  # (R + 1, 3), (N, 3)
    # lit colours may pass 255 (a bright lamp on white): clip, so the kernels need no clamp
    colors = np.minimum(colors * np.tile(box_light, 2), 255.0)
    room_rgb = np.minimum(room_rgb * np.tile(room_light, 2), 255.0)
    codes, sizes = _patterns(scene)
    box_f = np.ascontiguousarray(np.concatenate([geometry, colors, sizes[:, None]], axis=1))
    box_i = np.zeros((n, 4), np.int64)
    box_i[:, BOX_INST] = [b.box_id + 1 if b.kind == OBJECT else 0 for b in scene.boxes]
    box_i[:, BOX_IS_WALL] = [b.kind == WALL for b in scene.boxes]
    box_i[:, BOX_PATTERN] = codes
    # a wall from floor to ceiling hides everything behind it, which ends a column's search
    full_height = (geometry[:, 4] <= 0.0) & (geometry[:, 5] >= scene.wall_height)
    box_i[:, BOX_OCCLUDER] = box_i[:, BOX_IS_WALL].astype(bool) & full_height
    shades = appearance.face_shades(scene.lighting)
    return box_f, box_i, _room_raster(scene), room_rgb, shades


def _patterns(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(N,) pattern codes and (N,) pattern sizes; a patterned box needs a size the kernels can
    divide by."""
    codes = np.zeros(len(scene.boxes), np.int64)
    sizes = np.zeros(len(scene.boxes))
    for b in scene.boxes:
        where = f"scene {scene.scene_id}: box {b.box_id}: "
        codes[b.box_id] = appearance.pattern_code(b.pattern, where)
        if codes[b.box_id] and not b.pattern_size >= MIN_PATTERN_SIZE:
            raise ValueError(
                f"{where}pattern {b.pattern!r} needs pattern_size >= {MIN_PATTERN_SIZE}, "
                f"got {b.pattern_size}"
            )
        sizes[b.box_id] = b.pattern_size
    return codes, sizes


def _check_colors(scene: Scene, box_rgb: np.ndarray, room_rgb: np.ndarray) -> None:
    """The kernels write colours straight into uint8 pixels, so they must lie in 0..255."""
    for what, table, names in (
        ("box", box_rgb, ("color", "top_color")),
        ("room", room_rgb[:-1], ("floor_color", "wall_color")),
    ):
        bad = np.flatnonzero(((table < 0) | (table > 255)).any(axis=1))
        if bad.size:
            raise ValueError(
                f"scene {scene.scene_id}: {what} {int(bad[0])} has a {names[0]} or {names[1]} "
                f"outside 0..255: {table[bad[0]].astype(int).tolist()}"
            )


def _room_raster(scene: Scene) -> np.ndarray:
    """(ny, nx) int64 index of the room under each ROOM_CELL cell; a cell in a wall or a doorway
    gets the nearest room, and every cell gets len(scene.rooms) ("no room") if there are none."""
    nx = max(int(math.ceil(scene.width / ROOM_CELL)), 1)
    ny = max(int(math.ceil(scene.depth / ROOM_CELL)), 1)
    if len(scene.rooms) > 254:
        raise ValueError(f"scene {scene.scene_id}: the camera draws at most 254 rooms")
    # uint8: the raster is read once per floor pixel, and a small one stays in the cache
    raster = np.full((ny, nx), len(scene.rooms), np.uint8)
    xs = (np.arange(nx) + 0.5) * ROOM_CELL
    ys = (np.arange(ny) + 0.5) * ROOM_CELL
    best = np.full((ny, nx), np.inf)
    for index, room in enumerate(scene.rooms):
        dx = np.maximum(np.maximum(room.x0 - xs, 0.0), xs - room.x1)  # (nx,)
        dy = np.maximum(np.maximum(room.y0 - ys, 0.0), ys - room.y1)  # (ny,)
        d = np.hypot(dx[None, :], dy[:, None])  # (ny, nx)
        closer = d < best
        raster[closer], best[closer] = index, d[closer]
    return raster
