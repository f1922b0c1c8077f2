"""The installed package stays as pip wrote it: numba's cache goes to the user's cache
directory, so `pip install .`, a run, then `pip install -e .` in one environment works (a
__pycache__ of numba files left in site-packages/granular/ would shadow the editable install
as a namespace package). There each version of the kernel modules has a directory of its
own, since numba does not notice a change to another file than a kernel's own."""
import os
import time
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
    package = Path(granular.__file__).parent
    expected = tmp_path / "xdg" / "granular" / "numba" / granular.kernel_sources_digest(package)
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


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_the_kernel_cache_changes_with_any_kernel_module_and_only_with_them(tmp_path):
    # a kernel of qp/_kernels.py calling one of qp/_dual_kernels.py: numba would keep the
    # caller's cached code after an edit of the callee alone
    _write(tmp_path / "qp" / "_kernels.py", "def caller(): return callee()\n")
    _write(tmp_path / "qp" / "_dual_kernels.py", "def callee(): return 1\n")
    _write(tmp_path / "cli.py", "print('no kernels')\n")
    first = granular.kernel_sources_digest(tmp_path)
    _write(tmp_path / "cli.py", "print('still none')\n")
    assert granular.kernel_sources_digest(tmp_path) == first
    _write(tmp_path / "qp" / "_dual_kernels.py", "def callee(): return 2\n")
    second = granular.kernel_sources_digest(tmp_path)
    assert second != first
    (tmp_path / "qp" / "_dual_kernels.py").rename(tmp_path / "_dual_kernels.py")
    assert granular.kernel_sources_digest(tmp_path) != second    # the same file moved


def test_old_kernel_caches_are_pruned_past_the_most_recently_used(tmp_path):
    now = time.time()
    names = [f"{k:016x}" for k in range(granular.KEPT_KERNEL_CACHES + 2)]
    for age, name in enumerate(names):
        (tmp_path / name).mkdir()
        os.utime(tmp_path / name, (now - 60 * age, now - 60 * age))
    (tmp_path / "contact_0f68dcfe").mkdir()      # numba's own entries are left alone
    current = tmp_path / names[-1]                # in use, whatever its time says
    granular.prune_kernel_caches(tmp_path, current)
    kept = sorted(p.name for p in tmp_path.iterdir())
    newest = names[:granular.KEPT_KERNEL_CACHES - 1]
    assert kept == sorted(newest + [names[-1], "contact_0f68dcfe"])
