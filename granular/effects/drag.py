"""Fluid drag on the translational DOFs: linear F = -b v and quadratic F = -c |v| v per body
(Scene.set_drag: b = 6 pi eta R, Stokes; c = 1/2 rho_f C_d A). A body force in k of eq. (17).

Integrated exponentially, so any step is stable and free flight is exact for linear drag:
over a step the drag rate is lambda = (b + c |v_l|) / m, and with f the other body forces
(gravity; the effect runs after them) the free velocity is

    v* = v_l e^(-lambda h) + f / (m lambda) (1 - e^(-lambda h)),

which the drag contributes as the force m (v* - v_l) / h - f. Its fixed point is the exact
terminal velocity b v + c v^2 = |f| of both laws; quadratic decay is first order in h.
Angular velocities are not damped.
"""
import numpy as np

from .base import Effect


class Drag(Effect):
    name = "drag"

    @staticmethod
    def wanted(model) -> bool:
        return bool(np.any(model.drag_linear > 0.0) or np.any(model.drag_quadratic > 0.0))

    def body_forces(self, ctx, force: np.ndarray) -> None:
        model, h, dim = self.model, ctx.step_size, self.model.dim
        v = ctx.state.velocity
        speed = np.sqrt(np.einsum("ij,ij->i", v, v))
        rate = (model.drag_linear + model.drag_quadratic * speed) / model.mass
        f = force.reshape(-1, model.dof_per_body)[:, :dim]
        decay = np.exp(-rate * h)
        # (1 - e^(-lambda h)) / lambda, -> h as lambda -> 0
        lam_h = rate * h
        gain = np.where(lam_h > 1e-12, -np.expm1(-lam_h) / np.where(rate > 0, rate, 1.0), h)
        v_star = v * decay[:, None] + f / model.mass[:, None] * gain[:, None]
        f += model.mass[:, None] * (v_star - v) / h - f
