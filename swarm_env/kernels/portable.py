"""The portable kernel tier: every kernel compiled for a baseline CPU, shipped in the wheel.

A fresh install has no numba cache, and its first run would wait for numba to
compile the kernels (about 20 s on two cores). A wheel built with ``make wheel``
carries ``swarm_env/kernels/_portable/``: the kernels that the warm-up
(:mod:`swarm_env.kernels.warmup`) compiles, compiled for the platform's
baseline CPU (:data:`BASELINES`: x86-64-v3 on x86_64, that is AVX2, FMA and
BMI2, the level of every x86 server and desktop CPU of the last ten years), and
a ``manifest.json`` naming the numba version, the Python version and the
target they were compiled for.

When a kernel is wanted and the host's own numba cache
(:mod:`swarm_env.kernels._cache`) does not hold it, it is loaded from the tier
if all of these hold (:func:`tier_magic`):

* the tier was built by this numba version and this Python version, for this
  platform (LLVM's process triple);
* the host CPU has every feature of the baseline;
* ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` are unset (a target that was
  asked for is compiled for), and ``SWARM_ENV_PORTABLE_KERNELS`` is not ``0``;
* the kernels' sources are those it was built from (numba's own stamp check).

Otherwise the kernel is compiled, as before. The results are the same bytes on
every CPU (the kernels use no fast-math; the replay tests run them for other
CPUs): the tier only changes how soon the first step starts. The host's cache
comes first, so ``python -m swarm_env.kernels.warmup`` (which ignores the tier)
compiles the kernels for the host CPU, with the 8-lane paths of a CPU that has
AVX-512, and every later run uses those.

Build the tier into the package (before building the wheel)::

    python -m swarm_env.kernels.portable [--out DIR] [--jobs 2]

``SWARM_ENV_PORTABLE_DIR`` names another directory to read it from (a tier
kept outside the package, as in a container image).
"""

from __future__ import annotations

import argparse
import functools
import glob
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["BASELINES", "DIRECTORY", "MANIFEST", "tier_dir", "tier_magic", "collect", "main"]

# platform.machine() -> (LLVM CPU name, the LLVM features every CPU of that level has).
BASELINES: dict[str, tuple[str, tuple[str, ...]]] = {
    "x86_64": ("x86-64-v3", ("cmov", "cx8", "fxsr", "mmx", "sse", "sse2", "cx16", "sahf", "popcnt",
                             "sse3", "sse4.1", "sse4.2", "ssse3", "avx", "avx2", "bmi", "bmi2", "f16c",
                             "fma", "lzcnt", "movbe", "xsave")),
    "AMD64": ("x86-64-v3", ("cmov", "cx8", "fxsr", "mmx", "sse", "sse2", "cx16", "sahf", "popcnt",
                            "sse3", "sse4.1", "sse4.2", "ssse3", "avx", "avx2", "bmi", "bmi2", "f16c",
                            "fma", "lzcnt", "movbe", "xsave")),
    "aarch64": ("generic", ()),
    "arm64": ("generic", ()),
}
DIRECTORY = Path(__file__).with_name("_portable")
MANIFEST = "manifest.json"


def tier_dir() -> Path:
    """The directory the tier is read from: ``SWARM_ENV_PORTABLE_DIR``, else :data:`DIRECTORY`."""
    return Path(os.environ.get("SWARM_ENV_PORTABLE_DIR") or DIRECTORY)


def _python_tag() -> str:
    return f"py{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"


@functools.cache
def tier_magic() -> tuple | None:
    """The code-generator key (numba's ``magic_tuple``) of a tier this process may load, or None.

    None where there is no tier, where it is for another numba, Python or
    platform, where the host lacks a feature of its baseline, or where the user
    chose the target (``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES``) or switched
    the tier off (``SWARM_ENV_PORTABLE_KERNELS=0``). Read once per process.
    """
    if os.environ.get("SWARM_ENV_PORTABLE_KERNELS", "1") == "0":
        return None
    import numba
    from llvmlite import binding as ll
    from numba.core import config

    if config.CPU_NAME is not None or config.CPU_FEATURES is not None:
        return None
    try:
        manifest = json.loads((tier_dir() / MANIFEST).read_text())
        magic = tuple(manifest["magic"])
        requires = set(manifest["requires"])
        same = (manifest["numba"] == numba.__version__ and manifest["python"] == _python_tag()
                and len(magic) == 3 and magic[0] == ll.get_process_triple())
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not same:
        return None
    try:
        host = {name for name, on in ll.get_host_cpu_features().items() if on}
    except RuntimeError:  # features unknown on this platform
        host = set()
    return magic if requires <= host else None


def _magic_in(env: dict[str, str]) -> list:
    """numba's code-generator key in a child process with ``env``."""
    code = ("import json; from numba.core.registry import cpu_target; "
            "print(json.dumps(cpu_target.target_context.codegen().magic_tuple()))")
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True,
                         text=True)
    return json.loads(out.stdout)


def collect(cache_dir: str | os.PathLike, kernels_dir: str | os.PathLike, out: str | os.PathLike,
            magic: list, requires: tuple[str, ...]) -> int:
    """Copy the kernels of ``kernels_dir`` cached under ``cache_dir`` (a ``NUMBA_CACHE_DIR``)
    into the tier ``out`` (emptied first) with its manifest; returns the number of kernels.

    Raises ``FileNotFoundError`` if ``cache_dir`` holds no kernel of ``kernels_dir``.
    """
    from numba.core.caching import UserProvidedCacheLocator

    sub = UserProvidedCacheLocator.get_suitable_cache_subpath(
        os.path.join(os.path.abspath(kernels_dir), "__init__.py"))
    src = Path(cache_dir) / sub
    index = sorted(glob.glob(str(src / "*.nbi")))
    if not index:
        raise FileNotFoundError(f"no compiled kernel of {kernels_dir} under {cache_dir}")
    out = Path(out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for path in index + sorted(glob.glob(str(src / "*.nbc"))):
        shutil.copy2(path, out)
    import numba

    manifest = {"numba": numba.__version__, "python": _python_tag(), "magic": list(magic),
                "requires": list(requires), "kernels": len(index)}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return len(index)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DIRECTORY),
                    help="the tier's directory (default: the package's kernels/_portable)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="warm-up processes compiling at once")
    args = ap.parse_args(argv)
    machine = platform.machine()
    if machine not in BASELINES:
        print(f"error: no baseline CPU is known for platform {machine!r} (known: "
              f"{', '.join(sorted(BASELINES))}): the kernels compile on first use there", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print(f"error: --jobs={args.jobs} is invalid: allowed an integer >= 1", file=sys.stderr)
        return 2
    cpu, requires = BASELINES[machine]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="swarm_env_portable_") as tmp:
        env = dict(os.environ, NUMBA_CPU_NAME=cpu, NUMBA_CPU_FEATURES="", NUMBA_CACHE_DIR=tmp,
                   SWARM_ENV_PORTABLE_KERNELS="0")
        subprocess.run([sys.executable, "-m", "swarm_env.kernels.warmup", "--jobs", str(args.jobs)],
                       env=env, check=True)
        n = collect(tmp, os.path.dirname(os.path.abspath(__file__)), args.out, _magic_in(env), requires)
    print(f"swarm_env portable kernels: {n} kernels for {cpu} in {args.out} "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
