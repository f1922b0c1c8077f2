"""Numba kernels of the primal-dual interior-point method for the contact problem of one step.

The step's problem (mass-scaled, x = M^(1/2) v; qp/assembly.py) is

    min 1/2 |x|^2 + q.x   s.t.   A x - l in K*,

K* the nonnegative orthant (polyhedral rows, eq. 16) or per contact the dual Coulomb cone
{y_n >= mu |y_t|} (exact cone, eq. 18). With the row scale D (1 on normal rows, mu on tangent
rows) the constraint is s = D (A x - l) = B x - b in Q, Q a product of self-dual cones: a row
of its own (size 1: the orthant) or a standard second-order cone {s_0 >= |s_1..|} (sizes 2, 3).
Its multipliers z in Q give the impulses gamma = D z (in the Coulomb cone |gamma_t| <= mu
gamma_n). Since the primal Hessian is the identity, x = B^T z - q is kept exactly, and the
iteration is over (s, z) alone; A A^T is never formed.

Newton step (Nesterov-Todd scaling W per cone, W z = W^-1 s = lambda):
    (B B^T + W^2) dz = W (lambda \\ r_c) - r_p,     ds = W (lambda \\ r_c) - W^2 dz,
with r_p = B x - b - s. The matrix is applied matrix-free (one A^T and one A pass: the CSC
kernels of _dual_kernels.py) and the system solved by conjugate gradients preconditioned by
its exact per-contact diagonal blocks (B B^T)_cc + W_c^2 (Cholesky of each 3x3 or m x m block,
the rows of B read from a CSR copy of A). Because ds comes from the complementarity equation,
an inexact dz only leaves a primal residual, which the next iterations reduce: inexact Newton.
Mehrotra predictor-corrector: centring sigma = rho^3 from the affine step's gap reduction,
second-order correction (W^-1 ds_a) o (W dz_a) (o: the Jordan product of the cone).

The NT scaling of a cone of size n (size 1 is the orthant: W = sqrt(s/z)):
    s_bar = s / sqrt(s'Js), z_bar = z / sqrt(z'Jz), g = sqrt((1 + z_bar's_bar) / 2),
    w = (s_bar + J z_bar) / (2 g), eta = (s'Js / z'Jz)^(1/4),
    W = eta [[w_0, w_1'], [w_1, I + w_1 w_1' / (1 + w_0)]],   W^2 = eta^2 (2 w w' - J),
J = diag(1, -1, .., -1) (w'Jw = 1).
"""
import numpy as np
from numba import njit

from ._dual_kernels import (farkas_proves, natural_map_residual, times_minus,
                            transpose_times_minus)

# termination codes of `interior_point` (the solver maps them onto SolveStatus)
CONVERGED, MAX_ITERATIONS, INFEASIBLE, FAILED, STALLED = 0, 1, 2, 3, 4
# STALLED: the residual did not fall below 0.9 x its best within this many iterations
STALL_ITERATIONS = 10

# rows of the `rows` work buffer of `interior_point` (each a vector over the QP's rows)
(Z, S, GAMMA, G, RP, WBAR, LAM, DZ, DS, DZA, DSA, RHS, T1, T2, T3,
 CG_R, CG_P, CG_AP, CG_Y, CG_WORK, ZERO) = range(21)
ROW_VECTORS = 21
# rows of the `cols` work buffer (vectors over the QP's variables)
X, CG_VARS, ZERO_VARS = range(3)
VAR_VECTORS = 3


# ---- the structure of A and the preconditioner ----------------------------------------------
@njit(cache=True)
def csc_to_csr(col_ptr, row_index, values, n_rows, row_ptr, col_index, row_values):
    """The same matrix by rows (column indices ascending within a row)."""
    row_ptr[: n_rows + 1] = 0
    nnz = col_ptr[col_ptr.shape[0] - 1]
    for p in range(nnz):
        row_ptr[row_index[p] + 1] += 1
    for i in range(n_rows):
        row_ptr[i + 1] += row_ptr[i]
    fill = row_ptr[:n_rows].copy()
    for j in range(col_ptr.shape[0] - 1):
        for p in range(col_ptr[j], col_ptr[j + 1]):
            i = row_index[p]
            col_index[fill[i]] = j
            row_values[fill[i]] = values[p]
            fill[i] += 1


@njit(cache=True)
def _row_dot(row_ptr, col_index, row_values, i, j):
    """(A A^T)_ij: a merge of two sorted sparse rows."""
    p, p_end = row_ptr[i], row_ptr[i + 1]
    k, k_end = row_ptr[j], row_ptr[j + 1]
    s = 0.0
    while p < p_end and k < k_end:
        a, b = col_index[p], col_index[k]
        if a == b:
            s += row_values[p] * row_values[k]
            p += 1
            k += 1
        elif a < b:
            p += 1
        else:
            k += 1
    return s


@njit(cache=True)
def diagonal_blocks(row_ptr, col_index, row_values, d, block_start, block_offset, bbt):
    """bbt[block_offset[c]:] = (B B^T)_cc row-major, B = D A, per contact block c."""
    for c in range(block_start.shape[0] - 1):
        r0, k = block_start[c], block_start[c + 1] - block_start[c]
        base = block_offset[c]
        for a in range(k):
            for b in range(a, k):
                v = d[r0 + a] * d[r0 + b] * _row_dot(row_ptr, col_index, row_values,
                                                     r0 + a, r0 + b)
                bbt[base + a * k + b] = v
                bbt[base + b * k + a] = v


@njit(cache=True)
def factor_preconditioner(bbt, block_start, block_offset, cone_start, cone_of_row, wbar, eta,
                          chol):
    """chol = Cholesky factors (lower, row-major) of (B B^T)_cc + H_c with H = W^2 on the
    cones inside contact block c (a cone never straddles two contact blocks)."""
    for c in range(block_start.shape[0] - 1):
        r0, k = block_start[c], block_start[c + 1] - block_start[c]
        base = block_offset[c]
        for e in range(k * k):
            chol[base + e] = bbt[base + e]
        # add W^2 of each cone in the block: column by column, H e_j = W (W e_j)
        for a in range(k):
            row = r0 + a
            cone = cone_of_row[row]
            c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
            if row != c0:
                continue
            for j in range(n):
                for i in range(n):
                    chol[base + (row - r0 + i) * k + (row - r0 + j)] += \
                        _h_entry(wbar, eta[cone], c0, i, j)
        # in-place Cholesky
        for j in range(k):
            s = chol[base + j * k + j]
            for m in range(j):
                s -= chol[base + j * k + m] ** 2
            if s <= 0.0:
                s = 1e-300
            piv = np.sqrt(s)
            chol[base + j * k + j] = piv
            for i in range(j + 1, k):
                t = chol[base + i * k + j]
                for m in range(j):
                    t -= chol[base + i * k + m] * chol[base + j * k + m]
                chol[base + i * k + j] = t / piv


@njit(cache=True)
def _h_entry(wbar, eta, c0, i, j):
    """(W^2)_ij of a cone: eta^2 (2 w w' - J)."""
    v = 2.0 * wbar[c0 + i] * wbar[c0 + j]
    if i == j:
        v += -1.0 if i == 0 else 1.0
    return eta * eta * v


@njit(cache=True)
def apply_preconditioner(chol, block_start, block_offset, r, out):
    """out = P^-1 r, P the block diagonal of factor_preconditioner."""
    for c in range(block_start.shape[0] - 1):
        r0, k = block_start[c], block_start[c + 1] - block_start[c]
        base = block_offset[c]
        for i in range(k):
            t = r[r0 + i]
            for m in range(i):
                t -= chol[base + i * k + m] * out[r0 + m]
            out[r0 + i] = t / chol[base + i * k + i]
        for i in range(k - 1, -1, -1):
            t = out[r0 + i]
            for m in range(i + 1, k):
                t -= chol[base + m * k + i] * out[r0 + m]
            out[r0 + i] = t / chol[base + i * k + i]


@njit(cache=True)
def _dot(u, v):
    """u.v as a plain loop: numba's np.dot calls a threaded BLAS whose start-up dominates
    vectors of this size (100x slower inside CG on a loaded machine)."""
    s = 0.0
    for i in range(u.shape[0]):
        s += u[i] * v[i]
    return s


# ---- the cone algebra (per cone: size 1 orthant, sizes 2, 3 second-order) -------------------
@njit(cache=True)
def _jdet(u, c0, n):
    """u'Ju = u_0^2 - |u_1|^2, as (u_0 - |u_1|)(u_0 + |u_1|) for accuracy near the boundary."""
    t = 0.0
    for m in range(1, n):
        t += u[c0 + m] ** 2
    t = np.sqrt(t)
    return (u[c0] - t) * (u[c0] + t)


@njit(cache=True)
def nt_scaling(s, z, cone_start, wbar, eta, lam):
    """wbar, eta of each cone's NT scaling and lam = W z. Returns False if s or z left the
    interior (a breakdown)."""
    for cone in range(cone_start.shape[0] - 1):
        c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
        sjs, zjz = _jdet(s, c0, n), _jdet(z, c0, n)
        if not (sjs > 0.0 and zjz > 0.0 and s[c0] > 0.0 and z[c0] > 0.0):
            return False
        ns, nz = np.sqrt(sjs), np.sqrt(zjz)
        dot = 0.0
        for m in range(n):
            dot += (z[c0 + m] / nz) * (s[c0 + m] / ns)
        g = np.sqrt(0.5 * (1.0 + dot))
        for m in range(n):
            sign = 1.0 if m == 0 else -1.0
            wbar[c0 + m] = (s[c0 + m] / ns + sign * z[c0 + m] / nz) / (2.0 * g)
        eta[cone] = np.sqrt(ns / nz)
    apply_w(wbar, eta, cone_start, z, lam, False, False)
    return True


@njit(cache=True)
def apply_w(wbar, eta, cone_start, v, out, inverse, accumulate):
    """out = W v (inverse: W^-1 v; accumulate: out += ..) cone by cone; out may not alias v.
    W = eta [[w_0, w_1'], [w_1, I + w_1 w_1' / (1 + w_0)]]; W^-1 flips the signs of w_1 and
    divides by eta."""
    for cone in range(cone_start.shape[0] - 1):
        c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
        sign = -1.0 if inverse else 1.0
        w0 = wbar[c0]
        t = 0.0
        for m in range(1, n):
            t += wbar[c0 + m] * v[c0 + m]
        scale = 1.0 / eta[cone] if inverse else eta[cone]
        head = scale * (w0 * v[c0] + sign * t)
        along = sign * v[c0] + t / (1.0 + w0)
        if accumulate:
            out[c0] += head
            for m in range(1, n):
                out[c0 + m] += scale * (v[c0 + m] + along * wbar[c0 + m])
        else:
            out[c0] = head
            for m in range(1, n):
                out[c0 + m] = scale * (v[c0 + m] + along * wbar[c0 + m])


@njit(cache=True)
def jordan_product(u, v, cone_start, out):
    """out = u o v: (u.v, u_0 v_1 + v_0 u_1) per cone (size 1: the plain product)."""
    for cone in range(cone_start.shape[0] - 1):
        c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
        t = 0.0
        for m in range(n):
            t += u[c0 + m] * v[c0 + m]
        for m in range(1, n):
            out[c0 + m] = u[c0] * v[c0 + m] + v[c0] * u[c0 + m]
        out[c0] = t


@njit(cache=True)
def jordan_divide(lam, r, cone_start, out):
    """out = lam \\ r, the solution of lam o out = r (lam in the cone's interior)."""
    for cone in range(cone_start.shape[0] - 1):
        c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
        l0 = lam[c0]
        lr = 0.0
        for m in range(1, n):
            lr += lam[c0 + m] * r[c0 + m]
        x0 = (l0 * r[c0] - lr) / _jdet(lam, c0, n)
        out[c0] = x0
        for m in range(1, n):
            out[c0 + m] = (r[c0 + m] - x0 * lam[c0 + m]) / l0


@njit(cache=True)
def max_step(u, du, cone_start):
    """The largest alpha with u + alpha du in the cone (np.inf if unbounded)."""
    alpha = np.inf
    for cone in range(cone_start.shape[0] - 1):
        c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
        u0, d0 = u[c0], du[c0]
        if d0 < 0.0 and -u0 / d0 < alpha:
            alpha = -u0 / d0
        if n == 1:
            continue
        # (u0 + a d0)^2 - |u1 + a d1|^2 = qa a^2 + 2 qb a + qc, qc > 0: its first positive root
        qa, qb = d0 * d0, u0 * d0
        for m in range(1, n):
            qa -= du[c0 + m] ** 2
            qb -= u[c0 + m] * du[c0 + m]
        qc = _jdet(u, c0, n)
        if qa < 0.0 or qb < 0.0:
            disc = qb * qb - qa * qc
            if disc >= 0.0:
                root = qc / (-qb + np.sqrt(disc))
                if root < alpha:
                    alpha = root
    return alpha


@njit(cache=True)
def shift_into_cone(u, cone_start, margin):
    """u += (max(0, -1.5 min eig) + margin) e, e = (1, 0, ..) per cone; the eigenvalues of a
    cone's element are u_0 -+ |u_1|."""
    worst = 0.0
    for cone in range(cone_start.shape[0] - 1):
        c0, n = cone_start[cone], cone_start[cone + 1] - cone_start[cone]
        t = 0.0
        for m in range(1, n):
            t += u[c0 + m] ** 2
        low = u[c0] - np.sqrt(t)
        if -low > worst:
            worst = -low
    shift = 1.5 * worst + margin
    for cone in range(cone_start.shape[0] - 1):
        u[cone_start[cone]] += shift


# ---- the Newton system ----------------------------------------------------------------------
@njit(cache=True)
def apply_newton(ptr, index, values, d, wbar, eta, cone_start, v, out, work_rows, work_vars,
                 zero_rows, zero_vars):
    """out = (B B^T + W^2) v, B = D A: one A^T and one A pass."""
    n = v.shape[0]
    for i in range(n):
        work_rows[i] = d[i] * v[i]
    transpose_times_minus(ptr, index, values, work_rows, zero_vars, work_vars)
    times_minus(ptr, index, values, work_vars, zero_rows, out)
    for i in range(n):
        out[i] *= d[i]
    apply_w(wbar, eta, cone_start, v, work_rows, False, False)
    apply_w(wbar, eta, cone_start, work_rows, out, False, True)   # W^2 v = W (W v)


@njit(cache=True)
def pcg(ptr, index, values, d, wbar, eta, cone_start, chol, block_start, block_offset, rhs,
        x, tolerance, max_iterations, r, p, ap, y, work_rows2, work_vars, zero_rows,
        zero_vars):
    """Preconditioned CG on (B B^T + W^2) x = rhs from the guess in x, until the residual's
    largest entry is at most `tolerance`. Returns (iterations, that entry)."""
    n = rhs.shape[0]
    apply_newton(ptr, index, values, d, wbar, eta, cone_start, x, ap, work_rows2, work_vars,
                 zero_rows, zero_vars)
    worst = 0.0
    for i in range(n):
        r[i] = rhs[i] - ap[i]
        if abs(r[i]) > worst:
            worst = abs(r[i])
    if worst <= tolerance:
        return 0, worst
    apply_preconditioner(chol, block_start, block_offset, r, y)
    p[:] = y
    ry = _dot(r, y)
    for it in range(max_iterations):
        apply_newton(ptr, index, values, d, wbar, eta, cone_start, p, ap, work_rows2,
                     work_vars, zero_rows, zero_vars)
        pap = _dot(p, ap)
        if not pap > 0.0:
            return it + 1, worst
        step = ry / pap
        worst = 0.0
        for i in range(n):
            x[i] += step * p[i]
            r[i] -= step * ap[i]
            if abs(r[i]) > worst:
                worst = abs(r[i])
        if worst <= tolerance:
            return it + 1, worst
        apply_preconditioner(chol, block_start, block_offset, r, y)
        ry_new = _dot(r, y)
        beta = ry_new / ry
        ry = ry_new
        for i in range(n):
            p[i] = y[i] + beta * p[i]
    return max_iterations, worst


# ---- the method -----------------------------------------------------------------------------
@njit(cache=True)
def _solve_newton(ptr, index, values, d, wbar, eta, cone_start, chol, block_start,
                  block_offset, rows, cols, rhs, x, tolerance, max_iterations):
    return pcg(ptr, index, values, d, wbar, eta, cone_start, chol, block_start, block_offset,
               rhs, x, tolerance, max_iterations, rows[CG_R], rows[CG_P], rows[CG_AP],
               rows[CG_Y], rows[CG_WORK], cols[CG_VARS], rows[ZERO], cols[ZERO_VARS])


@njit(cache=True)
def _direction(ptr, index, values, d, wbar, eta, cone_start, chol, block_start, block_offset,
               rows, cols, base, dz, ds, cg_tolerance, cg_max_iterations):
    """The Newton direction for base = W (lam \\ r_c): (B B^T + W^2) dz = base - r_p by CG
    from the guess in dz, then ds = base - W^2 dz. Leaves W dz in rows[T1]; returns the CG
    iterations."""
    rhs, rp, t1, t2 = rows[RHS], rows[RP], rows[T1], rows[T2]
    for i in range(rhs.shape[0]):
        rhs[i] = base[i] - rp[i]
    done, _ = _solve_newton(ptr, index, values, d, wbar, eta, cone_start, chol, block_start,
                            block_offset, rows, cols, rhs, dz, cg_tolerance,
                            cg_max_iterations)
    apply_w(wbar, eta, cone_start, dz, t1, False, False)
    apply_w(wbar, eta, cone_start, t1, t2, False, False)
    for i in range(rhs.shape[0]):
        ds[i] = base[i] - t2[i]
    return done


@njit(cache=True)
def _slack(ptr, index, values, q, lower, d, rows, cols):
    """gamma = D z, x = A^T gamma - q, g = A x - l (the constraint slack of eq. 16/18)."""
    z, gamma, g, x = rows[Z], rows[GAMMA], rows[G], cols[X]
    for i in range(z.shape[0]):
        gamma[i] = d[i] * z[i]
    transpose_times_minus(ptr, index, values, gamma, q, x)
    times_minus(ptr, index, values, x, lower, g)


@njit(cache=True)
def _balance(s, z, cone_start, s_floor, z_floor):
    """Move s and z into the interior and balance their products (Mehrotra's heuristic for
    the orthant, with e = (1, 0, ..) per cone)."""
    shift_into_cone(s, cone_start, s_floor)
    shift_into_cone(z, cone_start, z_floor)
    sz = _dot(s, z)
    s_sum, z_sum = 0.0, 0.0
    for cone in range(cone_start.shape[0] - 1):
        s_sum += s[cone_start[cone]]
        z_sum += z[cone_start[cone]]
    for cone in range(cone_start.shape[0] - 1):
        s[cone_start[cone]] += 0.5 * sz / z_sum
        z[cone_start[cone]] += 0.5 * sz / s_sum


@njit(cache=True)
def drop_open_impulses(ptr, index, values, q, lower, d, row_start, exact, threshold, rows,
                       cols):
    """Zero the impulses z of the contacts that the velocity x(z) opens faster than the
    threshold (g_n > threshold: complementarity wants no impulse there), then recompute
    gamma, x, g. An interior-point iterate pushes on every contact (z strictly inside the
    cones), by up to the tolerance on the open ones; the pushes all point the same way, so
    on two spheres separating at the recovery cap 0.2 m/s they added 1e-5 m/s over 190
    steps (5e-8 relative residual per step). Returns how many contacts it zeroed."""
    z, g = rows[Z], rows[G]
    _slack(ptr, index, values, q, lower, d, rows, cols)
    dropped = 0
    for c in range(row_start.shape[0] - 1):
        r0, r1 = row_start[c], row_start[c + 1]
        if exact:
            opened = g[r0] > threshold
        else:
            opened = True
            for i in range(r0, r1):
                opened = opened and g[i] > threshold
        if opened:
            nonzero = False
            for i in range(r0, r1):
                nonzero = nonzero or z[i] != 0.0
                z[i] = 0.0
            dropped += nonzero
    if dropped:
        _slack(ptr, index, values, q, lower, d, rows, cols)
    return dropped


@njit(cache=True)
def initial_point(ptr, index, values, q, lower, d, cone_start, bbt, chol, block_start,
                  block_offset, cone_of_row, eta, theta, warm, s_floor, cg_tolerance,
                  cg_max_iterations, rows, cols):
    """(s, z) in the interior of Q. warm: z from rows[Z] (the warm impulses / D), s its slack.
    Cold: the least-squares point of the Newton system with W = sqrt(theta) I,
    (B B^T + theta I) z = B q + b, s = -theta z (as CVXOPT's coneqp). Both then shifted and
    balanced. Returns the CG iterations spent."""
    z, s = rows[Z], rows[S]
    n = z.shape[0]
    iterations = 0
    if warm:
        _slack(ptr, index, values, q, lower, d, rows, cols)
        for i in range(n):
            s[i] = d[i] * rows[G][i]
    else:
        wbar = rows[WBAR]
        wbar[:] = 0.0
        for cone in range(cone_start.shape[0] - 1):
            wbar[cone_start[cone]] = 1.0
        eta[:] = np.sqrt(theta)
        factor_preconditioner(bbt, block_start, block_offset, cone_start, cone_of_row, wbar,
                              eta, chol)
        x = cols[X]
        for j in range(x.shape[0]):
            x[j] = -q[j]
        rhs = rows[RHS]
        times_minus(ptr, index, values, x, lower, rhs)     # A (-q) - l = -(A q + l)
        for i in range(n):
            rhs[i] *= d[i]
        minus_z = rows[DZ]
        minus_z[:] = 0.0
        iterations, _ = _solve_newton(ptr, index, values, d, wbar, eta, cone_start, chol,
                                      block_start, block_offset, rows, cols, rhs, minus_z,
                                      cg_tolerance, cg_max_iterations)
        for i in range(n):
            z[i] = -minus_z[i]
            s[i] = theta * minus_z[i]
    _balance(s, z, cone_start, s_floor, s_floor / theta)
    return iterations


@njit(cache=True)
def _farkas_verified(lower, d, z, q, x, velocity_bound, threshold, cone_start):
    """Whether z proves the rows infeasible by more than the tolerance: gamma = D z lies in
    the cones cone_start[k]:cone_start[k + 1] (_dual_kernels.farkas_proves has the
    certificate and when it is believed). A^T gamma = x + q since x is kept exactly."""
    lg, total, xq = 0.0, 0.0, 0.0
    for k in range(cone_start.shape[0] - 1):
        s = 0.0
        for i in range(cone_start[k], cone_start[k + 1]):
            lg += d[i] * lower[i] * z[i]
            s += (d[i] * z[i]) ** 2
        total += np.sqrt(s)
    for j in range(x.shape[0]):
        xq += (x[j] + q[j]) ** 2
    return farkas_proves(lg, np.sqrt(xq), total, velocity_bound, threshold)


@njit(cache=True)
def interior_point(ptr, index, values, q, lower, d, cone_start, bbt, chol, block_start,
                   block_offset, cone_of_row, eta, row_start, mu, exact, omega, threshold,
                   velocity_bound, max_iterations, cg_factor, cg_max_iterations, rows, cols):
    """Mehrotra predictor-corrector from the interior point (s, z) in rows[S], rows[Z] until
    the natural-map residual of (gamma, g) is at most `threshold` (velocity units; computed
    as contact_residuals does). The CG tolerance of each Newton system is cg_factor times
    the current residual, and never below a tenth of the threshold (inexact Newton).
    Returns (iterations, code, residual, CG iterations)."""
    z, s, g, rp, wbar, lam = rows[Z], rows[S], rows[G], rows[RP], rows[WBAR], rows[LAM]
    dz, ds, dza, dsa = rows[DZ], rows[DS], rows[DZA], rows[DSA]
    t1, t2, t3 = rows[T1], rows[T2], rows[T3]
    n = z.shape[0]
    cones = cone_start.shape[0] - 1
    cg_total = 0
    residual = np.inf
    best, best_iteration = np.inf, 0
    for it in range(max_iterations + 1):
        _slack(ptr, index, values, q, lower, d, rows, cols)
        residual = natural_map_residual(rows[GAMMA], g, omega, row_start, mu, exact, False, t1)
        if not np.isfinite(residual):
            return it, FAILED, residual, cg_total
        if residual <= threshold:
            return it, CONVERGED, residual, cg_total
        if residual < 0.9 * best:
            best, best_iteration = residual, it
        elif it - best_iteration >= STALL_ITERATIONS:
            return it, STALLED, residual, cg_total
        if it == max_iterations:
            break
        for i in range(n):
            rp[i] = d[i] * g[i] - s[i]
        if _farkas_verified(lower, d, z, q, cols[X], velocity_bound, threshold,
                            cone_start):
            return it, INFEASIBLE, residual, cg_total
        gap = _dot(s, z) / cones
        if not nt_scaling(s, z, cone_start, wbar, eta, lam):
            return it, FAILED, residual, cg_total
        factor_preconditioner(bbt, block_start, block_offset, cone_start, cone_of_row, wbar,
                              eta, chol)
        cg_tolerance = max(cg_factor * residual, 0.1 * threshold)
        # predictor (affine scaling): r_c = -lam o lam, so W (lam \ r_c) = -W lam = -s
        for i in range(n):
            t3[i] = -s[i]
        dza[:] = 0.0
        cg_total += _direction(ptr, index, values, d, wbar, eta, cone_start, chol,
                               block_start, block_offset, rows, cols, t3, dza, dsa,
                               cg_tolerance, cg_max_iterations)
        alpha = min(1.0, max_step(s, dsa, cone_start), max_step(z, dza, cone_start))
        gap_affine = 0.0
        for i in range(n):
            gap_affine += (s[i] + alpha * dsa[i]) * (z[i] + alpha * dza[i])
        sigma = min(1.0, max(0.0, gap_affine / (gap * cones))) ** 3
        # corrector: r_c = -lam o lam - (W^-1 ds_a) o (W dz_a) + sigma gap e
        apply_w(wbar, eta, cone_start, dsa, t2, True, False)
        jordan_product(t2, t1, cone_start, t3)
        jordan_product(lam, lam, cone_start, t1)
        for i in range(n):
            t1[i] = -t1[i] - t3[i]
        for cone in range(cones):
            t1[cone_start[cone]] += sigma * gap
        jordan_divide(lam, t1, cone_start, t2)
        apply_w(wbar, eta, cone_start, t2, t3, False, False)        # t3 = W (lam \ r_c)
        dz[:] = dza
        cg_total += _direction(ptr, index, values, d, wbar, eta, cone_start, chol,
                               block_start, block_offset, rows, cols, t3, dz, ds,
                               cg_tolerance, cg_max_iterations)
        alpha = min(1.0, 0.99 * min(max_step(s, ds, cone_start), max_step(z, dz, cone_start)))
        for i in range(n):
            s[i] += alpha * ds[i]
            z[i] += alpha * dz[i]
    return max_iterations, MAX_ITERATIONS, residual, cg_total
