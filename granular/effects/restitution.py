"""Poisson-type restitution in the time stepping (the paper's "partially elastic collisions").

A contact whose pair has restitution e > 0 (Scene materials, pair rule min(e_a, e_b)) and
that approaches faster than the model's `bounce_speed` impacts in the step where its rows
first act on it (effects/_kernels.py, impact_bounds). Its step is solved in three stages
(Anitescu & Potra 1997), each a QP of the step's kind through the Solver protocol:

1. compression: the step's QP with the impacting contacts' normal bounds raised to
   max(-Phi/h, 0): the impact stops their approach, wherever in the step they arrive;
2. expansion: each impacting contact gets e times its compression impulse, normal part and
   the friction that keeps acting with it (kernels.expansion_multipliers): applied as an
   impulse, not a bound, so no set of contacts can make it contradictory;
3. correction: the step's plain QP (bounds -Phi/h) from the expanded velocity, so the
   expansion pushes no body into another; skipped when the expanded velocity already
   satisfies every row. It is solved to the compression QP's reference speed
   (ContactQP.reference_speed): its own free motion is the expansion's kick, whose contact
   velocities (33 m/s at a tap's start on a 2000-sphere bed at e = 0.5, mu = 1) made the
   relative tolerance accept a floor 0.15 m/s inside the spheres, 0.6 mm of overlap in that
   step, 19 % of a radius, and the next step infeasible: the run stopped at t = 1.7 s.

Every stage is feasible whenever the paper's inelastic scheme is (v = 0 satisfies stages 1
and 3 for non-penetrating contacts; stage 2 has no constraint), which bounds of the Newton
form "leave at e times the approach speed" are not: a body between two others, or a chain
against a wall, can be asked to leave both ways at once. Properties (tests/test_effects.py,
tests/test_impacts.py):
- a ball dropped on a floor rebounds with ratio e, at every arrival phase within the step,
  with and without friction (sticking impacts: the slip stays stopped);
- a sliding impact under the Coulomb fixed point gets mu (1 + e) times the normal approach in
  tangential impulse, rigid-body theory's value (effects/coulomb.py);
- kinetic energy never increases with e <= 1: stage 1 and 3 are projections in the kinetic
  metric onto sets holding 0, stage 2 lies between the compression and its reflection;
- simultaneous impacts: a touching chain reacts as one cluster in stage 1 -- three touching
  equal balls, the first hitting at speed a with e = 1, leave at (-a/3, 2a/3, 2a/3), not
  (0, 0, a): momentum and energy are conserved, but the wave does not travel ball to ball.
  With gaps of more than h a between the balls the impacts fall into different steps and
  the cradle behaves as in the experiment (0, 0, a).
"""
import dataclasses

import numpy as np

from ..qp import _dual_kernels
from ..qp.dual_solver import reference_velocity
from ..qp.solver import SolveStatus
from . import _kernels
from .base import Effect
from .pairs import PairValues


class Restitution(Effect):
    name = "restitution"

    @staticmethod
    def wanted(model) -> bool:
        return bool(np.any(model.restitution > 0.0)) and model.body_count > 0

    def __init__(self, model, settings):
        super().__init__(model, settings)
        self.exact = settings.cone == "exact"
        self.recovery = settings.recovery
        # the relaxed cone's friction rows act from Phi <= h (a + mu |s|); Coulomb's with the
        # normal row (Phi <= h a)
        self.coulomb = settings.friction_model == "coulomb"
        self.restitution = PairValues(model, "restitution")
        self.e = np.zeros(0)  # this step's e per contact (restitution.of)
        self.approach = np.zeros(64)
        self.impacting = np.zeros(64, np.int64)
        self.expanding = np.zeros(64, np.int64)
        self.raised = np.zeros(64)
        self.share = np.zeros(64)
        self.root = np.zeros(max(model.body_count, 1), np.int64)
        self.bounced = 0     # contacts that impacted in the last step
        self.corrections = 0  # steps whose expansion needed the correction solve

    def _grow(self, count):
        if self.approach.shape[0] < count:
            self.approach = np.zeros(2 * count)
            self.impacting = np.zeros(2 * count, np.int64)
            self.expanding = np.zeros(2 * count, np.int64)
            self.raised = np.zeros(2 * count)
            self.share = np.zeros(2 * count)

    def bounds(self, ctx, qp, contacts, v_free) -> None:
        """Stage 1: mark this step's impacting contacts and raise their normal bounds to
        max(-Phi/h, 0) (after QPAssembler.assemble; v_free is M^-1 (M v + h f))."""
        c = contacts.count
        self._grow(c)
        e = self.e = self.restitution.of(contacts)
        v = v_free.reshape(self.model.body_count, -1)
        self._contacts = contacts
        self.bounced = _kernels.impact_bounds(
            contacts.body_a, contacts.body_b, contacts.wall, contacts.gap, contacts.normal,
            contacts.mu, e, self.model.radius, v, ctx.wall_velocity, ctx.step_size,
            self.model.bounce_speed,
            self.recovery, 0.0 if self.coulomb else 1.0, qp.row_start, self.exact,
            qp.lower, self.approach[:c], self.impacting[:c], self.raised[:c])

    def after_solve(self, ctx, qp, result, solve):
        """Stages 2 and 3 after the compression solve `result`; `solve(qp, warm_x,
        warm_impulse)` is the step's solver. Returns the step's result: the final velocity,
        the sum of the three stages' impulses."""
        if self.bounced == 0 or not result.solved:
            return result
        c = qp.row_start.shape[0] - 1
        plain = qp.lower.copy()
        _kernels.shift_bounds(qp.lower, qp.row_start, self.raised[:c], self.exact, plain)
        x1 = np.array(result.x)
        after = np.empty(qp.n_rows)
        _dual_kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, x1, plain, after)
        share, expanding = self.share[:c], self.expanding[:c]
        _kernels.impact_clusters(self._contacts.body_a, self._contacts.body_b, qp.row_start,
                                 self.impacting[:c], result.impulse, self.exact,
                                 self.model.body_count, self.root, expanding)
        _kernels.expansion_coefficients(qp.row_start, self.e, expanding,
                                        self.approach[:c], self.raised[:c], after, self.exact,
                                        share)
        # a first expansion with all of that impulse's friction, to see where the slip goes
        full_gamma = result.impulse * np.repeat(share, np.diff(qp.row_start))
        full = self._row_values(qp, x1, full_gamma, plain)
        expansion = np.empty(qp.n_rows)
        if _kernels.expansion_multipliers(qp.row_start, share, result.impulse, after, full,
                                          self.exact, expansion) == 0:
            return result
        x = self._expanded(qp, x1, expansion)
        impulse = result.impulse + expansion
        correction_qp = dataclasses.replace(qp, q=-x, lower=plain, same_pattern=True,
                                            reference_speed=reference_velocity(qp))
        g = np.empty(qp.n_rows)
        _dual_kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, x, plain, g)
        if self._violation(g, qp, result) <= max(result.violation, 1e-9):
            result.x, result.impulse = x, impulse
            return result
        self.corrections += 1
        correction = solve(correction_qp, x, np.zeros(qp.n_rows))
        correction.impulse = impulse + correction.impulse
        correction.iterations += result.iterations
        if correction.status is SolveStatus.NO_CONTACTS:
            correction.status = SolveStatus.SOLVED
        return correction

    def _violation(self, g, qp, result) -> float:
        """How far the expanded velocity leaves the step's rows (m/s): under the Coulomb
        fixed point only the normal parts count (a sliding contact that separates needs no
        friction); under the relaxed cone the rows themselves."""
        if self.coulomb:
            return _kernels.normal_violation(g, qp.row_start, self.exact)
        contacts = qp.row_start.shape[0] - 1
        mu = np.ascontiguousarray(qp.mu[:contacts], float) if (self.exact and qp.mu is not None) \
            else np.zeros(contacts)
        return _dual_kernels.cone_violation(g, qp.row_start, mu, self.exact)

    @staticmethod
    def _expanded(qp, x, gamma):
        """x + A^T gamma (mass-scaled velocities)."""
        out = np.empty(qp.n_vars)
        _dual_kernels.transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, gamma, -x, out)
        return out

    def _row_values(self, qp, x, gamma, lower):
        """g = A (x + A^T gamma) - lower."""
        g = np.empty(qp.n_rows)
        _dual_kernels.times_minus(qp.col_ptr, qp.row_index, qp.values,
                                  self._expanded(qp, x, gamma), lower, g)
        return g
