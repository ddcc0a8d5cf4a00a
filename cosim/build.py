"""Build, post-process and validate the project's FMUs.

``python build_fmus.py`` and ``cosim build`` call :func:`main`; by default they build into
the folder ``cosim run`` takes its FMUs from (:func:`default_fmu_dir`), so a run after a build
uses those FMUs as they are. For each model script in
``fmu_sources/`` (a ``.py`` file defining one ``ServoSlave`` subclass) the build

1. stages the script with the shared package ``fmu_sources/servo`` copied under a name
   unique to the model and to the sources' digest (``servo_<model>_<digest>``), and the
   script's imports rewritten to it: all pythonfmu FMUs in one process share one Python
   interpreter, so two FMUs bundling a module of the same name would silently share one
   copy (docs/design.md section 7);
2. compiles the modules of :data:`COMPILED_MODULES` that the model imports with Cython, from
   their very ``.py`` source (C types from the augmenting ``.pxd`` beside it), into the staged
   package's ``_compiled/`` folder (``fmu_sources/servo/compiled.py``: loaded when usable,
   else the pure modules run, one log line); without Cython or a C compiler the FMU is built
   pure, with a warning;
3. runs pythonfmu's builder, with ``documentation/index.html`` generated from metadata;
4. replaces the Linux binary by ``cosim/shim/fmi2_shim.c`` compiled with the system C
   compiler, which forwards to pythonfmu's binary (shipped beside it) and returns
   fmi2Error when the slave logged an error (see the C file for why); the shims' binaries
   are compiled once per inputs and kept (:func:`_compile_cached`);
5. rewrites the archive reproducibly: sorted entries, fixed timestamps and permissions,
   no build time in the modelDescription (unless ``SOURCE_DATE_EPOCH`` is set) and a GUID
   derived from the interface, so two builds of the same sources are byte-identical;
6. validates the result with ``fmpy.validation.validate_fmu`` and fails on any problem.

:func:`ensure_fmus` builds the FMUs a run needs when they are missing or were built from
other sources (compared by digest, not by time stamps).
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import hashlib
import importlib
import json
import logging
import os
import platform
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Iterable, Optional

from .errors import BuildError  # noqa: F401  (raised here; documented in cosim.errors)

#: what a build says while it works (the first run builds the FMUs: tens of seconds); the
#: command shows these lines on a terminal, Python code sees them through logging
LOG = logging.getLogger("cosim.build")

PACKAGE_ROOT = Path(__file__).resolve().parent
SOURCES = PACKAGE_ROOT.parent / "fmu_sources"
SHARED_PACKAGE = SOURCES / "servo"
SHIM_SOURCE = PACKAGE_ROOT / "shim" / "fmi2_shim.c"
#: the part of the shims that finds and starts Python, included by the FMI 2.0 shim and the FMI 3.0 front
RUNTIME_HEADER = PACKAGE_ROOT / "shim" / "python_runtime.h"
#: the FMI versions a build makes (FMI 2.0 is the default)
FMI_VERSIONS = (2, 3)
BUILD_INFO = "resources/build_info.json"
FIXED_DATE = (1980, 1, 1, 0, 0, 0)




def default_fmu_dir() -> Path:
    """Where :func:`ensure_fmus` keeps FMUs: ``$COSIM_FMU_DIR`` or a per-user cache folder."""
    env = os.environ.get("COSIM_FMU_DIR")
    if env:
        return Path(env)
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "servo-cosim" / "fmus"


def discover_models(sources: Path = SOURCES) -> dict:
    """Model name -> script path for every FMU script in ``sources``."""
    return {p.stem: p for p in sorted(sources.glob("*.py")) if not p.name.startswith("_")}


def _package_files(root: Path):
    return sorted(p for p in root.rglob("*") if p.suffix in (".py", ".pxd") and "__pycache__" not in p.parts)


#: modules of fmu_sources/servo that run in every step, compiled into the FMUs that run them
#: (each with an augmenting ``.pxd`` of C types beside it, or as it is): the models' arithmetic
#: and the FMI wrapper's per-step calls (fmi_slave: doStep, get/set of the inputs and outputs).
#: lugre.py is not among them: the plant's stepper inlines its equations
#: (tests/test_plant_stepper.py).
COMPILED_MODULES = ("plant_model", "fuzzy", "control_laws", "friction_id", "afsmc_fast", "afsmc_identified",
                    "sensor_model", "signal_shapes", "fmi_slave")
#: the modules a model runs per step, where importing them is not enough to tell (the AFSMC
#: imports plant_model for its parameter defaults only); other models: those of
#: COMPILED_MODULES that they import
MODEL_COMPILED_MODULES = {"AFSMC": ("afsmc_fast", "afsmc_identified", "control_laws", "friction_id", "fuzzy",
                                    "fmi_slave"),
                          "PID": ("control_laws", "fmi_slave"), "SMC": ("control_laws", "fuzzy", "fmi_slave")}
#: C compiler flags of the compiled modules: IEEE arithmetic as Python's (no -ffast-math, no
#: FMA contraction, which would round differently), so results are bit-identical; -O1: as
#: fast as -O2 on Cython's output (measured on plant_model), in less than half the build time
COMPILE_FLAGS = ("-O1", "-fPIC", "-shared", "-fwrapv", "-fno-strict-aliasing", "-fno-fast-math",
                 "-ffp-contract=off", "-fexcess-precision=standard", "-DNDEBUG")
#: Cython compiler directives of the compiled modules (Python semantics kept: division by
#: zero raises, negative indices wrap)
CYTHON_DIRECTIVES = ("language_level=3", "cdivision=False", "binding=True",
                     "embedsignature=False")
#: set to 0 to build pure-Python FMUs only
COMPILE_ENV = "COSIM_COMPILE"
#: help texts of ``cosim build`` (cosim/build_user.py), here so that the command line's parser
#: does not import the user-script builder for the other commands
MODELS_HELP = ("built-in models to build (default: all) and/or paths of your own pythonfmu slave scripts "
               "(Model.py: built with the same post-processing, into the current folder unless --out)")
FMI_HELP = ("the FMI version(s) to build: 2 (FMI 2.0 co-simulation, the default: Model.fmu), 3 (FMI 3.0: "
            "Model_fmi3.fmu) or 2,3 (both, side by side)")
FILE_HELP = ("a file your script needs beside it (a module it imports, a data file); repeat for several. "
             "Bundled with every script given")


def _c_compiler() -> Optional[str]:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def compile_toolchain() -> Optional[str]:
    """'cython <version> / <cc>' when compiled modules can be built here, else None."""
    if os.environ.get(COMPILE_ENV, "1") == "0":
        return None
    return _toolchain(os.environ.get("CC"), os.environ.get("PATH"))


def _cython_version() -> Optional[str]:
    """The installed Cython's version, or None: read from its ``Shadow.py`` (where Cython
    keeps ``__version__``) without importing anything, else from its distribution's
    metadata (importlib.metadata, whose import costs more than the rest of this check;
    every run checks its FMUs against their sources)."""
    import importlib.util
    try:
        spec = importlib.util.find_spec("Cython")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None
    for folder in spec.submodule_search_locations or ():
        try:
            text = Path(folder, "Shadow.py").read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        m = re.search(r"""^__version__\s*=\s*["']([^"']+)["']""", text, re.M)
        if m:
            return m.group(1)
    try:
        from importlib.metadata import PackageNotFoundError, version
        try:
            return version("Cython")
        except PackageNotFoundError:
            return None
    except ImportError:  # pragma: no cover
        return None


@functools.lru_cache(maxsize=8)
def _toolchain(cc_env, path_env) -> Optional[str]:
    cython = _cython_version()
    if cython is None:
        return None
    cc = _c_compiler()
    include = sysconfig.get_paths().get("include") or ""
    if not cc or not os.path.isfile(os.path.join(include, "Python.h")):
        return None
    return f"cython {cython} / {os.path.basename(cc)}"


def source_digest(script: Path, fmi: int = 2) -> str:
    """SHA-256 over everything that goes into one FMU (script, shared package, shim, pythonfmu,
    and whether and for which interpreter its modules are compiled); for FMI 3.0 also the
    FMI 3.0 binary's sources, so that its bundled package has a name of its own."""
    import pythonfmu

    h = hashlib.sha256()
    extra = []
    if fmi == 3:
        from . import fmi3
        h.update(b"fmi3\0")
        extra = [p for p in fmi3.SOURCES if p != RUNTIME_HEADER]
    for path in [script, SHIM_SOURCE, RUNTIME_HEADER, *extra, *_package_files(SHARED_PACKAGE)]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(pythonfmu.__version__.encode())
    h.update(platform.machine().encode())
    h.update(repr((compile_toolchain(), sysconfig.get_config_var("EXT_SUFFIX"), COMPILED_MODULES,
                   COMPILE_FLAGS, CYTHON_DIRECTIVES)).encode())
    return h.hexdigest()


def imported_modules(script: Path, package: Path = SHARED_PACKAGE) -> list:
    """Modules of ``package`` that ``script`` imports, directly or through one another
    (read from the import statements, nothing imported)."""
    import ast

    def imports(path: Path, relative: bool) -> set:
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if relative and node.level == 1:
                    found.update([mod.split(".")[0]] if mod else [a.name for a in node.names])
                elif not relative and mod.startswith("fmu_sources.servo."):
                    found.add(mod.split(".")[2])
                elif not relative and mod == "fmu_sources.servo":
                    found.update(a.name for a in node.names)
            elif isinstance(node, ast.Import) and not relative:
                found.update(a.name.split(".")[2] for a in node.names if a.name.startswith("fmu_sources.servo."))
        return {m for m in found if (package / f"{m}.py").is_file()}

    todo, seen = sorted(imports(script, False) | imports(package / "__init__.py", True)), set()
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(sorted(imports(package / f"{m}.py", True) - seen))
    return sorted(seen)


def compile_cache_dir() -> Path:
    """Where compiled modules (and in ``shims/`` the shims' binaries) are kept between builds
    (keyed by their exact inputs, so any FMU folder may share it): ``$COSIM_COMPILE_CACHE`` or
    a per-user cache folder."""
    env = os.environ.get("COSIM_COMPILE_CACHE")
    if env:
        return Path(env)
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "servo-cosim" / "compiled"


def _compile_one(package_dir: Path, module: str, work: Path, cache: Optional[Path]) -> Path:
    """Compile ``package_dir/<module>.py`` (and its .pxd) into an extension module; return it."""
    ext = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    py = package_dir / f"{module}.py"
    key = hashlib.sha256()
    for part in (package_dir.name, module, py.read_bytes(), compile_toolchain(), ext, COMPILE_FLAGS,
                 CYTHON_DIRECTIVES, sys.version):
        key.update(repr(part).encode())
    for pxd in sorted(package_dir.glob("*.pxd")):
        key.update(pxd.name.encode() + pxd.read_bytes())
    key = key.hexdigest()[:32]
    cached = cache / f"{package_dir.name}.{module}.{key}{ext}" if cache else None
    if cached is not None and cached.is_file():
        return cached
    with _compile_lock(cached):         # another process compiling the same inputs: wait, take its binary
        if cached is not None and cached.is_file():
            return cached
        return _compile_new(package_dir, module, work, cached, ext)


#: how long a build waits for another process compiling the same module before compiling it too [s]
COMPILE_LOCK_WAIT_S = 300.0


@contextlib.contextmanager
def _compile_lock(cached: Optional[Path]):
    """Hold the lock of the compile cache's entry ``cached`` (``.<name>.lock`` beside it,
    ``fcntl.flock``: released when the holder ends, however it ends), so that processes
    building the same FMUs at once (a sweep's first cases, the test suite's workers) compile
    each module once. Without a cache, a writable cache folder or ``fcntl``, or after
    :data:`COMPILE_LOCK_WAIT_S`, the module is compiled without it (as before: the same
    binary, written by an atomic rename)."""
    if cached is None:
        yield
        return
    try:
        import fcntl
        cached.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(cached.with_name(f".{cached.name}.lock"), os.O_RDWR | os.O_CREAT, 0o666)
    except (ImportError, OSError):
        yield
        return
    try:
        deadline = time.monotonic() + COMPILE_LOCK_WAIT_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.05)
        yield
    finally:
        os.close(fd)


def _compile_new(package_dir: Path, module: str, work: Path, cached: Optional[Path], ext: str) -> Path:
    """Cython and the C compiler on ``package_dir/<module>.py``; the binary kept as ``cached``."""
    c_file = work / f"{module}.c"
    directives = [arg for d in CYTHON_DIRECTIVES for arg in ("-X", d)]
    # the path relative to the stage: the C file (and so the binary) does not name the temporary folder
    rel = f"{package_dir.name}/{module}.py"
    proc = subprocess.run([sys.executable, "-m", "cython", *directives, rel, "-o", str(c_file)],
                          capture_output=True, text=True, cwd=str(package_dir.parent))
    if proc.returncode != 0:
        raise BuildError(f"cython {module}.py failed:\n{proc.stdout}{proc.stderr}")
    out = work / f"{module}{ext}"
    cmd = [_c_compiler(), *COMPILE_FLAGS, f"-I{sysconfig.get_paths()['include']}", "-o", str(out), str(c_file)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling {module} failed: {' '.join(cmd)}\n{proc.stderr[-3000:]}")
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            tmp = cached.with_name(f".{cached.name}.{os.getpid()}.tmp")
            shutil.copyfile(out, tmp)
            os.replace(tmp, cached)
        except OSError:
            pass                                  # no cache: compiled again next time
    return out


def compile_modules(package_dir: Path, modules: Iterable[str], cache: Optional[Path] = None,
                    on_done=None) -> list:
    """Compile ``modules`` of the staged package ``package_dir`` into its ``_compiled/`` folder
    with the manifest ``fmu_sources/servo/compiled.py`` reads; return the names compiled.
    ``on_done(module, done, total)``, if given, is called as each module is compiled.

    Without Cython, a C compiler or Python's headers nothing is compiled (the FMU runs its
    pure modules) and a warning says so (unless ``COSIM_COMPILE=0`` asked for that); so does
    a compilation that fails, with the compiler's first lines.
    """
    import warnings
    modules = [m for m in modules if (package_dir / f"{m}.py").is_file()]
    if not modules:
        return []
    if compile_toolchain() is None:
        if os.environ.get(COMPILE_ENV, "1") != "0":
            warnings.warn("cosim build: Cython, a C compiler or Python's headers (Python.h) are missing: building "
                          "pure-Python FMUs, which give the same results several times slower (pip install cython; "
                          "install gcc and the Python development headers)", RuntimeWarning, stacklevel=2)
        return []
    from concurrent.futures import ThreadPoolExecutor, as_completed

    from fmu_sources.servo.compiled import FOLDER, MANIFEST
    folder = package_dir / FOLDER
    ext = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    with tempfile.TemporaryDirectory(prefix="compile_") as work:
        try:
            with ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
                jobs = {pool.submit(_compile_one, package_dir, m, Path(work), cache): m for m in modules}
                for done, job in enumerate(as_completed(jobs), 1):
                    job.result()
                    if on_done is not None:
                        on_done(jobs[job], done, len(modules))
                built = [job.result() for job in jobs]
        except (BuildError, OSError) as exc:
            lines = str(exc).splitlines()
            warnings.warn(f"cosim build: compiling the modules of {package_dir.name} failed, building a pure-Python "
                          f"FMU (same results, slower): {' | '.join(lines[:6])}", RuntimeWarning, stacklevel=2)
            return []
        folder.mkdir()
        for module, so in zip(modules, built):
            shutil.copyfile(so, folder / f"{module}{ext}")
    (folder / MANIFEST).write_text(json.dumps({"ext_suffix": ext, "modules": modules,
                                               "toolchain": compile_toolchain()}, indent=2, sort_keys=True) + "\n")
    return modules


def _unique_package(model: str, digest: str) -> str:
    return f"servo_{model.lower()}_{digest[:12]}"


def _stage(model: str, script: Path, digest: str, stage: Path) -> tuple:
    package = _unique_package(model, digest)
    text = script.read_text()
    staged_text, n = re.subn(r"\bfmu_sources\.servo\b", package, text)
    if n == 0:
        raise BuildError(f"{script}: imports nothing from fmu_sources.servo; not an FMU script of this project")
    if re.search(r"\bfmu_sources\b", staged_text):
        raise BuildError(f"{script}: may import only fmu_sources.servo (it is bundled into the FMU)")
    staged_script = stage / script.name
    staged_script.write_text(staged_text)
    shutil.copytree(SHARED_PACKAGE, stage / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so",
                                                                                  "*.c", "_compiled"))
    return staged_script, stage / package


def _model_class(model: str):
    module = importlib.import_module(f"fmu_sources.{model}")
    cls = getattr(module, model, None)
    if cls is None:
        raise BuildError(f"fmu_sources/{model}.py must define a class named {model}")
    return cls


def _c_string(text: str) -> str:
    """A C string literal for ``text`` (for -D definitions)."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _runtime_flags() -> list:
    """Compiler flags that tell the shims where the build's Python is (python_runtime.h)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    libpython = os.path.join(libdir, soname) if libdir and soname else soname
    paths = sysconfig.get_paths()
    pythonpath = os.pathsep.join(dict.fromkeys([paths["purelib"], paths["platlib"]]))
    defines = {"SHIM_LIBPYTHON": libpython, "SHIM_LIBPYTHON_SONAME": soname,
               "SHIM_PYTHONHOME": sys.base_prefix, "SHIM_PYTHONPATH": pythonpath}
    flags = [f"-DSHIM_PY_MAJOR={sys.version_info.major}", f"-DSHIM_PY_MINOR={sys.version_info.minor}"]
    include = _python_include()
    if include:
        # PyConfig start-up (errors reported, never an abort); types only, no link to libpython
        flags += ["-DSHIM_PYCONFIG", f"-I{include}"]
    return flags + [f"-D{k}={_c_string(v)}" for k, v in defines.items()]


def _python_include() -> Optional[str]:
    include = sysconfig.get_paths().get("include") or ""
    return include if include and os.path.isfile(os.path.join(include, "Python.h")) else None


def _compile_c(cmd: list, what: str) -> None:
    cc = cmd[0]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:              # $CC names no program (or one that cannot run)
        raise BuildError(f"the C compiler {cc!r} cannot be run ({e.strerror or e}); it is needed to build the "
                         f"{what}: install gcc, or set $CC to a C compiler") from None
    if proc.returncode != 0:
        raise BuildError(f"compiling the {what} failed: {' '.join(cmd)}\n{proc.stderr}")


#: the shims' binaries compiled in this process: cache key -> bytes (:func:`_compile_cached`)
_SHIM_BINARIES: dict = {}


def _compiler_identity(cc: str) -> Optional[tuple]:
    """(real path, size, modification time) of the compiler program ``cc``, or None when it
    cannot be found (then nothing is cached and the compilation itself reports it)."""
    found = shutil.which(cc)
    if not found:
        return None
    real = os.path.realpath(found)
    try:
        st = os.stat(real)
    except OSError:
        return None
    return real, st.st_size, st.st_mtime_ns


def _shim_key(cmd: list, out: Path) -> Optional[str]:
    """The cache key of a shim compilation ``cmd`` (which writes ``out``): the command with the
    output's place left out, the compiler program's identity, every source and header of
    ``cosim/shim/`` and the interpreter (whose headers the shims include); None if the
    compiler cannot be found."""
    ident = _compiler_identity(cmd[0])
    if ident is None:
        return None
    h = hashlib.sha256()
    h.update(repr(([a if a != str(out) else "<out>" for a in cmd], ident, sys.version, sys.executable)).encode())
    for path in sorted((PACKAGE_ROOT / "shim").iterdir()):
        if path.suffix in (".c", ".h"):
            h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:32]


def _compile_cached(cmd: list, what: str, out: Path, cache: bool = True) -> Path:
    """``_compile_c(cmd)`` writing ``out``, or the same bytes from an earlier compilation of the
    same inputs (:func:`_shim_key`): kept in this process and in ``<compile cache>/shims/`` as
    ``<what>.<key>.<sha256 of the binary>.so`` (a damaged entry does not match its name and is
    compiled again). The compiler gives the same bytes for the same inputs (the builds are
    reproducible), so a cached binary is the one a compilation would give; ``cache=False``
    compiles and keeps nothing."""
    out = Path(out)
    key = _shim_key(cmd, out) if cache else None
    if key is None:
        _compile_c(cmd, what)
        return out
    data = _SHIM_BINARIES.get(key)
    folder, stem = compile_cache_dir() / "shims", re.sub(r"\W+", "_", what.lower())
    if data is None:
        for entry in folder.glob(f"{stem}.{key}.*.so") if folder.is_dir() else ():
            try:
                blob = entry.read_bytes()
            except OSError:
                continue
            if hashlib.sha256(blob).hexdigest()[:16] == entry.name.split(".")[-2]:
                data = blob
                break
    if data is not None:
        _SHIM_BINARIES[key] = data
        out.write_bytes(data)
        with contextlib.suppress(OSError):
            os.chmod(out, 0o755)                  # as the compiler writes it
        return out
    _compile_c(cmd, what)
    data = out.read_bytes()
    _SHIM_BINARIES[key] = data
    try:
        folder.mkdir(parents=True, exist_ok=True)
        entry = folder / f"{stem}.{key}.{hashlib.sha256(data).hexdigest()[:16]}.so"
        tmp = entry.with_name(f".{entry.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, entry)
    except OSError:
        pass                                      # no cache folder: compiled again next time
    return out


def compile_shim(out: Path, cache: bool = True) -> Path:
    """Compile the FMI shim into ``out`` with the system C compiler (the same bytes from the
    shim cache when it was compiled from the same inputs before, :func:`_compile_cached`)."""
    cc = _c_compiler()
    if not cc:
        raise BuildError("a C compiler (cc or gcc) is needed to build the FMI shim; install gcc")
    cmd = [cc, "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", *_runtime_flags(),
           "-o", str(out), str(SHIM_SOURCE), "-ldl"]
    return _compile_cached(cmd, "FMI shim", out, cache)


def compile_fmi3_binaries(out_dir: Path, cache: bool = True) -> tuple:
    """Compile the FMI 3.0 front (cosim/shim/fmi3_shim.c) and the bridge to the Python slave
    (cosim/shim/fmi3_bridge.c, against Python.h's limited API) into ``out_dir``; return both paths
    (each from the shim cache when compiled from the same inputs before, :func:`_compile_cached`)."""
    from . import fmi3
    cc = _c_compiler()
    if not cc:
        raise BuildError("a C compiler (cc or gcc) is needed to build the FMI 3.0 binary; install gcc")
    include = _python_include()
    if include is None:
        raise BuildError("Python's headers (Python.h) are needed to build the FMI 3.0 binary; install the Python "
                         "development headers (python3-dev)")
    front, bridge = Path(out_dir) / "fmi3_front.so", Path(out_dir) / "fmi3_bridge.so"
    common = [cc, "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall"]
    _compile_cached([*common, *_runtime_flags(), "-o", str(front), str(fmi3.FRONT_SOURCE), "-ldl"],
                    "FMI 3.0 front", front, cache)
    # no -lpython: its symbols come from the process (a Python host) or the libpython the front loads
    _compile_cached([*common, f"-I{include}", "-o", str(bridge), str(fmi3.BRIDGE_SOURCE)], "FMI 3.0 bridge",
                    bridge, cache)
    return front, bridge


def _purge_modules(names: Iterable[str]) -> None:
    names = list(names)
    for key in list(sys.modules):
        if any(key == n or key.startswith(n + ".") for n in names):
            del sys.modules[key]
    # and the finder of a staged package's compiled modules (fmu_sources/servo/compiled.py)
    sys.meta_path[:] = [f for f in sys.meta_path if getattr(f, "package", None) not in names]


_PYC_COMPILER = r"""
import os, py_compile, sys
root = sys.argv[1]
for rel in sys.stdin.read().splitlines():
    src = os.path.join(root, rel)
    cfile = os.path.join(os.path.dirname(src), "__pycache__",
                         os.path.basename(rel)[:-3] + "." + sys.implementation.cache_tag + ".pyc")
    py_compile.compile(src, cfile=cfile, dfile=rel, doraise=True,
                       invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
"""


def bytecode_entries(entries: dict) -> dict:
    """``__pycache__`` entries for the ``resources/**.py`` of an FMU: bytecode of this Python,
    validated by the hash of its source (not by a time stamp, which extraction does not
    keep), so that an importer that extracts the FMU afresh imports the modules without
    compiling them. Compiled in a fresh interpreter, so that the bytes depend on the sources
    only (a reproducible build); another Python version ignores them."""
    sources = sorted(n for n in entries if n.startswith("resources/") and n.endswith(".py"))
    if not sources:
        return {}
    with tempfile.TemporaryDirectory(prefix="pyc_") as tmp:
        for name in sources:
            path = Path(tmp) / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(entries[name])
        proc = subprocess.run([sys.executable, "-I", "-c", _PYC_COMPILER, tmp], input="\n".join(sources),
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"compiling the FMU's Python sources to bytecode failed:\n{proc.stderr[-2000:]}")
        return {p.relative_to(tmp).as_posix(): p.read_bytes() for p in sorted(Path(tmp).rglob("*.pyc"))}


def _rewrite_archive(raw: Path, dest: Path, model: str, shim: Optional[Path], info: dict,
                     fmi3_binaries: Optional[tuple] = None) -> None:
    """Write the FMU ``dest`` from pythonfmu's archive ``raw``: the FMI 2.0 shim in front of
    pythonfmu's binary, or with ``fmi3_binaries`` (front, bridge) the FMI 3.0 FMU made from
    it (cosim/fmi3.py); bytecode and build_info.json added; reproducible."""
    entries = {}
    with zipfile.ZipFile(raw) as zf:
        for item in zf.infolist():
            if item.is_dir():
                continue
            entries[item.filename] = zf.read(item)
    entries.update(bytecode_entries(entries))
    linux = f"binaries/linux64/{model}.so"
    if fmi3_binaries is not None:
        from . import fmi3
        entries = fmi3.convert_entries(entries, model, info["source_digest"], *fmi3_binaries)
    elif shim is not None and linux in entries:
        entries[f"binaries/linux64/{model}_pythonfmu.so"] = entries[linux]
        entries[linux] = shim.read_bytes()
    entries[BUILD_INFO] = (json.dumps(info, indent=2, sort_keys=True) + "\n").encode()
    with zipfile.ZipFile(dest, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(entries):
            zi = zipfile.ZipInfo(name, date_time=FIXED_DATE)
            zi.compress_type = zipfile.ZIP_DEFLATED
            zi.external_attr = (0o755 if name.startswith("binaries/") else 0o644) << 16
            zi.create_system = 3
            zf.writestr(zi, entries[name])


def validate(fmu: Path, name: Optional[str] = None) -> None:
    """Raise :class:`BuildError` listing every problem fmpy's validation finds."""
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(fmu))
    if problems:
        raise BuildError(f"{name or fmu.name} failed validation:\n  " + "\n  ".join(problems))


@contextlib.contextmanager
def _folder_lock(folder: Path):
    """Exclusive lock on ``folder`` across processes (advisory, fcntl), so that concurrent
    ``ensure_fmus`` calls (parallel runs, sweep workers) build each FMU once."""
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: atomic replace still keeps files whole
        yield
        return
    # the lock is on the folder itself: no lock file is left in it (a user's build folder)
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _stage_line(stage: str, fmu: str, position: Optional[tuple], text: str, *args, part: float = 0.0) -> None:
    """One INFO record of ``cosim.build`` for a stage of an FMU's build; its ``extra`` fields
    (``stage``: compile, package or validate; ``fmu``; ``position``: (index, total) of the FMU
    in the build, or None; ``part``: how much of the stage is done, 0 to 1) let a terminal draw
    them as one progress line."""
    LOG.info(text, *args, extra={"stage": stage, "fmu": fmu, "position": position, "part": part})


def fmu_filename(model: str, fmi: int = 2) -> str:
    """``AFSMC.fmu`` (FMI 2.0) or ``AFSMC_fmi3.fmu`` (FMI 3.0): both fit in one folder."""
    if fmi == 3:
        from . import fmi3
        return fmi3.fmu_name(model)
    return f"{model}.fmu"


def _check_fmi(fmi) -> int:
    if isinstance(fmi, bool) or fmi not in FMI_VERSIONS:
        from .errors import ConfigError
        raise ConfigError(f"fmi={fmi!r}: the FMI versions built are 2 (FMI 2.0, the default) and 3 (FMI 3.0)")
    return int(fmi)


def parse_fmi_versions(text: str) -> tuple:
    """``"2"``, ``"3"``, ``"2,3"`` (or ``"3 2"``, ``"2.0"``) -> the versions, in order, each once;
    ConfigError (one line) for anything else."""
    from .errors import ConfigError
    items = [x for x in re.split(r"[,\s]+", str(text).strip()) if x]
    versions = []
    for item in items:
        v = {"2": 2, "2.0": 2, "3": 3, "3.0": 3}.get(item)
        if v is None:
            raise ConfigError(f"--fmi {text}: the FMI versions are 2 and 3 (--fmi 3, or --fmi 2,3 for both)")
        if v not in versions:
            versions.append(v)
    if not versions:
        raise ConfigError("--fmi '': give 2, 3 or 2,3")
    return tuple(versions)


def build_fmu(model: str, out_dir: Path, script: Optional[Path] = None, shim: Optional[Path] = None, *,
              position: Optional[tuple] = None, fmi: int = 2) -> Path:
    """Build, post-process and validate one FMU; return its path in ``out_dir``: FMI 2.0
    (``<model>.fmu``, the default) or with ``fmi=3`` FMI 3.0 (``<model>_fmi3.fmu``), from the
    same slave class (cosim/fmi3.py). Each stage (compiling its modules, packaging,
    validating) is one INFO record of logger ``cosim.build`` (:func:`_stage_line`);
    ``position`` = (index, total) places it in a build of several."""
    from pythonfmu import FmuBuilder
    from fmu_sources.servo.documentation import render

    fmi = _check_fmi(fmi)
    script = script or SOURCES / f"{model}.py"
    digest = source_digest(script, fmi)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"build_{model}_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        # FMI 3.0: a package name of its own (an FMI 2.0 FMU of the model in the same process
        # must not share it), independent of the FMI 3.0 binary's sources (compiled modules cached)
        package_key = digest if fmi == 2 else hashlib.sha256(b"fmi3\0" + source_digest(script).encode()).hexdigest()
        staged_script, package_dir = _stage(model, script, package_key, stage)
        wanted = [m for m in imported_modules(script)
                  if m in MODEL_COMPILED_MODULES.get(model, COMPILED_MODULES)]
        if wanted:
            _stage_line("compile", model, position, "compiling %s's modules (%s)", model, ", ".join(wanted))
        compiled = compile_modules(package_dir, wanted, compile_cache_dir(), on_done=lambda m, done, n: _stage_line(
            "compile", model, position, "compiled %s (%d of %d modules of %s)", m, done, n, model, part=done / n))
        _stage_line("package", model, position, "packaging %s", fmu_filename(model, fmi))
        docs = tmp / "documentation"
        docs.mkdir()
        (docs / "index.html").write_text(render(_model_class(model)))
        fmi3_binaries = None
        if fmi == 3:
            fmi3_binaries = compile_fmi3_binaries(tmp)
        elif shim is None and sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
            shim = compile_shim(tmp / "shim.so")
        try:
            raw = FmuBuilder.build_FMU(staged_script, dest=tmp / "raw", project_files=[package_dir],
                                       documentation_folder=docs,
                                       canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                                       # the model code and the Python runtime run inside the
                                       # importing process (libpython loaded as a library): no tool
                                       needsExecutionTool=False)
        finally:
            _purge_modules([model, package_dir.name])
            while str(stage) in sys.path:
                sys.path.remove(str(stage))
        import pythonfmu
        info = {"model": model, "source_digest": digest, "pythonfmu": pythonfmu.__version__,
                "package": package_dir.name, "compiled_modules": compiled}
        if fmi == 3:
            info["fmi_version"] = "3.0"
        dest = out_dir / fmu_filename(model, fmi)
        # written and validated under a private name, then renamed: a reader (another
        # process) sees the previous FMU or the new one, never a partial or unvalidated file
        from .output import FILE_MODE, remove_stale
        remove_stale(out_dir)           # the partial FMU of a build that was killed
        fd, name = tempfile.mkstemp(prefix=f".{model}.{os.getpid()}-", suffix=".fmu.tmp", dir=out_dir)
        try:
            os.fchmod(fd, FILE_MODE)     # readable as any built file (mkstemp: 0600), for a shared cache
        except OSError:
            pass
        os.close(fd)
        part = Path(name)
        try:
            _rewrite_archive(Path(raw), part, model, shim, info, fmi3_binaries)
            _stage_line("validate", model, position, "validating %s", dest.name)
            validate(part, dest.name)
            os.replace(part, dest)
        finally:
            part.unlink(missing_ok=True)
    return dest


def built_digest(fmu: Path) -> Optional[str]:
    """The source digest recorded in an FMU built here, or None."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(BUILD_INFO))["source_digest"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def builtin_model(name: str, fmi: int = 2) -> tuple:
    """(model, FMI version) of a built-in FMU name: ``AFSMC`` is that model in version ``fmi``,
    ``AFSMC_fmi3`` its FMI 3.0 FMU whatever ``fmi`` (a system can mix the two); ConfigError
    naming the known models otherwise."""
    from . import fmi3
    models = discover_models()
    if name in models:
        return name, fmi
    if name.endswith(fmi3.SUFFIX) and name[:-len(fmi3.SUFFIX)] in models:
        return name[:-len(fmi3.SUFFIX)], 3
    from .errors import ConfigError
    raise ConfigError(f"unknown built-in model {name!r}; known: {', '.join(models)} (FMI 2.0 by default; "
                      f"<model>{fmi3.SUFFIX} for a model's FMI 3.0 FMU)")


def ensure_fmus(names: Iterable[str], fmu_dir: Optional[Path] = None, fmi: int = 2) -> dict:
    """Return name -> FMU path, building those missing or built from other sources. A name is
    a built-in model (in FMI version ``fmi``: 2, the default, or 3: ``<model>_fmi3.fmu``) or a
    model's FMI 3.0 FMU by its name ``<model>_fmi3`` (:func:`builtin_model`)."""
    fmi = _check_fmi(fmi)
    fmu_dir = Path(fmu_dir) if fmu_dir else default_fmu_dir()
    models = discover_models()
    names = list(dict.fromkeys(names))
    wanted = {name: builtin_model(name, fmi) for name in names}
    digests = {name: source_digest(models[m], v) for name, (m, v) in wanted.items()}
    files = {name: fmu_dir / fmu_filename(m, v) for name, (m, v) in wanted.items()}
    todo = [n for n in names if built_digest(files[n]) != digests[n]]
    if todo:        # a first run (or changed sources): tens of seconds, said before, not after
        LOG.info("building %d FMU%s (%s) into %s: once, up to about a minute on a first run, which also "
                 "compiles the models' modules", len(todo), "" if len(todo) == 1 else "s",
                 ", ".join(files[n].stem for n in todo), fmu_dir)
    result = {}
    for name in names:
        fmu = files[name]
        model, version = wanted[name]
        if name in todo:
            with _folder_lock(fmu_dir):
                if built_digest(fmu) != digests[name]:      # not built meanwhile by another process
                    t0 = time.perf_counter()
                    build_fmu(model, fmu_dir, models[model], position=(todo.index(name), len(todo)), fmi=version)
                    LOG.info("built and validated %s (%d of %d, %.0f s)", fmu.name, todo.index(name) + 1,
                             len(todo), time.perf_counter() - t0)
        result[name] = fmu
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="build_fmus.py", allow_abbrev=False, description=(
        "Build every FMU in fmu_sources/ (or the ones named), post-process and validate them."))
    parser.add_argument("models", nargs="*", help="models to build (default: all)")
    parser.add_argument("--out", "-o", default=None,
                        help="output folder (default: the folder 'cosim run' takes its FMUs from, $COSIM_FMU_DIR "
                             "or ~/.cache/servo-cosim/fmus)")
    parser.add_argument("--fmi", default="2", metavar="VERSIONS", help=FMI_HELP)
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = default_fmu_dir()
    from .errors import ConfigError
    from .output import check_writable_folder
    try:
        versions = parse_fmi_versions(args.fmi)
        args.out = check_writable_folder("--out", args.out)
    except ConfigError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    models = discover_models()
    unknown = [m for m in args.models if m not in models]
    if unknown:
        print(f"{parser.prog}: error: unknown model(s) {', '.join(unknown)}; known: {', '.join(models)}", file=sys.stderr)
        return 2
    try:
        for model in args.models or models:
            for fmi in versions:
                path = build_fmu(model, args.out, models[model], fmi=fmi)
                print(f"built and validated {path}")
    except BuildError as exc:
        print(f"{parser.prog}: build failed: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
