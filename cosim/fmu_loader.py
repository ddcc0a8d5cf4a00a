"""Loading FMI 2.0 Co-Simulation FMUs through fmpy, and checking a System against them.

Contract:
  * ``ModelInfo.read(path)`` reads a modelDescription once: variables by name (value
    reference, causality, type), inputs / outputs / parameters in modelDescription order,
    direct feedthrough per output, and the file's sha256.
    Feedthrough rule (FMI 2.0 ModelStructure/Outputs): an output whose Unknown has
    ``dependencies=""`` has no direct feedthrough; an absent attribute means it may
    depend on all inputs (feedthrough); a list means feedthrough iff it names an input.
  * ``check_system(system, models)`` raises ``ConfigError`` (one line, valid names and
    nearest match) for unknown variables/parameters, wrong causality, non-Real types.
  * ``FmuInstance`` owns one instance: the FMU extracted into a private temp dir,
    an ``FMU2Slave``, log lines captured in a bounded deque. Every FMI call goes through
    methods that turn a failure into ``SimulationError`` naming the instance, the FMI
    function, the status, the time and the last log lines. ``close()`` terminates (if
    initialised), frees the instance and removes the temp dir; each part is guarded,
    so it is safe to call in a ``finally`` whatever state the instance is in.
"""

from __future__ import annotations

import collections
import hashlib
import shutil
import tempfile
from ctypes import POINTER, byref, c_double, c_uint
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError, SimulationError, suggest
from .system import System, split_ref

STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]
LOG_LINES_KEPT = 50
LOG_LINES_IN_MESSAGE = 5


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
        import fmpy
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"FMU file not found: {path}")
        try:
            md = fmpy.read_model_description(str(path), validate=False)
        except Exception as e:
            raise ConfigError(f"cannot read modelDescription of {path}: {e}") from None
        if not md.fmiVersion.startswith("2."):
            raise ConfigError(f"{path}: FMI version {md.fmiVersion} is not supported (FMI 2.0 only)")
        if md.coSimulation is None:
            raise ConfigError(f"{path}: not a Co-Simulation FMU (no CoSimulation element)")
        variables = {v.name: VarInfo(v.name, v.valueReference, v.causality, v.type) for v in md.modelVariables}
        inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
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
                   outputs=outputs, parameter_names=params, feedthrough=ft, sha256=sha256_of(path),
                   description=md)

    @property
    def columns(self) -> list[str]:
        """Recorded variables: Real inputs then Real outputs, each in modelDescription
        order (``inputs``/``outputs`` hold Real variables only: only Real is supported for
        connections, sources and recording; other types are ignored unless referenced)."""
        return self.inputs + self.outputs


def check_system(system: System, models: Mapping[str, ModelInfo]) -> None:
    """Check every variable and parameter name of ``system`` against the FMUs."""

    def var(ref: str, what: str, causality: str | tuple[str, ...]) -> VarInfo:
        inst, name = split_ref(ref, what)
        info = models[inst]
        causalities = (causality,) if isinstance(causality, str) else causality
        pool = [n for n, v in info.variables.items() if v.causality in causalities]
        if name not in info.variables:
            raise ConfigError(f"{what} {ref!r}: instance '{inst}' ({info.model_name}) has no variable '{name}'"
                              f"{suggest(name, pool)}")
        v = info.variables[name]
        if v.causality not in causalities:
            raise ConfigError(f"{what} {ref!r}: '{name}' of instance '{inst}' is {v.causality}, not "
                              f"{' or '.join(causalities)}{suggest(name, pool)}")
        return v

    def real(v: VarInfo, ref: str, what: str) -> None:
        if v.type != "Real":
            raise ConfigError(f"{what} {ref!r} has type {v.type}: only Real variables can be connected, fed or recorded")

    for c in system.connections:
        real(var(c.source, "connection source", "output"), c.source, "connection source")
        real(var(c.target, "connection target", "input"), c.target, "connection target")
    for s in system.sources:
        for tgt in s.targets:
            real(var(tgt, "source target", "input"), tgt, "source target")
    for col in system.referenced_columns():
        real(var(col, "column", ("input", "output")), col, "column")
    for inst, spec in system.instances.items():
        info = models[inst]
        for p, value in spec.parameters.items():
            if p not in info.parameter_names:
                raise ConfigError(f"instance '{inst}' ({info.model_name}) has no parameter '{p}'"
                                  f"{suggest(p, info.parameter_names)}")
            t = info.variables[p].type
            if t == "Integer" and (isinstance(value, bool) or float(value) != int(value)):
                raise ConfigError(f"parameter {inst}.{p} is Integer, got {value!r}")
            if t == "Boolean" and not isinstance(value, bool) and value not in (0, 1):
                raise ConfigError(f"parameter {inst}.{p} is Boolean, got {value!r}")
            if t not in ("Real", "Integer", "Boolean"):
                raise ConfigError(f"parameter {inst}.{p} has type {t}: only Real, Integer and Boolean parameters can be set")


# One logger and one pair of memory callbacks for the whole process, never freed: fmpy's
# printf proxy (fmpy.logging.addLoggerProxy) keeps the LAST logger it was given in a C
# static, and an FMU may call its callbacks after the Python object that created them is
# gone; per-instance ctypes thunks then become dangling pointers (heap corruption seen
# at process exit). Messages reach the right instance through componentEnvironment.
_LOG_SINKS: dict = {}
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


class FmuInstance:
    """One running FMU instance (see module docstring)."""

    def __init__(self, name: str, info: ModelInfo):
        import fmpy
        from fmpy.fmi2 import FMU2Slave
        self.name = name
        self.info = info
        self._log_key = None
        self.log: collections.deque[str] = collections.deque(maxlen=LOG_LINES_KEPT)
        self.time = float("nan")          # current communication time, for messages
        self._instantiated = False
        self._initialised = False
        self._broken: str | None = None   # "error"/"fatal" after such a status
        self.slave = None
        self.unzip_dir = tempfile.mkdtemp(prefix=f"cosim_{name}_")
        try:
            fmpy.extract(str(info.path), self.unzip_dir)
            self.slave = FMU2Slave(guid=info.guid, unzipDirectory=self.unzip_dir,
                                   modelIdentifier=info.model_identifier, instanceName=name)
        except Exception as e:
            self._remove_dir()
            raise SimulationError(f"instance '{name}': cannot load {info.path}: {e}", instance=name,
                                  function="load") from e
        cb, self._log_key = _callbacks_for(self._on_log)
        self._callbacks = cb  # keep alive as long as the instance
        # value-reference arrays and buffers for fast get/set of the recorded variables
        self.in_vr = self._vr_array(info.inputs)
        self.out_vr = self._vr_array(info.outputs)
        self.in_buf = np.zeros(len(info.inputs))
        self.out_buf = np.zeros(len(info.outputs))

    # ------------------------------------------------------------------ internals
    def _on_log(self, env, instance_name, status, category, message) -> None:
        label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        cat = category.decode("utf-8", "replace") if category else ""
        msg = message.decode("utf-8", "replace") if message else ""
        self.log.append(f"[{label}{'/' + cat if cat else ''}] {' '.join(msg.split())}")

    def _vr_array(self, names: list[str]):
        return (c_uint * len(names))(*[self.info.variables[n].vr for n in names])

    def _remove_dir(self) -> None:
        shutil.rmtree(self.unzip_dir, ignore_errors=True)

    def last_log(self, n: int = LOG_LINES_IN_MESSAGE) -> list[str]:
        return list(self.log)[-n:]

    def fail(self, function: str, status: str, detail: str = "") -> SimulationError:
        """Build the SimulationError for a failed call of ``function`` at self.time."""
        lines = self.last_log()
        log = " | ".join(lines) if lines else "(no log lines)"
        msg = (f"instance '{self.name}' ({self.info.model_name}): {function} returned status "
               f"'{status}' at t={self.time!r} s{(': ' + detail) if detail else ''}; last FMU log: {log}")
        return SimulationError(msg, instance=self.name, function=function, status=status,
                               time=self.time, log_lines=list(self.log))

    def _call(self, function: str, fn, *args):
        from fmpy.fmi1 import FMICallException
        try:
            return fn(*args)
        except FMICallException as e:
            status = STATUS_NAMES[e.status] if 0 <= e.status < len(STATUS_NAMES) else str(e.status)
            if e.status >= 3:          # error/fatal: FMI 2.0 allows no fmi2Terminate afterwards
                self._broken = status
            raise self.fail(e.function or function, status) from None
        except SimulationError:
            raise
        except Exception as e:
            raise self.fail(function, "exception", f"{type(e).__name__}: {e}") from None

    # ------------------------------------------------------------------ lifecycle
    def instantiate(self, start_time: float, stop_time: float) -> None:
        self.time = start_time
        self._call("fmi2Instantiate", self.slave.instantiate, False, self._callbacks, True)
        self._instantiated = True
        self._call("fmi2SetupExperiment", self.slave.setupExperiment, None, start_time, stop_time)

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)
        self._initialised = True

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def set_parameters(self, params: Mapping[str, Any]) -> None:
        for name, value in params.items():
            v = self.info.variables[name]
            if v.type == "Real":
                self._call("fmi2SetReal", self.slave.setReal, [v.vr], [float(value)])
            elif v.type == "Integer":
                self._call("fmi2SetInteger", self.slave.setInteger, [v.vr], [int(value)])
            else:
                self._call("fmi2SetBoolean", self.slave.setBoolean, [v.vr], [bool(value)])

    def set_inputs(self, values: np.ndarray) -> None:
        """Set all inputs (modelDescription order) to ``values``."""
        n = len(self.in_buf)
        if n:
            self.in_buf[:] = values
            self._call("fmi2SetReal", self.slave.fmi2SetReal, self.slave.component, self.in_vr, n,
                       self.in_buf.ctypes.data_as(POINTER(c_double)))

    def get_outputs(self) -> np.ndarray:
        """Read all outputs (modelDescription order); SimulationError if one is not finite."""
        n = len(self.out_buf)
        if n:
            self._call("fmi2GetReal", self.slave.fmi2GetReal, self.slave.component, self.out_vr, n,
                       self.out_buf.ctypes.data_as(POINTER(c_double)))
            if not np.all(np.isfinite(self.out_buf)):
                bad = [self.info.outputs[i] for i in np.flatnonzero(~np.isfinite(self.out_buf))]
                raise self.fail("fmi2GetReal", "non-finite",
                                f"output '{bad[0]}' = {self.out_buf[self.info.outputs.index(bad[0])]!r}")
        return self.out_buf.copy()

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        self._call("fmi2DoStep", self.slave.doStep, t, h, True)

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
                self.slave.fmi2FreeInstance(self.slave.component)
            except Exception:
                pass
            self._instantiated = False
        self.slave = None
        _LOG_SINKS.pop(self._log_key, None)
        self._remove_dir()
