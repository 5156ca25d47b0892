"""The human-like searcher's own map: what it has seen, built from its depth and what is visible.

The searcher does not read the house. Every step it looks at its RGB-D frame and the objects it
recognises in it (the renderer's instance map stands in for a person's object recognition), and
it knows its own pose. From these it keeps:

- `seen` (H, W) bool on the simulator's 5 cm grid: floor it has seen. For each image column the
  nearest pixel that is neither floor nor ceiling (its height, from depth and the pixel's
  elevation, is between) bounds the free space along that column's ray; the cells along the ray
  up to it are seen, and so is the cell it hits.
- `objects`: instance id -> (category, the largest fraction of a frame it has covered).
- `rooms_seen`: rooms whose floor it has seen. Each room type has its own floor colour, so a
  glance through a door tells a person "that is a kitchen"; we read the room of seen cells from
  the floor plan instead of classifying colours, which gives the same answer.

Which seen floor is walkable is taken from the simulator's grid (people judge that at a glance);
unseen floor is never planned through. Frontiers, the seen walkable cells next to unseen ones,
are where exploring can continue (Yamauchi's frontier exploration, the classic model of search).
The map updates only at zero pitch, the pose the searcher walks in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from clcot_kit.core.config import CameraConfig
from clcot_kit.sim.camera import Frame
from clcot_kit.sim.geodesic import NavGrid
from clcot_kit.sim.scene import Scene

FLOOR_TOLERANCE = 0.03  # m: pixels this close to the floor or ceiling are not obstacles


@dataclass
class Frontier:
    cells: np.ndarray
    """(n, 2) row, col of the frontier cells."""
    centre: tuple[float, float]
    """World x, y of the frontier cell nearest the cluster's mean."""
    room_id: int
    """Room of the seen floor around the frontier (-1 if none)."""


class EgoMap:
    """A map built only from egocentric observations; see the module docstring."""

    def __init__(
        self,
        scene: Scene,
        navgrid: NavGrid,
        camera_height: float,
        hfov: float,
        width: int,
        max_depth: float = CameraConfig.max_depth,
    ) -> None:
        self.scene, self.navgrid = scene, navgrid
        self.camera_height = camera_height
        self.seen = np.zeros(navgrid.shape, bool)  # (H, W)
        self.objects: dict[int, tuple[str, float]] = {}
        self.rooms_seen: set[int] = set()
        self.room_raster = _room_raster(scene, navgrid)  # (H, W) room id, -1 outside rooms
        self.focal = 0.5 * width / math.tan(0.5 * math.radians(hfov))  # pixels (fx = fy)
        self.azimuth = np.arctan((np.arange(width) + 0.5 - 0.5 * width) / self.focal)  # (W,)
        # march every other column at half a cell: dense enough that no cell is skipped at the
        # camera's range (depth is clipped there, so no ray is longer)
        self.ray_columns = np.arange(0, width, 2 if width > 96 else 1)
        self.ray_steps = np.arange(0.0, max_depth + 1e-9, 0.5 * navgrid.cell)  # (S,) metres

    def update(self, frame: Frame, pose: tuple[float, float, float, float]) -> None:
        """Add one frame seen from `pose` (x, y, heading, pitch) to the map."""
        x, y, heading, pitch = pose
        self._update_objects(frame)
        if abs(pitch) > 1e-6:
            return  # pitched frames would need the keystone; the searcher maps when level
        reach = self._column_reach(frame.depth)  # (W,) forward metres of free floor
        cols = self.ray_columns
        ray_len = reach[cols] / np.cos(self.azimuth[cols])  # (C,) along the ray
        angles = heading - self.azimuth[cols]  # (C,) world angle of each column's ray
        t = self.ray_steps[None, :]  # (1, S)
        keep = t <= ray_len[:, None] + 0.5 * self.navgrid.cell  # (C, S), includes the hit cell
        px = x + t * np.cos(angles)[:, None]
        py = y + t * np.sin(angles)[:, None]
        self._mark(px[keep], py[keep])

    def _column_reach(self, depth: np.ndarray) -> np.ndarray:
        """(W,) forward distance to the nearest obstacle pixel in each column, or the farthest
        floor seen when nothing stands in the way (depth is clipped at the camera's range)."""
        h = depth.shape[0]
        v = (0.5 * h - np.arange(h) - 0.5) / self.focal  # (H,) tangent of each row's elevation
        z = self.camera_height + v[:, None] * depth  # (H, W) height of each pixel's point
        solid = (z > FLOOR_TOLERANCE) & (z < self.scene.wall_height - FLOOR_TOLERANCE)
        obstacle = np.where(solid, depth, np.inf).min(axis=0)  # (W,) walls and furniture
        floor = np.where(z <= FLOOR_TOLERANCE, depth, 0.0).max(axis=0)  # (W,)
        return np.where(np.isfinite(obstacle), obstacle, floor)

    def _mark(self, xs: np.ndarray, ys: np.ndarray) -> None:
        g = self.navgrid
        cols = np.floor((xs - g.origin[0]) / g.cell).astype(np.int64)
        rows = np.floor((ys - g.origin[1]) / g.cell).astype(np.int64)
        ok = (rows >= 0) & (rows < g.shape[0]) & (cols >= 0) & (cols < g.shape[1])
        rows, cols = rows[ok], cols[ok]
        new = ~self.seen[rows, cols]
        self.seen[rows, cols] = True
        if new.any():
            rooms = np.unique(self.room_raster[rows[new], cols[new]])
            self.rooms_seen.update(int(r) for r in rooms if r >= 0)

    def _update_objects(self, frame: Frame) -> None:
        ids, counts = np.unique(frame.instance, return_counts=True)
        total = frame.instance.size
        for iid, n in zip(ids.tolist(), counts.tolist(), strict=True):
            if iid == 0:
                continue
            category = self.scene.boxes[iid - 1].category
            best = max(n / total, self.objects.get(iid, ("", 0.0))[1])
            self.objects[iid] = (category, best)

    # ---- planning views -----------------------------------------------------------------------
    def walkable(self) -> np.ndarray:
        """(H, W) bool: seen floor that the body fits on."""
        return self.seen & self.navgrid.navigable

    def approach_field(self, box, reach: float, position: tuple[float, float]) -> np.ndarray | None:
        """Distance field to the spots within `reach` of a box (its view cells) through seen
        walkable floor plus those spots (the object is in view, so is the floor at its foot, give
        or take its shadow); None while no seen floor leads there from `position`."""
        grid = self.navgrid
        goal = grid.view_cells((box.x0, box.y0, box.x1, box.y1), reach)
        if not goal.any():
            return None
        seen_grid = grid.restricted(self.seen | goal)
        field = seen_grid.distance_field(goal)
        return field if math.isfinite(seen_grid.distance_at(field, *position)) else None

    def frontiers(self, min_cells: int = 4) -> list[Frontier]:
        """Clusters of seen walkable cells next to unseen cells, largest first."""
        walk = self.walkable()
        unseen_near = ndimage.binary_dilation(~self.seen, structure=np.ones((3, 3), bool))
        edge = walk & unseen_near
        labels, n = ndimage.label(edge, structure=np.ones((3, 3), bool))
        out = []
        for index in range(1, n + 1):
            cells = np.argwhere(labels == index)
            if len(cells) < min_cells:
                continue
            mean = cells.mean(axis=0)
            r, c = cells[np.argmin(((cells - mean) ** 2).sum(axis=1))]
            out.append(
                Frontier(
                    cells, self.navgrid.cell_to_world(int(r), int(c)), self._room_beyond(cells)
                )
            )
        out.sort(key=lambda f: -len(f.cells))
        return out

    def _room_beyond(self, cells: np.ndarray) -> int:
        """The room a frontier belongs to, read from *seen* floor only: the commonest room of
        the seen cells around it (through a door, the far room's glimpsed floor counts)."""
        h, w = self.seen.shape
        r0, c0 = np.maximum(cells.min(axis=0) - 6, 0)
        r1, c1 = np.minimum(cells.max(axis=0) + 7, (h, w))
        rooms = self.room_raster[r0:r1, c0:c1][self.seen[r0:r1, c0:c1]]
        rooms = rooms[rooms >= 0]
        return int(np.bincount(rooms).argmax()) if rooms.size else -1


def _room_raster(scene: Scene, navgrid: NavGrid) -> np.ndarray:
    """(H, W) room id of every grid cell centre, -1 in walls and doorways."""
    xs, ys = navgrid.cell_centres()
    raster = np.full(navgrid.shape, -1, np.int64)
    for room in scene.rooms:
        inside_x = (xs >= room.x0) & (xs <= room.x1)
        inside_y = (ys >= room.y0) & (ys <= room.y1)
        raster[np.ix_(inside_y, inside_x)] = room.room_id
    return raster
