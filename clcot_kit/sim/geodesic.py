"""Where the agent can stand, and how far it is to walk: an occupancy grid with geodesic distances.

ObjectNav measures progress by *geodesic* distance, the length of the shortest walk around walls
and furniture, not the straight line. We compute it on a grid of `nav.cell_size` cells:

1. **Occupied** cells: every cell a wall footprint, or the footprint of an object that reaches
   below the agent's height (`Box.is_obstacle`), overlaps. Pictures and towels hung above the
   agent are boxes the camera sees but not obstacles. Rasterising by *overlap* never lets a thin
   wall slip between cell centres.
2. **Navigable** cells: inside the house (centre in a room or a door opening) and with the
   centre farther than `agent.radius` from every obstacle footprint. The clearance is measured
   exactly from each cell centre to the boxes themselves, not between rasterised cells (which
   would be off by up to a cell diagonal), so the grid agrees with the physics: a disc of the
   agent's radius at a navigable centre never touches an obstacle, and a gap the agent's body
   fits through by a cell or more is open on the grid too.
3. **Distances**: Dijkstra (scipy.sparse.csgraph) over navigable cells with 16 neighbours, the 8
   king moves plus the 8 knight moves (1, 2), each with its true length. 8 neighbours alone
   overestimate oblique distances by up to 1 / cos(22.5°) - 1 ≈ 8 % (a path of 45-degree
   zig-zags); 16 neighbours, whose directions are at most 26.6° apart, cut that to
   1 / cos(13.3°) - 1 < 3 %, which matters because SPL divides by the start distance. A move is
   allowed only if the cells its straight segment passes through are navigable too, so paths never
   cut a blocked corner. The graph is built once per grid; each distance field is one
   multi-source Dijkstra run from the goal cells.
4. **Goal view points** (`goal_mask`): navigable cells within `reach` of a target instance that
   *see* it: the straight segment from the cell centre to the instance's nearest point crosses
   no other obstacle. Distance alone is not enough: a body pressed against the far side of a
   thin wall can be within reach of an object standing on this side.

Coordinates: cell (row, col) covers x in `origin_x + col * cell ... + cell` and y likewise with
`row`: rows index y (row 0 is the south edge), columns index x.

Distance fields are cached by the grid (keyed by the goal mask's bytes, the last
`_FIELD_CACHE_SIZE` masks), and
returned read-only so a caller cannot corrupt the cache.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from clcot_kit.core import layout
from clcot_kit.core.config import AgentConfig, NavConfig
from clcot_kit.sim.gridgeom import (
    Rect,
    centre_span,
    centres,
    check_reach,
    door_passage,
    grid_moves,
    overlap_span,
    rect_distance,
    segments_cross_boxes,
)
from clcot_kit.sim.scene import Box, Scene

__all__ = ["NavGrid", "Rect", "door_passage", "segments_cross_boxes"]


_MOVES = grid_moves()
SNAP_CELLS = 4
"""`distance_at` looks this many cells around a position for navigable cells."""
_FIELD_CACHE_SIZE = 32


class NavGrid:
    """Occupancy grid of one scene, with navigable cells, goal masks and geodesic distances.

    Attributes: `cell` (m), `shape` (H, W), `origin` (world x, y of the corner of cell (0, 0)),
    `occupied`, `inside`, `navigable` ((H, W) bool), `clearance` ((H, W) metres from a cell
    centre to the nearest obstacle footprint, exact up to radius + one cell, inf beyond) and
    `obstacles` ((N, 4) x0, y0, x1, y1 of the obstacle footprints).
    Build one with `NavGrid.from_scene`.
    """

    def __init__(
        self,
        occupied: np.ndarray,
        clearance: np.ndarray,
        inside: np.ndarray,
        origin: tuple[float, float],
        cell: float,
        radius: float,
        obstacles: np.ndarray | None = None,
    ):
        self.cell = float(cell)
        self.origin = (float(origin[0]), float(origin[1]))
        self.occupied = occupied  # (H, W) bool
        self.clearance = clearance  # (H, W) metres, exact up to radius + one cell, inf beyond
        self.inside = inside  # (H, W) bool, cell centre in a room or a door opening
        self.shape = occupied.shape
        self.radius = float(radius)
        self.navigable = inside & (clearance > self.radius)  # (H, W) bool
        # (N, 4) x0, y0, x1, y1 of every obstacle footprint, for lines of sight to goals
        self.obstacles = np.zeros((0, 4)) if obstacles is None else np.asarray(obstacles, float)
        self._graph: tuple[csr_matrix, np.ndarray] | None = None
        self._fields: dict[bytes, np.ndarray] = {}
        self._last_snap: tuple | None = None  # (field, x, y, result): turns reuse it, see _snap

    # ---- construction ---------------------------------------------------------------------------
    @classmethod
    def from_scene(cls, scene: Scene, nav: NavConfig, agent: AgentConfig) -> NavGrid:
        """The grid over the whole house `[0, width] x [0, depth]`."""
        inside = [(r.x0, r.y0, r.x1, r.y1) for r in scene.rooms]
        inside += [door_passage(d, scene.rooms) for d in scene.doors]
        return cls.from_boxes(scene.boxes, inside, (0.0, 0.0, scene.width, scene.depth), nav, agent)

    @classmethod
    def from_boxes(
        cls,
        boxes: Iterable[Box],
        inside: Iterable[Rect],
        bounds: Rect,
        nav: NavConfig,
        agent: AgentConfig,
    ) -> NavGrid:
        """A grid over `bounds` from boxes and the rectangles that count as inside the house
        (the generator uses this to check one room at a time)."""
        cell = float(nav.cell_size)
        if not cell > 0:
            raise ValueError(f"nav.cell_size must be > 0, got {nav.cell_size!r}")
        x0, y0, x1, y1 = bounds
        shape = (
            max(1, math.ceil((y1 - y0) / cell - 1e-9)),
            max(1, math.ceil((x1 - x0) / cell - 1e-9)),
        )
        origin = (x0, y0)
        occupied, inside_mask = np.zeros(shape, bool), np.zeros(shape, bool)
        clearance = np.full(shape, np.inf)
        xs, ys = centres(origin, cell, shape)
        near = agent.radius + cell  # beyond this the exact distance does not matter
        obstacles = [b for b in boxes if b.is_obstacle(agent.height)]
        for b in obstacles:
            rows, cols = overlap_span(b.x0, b.y0, b.x1, b.y1, origin, cell, shape)
            occupied[rows, cols] = True
            rows, cols = overlap_span(
                b.x0 - near, b.y0 - near, b.x1 + near, b.y1 + near, origin, cell, shape
            )
            dist = rect_distance((b.x0, b.y0, b.x1, b.y1), xs[cols], ys[rows])
            np.minimum(clearance[rows, cols], dist, out=clearance[rows, cols])
        for rect in inside:
            rows, cols = centre_span(*rect, origin, cell, shape)
            inside_mask[rows, cols] = True
        rects = np.array([[b.x0, b.y0, b.x1, b.y1] for b in obstacles], float).reshape(-1, 4)
        return cls(occupied, clearance, inside_mask, origin, cell, agent.radius, rects)

    # ---- coordinates ----------------------------------------------------------------------------
    def restricted(self, allowed: np.ndarray) -> NavGrid:
        """The same grid with only `allowed & navigable` cells walkable (e.g. the floor an agent
        has seen): a new graph and an empty field cache, the arrays shared read-only."""
        allowed = np.asarray(allowed, bool)
        if allowed.shape != self.shape:
            raise ValueError(f"allowed shape {allowed.shape} does not match the grid {self.shape}")
        grid = NavGrid.__new__(NavGrid)
        grid.__dict__.update(self.__dict__)
        grid.navigable = self.navigable & allowed
        grid._graph, grid._fields = None, {}
        return grid

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing the point (may lie outside the grid)."""
        return (
            math.floor((y - self.origin[1]) / self.cell),
            math.floor((x - self.origin[0]) / self.cell),
        )

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) of the cell centre."""
        return (self.origin[0] + (col + 0.5) * self.cell, self.origin[1] + (row + 0.5) * self.cell)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x of every column centre (W,) and y of every row centre (H,)."""
        return centres(self.origin, self.cell, self.shape)

    # ---- goals and distances --------------------------------------------------------------------
    def goal_mask(self, scene: Scene, category: str, reach: float) -> np.ndarray:
        """(H, W) bool: the view points of a category, the union of `view_cells` over its
        instances: navigable cells within `reach` m of an instance footprint that see it.

        `reach` is the caller's (agent radius + success distance). Empty if the category has no
        instance in the scene or none can be approached."""
        layout.category_id(category)  # ValueError listing the allowed names
        check_reach(reach)
        mask = np.zeros(self.shape, bool)
        for b in scene.instances_of(category):
            mask |= self.view_cells((b.x0, b.y0, b.x1, b.y1), reach)
        return mask

    def view_cells(self, rect: Rect, reach: float) -> np.ndarray:
        """(H, W) bool: navigable cells within `reach` of the rectangle from whose centre the
        straight segment to the rectangle's nearest point passes through no other obstacle
        footprint (a wall, or furniture the agent cannot pass under)."""
        x0, y0, x1, y1 = rect
        grown = (x0 - check_reach(reach), y0 - reach, x1 + reach, y1 + reach)
        rows, cols = overlap_span(*grown, self.origin, self.cell, self.shape)
        xs, ys = self.cell_centres()
        xs, ys = xs[cols], ys[rows]  # (w,), (h,) centres of the window
        window = (rect_distance(rect, xs, ys) <= reach) & self.navigable[rows, cols]  # (h, w)
        r, c = np.nonzero(window)  # candidate cells, then a line of sight for each
        starts = np.stack([xs[c], ys[r]], axis=1)  # (n, 2)
        ends = np.stack([np.clip(xs[c], x0, x1), np.clip(ys[r], y0, y1)], axis=1)  # nearest
        box = self.obstacles  # (N, 4); only boxes meeting the grown rectangle can cut a segment
        meets = np.all((box[:, :2] < grown[2:]) & (box[:, 2:] > grown[:2]), axis=1)
        # the instance itself can never hide its own nearest point; leave it out all the same
        meets &= ~np.all(box == np.asarray(rect, float), axis=1)
        window[r, c] = ~segments_cross_boxes(starts, ends, box[meets])
        mask = np.zeros(self.shape, bool)
        mask[rows, cols] = window
        return mask

    def near_rects(self, rects: Iterable[Rect], reach: float) -> np.ndarray:
        """(H, W) bool: navigable cells whose centre is within `reach` of any rectangle."""
        mask = np.zeros(self.shape, bool)
        xs, ys = self.cell_centres()
        for x0, y0, x1, y1 in rects:
            rows, cols = overlap_span(
                x0 - reach, y0 - reach, x1 + reach, y1 + reach, self.origin, self.cell, self.shape
            )
            mask[rows, cols] |= rect_distance((x0, y0, x1, y1), xs[cols], ys[rows]) <= reach
        return mask & self.navigable

    def distance_field(self, mask: np.ndarray) -> np.ndarray:
        """(H, W) float64 geodesic metres from every cell to the nearest navigable masked cell;
        inf where unreachable or not navigable. Cached by mask; the result is read-only."""
        mask = np.asarray(mask)
        if mask.shape != self.shape:
            raise ValueError(f"mask shape {mask.shape} does not match the grid {self.shape}")
        sources = mask.astype(bool) & self.navigable
        key = hashlib.blake2b(np.packbits(sources).tobytes(), digest_size=16).digest()
        if key not in self._fields:
            if len(self._fields) >= _FIELD_CACHE_SIZE:
                self._fields.pop(next(iter(self._fields)))
            self._fields[key] = self._compute_field(sources)
        return self._fields[key]

    def _compute_field(self, sources: np.ndarray) -> np.ndarray:
        field = np.full(self.shape, np.inf)
        graph, node_of = self._build_graph()
        goal_nodes = node_of[sources.ravel()]
        if goal_nodes.size:
            d = dijkstra(graph, directed=True, indices=goal_nodes, min_only=True)
            field[self.navigable] = d * self.cell
        field.flags.writeable = False
        return field

    def _build_graph(self) -> tuple[csr_matrix, np.ndarray]:
        """Sparse graph over navigable cells (CSR built row by row, no sorting) and the node index
        of every flat cell (-1 for cells that are not navigable)."""
        if self._graph is not None:
            return self._graph
        h, w = self.shape
        nav = self.navigable
        node_of = np.full((h + 4, w + 4), -1, np.int32)  # a 2-cell border so moves never wrap
        node_of[2:-2, 2:-2][nav] = np.arange(int(nav.sum()), dtype=np.int32)
        open_ = node_of >= 0  # (H + 4, W + 4) navigable, padded

        def shifted(grid: np.ndarray, dr: int, dc: int) -> np.ndarray:
            return grid[2 + dr : 2 + dr + h, 2 + dc : 2 + dc + w]

        columns = []
        for dr, dc, _, crossed in _MOVES:
            ok = shifted(open_, dr, dc).copy()
            for cr, cc in crossed:
                ok &= shifted(open_, cr, cc)
            columns.append(np.where(ok, shifted(node_of, dr, dc), -1)[nav])  # (N,)
        neighbours = np.stack(columns, axis=1)  # (N, 16) node ids, -1 where the move is blocked
        lengths = np.array([length for _, _, length, _ in _MOVES])
        valid = neighbours >= 0
        indptr = np.concatenate([[0], np.cumsum(valid.sum(axis=1))])
        data = np.broadcast_to(lengths, valid.shape)[valid]
        n = neighbours.shape[0]
        graph = csr_matrix((data, neighbours[valid], indptr), shape=(n, n))
        self._graph = (graph, node_of[2:-2, 2:-2].ravel())
        return self._graph

    def distance_at(self, field: np.ndarray, x: float, y: float) -> float:
        """The field at a continuous position: the least `field[cell] + |p - centre(cell)|` over
        navigable cells within SNAP_CELLS cells. This also covers a pose the physics allows whose
        own cell the conservative grid marks blocked (centre exactly `radius` from a wall)."""
        return self._snap(field, x, y)[0]

    def _snap(self, field: np.ndarray, x: float, y: float) -> tuple[float, tuple[int, int] | None]:
        last = self._last_snap  # an agent that turns or looks asks again for the same point
        if last is not None and last[0] is field and last[1] == x and last[2] == y:
            return last[3]
        result = self._snap_fresh(field, x, y)
        if isinstance(field, np.ndarray) and not field.flags.writeable:  # it cannot change
            self._last_snap = (field, x, y, result)
        return result

    def _snap_fresh(self, field, x, y) -> tuple[float, tuple[int, int] | None]:
        if np.shape(field) != self.shape:
            raise ValueError(f"field shape {np.shape(field)} does not match the grid {self.shape}")
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"position must be finite, got ({x!r}, {y!r})")
        row, col = self.world_to_cell(x, y)
        if 0 < row < self.shape[0] - 1 and 0 < col < self.shape[1] - 1 and self.navigable[row, col]:
            # The usual case (the agent's own cell is navigable): the 3x3 neighbourhood already
            # holds the minimum to within a few mm; plain Python beats numpy on nine cells.
            return self._snap_near(field, x, y, row, col)
        r0, r1 = max(row - SNAP_CELLS, 0), min(row + SNAP_CELLS + 1, self.shape[0])
        c0, c1 = max(col - SNAP_CELLS, 0), min(col + SNAP_CELLS + 1, self.shape[1])
        if r0 >= r1 or c0 >= c1:
            return math.inf, None
        ys = self.origin[1] + (np.arange(r0, r1) + 0.5) * self.cell - y  # (h,)
        xs = self.origin[0] + (np.arange(c0, c1) + 0.5) * self.cell - x  # (w,)
        total = field[r0:r1, c0:c1] + np.sqrt(ys[:, None] ** 2 + xs[None, :] ** 2)  # (h, w)
        best = int(np.argmin(total))
        row_in, col_in = divmod(best, c1 - c0)
        value = float(total[row_in, col_in])
        if not math.isfinite(value):
            return math.inf, None
        return value, (r0 + row_in, c0 + col_in)

    def _snap_near(self, field, x, y, row, col) -> tuple[float, tuple[int, int] | None]:
        best, best_cell = math.inf, None
        ox, oy, cell = self.origin[0], self.origin[1], self.cell
        for r in (row - 1, row, row + 1):
            dy = oy + (r + 0.5) * cell - y
            for c in (col - 1, col, col + 1):
                value = field[r, c] + math.hypot(ox + (c + 0.5) * cell - x, dy)
                if value < best:
                    best, best_cell = float(value), (r, c)
        return best, best_cell

    def shortest_path(self, field: np.ndarray, x: float, y: float) -> np.ndarray:
        """(N, 2) world points from (x, y) to the goal set, following the field downhill along
        the graph's moves; shape (0, 2) when the goal cannot be reached from (x, y)."""
        _, cell = self._snap(field, x, y)
        if cell is None:
            return np.zeros((0, 2))
        points = [(float(x), float(y))]
        r, c = cell
        for _ in range(int(self.navigable.sum()) + 1):
            points.append(self.cell_to_world(r, c))
            if field[r, c] <= 0.0:
                return np.array(points)
            step = self._downhill(field, r, c)
            if step is None:
                break  # no downhill move: only possible if the field is not this grid's
            r, c = step
        raise ValueError("the field has no downhill path to its goal; was it made by this grid?")

    def _downhill(self, field: np.ndarray, r: int, c: int) -> tuple[int, int] | None:
        """The graph move from (r, c) that lowers `field + step length` most, if any does."""
        best, best_cell = field[r, c] + 1e-9, None
        h, w = self.shape
        for dr, dc, length, crossed in _MOVES:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w and self.navigable[nr, nc]):
                continue
            if not all(self.navigable[r + cr, c + cc] for cr, cc in crossed):
                continue
            value = field[nr, nc] + length * self.cell
            if value < best and field[nr, nc] < field[r, c]:
                best, best_cell = value, (nr, nc)
        return best_cell

    # ---- sampling and checks --------------------------------------------------------------------
    def sample_navigable(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        """(n, 2) world points: centres of navigable cells drawn uniformly (with replacement)."""
        cells = np.flatnonzero(self.navigable)
        if cells.size == 0:
            raise ValueError("the grid has no navigable cell to sample")
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        rows, cols = np.divmod(cells[rng.integers(0, cells.size, size=n)], self.shape[1])
        xs, ys = self.cell_centres()
        return np.stack([xs[cols], ys[rows]], axis=1)

    def components(self) -> tuple[np.ndarray, int]:
        """Connected components of the navigable cells: (H, W) labels (0 = not navigable) and
        their number. 4-neighbour labelling matches the graph, whose diagonal and knight moves all
        need their orthogonal cells navigable."""
        labels, count = ndimage.label(self.navigable)
        return labels, int(count)

    def connectivity_problems(self, scene: Scene) -> list[str]:
        """What keeps the agent from reaching every room: rooms without navigable cells and
        navigable cells split into several components. Empty when all is well."""
        labels, count = self.components()
        problems = [] if count == 1 else [f"navigable floor splits into {count} components"]
        for room in scene.rooms:
            rows, cols = centre_span(
                room.x0, room.y0, room.x1, room.y1, self.origin, self.cell, self.shape
            )
            if not self.navigable[rows, cols].any():
                problems.append(f"room {room.room_id} ({room.room_type}) has no navigable cell")
        return problems

    def room_connectivity_ok(self, scene: Scene) -> bool:
        """True when every room has navigable cells and they all form one component."""
        return not self.connectivity_problems(scene)
