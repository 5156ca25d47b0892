"""The egocentric RGB-D camera: a 2.5D renderer of axis-aligned boxes, compiled with numba.

Every solid thing in a scene is an axis-aligned box (`clcot_kit.scene.Box`), the floor is z = 0 and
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
stay vertical instead of converging and straight floor lines bend a little (most at +-60 degrees).
Rows that look past straight up or down (a_r <= 0, possible at 60 degrees of pitch with a tall
field of view) see only the floor or ceiling.

Depth is the camera-axis depth t (Habitat's convention: distance along the optical axis, not
along the ray), clipped to [min_depth, max_depth].

Shading
-------
So that distance and shape read in the RGB image: faces are shaded by orientation (x-facing
sides, y-facing sides, tops and bottoms differ in brightness), and every colour is multiplied by
`1 / (1 + fog * t)`. The floor takes the colour of the room under the hit point
(`Room.floor_color`, with a faint 0.5 m checker so motion reads), the ceiling is a light
neutral, a wall takes `Room.wall_color` of the room on the viewer's side (the hit point nudged
back toward the camera), objects take `Box.color` on their sides and `Box.top_color` on top and
bottom. Pixels showing an object carry its instance id `box_id + 1`; walls, floor and ceiling
carry 0.

Speed
-----
`import clcot_kit.camera` does not import numba (that alone costs ~0.4 s): the kernels are
compiled on the first render (~6 s once; numba caches the machine code in `__pycache__`, so later
processes load it in ~0.8 s). A steady loop should call `render_into` with a frame from
`new_frame()`: it allocates nothing, which matters because glibc hands large temporaries back to
the OS and page-faults them in again on every frame (NOTES.md). Measured on one 2 GHz core with
~135 boxes: 64x64 ~0.07 ms, 128x128 ~0.2 ms, 480x640 ~3 ms a frame. Most of the time goes into
writing pixels a column at a time (a new cache line per pixel); boxes cost little.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from clcot_kit.config import CameraConfig
from clcot_kit.scene import OBJECT, WALL, Scene

CEILING_COLOR = (226, 224, 218)
"""The ceiling is one light neutral everywhere."""
DEFAULT_FLOOR_COLOR = (150, 150, 150)
DEFAULT_WALL_COLOR = (200, 200, 200)
"""Used where a point lies in no room (scenes without rooms, e.g. hand-made test scenes)."""

ROOM_CELL = 0.05
"""Cell of the room-id raster used for floor and wall colours, metres."""
WALL_NUDGE = 0.075
"""A wall hit point is moved this far off the face, toward the camera, to find the viewer's room."""
CHECKER_TILE = 0.5
CHECKER_SHADE = 0.93
"""Floor tiles of 0.5 m alternate between full and 93 % brightness."""

# Brightness of a face by orientation (index = face code below).
FACE_SHADE = (1.0, 0.78, 0.92, 0.62)
FACE_X, FACE_Y, FACE_TOP, FACE_BOTTOM = 0, 1, 2, 3
# Per-pixel surface codes; a box face is coded hit_index * 4 + face (>= 0).
CODE_VOID, CODE_FLOOR, CODE_CEILING = -1, -2, -3

_BIG = 1e30


@dataclass
class Frame:
    """One RGB-D observation plus the instance map."""

    rgb: np.ndarray
    """(H, W, 3) uint8."""
    depth: np.ndarray
    """(H, W) float32, metres along the optical axis, clipped to [min_depth, max_depth]."""
    instance: np.ndarray
    """(H, W) int32: box_id + 1 of the object seen, 0 for floor, wall and ceiling."""


# Layout of the packed arrays the kernels share (module constants are compile-time constants).
BOX_INST, BOX_IS_WALL, BOX_OCCLUDER = 0, 1, 2  # columns of the (N, 3) int box table
SCR_DIST, SCR_D_IN, SCR_D_OUT = 0, 1, 2  # rows of the (3, N) float per-box scratch
# rows of the (6, N) int per-box scratch
SCR_ORDER, SCR_VISIBLE, SCR_COL_FIRST, SCR_COL_LAST, SCR_HIT_BOX, SCR_HIT_FACE = range(6)
# rows of the (7, H) float per-image-row table
ROW_V, ROW_INV_A, ROW_INV_B, ROW_T_PLANE, ROW_LIGHT, ROW_REACH, ROW_T = range(7)
ROW_CODE_PLANE, ROW_CODE = 0, 1  # rows of the (2, H) int per-image-row table


# ---- kernels (plain Python here, compiled by numba on first use; see _ensure_compiled) -------
def _prepare_rows(rows_f, rows_i, pitch, cam_h, wall_h, fog):
    """Per image row: the ray (a_r, b_r) at this pitch, and the floor or ceiling it sees."""
    c, s = math.cos(pitch), math.sin(pitch)
    for r in range(rows_f.shape[1]):
        v = rows_f[ROW_V, r]
        a, b = c - v * s, s + v * c
        # a row looking past vertical (a <= 0) gets a huge 1/a, so no vertical face wins there
        rows_f[ROW_INV_A, r] = 1.0 / a if a > 1e-9 else 1e18
        rows_f[ROW_INV_B, r] = 1.0 / b if abs(b) > 1e-12 else math.copysign(1e18, b)
        if b > 1e-12:
            t, code = (wall_h - cam_h) / b, CODE_CEILING
        elif b < -1e-12:
            t, code = -cam_h / b, CODE_FLOOR
        else:
            t, code = _BIG, CODE_VOID
        rows_f[ROW_T_PLANE, r], rows_i[ROW_CODE_PLANE, r] = t, code
        rows_f[ROW_LIGHT, r] = 1.0 / (1.0 + fog * t)  # floor and ceiling depth depend on r only
        rows_f[ROW_REACH, r] = a * t  # forward distance of that floor or ceiling point


def _column_span(box, cx, cy, ch, sh, fx, cols):
    """First and last image column the footprint can cover (first > last: not in view)."""
    lo, hi, behind = _BIG, -_BIG, 0
    for k in range(4):
        px = (box[0] if k < 2 else box[2]) - cx
        py = (box[1] if k % 2 == 0 else box[3]) - cy
        forward, right = px * ch + py * sh, px * sh - py * ch
        if forward <= 1e-6:
            behind += 1
            continue
        x = 0.5 * cols - 0.5 + fx * right / forward  # fractional column of the corner
        lo, hi = min(lo, x), max(hi, x)
    if behind == 4:
        return 0, -1
    if behind > 0:  # the box reaches behind the camera plane: any column may cross it
        return 0, cols - 1
    # a convex footprint spans the columns between its extreme corners (one column of slack)
    first = max(int(math.floor(max(lo, -2.0))), 0)
    last = min(int(math.ceil(min(hi, cols + 2.0))), cols - 1)
    return first, last


def _sort_visible(box_f, cx, cy, heading, fx, cols, box_s, box_si):
    """Boxes in view, nearest first, with their column spans; returns how many.

    The order persists between frames: consecutive poses are close, so the insertion sort
    mostly finds it sorted already and costs O(N).
    """
    dist, order, visible = box_s[SCR_DIST], box_si[SCR_ORDER], box_si[SCR_VISIBLE]
    ch, sh = math.cos(heading), math.sin(heading)
    n = box_f.shape[0]
    for i in range(n):
        dx = max(box_f[i, 0] - cx, 0.0, cx - box_f[i, 2])
        dy = max(box_f[i, 1] - cy, 0.0, cy - box_f[i, 3])
        dist[i] = math.sqrt(dx * dx + dy * dy)
    for i in range(1, n):
        j, key = i, order[i]
        while j > 0 and dist[order[j - 1]] > dist[key]:
            order[j] = order[j - 1]
            j -= 1
        order[j] = key
    count = 0
    for i in range(n):
        first, last = _column_span(box_f[order[i]], cx, cy, ch, sh, fx, cols)
        if first <= last:
            visible[count] = order[i]
            box_si[SCR_COL_FIRST, count], box_si[SCR_COL_LAST, count] = first, last
            count += 1
    return count


def _slab(lo, hi, origin, inv_dir):
    """Entry and exit parameter of a ray through the slab [lo, hi] along one axis."""
    t0 = (lo - origin) * inv_dir
    t1 = (hi - origin) * inv_dir
    return (t0, t1) if t0 < t1 else (t1, t0)


def _inverse(u):
    # a zero component gets +-1e18: any offset from the slab then maps far beyond the scene
    return 1.0 / u if abs(u) > 1e-12 else math.copysign(1e18, u)


def _column_hits(tables, work, n_visible, c, cx, cy, ux, uy):
    """Boxes the column ray crosses, up to the nearest full-height wall; returns the count."""
    box_f, box_i = tables[0], tables[1]
    box_s, box_si = work[2], work[3]
    dist, d_in, d_out = box_s[SCR_DIST], box_s[SCR_D_IN], box_s[SCR_D_OUT]
    visible, hit_box, hit_face = box_si[SCR_VISIBLE], box_si[SCR_HIT_BOX], box_si[SCR_HIT_FACE]
    first, last = box_si[SCR_COL_FIRST], box_si[SCR_COL_LAST]
    inv_ux, inv_uy = _inverse(ux), _inverse(uy)
    n, wall_d, wall_k = 0, _BIG, -1
    for j in range(n_visible):
        i = visible[j]
        if dist[i] >= wall_d:
            break  # sorted by distance: everything from here on is behind the wall
        if c < first[j] or c > last[j]:
            continue
        txn, txf = _slab(box_f[i, 0], box_f[i, 2], cx, inv_ux)
        tyn, tyf = _slab(box_f[i, 1], box_f[i, 3], cy, inv_uy)
        t_in, t_out = max(txn, tyn), min(txf, tyf)
        if t_out <= t_in or t_out <= 0.0:
            continue
        face = FACE_X if txn >= tyn else FACE_Y
        if t_in < 0.0:  # the camera stands under or over the footprint (e.g. under a picture)
            t_in, face = 0.0, -1
        hit_box[n], d_in[n], d_out[n], hit_face[n] = i, t_in, t_out, face
        if box_i[i, BOX_OCCLUDER] and t_in < wall_d:
            wall_d, wall_k = t_in, n
        n += 1
    kept = 0
    for k in range(n):  # drop what the nearest wall hides
        if d_in[k] < wall_d or k == wall_k:
            hit_box[kept], d_in[kept], d_out[kept] = hit_box[k], d_in[k], d_out[k]
            hit_face[kept] = hit_face[k]
            kept += 1
    return kept


def _room_at(raster, x, y):
    ix = min(max(int(x * (1.0 / ROOM_CELL)), 0), raster.shape[1] - 1)
    iy = min(max(int(y * (1.0 / ROOM_CELL)), 0), raster.shape[0] - 1)
    return raster[iy, ix]


def _hit_colors(tables, work, n_hits, cx, cy, ux, uy):
    """Base colour of each face (x side, y side, top, bottom) of every box hit in the column."""
    box_f, box_i, raster, room_rgb = tables
    d_in, hit_box, hit_face = work[2][SCR_D_IN], work[3][SCR_HIT_BOX], work[3][SCR_HIT_FACE]
    hit_rgb = work[4]  # (N, 4 faces, 3)
    for k in range(n_hits):
        i = hit_box[k]
        if box_i[i, BOX_IS_WALL]:
            # the wall colour of the room on the viewer's side: step off the face toward us
            px, py = cx + d_in[k] * ux, cy + d_in[k] * uy
            if hit_face[k] == FACE_X:
                px -= math.copysign(WALL_NUDGE, ux)
            elif hit_face[k] == FACE_Y:
                py -= math.copysign(WALL_NUDGE, uy)
            room = _room_at(raster, px, py)
            for f in range(4):
                for ch in range(3):
                    hit_rgb[k, f, ch] = room_rgb[room, 3 + ch] * FACE_SHADE[f]
        else:
            for f in range(4):
                first = 9 if f >= FACE_TOP else 6  # side colour, or top colour (tops, bottoms)
                for ch in range(3):
                    hit_rgb[k, f, ch] = box_f[i, first + ch] * FACE_SHADE[f]


def _slope_row(s, tan_pitch, fy, rows):
    """Fractional image row that sees the direction of slope s = (z - h) / forward."""
    den = 1.0 + s * tan_pitch
    if den <= 1e-12:  # more than 90 degrees from the optical axis: off the image
        return -2.0 if s > 0.0 else rows + 2.0
    v = (s - tan_pitch) / den  # tan(atan(s) - pitch)
    return min(max(0.5 * rows - 0.5 - fy * v, -2.0), rows + 2.0)


def _draw_face(work, inv, s_hi, s_lo, dist, code, lens):
    """Z-buffer one face seen between slopes s_lo..s_hi, at depth dist * inv[r] in row r."""
    t_col, code_col = work[0][ROW_T], work[1][ROW_CODE]
    rows, tan_pitch, fy = t_col.shape[0], lens[0], lens[1]
    r0 = max(int(math.ceil(_slope_row(s_hi, tan_pitch, fy, rows))), 0)
    r1 = min(int(math.floor(_slope_row(s_lo, tan_pitch, fy, rows))), rows - 1)
    for r in range(r0, r1 + 1):
        t = dist * inv[r]
        if 0.0 < t < t_col[r]:
            t_col[r] = t
            code_col[r] = code


def _draw_hits(tables, work, n_hits, cos_az, cam_h, lens):
    """Z-buffer the faces of every box hit in the column into work rows ROW_T and ROW_CODE.

    This is the slab test of each row's ray against the box rectangle [f_in, f_out] x [zl, zh],
    solved face by face: a row whose slope b/a lies in a face's range of slopes enters there.
    """
    box_f, rows_f, box_s = tables[0], work[0], work[2]
    inv_a, inv_b = rows_f[ROW_INV_A], rows_f[ROW_INV_B]
    hit_box, hit_face = work[3][SCR_HIT_BOX], work[3][SCR_HIT_FACE]
    for k in range(n_hits):
        i = hit_box[k]
        f_in, f_out = box_s[SCR_D_IN, k] * cos_az, box_s[SCR_D_OUT, k] * cos_az
        zl, zh = box_f[i, 4] - cam_h, box_f[i, 5] - cam_h
        if f_in > 1e-9:  # the vertical face toward the camera, between its edges' slopes
            near_top, near_bottom = zh / f_in, zl / f_in
            _draw_face(work, inv_a, near_top, near_bottom, f_in, 4 * k + hit_face[k], lens)
        else:  # the camera is over or under the footprint: top or bottom reach straight down/up
            near_top, near_bottom = -_BIG, _BIG
        if zh < 0.0:  # a top below the camera is seen from above
            _draw_face(work, inv_b, zh / f_out, near_top, zh, 4 * k + FACE_TOP, lens)
        if zl > 0.0:  # an underside above the camera is seen from below
            _draw_face(work, inv_b, near_bottom, zl / f_out, zl, 4 * k + FACE_BOTTOM, lens)


def _floor_color(raster, room_rgb, px, py):
    room = _room_at(raster, px, py)
    tile = math.floor(px * (1.0 / CHECKER_TILE)) + math.floor(py * (1.0 / CHECKER_TILE))
    shade = CHECKER_SHADE if tile & 1 else 1.0
    return room_rgb[room, 0] * shade, room_rgb[room, 1] * shade, room_rgb[room, 2] * shade


def _shade_column(tables, work, c, ray, optics, out):
    """Colour, depth and instance id of every pixel of column c, from the column's z-buffer."""
    box_i, raster, room_rgb = tables[1], tables[2], tables[3]
    rows_f, code_col, hit_box, hit_rgb = work[0], work[1][ROW_CODE], work[3][SCR_HIT_BOX], work[4]
    out_rgb, out_depth, out_inst = out
    cx, cy, ux, uy, inv_cos = ray
    fog, min_d, max_d = optics[3], optics[4], optics[5]
    for r in range(code_col.shape[0]):
        code, t = code_col[r], rows_f[ROW_T, r]
        inst, light = 0, rows_f[ROW_LIGHT, r]
        if code >= 0:
            k, face = code >> 2, code & 3
            red, green, blue = hit_rgb[k, face, 0], hit_rgb[k, face, 1], hit_rgb[k, face, 2]
            inst, light = box_i[hit_box[k], BOX_INST], 1.0 / (1.0 + fog * t)
        elif code == CODE_FLOOR:
            reach = rows_f[ROW_REACH, r] * inv_cos  # horizontal distance along the column ray
            red, green, blue = _floor_color(raster, room_rgb, cx + reach * ux, cy + reach * uy)
        elif code == CODE_CEILING:
            red, green, blue = CEILING_COLOR[0], CEILING_COLOR[1], CEILING_COLOR[2]
        else:
            red, green, blue, t = 0.0, 0.0, 0.0, max_d
        # colours are <= 255 and every shade and light factor <= 1, so no clamp is needed
        out_rgb[r, c, 0] = int(red * light + 0.5)
        out_rgb[r, c, 1] = int(green * light + 0.5)
        out_rgb[r, c, 2] = int(blue * light + 0.5)
        out_depth[r, c] = min(max(t, min_d), max_d)
        out_inst[r, c] = inst


def _render_frame(tables, work, cols, optics, pose, out):
    """Render one frame into `out` (the method is in the module docstring).

    tables: (box_f, box_i, raster, room_rgb) from _pack_scene; work: (rows_f, rows_i, box_s,
    box_si, hit_rgb) scratch; cols: (W, 2) cos, sin of each column's azimuth; optics: (fy,
    camera height, wall height, fog, min depth, max depth); pose: (x, y, heading, pitch).
    """
    fy, cam_h, wall_h, fog = optics[0], optics[1], optics[2], optics[3]
    cx, cy, heading, pitch = pose
    rows_f, rows_i = work[0], work[1]
    _prepare_rows(rows_f, rows_i, pitch, cam_h, wall_h, fog)
    n_visible = _sort_visible(tables[0], cx, cy, heading, fy, cols.shape[0], work[2], work[3])
    ch, sh, lens = math.cos(heading), math.sin(heading), (math.tan(pitch), fy)
    for c in range(cols.shape[0]):
        # world direction heading - azimuth: columns right of centre turn clockwise
        ux = ch * cols[c, 0] + sh * cols[c, 1]
        uy = sh * cols[c, 0] - ch * cols[c, 1]
        n_hits = _column_hits(tables, work, n_visible, c, cx, cy, ux, uy)
        _hit_colors(tables, work, n_hits, cx, cy, ux, uy)
        for r in range(rows_f.shape[1]):  # the z-buffer starts with the floor and ceiling
            rows_f[ROW_T, r] = rows_f[ROW_T_PLANE, r]
            rows_i[ROW_CODE, r] = rows_i[ROW_CODE_PLANE, r]
        _draw_hits(tables, work, n_hits, cols[c, 0], cam_h, lens)
        _shade_column(tables, work, c, (cx, cy, ux, uy, 1.0 / cols[c, 0]), optics, out)


def _render_entry(
    box_f,
    box_i,
    raster,
    room_rgb,
    rows_f,
    rows_i,
    box_s,
    box_si,
    hit_rgb,
    cols,
    optics,
    x,
    y,
    heading,
    pitch,
    rgb,
    depth,
    instance,
):
    """The compiled entry point. Arrays and numbers come one by one because numba checks the
    types of tuple arguments in Python (~5 us a call); inside compiled code tuples are free."""
    tables, work = (box_f, box_i, raster, room_rgb), (rows_f, rows_i, box_s, box_si, hit_rgb)
    optics_t = (optics[0], optics[1], optics[2], optics[3], optics[4], optics[5])
    _render_frame(tables, work, cols, optics_t, (x, y, heading, pitch), (rgb, depth, instance))


_KERNELS = (
    "_prepare_rows",
    "_column_span",
    "_sort_visible",
    "_slab",
    "_inverse",
    "_column_hits",
    "_room_at",
    "_hit_colors",
    "_slope_row",
    "_draw_face",
    "_draw_hits",
    "_floor_color",
    "_shade_column",
    "_render_frame",
    "_render_entry",
)
_compiled = False


def _ensure_compiled() -> None:
    """Wrap the kernels with numba.njit on first use (numba compiles each on its first call).

    The kernels call each other through module globals, which numba resolves when it compiles,
    so every name is replaced before the first call. error_model="numpy" drops Python's
    zero-division checks from the inner loops (the code guards its own divisions).
    """
    global _compiled
    if _compiled:
        return
    import numba  # here, not at the top: importing numba costs ~0.4 s

    for name in _KERNELS:
        globals()[name] = numba.njit(cache=True, error_model="numpy")(globals()[name])
    _compiled = True


# ---- the public API -------------------------------------------------------------------------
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
        self._optics = np.array([*optics, cfg.max_depth])
        self._tables = _pack_scene(scene)
        n, rows = max(len(scene.boxes), 1), cfg.height
        rows_f = np.zeros((7, rows))  # per-image-row tables, see ROW_*
        rows_f[ROW_V] = (0.5 * rows - np.arange(rows) - 0.5) / self.fy
        box_si = np.zeros((6, n), np.int64)  # per-box scratch, see SCR_*
        box_si[SCR_ORDER, : len(scene.boxes)] = np.arange(len(scene.boxes))
        hit_rgb = np.zeros((n, 4, 3))  # colours of the faces of the boxes hit in a column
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
        _ensure_compiled()
        _render_entry(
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


def _pack_scene(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The scene as the flat arrays the kernels read.

    box_f (N, 12): x0, y0, x1, y1, z0, z1, side rgb, top rgb. box_i (N, 3): see BOX_*.
    raster (ny, nx): room index per ROOM_CELL cell. room_rgb (R + 1, 6): floor rgb, wall rgb,
    the last row being the colours of "no room".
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
    box_f = np.ascontiguousarray(np.concatenate([geometry, colors], axis=1))
    box_i = np.zeros((n, 3), np.int64)
    box_i[:, BOX_INST] = [b.box_id + 1 if b.kind == OBJECT else 0 for b in scene.boxes]
    box_i[:, BOX_IS_WALL] = [b.kind == WALL for b in scene.boxes]
    # a wall from floor to ceiling hides everything behind it, which ends a column's search
    full_height = (geometry[:, 4] <= 0.0) & (geometry[:, 5] >= scene.wall_height)
    box_i[:, BOX_OCCLUDER] = box_i[:, BOX_IS_WALL].astype(bool) & full_height
    return box_f, box_i, _room_raster(scene), room_rgb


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
    raster = np.full((ny, nx), len(scene.rooms), np.int64)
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
