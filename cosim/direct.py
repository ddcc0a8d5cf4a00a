"""The ``direct`` backend: the project's own FMU classes run in-process, without the FMI layer.

``cosim run --backend direct`` (``run_system(..., backend="direct")``) drives the same
slave classes that the FMUs bundle (``fmu_sources/<Model>.py``), imported as ordinary
Python objects, through the same master (:class:`cosim.loop.CoSimulation`). It is meant
for debugging with a Python debugger (breakpoints in ``fmu_sources/servo``) and as the
baseline that shows what the FMI layer (ctypes, fmpy, pythonfmu's C++ wrapper, the C
shim) costs.

Contract of :class:`DirectInstance` (the same interface as
:class:`cosim.fmu_loader.FmuInstance`, the same semantics as pythonfmu's binary):

* the slave is instantiated as ``Model(instance_name=..., resources=..., visible=False)``
  and driven through the methods pythonfmu's binary calls: ``setup_experiment``,
  ``enter_initialization_mode``, ``exit_initialization_mode``, ``set_real`` /
  ``get_real`` (and ``set_integer`` / ``set_boolean`` for parameters), ``do_step``,
  ``terminate``;
* variables are addressed by the value references of the FMU's modelDescription (the
  ``ModelInfo`` the master read); at instantiation every one is checked against the
  in-process class (same name, same reference), so the two backends cannot drift apart;
* after every call the slave's log queue is drained into the instance's log (the
  same ``[status/category] message`` lines as the FMI path); a call during which the
  slave logged an error, or a ``do_step`` returning False, becomes the same
  :class:`~cosim.errors.SimulationError` (same message) as the FMI path gives with the
  C shim; an exception escaping the slave becomes status ``fatal`` (chained, so the
  traceback shows where);
* only the project's built-in models run directly: an instance whose ``fmu`` is a file
  is refused (one line, :class:`~cosim.errors.ConfigError`) unless the file is an FMU
  built here from exactly the current sources (``resources/build_info.json``);
* a model's FMI 3.0 FMU (``AFSMC_fmi3``, ``--fmi 3``) runs the same class as its FMI 2.0 FMU,
  so the rows are the same; the instance stands for the FMU whose modelDescription the
  master read, and its failures name that FMU's FMI functions (fmi3DoStep, as the FMI
  path says them);
* ``DirectInstance(..., compiled=True)`` runs the slave class bundled in the instance's FMU
  (its package, with the compiled modules the FMU ships, see ``fmu_sources/servo/compiled.py``)
  instead of ``fmu_sources/``: the same arithmetic as the FMI backend, for measuring what
  the FMI layer alone costs (benchmarks/budget.py).
"""
from __future__ import annotations

import atexit
import collections
import importlib
import importlib.util
import json
import shutil
import sys
import zipfile
from pathlib import Path
from typing import Any, Mapping

from .errors import ConfigError, SimulationError
from .fmu_loader import FMI_FUNCTIONS, LOG_LINES_KEPT, STATUS_NAMES, FmuInstance, ModelInfo, within_limits

BACKENDS = ("fmi", "direct")
#: default of ``DirectInstance(compiled=...)``: False, the classes of fmu_sources/ (for a
#: debugger); benchmarks set True to run, in-process, the classes and compiled modules the
#: FMUs bundle, so that FMI / direct measures the FMI layer alone on the same arithmetic
COMPILED = False
_FMI_STATUS_ERROR = 3


def _builtin_models() -> dict:
    from .build import discover_models
    return discover_models()


def direct_model_name(system, instance: str) -> str:
    """The built-in model an instance runs in-process, or ConfigError (one line). A model's
    FMI 3.0 FMU (``AFSMC_fmi3``, or its file built here) runs the same class as its FMI 2.0 FMU."""
    spec = system.instances[instance]
    models = _builtin_models()
    path = system.fmu_path(instance)
    if path is None:
        from .build import builtin_model
        try:
            return builtin_model(spec.fmu)[0]
        except ConfigError:
            raise ConfigError(f"--backend direct: instance '{instance}': unknown built-in model "
                              f"{spec.fmu!r}; known: {', '.join(models)}") from None
    from .build import built_digest, source_digest
    digest = built_digest(Path(path))
    for name, script in models.items():
        if digest is not None and digest in (source_digest(script), source_digest(script, 3)):
            return name
    raise ConfigError(f"--backend direct: instance '{instance}' uses the FMU file {path}, which was not "
                      f"built from this project's current sources; only the built-in models "
                      f"({', '.join(models)}) run in-process (use --backend fmi)")


def check_direct(system) -> dict:
    """Instance -> built-in model name for every instance, or ConfigError."""
    return {name: direct_model_name(system, name) for name in system.instances}


def model_class(model: str):
    """The slave class of ``fmu_sources/<model>.py``, imported in-process."""
    module = importlib.import_module(f"fmu_sources.{model}")
    return getattr(module, model)


_BUNDLED: dict = {}      # FMU path -> (extraction folder, package name)


def _remove_bundles() -> None:
    for folder, _ in _BUNDLED.values():
        shutil.rmtree(folder, ignore_errors=True)


def bundled_package(fmu: Path) -> tuple:
    """Import the package bundled in the FMU file ``fmu`` (its own copy of fmu_sources/servo,
    with the compiled modules it ships) in-process; return (package name, resources folder).
    ConfigError if the file holds no such package."""
    fmu = Path(fmu).resolve()
    if fmu not in _BUNDLED:
        try:
            with zipfile.ZipFile(fmu) as zf:
                package = json.loads(zf.read("resources/build_info.json"))["package"]
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise ConfigError(f"{fmu}: not an FMU built by this project ({type(exc).__name__}: {exc})") from None
        if not _BUNDLED:
            atexit.register(_remove_bundles)
        from .output import process_temp_dir     # a killed run's is removed by the next one
        folder = Path(process_temp_dir("direct"))
        from .fmu_loader import safe_extract
        safe_extract(fmu, folder)
        _BUNDLED[fmu] = (folder, package)
    folder, package = _BUNDLED[fmu]
    resources = folder / "resources"
    if package not in sys.modules:
        spec = importlib.util.spec_from_file_location(package, resources / package / "__init__.py",
                                                      submodule_search_locations=[str(resources / package)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[package] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[package]
            raise
    return package, resources


def bundled_class(model: str, fmu: Path):
    """The slave class of ``model`` as bundled in the FMU file ``fmu`` (see :func:`bundled_package`)."""
    package, resources = bundled_package(fmu)
    name = f"_cosim_direct_{package}"
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, resources / f"{model}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
    cls = getattr(module, model, None)
    if cls is None:
        raise ConfigError(f"{fmu}: holds no model {model}")
    return cls


class DirectInstance:
    """One in-process instance of a built-in model (see the module docstring)."""

    def __init__(self, name: str, info: ModelInfo, model: str, compiled: bool | None = None):
        self.name = name
        self.info = info
        self.model = model
        self.log: collections.deque[str] = collections.deque(maxlen=LOG_LINES_KEPT)
        self.time = float("nan")
        self._instantiated = False
        self._initialised = False
        self._broken: str | None = None
        self.slave = None
        compiled = COMPILED if compiled is None else compiled
        self._cls = bundled_class(model, info.path) if compiled else model_class(model)
        #: the FMI version of the FMU the instance stands for: its functions name the failures
        self.fmi = 3 if info.fmi_version.startswith("3") else 2
        self.fn = FMI_FUNCTIONS[self.fmi]
        self.in_vr = [info.variables[n].vr for n in info.inputs]
        self.out_vr = [info.variables[n].vr for n in info.outputs]
        self.set_limits({})

    # ------------------------------------------------------------------ internals
    last_log = FmuInstance.last_log
    fail = FmuInstance.fail
    output_failure = FmuInstance.output_failure

    set_limits = FmuInstance.set_limits

    def _drain_log(self) -> bool:
        """Move the slave's log messages into self.log; True if one had status >= error."""
        queue = self.slave.log_queue
        if not queue:
            return False
        error = False
        for m in queue:
            status = int(m.status)
            label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
            cat = m.category or ""
            self.log.append(f"[{label}{'/' + cat if cat else ''}] {' '.join(str(m.msg).split())}")
            error = error or status >= _FMI_STATUS_ERROR
        queue.clear()
        return error

    def _call(self, function: str, fn, *args):
        try:
            result = fn(*args)
        except Exception as e:
            raise self._fatal(function, e) from e
        if self._drain_log() or result is False:
            raise self._error(function)
        return result

    def _fatal(self, function: str, e: Exception) -> SimulationError:
        self._drain_log()
        self._broken = "fatal"
        return self.fail(function, "fatal", f"{type(e).__name__}: {e}")

    def _error(self, function: str) -> SimulationError:
        self._broken = "error"
        return self.fail(function, "error")

    def _check_variables(self) -> None:
        for vname, v in self.info.variables.items():
            if v.causality == "independent":      # FMI 3.0's time: the wrapper's, not the class's
                continue
            var = self.slave.vars.get(v.vr)
            if var is None or var.name != vname:
                raise SimulationError(
                    f"instance '{self.name}': the in-process class {self.model} does not match its FMU "
                    f"{self.info.path} (value reference {v.vr}: {vname!r} in the FMU, "
                    f"{getattr(var, 'name', None)!r} in the class); rebuild the FMUs",
                    instance=self.name, function="instantiate")

    # ------------------------------------------------------------------ lifecycle
    def instantiate(self, start_time: float, stop_time: float) -> None:
        self.time = start_time
        try:
            self.slave = self._cls(instance_name=self.name, resources=None, visible=False)
        except Exception as e:
            raise SimulationError(f"instance '{self.name}': cannot instantiate {self.model} in-process: "
                                  f"{type(e).__name__}: {e}", instance=self.name,
                                  function=self.fn["instantiate"]) from e
        if self.fmi == 3 and hasattr(self.slave, "fmi_version"):
            self.slave.fmi_version = 3           # as the FMI 3.0 bridge tells it (its messages)
        self._instantiated = True
        self._check_variables()
        self._call(self.fn["setup"], self.slave.setup_experiment, start_time, stop_time, None)

    def enter_initialization(self) -> None:
        self._call(self.fn["enter"], self.slave.enter_initialization_mode)
        self._initialised = True

    def exit_initialization(self) -> None:
        self._call(self.fn["exit"], self.slave.exit_initialization_mode)

    def set_parameters(self, params: Mapping[str, Any]) -> None:
        for name, value in params.items():
            v = self.info.variables[name]
            if v.type == "Real":
                self._call(self.fn["set_real"], self.slave.set_real, [v.vr], [float(value)])
            elif v.type == "Integer":
                self._call(self.fn["set_integer"], self.slave.set_integer, [v.vr], [int(value)])
            else:
                self._call(self.fn["set_boolean"], self.slave.set_boolean, [v.vr], [bool(value)])

    # The per-step calls: what _call does, inlined (one Python call into the slave each).
    def set_inputs(self, values) -> None:
        """Set all inputs (modelDescription order): one ``set_real`` of the whole vector."""
        if self.in_vr:
            slave = self.slave
            try:
                slave.set_real(self.in_vr, list(map(float, values)))
            except Exception as e:
                raise self._fatal(self.fn["set_real"], e) from e
            if slave.log_queue and self._drain_log():
                raise self._error(self.fn["set_real"])

    def get_outputs(self) -> list:
        """All outputs as a new list: one ``get_real``; the same checks and messages as
        :meth:`FmuInstance.get_outputs`."""
        if not self.out_vr:
            return []
        slave = self.slave
        try:
            values = list(map(float, slave.get_real(self.out_vr)))
        except Exception as e:
            raise self._fatal(self.fn["get_real"], e) from e
        if slave.log_queue and self._drain_log():
            raise self._error(self.fn["get_real"])
        if not within_limits(values, self.out_limit, self._min_limit):
            raise self.output_failure(values)
        return values

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        slave = self.slave
        try:
            ok = slave.do_step(t, h)
        except Exception as e:
            raise self._fatal(self.fn["step"], e) from e
        if (slave.log_queue and self._drain_log()) or ok is False:
            raise self._error(self.fn["step"])

    def close(self) -> None:
        """terminate (if initialised and not broken); never raises."""
        if self.slave is not None and self._instantiated and self._initialised and self._broken is None:
            try:
                self.slave.terminate()
            except Exception:
                pass
        self._instantiated = False
        self.slave = None


__all__ = ["BACKENDS", "DirectInstance", "bundled_class", "bundled_package", "check_direct", "direct_model_name", "model_class"]
