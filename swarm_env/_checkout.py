"""Run from a source checkout: ``swarm_env.policies`` and ``swarm_env.baselines`` from its root folders.

The repository keeps ``policies/`` and ``baselines/`` at its root (beside
``swarm_env/``) and installs them as ``swarm_env.policies`` and
``swarm_env.baselines`` (``[tool.setuptools.package-dir]`` in
``pyproject.toml``). A wheel holds them inside ``swarm_env/``, and an editable
install maps them with setuptools' finder; this module covers a checkout
imported without either (``python evaluate.py`` in a clone whose
dependencies are installed), and a checkout imported while another one is
installed editable, so that its ``swarm_env`` never mixes with the other
checkout's ``policies``.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
from collections.abc import Sequence
from types import ModuleType

__all__ = ["ROOT_PACKAGES", "install"]

# Subpackages of swarm_env that live in a folder of the repository root.
ROOT_PACKAGES = ("policies", "baselines")


class _CheckoutFinder(importlib.abc.MetaPathFinder):
    """Finds exactly the packages of ``folders`` (``swarm_env.policies`` -> ``<root>/policies``)."""

    def __init__(self, folders: dict[str, str]):
        self.folders = folders

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        folder = self.folders.get(fullname)
        if folder is None:
            return None
        return importlib.util.spec_from_file_location(fullname, os.path.join(folder, "__init__.py"),
                                                      submodule_search_locations=[folder])


def install(package_dir: str) -> bool:
    """Map the root folders of the checkout holding ``package_dir``; a no-op for an installed package.

    Parameters
    ----------
    package_dir : str
        The folder of the ``swarm_env`` package being imported.

    Returns
    -------
    bool
        Whether a mapping was installed (``package_dir`` is in a checkout:
        its parent holds ``pyproject.toml`` and the root folders, and
        ``package_dir`` does not hold them itself, as an installed one does).
    """
    root = os.path.dirname(os.path.abspath(package_dir))
    if not os.path.isfile(os.path.join(root, "pyproject.toml")):
        return False
    folders = {f"{__package__}.{name}": os.path.join(root, name) for name in ROOT_PACKAGES
               if not os.path.isdir(os.path.join(package_dir, name))
               and os.path.isfile(os.path.join(root, name, "__init__.py"))}
    if not folders:
        return False
    for finder in sys.meta_path:  # a reload of swarm_env: one finder for it
        if isinstance(finder, _CheckoutFinder) and finder.folders == folders:
            return True
    # First: setuptools' editable finder (if another checkout is installed) comes later.
    sys.meta_path.insert(0, _CheckoutFinder(folders))
    return True
