"""The kernels' numba disk caches (swarm_env/kernels/_cache.py).

A corrupt cache file of a kernel: deleted with a warning, the kernel recompiled
and cached again. A read-only install (no writable cache location): the kernels
compiled in memory with one warning; a read-only cache given in
``NUMBA_CACHE_DIR`` read.
"""

from __future__ import annotations

import os
import pickle
import shlex
import shutil
import subprocess
import sys
import tempfile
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


def test_index_name_is_the_one_numba_gives():
    """The read-only locators look for the index under numba's own file name."""
    from numba.core.caching import FunctionCache

    from swarm_env import _kernels as K
    from swarm_env.kernels._cache import _index_name

    for kernel in (K.sensors_on, K.step_swarm):
        func = kernel.py_func
        assert _index_name(func, func.__code__.co_filename) == (
            FunctionCache(func)._impl.filename_base + ".nbi")


def test_every_kernel_is_decorated_with_the_package_njit():
    """A kernel module taking numba's own njit would raise at import on a read-only install."""
    from numba.core.dispatcher import Dispatcher

    import swarm_env.kernels as kernels
    from swarm_env.kernels._cache import _KernelCache, _UnsavedCache

    found = [obj for name in kernels.__all__ if isinstance(obj := getattr(kernels, name), Dispatcher)]
    assert len(found) > 20
    plain = [d.py_func.__qualname__ for d in found if not isinstance(d._cache, (_KernelCache, _UnsavedCache))]
    assert not plain, plain


# --- read-only installs: no cache location writable (clusters, containers) ---

def _read_only_method() -> str | None:
    """How this machine makes a directory read-only for a child process, or None."""
    probe = Path(tempfile.mkdtemp())
    try:
        script = f"mount --bind -o ro {probe} {probe} && ! touch {probe}/x 2>/dev/null"
        if shutil.which("unshare") and subprocess.run(
                ["unshare", "-rm", "sh", "-c", script], capture_output=True, timeout=60).returncode == 0:
            return "mount"
        # Root writes through permission bits; anyone else is stopped by them.
        return "chmod" if os.geteuid() != 0 else None
    finally:
        shutil.rmtree(probe, ignore_errors=True)


@pytest.fixture(scope="module")
def read_only():
    """Runs ``argv`` with ``paths`` read-only (a read-only bind mount, else ``chmod a-w``)."""
    method = _read_only_method()
    if method is None:
        pytest.skip("no way to make a directory read-only here (root without unshare)")

    def run(paths: list[Path], argv: list[str], env: dict) -> subprocess.CompletedProcess:
        if method == "mount":
            mounts = " && ".join(f"mount --bind -o ro {shlex.quote(str(p))} {shlex.quote(str(p))}"
                                 for p in paths)
            argv = ["unshare", "-rm", "sh", "-c", f'{mounts} && exec "$@"', "sh", *argv]
            return subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600,
                                  cwd=paths[0].parent)
        modes = {p: p.stat().st_mode for top in paths for p in [top, *top.rglob("*")]}
        try:
            for p, mode in modes.items():
                p.chmod(mode & ~0o222)
            return subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600,
                                  cwd=paths[0].parent)
        finally:
            for p, mode in modes.items():
                p.chmod(mode)

    return run


@pytest.fixture
def install(tmp_path) -> Path:
    """A copy of the package without any numba cache, and an empty home: the read-only install."""
    pkg = tmp_path / "site"
    for name in ("swarm_env", "policies", "baselines"):
        shutil.copytree(ROOT / name, pkg / name, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "home").mkdir()
    return tmp_path


def _env(install: Path, cache_dir: Path | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(HOME=str(install / "home"), XDG_CACHE_HOME=str(install / "home" / ".cache"),
               PYTHONPATH=str(install / "site"))
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    return env


# Runs under warnings.catch_warnings from the import on: prints the warnings and what each
# kernel called took from the disk cache.
RO_CALL = """
import warnings
import numpy as np
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import swarm_env
    assert swarm_env.__file__.startswith({site!r}), swarm_env.__file__
    from swarm_env import _kernels as K
    sensing = np.zeros(3, bool)
    K.sensors_on(sensing, np.array([1.0, 0.0, 1.0]), np.array([True, True, False]))
    assert sensing.tolist() == [True, False, False]
    called = [K.sensors_on]
    if {episode}:
        env = swarm_env.parallel_env(scenario="small-sphere", n_agents=6, coverage_samples=200,
                                     max_steps=5)
        env.reset(seed=0)
        for _ in range(3):
            env.step({{a: np.full(env.action_space(a).shape, 0.5, np.float32) for a in env.agents}})
        assert len(env.agents) == 6 and np.isfinite(env.state()).all()
    if {off}:
        vel = np.ones((3, 3))
        K.sensors_off(sensing, np.array([-1.0, 0.0, 0.0]), vel, True)
        assert sensing.tolist() == [False, False, False] and vel.sum() == 9.0
        called.append(K.sensors_off)
for w in caught:
    print(f"{{w.category.__name__}}: {{w.message}}")
for k in called:
    print(f"stats {{k.__name__}} hits={{sum(k.stats.cache_hits.values())}} "
          f"misses={{sum(k.stats.cache_misses.values())}}")
"""


def _ro_call(install: Path, *, episode: bool = False, off: bool = False) -> list[str]:
    return [sys.executable, "-c", RO_CALL.format(site=str(install / "site"), episode=episode, off=off)]


def _warnings(out: str, category: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith(category + ":")]


def test_read_only_install_runs_an_episode_compiled_in_memory_with_one_warning(install, read_only):
    """No writable cache location: numba raised RuntimeError at import ("cannot cache function")."""
    done = read_only([install / "site", install / "home"], _ro_call(install, episode=True),
                     _env(install))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    warned = _warnings(done.stdout, "UncachedKernelWarning")
    assert len(warned) == 1, done.stdout
    assert "compiled in memory" in warned[0] and "no cache directory is writable" in warned[0]
    assert str(install / "site" / "swarm_env" / "kernels" / "__pycache__") in warned[0]
    # One warning in all, nothing else said; nothing could be cached.
    assert len([line for line in lines if not line.startswith("stats ")]) == 1, done.stdout
    assert "stats sensors_on hits=0 misses=1" in lines
    assert not list((install / "site").rglob("*.nbi")) and not list((install / "home").rglob("*"))


def test_read_only_numba_cache_dir_is_read_and_what_it_lacks_compiled_in_memory(install, read_only):
    """A complete cache in a read-only NUMBA_CACHE_DIR is loaded; numba ignored it (not writable)."""
    cache = install / "cache"
    first = subprocess.run(_ro_call(install), capture_output=True, text=True, cwd=install,
                           env=_env(install, cache), timeout=300)
    assert first.returncode == 0, first.stderr
    assert first.stdout.splitlines() == ["stats sensors_on hits=0 misses=1"], first.stdout
    paths = [install / "site", install / "home", cache]
    # Complete for what runs: loaded, not a word.
    loaded = read_only(paths, _ro_call(install), _env(install, cache))
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.splitlines() == ["stats sensors_on hits=1 misses=0"], loaded.stdout
    # A kernel missing from it: compiled in memory, one warning naming it and the directory.
    partial = read_only(paths, _ro_call(install, off=True), _env(install, cache))
    assert partial.returncode == 0, partial.stderr
    warned = _warnings(partial.stdout, "UncachedKernelWarning")
    assert len(warned) == 1 and "kernel sensors_off" in warned[0], partial.stdout
    assert str(cache) in warned[0]
    assert partial.stdout.splitlines()[1:] == ["stats sensors_on hits=1 misses=0",
                                               "stats sensors_off hits=0 misses=1"], partial.stdout


def test_corrupt_read_only_cache_is_skipped_with_its_warnings(install, read_only):
    """A corrupt file that cannot be deleted: the kernel is compiled in memory, the run goes on."""
    cache = install / "cache"
    first = subprocess.run(_ro_call(install), capture_output=True, text=True, cwd=install,
                           env=_env(install, cache), timeout=300)
    assert first.returncode == 0, first.stderr
    (data,) = _files(cache, ".nbc")
    data.write_bytes(b"\x17garbage\x00" * 20)
    done = read_only([install / "site", install / "home", cache], _ro_call(install),
                     _env(install, cache))
    assert done.returncode == 0, done.stderr
    (corrupt,) = _warnings(done.stdout, "CorruptCacheWarning")
    assert "could not delete" in corrupt and "deleted" not in corrupt, corrupt
    assert repr(str(data)) in corrupt, corrupt
    (uncached,) = _warnings(done.stdout, "UncachedKernelWarning")
    assert "kernel sensors_on cannot be saved" in uncached
    assert data.read_bytes() == b"\x17garbage\x00" * 20


def test_cache_shipped_in_a_read_only_package_is_read(install, read_only):
    """The package's own __pycache__ holding the kernels (a wheel or image built with warmup)."""
    env = _env(install)
    first = subprocess.run(_ro_call(install), capture_output=True, text=True, cwd=install,
                           env=env, timeout=300)
    assert first.returncode == 0, first.stderr
    assert _files(install / "site" / "swarm_env" / "kernels" / "__pycache__", ".nbi")
    loaded = read_only([install / "site", install / "home"], _ro_call(install), env)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.splitlines() == ["stats sensors_on hits=1 misses=0"], loaded.stdout


@pytest.mark.slow
def test_the_warmup_writes_a_cache_a_read_only_install_runs_from(install, read_only):
    """The documented recipe: warmup into NUMBA_CACHE_DIR once, then episodes load every kernel."""
    cache = install / "cache"
    warm = subprocess.run([sys.executable, "-m", "swarm_env.kernels.warmup", "--jobs", "1"],
                          capture_output=True, text=True, cwd=install, env=_env(install, cache),
                          timeout=900)
    assert warm.returncode == 0, warm.stderr
    done = read_only([install / "site", install / "home", cache], _ro_call(install, episode=True),
                     _env(install, cache))
    assert done.returncode == 0, done.stderr
    # Not a kernel compiled: no warning, and the one it reports was loaded.
    assert done.stdout.splitlines() == ["stats sensors_on hits=1 misses=0"], done.stdout


def test_an_edit_of_any_kernel_module_invalidates_every_kernels_cache(tmp_path):
    """The fused step holds the compiled code of the kernels it calls: their edits must reach it."""
    from swarm_env.kernels import _cache

    pkg = tmp_path / "kernels"
    pkg.mkdir()
    for name in ("step.py", "coverage.py"):
        shutil.copy(ROOT / "swarm_env" / "kernels" / name, pkg / name)
    namespace: dict = {}
    exec(compile("def kernel():\n    return 1\n", str(pkg / "step.py"), "exec"), namespace)
    locator = _cache._InTree(namespace["kernel"], str(pkg / "step.py"))
    stamp = locator.get_source_stamp()
    os.utime(pkg / "coverage.py", (1.0, 1.0))  # touched, same contents: the same stamp
    assert _cache._InTree(namespace["kernel"], str(pkg / "step.py")).get_source_stamp() == stamp
    with open(pkg / "coverage.py", "a") as f:
        f.write("\n# edited\n")
    assert _cache._InTree(namespace["kernel"], str(pkg / "step.py")).get_source_stamp() != stamp
    assert all(issubclass(cls, _cache._PackageStamp) for cls in _cache._KernelCacheImpl._locator_classes)
