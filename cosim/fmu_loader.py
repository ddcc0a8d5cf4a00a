"""Loading FMI 2.0 and FMI 3.0 Co-Simulation FMUs through fmpy, and checking a System against them.

FMI 3.0 (``ModelInfo.fmi_version`` "3.0"): its types are named as FMI 2.0's in ``VarInfo``
(Float64 is "Real", Int32 "Integer"), so a system checks and connects the same way; the
instance is an fmpy ``FMU3Slave``, the start and stop time go to fmi3EnterInitializationMode,
and the per-step calls are fmi3SetFloat64 / fmi3GetFloat64 / fmi3DoStep (cosim/fmi_calls.py).
Messages name the FMI function of the FMU's version.

Contract:
  * ``ModelInfo.read(path)`` reads a modelDescription once: variables by name (value
    reference, causality, type), inputs / outputs / parameters in modelDescription order,
    direct feedthrough per output, and the file's sha256.
    Feedthrough rule (FMI 2.0 ModelStructure/Outputs): an output whose Unknown has
    ``dependencies=""`` has no direct feedthrough; an absent attribute means it may
    depend on all inputs (feedthrough); a list means feedthrough iff it names an input.
  * ``check_system(system, models)`` raises ``ConfigError`` (one line, valid names and
    nearest match) for unknown variables/parameters, wrong causality, non-Real types,
    values beyond the declared min/max, and a fraction or a boolean for an Integer
    parameter or a Real one of declaredType ``IntegerValuedReal`` (whole numbers only).
  * Archives (``check_archive``, ``safe_extract``): before anything runs, ``ModelInfo.read``
    refuses with one line (ConfigError) a file that is not a zip, an entry whose name is
    absolute, has a drive letter, a ``..`` component or a backslash, a link entry, more
    than ``MAX_MEMBERS`` entries or more than ``MAX_UNCOMPRESSED_BYTES`` uncompressed, a
    missing or malformed modelDescription.xml, and an FMU without a binary for this
    platform (``binaries/<fmpy.platform>/<modelIdentifier><ext>``). Extraction validates
    every member again, writes regular files only, and stops at the size cap (sizes in
    the zip directory can lie).
  * Output bounds: ``FmuInstance.set_limits`` gives each output a bound on |value|
    (default ``DEFAULT_OUTPUT_LIMIT``; system ``[limits]``); an output that is not finite
    or beyond its bound stops the run (SimulationError, status 'non-finite' or
    'out-of-bounds', naming instance, variable, value, bound and time).
  * ``FmuInstance`` owns one instance: the FMU extracted into a private temp dir,
    an ``FMU2Slave``, log lines captured in a bounded deque. Every FMI call goes through
    methods that turn a failure into ``SimulationError`` naming the instance, the FMI
    function, the status, the time and the last log lines. ``close()`` terminates (if
    initialised), frees the instance, empties the interpreter holder of a pythonfmu 0.7
    binary (its exit-time write into freed memory, ``_empty_pythonfmu_holder``) and removes
    the temp dir; each part is guarded, so it is safe to call in a ``finally`` whatever
    state the instance is in.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import math
import os
import shutil
import stat
import zipfile
from ctypes import byref
from operator import le as _le
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Mapping

import numpy as np

from .boundary import check_regular_file, quote
from .errors import ConfigError, SimulationError, suggest
from .output import process_temp_dir
from .system import DEFAULT_OUTPUT_LIMIT, System, split_ref

STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]
LOG_LINES_KEPT = 50
LOG_LINES_IN_MESSAGE = 5
_TRACEBACK = "] Traceback (most recent call last):"
#: caps of an archive (FMU or SSP): total uncompressed size and number of entries
MAX_UNCOMPRESSED_BYTES = 1 << 30
MAX_MEMBERS = 10_000
#: declaredType names of Real variables that take whole numbers only (this project's
#: FMUs declare their counts, switches and seeds with the first)
INTEGER_VALUED_TYPES = ("IntegerValuedReal",)
_BINARY_EXT = {"linux64": ".so", "linux32": ".so", "darwin64": ".dylib", "win64": ".dll", "win32": ".dll"}
#: FMI 3.0 type -> the FMI 2.0 name VarInfo.type uses
FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Enumeration"}
#: FMI version -> what its functions are called in messages
FMI_FUNCTIONS = {
    2: {"instantiate": "fmi2Instantiate", "setup": "fmi2SetupExperiment", "enter": "fmi2EnterInitializationMode",
        "exit": "fmi2ExitInitializationMode", "set_real": "fmi2SetReal", "set_integer": "fmi2SetInteger",
        "set_boolean": "fmi2SetBoolean", "get_real": "fmi2GetReal", "step": "fmi2DoStep"},
    3: {"instantiate": "fmi3InstantiateCoSimulation", "setup": "fmi3EnterInitializationMode",
        "enter": "fmi3EnterInitializationMode", "exit": "fmi3ExitInitializationMode", "set_real": "fmi3SetFloat64",
        "set_integer": "fmi3SetInt32", "set_boolean": "fmi3SetBoolean", "get_real": "fmi3GetFloat64",
        "step": "fmi3DoStep"},
}


def check_member_name(info: zipfile.ZipInfo, archive: Path) -> PurePosixPath:
    """The member's path, checked: relative, no '..', no backslash or drive, not a link."""
    name = info.filename
    p = PurePosixPath(name)
    mode = info.external_attr >> 16
    if not name or name.startswith(("/", "\\")) or p.is_absolute() or (len(name) > 1 and name[1] == ":"):
        raise ConfigError(f"{archive.name}: refusing archive entry with an absolute path: {quote(name)}")
    if ".." in p.parts or "\\" in name or "\0" in name:
        raise ConfigError(f"{archive.name}: refusing archive entry with '..' or '\\' in its path: {quote(name)}")
    if stat.S_ISLNK(mode):
        raise ConfigError(f"{archive.name}: refusing link entry in the archive: {quote(name)}")
    if mode and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)) and stat.S_IFMT(mode):
        raise ConfigError(f"{archive.name}: refusing special-file entry in the archive: {quote(name)}")
    return p


def check_archive(path: str | Path, what: str = "FMU") -> list[tuple[zipfile.ZipInfo, PurePosixPath]]:
    """Open ``path`` as a zip and check every entry (see module docstring); ConfigError otherwise."""
    path = check_regular_file(path, f"{what} file")      # a FIFO or a device: refused, never opened
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except zipfile.BadZipFile:
        raise ConfigError(f"{path}: not an {what} (not a zip archive)") from None
    except (NotImplementedError, zipfile.LargeZipFile, EOFError, ValueError) as e:   # a crafted header
        kind = what if what.endswith("archive") else f"{what} archive"
        raise ConfigError(f"{path.name}: broken {kind}: {' '.join(str(e).split())}") from None
    except OSError as e:
        raise ConfigError(f"cannot read {what} file {path}: {e.strerror or e}") from None
    if len(infos) > MAX_MEMBERS:
        raise ConfigError(f"{path.name}: {len(infos)} archive entries exceed the limit of {MAX_MEMBERS}")
    members = [(i, check_member_name(i, path)) for i in infos]
    total = sum(i.file_size for i in infos)
    if total > MAX_UNCOMPRESSED_BYTES:
        raise ConfigError(f"{path.name}: {total} bytes uncompressed exceed the limit of "
                          f"{MAX_UNCOMPRESSED_BYTES} bytes")
    return members


def safe_extract(path: str | Path, dest: str | Path, what: str = "FMU") -> Path:
    """Extract ``path`` into the existing folder ``dest``: checked names, regular files
    only, at most MAX_UNCOMPRESSED_BYTES really written. ConfigError on any problem (one
    line naming the archive and, for a broken compressed stream, the entry)."""
    import zlib
    try:
        import lzma
        stream_errors: tuple = (zlib.error, lzma.LZMAError)
    except ImportError:  # pragma: no cover - a Python built without lzma
        stream_errors = (zlib.error,)
    path, dest = Path(path), Path(dest)
    root = dest.resolve()
    written = 0
    entry = None
    try:
        members = check_archive(path, what)
        with zipfile.ZipFile(path) as zf:
            for info, p in members:
                entry = info.filename
                target = root.joinpath(*p.parts)
                if os.path.commonpath([root, target.resolve()]) != str(root):
                    raise ConfigError(f"{path.name}: refusing archive entry outside the folder: {quote(info.filename)}")
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "xb") as dst:
                    while True:
                        chunk = src.read(1 << 20)
                        if not chunk:
                            break
                        written += len(chunk)
                        if written > MAX_UNCOMPRESSED_BYTES:
                            raise ConfigError(f"{path.name}: more than {MAX_UNCOMPRESSED_BYTES} bytes uncompressed")
                        dst.write(chunk)
    except ConfigError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, NotImplementedError, *stream_errors) as e:
        where = f" (entry {quote(entry)})" if entry is not None else ""
        kind = what if what.endswith("archive") else f"{what} archive"
        raise ConfigError(f"{path.name}: broken {kind}{where}: {e}") from None
    except FileExistsError as e:
        raise ConfigError(f"{path.name}: archive entry appears twice: {e.filename}") from None
    except (OSError, RuntimeError) as e:
        raise ConfigError(f"{path.name}: cannot extract: {e}") from None
    return dest


def _bound(text) -> float | None:
    """A min/max attribute as a float (None if absent or not a finite number)."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


#: vendor annotation that marks a min/max as exclusive (written by fmu_sources/servo/fmi_slave.py):
#: <ScalarVariable name="R"><Real min="0"/><Annotations><Tool name="servo-cosim">
#: <Range minExclusive="true"/></Tool></Annotations></ScalarVariable>
EXCLUSIVE_BOUNDS_TOOL = "servo-cosim"


def exclusive_bounds(path: Path) -> dict[str, tuple[bool, bool]]:
    """Variable name -> (min exclusive, max exclusive) from the FMU's vendor annotations
    (empty for an FMU without them; FMI bounds are inclusive otherwise)."""
    import xml.etree.ElementTree as ET
    out = {}
    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return out
    for sv in root.iterfind("ModelVariables/*"):       # FMI 2.0 ScalarVariable/Tool, FMI 3.0 <type>/Annotation
        r = sv.find(f"Annotations/Tool[@name='{EXCLUSIVE_BOUNDS_TOOL}']/Range")
        if r is None:
            r = sv.find(f"Annotations/Annotation[@type='{EXCLUSIVE_BOUNDS_TOOL}']/Range")
        if r is not None and sv.get("name"):
            out[sv.get("name")] = (r.get("minExclusive") == "true", r.get("maxExclusive") == "true")
    return out


def within_limits(values: list, limits: list, min_limit: float) -> bool:
    """True if every ``|values[i]| <= limits[i]`` (False for NaN); ``min_limit = min(limits)``.

    One C call first: the Euclidean norm bounds every |value| and is NaN or inf if one is,
    so ``hypot(*values) <= min_limit`` (with a margin of 1e-12 for its rounding) proves the
    bounds; only otherwise each value is compared with its bound.
    """
    if math.hypot(*values) <= min_limit * (1.0 - 1e-12):
        return True
    return all(map(_le, map(abs, values), limits))


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class VarInfo:
    name: str
    vr: int
    causality: str
    type: str
    min: float | None = None     # the modelDescription's min / max (inclusive), if declared
    max: float | None = None
    min_exclusive: bool = False  # the bound itself refused (vendor annotation, see exclusive_bounds)
    max_exclusive: bool = False
    whole: bool = False          # a Real of declaredType INTEGER_VALUED_TYPES: whole numbers only


#: ModelInfo.read's memory of files read in this process (oldest dropped beyond this many)
READ_CACHE_ENTRIES = 64
_READ_CACHE: dict = {}


@dataclass
class ModelInfo:
    """What the master needs from one modelDescription.xml."""
    path: Path
    model_name: str
    model_identifier: str
    guid: str
    fmi_version: str
    variables: dict[str, VarInfo]
    inputs: list[str]
    outputs: list[str]
    parameter_names: list[str]
    feedthrough: dict[str, bool]
    sha256: str
    description: Any = field(default=None, repr=False)

    @classmethod
    def read(cls, path: str | Path) -> "ModelInfo":
        """The ModelInfo of the FMU file ``path`` (ConfigError with one line if it cannot
        run here). A file read before in this process with the same content (its SHA-256,
        which ModelInfo records anyway) is not parsed again: a run reads its FMUs once to
        check the system and again to run it."""
        path = Path(path)
        if not path.exists():
            raise ConfigError(f"FMU file not found: {path}")
        members = check_archive(path, "FMU")      # a folder, a FIFO or a device named as such; no zip at once
        try:
            key = (str(path.resolve()), sha256_of(path))
        except OSError as e:
            raise ConfigError(f"cannot read FMU file {path}: {e.strerror or e}") from None
        cached = _READ_CACHE.get(key)
        if cached is not None:
            return dataclasses.replace(cached, path=path)
        info = cls._read(path, key[1], members)
        if len(_READ_CACHE) >= READ_CACHE_ENTRIES:
            _READ_CACHE.pop(next(iter(_READ_CACHE)))
        _READ_CACHE[key] = info
        return info

    @classmethod
    def _read(cls, path: Path, sha256: str, members: list) -> "ModelInfo":
        import fmpy
        names = {info.filename for info, _ in members}
        if "modelDescription.xml" not in names:
            raise ConfigError(f"{path}: not an FMU (no modelDescription.xml in the archive)")
        try:
            md = fmpy.read_model_description(str(path), validate=False)
        except Exception as e:
            raise ConfigError(f"cannot read modelDescription of {path}: {' '.join(str(e).split())}") from None
        fmi3 = md.fmiVersion.startswith("3.")
        if not (md.fmiVersion.startswith("2.") or fmi3):
            raise ConfigError(f"{path}: FMI version {md.fmiVersion} is not supported (FMI 2.0 and 3.0)")
        if md.coSimulation is None:
            raise ConfigError(f"{path}: not a Co-Simulation FMU (no CoSimulation element)")
        ident = md.coSimulation.modelIdentifier
        if not ident or "/" in ident or "\\" in ident or ident in (".", ".."):
            raise ConfigError(f"{path}: invalid modelIdentifier {quote(ident)}")
        plat = fmpy.platform_tuple if fmi3 else fmpy.platform
        binary = f"binaries/{plat}/{ident}{_BINARY_EXT.get(fmpy.platform, '.so')}"
        if binary not in names:
            have = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                           and n.split("/")[1]})
            raise ConfigError(f"{path}: no binary for this platform ({binary} missing; the FMU has binaries for: "
                              f"{', '.join(have) or 'none'})")
        exclusive = exclusive_bounds(path)

        def kind(v):        # FMI 3.0 types by their FMI 2.0 names (Float32, Int8 ... stay as they are)
            return FMI3_TYPES.get(v.type, v.type) if fmi3 else v.type
        variables = {v.name: VarInfo(v.name, v.valueReference, v.causality, kind(v), _bound(v.min), _bound(v.max),
                                     *exclusive.get(v.name, (False, False)),
                                     whole=kind(v) == "Real"
                                     and getattr(v.declaredType, "name", None) in INTEGER_VALUED_TYPES)
                     for v in md.modelVariables}
        inputs = [v.name for v in md.modelVariables if v.causality == "input" and kind(v) == "Real"]
        outputs = [v.name for v in md.modelVariables if v.causality == "output" and kind(v) == "Real"]
        params = [v.name for v in md.modelVariables if v.causality == "parameter"]
        input_set = {v.name for v in md.modelVariables if v.causality == "input"}
        ft = {o: True for o in outputs}
        for u in md.outputs:
            if u.variable is None or u.variable.name not in ft:
                continue
            if u.dependencies is None:
                ft[u.variable.name] = True
            else:
                ft[u.variable.name] = any(dv.name in input_set for dv in u.dependencies)
        return cls(path=path, model_name=md.modelName, model_identifier=md.coSimulation.modelIdentifier,
                   guid=md.guid, fmi_version=md.fmiVersion, variables=variables, inputs=inputs,
                   outputs=outputs, parameter_names=params, feedthrough=ft, sha256=sha256,
                   description=md)

    @property
    def columns(self) -> list[str]:
        """Recorded variables: Real inputs then Real outputs, each in modelDescription
        order (``inputs``/``outputs`` hold Real variables only: only Real is supported for
        connections, sources and recording; other types are ignored unless referenced)."""
        return self.inputs + self.outputs


def check_system(system: System, models: Mapping[str, ModelInfo]) -> None:
    """Check every variable and parameter name of ``system`` against the FMUs.

    Every problem is collected and all are reported in one ConfigError (one line, the
    problems joined by ``; ``), so that an FMU that does not fit shows its whole mismatch at
    once. A suggested name for an input is one that nothing else feeds yet."""
    problems: list[str] = []
    fed = system.fed_inputs()

    def var(ref: str, what: str, causality: str | tuple[str, ...]) -> VarInfo | None:
        inst, name = split_ref(ref, what)
        info = models[inst]
        causalities = (causality,) if isinstance(causality, str) else causality
        pool = [n for n, v in info.variables.items() if v.causality in causalities
                and not (causalities == ("input",) and f"{inst}.{n}" in fed)]
        if name not in info.variables:
            problems.append(f"{what} {quote(ref)}: instance '{inst}' ({info.model_name}) has no variable '{name}'"
                            f"{suggest(name, pool)}")
            return None
        v = info.variables[name]
        if v.causality not in causalities:
            problems.append(f"{what} {quote(ref)}: '{name}' of instance '{inst}' is {v.causality}, not "
                            f"{' or '.join(causalities)}{suggest(name, pool)}")
            return None
        return v

    def real(v: VarInfo | None, ref: str, what: str) -> None:
        if v is not None and v.type != "Real":
            problems.append(f"{what} {quote(ref)} has type {v.type}: only Real variables can be connected, fed or "
                            "recorded")

    for c in system.connections:
        real(var(c.source, "connection source", "output"), c.source, "connection source")
        real(var(c.target, "connection target", "input"), c.target, "connection target")
    for s in system.sources:
        for tgt in s.targets:
            real(var(tgt, "source target", "input"), tgt, "source target")
    for ref in system.unconnected:
        var(ref, "unconnected", "input")
    for col in dict.fromkeys(system.referenced_columns()):
        real(var(col, "column", ("input", "output")), col, "column")
    for ref in system.limits:
        if ref != "default":
            real(var(ref, "limit", "output"), ref, "limit")
    if problems:
        raise ConfigError("; ".join(problems))
    for inst, spec in system.instances.items():
        info = models[inst]
        for p, value in spec.parameters.items():
            if p not in info.parameter_names:
                raise ConfigError(f"instance '{inst}' ({info.model_name}) has no parameter '{p}'"
                                  f"{suggest(p, info.parameter_names)}")
            t = info.variables[p].type
            if t == "Integer" and (isinstance(value, bool) or float(value) != int(value)):
                raise ConfigError(f"parameter {inst}.{p} is Integer, got {quote(value)}")
            if info.variables[p].whole and (isinstance(value, bool) or float(value) != round(float(value))):
                raise ConfigError(f"parameter {inst}.{p} takes whole numbers only (declaredType "
                                  f"{INTEGER_VALUED_TYPES[0]} in {info.path.name}), got {quote(value)}"
                                  f"{_range_hint(info.variables[p])}")
            if t == "Real" and isinstance(value, bool):      # --set plant.R=true ran with R = 1
                raise ConfigError(f"parameter {inst}.{p} is Real, got {str(value).lower()}: give a number"
                                  f"{_range_hint(info.variables[p])}")
            if t == "Boolean" and not isinstance(value, bool) and value not in (0, 1):
                raise ConfigError(f"parameter {inst}.{p} is Boolean, got {quote(value)}")
            if t not in ("Real", "Integer", "Boolean"):
                raise ConfigError(f"parameter {inst}.{p} has type {t}: only Real, Integer and Boolean parameters can be set")
            v = info.variables[p]
            lo, hi = v.min, v.max
            x = float(value)
            below = lo is not None and not (x > lo if v.min_exclusive else x >= lo)
            above = hi is not None and not (x < hi if v.max_exclusive else x <= hi)
            if t != "Boolean" and (below or above):
                raise ConfigError(f"parameter {inst}.{p} = {quote(value)} is out of range; allowed range: "
                                  f"{_allowed(v)} (from {info.path.name})")


def unfed_inputs(system: System, models: Mapping[str, ModelInfo]) -> list[tuple[str, Any]]:
    """``(instance.input, start value)`` of every input of every instance that no connection
    or source feeds and that ``system.unconnected`` does not declare: the FMU holds it at its
    start value (None when it declares none) for the whole run."""
    fed = system.fed_inputs() | set(system.unconnected)
    out = []
    for inst, info in models.items():
        starts = {v.name: _start_value(v.start) for v in getattr(info.description, "modelVariables", ())}
        for name, v in info.variables.items():
            if v.causality == "input" and f"{inst}.{name}" not in fed:
                out.append((f"{inst}.{name}", starts.get(name)))
    return out


def _start_value(text):
    """A modelDescription start value (text, or None) as a number where it is one."""
    if text is None:
        return None
    if str(text).lower() in ("true", "false"):
        return str(text).lower() == "true"
    try:
        return float(text)
    except (TypeError, ValueError):
        return str(text)


def unfed_warning(unfed: list[tuple[str, Any]]) -> str:
    """One line naming every unfed input and the value it is held at."""
    items = [f"{ref} (held at {'its start value' if start is None else f'{start:g}' if isinstance(start, float) else start})"
             for ref, start in unfed]
    return (f"{'input' if len(unfed) == 1 else 'inputs'} fed by no connection or source: {', '.join(items)}; "
            "the FMU keeps each at that value for the whole run (declare an input fed by nothing on purpose "
            "in the system's 'unconnected' list to silence this)")


def _allowed(v: VarInfo) -> str:
    """The declared range of ``v`` as text ("0 < R <= 10"; "" if it has no bound)."""
    lo, hi, p = v.min, v.max, v.name
    lo_op, hi_op = ("<" if v.min_exclusive else "<="), ("<" if v.max_exclusive else "<=")
    if lo is not None and hi is not None:
        return f"{lo:g} {lo_op} {p} {hi_op} {hi:g}"
    if lo is not None:
        return f"{p} {'>' if v.min_exclusive else '>='} {lo:g}"
    return f"{p} {hi_op} {hi:g}" if hi is not None else ""


def _range_hint(v: VarInfo) -> str:
    allowed = _allowed(v)
    return f"; allowed: {allowed}" if allowed else ""


# One logger and one pair of memory callbacks for the whole process, never freed: fmpy's
# printf proxy (fmpy.logging.addLoggerProxy) keeps the LAST logger it was given in a C
# static, and an FMU may call its callbacks after the Python object that created them is
# gone; per-instance ctypes thunks then become dangling pointers (heap corruption seen
# at process exit). Messages reach the right instance through componentEnvironment.
_LOG_SINKS: dict = {}
#: slaves of instances that failed with error/fatal, never released (see FmuInstance.close)
_KEEP_ALIVE: list = []
_CALLBACK_THUNKS: dict = {}


def _dispatch_log(env, instance_name, status, category, message) -> None:
    sink = _LOG_SINKS.get(env or 0)
    if sink is not None:
        sink(env, instance_name, status, category, message)


def _callbacks_for(sink):
    """fmi2CallbackFunctions whose logger reaches ``sink``; returns (callbacks, key)."""
    from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
    if not _CALLBACK_THUNKS:
        _CALLBACK_THUNKS["logger"] = fmi2CallbackLoggerTYPE(_dispatch_log)
        _CALLBACK_THUNKS["allocate"] = fmi2CallbackAllocateMemoryTYPE(calloc)
        _CALLBACK_THUNKS["free"] = fmi2CallbackFreeMemoryTYPE(free)
    key = id(sink)
    _LOG_SINKS[key] = sink
    cb = fmi2CallbackFunctions()
    cb.logger = _CALLBACK_THUNKS["logger"]
    cb.allocateMemory = _CALLBACK_THUNKS["allocate"]
    cb.freeMemory = _CALLBACK_THUNKS["free"]
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
    except Exception:  # pragma: no cover - the proxy only formats variadic messages
        pass
    return cb, key


def _empty_pythonfmu_holder(slave) -> None:
    """Call the FMU library's ``finalizePythonInterpreter`` where it exports one (a binary
    built by pythonfmu 0.7 without our shim); never raises.

    Such a library keeps its interpreter holder in a static ``shared_ptr`` that is destroyed
    twice at process exit: once by the C++ static destructors, then again by its own
    ``__attribute__((destructor))`` finaliser, which assigns to the destroyed pointer and
    decrements a count inside freed memory (valgrind: invalid read in
    finalizePythonInterpreter). Depending on the heap, that aborts the process after the
    run ("corrupted double-linked list", rc -6), once its results are written. The library
    stays loaded (see ``close``), so the master empties the holder itself once the instance
    is gone: both later rounds then find it empty. In a Python process the interpreter is
    not the library's, so nothing is finalised. Our own FMUs do the same in their shim,
    whose exported symbols do not include this one.
    """
    try:
        finalize = getattr(slave.dll, "finalizePythonInterpreter")
    except Exception:
        return
    try:
        finalize.restype = None
        finalize.argtypes = []
        finalize()
    except Exception:  # pragma: no cover - a foreign symbol of that name that fails
        pass


class FmuInstance:
    """One running FMU instance (see module docstring)."""

    #: folder for the extracted FMU (None: the system's temporary folder)
    temp_root: str | None = None

    def __init__(self, name: str, info: ModelInfo):
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave
        self.name = name
        self.info = info
        self.fmi = 3 if info.fmi_version.startswith("3") else 2
        self.fn = FMI_FUNCTIONS[self.fmi]     # the FMI functions' names, for messages
        self._stop_time = None
        self._log_key = None
        self.log: collections.deque[str] = collections.deque(maxlen=LOG_LINES_KEPT)
        self.time = float("nan")          # current communication time, for messages
        self._instantiated = False
        self._initialised = False
        self._broken: str | None = None   # "error"/"fatal" after such a status
        self.slave = None
        # cosim_<name>_<pid>-<start>_<random>: the folders of a killed run are removed by
        # the next process that makes one (cosim.output.process_temp_dir)
        self.unzip_dir = process_temp_dir(name, self.temp_root)
        cwd = os.getcwd()
        try:
            safe_extract(info.path, self.unzip_dir)
            try:
                self.slave = (FMU3Slave if self.fmi == 3 else FMU2Slave)(
                    guid=info.guid, unzipDirectory=self.unzip_dir, modelIdentifier=info.model_identifier,
                    instanceName=name)
            finally:
                # fmpy changes into the binaries folder to load the library and does not
                # change back when loading fails
                os.chdir(cwd)
        except BaseException as e:
            self._remove_dir()
            if not isinstance(e, Exception):
                raise
            raise SimulationError(f"instance '{name}': cannot load {info.path}: {' '.join(str(e).split())}",
                                  instance=name, function="load") from None
        cb, self._log_key = _callbacks_for(self._on_log)
        self._callbacks = cb  # keep alive as long as the instance
        # value references of the inputs and outputs, set and read together every step
        self.in_vr = [info.variables[n].vr for n in info.inputs]
        self.out_vr = [info.variables[n].vr for n in info.outputs]
        self.n_in, self.n_out = len(self.in_vr), len(self.out_vr)
        self.set_limits({})

    # ------------------------------------------------------------------ internals
    def _on_log3(self, env, status, category, message) -> None:
        """fmi3LogMessageCallback (no instance name)."""
        self._on_log(env, None, status, category, message)

    def _on_log(self, env, instance_name, status, category, message) -> None:
        label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        cat = category.decode("utf-8", "replace") if category else ""
        msg = message.decode("utf-8", "replace") if message else ""
        self.log.append(f"[{label}{'/' + cat if cat else ''}] {' '.join(msg.split())}")

    def _remove_dir(self) -> None:
        shutil.rmtree(self.unzip_dir, ignore_errors=True)

    def last_log(self, n: int = LOG_LINES_IN_MESSAGE) -> list[str]:
        """The last ``n`` lines of the FMU's log for a one-line message, without the Python
        tracebacks it logged (a user's FMU logs one at debug level before its error line,
        which names the file and line); ``log_lines`` keeps them all."""
        return [line for line in self.log if _TRACEBACK not in line[:60]][-n:]

    def fail(self, function: str, status: str, detail: str = "") -> SimulationError:
        """Build the SimulationError for a failed call of ``function`` at self.time."""
        lines = self.last_log()
        log = " | ".join(lines) if lines else "(no log lines)"
        at = f" at t={quote(self.time)} s" if self.time == self.time else ""     # not before setup
        msg = (f"instance '{self.name}' ({self.info.model_name}): {function} returned status "
               f"'{status}'{at}{(': ' + detail) if detail else ''}; last FMU log: {log}")
        return SimulationError(msg, instance=self.name, function=function, status=status,
                               time=self.time, log_lines=list(self.log))

    def _call(self, function: str, fn, *args):
        from fmpy.fmi1 import FMICallException
        try:
            return fn(*args)
        except FMICallException as e:
            raise self._status_failure(e.function or function, e.status) from None
        except SimulationError:
            raise
        except Exception as e:
            raise self.fail(function, "exception", f"{type(e).__name__}: {e}") from None

    def _bind_hot_calls(self) -> None:
        """Bind the per-step calls (fmi2SetReal of the inputs, fmi2GetReal of the outputs,
        fmi2DoStep) to the library's functions with their arguments prebuilt
        (:func:`cosim.fmi_calls.calls_for`: from C where it can, else through ctypes): the
        same C calls fmpy makes, without its per-call wrapper. A status above warning goes
        through :meth:`_status_failure`, as fmpy's FMICallException does."""
        from .fmi_calls import calls_for
        self._use_calls(calls_for(self.slave.dll, self.slave.component, self.in_vr, self.out_vr, self.fmi))

    def _use_calls(self, calls) -> None:
        """Make ``calls`` (:mod:`cosim.fmi_calls`) this instance's per-step calls; their bound
        methods are kept too, one attribute lookup less on every call."""
        self._calls = calls
        self._set, self._get, self._step = calls.set, calls.get, calls.step

    def _status_failure(self, function: str, status: int) -> SimulationError:
        """The SimulationError for an FMI status above warning; error and fatal mark the
        instance broken."""
        name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        if status >= 3:          # error/fatal: FMI allows no terminate afterwards
            self._broken = name
        return self.fail(function, name)

    # ------------------------------------------------------------------ lifecycle
    def create(self) -> None:
        """fmi2Instantiate / fmi3InstantiateCoSimulation, once (``instantiate`` calls it if it
        was not called before)."""
        if self._instantiated:
            return
        try:
            if self.fmi == 3:
                self._call(self.fn["instantiate"], self.slave.instantiate, False, True, False, False, self._on_log3)
            else:
                self._call("fmi2Instantiate", self.slave.instantiate, False, self._callbacks, True)
        except SimulationError as e:
            if not e.log_lines:
                raise
            # fmpy says only "Failed to instantiate model"; the FMU's log says why
            raise self.fail(self.fn["instantiate"], "refused", "the FMU returned no instance") from None
        self._instantiated = True
        self._bind_hot_calls()

    def instantiate(self, start_time: float, stop_time: float) -> None:
        self.time = start_time
        self.create()
        if self.fmi == 3:        # FMI 3.0 has no setup: the times go to fmi3EnterInitializationMode
            self._stop_time = stop_time
            return
        self._call("fmi2SetupExperiment", self.slave.setupExperiment, None, start_time, stop_time)

    def enter_initialization(self) -> None:
        if self.fmi == 3:
            self._call(self.fn["enter"], self.slave.enterInitializationMode, None, self.time, self._stop_time)
        else:
            self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)
        self._initialised = True

    def exit_initialization(self) -> None:
        self._call(self.fn["exit"], self.slave.exitInitializationMode)

    def set_parameters(self, params: Mapping[str, Any]) -> None:
        for name, value in params.items():
            v = self.info.variables[name]
            three = self.fmi == 3
            if v.type == "Real":
                self._call(self.fn["set_real"], self.slave.setFloat64 if three else self.slave.setReal, [v.vr],
                           [float(value)])
            elif v.type == "Integer":
                self._call(self.fn["set_integer"], self.slave.setInt32 if three else self.slave.setInteger, [v.vr],
                           [int(value)])
            else:
                self._call(self.fn["set_boolean"], self.slave.setBoolean, [v.vr], [bool(value)])

    def set_inputs(self, values) -> None:
        """Set all inputs (modelDescription order) to ``values`` (a sequence of floats):
        one fmi2SetReal."""
        if self.n_in:
            status = self._set(values)
            if status > 1:
                raise self._status_failure(self.fn["set_real"], status)

    def set_limits(self, limits: Mapping[str, float], default: float = DEFAULT_OUTPUT_LIMIT) -> None:
        """Bound |output| <= limit: ``limits`` maps output name -> bound, others get ``default``."""
        self.out_limit = [float(limits.get(o, default)) for o in self.info.outputs]
        self._min_limit = min(self.out_limit, default=math.inf)

    def get_outputs(self) -> list:
        """All outputs (modelDescription order) as a new list of floats, read by one
        fmi2GetReal; SimulationError if one is not finite or beyond its bound (``set_limits``)."""
        if not self.n_out:
            return []
        values = self._get()
        if values is None:
            raise self._status_failure(self.fn["get_real"], self._calls.status)
        if not within_limits(values, self.out_limit, self._min_limit):
            raise self.output_failure(values)
        return values

    def output_failure(self, values) -> SimulationError:
        """The SimulationError for the first output in ``values`` that is not finite
        (status 'non-finite') or beyond its bound (status 'out-of-bounds')."""
        buf, names = np.array(values, dtype=float), self.info.outputs
        get = getattr(self, "fn", FMI_FUNCTIONS[2])["get_real"]     # (cosim.direct borrows this method)
        if not np.all(np.isfinite(buf)):
            i = int(np.flatnonzero(~np.isfinite(buf))[0])
            return self.fail(get, "non-finite", f"output '{names[i]}' = {quote(float(buf[i]))}")
        i = int(np.flatnonzero(np.abs(buf) > np.array(self.out_limit))[0])
        return self.fail(get, "out-of-bounds",
                         f"output '{names[i]}' = {quote(float(buf[i]))} is beyond its bound "
                         f"|{names[i]}| <= {quote(float(self.out_limit[i]))} (system [limits]; "
                         f"the run is stopped as diverged)")

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        status = self._step(t, h)       # noSetFMUStatePriorToCurrentPoint = fmi2True
        if status > 1:
            raise self._status_failure(self.fn["step"], status)

    def close(self) -> None:
        """terminate (if initialised) + freeInstance + remove the temp dir; never raises."""
        if self.slave is not None and self._instantiated:
            if self._initialised and self._broken is None:
                try:
                    self.slave.terminate()
                except Exception:
                    pass
            try:
                # fmi2FreeInstance, but keep the shared library loaded: a pythonfmu binary
                # that was unloaded (dlclose) while Python objects it created are still
                # alive (e.g. an exception traceback after fmi2Fatal) crashes the process
                # at garbage collection. The file is deleted; the mapping stays until exit.
                if self._broken != "fatal":
                    if self.fmi == 3:
                        self.slave.fmi3FreeInstance(self.slave.component)
                    else:
                        self.slave.fmi2FreeInstance(self.slave.component)
            except Exception:
                pass
            self._instantiated = False
        if self.slave is not None:
            _empty_pythonfmu_holder(self.slave)
        if self._broken is not None and self.slave is not None:
            _KEEP_ALIVE.append(self.slave)
        self.slave = None
        _LOG_SINKS.pop(self._log_key, None)
        self._remove_dir()
