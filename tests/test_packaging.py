"""Packaging: the wheel installs one top-level package, ``swarm_env``, and runs from it.

``policies/``, ``baselines/``, ``evaluate.py`` and ``train.py`` sit at the
repository root, but a wheel must not install generic names such as
``policies`` or ``train`` (they clash with PyPI packages): they install as
``swarm_env.policies``, ``swarm_env.baselines``, ``swarm_env.evaluate`` and
``swarm_env.baselines.train``. The wheel is built offline (``--no-build-isolation
--no-index``: this environment's setuptools) from a copy of the sources, so
the checkout gets no ``build/`` folder; a few seconds.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "swarm_env", "policies", "baselines")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of this checkout."""
    if importlib.util.find_spec("setuptools") is None:
        pytest.skip("setuptools is not installed: the wheel cannot be built offline")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(path, src / name)
    # A portable kernel tier as `make wheel` leaves one (its manifest names a numba no process
    # has, so nothing loads it): the wheel must carry it.
    tier = src / "swarm_env" / "kernels" / "_portable"
    shutil.rmtree(tier, ignore_errors=True)
    tier.mkdir()
    (tier / "manifest.json").write_text('{"numba": "0.0", "python": "", "magic": [], "requires": []}')
    (tier / "step.step_swarm-1.py311.nbi").write_bytes(b"index")
    (tier / "step.step_swarm-1.py311.1.nbc").write_bytes(b"data")
    out = tmp / "dist"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "--no-index", "--quiet", "-w", str(out), str(src)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.skip(f"pip wheel failed here (offline?): {proc.stderr.strip()[-500:]}")
    (whl,) = out.glob("swarm_env-*.whl")
    return whl


def test_wheel_installs_only_swarm_env(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(".dist-info")}
    assert top == {"swarm_env"}, sorted(top)
    for module in ("evaluate/__init__.py", "evaluate/cli.py", "baselines/train.py", "registry.py",
                   "engine/batch.py", "engine/view.py", "replay_viewer.html", "py.typed"):
        assert f"swarm_env/{module}" in names, module
    # Every module of the root folders that install under swarm_env, subpackages included.
    for folder in ("policies", "baselines"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            module = path.relative_to(ROOT).as_posix()
            assert f"swarm_env/{module}" in names, module
    info = {Path(n).name: n for n in names if ".dist-info/" in n}
    zf = zipfile.ZipFile(wheel)
    assert zf.read(info["top_level.txt"]).decode().split() == ["swarm_env"]
    assert "swarm-env = swarm_env._cli:main" in zf.read(info["entry_points.txt"]).decode()


def test_wheel_carries_the_portable_kernel_tier(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for file in ("manifest.json", "step.step_swarm-1.py311.nbi", "step.step_swarm-1.py311.1.nbc"):
        assert f"swarm_env/kernels/_portable/{file}" in names, file


def test_wheel_carries_the_shipped_models_and_their_cards(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted(p.parent.name for p in (ROOT / "swarm_env" / "models").glob("*/model.zip"))
    assert shipped
    for name in shipped:
        for file in ("model.zip", "README.md", "results.json"):
            assert f"swarm_env/models/{name}/{file}" in names, (name, file)
    assert "swarm_env/models/__init__.py" in names


def test_wheel_contents_import_and_evaluate(wheel, tmp_path):
    """From the unpacked wheel alone (not this checkout): the registry and ``swarm-env evaluate``."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = f"""
import sys
sys.path.insert(0, {str(site)!r})
import swarm_env.baselines, swarm_env.policies
from swarm_env.registry import make_policy, policy_names
for mod in (swarm_env, swarm_env.policies, swarm_env.baselines):
    assert mod.__file__.startswith({str(site)!r}), mod.__file__
assert policy_names()[:5] == ["paper", "random", "gas", "lloyd", "concurrent"], policy_names()
assert type(make_policy("gas")).__module__ == "swarm_env.baselines.gas"
from swarm_env._cli import main
sys.exit(main(["evaluate", "--no-progress", "--policy", "paper", "--scenario", "small-sphere",
               "--n-agents", "8", "--max-steps", "40"]))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| paper " in proc.stdout and "small-sphere" in proc.stdout
