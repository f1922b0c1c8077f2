"""Numba kernels of the non-smooth (projected) Gauss-Seidel solver, qp/gauss_seidel.py.

Problem (qp/_dual_kernels.py): the cone complementarity problem of one step,
K ∋ gamma ⟂ A x - l ∈ K*,  x = A^T gamma - q  (x = M^(1/2) v), with K the nonnegative orthant
for the rows of eq. (16) and the product of Coulomb cones for the blocks [n; t1; t2] of eq. (18).

Layout: `gather_blocks` copies each contact's rows of A out of the CSC into one dense block
B_c (rows x width, column-major; width = the distinct columns the rows touch, at most two bodies'
dofs) with the column indices beside it, and forms W_c = B_c B_c^T. A sweep then reads a
contact's block, gathers its columns of x, solves the contact's local problem exactly and
scatters B_c^T (gamma_new - gamma_old) back into x: it never touches the CSC again.

Local problem of contact c, all other contacts fixed (y = B_c x - l_c, its velocity now):
    min_{gamma in K_c} 1/2 gamma^T W_c gamma + (y - W_c gamma_old)^T gamma.
* one row (a frictionless contact, or any polyhedral row): max(0, gamma - y / W_ii);
* polyhedral block (eq. 16): row-by-row projected Gauss-Seidel on W_c until it settles
  (the facets of one contact are nearly parallel rows, so one pass is far from exact);
* exact cone, W_c = diag(a, b, b) (spheres and disks: b = a (1 + m R^2 / I) per body pair):
  in z = W_c^(1/2) gamma the problem is 1/2 |z - z*|^2 over the cone |z_t| <= mu sqrt(b/a) z_n,
  so the exact answer is the Euclidean projection of z* = W_c^(1/2) (gamma_old - W_c^-1 y) on
  that widened cone (a W^-1 step followed by a projection on the unscaled cone is NOT this
  point: its fixed points are not the solution);
* exact cone, other W_c: projected gradient on the 3-variable problem to a fixed point.
"""
import numpy as np
from numba import njit, prange


# ---- per step: gather the blocks ----------------------------------------------------------
@njit(cache=True, error_model="numpy")
def block_widths(col_ptr, row_index, row_start, contact_of_row, width):
    """width[c]: distinct columns of A that contact c's rows touch. A column's rows ascend,
    so a contact's entries in it are one run (_contact_run): one lookup a run, not an entry."""
    n_contacts = row_start.shape[0] - 1
    for c in range(n_contacts):
        for r in range(row_start[c], row_start[c + 1]):
            contact_of_row[r] = c
        width[c] = 0
    for j in range(col_ptr.shape[0] - 1):
        p = col_ptr[j]
        while p < col_ptr[j + 1]:
            c = contact_of_row[row_index[p]]
            width[c] += 1
            p = _contact_run(row_index, p, col_ptr[j + 1], row_start[c + 1])


@njit(cache=True, inline="always", error_model="numpy")
def _contact_run(row_index, p, end, row_end):
    """The end of the run of entries from p on (in one column) whose rows are below row_end."""
    while p < end and row_index[p] < row_end:
        p += 1
    return p


@njit(cache=True, error_model="numpy")
def block_offsets(row_start, width, block_start, col_start, w_start):
    """Prefix sums: where each contact's B (rows x width), columns and W (rows x rows) live."""
    block_start[0] = 0
    col_start[0] = 0
    w_start[0] = 0
    for c in range(row_start.shape[0] - 1):
        rows = row_start[c + 1] - row_start[c]
        block_start[c + 1] = block_start[c] + rows * width[c]
        col_start[c + 1] = col_start[c] + width[c]
        w_start[c + 1] = w_start[c] + rows * rows


@njit(cache=True, inline="always", error_model="numpy")
def _gram3(block, b0, width, w, w0):
    """W = B B^T of a 3-row block (column-major, `width` columns at b0) into w[w0:w0 + 9]."""
    s00 = s01 = s02 = s11 = s12 = s22 = 0.0
    for m in range(width):
        p = b0 + 3 * m
        x0 = block[p]
        x1 = block[p + 1]
        x2 = block[p + 2]
        s00 += x0 * x0
        s01 += x0 * x1
        s02 += x0 * x2
        s11 += x1 * x1
        s12 += x1 * x2
        s22 += x2 * x2
    w[w0] = s00
    w[w0 + 1] = w[w0 + 3] = s01
    w[w0 + 2] = w[w0 + 6] = s02
    w[w0 + 4] = s11
    w[w0 + 5] = w[w0 + 7] = s12
    w[w0 + 8] = s22


@njit(cache=True, error_model="numpy")
def gather_blocks(col_ptr, row_index, values, row_start, contact_of_row, width, block_start,
                  col_start, w_start, slot, block, cols, w, diagonal_tangent,
                  local, exact, mu, gram):
    """Fill B_c, its columns and (gram) W_c = B_c B_c^T; diagonal_tangent[c] = True when an
    exact cone block has W = diag(a, b, b) (the closed-form local solve applies). Without
    gram, w and local are left as they were and diagonal_tangent is False."""
    n_contacts = row_start.shape[0] - 1
    for c in range(n_contacts):
        slot[c] = 0
    for j in range(col_ptr.shape[0] - 1):
        p = col_ptr[j]
        end = col_ptr[j + 1]
        while p < end:      # one run of a contact's rows (block_widths), its block column j
            c = contact_of_row[row_index[p]]
            r0 = row_start[c]
            rows = row_start[c + 1] - r0
            cols[col_start[c] + slot[c]] = j
            column = block_start[c] + slot[c] * rows
            slot[c] += 1
            for i in range(rows):
                block[column + i] = 0.0
            run_end = _contact_run(row_index, p, end, r0 + rows)
            for e in range(p, run_end):
                block[column + row_index[e] - r0] = values[e]
            p = run_end
    if not gram:
        for c in range(n_contacts):
            diagonal_tangent[c] = False
        return
    for c in range(n_contacts):
        rows = row_start[c + 1] - row_start[c]
        wd = width[c]
        b0 = block_start[c]
        if rows == 3:       # the exact cone in 3D: W_c's six sums in one pass over B_c
            _gram3(block, b0, wd, w, w_start[c])
        else:
            for i in range(rows):
                for k in range(i, rows):
                    s = 0.0
                    for m in range(wd):
                        s += block[b0 + m * rows + i] * block[b0 + m * rows + k]
                    w[w_start[c] + i * rows + k] = s
                    w[w_start[c] + k * rows + i] = s
        diagonal_tangent[c] = False
        if exact and rows > 1 and mu[c] > 0.0:
            w0 = w_start[c]
            b = w[w0 + rows + 1]
            scale = w[w0] + b
            ok = abs(w[w0 + (rows - 1) * rows + rows - 1] - b) <= 1e-12 * scale
            for i in range(rows):
                for k in range(rows):
                    if i != k and abs(w[w0 + i * rows + k]) > 1e-12 * scale:
                        ok = False
            diagonal_tangent[c] = ok
            if ok:
                a = w[w0]
                ratio = b / a
                local[c, 0] = a
                local[c, 1] = b
                local[c, 2] = np.sqrt(a)
                local[c, 3] = 1.0 / np.sqrt(a)
                local[c, 4] = np.sqrt(b)
                local[c, 5] = 1.0 / np.sqrt(b)
                local[c, 6] = mu[c] * np.sqrt(ratio)
                local[c, 7] = 1.0 / (1.0 + mu[c] * mu[c] * ratio)


@njit(cache=True, error_model="numpy")
def initial_velocity(block, cols, block_start, col_start, row_start, width, gamma, q, x):
    """x = A^T gamma - q from the blocks (the warm start's velocity)."""
    for j in range(x.shape[0]):
        x[j] = -q[j]
    for c in range(row_start.shape[0] - 1):
        _scatter(block, cols, block_start[c], col_start[c], width[c], row_start[c],
                 row_start[c + 1] - row_start[c], gamma, x)


@njit(cache=True, inline="always", error_model="numpy")
def _scatter(block, cols, b0, c0, wd, r0, rows, delta, x):
    """x[cols] += B_c^T delta[r0:r0+rows] (B_c column-major: a column's rows adjacent; the
    three- and two-row blocks of the exact cone keep delta in registers)."""
    if rows == 3:
        d0, d1, d2 = delta[r0], delta[r0 + 1], delta[r0 + 2]
        for m in range(wd):
            p = b0 + 3 * m
            x[cols[c0 + m]] += block[p] * d0 + block[p + 1] * d1 + block[p + 2] * d2
    elif rows == 2:
        d0, d1 = delta[r0], delta[r0 + 1]
        for m in range(wd):
            p = b0 + 2 * m
            x[cols[c0 + m]] += block[p] * d0 + block[p + 1] * d1
    else:
        for m in range(wd):
            s = 0.0
            for i in range(rows):
                s += block[b0 + m * rows + i] * delta[r0 + i]
            x[cols[c0 + m]] += s


@njit(cache=True, inline="always", error_model="numpy")
def _block_times3(block, cols, b0, c0, wd, x, lower, r0):
    """(B_c x[cols] - lower_c) of a 3-row block as three numbers, so they stay in registers."""
    y0, y1, y2 = -lower[r0], -lower[r0 + 1], -lower[r0 + 2]
    for m in range(wd):
        p = b0 + 3 * m
        xm = x[cols[c0 + m]]
        y0 += block[p] * xm
        y1 += block[p + 1] * xm
        y2 += block[p + 2] * xm
    return y0, y1, y2


@njit(cache=True, inline="always", error_model="numpy")
def _block_times(block, cols, b0, c0, wd, rows, x, lower, r0, y):
    """y = B_c x[cols] - lower_c, one pass over the block's columns with a running sum per
    row (independent chains: the rows' sums overlap in the pipeline)."""
    if rows == 3:
        y[0], y[1], y[2] = _block_times3(block, cols, b0, c0, wd, x, lower, r0)
    elif rows == 2:
        y0, y1 = -lower[r0], -lower[r0 + 1]
        for m in range(wd):
            p = b0 + 2 * m
            xm = x[cols[c0 + m]]
            y0 += block[p] * xm
            y1 += block[p + 1] * xm
        y[0], y[1] = y0, y1
    else:
        for i in range(rows):
            y[i] = -lower[r0 + i]
        for m in range(wd):
            xm = x[cols[c0 + m]]
            for i in range(rows):
                y[i] += block[b0 + m * rows + i] * xm


# ---- local solves ---------------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _project_scaled(zn, zt1, zt2, mu, shrink):
    """Euclidean projection of (zn, zt) on {|z_t| <= mu z_n} (zt2 = 0 in 2D), with
    shrink = 1 / (1 + mu^2) given (precomputed per contact on the sweep's path)."""
    t = np.sqrt(zt1 * zt1 + zt2 * zt2)
    if t <= mu * zn:
        return zn, zt1, zt2
    if mu * t <= -zn:
        return 0.0, 0.0, 0.0
    n = (zn + mu * t) * shrink
    s = mu * n / t
    return n, zt1 * s, zt2 * s


@njit(cache=True, inline="always", error_model="numpy")
def _project_cone(zn, zt1, zt2, mu):
    return _project_scaled(zn, zt1, zt2, mu, 1.0 / (1.0 + mu * mu))


@njit(cache=True, inline="always", error_model="numpy")
def _cone3_update(c, block, cols, local, block_start, col_start, r0, lower, gamma, x):
    """_update_contact for a 3-row cone block with W = diag(a, b, b), the bulk of a 3D
    exact-cone bed, with everything in registers: y = B x - l, the closed form in
    z = W^(1/2) gamma, gamma += change, x += B^T change. Returns |W change|^2."""
    b0 = block_start[c]
    c0 = col_start[c]
    wd = col_start[c + 1] - c0
    y0, y1, y2 = _block_times3(block, cols, b0, c0, wd, x, lower, r0)
    sa, isa, sb, isb = local[c, 2], local[c, 3], local[c, 4], local[c, 5]
    g0 = gamma[r0]
    g1 = gamma[r0 + 1]
    g2 = gamma[r0 + 2]
    zn, z1, z2 = _project_scaled(sa * g0 - y0 * isa, sb * g1 - y1 * isb, sb * g2 - y2 * isb,
                                 local[c, 6], local[c, 7])
    d0 = zn * isa - g0
    d1 = z1 * isb - g1
    d2 = z2 * isb - g2
    gamma[r0] = g0 + d0
    gamma[r0 + 1] = g1 + d1
    gamma[r0 + 2] = g2 + d2
    for m in range(wd):
        p = b0 + 3 * m
        x[cols[c0 + m]] += block[p] * d0 + block[p + 1] * d1 + block[p + 2] * d2
    a, b = local[c, 0], local[c, 1]
    return (a * d0) ** 2 + (b * d1) ** 2 + (b * d2) ** 2


@njit(cache=True, error_model="numpy")
def _cone_general(w, w0, rows, y, gamma, r0, mu, out):
    """Exact local solve for any SPD W_c: projected gradient gamma <- P_K(gamma - (W gamma +
    r) / L) with L the Gershgorin bound of W, to a fixed point (linear convergence at the
    rate 1 - lambda_min / L: W_c's condition number is a few for any body)."""
    lin = np.zeros(3)
    g = np.zeros(3)
    bound = 0.0
    for i in range(rows):
        s = y[i]
        t = 0.0
        for k in range(rows):
            s -= w[w0 + i * rows + k] * gamma[r0 + k]
            t += abs(w[w0 + i * rows + k])
        lin[i] = s
        g[i] = gamma[r0 + i]
        bound = max(bound, t)
    step = 1.0 / bound
    for _ in range(2000):
        grad0 = lin[0]
        grad1 = lin[1]
        grad2 = lin[2]
        for k in range(rows):
            grad0 += w[w0 + k] * g[k]
            grad1 += w[w0 + rows + k] * g[k]
            if rows == 3:
                grad2 += w[w0 + 2 * rows + k] * g[k]
        n, t1, t2 = _project_cone(g[0] - step * grad0, g[1] - step * grad1,
                                  (g[2] - step * grad2) if rows == 3 else 0.0, mu)
        change = abs(n - g[0]) + abs(t1 - g[1]) + abs(t2 - g[2])
        g[0], g[1], g[2] = n, t1, t2
        if change <= 1e-14 * (abs(n) + abs(t1) + abs(t2)) or change == 0.0:
            break
    for i in range(rows):
        out[i] = g[i]


@njit(cache=True, error_model="numpy")
def _rows_local(w, w0, rows, y, gamma, r0, out, passes):
    """Polyhedral rows (each gamma_i >= 0): row-wise projected Gauss-Seidel on W_c, up to
    `passes` passes, stopping when no row moves its velocity by more than 1e-12 of y."""
    scale = 0.0
    for i in range(rows):
        out[i] = gamma[r0 + i]
        scale = max(scale, abs(y[i]))
    for _ in range(passes):
        moved = 0.0
        for i in range(rows):
            wii = w[w0 + i * rows + i]
            if wii <= 0.0:
                continue
            new = out[i] - y[i] / wii
            if new < 0.0:
                new = 0.0
            d = new - out[i]
            if d != 0.0:
                out[i] = new
                for k in range(rows):
                    y[k] += w[w0 + k * rows + i] * d
                moved = max(moved, abs(d) * wii)
        if moved <= 1e-12 * scale or rows == 1:
            break


@njit(cache=True, error_model="numpy")
def _update_contact(c, block, cols, w, local, block_start, col_start, w_start, row_start,
                    width, diagonal_tangent, lower, mu, exact, gamma, x, local_passes, y, new):
    """One contact's exact local solve against the current x, then x += B_c^T (change).
    Returns the squared size of the velocity change the solve made at the contact,
    |W_c (gamma_new - gamma_old)|^2 (largest row for polyhedral rows): zero exactly when the
    contact already satisfies its conditions at this x, so its largest over a sweep is the
    solver's stopping measure (m/s, squared)."""
    r0 = row_start[c]
    rows = row_start[c + 1] - r0
    wd = width[c]
    b0 = block_start[c]
    c0 = col_start[c]
    _block_times(block, cols, b0, c0, wd, rows, x, lower, r0, y)
    change = 0.0
    if exact and rows > 1 and mu[c] > 0.0 and diagonal_tangent[c]:
        # the closed form in z = W^(1/2) gamma (module docstring); local[c] holds
        # a, b, sqrt a, 1/sqrt a, sqrt b, 1/sqrt b, mu sqrt(b/a), 1/(1 + mu^2 b/a)
        a, bb = local[c, 0], local[c, 1]
        sa, isa, sb, isb = local[c, 2], local[c, 3], local[c, 4], local[c, 5]
        mu_z, shrink = local[c, 6], local[c, 7]
        g0 = gamma[r0]
        g1 = gamma[r0 + 1]
        g2 = gamma[r0 + 2] if rows == 3 else 0.0
        zn = sa * g0 - y[0] * isa
        z1 = sb * g1 - y[1] * isb
        z2 = sb * g2 - y[2] * isb if rows == 3 else 0.0
        zn, z1, z2 = _project_scaled(zn, z1, z2, mu_z, shrink)
        y[0] = zn * isa - g0
        y[1] = z1 * isb - g1
        change = (a * y[0]) ** 2 + (bb * y[1]) ** 2
        if rows == 3:
            y[2] = z2 * isb - g2
            change += (bb * y[2]) ** 2
    else:
        w0 = w_start[c]
        if exact and rows > 1 and mu[c] > 0.0:
            _cone_general(w, w0, rows, y, gamma, r0, mu[c], new)
        else:
            _rows_local(w, w0, rows, y, gamma, r0, new, local_passes)
        for i in range(rows):
            d = new[i] - gamma[r0 + i]
            y[i] = d
            v = w[w0 + i * rows + i] * d
            change = max(change, v * v)
    for i in range(rows):
        gamma[r0 + i] += y[i]
    _scatter(block, cols, b0, c0, wd, 0, rows, y, x)
    return change


@njit(cache=True, inline="always", error_model="numpy")
def _visit(c, block, cols, w, local, block_start, col_start, w_start, row_start, width,
           diagonal_tangent, lower, mu, exact, gamma, x, local_passes, y, new):
    """A sweep's visit of contact c: the 3-row sphere block inline (the common case, kept
    small so the sweep's loop stays in registers), anything else by a call."""
    r0 = row_start[c]
    if row_start[c + 1] - r0 == 3 and diagonal_tangent[c]:
        return _cone3_update(c, block, cols, local, block_start, col_start, r0, lower, gamma,
                             x)
    return _update_contact(c, block, cols, w, local, block_start, col_start, w_start,
                           row_start, width, diagonal_tangent, lower, mu, exact, gamma, x,
                           local_passes, y, new)


@njit(cache=True, error_model="numpy")
def sweep(order, forward, block, cols, w, local, block_start, col_start, w_start, row_start,
          width, diagonal_tangent, lower, mu, exact, gamma, x, local_passes, max_rows):
    """One Gauss-Seidel pass over the contacts in `order` (reversed when not forward).
    Returns the largest velocity change a contact's solve made (m/s)."""
    y = np.empty(max(max_rows, 3))
    new = np.empty(max(max_rows, 3))
    worst = 0.0
    n = order.shape[0]
    for k in range(n):
        c = order[k] if forward else order[n - 1 - k]
        r = _visit(c, block, cols, w, local, block_start, col_start, w_start, row_start,
                   width, diagonal_tangent, lower, mu, exact, gamma, x, local_passes, y, new)
        if r > worst:
            worst = r
    return np.sqrt(worst)


@njit(cache=True, error_model="numpy")
def sweep_spheres(order, forward, block, cols, local, block_start, col_start, row_start, lower,
                  gamma, x):
    """`sweep` for a problem whose every contact is a 3-row cone block with W = diag(a, b, b)
    (a 3D exact-cone bed of spheres with friction): the same visits, without the general
    path, whose mere presence in the loop costs the common case 3x (measured)."""
    worst = 0.0
    n = order.shape[0]
    for k in range(n):
        c = order[k] if forward else order[n - 1 - k]
        r = _cone3_update(c, block, cols, local, block_start, col_start, row_start[c], lower,
                          gamma, x)
        if r > worst:
            worst = r
    return np.sqrt(worst)


@njit(cache=True, parallel=True, error_model="numpy")
def sweep_coloured(colour_start, order, forward, block, cols, w, local, block_start, col_start,
                   w_start, row_start, width, diagonal_tangent, lower, mu, exact, gamma, x,
                   local_passes, max_rows):
    """The same pass colour by colour: no two contacts of one colour share a column of x,
    so a colour's contacts update in parallel (prange) without races."""
    n_colours = colour_start.shape[0] - 1
    worst = 0.0
    for k in range(n_colours):
        colour = k if forward else n_colours - 1 - k
        lo = colour_start[colour]
        hi = colour_start[colour + 1]
        found = np.zeros(hi - lo)
        for p in prange(lo, hi):
            y = np.empty(max(max_rows, 3))
            new = np.empty(max(max_rows, 3))
            found[p - lo] = _visit(order[p], block, cols, w, local, block_start, col_start,
                                   w_start, row_start, width, diagonal_tangent, lower, mu,
                                   exact, gamma, x, local_passes, y, new)
        if hi > lo:
            worst = max(worst, found.max())
    return np.sqrt(worst)


# ---- ordering --------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def colour_contacts(order, cols, col_start, n_vars, colour, colour_start, sorted_order):
    """Greedy colouring in `order`: a contact takes the first colour none of the contacts
    already coloured on its columns has (columns of one body share a colour mark). Then
    sorted_order lists contacts colour by colour, keeping `order` inside each colour.
    Returns the number of colours."""
    n = order.shape[0]
    # per column: bitset of colours used (up to 64 colours per column; beyond, a new scan)
    used = np.zeros(n_vars, np.uint64)
    n_colours = 0
    for k in range(n):
        c = order[k]
        mask = np.uint64(0)
        for m in range(col_start[c], col_start[c + 1]):
            mask |= used[cols[m]]
        chosen = 0
        while chosen < 64 and (mask >> np.uint64(chosen)) & np.uint64(1):
            chosen += 1
        if chosen == 64:
            return -1
        colour[c] = chosen
        bit = np.uint64(1) << np.uint64(chosen)
        for m in range(col_start[c], col_start[c + 1]):
            used[cols[m]] |= bit
        if chosen + 1 > n_colours:
            n_colours = chosen + 1
    for k in range(n_colours + 1):
        colour_start[k] = 0
    for k in range(n):
        colour_start[colour[order[k]] + 1] += 1
    for k in range(n_colours):
        colour_start[k + 1] += colour_start[k]
    fill = colour_start[:n_colours].copy()
    for k in range(n):
        c = order[k]
        sorted_order[fill[colour[c]]] = c
        fill[colour[c]] += 1
    return n_colours


@njit(cache=True, error_model="numpy")
def load_speed(block, cols, row_start, block_start, col_start, width, lower, q):
    """v_load = max(|A (-q)|_inf, max_r lower_r^+): the largest free relative velocity or
    recovery/drive speed the step asks of a contact (qp/gauss_seidel.py); 1 if none."""
    top = 0.0
    for c in range(row_start.shape[0] - 1):
        wd = width[c]
        b0 = block_start[c]
        c0 = col_start[c]
        rows = row_start[c + 1] - row_start[c]
        for i in range(rows):
            s = 0.0
            for m in range(wd):
                s -= block[b0 + m * rows + i] * q[cols[c0 + m]]
            top = max(top, abs(s), lower[row_start[c] + i])
    return top if top > 0.0 else 1.0
