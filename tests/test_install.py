"""The installed package stays as pip wrote it: numba's cache goes to the user's cache
directory, so `pip install .`, a run, then `pip install -e .` in one environment works (a
__pycache__ of numba files left in site-packages/granular/ would shadow the editable install
as a namespace package)."""
import os
import subprocess
import sys
from pathlib import Path

import granular

PROBE = """
import sys
{before}
import granular.contact._kernels as kernels
import numba
print(numba.config.CACHE_DIR)
print(kernels.match_keys._cache._cache_path)
"""


def _probe(tmp_path, numba_cache_dir=None, numba_first=False):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env["HOME"] = str(tmp_path / "home")
    env["PYTHONPATH"] = str(Path(granular.__file__).parents[1])
    if numba_cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache_dir)
    code = PROBE.format(before="import numba" if numba_first else "")
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=300, check=True)
    return [Path(line) for line in result.stdout.split()]


def test_numba_caches_kernels_in_the_user_cache_directory(tmp_path):
    config_dir, kernel_dir = _probe(tmp_path)
    expected = tmp_path / "xdg" / "granular" / "numba"
    package = Path(granular.__file__).parent
    assert config_dir == expected
    assert kernel_dir.is_relative_to(expected)
    assert not kernel_dir.is_relative_to(package)


def test_numba_imported_before_granular_still_caches_outside_the_package(tmp_path):
    config_dir, kernel_dir = _probe(tmp_path, numba_first=True)
    assert kernel_dir.is_relative_to(tmp_path / "xdg" / "granular" / "numba")


def test_a_numba_cache_dir_the_user_set_wins(tmp_path):
    config_dir, kernel_dir = _probe(tmp_path, numba_cache_dir=tmp_path / "mine")
    assert config_dir == tmp_path / "mine"
    assert kernel_dir.is_relative_to(tmp_path / "mine")
