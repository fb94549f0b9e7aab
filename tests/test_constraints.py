"""constraints.txt, the exact versions `make setup` installs, agrees with pyproject.toml."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11 (the pins are for 3.11)

ROOT = Path(__file__).resolve().parents[1]
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([0-9][0-9A-Za-z.!+-]*)$")


def _pins() -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for k, line in enumerate((ROOT / "constraints.txt").read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        m = PIN.match(line)
        assert m, f"constraints.txt line {k}: {line!r} is not NAME==VERSION"
        name = canonicalize_name(m[1])
        assert name not in pins, f"constraints.txt line {k}: {m[1]} pinned twice"
        pins[name] = Version(m[2])
    return pins


def test_every_dependency_is_pinned_inside_its_range():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    pins = _pins()
    for spec in [*project["dependencies"], *extras["rl"], *extras["dev"], *extras["video"],
                 *extras["ray"], *extras["rllib"], *extras["physics"]]:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} (pyproject.toml) has no pin in constraints.txt"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"constraints.txt pins {req.name}=={pins[name]}, outside pyproject.toml's {req.specifier}"
    # The Makefile installs torch==2.13.0 first (the CPU build): the pin must agree.
    assert pins["torch"] == Version("2.13.0")
    # Benchmark-only peers stay out (the bench extra is not pinned).
    for spec in extras["bench"]:
        assert canonicalize_name(Requirement(spec).name) not in pins, spec
    assert "swarm-env" not in pins


def test_the_makefile_set_up_installs_through_the_constraints():
    make = (ROOT / "Makefile").read_text()
    recipe = make[make.index("$(STAMP): pyproject.toml"):make.index("touch $(STAMP)")]
    installs = [line.strip() for line in recipe.splitlines() if "pip install" in line]
    assert len(installs) == 3 and all("-c $(PINS)" in line for line in installs), installs
    assert "torch==2.13.0" in installs[1] and "-e '.[rl,dev,video,ray,rllib,physics]'" in installs[2]
    assert "PINS := constraints.txt" in make and "$(STAMP): pyproject.toml $(PINS)" in make


def test_the_ray_extras_keep_the_cores_gymnasium():
    # ray[rllib] 2.60 pins gymnasium==1.2.2: the rllib extra names its other dependencies instead.
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert not any(canonicalize_name(Requirement(s).name) == "gymnasium" for s in extras["rllib"])
    assert not any("[rllib]" in s for s in [*extras["ray"], *extras["rllib"]])
    assert _pins()["gymnasium"] >= Version("1.4")
