"""CPython extensions of the master compiled from one C source on first use, then cached.

Contract:

* ``CExtension(source, module, flags)`` describes one: the C file ``source`` (next to this
  module), the module name its ``PyInit_<module>`` defines, the compiler flags.
* ``path()`` is where its binary is kept: the compile cache
  (:func:`cosim.build.compile_cache_dir`), under a name keyed by the source's bytes, the
  interpreter, the extension suffix, the C compiler and the flags, so a change of any of them
  compiles it afresh and several interpreters share one cache.
* ``load()`` returns the module: loaded from the cache, compiled first where it is missing,
  compiled again once where the cached file does not load (a damaged entry); None where it
  cannot be had (no C compiler, no Python.h, a read-only cache, a compiler error), without a
  word: the callers have a Python fallback that gives the same results. Tried once per
  process, thread-safe; ``loaded()`` is the module if ``load`` has succeeded, else None
  (never compiles).
* The binary is written under a temporary name and renamed, so processes or threads
  compiling at once never see half a file.
"""
from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
import sysconfig
import threading
from pathlib import Path


class CExtension:
    """One C source compiled into an extension module on first use (see the module)."""

    def __init__(self, source: Path, module: str, flags: tuple):
        self.source = Path(source)
        self.module = module
        self.flags = tuple(flags)
        self._module = None             # the module, False once it could not be had, None before
        self._lock = threading.Lock()

    def path(self) -> Path:
        from .build import _c_compiler, compile_cache_dir
        suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
        key = hashlib.sha256(repr((self.source.read_bytes(), sys.version, suffix, _c_compiler(),
                                   self.flags)).encode())
        return compile_cache_dir() / f"{self.module}.{key.hexdigest()[:32]}{suffix}"

    def _compile(self, target: Path) -> None:
        from .build import _c_compiler
        cc = _c_compiler()
        include = sysconfig.get_paths().get("include") or ""
        if not cc or not os.path.isfile(os.path.join(include, "Python.h")):
            raise OSError("no C compiler or no Python.h")
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        try:
            subprocess.run([cc, *self.flags, f"-I{include}", "-o", str(tmp), str(self.source)],
                           check=True, capture_output=True)
            os.replace(tmp, target)
        finally:
            if tmp.exists():
                tmp.unlink()

    def _load_file(self, path: Path):
        loader = importlib.machinery.ExtensionFileLoader(self.module, str(path))
        spec = importlib.util.spec_from_file_location(self.module, str(path), loader=loader)
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        return module

    def load(self):
        with self._lock:
            if self._module is None:
                self._module = False
                try:
                    path = self.path()
                    if not path.is_file():
                        self._compile(path)
                    try:
                        self._module = self._load_file(path)
                    except ImportError:         # a damaged cache entry
                        self._compile(path)
                        self._module = self._load_file(path)
                except (OSError, ImportError, subprocess.CalledProcessError):
                    pass
        return self._module or None

    def loaded(self):
        return self._module or None


__all__ = ["CExtension"]
