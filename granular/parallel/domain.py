"""Spatial decomposition of one simulation over MPI ranks: a grid of boxes cut by planes
normal to the axes, the rank that owns each point, and the ranks whose boxes lie within a
distance of a rank's box (the partners of its halo exchanges).

The grid is px x py (x pz) boxes; rank r is box (i, j, k) with r = (i * py + j) * pz + k. Along
each axis the p_a - 1 interior cut planes are shared by the whole grid (a tensor grid), and the
outer boxes reach to infinity, so every point has exactly one owner. The cuts are placed at
quantiles of the body centres along each axis (equal counts per slab), from a histogram summed
over the ranks: rebalancing moves the planes the same way (DistributedSimulation.rebalance).
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from ..config import ConfigError

# bins of the per-axis histogram the cut planes are chosen from (summed over ranks)
HISTOGRAM_BINS = 4096


def factorizations(size: int, dim: int):
    """Every (p_1, .., p_dim) of whole numbers with product `size`."""
    if dim == 1:
        yield (size,)
        return
    for p in range(size, 0, -1):
        if size % p == 0:
            for rest in factorizations(size // p, dim - 1):
                yield (p,) + rest


def choose_grid(extent: np.ndarray, size: int) -> tuple[int, ...]:
    """The grid of `size` boxes over a region of the given extent (per axis) whose cut planes
    have the least total area: the least halo, as the ghosts a rank keeps lie along its cuts.
    Ties go to cuts across the first axes (a pile is wider than it is tall)."""
    extent = np.maximum(np.asarray(extent, float), 1e-12)
    dim = extent.shape[0]
    best, best_area = None, math.inf
    for grid in factorizations(size, dim):
        # (p_a - 1) planes across axis a, each of area prod(extent) / extent[a]
        area = sum((p - 1) * np.prod(extent) / extent[a] for a, p in enumerate(grid))
        if area < best_area * (1.0 - 1e-12):
            best, best_area = grid, area
    return best


def validate_grid(decomposition, dim: int, size: int) -> tuple[int, ...] | None:
    """run.decomposition from the config (None: chosen), checked against the rank count."""
    if decomposition is None:
        return None
    values = list(decomposition)
    if len(values) != dim or not all(float(v).is_integer() and v >= 1 for v in values):
        raise ConfigError(f"run.decomposition: got {values}; expected {dim} whole numbers >= 1 "
                          f"(boxes along each axis) or null (chosen from the bed's shape)")
    grid = tuple(int(v) for v in values)
    if int(np.prod(grid)) != size:
        raise ConfigError(f"run.decomposition: {list(grid)} makes {int(np.prod(grid))} boxes, "
                          f"but mpiexec started {size} ranks: their product must equal the "
                          f"rank count")
    return grid


class Decomposition:
    """The boxes of a grid: `cuts[a]` are the p_a - 1 interior planes along axis a."""

    def __init__(self, grid, cuts):
        self.grid = tuple(int(p) for p in grid)
        self.dim = len(self.grid)
        self.size = int(np.prod(self.grid))
        self.cuts = [np.asarray(c, float) for c in cuts]
        self._index = np.array(list(itertools.product(*(range(p) for p in self.grid))),
                               np.int64).reshape(self.size, self.dim)

    @classmethod
    def balanced(cls, grid, comm, position: np.ndarray):
        """Cut planes at the quantiles of the body centres along each axis (`position`: this
        rank's owned bodies; the histograms are summed over `comm`)."""
        return cls(grid, balanced_cuts(grid, comm, position))

    def rank_of(self, position: np.ndarray) -> np.ndarray:
        """The owner of each point (N, dim) -> (N,)."""
        rank = np.zeros(position.shape[0], np.int64)
        for a in range(self.dim):
            slab = np.searchsorted(self.cuts[a], position[:, a], side="right")
            rank = rank * self.grid[a] + slab
        return rank

    def box(self, rank: int) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners of a rank's box; the outer sides are infinite."""
        lower, upper = np.empty(self.dim), np.empty(self.dim)
        for a in range(self.dim):
            planes = np.concatenate([[-np.inf], self.cuts[a], [np.inf]])
            i = self._index[rank, a]
            lower[a], upper[a] = planes[i], planes[i + 1]
        return lower, upper

    def distance_to_box(self, rank: int, position: np.ndarray) -> np.ndarray:
        """Euclidean distance of each point to a rank's box (0 inside)."""
        lower, upper = self.box(rank)
        outside = np.maximum(np.maximum(lower - position, position - upper), 0.0)
        return np.sqrt(np.einsum("ij,ij->i", outside, outside))

    def partners(self, rank: int, reach: float) -> list[int]:
        """The other ranks whose boxes come within `reach` of this rank's box."""
        lower, upper = self.box(rank)
        found = []
        for other in range(self.size):
            if other == rank:
                continue
            lo, hi = self.box(other)
            gap = np.maximum(np.maximum(lo - upper, lower - hi), 0.0)
            if float(np.sqrt(np.sum(gap * gap))) <= reach:
                found.append(other)
        return found


def balanced_cuts(grid, comm, position: np.ndarray) -> list[np.ndarray]:
    """Per axis, the planes that split the bodies into slabs of equal count: quantiles of a
    histogram over the global extent, summed over the ranks (two small allreduces per axis,
    whatever the body count)."""
    from mpi4py import MPI

    cuts = []
    for a, p in enumerate(grid):
        if p == 1:
            cuts.append(np.zeros(0))
            continue
        coordinate = position[:, a]
        bounds = np.array([-coordinate.min(initial=np.inf), coordinate.max(initial=-np.inf)])
        comm.Allreduce(MPI.IN_PLACE, bounds, op=MPI.MAX)
        low, high = -bounds[0], bounds[1]
        if not high > low:
            high = low + 1.0
        counts, edges = np.histogram(coordinate, bins=HISTOGRAM_BINS, range=(low, high))
        counts = counts.astype(np.int64)
        comm.Allreduce(MPI.IN_PLACE, counts, op=MPI.SUM)
        cumulative = np.concatenate([[0], np.cumsum(counts)]).astype(float)
        targets = cumulative[-1] * np.arange(1, p) / p
        # linear within a bin; a plane never falls on the same place as the one before
        planes = np.interp(targets, cumulative, edges)
        planes = np.maximum.accumulate(planes + np.arange(p - 1) * 1e-12 * (high - low))
        cuts.append(planes)
    return cuts


def imbalance(counts) -> float:
    """max / mean of the per-rank counts (1 is perfect balance)."""
    counts = np.asarray(counts, float)
    mean = counts.mean() if counts.size else 0.0
    return float(counts.max() / mean) if mean > 0 else 1.0
