"""Assembly of the QP of eq. (16) straight into CSC arrays.

Rows: for contact j and facet k, u_jk = n_j + mu_j d_jk with
d_jk = cos(2 pi k / m) t1 + sin(2 pi k / m) t2 (in 2D m = 2: d = +-t, the exact cone).
The generalized row maps a spatial vector u to [u, r_a x u] on body a and [-u, -r_b x u] on
body b (sec. 2.3) with contact offsets r_a = -R_a n, r_b = R_b n, so r_a x u = -R_a mu n x d
and -r_b x u = -R_b mu n x d. A frictionless contact has one row, u = n, and no angular
entries at all (n x n = 0): the QP holds no tangent work it does not need.

The variables are mass-scaled, x = M^(1/2) v, so the objective of eq. (16) becomes
1/2 |x|^2 + (M^(-1/2) k)^T x: P is the identity and every column of A is divided by
sqrt(M_ii). The lower bounds are -Phi/h + u . v_wall (a moving wall's velocity is data).

Recovery speed: for a penetrating contact (Phi < 0) the term -Phi/h of eq. (16) asks the pair
to separate by the whole overlap within one step, i.e. at speed |Phi|/h. `max_recovery` caps
that term, min(-Phi/h, max_recovery), so a deep overlap (a bad generator) is undone at most at
that speed over several steps instead of in one explosive step. np.inf keeps eq. (16) as is;
contacts with Phi >= 0 are never affected (their term is <= 0).
"""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def tangent_basis(normal, c, t1, t2):
    """Orthonormal tangents of contact c. 3D: t1 = e x n / |e x n| with e the axis after
    (cyclically) the one along which n is largest, t2 = n x t1. Well conditioned (|e x n|^2
    >= 1/2), and the same basis while a normal wanders near an axis: the basis only changes
    where two components of n are equal and largest (45 degrees between axes). (Choosing e
    as the axis along which n is smallest flipped t1 by 90 degrees whenever noise swapped
    the two small components of a near-axis normal, e.g. every few steps for 1% of a resting
    pile's contacts, so the warm start's tangential impulses pointed the wrong way.)"""
    dim = normal.shape[1]
    if dim == 2:
        t1[0] = -normal[c, 1]
        t1[1] = normal[c, 0]
        return
    nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
    ax, ay, az = abs(nx), abs(ny), abs(nz)
    if az >= ax and az >= ay:      # z largest, e = x: e x n = (0, -nz, ny)
        t1[0], t1[1], t1[2] = 0.0, -nz, ny
    elif ax >= ay:                 # x largest, e = y: e x n = (nz, 0, -nx)
        t1[0], t1[1], t1[2] = nz, 0.0, -nx
    else:                          # y largest, e = z: e x n = (-ny, nx, 0)
        t1[0], t1[1], t1[2] = -ny, nx, 0.0
    s = np.sqrt(t1[0] ** 2 + t1[1] ** 2 + t1[2] ** 2)
    t1[0] /= s
    t1[1] /= s
    t1[2] /= s
    t2[0] = ny * t1[2] - nz * t1[1]
    t2[1] = nz * t1[0] - nx * t1[2]
    t2[2] = nx * t1[1] - ny * t1[0]


@njit(cache=True)
def count_rows(mu, facets, row_start):
    """Prefix sum of rows per contact (a contact with mu = 0 gets one row)."""
    row_start[0] = 0
    for c in range(mu.shape[0]):
        row_start[c + 1] = row_start[c] + (facets if mu[c] > 0.0 else 1)


@njit(cache=True)
def column_layout(body_a, body_b, mu, row_start, n_bodies, dim, offset_a, offset_b, col_ptr,
                  linear_count, angular_count):
    """CSC column pointers, and where each contact's rows start inside its bodies' columns.

    Column rows must ascend; contacts are visited in row order, so each body's running count
    is the offset of the next contact's block in that body's columns. Linear columns hold
    every contact of the body, angular columns only its frictional ones, hence two counts;
    offset_a/offset_b are (C, 2): [linear, angular] offsets.
    """
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    linear_count[:] = 0
    angular_count[:] = 0
    for c in range(body_a.shape[0]):
        rows = row_start[c + 1] - row_start[c]
        frictional = mu[c] > 0.0
        a = body_a[c]
        offset_a[c, 0] = linear_count[a]
        offset_a[c, 1] = angular_count[a]
        linear_count[a] += rows
        if frictional:
            angular_count[a] += rows
        b = body_b[c]
        if b >= 0:
            offset_b[c, 0] = linear_count[b]
            offset_b[c, 1] = angular_count[b]
            linear_count[b] += rows
            if frictional:
                angular_count[b] += rows
    col_ptr[0] = 0
    for i in range(n_bodies):
        for d in range(ndof):
            j = i * ndof + d
            col_ptr[j + 1] = col_ptr[j] + (linear_count[i] if d < dim else angular_count[i])


@njit(cache=True, inline="always")
def _write_body(body, sign, linear_offset, angular_offset, r, u, nxd, radius_mu, frictional,
                dim, ndof, col_ptr, inv_sqrt_mass, write_pattern, row_index, values):
    """One body's entries of row r: sign * u on its translations and -R mu (n x d) on its
    rotations (the same sign for both bodies, see the module docstring)."""
    base = body * ndof
    for d in range(dim):
        p = col_ptr[base + d] + linear_offset
        values[p] = sign * u[d] * inv_sqrt_mass[base + d]
        if write_pattern:
            row_index[p] = r
    if frictional:
        for d in range(ndof - dim):
            p = col_ptr[base + dim + d] + angular_offset
            values[p] = -radius_mu * nxd[d] * inv_sqrt_mass[base + dim + d]
            if write_pattern:
                row_index[p] = r


@njit(cache=True)
def fill_csc(body_a, body_b, wall, gap, normal, mu, radius, h, facets, wall_velocity,
             inv_sqrt_mass, row_start, offset_a, offset_b, col_ptr, write_pattern,
             row_index, values, lower, max_recovery=np.inf):
    """Values (and, unless the pattern is reused, row indices) of A in CSC, and the bounds.

    Entry of facet k of contact c in column j of body a sits at
    col_ptr[j] + offset_a[c] + k: straight into place, no intermediate CSR.
    """
    dim = normal.shape[1]
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    t1 = np.zeros(3)
    t2 = np.zeros(3)
    u = np.zeros(3)
    nxd = np.zeros(3)
    cos_k = np.cos(2.0 * np.pi * np.arange(facets) / facets)
    sin_k = np.sin(2.0 * np.pi * np.arange(facets) / facets)
    for c in range(body_a.shape[0]):
        a = body_a[c]
        b = body_b[c]
        tangent_basis(normal, c, t1, t2)
        frictional = mu[c] > 0.0
        first_row = row_start[c]
        rows = row_start[c + 1] - first_row
        for k in range(rows):
            r = first_row + k
            if frictional:
                for d in range(dim):
                    u[d] = normal[c, d] + mu[c] * (cos_k[k] * t1[d] + sin_k[k] * t2[d])
                # n x d_k with n x t1 = t2 and n x t2 = -t1 (2D: the scalar n x t = 1)
                if dim == 2:
                    nxd[0] = cos_k[k]
                else:
                    for d in range(3):
                        nxd[d] = cos_k[k] * t2[d] - sin_k[k] * t1[d]
            else:
                for d in range(dim):
                    u[d] = normal[c, d]
            # body a: [u, -R_a mu (n x d)];  body b: [-u, -R_b mu (n x d)]
            _write_body(a, 1.0, offset_a[c, 0] + k, offset_a[c, 1] + k, r, u, nxd,
                        radius[a] * mu[c], frictional, dim, ndof, col_ptr, inv_sqrt_mass,
                        write_pattern, row_index, values)
            bound = min(-gap[c] / h, max_recovery)  # eq. (16), recovery capped
            if b >= 0:
                _write_body(b, -1.0, offset_b[c, 0] + k, offset_b[c, 1] + k, r, u, nxd,
                            radius[b] * mu[c], frictional, dim, ndof, col_ptr, inv_sqrt_mass,
                            write_pattern, row_index, values)
            else:
                w = wall[c]
                for d in range(dim):
                    bound += u[d] * wall_velocity[w, d]
            lower[r] = bound


@njit(cache=True)
def map_multipliers(previous_index, previous_row_start, previous_impulse, row_start, out):
    """Warm start: carry each contact's facet impulses over from the step before (by id)."""
    for c in range(previous_index.shape[0]):
        p = previous_index[c]
        rows = row_start[c + 1] - row_start[c]
        if p >= 0 and previous_row_start[p + 1] - previous_row_start[p] == rows:
            for k in range(rows):
                out[row_start[c] + k] = previous_impulse[previous_row_start[p] + k]
        else:
            for k in range(rows):
                out[row_start[c] + k] = 0.0


@njit(cache=True)
def fill_csc_exact(body_a, body_b, wall, gap, normal, mu, radius, h, wall_velocity,
                   inv_sqrt_mass, row_start, offset_a, offset_b, col_ptr, write_pattern,
                   row_index, values, lower, max_recovery=np.inf):
    """The rows of the exact circular cone (eq. 18): [n; t1; t2] per frictional contact
    ([n; t] in 2D), [n] alone for a frictionless one; the layout comes from count_rows with
    facets = dim and column_layout, exactly as for eq. (16).

    With B the block of contact c and y = B x - lower, eq. (18) reads y in K_mu* =
    {y_n >= mu |y_t|} (y_n = n.v_rel + Phi/h, y_t = t.v_rel), and its multipliers lie in the
    Coulomb cone K_mu = {|gamma_t| <= mu gamma_n}. Facet k of eq. (16) is the row
    n + mu (cos_k t1 + sin_k t2) of this block: the polyhedral cone is the inscribed one.
    Angular entries r_a x u = -R_a n x u: zero for u = n (explicit zeros keep one layout),
    -R t2 for u = t1 and +R t1 for u = t2 (n x t1 = t2, n x t2 = -t1; 2D: n x t = 1).
    Bounds: min(-Phi/h, max_recovery) on the normal row (eq. 18; the cap as in fill_csc),
    plus u . v_wall on every row of a wall contact."""
    dim = normal.shape[1]
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    t1 = np.zeros(3)
    t2 = np.zeros(3)
    u = np.zeros(3)
    nxu = np.zeros(3)
    for c in range(body_a.shape[0]):
        a = body_a[c]
        b = body_b[c]
        tangent_basis(normal, c, t1, t2)
        frictional = mu[c] > 0.0
        first_row = row_start[c]
        rows = row_start[c + 1] - first_row
        for k in range(rows):
            r = first_row + k
            if k == 0:
                for d in range(dim):
                    u[d] = normal[c, d]
                for d in range(3):
                    nxu[d] = 0.0
            elif k == 1:
                for d in range(dim):
                    u[d] = t1[d]
                if dim == 2:
                    nxu[0] = 1.0
                else:
                    for d in range(3):
                        nxu[d] = t2[d]
            else:
                for d in range(3):
                    u[d] = t2[d]
                    nxu[d] = -t1[d]
            _write_body(a, 1.0, offset_a[c, 0] + k, offset_a[c, 1] + k, r, u, nxu,
                        radius[a], frictional, dim, ndof, col_ptr, inv_sqrt_mass,
                        write_pattern, row_index, values)
            bound = min(-gap[c] / h, max_recovery) if k == 0 else 0.0
            if b >= 0:
                _write_body(b, -1.0, offset_b[c, 0] + k, offset_b[c, 1] + k, r, u, nxu,
                            radius[b], frictional, dim, ndof, col_ptr, inv_sqrt_mass,
                            write_pattern, row_index, values)
            else:
                w = wall[c]
                for d in range(dim):
                    bound += u[d] * wall_velocity[w, d]
            lower[r] = bound
