"""Walking routes through a furnished room: shortest paths on a floor occupancy grid.

The free floor is a grid of 10 cm cells that keeps a clearance from the walls and from every
footprint; a route between two standing points is the straight line when that is free, else
the shortest 8-connected grid path (Dijkstra) shortened by line-of-sight string pulling.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .room import Footprint, Room

CELL = 0.1   # metres


class FreeSpace:
    """Where a person can walk: inside the walls by ``wall_clear``, ``object_clear`` away from
    every footprint."""

    def __init__(self, room: Room, footprints: list[Footprint], wall_clear: float,
                 object_clear: float):
        self.room = room
        self.shape = tuple(np.maximum(np.ceil(room.size[1::-1] / CELL).astype(int), 1))
        iy, ix = np.indices(self.shape)
        self.centres = room.origin[:2] + (np.stack([ix, iy], -1).reshape(-1, 2) + 0.5) * CELL
        free = room.contains(self.centres, wall_clear)
        for fp in footprints:
            free &= ~fp.contains(self.centres, object_clear)
        self.free = free
        self._graph = None

    def _cell(self, xy: np.ndarray) -> int:
        """Flat index of the free cell nearest to (2,) ``xy`` (any cell if none is free)."""
        d = np.linalg.norm(self.centres - xy, axis=1)
        if self.free.any():
            d = np.where(self.free, d, np.inf)
        return int(np.argmin(d))

    def nearest_free(self, xy: np.ndarray) -> np.ndarray:
        """(2,) centre of the free cell nearest to (2,) ``xy``."""
        return self.centres[self._cell(xy)].copy()

    def clear_line(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the segment a -> b crosses only free cells."""
        n = max(int(np.linalg.norm(b - a) / (CELL / 2)), 1)
        pts = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
        idx = np.floor((pts - self.room.origin[:2]) / CELL).astype(int)
        ny, nx = self.shape
        ok = (idx[:, 0] >= 0) & (idx[:, 0] < nx) & (idx[:, 1] >= 0) & (idx[:, 1] < ny)
        if not ok.all():
            return False
        return bool(self.free[idx[:, 1] * nx + idx[:, 0]].all())

    def graph(self):
        """Sparse 8-connected graph of the free cells (metres), built once."""
        if self._graph is None:
            ny, nx = self.shape
            rows, cols, w = [], [], []
            index = np.arange(ny * nx).reshape(ny, nx)
            for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a = index[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)]
                b = index[max(0, dy):ny + min(0, dy) or None, max(0, dx):nx + min(0, dx) or None]
                a, b = a.reshape(-1), b.reshape(-1)
                keep = self.free[a] & self.free[b]
                rows.append(a[keep])
                cols.append(b[keep])
                w.append(np.full(keep.sum(), CELL * np.hypot(dx, dy)))
            r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
            self._graph = coo_matrix((w, (r, c)), shape=(ny * nx, ny * nx)).tocsr()
        return self._graph

    def route(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """(K, 2) waypoints from ``a`` to ``b`` (both included) around the furniture, or None
        when the free floor does not connect them."""
        if self.clear_line(a, b):
            return np.array([a, b])
        start, goal = self._cell(a), self._cell(b)
        _, pred = dijkstra(self.graph(), directed=False, indices=start,
                           return_predecessors=True)
        if pred[goal] < 0 and goal != start:
            return None
        cells = [goal]
        while cells[-1] != start:
            cells.append(int(pred[cells[-1]]))
        pts = np.vstack([a, self.centres[cells[::-1]], b])
        return self._pull(pts)

    def _pull(self, pts: np.ndarray) -> np.ndarray:
        """Drop waypoints that the previous kept one sees past (string pulling)."""
        out, i = [pts[0]], 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.clear_line(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return np.array(out)
