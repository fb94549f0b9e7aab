"""The portable kernel tier (swarm_env/kernels/portable.py): kernels compiled for a baseline CPU,
loaded where the host's cache lacks them, and only where they fit.

One small kernel (``sensors_on``) is compiled for the platform's baseline CPU
into a scratch ``NUMBA_CACHE_DIR``, gathered into a tier with
:func:`~swarm_env.kernels.portable.collect`, then called in fresh interpreters
whose own cache is empty: loaded from the tier (a cache hit, nothing compiled,
nothing written to the host cache), or compiled where the tier must not be
used.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_env.kernels import portable

ROOT = Path(__file__).resolve().parents[1]
KERNELS = ROOT / "swarm_env" / "kernels"
# The kernel called in a fresh interpreter; prints its cache hits and misses.
CALL = """
import numpy as np
import swarm_env
assert swarm_env.__file__.startswith({root!r}), swarm_env.__file__
from swarm_env import _kernels as K
sensing = np.zeros(3, bool)
K.sensors_on(sensing, np.array([1.0, 0.0, 1.0]), np.array([True, True, False]))
assert sensing.tolist() == [True, False, False]
stats = K.sensors_on.stats
print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
"""

pytestmark = pytest.mark.skipif(platform.machine() not in portable.BASELINES,
                                reason="no baseline CPU is known for this platform")


def _run(env: dict) -> tuple[int, int]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    proc = subprocess.run([sys.executable, "-c", CALL.format(root=str(ROOT))], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    hits, misses = map(int, proc.stdout.split())
    return hits, misses


@pytest.fixture(scope="module")
def tier(tmp_path_factory) -> Path:
    """A tier holding ``sensors_on`` compiled for the baseline CPU, as ``portable.main`` builds one."""
    tmp = tmp_path_factory.mktemp("portable")
    cpu, requires = portable.BASELINES[platform.machine()]
    env = {"NUMBA_CPU_NAME": cpu, "NUMBA_CPU_FEATURES": "", "NUMBA_CACHE_DIR": str(tmp / "build"),
           "SWARM_ENV_PORTABLE_KERNELS": "0"}
    assert _run(env) == (0, 1)  # compiled (for the baseline) and cached
    magic = portable._magic_in({**os.environ, **env})
    assert magic[1] == cpu
    n = portable.collect(tmp / "build", KERNELS, tmp / "tier", magic, requires)
    assert n == 1
    return tmp / "tier"


def _host(tmp_path: Path, tier: Path, **extra: str) -> dict:
    return {"NUMBA_CACHE_DIR": str(tmp_path / "host"), "SWARM_ENV_PORTABLE_DIR": str(tier), **extra}


def test_a_kernel_the_host_cache_lacks_is_loaded_from_the_tier(tier, tmp_path):
    manifest = json.loads((tier / portable.MANIFEST).read_text())
    assert manifest["kernels"] == 1 and manifest["magic"][1] == portable.BASELINES[platform.machine()][0]
    assert _run(_host(tmp_path, tier)) == (1, 0)
    # Loaded, not compiled: nothing was saved to the host's cache.
    assert not list((tmp_path / "host").rglob("*.nbi"))


@pytest.mark.parametrize("case", ["switched-off", "cpu-chosen", "feature-missing", "other-numba",
                                  "no-tier"])
def test_the_tier_is_not_used_where_it_does_not_fit(case, tier, tmp_path):
    extra = {}
    if case == "switched-off":
        extra["SWARM_ENV_PORTABLE_KERNELS"] = "0"
    elif case == "cpu-chosen":
        from llvmlite import binding as ll

        extra["NUMBA_CPU_NAME"] = ll.get_host_cpu_name()  # the user's own target is compiled for
    elif case in ("feature-missing", "other-numba"):
        edited = tmp_path / "tier"
        edited.mkdir()
        for path in tier.iterdir():
            (edited / path.name).write_bytes(path.read_bytes())
        manifest = json.loads((edited / portable.MANIFEST).read_text())
        if case == "feature-missing":
            manifest["requires"].append("no-cpu-has-this")
        else:
            manifest["numba"] = "0.0"
        (edited / portable.MANIFEST).write_text(json.dumps(manifest))
        tier = edited
    else:
        tier = tmp_path / "absent"
    assert _run(_host(tmp_path, tier, **extra)) == (0, 1)


def test_collect_names_a_cache_without_the_kernels(tmp_path):
    with pytest.raises(FileNotFoundError, match="no compiled kernel"):
        portable.collect(tmp_path, KERNELS, tmp_path / "tier", ["t", "c", ""], ())


def test_build_cli_rejects_bad_jobs(capsys):
    assert portable.main(["--jobs", "0"]) == 2
    assert "--jobs=0 is invalid" in capsys.readouterr().err
