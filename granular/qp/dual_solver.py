"""The matrix-free dual solver: APGD on the cone complementarity problem of one step.

For the polyhedral QP of eq. (16) and the exact cone of eq. (18) alike (see _dual_kernels.py):

    min_{gamma in K} 1/2 |A^T gamma - q|^2 - l.gamma,   x = M^(1/2) v = A^T gamma - q,

so v = v* + M^-1 G^T gamma follows from the multipliers (the impulses of eq. 14 / the Coulomb
impulses of eq. 18). A A^T is never formed. Two forms:

* exact cone (the default, `blocks`): each contact's rows of A are gathered once per step into
  a dense block with its columns (qp/blocks.py, shared with the Gauss-Seidel solver), and an
  iteration's A^T gamma and A x are two tight loops over the contacts
  (_dual_block_kernels.py); a 3D bed of spheres comes with its blocks already in the sphere
  form the passes read (ContactQP.spheres, written by the assembler), so nothing is gathered
  and no CSC pass runs (the same iterates). `precondition` (default) scales each block's rows by
  D_c = diag(d_n, d_t, d_t) = W_c^(-1/2) for spheres (W_c = B_c B_c^T): APGD then runs on
  y = D^-1 gamma in the Coulomb cone of mu' = mu d_n / d_t, a block-Jacobi preconditioner that
  keeps the cone a cone.
* polyhedral rows (eq. 16) of at most three facets per contact (2D's two), or of the same
  number m for every contact (3D's facets: each contact's m x 12 block is kept as the 3 x 12
  block of [n; mu t1; mu t2] it is made of, _dual_block_kernels.facet_layout): the same
  blocks, each row projected on >= 0 (mu = ORTHANT in the kernels), unscaled, so the iterates
  are the CSC path's; 3D rolling facets (m x R rows, effects/rolling.py) the same on the
  5 x 12 blocks of [n; mu t1; mu t2] and the two rolling rows they are made of
  (with_rolling_form); the same number of rows that are neither: the blocks' column-index
  passes; contacts of different row counts over three (1 and m mixed): A in CSC
  (_dual_kernels.py).

Stopping rule (both forms): the natural-map residual of the original variables
max_c |(gamma - P_K(gamma - omega g))_c| / omega  (velocity units, omega = 1 / max_i
(A A^T)_ii) at most  tolerance * v_ref, v_ref = max(|l|_inf, |A (-q)|_inf) the largest
free-motion or gap-closing contact velocity (the analogue of OSQP's relative tolerance); it
is SolveResult.residual, the measure every solver reports (qp/solver.py). Where tolerance x
v_ref lies below what double precision resolves of the contact velocities (v_ref at rounding
level: stopping_threshold), the solve stops at that rounding floor instead, and its relative
residual may read above the tolerance. (The Gauss-Seidel
solver's local measure over v_load was tried here and not kept: docs/solvers.md.)
With `friction_tolerance` (exact cone) a contact's friction rows are held to that
tolerance instead: its block norm is sqrt(r_n^2 + (tolerance / friction_tolerance)^2 |r_t|^2)
(friction_weight), and SolveResult.residual is that measure. The friction rows converge
last (on a shaken 3D bed the normal ones meet a tolerance ~30 % of the iterations earlier),
and what a user reads of such a bed stays within its reading with the friction rows at 3x
the normal ones' tolerance (docs/solvers.md, "The friction rows' tolerance"), which is what
`auto` takes on the 3D exact cone.

Threads (`threads`, config `run.solver.threads`): above one, the block form's kernels run in
their parallel variant (_dual_block_kernels.kernels) on that many of numba's threads, set
for the solve and restored after; problems under PARALLEL_MIN_CONTACTS contacts keep the
serial kernels, where starting the threads costs more than they save (docs/solvers.md,
"Threads"). The default is one: on a machine whose cores are busy with other work a
threaded solve waits for them at every pass.

Failure policy (as OSQPSolver): a solve that misses the tolerance within max_iterations is
retried from its best iterate with retry_factor times the iterations and a fresh Lipschitz
estimate; if it still misses, the result says solved = False with the residual reached, and
the stepper warns or raises (Simulation(on_unsolved=...)). Before the retry, APGD's last
iterate is tried as a Farkas certificate (the interior point's, _dual_kernels.farkas_proves):
on infeasible rows the impulses grow along a ray that does no work on the bodies but would
on the bounds, and where that proves every velocity of physical size short of the rows by
more than the tolerance the result is INFEASIBLE, with no retry (the stepper then asks no
fallback either): a jammed column's step 5000 iterations instead of 30 000 and Clarabel's
proof after them. A solve that met its threshold only because its impulses had grown until
the natural map rounded to 0 (ROUNDED_AWAY) is not solved: the same certificate decides.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numba
import numpy as np

from . import _dual_kernels as kernels
from . import _dual_block_kernels as block_kernels
from .blocks import ContactBlocks
from .solver import SolveResult, SolveStatus, free_flight

# fewer contacts than this solve on the serial kernels whatever `threads` says: on two idle
# cores 2 threads solved the captured bed's steps 0.45-0.77x as fast at ~4300 contacts,
# 0.92-0.99x at ~9800 and 1.77-1.89x at ~39000 (docs/solvers.md, "Threads")
PARALLEL_MIN_CONTACTS = 20000

# the blocks and their offsets, which the sphere form's passes never read
_NO_BLOCKS = (np.empty(0), np.empty(0, np.int64), np.empty(1, np.int64), np.empty(1, np.int64))


@dataclass
class DualSettings:
    # relative natural-map residual (module docstring); 1e-5, not 1e-6: at 1e-6 (1e-8 m/s)
    # APGD did not reach a 2D bed under a 1000x heavier disk in 30000 iterations, below what
    # Clarabel and OSQP deliver there (docs/solvers.md, "Choosing a solver")
    tolerance: float = 1e-5
    # the exact cone's friction rows against `tolerance` (None: the same; module docstring,
    # "Stopping rule"): auto takes 3x on the 3D exact cone (docs/solvers.md)
    friction_tolerance: float | None = None
    max_iterations: int = 5000
    retry_factor: int = 5
    power_iterations: int = 8    # for the first Lipschitz estimate (later solves reuse theirs)
    blocks: bool = True          # per-contact dense blocks instead of the CSC (module doc)
    precondition: bool = True    # blocks: the cone-keeping block-diagonal scaling
    threads: int = 1             # blocks: > 1 runs the prange kernels on that many threads


def check_threads(threads) -> None:
    """A ValueError unless 1 <= threads <= the threads numba may start (NUMBA_NUM_THREADS)."""
    most = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= most:
        raise ValueError(f"threads must be a whole number from 1 to {most} (the threads numba "
                         f"may start here: NUMBA_NUM_THREADS), got {threads!r}")


def friction_weight(settings: DualSettings) -> float:
    """The weight of a contact's friction rows in the stopping measure's squared block norm:
    (tolerance / friction_tolerance)^2, so that friction rows off by friction_tolerance x
    v_ref count as normal rows off by tolerance x v_ref (1 without a friction_tolerance: the
    plain 2-norm). A ValueError unless friction_tolerance is None or positive."""
    tolerance, friction = settings.tolerance, settings.friction_tolerance
    if friction is None:
        return 1.0
    if isinstance(friction, bool) or not isinstance(friction, (int, float)) \
            or not np.isfinite(friction) or friction <= 0.0:
        raise ValueError(f"friction_tolerance must be a positive number or None, got "
                         f"{friction!r}")
    return (tolerance / friction) ** 2


@contextmanager
def numba_threads(count: int):
    """numba's thread count set to `count` inside, restored after."""
    previous = numba.get_num_threads()
    numba.set_num_threads(count)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


class _Workspace:
    """Preallocated vectors of the APGD loop, grown (doubled) when the problem grows."""

    names_rows = ("g", "g_old", "g_y", "gamma_old", "y", "candidate", "g_c", "best", "work",
                  "work2")
    names_vars = ("x", "x_old", "x_y", "x_c")

    def __init__(self):
        self.rows_capacity = -1
        self.vars_capacity = -1

    def get(self, n_rows, n_vars):
        if n_rows > self.rows_capacity:
            self.rows_capacity = max(2 * n_rows, 16)
            for name in self.names_rows:
                setattr(self, "_" + name, np.empty(self.rows_capacity))
        if n_vars > self.vars_capacity:
            self.vars_capacity = max(n_vars, 1)
            for name in self.names_vars:
                setattr(self, "_" + name, np.empty(self.vars_capacity))
        views = {name: getattr(self, "_" + name)[:n_rows] for name in self.names_rows}
        views.update({name: getattr(self, "_" + name)[:n_vars] for name in self.names_vars})
        return views


def _cone_data(qp):
    exact = getattr(qp, "cone", "polyhedral") == "exact"
    contacts = qp.row_start.shape[0] - 1
    mu = qp.mu if (exact and qp.mu is not None) else np.zeros(contacts)
    return exact, np.ascontiguousarray(mu[:contacts], dtype=np.float64)


def residual_scale_omega(qp, out) -> float:
    """omega = 1 / max_i (A A^T)_ii: the natural map's step, so its residual is a velocity."""
    kernels.row_norms_squared(qp.col_ptr, qp.row_index, qp.values, qp.n_rows, out)
    top = float(out[: qp.n_rows].max(initial=0.0))
    return 1.0 / top if top > 0.0 else 1.0


def _largest(v: np.ndarray) -> float:
    """|v|_inf (0 for an empty v)."""
    return float(kernels.largest_magnitude(np.ascontiguousarray(v, dtype=float)))


def contact_residuals(qp, x: np.ndarray, impulse: np.ndarray) -> dict:
    """One measure for every solver's (x, gamma) on a ContactQP (infinity norms, m/s):
    natural_map: max_c |(gamma - P_K(gamma - omega (A x - l)))_c| / omega;
    stationarity: |x + q - A^T gamma|; cone: how far A x - l is outside K*;
    relative: natural_map / v_ref (the quantity DualSolver compares with its tolerance)."""
    exact, mu = _cone_data(qp)
    work = np.empty(max(qp.n_rows, 1))
    omega = residual_scale_omega(qp, work)
    g = np.empty(qp.n_rows)
    kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, np.asarray(x, float), qp.lower, g)
    gamma = np.ascontiguousarray(impulse, dtype=float)
    natural = kernels.natural_map_residual(gamma, g, omega, qp.row_start, mu, exact, False,
                                           work)
    x_of_gamma = np.empty(qp.n_vars)
    kernels.transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, gamma, qp.q,
                                  x_of_gamma)
    v_ref = reference_velocity(qp)
    return dict(natural_map=float(natural),
                stationarity=_largest(x - x_of_gamma),
                cone=float(kernels.cone_violation(g, qp.row_start, mu, exact)),
                relative=float(natural / v_ref))


# the smallest natural-map residual a stopping test asks for, relative to |q|_inf /
# sqrt(omega) (the largest free momentum times the largest row norm: the size of the terms
# that cancel in a contact velocity A x - l). Where v_ref lies at the rounding level of those
# terms (two equal bodies moving together, a bound of 1e-14 m/s: v_ref = 2.8e-14 m/s for
# contact velocities made of terms of 75 m/s), tolerance x v_ref is below what double
# precision resolves, and the iteration would run to its cap on rounding noise.
ROUNDING_FLOOR = 1e-12


def stopping_threshold(tolerance: float, v_ref: float, omega: float, q_max: float) -> float:
    """The natural-map residual (m/s) a solve stops at: tolerance x v_ref, or the rounding
    floor ROUNDING_FLOOR x q_max / sqrt(omega) where that is larger (q_max = |q|_inf)."""
    return max(tolerance * v_ref, ROUNDING_FLOOR * q_max / np.sqrt(omega))


# A solve that met its threshold while its answer leaves the rows outside the cones by more
# than this times the threshold (times friction_tolerance / tolerance where the friction
# rows have their own) met it only by rounding: its multipliers grew along the ray of an
# infeasible problem until gamma - omega g rounded to gamma, and the natural map read 0
# (x >= 1 and -x >= 1: impulses of 1.8e16 after 320 iterations, the rows 1 m/s apart). A
# true answer leaves them within about the threshold.
ROUNDED_AWAY = 10.0


def rounded_away(settings: DualSettings, converged: bool, violation: float,
                 threshold: float) -> bool:
    """Whether a converged solve met its threshold only by rounding (ROUNDED_AWAY)."""
    allowed = ROUNDED_AWAY * threshold / np.sqrt(friction_weight(settings))
    return converged and violation > allowed


def diverged(relative: float, violation: float) -> str:
    """The status detail of a solve that rounded_away."""
    return (f"the impulses diverged: the residual rounded to {relative:.2e} with the rows "
            f"{violation:.2e} m/s outside the cones")


def reference_velocity(qp, work=None) -> float:
    """v_ref = max(|l|_inf, |A (-q)|_inf), or the QP's reference_speed where it has one."""
    if qp.reference_speed is not None:
        return float(qp.reference_speed)
    work = np.empty(qp.n_rows) if work is None else work
    zero = np.zeros(qp.n_rows)
    kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, -qp.q, zero, work)
    v_ref = max(_largest(qp.lower), _largest(work))
    return v_ref if v_ref > 0.0 else 1.0


def velocity_bound(qp, row_norms_squared) -> float:
    """|x| of no physical answer exceeds this: ten times what the free flight and the
    largest separation the bounds ask for, through the stiffest row, take (the radius within
    which a Farkas certificate must rule out every velocity before it is believed)."""
    positive = row_norms_squared[row_norms_squared > 0.0]
    weakest = float(np.sqrt(positive.min())) if positive.size else 1.0
    return 10.0 * (float(np.linalg.norm(qp.q)) + float(np.linalg.norm(qp.lower)) / weakest)


def farkas_certified(lower_dot: float, transposed: np.ndarray, impulse: np.ndarray,
                     blocks: np.ndarray, bound: float, threshold: float) -> bool:
    """Whether impulses in the cones blocks[c]:blocks[c + 1] (lower_dot = l.impulse,
    transposed = A^T impulse) prove the rows infeasible by more than the stopping threshold
    for every velocity up to `bound` (velocity_bound; _dual_kernels.farkas_proves, the
    interior point's certificate too)."""
    return bool(kernels.farkas_proves(lower_dot, float(np.linalg.norm(transposed)),
                                      kernels.block_norm_sum(impulse, blocks), bound,
                                      threshold))


def with_body_form(ops, blocks: ContactBlocks):
    """The block passes' operands with the body form of their (scaled) blocks in buffers of
    `blocks`, where every contact has 2 rows on bodies of 3 dofs (2D,
    _dual_block_kernels.body_layout), or 3 rows (body_layout) or m > 3 facet rows of eq. (16)
    (facet_layout) or m x R rolling facet rows (rolling_layout, with_rolling_form) on bodies
    of 6 whose blocks are spheres' (3D: then in the sphere form, sphere_layout); else ops
    unchanged (the column-index passes)."""
    rows, block, cols, block_start, col_start, row_start = ops[:6]
    contacts = row_start.shape[0] - 1
    pair = blocks.array("pair", 2 * contacts, np.int64).reshape(contacts, 2)
    if rows == 2:
        body = blocks.array("body", 12 * contacts)
        laid = block_kernels.body_layout(2, 3, cols, col_start, block, pair, body)
        return (*ops[:6], pair, body) if laid else ops
    if rows < 3:
        return ops
    body = blocks.array("body36", 36 * contacts)        # the 3 x 12 blocks, then their form
    if rows > 3:        # 3D polyhedral facets: the 3 x 12 blocks they are made of
        laid = block_kernels.facet_layout(rows, cols, col_start, block, pair, body)
        if not laid:
            return with_rolling_form(ops, blocks, pair, body)
    else:
        laid = block_kernels.body_layout(3, 6, cols, col_start, block, pair, body)
    sphere = blocks.array("body", 15 * contacts)
    if not (laid and block_kernels.sphere_layout(body, pair, sphere)):
        return ops
    return (*ops[:6], pair, sphere)


def with_rolling_form(ops, blocks: ContactBlocks, pair, body):
    """with_body_form for m x R rolling facet rows (effects/rolling.py): R is the first
    divisor R >= 3 of the rows (m = rows / R >= 3 too) for which every block is C B_c
    (_dual_block_kernels.rolling_layout), and then the blocks are spheres' (sphere_layout,
    rolling_form); else ops unchanged. The passes then read 17 numbers a contact instead of
    the block's m R x 12 (32 x 12 for the default 8 x 4)."""
    rows, block, cols, block_start, col_start, row_start = ops[:6]
    contacts = row_start.shape[0] - 1
    roll = blocks.array("roll", 24 * contacts)
    for rolling in range(3, rows // 3 + 1):
        if rows % rolling == 0 and block_kernels.rolling_layout(
                rows // rolling, rolling, cols, col_start, block, pair, body, roll):
            sphere = blocks.array("body", 17 * contacts + 1)
            if block_kernels.sphere_layout(body, pair, sphere) and \
                    block_kernels.rolling_form(roll, rolling, sphere):
                return (*ops[:6], pair, sphere)
            return ops
    return ops


def scale_warm_start(qp, gamma: np.ndarray, x: np.ndarray) -> float:
    """Replace a warm start gamma (with x = A^T gamma - q) by its best multiple s gamma, the
    minimiser of the dual objective 1/2 |s A^T gamma - q|^2 - s l.gamma over s >= 0 (K is a
    cone, so s gamma stays in it). Impulses carried over from a step with an impact (a bed
    landing on a rising floor) are several times what the next step needs: on issue 11's
    shaken bed s = 0.24, and Gauss-Seidel from the scaled start needs 109 sweeps instead of
    396 (155 from zero). At rest s is 1 to 1e-3. Both arrays change in place; returns s."""
    return kernels.warm_start_scale(qp.q, x, qp.lower, gamma)


def farkas_rays(w, gamma):
    """The rays a missed attempt offers as Farkas certificates (DualSolver._farkas_test
    projects each on the cones), in w["candidate"], scratch once the attempt is over: APGD's last
    extrapolated point y less the best iterate gamma (on a bed whose few jammed contacts are
    infeasible the bed's own loads, which both carry, cancel: on a tapped bed's step 0.033
    against 0.117 of |A^T ray|), then y itself (impulses grown until the natural map
    rounded, where y - gamma is rounding)."""
    ray = w["candidate"]
    np.subtract(w["y"], gamma, out=ray)
    yield ray
    ray[:] = w["y"]
    yield ray


class DualSolver:
    """APGD on the dual of eq. (16) or eq. (18), warm-started from the impulses the stepper
    maps over by persistent contact id. `Simulation(model, state, h, solver=DualSolver())`."""

    name = "dual"
    cones = ("polyhedral", "exact")

    def __init__(self, settings: DualSettings | None = None, **overrides):
        self.settings = settings or DualSettings(**overrides)
        check_threads(self.settings.threads)
        friction_weight(self.settings)   # a bad friction_tolerance refused here, not mid-run
        self._workspace = _Workspace()
        self._blocks = ContactBlocks()
        self._lipschitz = {}        # per operator form: the estimate carried between solves
        self.last_lipschitz = None

    def reset(self) -> None:
        """Forget the Lipschitz estimate carried between solves (Simulation.reset_solver)."""
        self._lipschitz = {}

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray) -> SolveResult:
        if qp.n_rows == 0:
            return free_flight(qp)
        exact, mu = _cone_data(qp)
        gamma = np.array(warm_impulse, dtype=float, copy=True)
        if gamma.shape[0] != qp.n_rows or not np.all(np.isfinite(gamma)):
            gamma = np.zeros(qp.n_rows)
        kernels.project(gamma, gamma, qp.row_start, mu, exact)
        w = self._workspace.get(qp.n_rows, qp.n_vars)
        if exact and self.settings.blocks:
            return self._solve_blocks(qp, mu, gamma, w, self.settings.precondition)
        sizes = np.diff(qp.row_start)
        if self.settings.blocks and (sizes.max(initial=0) <= 3 or np.all(sizes == sizes[0])):
            # polyhedral rows of at most three facets per contact (2D's two), or the same
            # number for every contact (3D's m facets: on the 3 x 12 blocks they are made of,
            # _dual_block_kernels.facet_layout): the block passes with each row kept >= 0,
            # unscaled (the CSC iteration's iterates; a row scaling of the polyhedral rows
            # failed the 1000:1 mass-ratio bed: docs/solvers.md, "2D polyhedral rows on the
            # blocks")
            orthant = np.full(mu.shape[0], block_kernels.ORTHANT)
            return self._solve_blocks(qp, orthant, gamma, w, False)
        return self._solve_csc(qp, exact, mu, gamma, w)

    def _attempts(self, form, run, estimate, infeasible):
        """The failure policy: run(budget, lipschitz) with the carried Lipschitz estimate,
        then once more with retry_factor x the budget from a fresh power estimate, unless
        infeasible() proves after the first that no velocity satisfies the rows. Returns
        (iterations, residual, converged, proved infeasible)."""
        s = self.settings
        iterations = 0
        proved = False
        for budget, lipschitz in ((s.max_iterations, self._lipschitz.get(form)),
                                  (s.max_iterations * s.retry_factor, None)):
            if lipschitz is None:
                lipschitz = estimate()
            done, residual, lipschitz, converged = run(budget, lipschitz)
            iterations += done
            self._lipschitz[form] = lipschitz
            if converged:
                break
            proved = infeasible()
            if proved:
                break
        self.last_lipschitz = self._lipschitz[form]
        return iterations, residual, converged, proved

    def _solve_csc(self, qp, exact, mu, gamma, w):
        s = self.settings
        omega = residual_scale_omega(qp, w["work"])
        v_ref = reference_velocity(qp, w["work"])
        threshold = stopping_threshold(s.tolerance, v_ref, omega, _largest(qp.q))
        kernels.transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, gamma, qp.q, w["x"])
        scale_warm_start(qp, gamma, w["x"])

        def estimate():
            return kernels.power_lipschitz(True, qp.col_ptr, qp.row_index, qp.values,
                                           qp.n_rows, qp.n_vars, s.power_iterations,
                                           w["work"], w["work2"], w["x_c"])

        def run(budget, lipschitz):
            return kernels.apgd(
                True, qp.col_ptr, qp.row_index, qp.values, qp.q, qp.lower, qp.row_start, mu,
                exact, gamma, lipschitz, omega, False, threshold, budget,
                *self._loop(w), friction_weight(s))

        def transpose(ray, out):
            kernels.transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, ray,
                                          np.zeros(qp.n_vars), out)

        infeasible = self._farkas_test(qp, w, gamma, mu, exact, qp.lower, None, transpose,
                                       threshold)
        iterations, residual, converged, proved = self._attempts("csc", run, estimate,
                                                                 infeasible)
        violation = kernels.cone_violation(w["g"], qp.row_start, mu, exact)
        converged, proved, rounded = self._judged(converged, proved, violation, threshold,
                                                  infeasible)
        return self._result(w["x"], gamma, iterations, converged, proved, rounded,
                            residual / v_ref, violation)

    @staticmethod
    def _loop(w):
        return (w["x"], w["x_old"], w["x_y"], w["g"], w["g_old"], w["g_y"], w["gamma_old"],
                w["y"], w["candidate"], w["x_c"], w["g_c"], w["best"], w["work"])

    def _solve_blocks(self, qp, mu, gamma, w, precondition):
        """The exact cone (or, mu = ORTHANT, polyhedral rows) on the contacts' dense blocks
        (_dual_block_kernels.py); preconditioned: APGD on y = D^-1 gamma with each block's
        rows scaled by D_c and the cone widened to mu'. Same stopping rule as the CSC path."""
        s = self.settings
        contacts = qp.row_start.shape[0] - 1
        threads = s.threads if contacts >= PARALLEL_MIN_CONTACTS else 1
        partial = self._blocks.array("partial", threads * qp.n_vars).reshape(threads, qp.n_vars)
        solve = (qp, mu, gamma, w, threads, partial, precondition)
        if threads == 1:    # the serial kernels: numba's threads stay as they are, unstarted
            return self._solve_blocks_on(*solve)
        with numba_threads(threads):
            return self._solve_blocks_on(*solve)

    def _gathered_operands(self, qp, mu, w, precondition):
        """(ops, omega, v_ref, scale, inverse, lower, cone mu) from the blocks gathered out of
        the CSC (qp/blocks.py), scaled when preconditioned, then in their body or sphere form
        where they have one (with_body_form)."""
        b = self._blocks.gather(qp, True, mu, gram=precondition)     # W_c: cone_scaling's
        sizes = np.diff(qp.row_start)
        rows = int(sizes[0]) if np.all(sizes == sizes[0]) else block_kernels.MIXED
        ops = (rows, b["block"], b["cols"], b["block_start"], b["col_start"], qp.row_start,
               *block_kernels.NO_BODIES)
        omega = residual_scale_omega(qp, w["work"])
        v_ref = reference_velocity(qp, w["work"])
        scale = self._blocks.array("scale", qp.n_rows)
        inverse = self._blocks.array("inverse", qp.n_rows)
        if precondition:
            lower = self._blocks.array("lower", qp.n_rows)
            cone_mu = self._blocks.array("mu", mu.shape[0])
            block_kernels.cone_scaling(b["w"], b["w_start"], qp.row_start, mu, scale, cone_mu)
            block_kernels.scale_rows(b["block"], b["block_start"], qp.row_start, scale,
                                     qp.lower, lower, inverse)
        else:
            scale[:] = 1.0
            inverse[:] = 1.0
            lower, cone_mu = qp.lower, mu
        return with_body_form(ops, self._blocks), omega, v_ref, scale, inverse, lower, cone_mu

    def _sphere_operands(self, qp, mu, precondition):
        """The same from the sphere form the assembler made (ContactQP.spheres): no gather,
        no CSC pass (_dual_block_kernels.sphere_operands)."""
        pair, form = qp.spheres
        # a bed past the cache reads its form in single precision (block_kernels.FAR_DTYPE)
        far = block_kernels.past_cache(pair)
        scaled = self._blocks.array("body_far" if far else "body", form.shape[0],
                                    block_kernels.FAR_DTYPE if far else np.float64)
        scale = self._blocks.array("scale", qp.n_rows)
        inverse = self._blocks.array("inverse", qp.n_rows)
        lower = self._blocks.array("lower", qp.n_rows)
        cone_mu = self._blocks.array("mu", mu.shape[0])
        largest, free = block_kernels.sphere_operands(form, pair, qp.row_start, mu, qp.q,
                                                      qp.lower, precondition, scaled, scale,
                                                      inverse, lower, cone_mu)
        omega = 1.0 / largest if largest > 0.0 else 1.0
        v_ref = max(free, _largest(qp.lower)) if qp.reference_speed is None \
            else float(qp.reference_speed)
        ops = (3, *_NO_BLOCKS, qp.row_start, pair, scaled)
        return ops, omega, (v_ref if v_ref > 0.0 else 1.0), scale, inverse, lower, cone_mu

    def _solve_blocks_on(self, qp, mu, gamma, w, threads, partial, precondition):
        s = self.settings
        cone = not np.any(mu == block_kernels.ORTHANT)
        if cone and qp.spheres is not None:
            operands = self._sphere_operands(qp, mu, precondition)
        else:
            operands = self._gathered_operands(qp, mu, w, precondition)
        ops, omega, v_ref, scale, inverse, lower, cone_mu = operands
        threshold = stopping_threshold(s.tolerance, v_ref, omega, _largest(qp.q))
        if precondition:
            gamma /= scale
            form = "blocks, preconditioned"
        else:
            form = "blocks" if cone else "blocks, polyhedral"
        kernels_ = block_kernels.kernels(ops, threads)
        # (D B)^T (D^-1 gamma) = B^T gamma and (D l).(D^-1 gamma) = l.gamma: the warm start's
        # best multiple (scale_warm_start) is the same in the scaled variables
        kernels_.transpose_times_minus(*ops, gamma, qp.q, w["x"], partial)
        kernels.warm_start_scale(qp.q, w["x"], lower, gamma)

        def estimate():
            return kernels_.power_lipschitz(*ops, s.power_iterations, w["work"], w["work2"],
                                            w["x_c"], partial)

        def run(budget, lipschitz):
            return kernels_.apgd(*ops, qp.q, lower, cone_mu, mu, scale, inverse, omega,
                                 friction_weight(s), gamma, lipschitz, threshold, budget,
                                 precondition,
                                 w["x"], w["x_c"], w["g"], w["g_y"], w["g_c"], w["y"],
                                 w["candidate"], w["best"], partial)

        def transpose(ray, out):
            kernels_.transpose_times_minus(*ops, ray, np.zeros(qp.n_vars), out, partial)

        # in the scaled variables: l.gamma = (D l).(D^-1 gamma), A^T gamma = (D A)^T D^-1 gamma
        infeasible = self._farkas_test(qp, w, gamma, cone_mu, cone, lower, scale, transpose,
                                       threshold)
        iterations, residual, converged, proved = self._attempts(form, run, estimate,
                                                                 infeasible)
        w["g"] *= inverse             # the contact velocities A x - l of the answer
        violation = kernels.cone_violation(w["g"], qp.row_start, mu, cone)
        # (before gamma leaves the scaled variables infeasible() works in)
        converged, proved, rounded = self._judged(converged, proved, violation, threshold,
                                                  infeasible)
        gamma *= scale
        return self._result(w["x"], gamma, iterations, converged, proved, rounded,
                            residual / v_ref, violation)

    @staticmethod
    def _farkas_test(qp, w, gamma, mu, exact, lower, scale, transpose, threshold):
        """infeasible() for _attempts: whether one of farkas_rays, projected on the
        iteration's cones (mu, exact) and with transpose(ray, out) its A^T, proves the rows
        infeasible (farkas_certified); lower and scale (None: 1) as the iteration has
        them."""
        def infeasible():
            # a contact's rows are one cone (exact), else each row its own
            blocks = qp.row_start if exact else np.arange(qp.n_rows + 1)
            kernels.row_norms_squared(qp.col_ptr, qp.row_index, qp.values, qp.n_rows,
                                      w["work"])
            bound = velocity_bound(qp, w["work"])
            for ray in farkas_rays(w, gamma):
                kernels.project(ray, ray, qp.row_start, mu, exact)
                transpose(ray, w["x_c"])
                impulse = ray if scale is None else ray * scale
                if farkas_certified(kernels.dot(lower, ray), w["x_c"], impulse, blocks, bound,
                                    threshold):
                    return True
            return False
        return infeasible

    def _judged(self, converged, proved, violation, threshold, infeasible):
        """(converged, proved infeasible, rounded): a converged solve whose answer leaves the
        rows outside the cones by more than ROUNDED_AWAY allows met its threshold only by
        rounding, is not converged, and infeasible() decides whether it proved the rows
        infeasible instead."""
        rounded = rounded_away(self.settings, converged, violation, threshold)
        if rounded:
            converged, proved = False, infeasible()
        return converged, proved, rounded

    def _result(self, x, gamma, iterations, converged, proved, rounded, relative, violation):
        """The SolveResult: solved, proved infeasible, diverged (rounded: _judged), or short
        of the tolerance."""
        s = self.settings
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(gamma))):
            status, detail = SolveStatus.FAILED, "non-finite iterate"
        elif converged:
            status, detail = SolveStatus.SOLVED, ""
        elif proved:
            status = SolveStatus.INFEASIBLE
            detail = (f"Farkas certificate after {iterations} iterations: impulses in the "
                      f"cones that do no work on the bodies but would on the bounds")
        elif rounded:
            status, detail = SolveStatus.MAX_ITERATIONS, diverged(relative, violation)
        else:
            status = SolveStatus.MAX_ITERATIONS
            detail = f"relative residual {relative:.2e} > {s.tolerance:.2g}"
        return SolveResult(x=x.copy(), impulse=gamma, iterations=int(iterations),
                           status=status, residual=float(relative), violation=float(violation),
                           detail=detail)
