"""The layers show in the imports: the engine and what it stands on know no RL API and no
controller, and the adapters and wrappers know no controller or training code."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "swarm_env"

# The simulation: no RL API, no controllers, no training.
LOWER = ["engine", "kernels", "geometry.py", "network.py", "metrics.py", "schema.py", "config.py",
         "scenario.py", "actions.py", "_pool.py", "_kernels.py"]
# The adapters over it and their wrappers: no controllers, no training.
ADAPTERS = ["env.py", "vector.py", "spaces.py", "wrappers", "rendering.py", "video.py"]
RL = ("gymnasium", "pettingzoo", "torch", "stable_baselines3", "ray", "supersuit")
TOP = ("swarm_env.policies", "swarm_env.baselines", "swarm_env.evaluate")


def _modules(entry: str) -> list[Path]:
    path = PKG / entry
    return sorted(path.rglob("*.py")) if path.is_dir() else [path]


def _imports(path: Path, root: Path = ROOT) -> set[str]:
    """Every module ``path`` imports, relative imports resolved, at any depth of the file."""
    package = ".".join(path.relative_to(root).parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)
    return found


def _bad(paths: list[Path], banned: tuple[str, ...], root: Path = ROOT) -> list[str]:
    return sorted(f"{p.relative_to(root)}: {m}" for p in paths for m in _imports(p, root)
                  if any(m == b or m.startswith(b + ".") for b in banned))


@pytest.mark.parametrize("entry", LOWER)
def test_lower_layers_import_no_rl_api_and_no_controller(entry):
    assert _bad(_modules(entry), RL + TOP) == []


@pytest.mark.parametrize("entry", ADAPTERS)
def test_adapters_and_wrappers_import_no_controller_or_training(entry):
    assert _bad(_modules(entry), TOP) == []


def test_the_scan_sees_relative_and_absolute_imports(tmp_path):
    probe = tmp_path / "swarm_env" / "engine" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("def f():\n    from ..policies import Policy\n    import gymnasium.spaces\n")
    assert _bad([probe], RL + TOP, root=tmp_path) == [
        "swarm_env/engine/probe.py: gymnasium.spaces", "swarm_env/engine/probe.py: swarm_env.policies",
        "swarm_env/engine/probe.py: swarm_env.policies.Policy"]
