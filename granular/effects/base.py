"""The Effect protocol: what one physical ingredient may contribute to a step.

An effect subclasses `Effect` and overrides only the hooks it needs; the stepper calls a hook
only on the effects that override it (an effect without rows of its own never sees the
assembly). Every effect is built the same way, `Effect(model, settings)` with the scene's
Model and the stepper's StepSettings, and reads the step under way from a StepContext, so no
effect keeps a reference to the live State.

The hooks, in the order a step calls them (docs/design.md, "the flow of a step"):
  extra_contacts(ctx, contacts) -> contacts   more contacts (rotating drums); may replace
                                              ctx.wall_velocity by a longer table
  body_forces(ctx, force)                     body forces into the generalized force f of
                                              eq. (17) (gravity first, then drag, which sees it)
  contact_forces(ctx, contacts, force)        forces of this step's contacts (cohesion)
  rows()                                      the row family of the QP (qp/_kernels.py;
                                              rolling resistance), asked once, when the
                                              stepper is built; at most one effect has one
  bounds(ctx, qp, contacts, v_free)           bounds after assembly (restitution)
  after_solve(ctx, qp, result, solve) -> result
                                              may solve again with `solve` (the step's
                                              solver, fallback included) and returns the
                                              step's result (restitution's expansion and
                                              correction stages)
  after_step(ctx, result)                     the solved step (its SolveResult), before the
                                              next one
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HOOKS = ("extra_contacts", "body_forces", "contact_forces", "rows", "bounds", "after_solve",
         "after_step")


@dataclass
class StepContext:
    """The step under way, as the effects see it (rebuilt by the stepper every step)."""

    t: float                    # time at the start of the step [s]
    step_size: float            # h [s]
    state: object               # the State at t (positions, velocities): read, never kept
    reach: float                # the largest eps-active reach of this step's contacts [m]
    wall_velocity: np.ndarray   # (W', dim) velocity of each wall row over the step [m/s]


class Effect:
    """Base of every effect: each hook does nothing until an effect overrides it."""

    name = ""   # the key of the effect in Simulation.effects

    @staticmethod
    def wanted(model) -> bool:
        """Whether the model calls for this effect (an effect that is off is never built)."""
        raise NotImplementedError

    def __init__(self, model, settings):
        self.model = model

    def extra_contacts(self, ctx: StepContext, contacts):
        return contacts

    def body_forces(self, ctx: StepContext, force: np.ndarray) -> None:
        pass

    def contact_forces(self, ctx: StepContext, contacts, force: np.ndarray) -> None:
        pass

    def rows(self):
        return None

    def bounds(self, ctx: StepContext, qp, contacts, v_free: np.ndarray) -> None:
        pass

    def after_solve(self, ctx: StepContext, qp, result, solve):
        return result

    def after_step(self, ctx: StepContext, result) -> None:
        pass

    @classmethod
    def overrides(cls, hook: str) -> bool:
        return getattr(cls, hook) is not getattr(Effect, hook)
