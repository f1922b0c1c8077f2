"""Shared helpers of the solver tests: contact problems captured from real steps."""
import copy


import granular
from granular.integrate import Simulation


class Capture:
    """A solver wrapper that keeps a copy of the last QP and warm start it was given."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.cones = inner.cones
        self.qp = None

    def reset(self):
        self.inner.reset()

    def solve(self, qp, warm_x, warm_impulse):
        self.qp = copy.deepcopy(qp)
        self.warm_x = warm_x.copy()
        self.warm_impulse = warm_impulse.copy()
        return self.inner.solve(qp, warm_x, warm_impulse)


def captured_qp(dim, cone="polyhedral", n=60, steps=4, facets=8, friction=0.5, solver=None,
                rolling=0.0):
    """The QP (and warm start) of step `steps` of a settling pile of n bodies; rolling: every
    pair's rolling friction mu_r [m] (effects/rolling.py's rows, polyhedral)."""
    from granular.qp import DualSolver
    model, state = granular.settled_pile(dim, n, friction=friction).build()
    model.rolling_friction[...] = rolling
    inner = solver or (DualSolver(tolerance=1e-9) if cone == "exact" else None)
    capture = Capture(inner or granular.OSQPSolver())
    sim = Simulation(model, state, step_size=1e-3, cone_facets=facets, solver=capture,
                     cone=cone)
    sim.run(steps)
    assert capture.qp.n_rows > 0
    return capture.qp, capture.warm_x, capture.warm_impulse, sim


def objective(qp, x):
    return 0.5 * float(x @ x) + float(qp.q @ x)
