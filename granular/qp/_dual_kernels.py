"""Numba kernels of the matrix-free dual solver (APGD) for the contact problem of one step.

The primal of eq. (16) (mass-scaled, x = M^(1/2) v) is  min 1/2 |x|^2 + q.x  s.t. A x >= l.
Its dual, over the multipliers beta of eq. (14), is

    min_{gamma in K}  f(gamma) = 1/2 |A^T gamma - q|^2 - l.gamma,    x = A^T gamma - q,

with gradient  g(gamma) = A x - l  (the constraint slack). K is the nonnegative orthant for the
polyhedral rows of eq. (16) and the product of Coulomb cones {|gamma_t| <= mu gamma_n} for the
rows [n; t1; t2] of the exact cone of eq. (18), whose constraint is g in K* (K's dual cone).
Optimality is the cone complementarity problem  K ∋ gamma ⟂ g ∈ K*, i.e. the zero of the
natural map  gamma - P_K(gamma - omega g).

Two operator forms share one loop:
  * factored (the time step): A in CSC; x = A^T gamma - q and g = A x - l are two sparse
    passes over A's nonzeros. A A^T is never formed: memory stays linear in the contacts.
  * explicit (a local problem (W, q, mu) as in FCLIB): W in CSR, g = W r + q.

The iteration is Nesterov's accelerated projected gradient with an adaptive Lipschitz estimate
(backtracking up by 2, relaxing by 0.9 per step) and gradient restarts, in the manner of Mazhar
et al. (2015). Because x and g are affine in gamma, the extrapolated point's x and g are the
same combination of the iterates' x and g: one A^T and one A pass per iteration (plus one pair
per backtrack), and the residual at every accepted iterate comes for free.
"""
import numpy as np
from numba import njit


# ---- sparse passes ------------------------------------------------------------------------
@njit(cache=True)
def transpose_times_minus(col_ptr, row_index, values, gamma, q, x):
    """x = A^T gamma - q (A in CSC: a gather per column)."""
    for j in range(x.shape[0]):
        s = -q[j]
        for p in range(col_ptr[j], col_ptr[j + 1]):
            s += values[p] * gamma[row_index[p]]
        x[j] = s


@njit(cache=True)
def times_minus(col_ptr, row_index, values, x, lower, g):
    """g = A x - l (A in CSC: a scatter per column)."""
    for i in range(g.shape[0]):
        g[i] = -lower[i]
    for j in range(x.shape[0]):
        xj = x[j]
        if xj != 0.0:
            for p in range(col_ptr[j], col_ptr[j + 1]):
                g[row_index[p]] += values[p] * xj


@njit(cache=True)
def csr_times_plus(row_ptr, col_index, values, r, q, g):
    """g = W r + q (W in CSR)."""
    for i in range(g.shape[0]):
        s = q[i]
        for p in range(row_ptr[i], row_ptr[i + 1]):
            s += values[p] * r[col_index[p]]
        g[i] = s


@njit(cache=True)
def row_norms_squared(col_ptr, row_index, values, n_rows, out):
    """out[i] = |row i of A|^2 = (A A^T)_ii, one pass over the nonzeros."""
    out[:n_rows] = 0.0
    for p in range(col_ptr[col_ptr.shape[0] - 1]):
        out[row_index[p]] += values[p] * values[p]


@njit(cache=True)
def largest_magnitude(v):
    """|v|_inf (0 for an empty v; NaN where v holds one, as np.abs(v).max()) in one pass:
    np.abs(v).max() writes a temporary the size of v first (10 MB for the bounds of 10^5
    spheres: 1.3 against 0.8 ms a call there, alone; more in a run, where the temporary's
    pages are fresh)."""
    largest = 0.0
    unordered = False
    for i in range(v.shape[0]):
        a = abs(v[i])
        largest = max(largest, a)
        unordered |= a != a
    return np.nan if unordered else largest


@njit(cache=True)
def warm_start_scale(q, x, lower, gamma):
    """s >= 0 minimising 1/2 |s A^T gamma - q|^2 - s l.gamma, with x = A^T gamma - q; then
    gamma *= s and x = s A^T gamma - q in place (qp/dual_solver.scale_warm_start). Serial
    loops: BLAS dot products spin threads on a busy machine (40 ms here for 3e4 entries)."""
    qa = 0.0
    aa = 0.0
    for j in range(x.shape[0]):
        a = x[j] + q[j]
        qa += q[j] * a
        aa += a * a
    lg = 0.0
    for i in range(gamma.shape[0]):
        lg += lower[i] * gamma[i]
    scale = max((qa + lg) / aa, 0.0) if aa > 0.0 else 0.0
    for i in range(gamma.shape[0]):
        gamma[i] *= scale
    for j in range(x.shape[0]):
        x[j] = scale * (x[j] + q[j]) - q[j]
    return scale


# ---- cones --------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _project_block(z, out, start, rows, mu):
    """Euclidean projection of z[start:start+rows] on the Coulomb cone {|t| <= mu n}
    (rows = 1: the half line n >= 0)."""
    zn = z[start]
    if rows == 1 or mu <= 0.0:
        out[start] = zn if zn > 0.0 else 0.0
        for k in range(1, rows):
            out[start + k] = 0.0
        return
    tt = 0.0
    for k in range(1, rows):
        tt += z[start + k] ** 2
    t = np.sqrt(tt)
    if t <= mu * zn:
        for k in range(rows):
            out[start + k] = z[start + k]
    elif mu * t <= -zn:
        for k in range(rows):
            out[start + k] = 0.0
    else:
        n = (zn + mu * t) / (1.0 + mu * mu)
        out[start] = n
        scale = mu * n / t
        for k in range(1, rows):
            out[start + k] = z[start + k] * scale


@njit(cache=True)
def project(z, out, row_start, mu, exact):
    """out = P_K(z): per row max(0, .) (polyhedral), per contact block the Coulomb cone.
    Where every block has three rows (the 3D exact cone's frictional contacts), a loop with
    the rows a constant, which the compiler unrolls: the warm start of the 1000-sphere bed's
    step (4234 contacts) 91 -> 12 us, 10^5 contacts 2.1 -> 0.7 ms (the same values to the
    bit)."""
    if not exact:
        for i in range(z.shape[0]):
            out[i] = z[i] if z[i] > 0.0 else 0.0
        return
    contacts = row_start.shape[0] - 1
    if row_start[0] == 0 and _blocks_of(row_start, 3):
        for c in range(contacts):
            _project_block(z, out, 3 * c, 3, mu[c])
        return
    for c in range(contacts):
        _project_block(z, out, row_start[c], row_start[c + 1] - row_start[c], mu[c])


@njit(cache=True)
def _blocks_of(row_start, rows):
    """Whether every block has `rows` rows."""
    for c in range(row_start.shape[0] - 1):
        if row_start[c + 1] - row_start[c] != rows:
            return False
    return True


@njit(cache=True)
def natural_map_residual(gamma, g, omega, row_start, mu, exact, euclidean, work,
                         friction_weight=1.0):
    """|| (gamma - P_K(gamma - omega g)) / omega ||: the max over contact blocks of the block's
    2-norm (euclidean = False; velocity units when omega ~ 1/|A A^T|), or the plain 2-norm
    over everything (euclidean = True; with omega = 1 the numerator of the FCLIB error). On
    the exact cone a block's friction rows count with friction_weight in its squared norm
    (DualSettings.friction_tolerance)."""
    n = gamma.shape[0]
    for i in range(n):
        work[i] = gamma[i] - omega * g[i]
    project(work, work, row_start, mu, exact)
    if euclidean:
        s = 0.0
        for i in range(n):
            s += (gamma[i] - work[i]) ** 2
        return np.sqrt(s) / omega
    worst = 0.0
    if not exact:
        for i in range(n):
            d = abs(gamma[i] - work[i])
            if d > worst:
                worst = d
        return worst / omega
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        s = (gamma[r0] - work[r0]) ** 2
        for i in range(r0 + 1, row_start[c + 1]):
            s += friction_weight * (gamma[i] - work[i]) ** 2
        if s > worst:
            worst = s
    return np.sqrt(worst) / omega


@njit(cache=True)
def cone_violation(g, row_start, mu, exact):
    """How far g is outside K* (velocity units): max over rows of -g (polyhedral) or over
    contact blocks of (mu |g_t| - g_n)^+ (exact; K_mu* = {g_n >= mu |g_t|})."""
    worst = 0.0
    if not exact:
        for i in range(g.shape[0]):
            if -g[i] > worst:
                worst = -g[i]
        return worst
    for c in range(row_start.shape[0] - 1):
        s = row_start[c]
        tt = 0.0
        for i in range(s + 1, row_start[c + 1]):
            tt += g[i] ** 2
        v = mu[c] * np.sqrt(tt) - g[s]
        if v > worst:
            worst = v
    return worst


@njit(cache=True)
def farkas_proves(lower_dot, transposed_norm, block_norm_sum, velocity_bound, threshold):
    """Whether impulses gamma in the cones prove the rows infeasible by more than the
    tolerance (Farkas' lemma for cones), given lower_dot = l.gamma, transposed_norm =
    |A^T gamma| and block_norm_sum = sum_c |gamma_c| over the cones' blocks: for every x,
    gamma.(A x - l) <= |A^T gamma| |x| - l.gamma, and were every block of A x - l within d
    of its dual cone K_c*, gamma.(A x - l) >= -d sum_c |gamma_c| (gamma.k >= 0 for k in K*).
    So every velocity with |x| <= velocity_bound leaves some block farther than
        (l.gamma - |A^T gamma| velocity_bound) / sum_c |gamma_c|   (m/s)
    from its cone, and where that exceeds threshold no x that small reaches the tolerance.
    A ray that merely grows (rows a hair short of feasible, as a column jammed between walls
    exactly its width leaves them after a step solved to tolerance) proves nothing and is
    not believed. (The block sum, not sqrt(rows) |gamma|: a ray on a few jammed contacts of
    a bed of thousands is believed as it would be alone.)"""
    if not (lower_dot > 0.0 and block_norm_sum > 0.0):
        return False
    return (lower_dot - transposed_norm * velocity_bound) / block_norm_sum > threshold


@njit(cache=True)
def block_norm_sum(gamma, block_start):
    """sum_c |gamma_c| (2-norms) over the blocks block_start[c]:block_start[c + 1]."""
    total = 0.0
    for c in range(block_start.shape[0] - 1):
        s = 0.0
        for i in range(block_start[c], block_start[c + 1]):
            s += gamma[i] * gamma[i]
        total += np.sqrt(s)
    return total


@njit(cache=True)
def dot(a, b):
    """a.b in a serial loop: np.dot calls a threaded BLAS, which spins its threads on a busy
    machine (8 power iterations of 1.3e4 rows took 190 ms instead of 2 ms)."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


# ---- APGD ---------------------------------------------------------------------------------
@njit(cache=True)
def _copy(source, target):
    """target[:] = source as a loop: numba compiles a slice assignment between arrays (its
    broadcasting checks) for about 2 s of a first run, a loop for nothing measurable."""
    for i in range(target.shape[0]):
        target[i] = source[i]


@njit(cache=True)
def _evaluate(factored, ptr, index, values, q, lower, gamma, x, g):
    """x (factored form) and the gradient g at gamma."""
    if factored:
        transpose_times_minus(ptr, index, values, gamma, q, x)
        times_minus(ptr, index, values, x, lower, g)
    else:
        csr_times_plus(ptr, index, values, gamma, q, g)


@njit(cache=True)
def power_lipschitz(factored, ptr, index, values, n_rows, n_vars, iterations, work_rows,
                    work_rows2, work_vars):
    """Estimate of L = lambda_max(A A^T) (or of W) by power iteration from a fixed vector."""
    zero_rows = np.zeros(n_rows)
    zero_vars = np.zeros(n_vars)
    for i in range(n_rows):
        work_rows[i] = 1.0 + 0.1 * ((i * 7919) % 13)
    estimate = 0.0
    for _ in range(iterations):
        norm = np.sqrt(dot(work_rows, work_rows))
        if norm == 0.0:
            return 1.0
        for i in range(n_rows):
            work_rows[i] /= norm
        if factored:
            transpose_times_minus(ptr, index, values, work_rows, zero_vars, work_vars)
            times_minus(ptr, index, values, work_vars, zero_rows, work_rows2)
        else:
            csr_times_plus(ptr, index, values, work_rows, zero_rows, work_rows2)
        estimate = np.sqrt(dot(work_rows2, work_rows2))
        _copy(work_rows2, work_rows)
    return estimate if estimate > 0.0 else 1.0


# APGD's step-size rules, one place for the one-rank kernels (apgd here and in
# _dual_block_kernels.py) and the loop over MPI ranks (parallel/distributed_dual.py):
# backtracking doubles L until the quadratic upper model holds (never past LIPSCHITZ_CAP;
# the preconditioned block iteration grows it by grown_lipschitz instead), and each
# iteration relaxes it by LIPSCHITZ_DECAY
LIPSCHITZ_GROWTH = 2.0
LIPSCHITZ_DECAY = 0.9
LIPSCHITZ_CAP = 1e30
LIPSCHITZ_JUMP = 16.0


@njit(cache=True)
def gradient_step(y, g_y, L, candidate):
    """candidate = y - g_y / L (projected by the caller)."""
    step = 1.0 / L
    for i in range(y.shape[0]):
        candidate[i] = y[i] - step * g_y[i]


@njit(cache=True)
def step_products(candidate, y, g_c, g_y, gamma):
    """(d.(g_c - g_y), |d|^2, g_y.(candidate - gamma)) with d = candidate - y: the sums of the
    backtracking test and of the gradient restart (on one rank the whole of them; over
    ranks each rank's share of an allreduce)."""
    curvature = 0.0
    quadratic = 0.0
    uphill = 0.0
    for i in range(y.shape[0]):
        d = candidate[i] - y[i]
        curvature += d * (g_c[i] - g_y[i])
        quadratic += d * d
        uphill += g_y[i] * (candidate[i] - gamma[i])
    return curvature, quadratic, uphill


@njit(cache=True)
def upper_model_holds(curvature, quadratic, L):
    """f is quadratic, so f(c) - f(y) - g_y.d = 1/2 d.(g_c - g_y) exactly (d = c - y): the
    upper model holds iff d.(g_c - g_y) <= L |d|^2. Testing the curvature instead of
    differences of f values avoids their cancellation near the optimum, where it would make
    L grow without bound."""
    return curvature <= L * quadratic or L > LIPSCHITZ_CAP


@njit(cache=True)
def grown_lipschitz(curvature, quadratic, L):
    """The estimate after a failed upper-model test: LIPSCHITZ_GROWTH times the curvature the
    step measured along d, r = d.(g_c - g_y) / |d|^2 (the failure says r > L), instead of
    LIPSCHITZ_GROWTH times L. The larger estimate fails the test less often afterwards: on
    the 1000-sphere bed's 20 shaken QPs 305 failed tests instead of 493 in 3324 iterations
    instead of 3271, 0.95x the solve time (docs/solvers.md, "The step after a failed
    test"). At most LIPSCHITZ_JUMP times L: the largest r / L a failure measured there was
    4.3 (solved to 1e-7), while an r made by rounding, where |d| is tiny, could be any size,
    and the 0.9 relaxation would take ~26 steps to undo each 16x. A curvature that is not a
    number leaves the plain doubling, which ends at LIPSCHITZ_CAP. The preconditioned block
    iteration (the exact cone) takes it; the unscaled polyhedral rows keep the doubling:
    with this rule, step 80 of the 2D bed under a 1000x heavier disk (tests/test_hard_cases)
    ended at 1.09e-5 against 1e-5 after 30 000 iterations, which the doubling solves in
    19 306."""
    measured = LIPSCHITZ_GROWTH * (curvature / quadratic)
    doubled = LIPSCHITZ_GROWTH * L
    if not measured > doubled:
        return doubled
    return min(measured, LIPSCHITZ_JUMP * L)


@njit(cache=True)
def momentum_of(theta):
    """(theta_new, momentum) of Nesterov's sequence: theta_new^2 = (1 - theta_new) theta^2."""
    theta_new = 0.5 * (-theta * theta + theta * np.sqrt(theta * theta + 4.0))
    return theta_new, theta * (1.0 - theta) / (theta * theta + theta_new)


@njit(cache=True)
def extrapolate(a, a_old, momentum, out):
    """out = a + momentum (a - a_old)."""
    for i in range(a.shape[0]):
        out[i] = a[i] + momentum * (a[i] - a_old[i])


@njit(cache=True)
def apgd(factored, ptr, index, values, q, lower, row_start, mu, exact, gamma, lipschitz,
         omega, euclidean, tolerance, max_iterations, x, x_old, x_y, g, g_old, g_y,
         gamma_old, y, candidate, x_c, g_c, best, work, friction_weight=1.0):
    """Accelerated projected gradient on  min_{gamma in K} f(gamma)  from the warm start in
    `gamma` (projected on K first). Stops when natural_map_residual (friction_weight) <=
    tolerance.

    On return gamma holds the best iterate seen (lowest residual) and x, g belong to it.
    Returns (iterations, residual, final Lipschitz estimate, converged)."""
    project(gamma, gamma, row_start, mu, exact)
    _evaluate(factored, ptr, index, values, q, lower, gamma, x, g)
    residual = natural_map_residual(gamma, g, omega, row_start, mu, exact, euclidean, work,
                                    friction_weight)
    best_residual = residual
    _copy(gamma, best)
    best_x_is_current = True
    if residual <= tolerance:
        return 0, residual, lipschitz, True
    L = lipschitz
    theta = 1.0
    _copy(gamma, y)
    _copy(x, x_y)
    _copy(g, g_y)
    iterations = 0
    converged = False
    for it in range(max_iterations):
        iterations = it + 1
        # projected gradient step from y, with backtracking on the quadratic upper model
        while True:
            gradient_step(y, g_y, L, candidate)
            project(candidate, candidate, row_start, mu, exact)
            _evaluate(factored, ptr, index, values, q, lower, candidate, x_c, g_c)
            curvature, quadratic, uphill = step_products(candidate, y, g_c, g_y, gamma)
            if upper_model_holds(curvature, quadratic, L):
                break
            L *= LIPSCHITZ_GROWTH
        theta_new, momentum = momentum_of(theta)
        # gradient restart: the step went uphill along the gradient at y
        restart = uphill > 0.0
        # shift: old <- gamma <- candidate
        _copy(gamma, gamma_old)
        _copy(candidate, gamma)
        if factored:
            _copy(x, x_old)
            _copy(x_c, x)
        _copy(g, g_old)
        _copy(g_c, g)
        residual = natural_map_residual(gamma, g, omega, row_start, mu, exact, euclidean,
                                        work, friction_weight)
        if residual < best_residual:
            best_residual = residual
            _copy(gamma, best)
            best_x_is_current = True
        else:
            best_x_is_current = False
        if residual <= tolerance:
            converged = True
            break
        if restart:
            theta_new = 1.0
            _copy(gamma, y)
            _copy(x, x_y)
            _copy(g, g_y)
        else:
            extrapolate(gamma, gamma_old, momentum, y)
            extrapolate(g, g_old, momentum, g_y)
            if factored:
                extrapolate(x, x_old, momentum, x_y)
        theta = theta_new
        L *= LIPSCHITZ_DECAY
    if not best_x_is_current:
        _copy(best, gamma)
        _evaluate(factored, ptr, index, values, q, lower, gamma, x, g)
    return iterations, best_residual, L, converged
