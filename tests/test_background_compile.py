"""A cold numba cache: the first step does not wait for the fused kernel, a child process compiles it.

Two fresh interpreters share one empty cache directory: the first steps on the
call-by-call path while its child (started at the second step, once the
call-by-call kernels are cached) compiles ``move_refresh`` into the cache, then
takes the fused path; the second finds the kernel cached and takes the
fused path from its first step. Both end in the same state, bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EPISODE = """
import json
import numpy as np
import swarm_env
assert swarm_env.__file__.startswith({root!r}), swarm_env.__file__
from swarm_env.engine import core as C
kernel = C._FUSED[False]
env = swarm_env.parallel_env(scenario="small-sphere", n_agents=12, coverage_samples=500,
                             terminate_on_cover=False)
env.reset(seed=3)
rng = np.random.default_rng(0)
fused = []
for step in range(30):
    a = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
    env.step(dict(zip(env.agents, a)))
    fused.append(bool(kernel._ok))
    if step == 0:
        fused.append(kernel._child is None)
    if step == 1 and kernel._child is not None:
        fused.append(kernel._child.wait(timeout=600))
core = env.unwrapped.core
print(json.dumps({{"fused": fused, "pos": core.world.pos.tolist(), "coverage": core.coverage.fraction,
                  "hops": core.hops_leader.tolist()}}))
"""


def _episode(cache_dir: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir), "PYTHONPATH": str(ROOT)}
    env.pop("SWARM_ENV_BACKGROUND_COMPILE", None)  # (conftest turns it off for the other tests)
    res = subprocess.run([sys.executable, "-c", EPISODE.format(root=str(ROOT))], capture_output=True,
                         text=True, cwd=ROOT, env=env, timeout=900)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_cold_cache_steps_at_once_while_a_child_compiles_the_fused_step(tmp_path):
    cold = _episode(tmp_path)
    # Steps 1 and 2 on the call-by-call path (the kernel not compiled anywhere), no child
    # during the first (it compiles the call-by-call kernels), the child started at the
    # second exits 0, and every later step takes the fused kernel it cached.
    assert cold["fused"][:4] == [False, True, False, 0]
    assert all(cold["fused"][4:])
    assert list(tmp_path.rglob("step.move_refresh-*.nbi"))
    warm = _episode(tmp_path)
    assert all(warm["fused"])
    assert len(warm["fused"]) == 31  # no child started
    for key in ("pos", "coverage", "hops"):
        assert warm[key] == cold[key]
