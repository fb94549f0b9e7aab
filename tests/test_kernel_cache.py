"""A corrupt numba cache file of a kernel: deleted with a warning, the kernel recompiled and cached again."""

from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# One small kernel, called in a fresh interpreter; prints the warnings it raised.
CALL = """
import warnings
import numpy as np
import swarm_env
assert swarm_env.__file__.startswith({root!r}), swarm_env.__file__
from swarm_env import _kernels as K
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    sensing = np.zeros(3, bool)
    K.sensors_on(sensing, np.array([1.0, 0.0, 1.0]), np.array([True, True, False]))
    assert sensing.tolist() == [True, False, False]
for w in caught:
    print(f"{{w.category.__name__}}: {{w.message}}")
"""


def _call(cache_dir: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir), "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", CALL.format(root=str(ROOT))], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=300)


def _files(cache_dir: Path, suffix: str) -> list[Path]:
    return sorted(cache_dir.rglob(f"dynamics.sensors_on-*{suffix}"))


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    """A numba cache directory holding the kernel, compiled and saved by a first start."""
    cache_dir = tmp_path_factory.mktemp("numba_cache")
    first = _call(cache_dir)
    assert first.returncode == 0, first.stderr
    assert "CorruptCacheWarning" not in first.stdout
    return cache_dir


@pytest.mark.parametrize("corrupt", ["data-garbage", "index-garbage", "index-empty"])
def test_corrupt_kernel_cache_is_deleted_recompiled_and_rewritten(corrupt, compiled, tmp_path):
    tmp_path = tmp_path / "cache"
    shutil.copytree(compiled, tmp_path)
    (index,), (data,) = _files(tmp_path, ".nbi"), _files(tmp_path, ".nbc")
    bad = data if corrupt == "data-garbage" else index
    bad.write_bytes(b"" if corrupt == "index-empty" else b"\x17garbage\x00" * 20)
    second = _call(tmp_path)
    # Without the repair: UnpicklingError / EOFError out of numba, exit 1.
    assert second.returncode == 0, second.stderr
    warned = [line for line in second.stdout.splitlines() if line.startswith("CorruptCacheWarning")]
    assert len(warned) == 1, second.stdout
    assert "kernel sensors_on is corrupt" in warned[0] and repr(str(bad)) in warned[0]
    # A fresh, readable cache, which the next start loads without a word.
    (index,), (data,) = _files(tmp_path, ".nbi"), _files(tmp_path, ".nbc")
    with open(index, "rb") as f:
        pickle.load(f)  # numba's version string, then the index proper
        pickle.loads(f.read())
    pickle.loads(data.read_bytes())
    if corrupt != "data-garbage":
        return
    third = _call(tmp_path)
    assert third.returncode == 0 and third.stdout == "", third.stdout + third.stderr
