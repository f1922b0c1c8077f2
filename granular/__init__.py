"""granular: nonsmooth granular dynamics by Anitescu's optimization-based time stepping."""
import hashlib
import os
import re
import shutil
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


def kernel_sources_digest(package: Path) -> str:
    """A digest of the package's kernel modules (its *_kernels.py files, the only ones with
    numba kernels, which import only from each other). numba checks a cached kernel against
    its own file alone, so a kernel calling a function or reading a constant of another
    kernel module would load stale from its cache once only that module changed (numba's
    documented cache limitation); each digest gets a cache directory of its own instead."""
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*_kernels.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


KEPT_KERNEL_CACHES = 4      # the most recently used digests' cache directories kept
_DIGEST_NAME = re.compile(r"[0-9a-f]{16}")


def prune_kernel_caches(base: Path, current: Path, keep: int = KEPT_KERNEL_CACHES) -> None:
    """Remove the digest directories under `base` past the `keep` most recently used (by
    their modification time, which each import of granular touches), so that every edit of a
    kernel module does not leave a full cache behind; `current` and other entries stay."""
    digests = [p for p in base.iterdir() if p.is_dir() and _DIGEST_NAME.fullmatch(p.name)
               and p != current]
    digests.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for stale in digests[keep - 1:]:
        shutil.rmtree(stale, ignore_errors=True)


def _kernel_cache_directory() -> Path:
    """This version's kernel cache: the user's cache directory / the kernels' digest."""
    base = _numba_cache_directory()
    directory = base / kernel_sources_digest(Path(__file__).parent)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        os.utime(directory)
        prune_kernel_caches(base, directory)
    except OSError:     # no cache directory to be had: numba meets that as before
        pass
    return directory


# before any kernel module is imported: numba picks a kernel's cache location when it is
# decorated; a NUMBA_CACHE_DIR the user set wins
if not os.environ.get("NUMBA_CACHE_DIR"):
    os.environ["NUMBA_CACHE_DIR"] = str(_kernel_cache_directory())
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
