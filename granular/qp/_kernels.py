"""Assembly of the QP of eq. (16) straight into CSC arrays: row families, one layout pass and
one writer.

A row family says which rows one contact has and what each row is: its direction on the two
bodies and whether its bound carries the gap. POLYHEDRAL is eq. (16), EXACT the circular cone
of eq. (18), ROLLING eq. (16) times a rolling cone (effects/rolling.py). `layout` counts every
contact's rows and places them in the CSC columns; `write_rows` runs the family's writer: the
one row writer `_write_rows` compiled with the family's row kernel (`polyhedral_row`,
`exact_row`, `rolling_row`: row k of a contact as numbers, from its normal and tangents as
numbers). A family compiles on its first use only: a scene without rolling never compiles
the rolling rows. A new family is one more row kernel, one more id, one more branch in
`_rows_of` and one more writer in `_WRITERS`.

Row kernels return values, not rows written into a scratch block: a contact's rows stored in
an array that the writer read back were 1.2-2x slower than the kernels before the families
(a store to the block may alias any input array, so every input was loaded again); as
numbers they stay in registers, and assembly is faster than before the families
(scripts/bench_assembly.py compares with any earlier revision).

Polyhedral rows: for contact j and facet k, u_jk = n_j + mu_j d_jk with
d_jk = cos(2 pi k / m) t1 + sin(2 pi k / m) t2 (in 2D m = 2: d = +-t, the exact cone).
The generalized row maps a spatial vector u to [u, r_a x u] on body a and [-u, -r_b x u] on
body b (sec. 2.3) with contact offsets r_a = -R_a n, r_b = R_b n, so r_a x u = -R_a mu n x d
and -r_b x u = -R_b mu n x d. A frictionless contact has one row, u = n, and no angular
entries at all (n x n = 0): the QP holds no tangent work it does not need.

The variables are mass-scaled, x = M^(1/2) v, so the objective of eq. (16) becomes
1/2 |x|^2 + (M^(-1/2) k)^T x: P is the identity and every column of A is divided by
sqrt(M_ii). The lower bounds are -Phi/h + u . v_wall (a moving wall's velocity is data).

Recovery: for a penetrating contact (Phi < 0) the term -Phi/h of eq. (16) asks the pair to
separate by the whole overlap within one step, i.e. at speed |Phi|/h. `recovery` = (share,
cap) makes it min(-share Phi/h, cap) (gap_bound): share < 1 undoes an overlap over several
steps (a constraint stabilization of Baumgarte's kind), so the overlap a first-order solve's
velocity error leaves is not asked back whole in the next step, which would make that step's
problem differ from the last by the error (docs/solvers.md, "Overlap recovery"); the cap makes
a deep overlap (a bad generator) separate at most at that speed instead of in one explosive
step. (1, np.inf) keeps eq. (16) as is; contacts with Phi >= 0 are never affected.
"""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def tangent_basis(normal, c):
    """(n, t1, t2) of contact c as 3-tuples (2D: third components 0, t1 = n turned by +90
    degrees, t2 = 0). 3D: t1 = e x n / |e x n| with e the axis after (cyclically) the one
    along which n is largest, t2 = n x t1. Well conditioned (|e x n|^2 >= 1/2), and the same
    basis while a normal wanders near an axis: the basis only changes where two components of
    n are equal and largest (45 degrees between axes). (Choosing e as the axis along which n
    is smallest flipped t1 by 90 degrees whenever noise swapped the two small components of a
    near-axis normal, e.g. every few steps for 1% of a resting pile's contacts, so the warm
    start's tangential impulses pointed the wrong way.)"""
    if normal.shape[1] == 2:
        nx, ny = normal[c, 0], normal[c, 1]
        return (nx, ny, 0.0), (-ny, nx, 0.0), (0.0, 0.0, 0.0)
    nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
    ax, ay, az = abs(nx), abs(ny), abs(nz)
    if az >= ax and az >= ay:      # z largest, e = x: e x n = (0, -nz, ny)
        e0, e1, e2 = 0.0, -nz, ny
    elif ax >= ay:                 # x largest, e = y: e x n = (nz, 0, -nx)
        e0, e1, e2 = nz, 0.0, -nx
    else:                          # y largest, e = z: e x n = (-ny, nx, 0)
        e0, e1, e2 = -ny, nx, 0.0
    s = np.sqrt(e0 ** 2 + e1 ** 2 + e2 ** 2)
    e0 /= s
    e1 /= s
    e2 /= s
    return (nx, ny, nz), (e0, e1, e2), (ny * e2 - nz * e1, nz * e0 - nx * e2, nx * e1 - ny * e0)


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


# A row as a row kernel returns it: (u, rotational entries on body a, on body b, spin, whether
# its bound carries the gap), the vectors as 3-tuples (2D: the first one or two entries count).
ZERO = (0.0, 0.0, 0.0)


@njit(cache=True, inline="always")
def polyhedral_row(k, dim, n, t1, t2, mu, mu_r, radius_a, radius_b, cos_k, sin_k, cos_j,
                   sin_j):
    """Row k of a contact in eq. (16): u_k = n + mu d_k, and on the rotations of body a
    r_a x u = -R_a mu (n x d_k), of body b -r_b x u = -R_b mu (n x d_k) (module docstring),
    with n x t1 = t2 and n x t2 = -t1 (2D: the scalar n x t = 1). Frictionless: the one row
    u = n, no rotational entries. Every row carries the gap."""
    if mu <= 0.0:
        return n, ZERO, ZERO, ZERO, True
    ck = cos_k[k]
    sk = sin_k[k]
    u = (n[0] + mu * (ck * t1[0] + sk * t2[0]), n[1] + mu * (ck * t1[1] + sk * t2[1]),
         n[2] + mu * (ck * t1[2] + sk * t2[2]))
    lever_a = radius_a * mu
    lever_b = radius_b * mu
    if dim == 2:
        return u, (-lever_a * ck, 0.0, 0.0), (-lever_b * ck, 0.0, 0.0), ZERO, True
    nxd = (ck * t2[0] - sk * t1[0], ck * t2[1] - sk * t1[1], ck * t2[2] - sk * t1[2])
    return (u, (-lever_a * nxd[0], -lever_a * nxd[1], -lever_a * nxd[2]),
            (-lever_b * nxd[0], -lever_b * nxd[1], -lever_b * nxd[2]), ZERO, True)


@njit(cache=True, inline="always")
def exact_row(k, dim, n, t1, t2, mu, mu_r, radius_a, radius_b, cos_k, sin_k, cos_j, sin_j):
    """Row k of a contact in the exact circular cone (eq. 18): [n; t1; t2] ([n; t] in 2D),
    [n] alone when mu = 0.

    With B the block of contact c and y = B x - lower, eq. (18) reads y in K_mu* =
    {y_n >= mu |y_t|} (y_n = n.v_rel + Phi/h, y_t = t.v_rel), and its multipliers lie in the
    Coulomb cone K_mu = {|gamma_t| <= mu gamma_n}. Facet k of eq. (16) is the row
    n + mu (cos_k t1 + sin_k t2) of this block: the polyhedral cone is the inscribed one.
    Angular entries r_a x u = -R_a n x u: zero for u = n (explicit zeros keep one layout),
    -R t2 for u = t1 and +R t1 for u = t2 (n x t1 = t2, n x t2 = -t1; 2D: n x t = 1).
    Only the normal row's bound carries the gap."""
    if k == 0:
        u, nxu = n, ZERO
    elif k == 1:
        u, nxu = t1, ((1.0, 0.0, 0.0) if dim == 2 else t2)
    else:
        u, nxu = t2, (-t1[0], -t1[1], -t1[2])
    return (u, (-radius_a * nxu[0], -radius_a * nxu[1], -radius_a * nxu[2]),
            (-radius_b * nxu[0], -radius_b * nxu[1], -radius_b * nxu[2]), ZERO, k == 0)


@njit(cache=True, inline="always")
def rolling_row(k, dim, n, t1, t2, mu, mu_r, radius_a, radius_b, cos_k, sin_k, cos_j, sin_j):
    """Row (i, j) = k of a contact in the product of the sliding cone {|f| <= mu gamma_n}
    and the rolling cone {|tau| <= mu_r gamma_n} (Chrono's NSC rolling friction, mu_r in
    metres):

        (n + mu d_i) . v_rel + mu_r rho_j . (w_a - w_b) >= -Phi/h,

    d_i the sliding facets of eq. (16), rho_j = cos(2 pi j / R) t1 + sin(2 pi j / R) t2 the
    rolling facets in the tangent plane (2D: rho = +-1, the scalar angular velocity, so the
    2D cone is exact: 2 x 2 rows). The impulse beta_ij of row (i, j) pushes along n, rubs along
    mu d_i and adds the torque mu_r rho_j on a (-mu_r rho_j on b): the rolling torque is
    bounded by mu_r gamma_n and opposes the relative rolling. Spinning about n is not resisted.
    A rolling row lifts a rolling contact by h mu_r |w_rel| per step, as a friction row lifts
    a sliding one by h mu |v_t| (sec. 5.1); both vanish as h -> 0. Rows of a contact with
    mu > 0 or mu_r > 0 all have rotational entries (explicit zeros where a part is absent).
    spin = mu_r rho_j: a wall contact's bound gains spin . w_wall (a rotating drum's angular
    velocity; zero for planes). Rows (i, j) are ordered i-major: k = i R + j."""
    rolling = cos_j.shape[0] if mu_r > 0.0 else 1
    i = k // rolling
    j = k - i * rolling         # not k % rolling: Python's modulo is slower (sign fix-ups)
    u, ang_a, ang_b, _, carries_gap = polyhedral_row(i, dim, n, t1, t2, mu, mu_r, radius_a,
                                                     radius_b, cos_k, sin_k, cos_j, sin_j)
    if mu_r <= 0.0:
        return u, ang_a, ang_b, ZERO, carries_gap
    if dim == 2:
        spin = (mu_r * cos_j[j], 0.0, 0.0)
    else:
        spin = (mu_r * (cos_j[j] * t1[0] + sin_j[j] * t2[0]),
                mu_r * (cos_j[j] * t1[1] + sin_j[j] * t2[1]),
                mu_r * (cos_j[j] * t1[2] + sin_j[j] * t2[2]))
    return (u, (ang_a[0] + spin[0], ang_a[1] + spin[1], ang_a[2] + spin[2]),
            (ang_b[0] - spin[0], ang_b[1] - spin[1], ang_b[2] - spin[2]), spin, carries_gap)


@njit(cache=True, inline="always")
def _directions(m):
    """cos and sin of 2 pi k / m for k < m: a polyhedral cone's facet directions."""
    cos_k = np.empty(m)
    sin_k = np.empty(m)
    for k in range(m):
        angle = 2.0 * np.pi * k / m
        cos_k[k] = np.cos(angle)
        sin_k[k] = np.sin(angle)
    return cos_k, sin_k


@njit(cache=True, inline="always")
def _write_body(base, linear_offset, angular_offset, r, sign, u, rotational, angular, dim,
                ndof, col_ptr, inv_sqrt_mass, write_pattern, row_index, values):
    """One body's entries of row r: sign * u on its translations, its rotational entries
    on its rotations."""
    for d in range(dim):
        p = col_ptr[base + d] + linear_offset
        values[p] = sign * u[d] * inv_sqrt_mass[base + d]
        if write_pattern:
            row_index[p] = r
    if angular:
        for d in range(ndof - dim):
            p = col_ptr[base + dim + d] + angular_offset
            values[p] = rotational[d] * inv_sqrt_mass[base + dim + d]
            if write_pattern:
                row_index[p] = r


@njit(cache=True, inline="always")
def gap_bound(gap, h, recovery):
    """A contact's -Phi/h of eq. (16), its overlap's part (Phi < 0) times recovery[0] and capped
    at recovery[1] (the module docstring's recovery)."""
    if gap >= 0.0:
        return -gap / h
    return min(-recovery[0] * gap / h, recovery[1])


@njit(inline="always")
def _write_rows(row, spins, arguments):
    """Values (and, unless the pattern is reused, row indices) of A in CSC, and the bounds,
    for the rows that the row kernel `row` gives, in the layout of `layout`: the one writer
    of every row family, inlined into each family's writer (below): a dispatcher passed to a
kernel that is not inlined makes the caller uncachable.

    Entry of row k of contact c in column j of body a sits at col_ptr[j] + offset_a[c] + k:
    straight into place, no intermediate CSR; write_matrix False writes the bounds alone (a
    QP whose solver reads the sphere form leaves A unwritten: assembly.AssembledQP). Bound
    of a row: gap_bound(Phi, h, recovery) when the row carries the gap (eq. 16; eq. 18: the
    normal row), plus u . v_wall (and, for a family with spins, spin . w_wall) for a wall
    contact. `arguments` are write_rows'.
    """
    (body_a, body_b, wall, gap, normal, mu, mu_r, radius, h, facets, rolling_facets,
     wall_velocity, wall_spin, inv_sqrt_mass, row_start, angular, offset_a, offset_b, col_ptr,
     write_matrix, write_pattern, row_index, values, lower, recovery) = arguments
    dim = normal.shape[1]
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    cos_k, sin_k = _directions(facets)
    cos_j, sin_j = _directions(rolling_facets)
    for c in range(body_a.shape[0]):
        a = body_a[c]
        b = body_b[c]
        radius_a = radius[a]
        radius_b = radius[b] if b >= 0 else 0.0
        n, t1, t2 = tangent_basis(normal, c)
        mu_c = mu[c]
        mu_r_c = mu_r[c] if spins else 0.0
        first_row = row_start[c]
        for k in range(row_start[c + 1] - first_row):
            r = first_row + k
            u, ang_a, ang_b, spin, carries_gap = row(k, dim, n, t1, t2, mu_c, mu_r_c,
                                                     radius_a, radius_b, cos_k, sin_k,
                                                     cos_j, sin_j)
            if write_matrix:
                _write_body(a * ndof, offset_a[c, 0] + k, offset_a[c, 1] + k, r, 1.0, u,
                            ang_a, angular[c], dim, ndof, col_ptr, inv_sqrt_mass,
                            write_pattern, row_index, values)
                if b >= 0:
                    _write_body(b * ndof, offset_b[c, 0] + k, offset_b[c, 1] + k, r, -1.0, u,
                                ang_b, angular[c], dim, ndof, col_ptr, inv_sqrt_mass,
                                write_pattern, row_index, values)
            # eq. (16); eq. (18): the normal row only
            bound = gap_bound(gap[c], h, recovery) if carries_gap else 0.0
            if b < 0:
                w = wall[c]
                for d in range(dim):
                    bound += u[d] * wall_velocity[w, d]
                if mu_r_c > 0.0:
                    for d in range(rot):
                        bound += spin[d] * wall_spin[w, d]
            lower[r] = bound


@njit(cache=True, inline="always")
def raise_normal_bound(lower, row_start, c, exact, delta):
    """Raise contact c's normal bound by delta: the rows that carry its gap (_write_rows),
    its normal row on the exact cone (eq. 18), every row on the polyhedral one (eq. 16, and
    the rolling family: each row carries the normal once)."""
    last = row_start[c] + 1 if exact else row_start[c + 1]
    for r in range(row_start[c], last):
        lower[r] += delta


@njit(cache=True)
def drop_recovery(gap, h, recovery, row_start, exact, lower):
    """lower without the overlaps' recovery: the bound a contact's rows got from an overlap,
    gap_bound > 0, taken off (raise_normal_bound), so that a body moving with
    its walls satisfies every row (integrate/stepper.SHALLOW_OVERLAP)."""
    for c in range(gap.shape[0]):
        undo = gap_bound(gap[c], h, recovery)
        if undo > 0.0:
            raise_normal_bound(lower, row_start, c, exact, -undo)


# Each family's writer: the one writer compiled with its row kernel (a kernel per family, so a
# family compiles on its first use).
@njit(cache=True)
def _write_polyhedral(arguments):
    _write_rows(polyhedral_row, False, arguments)


@njit(cache=True)
def _write_exact(arguments):
    _write_rows(exact_row, False, arguments)


@njit(cache=True)
def _write_rolling(arguments):
    _write_rows(rolling_row, True, arguments)


_WRITERS = {POLYHEDRAL: _write_polyhedral, EXACT: _write_exact, ROLLING: _write_rolling}


def write_rows(family, body_a, body_b, wall, gap, normal, mu, mu_r, radius, h, facets,
               rolling_facets, wall_velocity, wall_spin, inv_sqrt_mass, row_start, angular,
               offset_a, offset_b, col_ptr, write_matrix, write_pattern, row_index, values,
               lower, recovery):
    """A and the bounds for the rows of `family` (see `_write_rows`; mu_r and wall_spin are
    read by the rolling family only)."""
    _WRITERS[family]((body_a, body_b, wall, gap, normal, mu, mu_r, radius, h, facets,
                      rolling_facets, wall_velocity, wall_spin, inv_sqrt_mass, row_start,
                      angular, offset_a, offset_b, col_ptr, write_matrix, write_pattern,
                      row_index, values, lower, recovery))


@njit(cache=True)
def sphere_form(body_a, body_b, wall, gap, normal, radius, inv_sqrt_mass, h, wall_velocity,
                recovery, row_start, pair, form, lower):
    """The exact cone's 3D blocks (eq. 18, `exact_row`) in the sphere form the dual solver's
    block passes read (qp/_dual_block_kernels.py, sphere_layout's layout), straight from the
    contacts: 15 numbers a contact instead of a gather of its 36 entries out of the CSC.
    Row u of a contact is u . [s_a v_a - s_b v_b + (-R_a S_a w_a - R_b S_b w_b) x n] (s, S
    the inverse square roots of a body's mass and inertia: x = M^(1/2) v), so with F the rows
    [n; t1; t2] times s_a: form[15 c:] = F row by row, n, beta = -s_b / s_a,
    alpha_a = -R_a S_a / s_a, alpha_b = -R_b S_b / s_a; pair[c] = the first dof of body a and
    of body b (of a again, with beta = alpha_b = 0, for a wall). The rows' bounds too, as
    _write_rows makes them (the same sums in the same order), in the same pass over the
    contacts' tangent bases: a shaken bed's assembly (the pattern kept) took 0.09-0.16
    instead of 0.21-0.40 ms at 1000 spheres, 15.4 instead of 25.2 ms at 10^5.
    Returns False (form unusable, bounds unfinished) where a contact has other than three
    rows or body a does not move (s_a = 0)."""
    for c in range(body_a.shape[0]):
        r0 = row_start[c]
        if row_start[c + 1] - r0 != 3:
            return False
        a = body_a[c]
        b = body_b[c]
        s_a = inv_sqrt_mass[6 * a]
        if s_a <= 0.0:
            return False
        n, t1, t2 = tangent_basis(normal, c)
        at = 15 * c
        for i in range(3):
            form[at + i] = s_a * n[i]
            form[at + 3 + i] = s_a * t1[i]
            form[at + 6 + i] = s_a * t2[i]
            form[at + 9 + i] = n[i]
        form[at + 13] = -radius[a] * inv_sqrt_mass[6 * a + 3] / s_a
        pair[c, 0] = 6 * a
        bound_n = gap_bound(gap[c], h, recovery)
        bound_t1 = 0.0
        bound_t2 = 0.0
        if b >= 0:
            form[at + 12] = -inv_sqrt_mass[6 * b] / s_a
            form[at + 14] = -radius[b] * inv_sqrt_mass[6 * b + 3] / s_a
            pair[c, 1] = 6 * b
        else:
            form[at + 12] = 0.0
            form[at + 14] = 0.0
            pair[c, 1] = 6 * a
            w = wall[c]
            for d in range(3):
                bound_n += n[d] * wall_velocity[w, d]
                bound_t1 += t1[d] * wall_velocity[w, d]
                bound_t2 += t2[d] * wall_velocity[w, d]
        lower[r0] = bound_n
        lower[r0 + 1] = bound_t1
        lower[r0 + 2] = bound_t2
    return True


@njit(cache=True)
def turn_tangential(exact, previous_index, previous_row_start, previous_normal, row_start,
                    normal, out):
    """3D: turn each carried contact's friction impulses (in `out`, in the previous step's
    tangent basis) into this step's. tangent_basis changes where two components of a normal
    are equal and largest, which a packing against axis-aligned walls puts normals on (45
    degrees), and turns the basis there by 90 degrees or more: unturned, such a contact's
    friction impulse points that far off and drove its bodies at up to ~0.5 m/s in the first
    iterate of issue 11's bed at rest.
    exact (eq. 18, rows [n; t1; t2]): the friction impulse is carried as the world vector it
    is, less its part along the new normal. Polyhedral (eq. 16, m facet rows at angles
    2 pi k / m): facet k's multiplier moves to the facet nearest to where its direction lies
    in the new basis (a cyclic shift by the bases' angle, rounded to facets; none while the
    basis only drifts with the normal): the normal impulse kept, the friction impulse turned to
    within half a facet's angle (pi / m) of where it was."""
    scratch = np.empty(0)
    for c in range(previous_index.shape[0]):
        p = previous_index[c]
        r = row_start[c]
        rows = row_start[c + 1] - r
        if p < 0 or rows < 3 or previous_row_start[p + 1] - previous_row_start[p] != rows:
            continue
        _, s1, s2 = tangent_basis(previous_normal, p)
        _, t1, t2 = tangent_basis(normal, c)
        if exact:
            a, b = out[r + 1], out[r + 2]
            f0 = a * s1[0] + b * s2[0]
            f1 = a * s1[1] + b * s2[1]
            f2 = a * s1[2] + b * s2[2]
            out[r + 1] = f0 * t1[0] + f1 * t1[1] + f2 * t1[2]
            out[r + 2] = f0 * t2[0] + f1 * t2[1] + f2 * t2[2]
            continue
        angle = np.arctan2(s1[0] * t2[0] + s1[1] * t2[1] + s1[2] * t2[2],
                           s1[0] * t1[0] + s1[1] * t1[1] + s1[2] * t1[2])
        shift = int(np.round(angle * rows / (2.0 * np.pi))) % rows
        if shift == 0:
            continue
        if scratch.shape[0] < rows:
            scratch = np.empty(rows)
        for k in range(rows):
            scratch[k] = out[r + k]
        for k in range(rows):
            out[r + (k + shift) % rows] = scratch[k]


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


