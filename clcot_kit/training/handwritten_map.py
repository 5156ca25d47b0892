"""The hand-written yardstick's own map (`clcot_kit.training.handwritten`), from observations only.

Everything here is computed from `depth`, `gps` and `compass` and the camera's known geometry
(`preset.camera`, `preset.agent`: what a robot's maker knows about its own body). Nothing reads
the house. The map is a 10 cm grid in the episode's start frame (x forward, y left, so `compass`
is the heading in it), centred on the start:

- `hits`: how many depth points between the floor and the agent's height fell in each cell
  (walls and furniture the body would hit); `bumps`: cells a blocked move ran into;
- `free`: cells on a depth ray before its first obstacle (seen floor), marked from level frames;
- `room`: the room type whose floor colour (data/rooms.csv, world knowledge) the floor pixels of
  a cell matched last, -1 unseen;
- `evidence`: frames in which a region the policy took for the target covered the cell.

The recognition helpers at the end (`shrink`, `look_group`, `region_shape`, `revote`) turn the
colour lookup's regions into the policy's guess of their category.

`shortest_paths` runs Dijkstra from the agent over a window around what is known: unknown cells are
walkable at a small extra cost (the floor just in front of the feet is below the camera's view),
cells near obstacles cost more, cells within `inflate` of one are closed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from clcot_kit.core import layout
from clcot_kit.core.config import Preset

HandwrittenConfig = Any
"""clcot_kit.training.handwritten.HandwrittenConfig: not imported, as handwritten imports this
module (the package has no import cycles, tests/test_imports.py)."""

_NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
ROOM_NAMES = tuple(layout.ROOM_TYPES)
MERGED_LOOKS = {"table": "wood", "cabinetry": "wood"}
"""Looks the lookup mixes up with each other (counters come out as tables): re-voted together."""


def project(
    depth: np.ndarray, pitch: float, pose: tuple[float, float, float], preset: Preset
) -> tuple[np.ndarray, ...]:
    """Map x, y, height z and horizontal range of every pixel's surface point, each (H, W),
    from the optical-axis depth (H, W), the camera pitch and the pose (x, y, heading)."""
    h, w = depth.shape
    focal = 0.5 * w / math.tan(0.5 * math.radians(preset.camera.hfov))
    u = (np.arange(w) + 0.5 - 0.5 * w) / focal  # (W,) rightwards
    v = (0.5 * h - np.arange(h) - 0.5) / focal  # (H,) upwards
    forward = depth * (math.cos(pitch) - v[:, None] * math.sin(pitch))
    right = depth * u[None, :]
    z = preset.camera.camera_height + depth * (math.sin(pitch) + v[:, None] * math.cos(pitch))
    x0, y0, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    x = x0 + forward * c + right * s
    y = y0 + forward * s - right * c
    return x, y, z, np.hypot(forward, right)


class ObsMap:
    """The policy's map of one episode (see the module docstring)."""

    def __init__(self, cfg: HandwrittenConfig, preset: Preset) -> None:
        self.cfg, self.preset = cfg, preset
        n = int(round(2 * cfg.map_extent / cfg.cell))
        self.shape = (n, n)
        self.hits = np.zeros(self.shape, np.int32)
        self.bumps = np.zeros(self.shape, bool)
        self.free = np.zeros(self.shape, bool)
        self.room = np.full(self.shape, -1, np.int8)
        self.evidence = np.zeros(self.shape, np.float32)
        self.looked = np.zeros(self.shape, np.float32)  # recognised level frames a cell was in
        self.reach: np.ndarray | None = None  # (W,) first-obstacle range per column, last frame
        self.banned = np.zeros(self.shape, bool)  # target cells a close look did not confirm
        self.visited = np.zeros(self.shape, bool)  # frontier cells given up on
        self.floors = _floor_palette()
        centre = self.shape[0] // 2
        self.bbox = (centre, centre, centre, centre)  # rows and cols of everything marked

    # ---- coordinates ----------------------------------------------------------------------------
    def cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, inside) of map points."""
        e, cell = self.cfg.map_extent, self.cfg.cell
        rows = np.floor((np.asarray(y) + e) / cell).astype(np.int64)
        cols = np.floor((np.asarray(x) + e) / cell).astype(np.int64)
        inside = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        return rows, cols, inside

    def centre(self, row: int, col: int) -> tuple[float, float]:
        e, cell = self.cfg.map_extent, self.cfg.cell
        return (col + 0.5) * cell - e, (row + 0.5) * cell - e

    def mark(self, grid: np.ndarray, x: np.ndarray, y: np.ndarray, value=True) -> None:
        rows, cols, ok = self.cells(x, y)
        grid[rows[ok], cols[ok]] = value
        self._grow(rows[ok], cols[ok])

    def _grow(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Keep the bounding box of everything marked (planning windows are cut from it)."""
        if rows.size:
            r0, c0, r1, c1 = self.bbox
            self.bbox = (min(r0, rows.min()), min(c0, cols.min()), max(r1, rows.max()),
                         max(c1, cols.max()))  # fmt: skip

    # ---- updates --------------------------------------------------------------------------------
    def update(self, rgb: np.ndarray, depth: np.ndarray, pose: tuple[float, float, float]) -> None:
        """Add a level frame: obstacle points, free rays up to each column's first obstacle, and
        the room type of the floor seen."""
        x, y, z, rng = project(depth, 0.0, pose, self.preset)
        surface = depth < self.preset.camera.max_depth - 1e-3  # clipped far pixels hit nothing
        tol = self.cfg.floor_tolerance
        solid = surface & (z > tol) & (z < self.preset.agent.height)
        rows, cols, ok = self.cells(x[solid], y[solid])
        np.add.at(self.hits, (rows[ok], cols[ok]), 1)
        self._grow(rows[ok], cols[ok])
        floor = surface & (z <= tol)
        reach = np.where(solid, rng, np.inf).min(axis=0)  # (W,) first obstacle per column
        seen_floor = np.where(floor, rng, 0.0).max(axis=0)
        reach = np.where(np.isfinite(reach), reach - 0.5 * self.cfg.cell, seen_floor)
        self.reach = np.where(np.isfinite(reach), reach, self.preset.camera.max_depth)
        self._free_rays(reach, pose)
        self._rooms(rgb[floor], depth[floor], x[floor], y[floor])

    def _free_rays(self, reach: np.ndarray, pose: tuple[float, float, float]) -> None:
        w = reach.size
        focal = 0.5 * w / math.tan(0.5 * math.radians(self.preset.camera.hfov))
        angles = pose[2] - np.arctan((np.arange(w) + 0.5 - 0.5 * w) / focal)  # (W,)
        t = np.arange(0.0, self.preset.camera.max_depth, 0.5 * self.cfg.cell)  # (S,)
        keep = t[None, :] <= reach[:, None]
        px = pose[0] + t[None, :] * np.cos(angles)[:, None]
        py = pose[1] + t[None, :] * np.sin(angles)[:, None]
        self.mark(self.free, px[keep], py[keep])

    def _rooms(self, rgb: np.ndarray, depth: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        if rgb.size == 0:
            return
        colour = rgb.astype(np.float32) * (1.0 + self.preset.camera.fog * depth)[:, None]
        palette, owner = self.floors
        gain = np.clip((colour @ palette.T) / (palette * palette).sum(1), 0.7, 1.4)  # (P, K)
        err = ((colour[:, None, :] - gain[..., None] * palette[None]) ** 2).sum(-1)
        self.mark(self.room, x, y, owner[err.argmin(1)])

    def count_looks(self, pose: tuple[float, float, float]) -> None:
        """Cells holding target evidence that the last level frame saw (in the field of view,
        in range, not behind the column's first obstacle) were looked at once more."""
        rows, cols = np.nonzero(self.evidence > 0)
        if rows.size == 0 or self.reach is None:
            return
        x, y = self.centre(rows, cols)
        rng = np.hypot(x - pose[0], y - pose[1])
        bearing = (np.arctan2(y - pose[1], x - pose[0]) - pose[2] + math.pi) % (2 * math.pi)
        bearing -= math.pi
        w = self.reach.size
        half = 0.5 * math.radians(self.preset.camera.hfov)
        focal = 0.5 * w / math.tan(half)
        ahead = np.abs(bearing) < 0.9 * half
        col = np.clip((0.5 * w + focal * np.tan(-bearing * ahead)).astype(int), 0, w - 1)
        seen = ahead & (rng < self.preset.camera.max_depth - 0.5) & (rng < self.reach[col] + 0.3)
        self.looked[rows[seen], cols[seen]] += 1.0

    def bump(self, pose: tuple[float, float, float]) -> None:
        """A move was blocked: something stands just ahead (low, thin or unseen)."""
        ahead = self.preset.agent.radius + 0.4 * self.cfg.cell
        for da in (-0.4, 0.0, 0.4):
            a = pose[2] + da
            px, py = pose[0] + ahead * math.cos(a), pose[1] + ahead * math.sin(a)
            self.mark(self.bumps, np.array([px]), np.array([py]))

    # ---- planning -------------------------------------------------------------------------------
    def window(self, pose: tuple[float, float, float]) -> tuple[slice, slice]:
        """The crop planning runs on: everything known plus a margin, and the agent."""
        r, c, _ = self.cells(np.array([pose[0]]), np.array([pose[1]]))
        pad = int(round(self.cfg.plan_margin / self.cfg.cell))
        b0, b1, b2, b3 = self.bbox
        r0, r1 = min(b0, r[0]) - pad, max(b2, r[0]) + pad
        c0, c1 = min(b1, c[0]) - pad, max(b3, c[0]) + pad
        n0, n1 = self.shape
        return slice(max(r0, 0), min(r1 + 1, n0)), slice(max(c0, 0), min(c1 + 1, n1))

    def clearance(self, win: tuple[slice, slice]) -> np.ndarray:
        """Metres from each window cell to the nearest obstacle or bump."""
        obstacle = (self.hits[win] >= self.cfg.min_hits) | self.bumps[win]
        if not obstacle.any():
            return np.full(obstacle.shape, np.inf)
        return ndimage.distance_transform_edt(~obstacle) * self.cfg.cell

    def costs(self, win: tuple[slice, slice], pose: tuple[float, float, float]) -> np.ndarray:
        """Per-cell walking cost in the window (inf: closed)."""
        cfg = self.cfg
        clear = self.clearance(win)
        cost = 1.0 + cfg.caution_cost * (clear < cfg.caution) + cfg.unknown_cost * ~self.free[win]
        cost[clear < cfg.inflate] = np.inf
        # around the agent only obstacle cells stay closed: it may stand closer to a wall than
        # `inflate` (after a bump, beside the target) and must still be able to walk away
        r, c = self.local(win, pose)
        k = int(math.ceil(self.preset.agent.radius / cfg.cell))
        rows, cols = slice(max(r - k, 0), r + k + 1), slice(max(c - k, 0), c + k + 1)
        reopen = ~np.isfinite(cost[rows, cols]) & (clear[rows, cols] > 0.5 * cfg.cell)
        cost[rows, cols][reopen] = 1.0 + cfg.caution_cost
        return cost

    def local(self, win: tuple[slice, slice], pose) -> tuple[int, int]:
        r, c, _ = self.cells(np.array([pose[0]]), np.array([pose[1]]))
        return int(r[0]) - win[0].start, int(c[0]) - win[1].start


def shortest_paths(cost: np.ndarray, start: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra over the 8-connected grid from `start`: (H, W) metres-weighted costs (inf
    unreachable) and the (H, W) predecessor flat index of each cell (-9999 none)."""
    h, w = cost.shape
    index = np.arange(h * w).reshape(h, w)
    src, dst, weight = [], [], []
    for dr, dc in _NEIGHBOURS:
        a = index[max(-dr, 0) : h - max(dr, 0), max(-dc, 0) : w - max(dc, 0)]
        b = index[max(dr, 0) : h - max(-dr, 0), max(dc, 0) : w - max(-dc, 0)]
        wgt = 0.5 * (cost.ravel()[a] + cost.ravel()[b]) * math.hypot(dr, dc)
        ok = np.isfinite(wgt)
        src.append(a[ok])
        dst.append(b[ok])
        weight.append(wgt[ok])
    graph = csr_matrix(
        (np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(h * w,) * 2
    )
    dist, pred = dijkstra(graph, indices=start[0] * w + start[1], return_predecessors=True)
    return dist.reshape(h, w), pred.reshape(h, w)


def trace(pred: np.ndarray, goal: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells from the start to `goal` along the predecessor tree."""
    w = pred.shape[1]
    path, node = [goal], goal[0] * w + goal[1]
    while pred.ravel()[node] >= 0:
        node = int(pred.ravel()[node])
        path.append((node // w, node % w))
    return path[::-1]


def frontier_clusters(m: ObsMap, win: tuple[slice, slice], cost: np.ndarray) -> list[np.ndarray]:
    """Clusters ((n, 2) window cells) of open seen floor next to unknown cells."""
    unknown = ~(m.free[win] | (m.hits[win] > 0))
    edge = m.free[win] & np.isfinite(cost) & ~m.visited[win]
    edge &= ndimage.binary_dilation(unknown, structure=np.ones((3, 3), bool))
    labels, n = ndimage.label(edge, structure=np.ones((3, 3), bool))
    cells = np.argwhere(labels > 0)
    order = np.argsort(labels[cells[:, 0], cells[:, 1]], kind="stable")
    sizes = np.bincount(labels[cells[:, 0], cells[:, 1]], minlength=n + 1)[1:]
    clusters = np.split(cells[order], np.cumsum(sizes)[:-1]) if n else []
    return [c for c in clusters if len(c) >= m.cfg.min_frontier_cells]


def room_near(m: ObsMap, win: tuple[slice, slice], cells: np.ndarray) -> int:
    """The commonest floor room type seen around a frontier cluster, -1 if none."""
    r0, c0 = np.maximum(cells.min(0) - 5, 0)
    r1, c1 = cells.max(0) + 6
    rooms = m.room[win][r0:r1, c0:c1]
    rooms = rooms[rooms >= 0]
    return int(np.bincount(rooms).argmax()) if rooms.size else -1


def _floor_palette() -> tuple[np.ndarray, np.ndarray]:
    """Floor colours of every room type, plain and checkered (K, 3), and their room index."""
    from clcot_kit.sim.camera import CHECKER_SHADE  # the renderer's checker shade: its look

    colours, owner = [], []
    for i, name in enumerate(ROOM_NAMES):
        base = np.array(layout.ROOM_TYPES[name].floor_color, np.float32)
        colours += [base, base * CHECKER_SHADE]
        owner += [i, i]
    return np.array(colours, np.float32), np.array(owner, np.int8)


# ---- recognition helpers ------------------------------------------------------------------------
def shrink(rgb: np.ndarray, depth: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-average a frame by the integer factor that brings it to about `width` columns."""
    k = max(1, rgb.shape[1] // width)
    if k == 1:
        return rgb, depth.astype(np.float32)
    h, w = (rgb.shape[0] // k) * k, (rgb.shape[1] // k) * k
    small = rgb[:h, :w].reshape(h // k, k, w // k, k, 3).mean((1, 3)).astype(np.uint8)
    return small, depth[:h, :w].reshape(h // k, k, w // k, k).mean((1, 3)).astype(np.float32)


def look_group(category: str) -> tuple[str, ...]:
    """The categories the lookup may give for this one: its look, and looks it mixes with."""
    looks = layout.CATEGORIES.looks()
    mine = MERGED_LOOKS.get(layout.CATEGORIES[category].look, layout.CATEGORIES[category].look)
    return tuple(
        c for look, cs in looks.items() if MERGED_LOOKS.get(look, look) == mine for c in cs
    )


def region_shape(region: np.ndarray, depth: np.ndarray, height: np.ndarray, preset) -> dict:
    """A region's top and bottom height, its horizontal extent, and which frame edges cut it."""
    h, w = depth.shape
    rows, cols = np.nonzero(region)
    focal = 0.5 * w / math.tan(0.5 * math.radians(preset.camera.hfov))
    d = depth[rows, cols]
    lateral = d * (cols + 0.5 - 0.5 * w) / focal
    z = height[rows, cols]
    return {
        "top": float(np.percentile(z, 97)),
        "bottom": float(np.percentile(z, 3)),
        "extent": math.hypot(float(np.ptp(d)), float(np.ptp(lateral))),
        "cut_top": rows.min() == 0,
        "cut_bottom": rows.max() == h - 1,
        "cut_side": cols.min() == 0 or cols.max() == w - 1,
    }


def revote(label: str, shape: dict, max_error: float = math.inf) -> str | None:
    """The category of `label`'s look group whose height profile and size fit the region best;
    None when no candidate's top (or raised bottom) is within `max_error` of the region's."""
    best, best_cost = None, math.inf
    for name in look_group(label):
        cat = layout.CATEGORIES[name]
        top = 0.0 if shape["cut_top"] else abs(shape["top"] - cat.z1)
        bottom = 0.0 if shape["cut_bottom"] else abs(shape["bottom"] - cat.z0)
        if max(top, bottom if cat.z0 > 0.2 else 0.0) > max_error:
            continue
        cost = top + bottom
        diagonal = math.hypot(cat.width[1], cat.depth[1])
        cost += 0.5 * max(0.0, shape["extent"] - diagonal - 0.1)
        if not shape["cut_side"]:
            cost += 0.25 * max(0.0, min(cat.width[0], cat.depth[0]) - shape["extent"])
        if cost < best_cost:
            best, best_cost = name, cost
    return best
