"""Effects: one physical ingredient each, present only when the scene calls for it.

An effect contributes a body force (`add_forces`, into the generalized force of eq. 17) and/or
data that shapes the constraint rows (friction: facets per contact; kinematic walls: the wall
velocity in the bounds). An effect that is off is not in the simulation's list at all, so it
costs nothing; `effects_for(model)` decides which are on.

Hooks the stepper calls, each only on the effects that have it (issue 7):
  add_contacts(t, position, eps, contacts, wall_velocity) -> (contacts, wall_velocity)
      more contacts with their own wall velocities (rotating drums);
  add_forces(t, force)                  body forces (gravity, then drag, which sees them);
  add_contact_forces(contacts, force)   forces of this step's contacts (cohesion);
  assembler(model, cone_facets, cone, max_recovery_speed)
      a QPAssembler with more rows per contact (rolling resistance);
  adjust_bounds(qp, contacts, v_free, wall_velocity, h)   bounds after assembly (restitution);
  after_solve(qp, result, solve) -> result
      may solve again with `solve` (the step's solver) and returns the step's result
      (restitution: the expansion and correction stages).
"""
import numpy as np

from .gravity import Gravity
from .friction import Friction
from .kinematic_walls import KinematicWalls
from .drag import Drag
from .restitution import Restitution
from .rolling import RollingResistance
from .cohesion import Cohesion
from .drum import RotatingDrums


def effects_for(model, cone_facets: int, state=None, step_size: float | None = None,
                cone: str = "polyhedral", max_recovery_speed: float | None = None,
                rolling_facets: int = 4, friction_model: str = "ccp") -> dict:
    """The effects the model calls for, by name (in the order the stepper runs them)."""
    effects = {}
    if Gravity.wanted(model):
        effects["gravity"] = Gravity(model)
    if Friction.wanted(model):
        effects["friction"] = Friction(model, cone_facets)
    if KinematicWalls.wanted(model):
        effects["kinematic_walls"] = KinematicWalls(model)
    if RotatingDrums.wanted(model):
        effects["drum"] = RotatingDrums(model)
    if Drag.wanted(model):
        if state is None or step_size is None:
            raise ValueError("drag needs the state and the step size")
        effects["drag"] = Drag(model, state, step_size)
    if Cohesion.wanted(model):
        effects["cohesion"] = Cohesion(model)
    if RollingResistance.wanted(model):
        effects["rolling"] = RollingResistance(model, rolling_facets)
    if Restitution.wanted(model):
        effects["restitution"] = Restitution(
            model, cone, np.inf if max_recovery_speed is None else max_recovery_speed,
            friction_model)
    return effects


__all__ = ["Gravity", "Friction", "KinematicWalls", "Drag", "Restitution",
           "RollingResistance", "Cohesion", "RotatingDrums", "effects_for"]
