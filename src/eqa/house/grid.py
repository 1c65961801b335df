"""Occupancy grid, room ids per cell, and geodesic distance fields.

A cell is free when its centre lies inside a room and is farther than the agent radius from
every wall and floor object (the obstacles are inflated by the agent's radius, exactly, as a
Minkowski sum with a disc). Geodesic distances are shortest paths in metres on the 32-connected
grid graph (moves (1,0), (1,1), (2,1), (3,1), (3,2) in all directions, no corner cutting), whose
error against the true Euclidean shortest path is below 1.3% in the worst direction and zero
along the axes and diagonals.

Row ``i`` of every array runs along y, column ``j`` along x:
cell (i, j) has centre ``(origin_x + (j + 0.5) * cell, origin_y + (i + 0.5) * cell)``.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from eqa.house.model import House, Rect
from eqa.house.walls import wall_pieces
from eqa.params import AGENT, WORLD

MARGIN = 0.3  # grid extends this far outside the house (m)
TARGET_MARGIN = 0.5  # target region: free cells within this distance of the object's box (m)
GOAL_ENTRY_MARGIN = 1.0  # cells through which the distance to a goal's centre is measured (m)


def _crossed(di: int, dj: int) -> tuple[tuple[int, int], ...]:
    """Cells other than the two ends that the straight move (di, dj) between centres touches.

    A thin band around the segment is sampled, so a move through a cell corner needs both
    cells beside the corner free (no corner cutting).
    """
    cells = set()
    n = 64 * (abs(di) + abs(dj))
    norm = np.hypot(di, dj)
    for t in np.linspace(0.0, 1.0, n + 1):
        for off in (-1e-3, 1e-3):
            pi = t * di + off * dj / norm
            pj = t * dj - off * di / norm
            cells.add((int(np.floor(pi + 0.5)), int(np.floor(pj + 0.5))))
    cells -= {(0, 0), (di, dj)}
    return tuple(sorted(cells))


# 32-connected moves: every primitive step (di, dj) with |di|, |dj| <= 3, one per undirected
# pair. Worst-direction error against the Euclidean length is 1.3%.
MOVES: tuple[tuple[int, int, tuple[tuple[int, int], ...]], ...] = tuple(
    (di, dj, _crossed(di, dj))
    for di in range(4)
    for dj in range(-3, 4)
    if (di > 0 or dj > 0) and math.gcd(di, dj) == 1
)


def obstacle_rects(house: House) -> list[Rect]:
    """Footprints that block the agent: walls reaching the floor and floor-standing objects."""
    t = house.wall_thickness / 2
    rects: list[Rect] = []
    for p in wall_pieces(house):
        if p.z[0] > 0.0:
            continue  # lintels leave the doorway walkable
        a, b = p.span
        if p.axis == "x":
            rects.append((p.coord - t, a - t, p.coord + t, b + t))
        else:
            rects.append((a - t, p.coord - t, b + t, p.coord + t))
    rects += [o.footprint for o in house.objects if o.on_floor]
    return rects


class OccupancyGrid:
    """Free space, room ids and geodesic distances of one house."""

    def __init__(self, house: House, cell: float = WORLD.grid_cell, radius: float = AGENT.radius):
        """Rasterise ``house`` at ``cell`` metres, inflating obstacles by ``radius``."""
        if not 0 < cell <= 0.1:
            raise ValueError(f"grid cell must be in (0, 0.1] m, got {cell}")
        self.house = house
        self.cell = cell
        self.radius = radius
        x0, y0, x1, y1 = house.bounds
        self.origin = (x0 - MARGIN, y0 - MARGIN)
        self.shape = (
            int(np.ceil((y1 - y0 + 2 * MARGIN) / cell)),
            int(np.ceil((x1 - x0 + 2 * MARGIN) / cell)),
        )
        self.xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * cell
        self.ys = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * cell
        self.room_id = self._rooms()
        self.free = (self.room_id >= 0) & ~self._blocked(obstacle_rects(house))

    def _rooms(self) -> np.ndarray:
        ids = np.full(self.shape, -1, dtype=np.int16)
        for r in self.house.rooms:
            x0, y0, x1, y1 = r.bbox
            cols = (self.xs >= x0) & (self.xs < x1)
            rows = (self.ys >= y0) & (self.ys < y1)
            ids[np.ix_(rows, cols)] = r.id
        return ids

    def _blocked(self, rects: list[Rect]) -> np.ndarray:
        blocked = np.zeros(self.shape, dtype=bool)
        r = self.radius
        for x0, y0, x1, y1 in rects:
            j0, i0 = self.world_to_cell(x0 - r, y0 - r)
            j1, i1 = self.world_to_cell(x1 + r, y1 + r)
            j0, i0 = max(j0, 0), max(i0, 0)
            j1, i1 = min(j1 + 1, self.shape[1]), min(i1 + 1, self.shape[0])
            xs, ys = self.xs[j0:j1], self.ys[i0:i1]
            dx = np.maximum(np.maximum(x0 - xs, xs - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - ys, ys - y1), 0.0)
            blocked[i0:i1, j0:j1] |= dy[:, None] ** 2 + dx[None, :] ** 2 <= r * r
        return blocked

    # -- coordinates ----------------------------------------------------------------------------

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(column j, row i) of the cell containing world point (x, y)."""
        return (
            int(np.floor((x - self.origin[0]) / self.cell)),
            int(np.floor((y - self.origin[1]) / self.cell)),
        )

    def cell_to_world(self, i: int, j: int) -> tuple[float, float]:
        """World (x, y) of the centre of cell (row i, column j)."""
        return (float(self.xs[j]), float(self.ys[i]))

    def room_at(self, x: float, y: float) -> int:
        """Room id at (x, y), -1 outside every room."""
        j, i = self.world_to_cell(x, y)
        if 0 <= i < self.shape[0] and 0 <= j < self.shape[1]:
            return int(self.room_id[i, j])
        return -1

    # -- connectivity and distances -------------------------------------------------------------

    def components(self) -> int:
        """Number of 4-connected components of free space."""
        return int(ndimage.label(self.free)[1])

    @cached_property
    def graph(self) -> sparse.csr_matrix:
        """The 32-connected free-space graph, edge weights in metres."""
        h, w = self.shape
        idx = np.arange(h * w).reshape(h, w)
        rows, cols, wts = [], [], []
        f = self.free
        for di, dj, via in MOVES:
            # source cells (i, j) with i in [max(0,-di), h-max(0,di)), etc.
            ok = _shifted(f, 0, 0, di, dj) & _shifted(f, di, dj, di, dj)
            for vi, vj in via:
                ok &= _shifted(f, vi, vj, di, dj)
            si, sj = np.nonzero(ok)
            si += max(0, -di)
            sj += max(0, -dj)
            a = idx[si, sj]
            b = idx[si + di, sj + dj]
            d = self.cell * float(np.hypot(di, dj))
            rows += [a, b]
            cols += [b, a]
            wts += [np.full(a.size, d), np.full(a.size, d)]
        return sparse.csr_matrix(
            (np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w,) * 2
        )

    def distance_to(self, target: np.ndarray) -> np.ndarray:
        """Geodesic distance (m) from every cell to the nearest free cell of ``target``.

        Args:
            target: boolean mask of the grid's shape; non-free cells in it are ignored.

        Returns:
            float array of the grid's shape; ``inf`` where unreachable or not free.

        Raises:
            ValueError: when ``target`` holds no free cell.
        """
        if target.shape != self.shape:
            raise ValueError(f"target mask has shape {target.shape}, grid is {self.shape}")
        sources = np.flatnonzero(target & self.free)
        if sources.size == 0:
            raise ValueError("target region holds no free cell: pick a region the agent can reach")
        dist = csgraph.dijkstra(self.graph, directed=False, indices=sources, min_only=True)
        return dist.reshape(self.shape)

    def distance_to_point(self, x: float, y: float, entry: np.ndarray) -> np.ndarray:
        """Geodesic distance (m) from every cell to the point (x, y), reached through ``entry``.

        The distance of a cell is the minimum, over the free cells c of ``entry``, of its
        geodesic distance to c plus the straight line from c to the point: the distance to an
        object's centre (which lies inside the object, off the free space) as habitat's
        DistanceToGoal measures it, never 0. ``entry`` should be cells that see the point.

        Raises:
            ValueError: when ``entry`` holds no free cell.
        """
        sources = np.flatnonzero(entry & self.free)
        if sources.size == 0:
            raise ValueError("entry region holds no free cell")
        n = self.shape[0] * self.shape[1]
        i, j = np.unravel_index(sources, self.shape)
        w = np.hypot(self.xs[j] - x, self.ys[i] - y) + 1e-9  # a zero weight would be no edge
        point = sparse.csr_matrix((w, (np.full(sources.size, n), sources)), shape=(n + 1, n + 1))
        g = sparse.bmat([[self.graph, None], [None, sparse.csr_matrix((1, 1))]]).tocsr() + point
        dist = csgraph.dijkstra(g, directed=False, indices=n)
        return dist[:n].reshape(self.shape)

    def distance_from(self, x: float, y: float) -> np.ndarray:
        """Geodesic distance (m) from the free cell at (x, y) to every cell."""
        j, i = self.world_to_cell(x, y)
        mask = np.zeros(self.shape, dtype=bool)
        mask[i, j] = True
        return self.distance_to(mask)


def object_region(grid: OccupancyGrid, house: House, object_id: int, margin: float) -> np.ndarray:
    """Free cells of the object's room within ``margin`` metres of its footprint (bool mask).

    This is the target region of a question about the object: the agent is "there" (distance
    0) anywhere in it.
    """
    o = house.objects[object_id]
    x0, y0, x1, y1 = o.footprint
    dx = np.maximum(np.maximum(x0 - grid.xs, grid.xs - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - grid.ys, grid.ys - y1), 0.0)
    near = dy[:, None] ** 2 + dx[None, :] ** 2 <= margin**2
    return near & grid.free & (grid.room_id == o.room)


def target_region(
    grid: OccupancyGrid,
    house: House,
    object_id: int | None,
    room_id: int | None = None,
    margin: float = TARGET_MARGIN,
) -> np.ndarray:
    """The target region of a question (or an env episode), where its distance is 0.

    Near the target object (:func:`object_region`); when the question has no object, or no free
    cell is near it, the free cells of ``room_id``'s room; all False when neither applies. The
    env's reward and the rollouts' distances both use this one definition.
    """
    if object_id is not None:
        region = object_region(grid, house, object_id, margin)
        if region.any():
            return region
    if room_id is None:
        return np.zeros(grid.shape, dtype=bool)
    return grid.free & (grid.room_id == room_id)


def _shifted(f: np.ndarray, oi: int, oj: int, di: int, dj: int) -> np.ndarray:
    """``f[i + oi, j + oj]`` for every source cell (i, j) whose move (di, dj) stays in the grid."""
    h, w = f.shape
    i0, i1 = max(0, -di), h - max(0, di)
    j0, j1 = max(0, -dj), w - max(0, dj)
    return f[i0 + oi : i1 + oi, j0 + oj : j1 + oj]


def distance_at(field: np.ndarray, grid: OccupancyGrid, x: float, y: float) -> float:
    """Geodesic distance at a continuous position: its cell, or the nearest finite neighbour.

    The collider (exact disc) admits positions whose grid cell centre is blocked; those take the
    smallest distance of the cells around them.
    """
    j, i = grid.world_to_cell(x, y)
    d = field[i, j]
    if np.isfinite(d):
        return float(d)
    for r in (1, 2):
        win = field[max(0, i - r) : i + r + 1, max(0, j - r) : j + r + 1]
        fin = win[np.isfinite(win)]
        if fin.size:
            return float(fin.min())
    return float("inf")
