"""ptm-drake: IRPA (Cui et al. 2024) and RRT baselines, with a Drake robot system.

The algorithms live here and import no pydrake; :mod:`ptm_drake.systems` (the
repository's folder ``systems/``) holds the Drake LeafSystems and imports this
package, never the reverse.

Where ``ptm_drake.systems`` comes from. The repository keeps ``systems/`` at the
top level, beside ``ptm_drake/``; pyproject.toml maps it to the import name
``ptm_drake.systems`` (``[tool.setuptools.package-dir]``), so no top-level
``systems`` package is ever installed:

* a wheel (``pip install .``) contains ``ptm_drake/systems/`` as an ordinary subpackage;
* an editable install's import hook (setuptools writes it from the same mapping)
  finds ``ptm_drake.systems`` in the checkout's ``systems/``;
* a checkout used without any install (pytest's ``pythonpath = ["."]``,
  ``python -m studies.NAME`` from the repository root) has neither, so the
  finder below does the same: it answers for the one name ``ptm_drake.systems``
  only, only when ``ptm_drake/`` has no ``systems`` subfolder of its own and
  ``systems/`` and ``pyproject.toml`` sit beside it (a checkout), and only after
  the standard finders and setuptools' editable finder have declined (it is
  appended to ``sys.meta_path``).

The alternatives are worse: appending the repository root to ``__path__`` would
make every top-level folder (tests, studies, urdf, ...) a subpackage of
ptm_drake; a ``ptm_drake/systems`` folder or symlink in the source tree would
collide with the package-dir mapping when the wheel is built. Installing the
finder imports nothing: importing ptm_drake still loads no pydrake.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"


def _checkout_systems_dir() -> str | None:
    """The checkout's ``systems/`` folder when this ptm_drake is a checkout's, else None."""
    here = _os.path.dirname(_os.path.abspath(__file__))
    if _os.path.isdir(_os.path.join(here, "systems")):  # installed from a wheel: the real subpackage
        return None
    root = _os.path.dirname(here)
    systems = _os.path.join(root, "systems")
    checkout = _os.path.isfile(_os.path.join(root, "pyproject.toml"))
    if checkout and _os.path.isfile(_os.path.join(systems, "__init__.py")):
        return systems
    return None


class _CheckoutSystemsFinder:
    """A meta path finder for ``ptm_drake.systems`` in a checkout (see the module docstring);
    its submodules are then found on its ``__path__`` by the standard machinery."""

    def __init__(self, directory: str):
        self.directory = directory

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "ptm_drake.systems":
            return None
        from importlib.util import spec_from_file_location

        return spec_from_file_location(fullname, _os.path.join(self.directory, "__init__.py"),
                                       submodule_search_locations=[self.directory])


def _install_checkout_finder() -> None:
    directory = _checkout_systems_dir()
    if directory is not None and not any(type(f).__name__ == "_CheckoutSystemsFinder" for f in _sys.meta_path):
        _sys.meta_path.append(_CheckoutSystemsFinder(directory))


_install_checkout_finder()
