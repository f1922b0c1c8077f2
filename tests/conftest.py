import numpy as np
import pytest


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true", default=False,
                     help="run slow/hard tests at full size instead of the CI size")
    parser.addoption("--solver", default=None,
                     help="the solver of every Simulation built without one in the tests "
                          "marked hard (auto, osqp, dual, clarabel, gauss_seidel, "
                          "interior_point; default: the Simulation's own, OSQP)")
    parser.addoption("--tolerance", type=float, default=None,
                     help="with --solver: that solver's tolerance (default: its own)")


@pytest.fixture
def full_size(request) -> bool:
    return bool(request.config.getoption("--full"))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def hard_case_solver(request, monkeypatch):
    """`pytest -m hard --solver NAME`: the hard cases with another solver than OSQP."""
    name = request.config.getoption("--solver")
    tolerance = request.config.getoption("--tolerance")
    if name is None or request.node.get_closest_marker("hard") is None:
        return
    from granular import Simulation
    from granular.effects.rolling import RollingResistance
    from granular.qp import solver_by_name
    solver_by_name(name, dim=3)     # an unknown name fails here, before any test runs
    monkeypatch.setattr(Simulation, "default_solver", staticmethod(
        lambda model, settings: solver_by_name(name, tolerance, dim=model.dim,
                                               cone=settings.cone,
                                               step_size=settings.step_size,
                                               rolling=RollingResistance.wanted(model))))
