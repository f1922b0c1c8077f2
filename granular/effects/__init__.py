"""Effects: one physical ingredient each, present only when the scene calls for it.

Each effect is an `Effect` (effects/base.py) that overrides the hooks it needs: body forces
into the generalized force of eq. (17), extra contacts, contact forces, its own row family,
bounds after assembly, and a look at the solved step. An effect that is off is not in the
simulation's list at all, so it costs nothing; `effects_for(model, settings)` decides which
are on. Friction (the facets of eq. 16) and moving walls are not effects: the cone is a
stepper setting and a wall's motion is part of its Walls.
"""
from .base import Effect, StepContext, HOOKS
from .gravity import Gravity
from .drag import Drag
from .restitution import Restitution
from .rolling import RollingResistance
from .cohesion import Cohesion
from .drum import RotatingDrums

# The order the stepper runs them in: drag sees the forces before it (gravity).
EFFECT_TYPES = (Gravity, RotatingDrums, Drag, Cohesion, RollingResistance, Restitution)


def effects_for(model, settings) -> dict:
    """The effects the model calls for, by name, each built from the model and the stepper's
    StepSettings."""
    return {kind.name: kind(model, settings) for kind in EFFECT_TYPES if kind.wanted(model)}


__all__ = ["Effect", "StepContext", "HOOKS", "Gravity", "Drag", "Restitution",
           "RollingResistance", "Cohesion", "RotatingDrums", "EFFECT_TYPES", "effects_for"]
