"""Assembly of the QP of eq. (16) straight into CSC arrays: row families, one layout pass and
one writer.

A row family says which rows one contact has and what each row is: its direction on the two
bodies and whether its bound carries the gap. POLYHEDRAL is eq. (16), EXACT the circular cone
of eq. (18), ROLLING eq. (16) times a rolling cone (effects/rolling.py). `layout` counts every
contact's rows and places them in the CSC columns; `write_rows` calls the family's row kernel
(`polyhedral_rows`, `exact_rows`, `rolling_rows`: one contact's rows into a small block) and
writes the block into the CSC arrays and the bounds. A new family is one more row kernel, one
more id, and one more branch in `_rows_of` and in `write_rows`.

Polyhedral rows: for contact j and facet k, u_jk = n_j + mu_j d_jk with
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


POLYHEDRAL = 0   # eq. (16): facets rows u = n + mu d_k per frictional contact
EXACT = 1        # eq. (18): rows [n; t1; t2] ([n; t] in 2D) per frictional contact
ROLLING = 2      # eq. (16) x the rolling cone: (facets or 1) x (rolling facets or 1) rows


@njit(cache=True, inline="always")
def _rows_of(family, c, mu, mu_r, facets, rolling_facets):
    """(rows, angular) of contact c: how many rows, and whether they have angular entries (a
    frictionless contact's rows are u = n, with n x n = 0 on the rotations). EXACT counts with
    facets = dim."""
    sliding = facets if mu[c] > 0.0 else 1
    if family != ROLLING:
        return sliding, mu[c] > 0.0
    rolling = mu_r[c] > 0.0
    return sliding * (rolling_facets if rolling else 1), mu[c] > 0.0 or rolling


@njit(cache=True)
def layout(family, body_a, body_b, mu, mu_r, facets, rolling_facets, n_bodies, dim,
           row_start, angular, offset_a, offset_b, col_ptr, linear_count, angular_count):
    """Rows per contact (row_start, a prefix sum), which contacts have angular entries, the
    CSC column pointers, and where each contact's rows start inside its bodies' columns.

    Column rows must ascend; contacts are visited in row order, so each body's running count
    is the offset of the next contact's block in that body's columns. Linear columns hold
    every contact of the body, angular columns only those with angular entries, hence two
    counts; offset_a/offset_b are (C, 2): [linear, angular] offsets.
    """
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    linear_count[:] = 0
    angular_count[:] = 0
    row_start[0] = 0
    for c in range(body_a.shape[0]):
        rows, has_angular = _rows_of(family, c, mu, mu_r, facets, rolling_facets)
        row_start[c + 1] = row_start[c] + rows
        angular[c] = has_angular
        a = body_a[c]
        offset_a[c, 0] = linear_count[a]
        offset_a[c, 1] = angular_count[a]
        linear_count[a] += rows
        if has_angular:
            angular_count[a] += rows
        b = body_b[c]
        if b >= 0:
            offset_b[c, 0] = linear_count[b]
            offset_b[c, 1] = angular_count[b]
            linear_count[b] += rows
            if has_angular:
                angular_count[b] += rows
    col_ptr[0] = 0
    for i in range(n_bodies):
        for d in range(ndof):
            j = i * ndof + d
            col_ptr[j + 1] = col_ptr[j] + (linear_count[i] if d < dim else angular_count[i])


# A contact's rows, as a row kernel yields them: block[k] = [u (3) | the rotational entries
# of body a (3) | of body b (3) | spin (3) | 1 if the bound carries the gap, else 0].
U, ANG_A, ANG_B, SPIN, GAP = 0, 3, 6, 9, 12
BLOCK_WIDTH = 13


@njit(cache=True, inline="always")
def polyhedral_rows(c, normal, mu, t1, t2, cos_k, sin_k, radius_a, radius_b, block):
    """The rows of contact c in eq. (16): u_k = n + mu d_k, and on the rotations of body a
    r_a x u = -R_a mu (n x d_k), of body b -r_b x u = -R_b mu (n x d_k) (module docstring),
    with n x t1 = t2 and n x t2 = -t1 (2D: the scalar n x t = 1). Frictionless: one row
    u = n, no rotational entries. Every row carries the gap. Returns the row count."""
    dim = normal.shape[1]
    if mu[c] <= 0.0:
        for d in range(dim):
            block[0, U + d] = normal[c, d]
        block[0, GAP] = 1.0
        return 1
    lever_a = radius_a * mu[c]
    lever_b = radius_b * mu[c]
    for k in range(cos_k.shape[0]):
        for d in range(dim):
            block[k, U + d] = normal[c, d] + mu[c] * (cos_k[k] * t1[d] + sin_k[k] * t2[d])
        if dim == 2:
            block[k, ANG_A] = -lever_a * cos_k[k]
            block[k, ANG_B] = -lever_b * cos_k[k]
        else:
            for d in range(3):
                nxd = cos_k[k] * t2[d] - sin_k[k] * t1[d]
                block[k, ANG_A + d] = -lever_a * nxd
                block[k, ANG_B + d] = -lever_b * nxd
        block[k, GAP] = 1.0
    return cos_k.shape[0]


@njit(cache=True, inline="always")
def exact_rows(c, normal, mu, t1, t2, radius_a, radius_b, block):
    """The rows of contact c in the exact circular cone (eq. 18): [n; t1; t2] ([n; t] in 2D),
    [n] alone when mu = 0.

    With B the block of contact c and y = B x - lower, eq. (18) reads y in K_mu* =
    {y_n >= mu |y_t|} (y_n = n.v_rel + Phi/h, y_t = t.v_rel), and its multipliers lie in the
    Coulomb cone K_mu = {|gamma_t| <= mu gamma_n}. Facet k of eq. (16) is the row
    n + mu (cos_k t1 + sin_k t2) of this block: the polyhedral cone is the inscribed one.
    Angular entries r_a x u = -R_a n x u: zero for u = n (explicit zeros keep one layout),
    -R t2 for u = t1 and +R t1 for u = t2 (n x t1 = t2, n x t2 = -t1; 2D: n x t = 1).
    Only the normal row's bound carries the gap. Returns the row count."""
    dim = normal.shape[1]
    rot = 1 if dim == 2 else 3
    rows = dim if mu[c] > 0.0 else 1
    for k in range(rows):
        for d in range(dim):
            block[k, U + d] = normal[c, d] if k == 0 else (t1[d] if k == 1 else t2[d])
        for d in range(rot):
            if k == 0:
                nxu = 0.0
            elif k == 1:
                nxu = 1.0 if dim == 2 else t2[d]
            else:
                nxu = -t1[d]
            block[k, ANG_A + d] = -radius_a * nxu
            block[k, ANG_B + d] = -radius_b * nxu
        block[k, GAP] = 1.0 if k == 0 else 0.0
    return rows


@njit(cache=True, inline="always")
def rolling_rows(c, normal, mu, mu_r, t1, t2, cos_k, sin_k, cos_j, sin_j, radius_a, radius_b,
                 block):
    """The rows (k, j) of contact c in the product of the sliding cone {|f| <= mu gamma_n}
    and the rolling cone {|tau| <= mu_r gamma_n} (Chrono's NSC rolling friction, mu_r in
    metres):

        (n + mu d_k) . v_rel + mu_r rho_j . (w_a - w_b) >= -Phi/h,

    d_k the sliding facets of eq. (16), rho_j = cos(2 pi j / R) t1 + sin(2 pi j / R) t2 the
    rolling facets in the tangent plane (2D: rho = +-1, the scalar angular velocity, so the
    2D cone is exact: 2 x 2 rows). The impulse beta_kj of row (k, j) pushes along n, rubs along
    mu d_k and adds the torque mu_r rho_j on a (-mu_r rho_j on b): the rolling torque is
    bounded by mu_r gamma_n and opposes the relative rolling. Spinning about n is not resisted.
    A rolling row lifts a rolling contact by h mu_r |w_rel| per step, as a friction row lifts
    a sliding one by h mu |v_t| (sec. 5.1); both vanish as h -> 0. Rows of a contact with
    mu > 0 or mu_r > 0 all have rotational entries (explicit zeros where a part is absent).
    spin = mu_r rho_j: a wall contact's bound gains spin . w_wall (a rotating drum's angular
    velocity; zero for planes). Rows (k, j) are ordered k-major. Returns the row count."""
    dim = normal.shape[1]
    rot = 1 if dim == 2 else 3
    sliding = polyhedral_rows(c, normal, mu, t1, t2, cos_k, sin_k, radius_a, radius_b, block)
    n_roll = cos_j.shape[0] if mu_r[c] > 0.0 else 1
    # spread the sliding rows k to rows (k, j), last first so no row is overwritten unread
    for k in range(sliding - 1, -1, -1):
        for j in range(n_roll - 1, -1, -1):
            row = k * n_roll + j
            for e in range(BLOCK_WIDTH):
                block[row, e] = block[k, e]
            if mu[c] <= 0.0:
                for d in range(rot):
                    block[row, ANG_A + d] = 0.0
                    block[row, ANG_B + d] = 0.0
            for d in range(rot):
                block[row, SPIN + d] = 0.0
            if mu_r[c] > 0.0:
                for d in range(rot):
                    spin = mu_r[c] * cos_j[j] if dim == 2 \
                        else mu_r[c] * (cos_j[j] * t1[d] + sin_j[j] * t2[d])
                    block[row, SPIN + d] = spin
                    block[row, ANG_A + d] += spin
                    block[row, ANG_B + d] -= spin
    return sliding * n_roll


@njit(cache=True, inline="always")
def _write_body(base, linear_offset, angular_offset, r, sign, block, k, first, angular, dim,
                ndof, col_ptr, inv_sqrt_mass, write_pattern, row_index, values):
    """One body's entries of row r: sign * u on its translations, its rotational entries
    (block[k, first:]) on its rotations."""
    for d in range(dim):
        p = col_ptr[base + d] + linear_offset
        values[p] = sign * block[k, U + d] * inv_sqrt_mass[base + d]
        if write_pattern:
            row_index[p] = r
    if angular:
        for d in range(ndof - dim):
            p = col_ptr[base + dim + d] + angular_offset
            values[p] = block[k, first + d] * inv_sqrt_mass[base + dim + d]
            if write_pattern:
                row_index[p] = r


@njit(cache=True)
def write_rows(family, body_a, body_b, wall, gap, normal, mu, mu_r, radius, h, facets,
               rolling_facets, wall_velocity, wall_spin, inv_sqrt_mass, row_start, angular,
               offset_a, offset_b, col_ptr, write_pattern, row_index, values, lower,
               max_recovery):
    """Values (and, unless the pattern is reused, row indices) of A in CSC, and the bounds,
    for the rows of `family` in the layout of `layout`: the one writer of every row family.

    Entry of row k of contact c in column j of body a sits at col_ptr[j] + offset_a[c] + k:
    straight into place, no intermediate CSR. Bound of a row: min(-Phi/h, max_recovery) when
    the row carries the gap (eq. 16; eq. 18: the normal row), plus u . v_wall (and
    spin . w_wall) for a wall contact.
    """
    dim = normal.shape[1]
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    t1 = np.zeros(3)
    t2 = np.zeros(3)
    block = np.zeros((max(facets, 1) * max(rolling_facets, 1), BLOCK_WIDTH))
    cos_k = np.cos(2.0 * np.pi * np.arange(facets) / facets)
    sin_k = np.sin(2.0 * np.pi * np.arange(facets) / facets)
    cos_j = np.cos(2.0 * np.pi * np.arange(rolling_facets) / rolling_facets)
    sin_j = np.sin(2.0 * np.pi * np.arange(rolling_facets) / rolling_facets)
    spins = family == ROLLING
    for c in range(body_a.shape[0]):
        a = body_a[c]
        b = body_b[c]
        radius_b = radius[b] if b >= 0 else 0.0
        tangent_basis(normal, c, t1, t2)
        if family == POLYHEDRAL:
            polyhedral_rows(c, normal, mu, t1, t2, cos_k, sin_k, radius[a], radius_b, block)
        elif family == EXACT:
            exact_rows(c, normal, mu, t1, t2, radius[a], radius_b, block)
        else:
            rolling_rows(c, normal, mu, mu_r, t1, t2, cos_k, sin_k, cos_j, sin_j, radius[a],
                         radius_b, block)
        first_row = row_start[c]
        for k in range(row_start[c + 1] - first_row):
            r = first_row + k
            _write_body(a * ndof, offset_a[c, 0] + k, offset_a[c, 1] + k, r, 1.0, block, k,
                        ANG_A, angular[c], dim, ndof, col_ptr, inv_sqrt_mass, write_pattern,
                        row_index, values)
            # eq. (16), recovery capped; eq. (18): the normal row only
            bound = min(-gap[c] / h, max_recovery) if block[k, GAP] > 0.0 else 0.0
            if b >= 0:
                _write_body(b * ndof, offset_b[c, 0] + k, offset_b[c, 1] + k, r, -1.0, block,
                            k, ANG_B, angular[c], dim, ndof, col_ptr, inv_sqrt_mass,
                            write_pattern, row_index, values)
            else:
                w = wall[c]
                for d in range(dim):
                    bound += block[k, U + d] * wall_velocity[w, d]
                if spins and mu_r[c] > 0.0:
                    for d in range(rot):
                        bound += block[k, SPIN + d] * wall_spin[w, d]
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


