"""Compiled twins of this package's modules, loaded when an FMU ships them; else the pure ones.

The build (``cosim/build.py``) may compile some modules of this package with Cython from
their very ``.py`` source (plus the augmenting ``.pxd`` beside it, which only declares C
types) and ship the extension modules inside the FMU in the folder :data:`FOLDER` of the
bundled package, with :data:`MANIFEST` listing them. The package's ``__init__`` calls
:func:`install`, which makes an import of a listed module load its compiled twin:

* the twin computes the same floating-point operations in the same order (no
  ``-ffast-math``, no contraction into FMA), so every trajectory is bit-identical to the pure
  module's (tests/test_compiled_modules.py);
* when the twin cannot be used (another Python version or platform than it was built for,
  a missing or unloadable file), the pure ``.py`` module beside it is imported instead, and
  :func:`fallback_message` returns one line saying why, which each slave logs once
  (``fmi_slave.ServoSlave``), never an exception;
* without a manifest (the sources themselves, as the tests import them, or an FMU built
  where no compiler or Cython was available) nothing changes: the pure modules run.

The pure modules stay the reference: the tests and the mutation tests run them.
"""
from __future__ import annotations

import importlib.machinery
import json
import os
import sys

#: folder, inside the bundled package, holding the compiled modules and the manifest
FOLDER = "_compiled"
#: manifest file in FOLDER: {"ext_suffix": ..., "modules": [names in load order], ...}
MANIFEST = "manifest.json"
#: set COSIM_PURE_PYTHON=1 to ignore the compiled modules (the pure ones run, one log line)
PURE_ENV = "COSIM_PURE_PYTHON"

_messages: dict = {}    # package name -> one-line reason the pure modules run


def fallback_message(package: str) -> str | None:
    """One line saying why ``package`` runs (some of) its pure modules, or None."""
    return _messages.get(package)


def _note(package: str, text: str) -> None:
    if package not in _messages:       # the first reason is the one reported
        _messages[package] = (f"{package}: {text}; running the pure-Python modules instead "
                              "(same results, slower)")


class _TwinLoader:
    """Loads a compiled module, or its pure source when the compiled one cannot load."""

    def __init__(self, package: str, name: str, ext_path: str, py_path: str):
        self.package, self.name, self.ext_path, self.py_path = package, name, ext_path, py_path
        self._ext = None

    def create_module(self, spec):
        try:
            ext = importlib.machinery.ExtensionFileLoader(spec.name, self.ext_path)
            module = ext.create_module(spec)
        except Exception as exc:        # missing file, wrong ABI, undefined symbol, ...
            _note(self.package, f"compiled module {self.name} cannot be loaded ({type(exc).__name__}: "
                                f"{' '.join(str(exc).split())})")
            return None                 # the default module object, filled from the source
        self._ext = ext
        return module

    def exec_module(self, module):
        if self._ext is not None:
            try:
                self._ext.exec_module(module)
                return
            except Exception as exc:
                _note(self.package, f"compiled module {self.name} failed to initialise "
                                    f"({type(exc).__name__}: {' '.join(str(exc).split())})")
        module.__file__ = self.py_path
        source = importlib.machinery.SourceFileLoader(module.__name__, self.py_path)
        source.exec_module(module)


class _TwinFinder:
    """Meta-path finder for the listed modules of one package (other names: not found here)."""

    def __init__(self, package: str, package_dir: str, folder: str, modules, ext_suffix: str):
        self.package = package
        self.specs = {}
        for name in modules:
            self.specs[f"{package}.{name}"] = (name, os.path.join(folder, name + ext_suffix),
                                               os.path.join(package_dir, name + ".py"))

    def find_spec(self, fullname, path=None, target=None):
        entry = self.specs.get(fullname)
        if entry is None:
            return None
        name, ext_path, py_path = entry
        if not os.path.isfile(ext_path):
            _note(self.package, f"compiled module {name} is missing ({ext_path})")
            return None                 # the ordinary finders import the .py
        loader = _TwinLoader(self.package, name, ext_path, py_path)
        return importlib.machinery.ModuleSpec(fullname, loader, origin=ext_path)


def install(package: str, package_dir: str) -> bool:
    """Load ``package``'s listed modules compiled from now on, if its FMU ships them.

    Returns True when the compiled modules are in use. Never raises: any problem leaves
    the pure modules in use and records one line for :func:`fallback_message`.
    """
    folder = os.path.join(package_dir, FOLDER)
    manifest = os.path.join(folder, MANIFEST)
    if not os.path.isfile(manifest):
        return False
    try:
        with open(manifest) as f:
            info = json.load(f)
        modules = [str(m) for m in info["modules"]]
        built_for = str(info["ext_suffix"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        _note(package, f"the manifest of the compiled modules is unreadable ({type(exc).__name__}: {exc})")
        return False
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        _note(package, f"{PURE_ENV} is set")
        return False
    suffixes = importlib.machinery.EXTENSION_SUFFIXES
    if built_for not in suffixes:
        _note(package, f"the compiled modules were built for '{built_for}', this interpreter "
                       f"(Python {sys.version.split()[0]}) loads '{suffixes[0] if suffixes else 'none'}'")
        return False
    # a finder left by an earlier import of a package of this name (another extraction of
    # the same FMU, whose folder may be gone) is replaced
    sys.meta_path[:] = [f for f in sys.meta_path
                        if not (type(f).__name__ == "_TwinFinder" and getattr(f, "package", None) == package)]
    sys.meta_path.insert(0, _TwinFinder(package, package_dir, folder, modules, built_for))
    return True
