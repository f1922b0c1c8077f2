"""Reproduction of Anitescu (2005), sec. 10.1: the QP scheme beside the LCP scheme on small
planar systems (a particle and a bar on a line), Tables 1 and 2, Figures 2-6."""
from .planar import (PlanarBody, PlanarSimulation, PlanarSystem, Plane, QPSolverError, bar,
                     point_mass)

__all__ = ["PlanarBody", "PlanarSimulation", "PlanarSystem", "Plane", "QPSolverError", "bar",
           "point_mass"]
