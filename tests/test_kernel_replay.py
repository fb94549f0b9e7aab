"""Recorded kernel calls replay byte for byte (``benchmarks/bench_kernels.py`` at a small size).

Every kernel call of a few dozen env steps is recorded (arguments before and
after, results), then called again on copies of the recorded arguments: the
results and the arguments after the call must be the same bytes. That holds a
faster kernel to the exact results of the one it replaces, and catches a
kernel whose output depends on memory it never wrote.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_kernels  # noqa: E402


@pytest.mark.parametrize("regime, mode, skip", [("random", "split", 0), ("random", "engine", 0),
                                                ("paper", "split", 40), ("paper", "engine", 40)])
def test_recorded_kernel_calls_replay_byte_for_byte(tmp_path, regime, mode, skip):
    path = tmp_path / "rec.npz"
    n_calls = bench_kernels.record(regime, 24, 30, mode, path, skip=skip)
    rec = bench_kernels.Recording(path)
    names = {c[0] for c in rec.calls}
    assert n_calls == len(rec.calls) and rec.steps == 30
    if mode == "engine":
        assert "move_refresh" in names  # N = 24: the fused step (the ParallelEnv's)
    elif regime == "random":
        assert {"proximity_dense", "frontier_rows", "sense_in_shape", "coverage_update",
                "bfs_changed"} <= names
    times, problems = bench_kernels.replay(rec, repeats=1)
    assert problems == []
    assert len(times) == len(rec.calls) and all(len(t) == 1 for t in times)
    assert set(bench_kernels.phases(rec, times)) == names | {"total"}


def test_replay_reports_a_changed_result(tmp_path):
    path = tmp_path / "rec.npz"
    bench_kernels.record("random", 12, 3, "split", path)
    rec = bench_kernels.Recording(path)
    c = next(c for c, call in enumerate(rec.calls) if call[0] == "proximity_dense")
    name, before, after, out = rec.calls[c]
    idx = out[1].copy()
    idx.flat[0] += 1  # a closeAR list that the kernel does not produce
    rec.calls[c] = (name, before, after, (out[0], idx, *out[2:]))
    _, problems = bench_kernels.replay(rec, repeats=0)
    assert problems == [f"call {c} (proximity_dense): result[1]"]


def test_mismatches_compare_bytes_dtypes_and_scalar_types():
    a = np.array([0.0, 1.0])
    assert bench_kernels.mismatches((a, 1, 2.0), (a.copy(), 1, 2.0)) == []
    assert bench_kernels.mismatches((np.array([-0.0, 1.0]),), (a,)) == ["[0]"]
    assert bench_kernels.mismatches((a.astype(np.float32),), (a,)) == ["[0]"]
    assert bench_kernels.mismatches((1,), (True,)) == ["[0]"]
    assert bench_kernels.mismatches((a,), (a, a)) == ["structure"]


def test_byte_flags_read_as_bit_masks_in_order():
    # The closeAR scan reads 8 candidate flags (0/1 bytes) as one word: byte e must land in
    # bit e on this CPU, and the lowest set bit must name the first flagged candidate.
    from swarm_env.kernels import proximity

    rng = np.random.default_rng(0)
    flags = np.zeros(8 * 64, np.uint8)
    flags[:] = rng.random(flags.size) < 0.3
    words = flags.view(np.uint64)
    for w in range(words.size):
        bits = int(proximity._mask8(words, w))
        assert bits == sum(int(flags[8 * w + e]) << e for e in range(8))
        got = []
        b = np.uint64(bits)
        while b:
            c, b = proximity._pop_lowest(w, b)
            got.append(int(c))
        assert got == [8 * w + e for e in range(8) if flags[8 * w + e]]


HASWELL = ("+64bit,+avx,+avx2,+bmi,+bmi2,+cmov,+cx16,+f16c,+fma,+fsgsbase,+fxsr,+lzcnt,+mmx,"
           "+movbe,+pclmul,+popcnt,+rdrnd,+sahf,+sse,+sse2,+sse3,+sse4.1,+sse4.2,+ssse3,+xsave,"
           "+xsaveopt")
NEHALEM = "+64bit,+cmov,+cx16,+fxsr,+mmx,+popcnt,+sahf,+sse,+sse2,+sse3,+sse4.1,+sse4.2,+ssse3"
# Each CPU, its features, and the vector paths its kernels must then leave out.
CPUS = {"haswell": (HASWELL, "not _simd.HAS_COMPRESS and not _lanes.WIDE and _simd.HAS_PERMD"),
        "nehalem": (NEHALEM, "not (_simd.HAS_COMPRESS or _lanes.WIDE or _simd.HAS_PERMD)")}

# The grid search of a swarm of 700 ARs (the replay's 24 take the all-pairs pass), its
# results as a digest: the same on every CPU.
GRID = """
import hashlib
import numpy as np
from swarm_env.kernels.proximity import proximity_all, proximity_grid
def grid_digest():
    rng = np.random.default_rng(5)
    n, k = 700, 16
    pos = rng.uniform(0.0, 160.0, (n, 3))
    alive = np.flatnonzero(rng.random(n) < 0.95)
    h = hashlib.sha256()
    for search, size in ((proximity_grid, 16 * n), (proximity_all, n * n)):
        close = np.full((n, k), -1, np.int64)
        d2, nb = np.empty((n, k)), np.empty((n, k), bool)
        indptr, indices = np.zeros(n + 1, np.int32), np.zeros(size, np.int32)
        out = search(pos, alive, k, 1e4, 2500.0, 2500.0, close, d2, nb, indptr, indices)
        ind = indices if out is None else out
        for a in (close, d2, nb, indptr, ind[:indptr[-1]]):
            h.update(a.tobytes())
    return h.hexdigest()
"""


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 CPUs")
@pytest.mark.parametrize("cpu", list(CPUS))
def test_the_portable_kernels_replay_the_host_kernels_byte_for_byte(tmp_path, cpu):
    """Kernels compiled for another CPU give the host's results byte for byte: Haswell (AVX2,
    no AVX-512: the tier's CPU; the plain loops instead of the AVX-512 paths of
    ``kernels/_simd.py`` and ``kernels/_lanes.py``) and Nehalem (SSE4.2: the plain loops of
    every path, AVX2's ``pack_le8`` included)."""
    import os
    import subprocess

    from swarm_env.kernels import _simd

    features, absent = CPUS[cpu]
    path = tmp_path / "rec.npz"
    bench_kernels.record("random", 24, 20, "split", path)
    scope: dict = {}
    exec(GRID, scope)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import bench_kernels\n"
            "from swarm_env.kernels import _lanes, _simd\n"
            f"assert {absent}\n"
            "_, problems = bench_kernels.replay(bench_kernels.Recording(sys.argv[2]), repeats=1)\n"
            "print(len(problems)); print(*problems[:5], sep='\\n')\n"
            f"{GRID}\nprint(grid_digest())\n")
    root = Path(__file__).resolve().parents[1]
    # (numba takes the host's features unless told: a CPU name alone would keep AVX-512.)
    env = {**os.environ, "NUMBA_CPU_NAME": cpu, "NUMBA_CPU_FEATURES": features,
           "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", code, str(root / "benchmarks"), str(path)], env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[0] == "0", out.stdout
    assert lines[-1] == scope["grid_digest"](), "the grid search differs on " + cpu
    # (On a host without AVX-512 the Haswell side takes the host's paths: still a cross-CPU check.)
    assert isinstance(_simd.HAS_COMPRESS, bool)
