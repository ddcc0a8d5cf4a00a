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
2. runs pythonfmu's builder, with ``documentation/index.html`` generated from metadata;
3. replaces the Linux binary by ``cosim/shim/fmi2_shim.c`` compiled with the system C
   compiler, which forwards to pythonfmu's binary (shipped beside it) and returns
   fmi2Error when the slave logged an error (see the C file for why);
4. rewrites the archive reproducibly: sorted entries, fixed timestamps and permissions,
   no build time in the modelDescription (unless ``SOURCE_DATE_EPOCH`` is set) and a GUID
   derived from the interface, so two builds of the same sources are byte-identical;
5. validates the result with ``fmpy.validation.validate_fmu`` and fails on any problem.

:func:`ensure_fmus` builds the FMUs a run needs when they are missing or were built from
other sources (compared by digest, not by time stamps).
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from typing import Iterable, Optional

PACKAGE_ROOT = Path(__file__).resolve().parent
SOURCES = PACKAGE_ROOT.parent / "fmu_sources"
SHARED_PACKAGE = SOURCES / "servo"
SHIM_SOURCE = PACKAGE_ROOT / "shim" / "fmi2_shim.c"
BUILD_INFO = "resources/build_info.json"
FIXED_DATE = (1980, 1, 1, 0, 0, 0)


class BuildError(Exception):
    """An FMU could not be built or failed validation."""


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
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def source_digest(script: Path) -> str:
    """SHA-256 over everything that goes into one FMU (script, shared package, shim, pythonfmu)."""
    import pythonfmu

    h = hashlib.sha256()
    for path in [script, SHIM_SOURCE, *_package_files(SHARED_PACKAGE)]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(pythonfmu.__version__.encode())
    h.update(platform.machine().encode())
    return h.hexdigest()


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
    shutil.copytree(SHARED_PACKAGE, stage / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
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


def compile_shim(out: Path) -> Path:
    """Compile the FMI shim into ``out`` with the system C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BuildError("a C compiler (cc or gcc) is needed to build the FMI shim; install gcc")
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    libpython = os.path.join(libdir, soname) if libdir and soname else soname
    paths = sysconfig.get_paths()
    pythonpath = os.pathsep.join(dict.fromkeys([paths["purelib"], paths["platlib"]]))
    defines = {"SHIM_LIBPYTHON": libpython, "SHIM_LIBPYTHON_SONAME": soname,
               "SHIM_PYTHONHOME": sys.base_prefix, "SHIM_PYTHONPATH": pythonpath}
    flags = [f"-DSHIM_PY_MAJOR={sys.version_info.major}", f"-DSHIM_PY_MINOR={sys.version_info.minor}"]
    include = paths.get("include") or ""
    if include and os.path.isfile(os.path.join(include, "Python.h")):
        # PyConfig start-up (errors reported, never an abort); types only, no link to libpython
        flags += ["-DSHIM_PYCONFIG", f"-I{include}"]
    cmd = [cc, "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", *flags,
           *(f"-D{k}={_c_string(v)}" for k, v in defines.items()),
           "-o", str(out), str(SHIM_SOURCE), "-ldl"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the FMI shim failed: {' '.join(cmd)}\n{proc.stderr}")
    return out


def _purge_modules(names: Iterable[str]) -> None:
    for key in list(sys.modules):
        if any(key == n or key.startswith(n + ".") for n in names):
            del sys.modules[key]


def _rewrite_archive(raw: Path, dest: Path, model: str, shim: Optional[Path], info: dict) -> None:
    entries = {}
    with zipfile.ZipFile(raw) as zf:
        for item in zf.infolist():
            if item.is_dir():
                continue
            entries[item.filename] = zf.read(item)
    linux = f"binaries/linux64/{model}.so"
    if shim is not None and linux in entries:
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
    with open(folder / ".build.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def build_fmu(model: str, out_dir: Path, script: Optional[Path] = None, shim: Optional[Path] = None) -> Path:
    """Build, post-process and validate one FMU; return its path in ``out_dir``."""
    from pythonfmu import FmuBuilder
    from fmu_sources.servo.documentation import render

    script = script or SOURCES / f"{model}.py"
    digest = source_digest(script)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"build_{model}_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        staged_script, package_dir = _stage(model, script, digest, stage)
        docs = tmp / "documentation"
        docs.mkdir()
        (docs / "index.html").write_text(render(_model_class(model)))
        if shim is None and sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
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
                "package": package_dir.name}
        dest = out_dir / f"{model}.fmu"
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
            _rewrite_archive(Path(raw), part, model, shim, info)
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


def ensure_fmus(names: Iterable[str], fmu_dir: Optional[Path] = None) -> dict:
    """Return model name -> FMU path, building those missing or built from other sources."""
    fmu_dir = Path(fmu_dir) if fmu_dir else default_fmu_dir()
    models = discover_models()
    result = {}
    for name in names:
        if name not in models:
            from .errors import ConfigError
            raise ConfigError(f"unknown built-in model {name!r}; known: {', '.join(models)}")
        fmu = fmu_dir / f"{name}.fmu"
        digest = source_digest(models[name])
        if built_digest(fmu) != digest:
            with _folder_lock(fmu_dir):
                if built_digest(fmu) != digest:      # not built meanwhile by another process
                    build_fmu(name, fmu_dir, models[name])
        result[name] = fmu
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="build_fmus.py", description=(
        "Build every FMU in fmu_sources/ (or the ones named), post-process and validate them."))
    parser.add_argument("models", nargs="*", help="models to build (default: all)")
    parser.add_argument("--out", "-o", default=None,
                        help="output folder (default: the folder 'cosim run' takes its FMUs from, $COSIM_FMU_DIR "
                             "or ~/.cache/servo-cosim/fmus)")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = default_fmu_dir()
    from .errors import ConfigError
    from .output import check_writable_folder
    try:
        args.out = check_writable_folder("--out", args.out)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    models = discover_models()
    unknown = [m for m in args.models if m not in models]
    if unknown:
        print(f"error: unknown model(s) {', '.join(unknown)}; known: {', '.join(models)}", file=sys.stderr)
        return 2
    try:
        for model in args.models or models:
            path = build_fmu(model, args.out, models[model])
            print(f"built and validated {path}")
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
