"""The compiled half of the camera: numba kernels that render one frame, and their lazy compile.

`clcot_kit.sim.camera` explains the method (columns, rows, nearest surface, shading) and owns the
public API; this module holds the loops that run it per pixel, written as plain Python functions
that numba compiles to machine code. Read them with the camera's docstring beside you.

Data layout
-----------
numba compiles fastest and runs fastest on flat arrays of numbers, so `Camera` packs the scene
and its scratch space into a few arrays once, and the kernels index them with the named
constants below (a row or column number each). numba reads module-level constants as
compile-time constants, so the names cost nothing at run time.

Lazy compile
------------
Importing this module does not import numba (importing it is slow). `ensure_compiled()`
wraps every kernel with `numba.njit(cache=True)` on the first render; numba then compiles each
on its first call (once) and caches the machine code in `__pycache__` beside this file, so
later processes only load it (and `_drop_stale_cache` clears it when camera_shading.py, whose
kernels are compiled into these, changed). Callers must reach the kernels through the module
(`camera_kernels.render_entry`), not `from ... import render_entry`: an imported name would
keep pointing at the uncompiled Python function.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

from clcot_kit.sim import camera_shading as shading
from clcot_kit.sim.camera_shading import (  # the array layout and the shading kernels
    _BIG,
    BOX_OCCLUDER,
    CODE_CEILING,
    CODE_FLOOR,
    CODE_VOID,
    FACE_BOTTOM,
    FACE_TOP,
    FACE_X,
    FACE_Y,
    ROW_A,
    ROW_B,
    ROW_CODE,
    ROW_CODE_PLANE,
    ROW_INV_A,
    ROW_INV_B,
    ROW_LIGHT,
    ROW_REACH,
    ROW_T,
    ROW_T_PLANE,
    ROW_V,
    SCR_COL_FIRST,
    SCR_COL_LAST,
    SCR_D_IN,
    SCR_D_OUT,
    SCR_DIST,
    SCR_HIT_BOX,
    SCR_HIT_FACE,
    SCR_ORDER,
    SCR_VISIBLE,
    _hit_colors,
    _shade_column,
)


# ---- kernels (plain Python here, compiled by numba on first use; see ensure_compiled) --------
def _prepare_rows(rows_f, rows_i, pitch, cam_h, wall_h, fog):
    """Per image row: the ray (a_r, b_r) at this pitch, and the floor or ceiling it sees."""
    c, s = math.cos(pitch), math.sin(pitch)
    for r in range(rows_f.shape[1]):
        v = rows_f[ROW_V, r]
        a, b = c - v * s, s + v * c
        rows_f[ROW_A, r], rows_f[ROW_B, r] = a, b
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
    return _drop_hidden(box_s, box_si, n, wall_d, wall_k)


def _drop_hidden(box_s, box_si, n_hits, wall_d, wall_k):
    """Keep the hits in front of the nearest full-height wall (and the wall); returns how many."""
    d_in, d_out = box_s[SCR_D_IN], box_s[SCR_D_OUT]
    hit_box, hit_face = box_si[SCR_HIT_BOX], box_si[SCR_HIT_FACE]
    kept = 0
    for k in range(n_hits):
        if d_in[k] < wall_d or k == wall_k:
            hit_box[kept], d_in[kept], d_out[kept] = hit_box[k], d_in[k], d_out[k]
            hit_face[kept] = hit_face[k]
            kept += 1
    return kept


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


def _render_frame(tables, work, cols, optics, pose, out):
    """Render one frame into `out` (the method is in the module docstring).

    tables: (box_f, box_i, raster, room_rgb, shades) from camera._pack_scene; work: (rows_f,
    rows_i, box_s, box_si, hit_rgb) scratch; cols: (W, 2) cos, sin of each column's azimuth;
    optics: (fy, camera height, wall height, fog, min depth, max depth, grain); pose: (x, y,
    heading, pitch); out: the frame's rgb, depth and instance arrays.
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


def render_entry(
    box_f,
    box_i,
    raster,
    room_rgb,
    shades,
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
    types of tuple arguments in Python, slowly, on every call; inside compiled code tuples are
    free."""
    tables = (box_f, box_i, raster, room_rgb, shades)
    work = (rows_f, rows_i, box_s, box_si, hit_rgb)
    optics_t = (optics[0], optics[1], optics[2], optics[3], optics[4], optics[5], optics[6])
    pose = (x, y, heading, pitch)
    _render_frame(tables, work, cols, optics_t, pose, (rgb, depth, instance))


_KERNELS = (
    "_prepare_rows",
    "_column_span",
    "_sort_visible",
    "_slab",
    "_inverse",
    "_column_hits",
    "_drop_hidden",
    "_slope_row",
    "_draw_face",
    "_draw_hits",
    "_render_frame",
    "render_entry",
)
_compiled = False


def ensure_compiled() -> None:
    """Wrap the kernels with numba.njit on first use (numba compiles each on its first call).

    The kernels call each other through module globals, which numba resolves when it compiles,
    so every name is replaced before the first call. error_model="numpy" drops Python's
    zero-division checks from the inner loops (the code guards its own divisions).
    """
    global _compiled
    if _compiled:
        return
    import numba  # here, not at the top: importing numba is slow, and only rendering needs it

    _drop_stale_cache()
    jit = numba.njit(cache=True, error_model="numpy")
    for name in shading.KERNELS:  # callees first; the names imported here follow them
        setattr(shading, name, jit(getattr(shading, name)))
        if name in globals():
            globals()[name] = getattr(shading, name)
    for name in _KERNELS:
        globals()[name] = jit(globals()[name])
    _compiled = True


def _drop_stale_cache() -> None:
    """Delete this module's numba cache when camera_shading.py changed since it was written.

    numba checks only the file a cached function is defined in, but the cached code of the
    kernels here has the shading kernels compiled into it: after an edit of camera_shading.py
    alone they would silently keep the old shading. A stamp of that file, kept beside the
    cache, detects the edit. (A cache elsewhere, NUMBA_CACHE_DIR, is not checked.)"""
    here = Path(__file__).resolve().parent
    source = (here / "camera_shading.py").read_bytes()
    stamp = hashlib.sha256(source).hexdigest()
    cache = here / "__pycache__"
    mark = cache / "camera_kernels.shading-stamp"
    try:
        if mark.is_file() and mark.read_text() == stamp:
            return
        for stale in cache.glob("camera_kernels.*.nb[ic]"):
            stale.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        mark.write_text(stamp)
    except OSError:  # a read-only install: numba then caches elsewhere or not at all
        pass
