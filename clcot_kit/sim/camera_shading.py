"""The shading half of the camera kernels: colours, patterns, grain and the pixel writes.

`clcot_kit.sim.camera_kernels` finds, per image column, which surface each pixel sees (a code
per row, see CODE_*) and at what depth; the functions here turn that into colours. They are plain
Python compiled by numba with the geometry kernels (`camera_kernels.ensure_compiled`). This module
also holds the layout of the arrays both halves share (BOX_*, SCR_*, ROW_*), so it imports nothing.

Per pixel, a colour is: base colour (lit by the house's `Lighting`, `camera.Camera` folds that
into the tables) x face shade x pattern x grain x fog. Pattern and grain are functions of the
point on the surface, not of the pixel, so they stay put when the camera moves:

- a side face seen in a column is hit at one horizontal position u along the face, so the
  parts of a pattern that depend on u only (panels, slats, the sides of a frame) are computed
  once per column and hit (`_column_pattern`); the parts that depend on the height z are computed
  per pixel from z = camera height + t * b_r (`_side_pattern`);
- the grain is a hash of the surface cell (GRAIN_CELL metres) the point falls in, darkening
  by up to `CameraConfig.grain`: near surfaces show a fine speckle, far ones per-pixel noise.

Speed: a face covers a run of rows in a column, so `_shade_column` reads a hit's values once
per run (`_hit_state`) and keeps them in locals: ~9 % off a 128 x 128 frame (CPU time, old and
new kernels alternated in one process). The side grain is what still costs most: its per-pixel
height cell (zr, floor) is 25-35 % of a frame; a cheaper hash or a cache of the last cell's grain
saved nothing measurable. Two things that did cost were tried and dropped: taking rows of the
work tables out as array views in the pixel loop (numba counts references on every view: twice
as slow) and writing a column-major image transposed at the end (slower than the strided writes
it saves).
"""

from __future__ import annotations

import math

CEILING_COLOR = (226, 224, 218)
"""The ceiling is one light neutral everywhere."""
ROOM_CELL = 0.05
"""Cell of the room-id raster used for floor and wall colours, metres."""
WALL_NUDGE = 0.075
"""A wall hit point is moved this far off the face, toward the camera, to find the viewer's room."""
CHECKER_TILE = 0.5
CHECKER_SHADE = 0.93
"""Floor tiles of 0.5 m alternate between full and 93 % brightness."""
FACE_SHADE = (1.0, 0.78, 0.92, 0.62)
"""Brightness of a face by orientation (index = FACE_*) under neutral lighting; a dressed
house's main light changes the two side shades (clcot_kit.sim.appearance.face_shades)."""
GRAIN_CELL = 0.02
"""Side of a grain cell, metres: about a pixel at 1.5 m (128 px, 79 degrees)."""

# Pattern codes = indexes of clcot_kit.core.layout.PATTERNS; brightness factors of their parts.
P_PLAIN, P_PANELS, P_SEAMS, P_SLATS, P_STRIPES, P_WEAVE, P_TILES, P_BLOTCHES = range(8)
P_FRAME, P_PLINTH = 8, 9
SEAM_WIDTH, SEAM_SHADE = 0.02, 0.6
"""Seams (panels, seams, tiles, plinth doors) are 2 cm dark lines at 60 % brightness."""
BAND_SHADE = 0.74
"""The darker half of slats and stripes."""
WEAVE_SHADE = 0.86
"""The darker squares of a weave."""
BLOTCH_LOW = 0.55
"""Blotches (paintings, leaves) vary from this to full brightness, cell by cell."""
FRAME_INNER = 0.5
"""The inside of a frame (a picture's canvas, a screen) is this much darker than its border."""
PLINTH_HEIGHT, PLINTH_SHADE = 0.1, 0.45
"""Kitchen counters stand on a dark 10 cm plinth."""

FACE_X, FACE_Y, FACE_TOP, FACE_BOTTOM = 0, 1, 2, 3
# Per-pixel surface codes; a box face is coded hit_index * 4 + face (>= 0).
CODE_VOID, CODE_FLOOR, CODE_CEILING = -1, -2, -3
_BIG = 1e30

# Layout of the packed arrays the kernels share (module constants are compile-time constants).
BOX_INST, BOX_IS_WALL, BOX_OCCLUDER, BOX_PATTERN = 0, 1, 2, 3  # columns of the (N, 4) int table
BOX_SIZE = 12  # column of the pattern size in the (N, 13) float box table (after geometry, rgb)
SCR_DIST, SCR_D_IN, SCR_D_OUT = 0, 1, 2  # rows of the (3, N) float per-box scratch
# rows of the (6, N) int per-box scratch
SCR_ORDER, SCR_VISIBLE, SCR_COL_FIRST, SCR_COL_LAST, SCR_HIT_BOX, SCR_HIT_FACE = range(6)
# rows of the (N, 6, 3) per-hit table: the 4 faces' colours, then (z0, height, pattern size) and
# (u part of the pattern, pattern cell along u, grain cell along u)
HIT_BASE, HIT_U = 4, 5
# rows of the (9, H) float per-image-row table
ROW_V, ROW_INV_A, ROW_INV_B, ROW_T_PLANE, ROW_LIGHT, ROW_REACH, ROW_T, ROW_A, ROW_B = range(9)
ROW_CODE_PLANE, ROW_CODE = 0, 1  # rows of the (2, H) int per-image-row table


def _hash01(a, b, seed):
    """A well-mixed value in [0, 1) of two integers and a seed (32-bit multiply-xorshift)."""
    h = (a * 0x9E3779B1 + b * 0x85EBCA77 + seed * 0xC2B2AE3D) & 0xFFFFFFFF
    h ^= h >> 15
    h = (h * 0x2C1B3C6D) & 0xFFFFFFFF
    h ^= h >> 12
    return (h & 0xFFFF) * (1.0 / 65536.0)


def _grain(a, b, seed, grain):
    """Brightness factor of grain cell (a, b) of surface `seed`: 1 - grain * [0, 1).

    Two multiplies and a shift (bits 8-15 of the products, where the carries mixed the inputs):
    cheaper than _hash01, which matters per pixel, and random enough for a speckle."""
    h = ((a * 0x27D4EB2D) ^ (b * 0x165667B1) ^ (seed * 0x9E3779B1)) >> 8
    return 1.0 - grain * ((h & 0xFF) * (1.0 / 256.0))


def _column_pattern(kind, size, u, length):
    """The part of a side pattern that depends only on u (metres along a face of `length`)."""
    if kind == P_PANELS or kind == P_TILES or kind == P_PLINTH:
        return SEAM_SHADE if u - size * math.floor(u / size) < SEAM_WIDTH else 1.0
    if kind == P_SLATS:
        return BAND_SHADE if u - size * math.floor(u / size) < 0.5 * size else 1.0
    if kind == P_FRAME:  # 1 on the left and right border, the inner shade elsewhere
        return 1.0 if u < size or u > length - size else FRAME_INNER
    return 1.0


def _side_pattern(kind, size, zr, height, u_factor, u_cell, seed):
    """Brightness of a side pattern at height zr above the box's base (u part precomputed)."""
    if kind <= P_PANELS or kind == P_SLATS:
        return u_factor
    cells = zr / size
    frac = cells - math.floor(cells)
    if kind == P_SEAMS or kind == P_TILES:
        return u_factor * (SEAM_SHADE if frac * size < SEAM_WIDTH else 1.0)
    if kind == P_STRIPES:
        return BAND_SHADE if frac < 0.5 else 1.0
    if kind == P_WEAVE:
        return WEAVE_SHADE if (u_cell + int(math.floor(cells))) & 1 else 1.0
    if kind == P_BLOTCHES:
        return BLOTCH_LOW + (1.0 - BLOTCH_LOW) * _hash01(u_cell, int(math.floor(cells)), seed)
    if kind == P_FRAME:
        return 1.0 if zr < size or zr > height - size else u_factor
    if kind == P_PLINTH:
        return PLINTH_SHADE if zr < PLINTH_HEIGHT else u_factor
    return 1.0


def _room_at(raster, x, y):
    ix = min(max(int(x * (1.0 / ROOM_CELL)), 0), raster.shape[1] - 1)
    iy = min(max(int(y * (1.0 / ROOM_CELL)), 0), raster.shape[0] - 1)
    return raster[iy, ix]


def _wall_room(raster, face, px, py, ux, uy):
    """Room on the viewer's side of a wall hit at (px, py): step off the face toward us."""
    if face == FACE_X:
        px -= math.copysign(WALL_NUDGE, ux)
    elif face == FACE_Y:
        py -= math.copysign(WALL_NUDGE, uy)
    return _room_at(raster, px, py)


def _hit_colors(tables, work, n_hits, cx, cy, ux, uy):
    """Per box hit in the column: the shaded colour of each face (x side, y side, top, bottom)
    and the u-only part of its side pattern, its pattern cell and its grain cell along u."""
    box_f, box_i, raster, room_rgb, shades = tables
    box_s, box_si, hit_rgb = work[2], work[3], work[4]  # hit_rgb: (N, 6, 3), see HIT_*
    for k in range(n_hits):
        i, face, d = box_si[SCR_HIT_BOX, k], box_si[SCR_HIT_FACE, k], box_s[SCR_D_IN, k]
        px, py = cx + d * ux, cy + d * uy
        # u: position along the face seen (a y-facing face runs along x, an x-facing one along y)
        u, length = (px - box_f[i, 0], box_f[i, 2] - box_f[i, 0])
        if face == FACE_X:
            u, length = (py - box_f[i, 1], box_f[i, 3] - box_f[i, 1])
        u = min(max(u, 0.0), length)
        size = box_f[i, BOX_SIZE]
        # what the pixel loop needs of this hit, beside its colours (one cache line, not six)
        hit_rgb[k, HIT_BASE, 0], hit_rgb[k, HIT_BASE, 1] = box_f[i, 4], box_f[i, 5] - box_f[i, 4]
        hit_rgb[k, HIT_BASE, 2] = size
        hit_rgb[k, HIT_U, 0] = _column_pattern(box_i[i, BOX_PATTERN], size, u, length)
        hit_rgb[k, HIT_U, 1] = math.floor(u / size) if size > 0.0 else 0.0
        hit_rgb[k, HIT_U, 2] = math.floor(u * (1.0 / GRAIN_CELL))
        if box_i[i, BOX_IS_WALL]:
            room = _wall_room(raster, face, px, py, ux, uy)
            for f in range(4):
                for ch in range(3):
                    hit_rgb[k, f, ch] = room_rgb[room, 3 + ch] * shades[f]
        else:
            for f in range(4):
                first = 9 if f >= FACE_TOP else 6  # side colour, or top colour (tops, bottoms)
                for ch in range(3):
                    hit_rgb[k, f, ch] = box_f[i, first + ch] * shades[f]


def _floor_color(raster, room_rgb, px, py):
    room = _room_at(raster, px, py)
    tile = math.floor(px * (1.0 / CHECKER_TILE)) + math.floor(py * (1.0 / CHECKER_TILE))
    shade = CHECKER_SHADE if tile & 1 else 1.0
    return room_rgb[room, 0] * shade, room_rgb[room, 1] * shade, room_rgb[room, 2] * shade


def _hit_state(box_i, box_si, hit_rgb, code):
    """What _shade_column needs of the hit face `code`, read once per run of rows showing it:
    (colour, box, inst, pattern, z0, height, pattern size, u factor, u cell, grain cell u)."""
    k, face = code >> 2, code & 3
    i = box_si[SCR_HIT_BOX, k]
    rgb = (hit_rgb[k, face, 0], hit_rgb[k, face, 1], hit_rgb[k, face, 2])
    base = (hit_rgb[k, HIT_BASE, 0], hit_rgb[k, HIT_BASE, 1], hit_rgb[k, HIT_BASE, 2])
    u = (hit_rgb[k, HIT_U, 0], int(hit_rgb[k, HIT_U, 1]), int(hit_rgb[k, HIT_U, 2]))
    return rgb, (i, box_i[i, BOX_INST], box_i[i, BOX_PATTERN], face < FACE_TOP), base, u


def _shade_column(tables, work, c, ray, optics, out):
    """Colour, depth and instance id of every pixel of column c, from the column's z-buffer.

    A face covers a run of rows, so its values (_hit_state) stay in locals while the code
    repeats. (Rows of the work tables are indexed in place, rows_f[ROW_T, r]: taking them out
    as views first made this loop twice as slow.)"""
    box_i, raster, room_rgb = tables[1], tables[2], tables[3]
    rows_f, code_col, box_si, hit_rgb = work[0], work[1][ROW_CODE], work[3], work[4]
    out_rgb, out_depth, out_inst = out
    cx, cy, ux, uy, inv_cos = ray
    cam_h, fog, min_d, max_d, grain = optics[1], optics[3], optics[4], optics[5], optics[6]
    last, state = CODE_VOID - 1, _hit_state(box_i, box_si, hit_rgb, 0)  # state: any valid hit
    for r in range(code_col.shape[0]):
        code, t = code_col[r], rows_f[ROW_T, r]
        inst, light = 0, rows_f[ROW_LIGHT, r]
        if code >= 0:
            if code != last:
                last, state = code, _hit_state(box_i, box_si, hit_rgb, code)
            (red, green, blue), (i, inst, pattern, side), base, u = state
            light = 1.0 / (1.0 + fog * t)
            if side:  # a side: pattern and grain at height zr above the box's base
                zr = cam_h + t * rows_f[ROW_B, r] - base[0]
                if pattern != P_PLAIN:
                    light *= _side_pattern(pattern, base[2], zr, base[1], u[0], u[1], i)
                cell_a, cell_b = u[2], int(math.floor(zr * (1.0 / GRAIN_CELL)))
            else:  # a top or bottom: the grain of the point (x, y) under the pixel
                reach = t * rows_f[ROW_A, r] * inv_cos
                cell_a = int(math.floor((cx + reach * ux) * (1.0 / GRAIN_CELL)))
                cell_b = int(math.floor((cy + reach * uy) * (1.0 / GRAIN_CELL)))
            light *= _grain(cell_a, cell_b, i + 1, grain)
        elif code == CODE_FLOOR:
            reach = rows_f[ROW_REACH, r] * inv_cos  # horizontal distance along the column ray
            px, py = cx + reach * ux, cy + reach * uy
            red, green, blue = _floor_color(raster, room_rgb, px, py)
            cell_a, cell_b = int(px * (1.0 / GRAIN_CELL)), int(py * (1.0 / GRAIN_CELL))
            light *= _grain(cell_a, cell_b, 0, grain)
        elif code == CODE_CEILING:
            red, green, blue = CEILING_COLOR[0], CEILING_COLOR[1], CEILING_COLOR[2]
        else:
            red, green, blue, t = 0.0, 0.0, 0.0, max_d
        # colours are <= 255 and every shade, pattern, grain and light factor <= 1: no clamp
        out_rgb[r, c, 0] = int(red * light + 0.5)
        out_rgb[r, c, 1] = int(green * light + 0.5)
        out_rgb[r, c, 2] = int(blue * light + 0.5)
        out_depth[r, c] = min(max(t, min_d), max_d)
        out_inst[r, c] = inst


KERNELS = (
    "_hash01",
    "_grain",
    "_column_pattern",
    "_side_pattern",
    "_room_at",
    "_wall_room",
    "_hit_colors",
    "_floor_color",
    "_hit_state",
    "_shade_column",
)
"""The functions camera_kernels.ensure_compiled wraps with numba.njit, callees first."""
