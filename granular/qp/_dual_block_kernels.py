"""Numba kernels of the dual solver's block form: APGD on the exact cone (eq. 18) over each
contact's dense block of A (qp/blocks.py), gathered once per step, instead of the CSC.

The problem is _dual_kernels.py's: min_{gamma in K} 1/2 |A^T gamma - q|^2 - l.gamma with
x = A^T gamma - q and the gradient g = A x - l. One iteration's two operator passes are two
tight loops over the contacts: x = B^T gamma - q scatters each contact's block into its (at
most twelve) columns, g = B x - l gathers them into its rows; with every contact's rows the
same (3 in 3D, 2 in 2D: `rows`), the loops are written for that width, so the block stays in
registers (a loop over a contact's rows in memory cost 4x, measured). The vector work of an
iteration is fused into three passes over the rows (the projected step with its backtracking
measure, the curvature test, the residual and momentum update).

Preconditioning keeps the cone: gamma_c = D_c y_c with D_c = diag(d_n, d_t, d_t) maps the
Coulomb cone of mu onto the one of mu' = mu d_n / d_t (`cone_scaling`), so APGD runs on y with
the blocks' rows scaled by D_c (`scale_rows`) and a Euclidean projection on the widened cone.
For spheres W_c = B_c B_c^T = diag(a, b, b), and d = W^(-1/2) makes every diagonal block the
identity (block Jacobi). The stopping residual is measured in the original variables (the
common natural-map residual), so the scaling changes the path, not what "converged" means.
"""
import numpy as np
from numba import njit

from ._dual_kernels import _copy
from ._gauss_seidel_kernels import _block_times3

MIXED = 0      # `rows` when contacts differ in their number of rows (1, 2 or 3)


# ---- operator passes ----------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def transpose_times_minus(rows, block, cols, block_start, col_start, row_start, gamma, q, x):
    """x = B^T gamma - q: per contact, its block's columns scattered into x."""
    for j in range(x.shape[0]):
        x[j] = -q[j]
    n_contacts = row_start.shape[0] - 1
    if rows == 3:
        for c in range(n_contacts):
            g0 = gamma[3 * c]
            g1 = gamma[3 * c + 1]
            g2 = gamma[3 * c + 2]
            for m in range(col_start[c], col_start[c + 1]):
                p = 3 * m
                x[cols[m]] += block[p] * g0 + block[p + 1] * g1 + block[p + 2] * g2
    elif rows == 2:
        for c in range(n_contacts):
            g0 = gamma[2 * c]
            g1 = gamma[2 * c + 1]
            for m in range(col_start[c], col_start[c + 1]):
                p = 2 * m
                x[cols[m]] += block[p] * g0 + block[p + 1] * g1
    else:
        for c in range(n_contacts):
            r0 = row_start[c]
            nr = row_start[c + 1] - r0
            p = block_start[c]
            for m in range(col_start[c], col_start[c + 1]):
                s = 0.0
                for i in range(nr):
                    s += block[p + i] * gamma[r0 + i]
                x[cols[m]] += s
                p += nr


@njit(cache=True, error_model="numpy")
def times_minus(rows, block, cols, block_start, col_start, row_start, x, lower, g):
    """g = B x - l: per contact, its columns of x gathered through its block."""
    n_contacts = row_start.shape[0] - 1
    if rows == 3:
        for c in range(n_contacts):
            c0 = col_start[c]
            y0, y1, y2 = _block_times3(block, cols, 3 * c0, c0, col_start[c + 1] - c0, x,
                                       lower, 3 * c)
            g[3 * c] = y0
            g[3 * c + 1] = y1
            g[3 * c + 2] = y2
    elif rows == 2:
        for c in range(n_contacts):
            y0 = -lower[2 * c]
            y1 = -lower[2 * c + 1]
            for m in range(col_start[c], col_start[c + 1]):
                p = 2 * m
                xm = x[cols[m]]
                y0 += block[p] * xm
                y1 += block[p + 1] * xm
            g[2 * c] = y0
            g[2 * c + 1] = y1
    else:
        for c in range(n_contacts):
            r0 = row_start[c]
            nr = row_start[c + 1] - r0
            for i in range(nr):
                g[r0 + i] = -lower[r0 + i]
            p = block_start[c]
            for m in range(col_start[c], col_start[c + 1]):
                xm = x[cols[m]]
                for i in range(nr):
                    g[r0 + i] += block[p + i] * xm
                p += nr


@njit(cache=True, error_model="numpy")
def _evaluate(rows, block, cols, block_start, col_start, row_start, q, lower, gamma, x, g):
    transpose_times_minus(rows, block, cols, block_start, col_start, row_start, gamma, q, x)
    times_minus(rows, block, cols, block_start, col_start, row_start, x, lower, g)


@njit(cache=True, error_model="numpy")
def power_lipschitz(rows, block, cols, block_start, col_start, row_start, iterations,
                    work_rows, work_rows2, work_vars):
    """Estimate of L = lambda_max(B B^T) by power iteration from a fixed vector."""
    n_rows = work_rows.shape[0]
    zero_rows = np.zeros(n_rows)
    zero_vars = np.zeros(work_vars.shape[0])
    for i in range(n_rows):
        work_rows[i] = 1.0 + 0.1 * ((i * 7919) % 13)
    estimate = 0.0
    for _ in range(iterations):
        norm = 0.0
        for i in range(n_rows):
            norm += work_rows[i] ** 2
        if norm == 0.0:
            return 1.0
        norm = np.sqrt(norm)
        for i in range(n_rows):
            work_rows[i] /= norm
        _evaluate(rows, block, cols, block_start, col_start, row_start, zero_vars, zero_rows,
                  work_rows, work_vars, work_rows2)
        estimate = 0.0
        for i in range(n_rows):
            estimate += work_rows2[i] ** 2
            work_rows[i] = work_rows2[i]
        estimate = np.sqrt(estimate)
    return estimate if estimate > 0.0 else 1.0


# ---- the cone -----------------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _project(n, t1, t2, nr, mu):
    """Euclidean projection of (n, t1, t2) on {|t| <= mu n} (nr rows: 1 = the half line
    n >= 0, 2 = the 2D cone with t2 = 0); inside points need no square root."""
    if nr == 1 or mu <= 0.0:
        return (n if n > 0.0 else 0.0), 0.0, 0.0
    tt = t1 * t1 + t2 * t2
    if n >= 0.0 and tt <= mu * mu * n * n:
        return n, t1, t2
    t = np.sqrt(tt)
    if mu * t <= -n:
        return 0.0, 0.0, 0.0
    nn = (n + mu * t) / (1.0 + mu * mu)
    s = mu * nn / t
    return nn, t1 * s, t2 * s


@njit(cache=True, inline="always", error_model="numpy")
def _get(v, r0, nr):
    return v[r0], (v[r0 + 1] if nr > 1 else 0.0), (v[r0 + 2] if nr > 2 else 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def _set(v, r0, nr, a, b, c):
    v[r0] = a
    if nr > 1:
        v[r0 + 1] = b
    if nr > 2:
        v[r0 + 2] = c


@njit(cache=True, error_model="numpy")
def project(gamma, row_start, mu):
    """gamma = P_K(gamma) in place, per contact block."""
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        a, b, d = _get(gamma, r0, nr)
        a, b, d = _project(a, b, d, nr, mu[c])
        _set(gamma, r0, nr, a, b, d)


@njit(cache=True, error_model="numpy")
def residual(y, g_scaled, row_start, mu, scale, inverse, omega):
    """The natural-map residual of the original variables, max_c |(gamma - P_K(gamma -
    omega g))_c| / omega with gamma = scale * y and g = inverse * g_scaled (scale = D,
    inverse = 1 / D of the preconditioned iteration; both 1 without it) and K the Coulomb
    cones of mu: the dual solver's stopping measure (_dual_kernels.natural_map_residual)."""
    worst = 0.0
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        a, b, d = _get(y, r0, nr)
        sa, sb, sd = _get(scale, r0, nr)
        a, b, d = a * sa, b * sb, d * sd
        ga, gb, gd = _get(g_scaled, r0, nr)
        ia, ib, id_ = _get(inverse, r0, nr)
        pa, pb, pd = _project(a - omega * ga * ia, b - omega * gb * ib, d - omega * gd * id_,
                              nr, mu[c])
        s = (a - pa) ** 2 + (b - pb) ** 2 + (d - pd) ** 2
        if s > worst:
            worst = s
    return np.sqrt(worst) / omega


@njit(cache=True, error_model="numpy")
def cone_scaling(w, w_start, row_start, mu, scale, mu_scaled):
    """Per contact D_c = diag(d_n, d_t, d_t): d_n = 1 / sqrt(W_nn), d_t = 1 / sqrt of the mean
    tangential diagonal of W_c = B_c B_c^T (one d_t for both tangents, so the cone stays
    circular). gamma_c = D_c y_c maps the Coulomb cone of mu onto the one of
    mu' = mu d_n / d_t (mu_scaled), and the scaled blocks D_c B_c have unit diagonal."""
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        w0 = w_start[c]
        dn = 1.0 / np.sqrt(w[w0]) if w[w0] > 0.0 else 1.0
        scale[r0] = dn
        mu_scaled[c] = mu[c]
        if nr > 1:
            wt = 0.0
            for i in range(1, nr):
                wt += w[w0 + i * nr + i]
            wt /= nr - 1
            dt = 1.0 / np.sqrt(wt) if wt > 0.0 else 1.0
            for i in range(1, nr):
                scale[r0 + i] = dt
            mu_scaled[c] = mu[c] * dn / dt


@njit(cache=True, error_model="numpy")
def scale_rows(block, block_start, row_start, scale, lower, lower_scaled, inverse):
    """B_c <- D_c B_c in place (each block row by its scale), lower_scaled = D l and
    inverse = 1 / D."""
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        for p in range(block_start[c], block_start[c + 1]):
            block[p] *= scale[r0 + (p - block_start[c]) % nr]
        for i in range(r0, r0 + nr):
            lower_scaled[i] = scale[i] * lower[i]
            inverse[i] = 1.0 / scale[i]


# ---- APGD -------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _step(y, g_y, step, row_start, mu, candidate):
    """candidate = P_K(y - step g_y); returns |candidate - y|^2."""
    quadratic = 0.0
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        a, b, d = _get(y, r0, nr)
        ga, gb, gd = _get(g_y, r0, nr)
        pa, pb, pd = _project(a - step * ga, b - step * gb, d - step * gd, nr, mu[c])
        _set(candidate, r0, nr, pa, pb, pd)
        quadratic += (pa - a) ** 2 + (pb - b) ** 2 + (pd - d) ** 2
    return quadratic


@njit(cache=True, error_model="numpy")
def apgd(rows, block, cols, block_start, col_start, row_start, q, lower, mu, mu_original,
         scale, inverse, omega, gamma, lipschitz, tolerance, max_iterations, x, x_y, x_c, g,
         g_y, g_c, y, candidate, best):
    """Accelerated projected gradient (_dual_kernels.apgd's iteration: Nesterov steps, the
    curvature test of the quadratic upper model, L relaxed by 0.9 per step, gradient
    restarts) on the block form (cones of mu: mu' when preconditioned), from the warm start
    in gamma (projected on K first). Stops when residual(mu_original, scale, inverse, omega)
    <= tolerance.

    On return gamma holds the best iterate seen (lowest residual) and x, g belong to it.
    Returns (iterations, residual, final Lipschitz estimate, converged)."""
    n = gamma.shape[0]
    project(gamma, row_start, mu)
    _evaluate(rows, block, cols, block_start, col_start, row_start, q, lower, gamma, x, g)
    current = residual(gamma, g, row_start, mu_original, scale, inverse, omega)
    best_residual = current
    _copy(gamma, best)
    best_is_current = True
    if current <= tolerance:
        return 0, current, lipschitz, True
    L = lipschitz
    theta = 1.0
    _copy(gamma, y)
    _copy(x, x_y)
    _copy(g, g_y)
    iterations = 0
    converged = False
    for it in range(max_iterations):
        iterations = it + 1
        while True:
            quadratic = _step(y, g_y, 1.0 / L, row_start, mu, candidate)
            _evaluate(rows, block, cols, block_start, col_start, row_start, q, lower,
                      candidate, x_c, g_c)
            # f is quadratic: the upper model holds iff d.(g_c - g_y) <= L |d|^2, d = c - y
            # (_dual_kernels.apgd); s > 0: the step went uphill along g_y (restart)
            curvature = 0.0
            s = 0.0
            for i in range(n):
                curvature += (candidate[i] - y[i]) * (g_c[i] - g_y[i])
                s += g_y[i] * (candidate[i] - gamma[i])
            if curvature <= L * quadratic or L > 1e30:
                break
            L *= 2.0
        current = residual(candidate, g_c, row_start, mu_original, scale, inverse, omega)
        if current <= tolerance:
            _copy(candidate, gamma)
            _copy(x_c, x)
            _copy(g_c, g)
            best_residual = current
            best_is_current = True
            converged = True
            break
        theta_new = 0.5 * (-theta * theta + theta * np.sqrt(theta * theta + 4.0))
        momentum = theta * (1.0 - theta) / (theta * theta + theta_new)
        if s > 0.0:
            theta_new = 1.0
            momentum = 0.0
        improved = current < best_residual
        for i in range(n):
            ci = candidate[i]
            y[i] = ci + momentum * (ci - gamma[i])
            gamma[i] = ci
            gi = g_c[i]
            g_y[i] = gi + momentum * (gi - g[i])
            g[i] = gi
            if improved:
                best[i] = ci
        for j in range(x.shape[0]):
            xj = x_c[j]
            x_y[j] = xj + momentum * (xj - x[j])
            x[j] = xj
        if improved:
            best_residual = current
        best_is_current = improved
        theta = theta_new
        L *= 0.9
    if not best_is_current:
        _copy(best, gamma)
        _evaluate(rows, block, cols, block_start, col_start, row_start, q, lower, gamma, x, g)
    return iterations, best_residual, L, converged
