"""granular: nonsmooth granular dynamics by Anitescu's optimization-based time stepping."""
import os
import sys
from pathlib import Path


def _numba_cache_directory() -> Path:
    """The user's cache directory for numba's compiled kernels (XDG_CACHE_HOME or ~/.cache on
    Linux, ~/Library/Caches on macOS, %LOCALAPPDATA% on Windows). Never the installed package:
    pip does not track the files numba would write into its __pycache__ folders, so a later
    install would leave those folders behind as a namespace package shadowing the new one."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
        return base / "granular" / "Cache" / "numba"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "granular" / "numba"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "granular" / "numba"


# before any kernel module is imported: numba picks a kernel's cache location when it is
# decorated; a NUMBA_CACHE_DIR the user set wins
if not os.environ.get("NUMBA_CACHE_DIR"):
    os.environ["NUMBA_CACHE_DIR"] = str(_numba_cache_directory())
    if "numba" in sys.modules:      # imported before us: its config has already read the env
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]

# numba colours its error messages with colorama where that is installed, and colorama's
# exit handler then writes a terminal reset (ESC[0m) to stdout whenever stdout is a terminal:
# under mpiexec (OpenMPI hands each rank a pseudo-terminal) every run's printed directory
# gained one. Read when numba.core.errors is first imported; the user's setting wins.
os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")

from .scene import Scene, Material, lattice_pack, random_pack, settled_pile  # noqa: E402
from .model import Model, Walls  # noqa: E402
from .state import State  # noqa: E402
from .integrate import Simulation, StepSettings, StepStats, SimulationError  # noqa: E402
from .qp import OSQPSolver  # noqa: E402
from .qp.osqp_solver import OSQPSettings  # noqa: E402

__all__ = ["Scene", "Material", "lattice_pack", "random_pack", "settled_pile", "Model",
           "Walls", "State", "Simulation", "StepSettings", "StepStats", "SimulationError", "OSQPSolver",
           "OSQPSettings"]
__version__ = "0.1.0"
