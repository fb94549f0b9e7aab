"""The policy registry (swarm_env.registry): providers register themselves; names and module:Class."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_env import registry
from swarm_env.registry import make_policy, policy_class, policy_names, register_policy

ROOT = Path(__file__).resolve().parents[1]


def test_names_in_registration_order_paper_first():
    assert policy_names() == ["paper", "random", "gas", "lloyd", "concurrent", "concurrent-vehicle",
                              "ppo", "ppo-safe", "ppo-residual", "rllib"]
    assert dict(registry.POLICIES)["gas"] == "swarm_env.baselines.gas:GasPolicy"


def test_name_and_module_class_give_the_same_class():
    from swarm_env.baselines.gas import GasPolicy

    assert policy_class("gas") is GasPolicy
    assert policy_class("swarm_env.baselines.gas:GasPolicy") is GasPolicy
    assert isinstance(make_policy("gas"), GasPolicy)


@pytest.mark.parametrize("name, message", [
    ("nope", r"unknown policy 'nope'; allowed: paper, random, gas, lloyd, concurrent, concurrent-vehicle, "
             r"ppo, ppo-safe, ppo-residual, rllib, or module:Class"),
    ("no_such_module_xyz:P", r"policy 'no_such_module_xyz:P' could not be loaded \(no_such_module_xyz\)"),
    ("swarm_env.baselines.gas:Nope", r"module swarm_env.baselines.gas has no Nope"),
])
def test_bad_names_are_value_errors_naming_the_choices(name, message):
    with pytest.raises(ValueError, match=message):
        make_policy(name)


def test_register_checks_and_refuses_silent_overrides(monkeypatch):
    monkeypatch.setattr(registry, "_ENTRIES", dict(registry._ENTRIES))
    register_policy("mine", "swarm_env.baselines.gas:GasPolicy")
    assert "mine" in policy_names()
    register_policy("mine", "swarm_env.baselines.gas:GasPolicy")  # the same target again: fine
    with pytest.raises(ValueError, match="already registered"):
        register_policy("mine", "swarm_env.baselines.lloyd:LloydPolicy")
    register_policy("mine", "swarm_env.baselines.lloyd:LloydPolicy", replace=True)
    for name, target in (("a:b", "m:C"), ("", "m:C"), ("x", "no_colon"), ("x", "m:")):
        with pytest.raises(ValueError, match="invalid"):
            register_policy(name, target)


def test_policies_package_names_no_baselines_module():
    """No import cycle: policies/ neither imports nor names baselines (they register themselves)."""
    for path in (ROOT / "policies").glob("*.py"):
        tree = ast.parse(path.read_text())
        strings = [n.value for n in ast.walk(tree)
                   if isinstance(n, ast.Constant) and isinstance(n.value, str)]
        imports = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        imports += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        specs = [s for s in strings if re.fullmatch(r"[\w.]*baselines[\w.]*:\w+", s)]  # "module:Class"
        assert not specs + [m for m in imports if "baselines" in m.split(".")], path.name


def test_listing_imports_no_policy_module():
    """Listing the names imports the providers' packages only, not a policy's module (or its extras)."""
    code = ("import sys; from swarm_env.registry import policy_names; policy_names(); "
            "print(sorted(m for m in sys.modules if m.startswith(('swarm_env.baselines.', "
            "'swarm_env.policies.paper', 'torch', 'ray'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("name", ["policies", "baselines"])
def test_root_folders_refuse_their_generic_name(name):
    """``import policies`` from the repository root would make a second copy of every class."""
    proc = subprocess.run([sys.executable, "-c", f"import {name}"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 1 and f"import swarm_env.{name}, not {name}" in proc.stderr
