"""Rectangles on a grid: which cells a box covers or sees, whether segments cross boxes, the
grid graph's moves and the opening a door makes.

The geometry under `clcot_kit.sim.geodesic`, kept apart so that module reads as the story of the
occupancy grid and its distances. All rectangles are axis-aligned `(x0, y0, x1, y1)` in metres;
grids are given by their `origin` (world x, y of cell (0, 0)'s corner), `cell` size and `shape`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from clcot_kit.sim.scene import Door, Room

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 in metres


# ---- the grid graph's moves and the house's openings --------------------------------------------
def grid_moves() -> list[tuple[int, int, float, tuple[tuple[int, int], ...]]]:
    """The 16 moves as (d_row, d_col, length in cells, cells the straight segment crosses)."""
    moves = []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)]:
        for sign in (1, -1):
            r, c = sign * dr, sign * dc
            if abs(r) + abs(c) == 1:
                crossed: tuple[tuple[int, int], ...] = ()
            elif abs(r) == abs(c):  # diagonal: both orthogonal neighbours, so no corner is cut
                crossed = ((r, 0), (0, c))
            elif abs(c) == 2:  # knight (1, 2): the segment crosses the two middle cells
                crossed = ((0, c // 2), (r, c // 2))
            else:  # knight (2, 1)
                crossed = ((r // 2, 0), (r // 2, c))
            moves.append((r, c, math.hypot(r, c), crossed))
    return moves


def door_passage(door: Door, rooms: Sequence[Room]) -> Rect:
    """The opening between the two rooms' interiors that a door makes (the wall's thickness)."""
    a, b = rooms[door.room_a], rooms[door.room_b]
    if door.x0 == door.x1:  # the door is a vertical segment in a wall running north-south
        faces = [r.x1 if r.x1 <= door.x0 else r.x0 for r in (a, b)]
        return (min(faces), door.y0, max(faces), door.y1)
    faces = [r.y1 if r.y1 <= door.y0 else r.y0 for r in (a, b)]
    return (door.x0, min(faces), door.x1, max(faces))


# ---- lines of sight -----------------------------------------------------------------------------
_GRAZE = 1e-6
"""Boxes are shrunk by this (metres) in the line-of-sight test, so a segment that ends on a face
or runs along one does not count as passing through."""


def segments_cross_boxes(starts: np.ndarray, ends: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """(n,) bool: True where the segment from `starts[i]` to `ends[i]` ((n, 2) each) passes
    through the interior of any rectangle of `rects` ((m, 4) x0, y0, x1, y1).

    The slab test, for both axes and all m x n pairs at once: along an axis the segment
    p + t d lies within the rectangle's slab for t between (lo - p) / d and (hi - p) / d; it
    crosses the interior where both axes' intervals and [0, 1] overlap with positive length."""
    starts, ends = np.asarray(starts, float), np.asarray(ends, float)
    rects = np.asarray(rects, float).reshape(-1, 4)
    if len(starts) == 0 or len(rects) == 0:
        return np.zeros(len(starts), bool)
    p, d = starts.T[:, None, :], (ends - starts).T[:, None, :]  # (2, 1, n): n contiguous
    # parallel to an axis: a tiny d sends the ratios to -inf..+inf (p in the slab: any t will
    # do) or both to the same infinity (outside: no t), so no special case is needed
    d = np.where(np.abs(d) > 1e-12, d, 1e-300)
    lo, hi = rects.T[:2, :, None] + _GRAZE, rects.T[2:, :, None] - _GRAZE  # (2, m, 1)
    with np.errstate(over="ignore"):
        t_lo, t_hi = (lo - p) / d, (hi - p) / d  # (2, m, n)
    t_in, t_out = np.minimum(t_lo, t_hi), np.maximum(t_lo, t_hi)  # (2, m, n) x and y slabs
    enter = np.maximum(np.maximum(t_in[0], t_in[1]), 0.0)  # (m, n)
    leave = np.minimum(np.minimum(t_out[0], t_out[1]), 1.0)
    return (enter < leave).any(axis=0)


# ---- rasterising --------------------------------------------------------------------------------
def check_reach(reach: float) -> float:
    if not (math.isfinite(reach) and reach >= 0):
        raise ValueError(f"reach must be a finite distance >= 0 m, got {reach!r}")
    return reach


def centres(
    origin: tuple[float, float], cell: float, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """x of every column centre (W,) and y of every row centre (H,)."""
    xs = origin[0] + (np.arange(shape[1]) + 0.5) * cell
    ys = origin[1] + (np.arange(shape[0]) + 0.5) * cell
    return xs, ys


def rect_distance(rect: Rect, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(h, w) Euclidean distance from the points (ys[i], xs[j]) to a rectangle (0 inside)."""
    x0, y0, x1, y1 = rect
    dx = np.maximum(np.maximum(x0 - xs, xs - x1), 0.0)  # (w,)
    dy = np.maximum(np.maximum(y0 - ys, ys - y1), 0.0)  # (h,)
    return np.sqrt(dy[:, None] ** 2 + dx[None, :] ** 2)


def overlap_span(x0, y0, x1, y1, origin, cell, shape) -> tuple[slice, slice]:
    """Row and column slices of the cells a rectangle overlaps (touching an edge is not overlap)."""
    eps = 1e-6  # a face exactly on a cell border must not claim the next cell
    c0 = math.floor((x0 - origin[0]) / cell + eps)
    c1 = math.ceil((x1 - origin[0]) / cell - eps)
    r0 = math.floor((y0 - origin[1]) / cell + eps)
    r1 = math.ceil((y1 - origin[1]) / cell - eps)
    return _clip(r0, r1, shape[0]), _clip(c0, c1, shape[1])


def centre_span(x0, y0, x1, y1, origin, cell, shape) -> tuple[slice, slice]:
    """Row and column slices of the cells whose centre lies inside a rectangle."""
    c0 = math.ceil((x0 - origin[0]) / cell - 0.5)
    c1 = math.floor((x1 - origin[0]) / cell - 0.5) + 1
    r0 = math.ceil((y0 - origin[1]) / cell - 0.5)
    r1 = math.floor((y1 - origin[1]) / cell - 0.5) + 1
    return _clip(r0, r1, shape[0]), _clip(c0, c1, shape[1])


def _clip(a: int, b: int, n: int) -> slice:
    a, b = min(max(a, 0), n), min(max(b, 0), n)
    return slice(a, max(a, b))
