"""The cell list object: owns its buffers across steps, grows them on overflow."""
from __future__ import annotations

import numpy as np

from . import _kernels

# A body counts as large (queried, not binned) when its reach (radius plus margin) exceeds
# this multiple of the median reach: a polydisperse bed keeps the cell size of its typical
# grains, and a bed whose margins all grow together (shaken: every body moves at the drive's
# speed) stays binned in larger cells. (Against the median radius alone, the 3D preset's
# shaken bed made 500-1000 of its 1001 bodies large, a search of all pairs: 12 ms a search
# instead of 2.)
LARGE_BODY_FACTOR = 2.0
# The dense grid never holds more than this many cells per body (far-flung bodies would
# otherwise make it huge); past that the cell size grows, which stays correct, only slower.
MAX_CELLS_PER_BODY = 8


class CellList:
    """Finds every pair i < j with |x_i - x_j| <= r_i + r_j + eps (the eps-active set, eq. 15).

    allocate once, `update(position, eps)` every step; buffers double whenever a step
    overflows them, so a search never misses a pair and never reallocates in steady state.
    """

    def __init__(self, radius: np.ndarray, dim: int, pair_capacity: int | None = None):
        self.radius = np.ascontiguousarray(radius, dtype=float)
        self.dim = dim
        n = self.radius.shape[0]
        self.is_small = np.empty(n, np.bool_)
        self._large = np.empty(n, np.int64)
        self._lo = np.empty(dim)
        self._hi = np.empty(dim)
        self._classify(self.radius)
        self.pair_start = np.zeros(n + 1, np.int64)
        self._pair_buffers(pair_capacity or max(16, 8 * n))
        self.cell_bodies = np.empty(n, np.int64)
        self.body_cell = np.empty(n, np.int64)
        self.cell_position = np.empty((n, dim))
        self.cell_radius = np.empty(n)
        self.cell_start = np.zeros(1, np.int64)
        self.overflows = 0  # how often the pair buffer had to grow

    def _classify(self, reach_radius: np.ndarray) -> None:
        """Bodies whose search radius exceeds LARGE_BODY_FACTOR x the median one are
        queried, not binned."""
        count, self.small_radius = _kernels.classify(reach_radius, LARGE_BODY_FACTOR,
                                                     self.is_small, self._large)
        self.large = self._large[:count]

    def update(self, position: np.ndarray, eps: float,
               margin: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Returns (pair_start (N+1,), pair_j (P,)) views: partners of i are
        pair_j[pair_start[i]:pair_start[i+1]], all > i and sorted.

        margin: an extra reach per body (N,): then pairs within
        r_i + margin_i + r_j + margin_j + eps are found (a fast body looks further; one that
        outgrows the threshold is queried instead of binned, so it does not enlarge the cells)."""
        n = position.shape[0]
        if n == 0:
            return self.pair_start, self.pair_j[:0]
        radius = self.radius if margin is None else self.radius + margin
        self._classify(radius)
        lo, cell, dims = self._grid(position, eps)
        n_cells = int(np.prod(dims))
        if self.cell_start.shape[0] < n_cells + 1:
            self.cell_start = np.zeros(max(n_cells + 1, 2 * self.cell_start.shape[0]), np.int64)
        cell_start = self.cell_start[: n_cells + 1]
        _kernels.bin_bodies(position, radius, self.is_small, lo, cell, dims, cell_start,
                            self.cell_bodies, self.body_cell, self.cell_position,
                            self.cell_radius)
        while True:
            count = _kernels.find_pairs(position, radius, eps, self.large,
                                        self.small_radius, lo, cell, dims, cell_start,
                                        self.cell_bodies, self.cell_position,
                                        self.cell_radius, self.found_i, self.found_j,
                                        self.pair_start, self.pair_j)
            if count <= self.pair_j.shape[0]:
                return self.pair_start, self.pair_j[:count]
            self.overflows += 1
            self._pair_buffers(2 * count)

    def _pair_buffers(self, capacity: int) -> None:
        self.pair_j = np.empty(capacity, np.int64)
        self.found_i = np.empty(capacity, np.int64)   # the pairs as found, before their sort
        self.found_j = np.empty(capacity, np.int64)

    def _grid(self, position, eps):
        lo, hi = self._lo, self._hi
        _kernels.small_bounds(position, self.is_small, lo, hi)
        cell = max(2.0 * self.small_radius + eps, 1e-12)
        extent = np.maximum(hi - lo, 0.0)
        limit = MAX_CELLS_PER_BODY * position.shape[0] + 64
        while True:
            dims = (np.floor(extent / cell).astype(np.int64) + 1)
            if np.prod(dims.astype(float)) <= limit:
                return lo, cell, dims
            cell *= 1.5


def brute_force_pairs(position: np.ndarray, radius: np.ndarray, eps: float) -> np.ndarray:
    """O(N^2) reference: (P, 2) array of pairs i < j in the eps-active range."""
    n = position.shape[0]
    cap = max(16, 8 * n)
    while True:
        out_i = np.empty(cap, np.int64)
        out_j = np.empty(cap, np.int64)
        count = _kernels.brute_force(np.ascontiguousarray(position, float),
                                     np.ascontiguousarray(radius, float), eps, out_i, out_j)
        if count <= cap:
            return np.stack([out_i[:count], out_j[:count]], axis=1)
        cap = 2 * count
