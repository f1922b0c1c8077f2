"""Cell-list kernels on plain arrays.

Bodies with radius <= `small_radius` are binned in a dense grid of cell size
2 * small_radius + eps, so any two of them within the eps-active range (eq. 15) lie in
adjacent cells. The few larger bodies (an intruder 10x the bed's size) are not binned; each
one queries the block of cells its range overlaps, so they never inflate the cell size.
Pairs come out grouped by their first body in increasing order and sorted within a group,
i.e. sorted by the key (i, j): contact ids are then stable and the QP pattern is reusable.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def classify(reach_radius, factor, is_small, large):
    """CellList's split of the bodies: small (binned) where the reach radius is at most
    `factor` x the median one, large (queried) otherwise. Fills is_small and large[:count];
    returns (count of large bodies, the largest small reach radius). One pass of compiled
    code: the numpy version's median, masks and index lists were ~0.15 ms a search."""
    n = reach_radius.shape[0]
    median = np.median(reach_radius) if n else 0.0
    threshold = factor * median if median > 0.0 else np.inf
    count = 0
    small_radius = 0.0
    for i in range(n):
        r = reach_radius[i]
        is_small[i] = r <= threshold
        if is_small[i]:
            if r > small_radius:
                small_radius = r
        else:
            large[count] = i
            count += 1
    return count, small_radius


@njit(cache=True)
def small_bounds(position, is_small, lo, hi):
    """lo, hi = the bounding box of the small bodies' centres (of all, where none is small)."""
    n, dim = position.shape
    any_small = False
    for i in range(n):
        any_small = any_small or is_small[i]
    for d in range(dim):
        lo[d] = np.inf
        hi[d] = -np.inf
    for i in range(n):
        if is_small[i] or not any_small:
            for d in range(dim):
                x = position[i, d]
                if x < lo[d]:
                    lo[d] = x
                if x > hi[d]:
                    hi[d] = x


@njit(cache=True, inline="always")
def _cell_coord(x, lo, cell, dims, d):
    c = int((x - lo[d]) / cell)
    if c < 0:
        c = 0
    if c >= dims[d]:
        c = dims[d] - 1
    return c


@njit(cache=True)
def bin_bodies(position, radius, is_small, lo, cell, dims, cell_start, cell_bodies, body_cell,
               cell_position, cell_radius):
    """Counting sort of the small bodies into cells (cell_start has n_cells + 1 entries).
    cell_position/cell_radius are copies in cell order, so scanning a cell reads contiguous
    memory instead of jumping around the body arrays."""
    n, dim = position.shape
    cell_start[:] = 0
    for i in range(n):
        if not is_small[i]:
            body_cell[i] = -1
            continue
        flat = 0
        for d in range(dim):
            flat = flat * dims[d] + _cell_coord(position[i, d], lo, cell, dims, d)
        body_cell[i] = flat
        cell_start[flat + 1] += 1
    for c in range(cell_start.shape[0] - 1):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for i in range(n):
        c = body_cell[i]
        if c >= 0:
            s = fill[c]
            cell_bodies[s] = i
            for d in range(dim):
                cell_position[s, d] = position[i, d]
            cell_radius[s] = radius[i]
            fill[c] += 1


@njit(cache=True, inline="always")
def _close(x, i, y, j, reach):
    """|x_i - y_j| <= reach (rows of two position arrays)."""
    d2 = 0.0
    for d in range(x.shape[1]):
        dx = x[i, d] - y[j, d]
        d2 += dx * dx
    return d2 <= reach * reach


@njit(cache=True, inline="always")
def _found(i, j, found_i, found_j, count):
    """Record the pair {i, j} as (min, max) while it fits; the new count."""
    if count < found_i.shape[0]:
        found_i[count] = min(i, j)
        found_j[count] = max(i, j)
    return count + 1


@njit(cache=True, inline="always")
def _run_pairs(x, y, z, reach_s, body, t0, t1, cell_position, cell_radius, cell_bodies, three,
               found_i, found_j, count):
    """The pairs of the body at (x, y, z) with the cell-ordered slots t0..t1-1."""
    for t in range(t0, t1):
        dx = x - cell_position[t, 0]
        dy = y - cell_position[t, 1]
        d2 = dx * dx + dy * dy
        if three:
            dz = z - cell_position[t, 2]
            d2 += dz * dz
        reach = reach_s + cell_radius[t]
        # _found written out: through the call this loop ran at half the speed (measured)
        if d2 <= reach * reach:
            if count < found_i.shape[0]:
                j = cell_bodies[t]
                found_i[count] = min(body, j)
                found_j[count] = max(body, j)
            count += 1
    return count


@njit(cache=True)
def _small_pairs(eps, dims, cell_start, cell_bodies, cell_position, cell_radius, found_i,
                 found_j, count):
    """Every pair of small bodies once: a body meets those after it in its own cell and all
    in the neighbor cells after its cell in flat order (half of the 8 (2D) or 26 (3D)
    neighbors). A cell is at least as wide as any small pair's reach, so the neighbors are
    all there is to search, and reading the cell-ordered copies keeps the scan in cache.
    Cells along the last axis (z in 3D, y in 2D) are adjacent in flat order, so the three
    neighbors along it are one run of slots: 5 runs a body in 3D (2 in 2D) instead of 13
    (4) cells, 0.72x the time on a shaken bed of 9000 spheres."""
    three = dims.shape[0] == 3
    n_outer = dims[1] if three else 1      # the middle axis (none in 2D)
    n_last = dims[2] if three else dims[1]
    for cx in range(dims[0]):
        for cy in range(n_outer):
            for cz in range(n_last):
                own = (cx * n_outer + cy) * n_last + cz
                last_lo = max(cz - 1, 0)
                last_hi = min(cz + 1, n_last - 1)
                for s in range(cell_start[own], cell_start[own + 1]):
                    # slot s in locals: the pair writes could alias the copies as far as the
                    # compiler knows, and would make it load them again for every candidate
                    x, y = cell_position[s, 0], cell_position[s, 1]
                    z = cell_position[s, 2] if three else 0.0
                    reach_s = cell_radius[s] + eps
                    body = cell_bodies[s]
                    # the rest of its own cell and the next one along the last axis
                    count = _run_pairs(x, y, z, reach_s, body, s + 1,
                                       cell_start[own - cz + last_hi + 1], cell_position,
                                       cell_radius, cell_bodies, three, found_i, found_j,
                                       count)
                    # the rows after its own: (0, +1) and (+1, -1..+1) in 3D, (+1) in 2D
                    for ox in range(0, 2):
                        if cx + ox >= dims[0]:
                            continue
                        for oy in range(-1 if ox else 1, 2) if three else range(0, ox):
                            if cy + oy < 0 or cy + oy >= n_outer:
                                continue
                            row = ((cx + ox) * n_outer + cy + oy) * n_last
                            count = _run_pairs(x, y, z, reach_s, body,
                                               cell_start[row + last_lo],
                                               cell_start[row + last_hi + 1], cell_position,
                                               cell_radius, cell_bodies, three, found_i,
                                               found_j, count)
    return count


@njit(cache=True)
def find_pairs(position, radius, eps, large, small_radius, lo, cell, dims,
               cell_start, cell_bodies, cell_position, cell_radius, found_i, found_j,
               pair_start, pair_j):
    """All pairs i < j with |x_i - x_j| <= r_i + r_j + eps.

    Writes partners of body i to pair_j[pair_start[i]:pair_start[i+1]] (sorted) while they
    fit; returns the total count, which exceeds len(pair_j) on overflow (caller grows, reruns).
    found_i, found_j: scratch of pair_j's length (the pairs as found, before their sort).
    """
    n, dim = position.shape
    count = _small_pairs(eps, dims, cell_start, cell_bodies, cell_position, cell_radius,
                         found_i, found_j, 0)
    lo_c = np.empty(dim, np.int64)
    hi_c = np.empty(dim, np.int64)
    for k in range(large.shape[0]):
        i = large[k]
        # a small partner's centre lies within r_i + small_radius + eps: a block of cells
        reach = radius[i] + small_radius + eps
        for d in range(dim):
            lo_c[d] = _cell_coord(position[i, d] - reach, lo, cell, dims, d)
            hi_c[d] = _cell_coord(position[i, d] + reach, lo, cell, dims, d)
        count = _scan_block(i, lo_c, hi_c, dims, cell_start, cell_bodies, cell_position,
                            cell_radius, position, radius, eps, found_i, found_j, count)
        for m in range(k + 1, large.shape[0]):
            j = large[m]
            if _close(position, i, position, j, radius[i] + radius[j] + eps):
                count = _found(i, j, found_i, found_j, count)
    if count > pair_j.shape[0]:
        return count
    # grouped by the first body (a counting sort), each group sorted: keys (i, j) ascend
    pair_start[:] = 0
    for p in range(count):
        pair_start[found_i[p] + 1] += 1
    for i in range(n):
        pair_start[i + 1] += pair_start[i]
    for p in range(count):
        i = found_i[p]
        pair_j[pair_start[i]] = found_j[p]
        pair_start[i] += 1
    for i in range(n, 0, -1):          # back from each group's end to its start
        pair_start[i] = pair_start[i - 1]
    pair_start[0] = 0
    for i in range(n):
        start = pair_start[i]
        for a in range(start + 1, pair_start[i + 1]):
            v = pair_j[a]
            b = a - 1
            while b >= start and pair_j[b] > v:
                pair_j[b + 1] = pair_j[b]
                b -= 1
            pair_j[b + 1] = v
    return count


@njit(cache=True, inline="always")
def _scan_block(i, lo_c, hi_c, dims, cell_start, cell_bodies, cell_position, cell_radius,
                position, radius, eps, found_i, found_j, count):
    """Pairs of the large body i with the small bodies in the cell block [lo_c, hi_c]."""
    dim = position.shape[1]
    nz = dims[2] if dim == 3 else 1
    for cx in range(lo_c[0], hi_c[0] + 1):
        for cy in range(lo_c[1], hi_c[1] + 1):
            for cz in range(lo_c[2], hi_c[2] + 1) if dim == 3 else range(0, 1):
                flat = (cx * dims[1] + cy) * nz + cz
                for s in range(cell_start[flat], cell_start[flat + 1]):
                    if _close(position, i, cell_position, s, radius[i] + cell_radius[s] + eps):
                        count = _found(i, cell_bodies[s], found_i, found_j, count)
    return count


@njit(cache=True)
def brute_force(position, radius, eps, out_i, out_j):
    n = position.shape[0]
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            if _close(position, i, position, j, radius[i] + radius[j] + eps):
                if count < out_i.shape[0]:
                    out_i[count] = i
                    out_j[count] = j
                count += 1
    return count
