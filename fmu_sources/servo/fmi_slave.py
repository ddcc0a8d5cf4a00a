"""Thin FMI 2.0 Co-Simulation wrapper shared by the project's FMUs.

:class:`ServoSlave` turns tables of metadata into a pythonfmu ``Fmi2Slave``:

* every :class:`~.parameters.Parameter` of ``PARAMETERS`` becomes a fixed parameter with
  unit, description, start value and (inclusive) min/max;
* every :class:`Port` of ``INPUTS`` and ``OUTPUTS`` becomes a continuous input or output;
* :meth:`to_xml` completes what pythonfmu 0.7 leaves out of the modelDescription:
  ``UnitDefinitions``, the ``unit`` of every Real, the declared type
  ``IntegerValuedReal`` of the Real parameters that take whole numbers only, ``dependencies``
  of every output (all inputs where a port does not say), exclusive bounds as a vendor
  annotation (``<Tool name="servo-cosim"><Range minExclusive="true"/>``),
  ``InitialUnknowns`` with the ``dependencies`` of every value read in Initialization Mode
  (see :class:`Port`), a GUID derived from the interface (stable across builds) and no
  build timestamp (unless ``SOURCE_DATE_EPOCH`` is set).

Error contract, valid in any FMI master: parameters are checked when initialisation
ends and inputs when a step starts; a fixed parameter set after initialisation, a step
size that is not a finite number > 0 and a step that does not start where the previous
one ended (or at the start time, or at a restored FMU state) are refused. A problem is
logged with status ``fmi2Error`` (``fmi3Error`` in the FMI 3.0 FMU, whose messages name the
FMI 3.0 functions: :attr:`ServoSlave.fmi_version`) and a message naming the variable, its value, the
allowed range and the time (an exception in the model's code: its type, its text and the
file and line where it rose in that code, :func:`where`); the call then fails. (pythonfmu's own binary cannot return fmi2Error from Python; the build
wraps it in a small C shim that turns a call during which the slave logged an error
into fmi2Error, see ``cosim/shim/fmi2_shim.c``.) After a failure every further ``do_step``
fails too, so no master can continue on invalid values.

Output semantics: :meth:`update_outputs` computes the outputs from the internal state
and the current inputs. It runs lazily when an output is read after an input was set,
and at the start of each step, so outputs that depend directly on inputs (a sampled
controller's ``u``, the reduced plant's current) are consistent with the inputs at ``t``.
:meth:`advance` moves the state from ``t`` to ``t + h``; it leaves the outputs as the
FMU wants them read after the step: a plant refreshes them at ``t + h``, a sampled-data
controller keeps the values it computed at ``t`` (held over the step).

Subclasses implement :meth:`initialize_state`, :meth:`advance` and :meth:`update_outputs`. Their internal state is kept in
``self.state`` (a dict of floats and lists of floats) so that it can be saved and restored
as a whole.

Value storage (the per-step hot path): the inputs live in the list ``self.in_values``
(``INPUTS`` order) and the outputs in ``self.out_values`` (``OUTPUTS`` order);
:meth:`update_outputs` writes ``out_values`` once (one list). Every port is also an
attribute (``self.u``, ``self.theta``: a property reading or writing its list entry), so
slow paths, FMU state and tests address variables by name. :meth:`get_real` and
:meth:`set_real` answer a request for the whole input or output vector, or any subset of
the outputs, from these lists in one Python call, without a Python call per variable;
any other request (parameters, mixed lists) goes through pythonfmu's per-variable
getters and setters, with the same semantics.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import threading
import time
import types
import uuid
import weakref
from dataclasses import dataclass
from typing import Optional, Sequence
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from .compiled import fallback_message
from .parameters import Parameter
from .units import base_unit_attributes

#: appended to a modelDescription description that does not say what the FMU needs
RUNTIME_REQUIREMENTS = (f"Model code in Python (pythonfmu), run by a CPython {sys.version_info.major}."
                        f"{sys.version_info.minor} interpreter that the FMU's binary loads as a library into "
                        "the importing process (no external tool), with numpy importable; see the "
                        "documentation for SERVO_FMU_LIBPYTHON, PYTHONHOME and PYTHONPATH.")
#: vendor annotation (ScalarVariable/Annotations/Tool) that marks a min/max as exclusive
EXCLUSIVE_BOUNDS_TOOL = "servo-cosim"
#: relative tolerance on currentCommunicationPoint against the FMU's time (round-off of t + h)
STEP_TIME_TOLERANCE = 1e-9
#: name of the SimpleType of Real parameters that take whole numbers only (see to_xml)
INTEGER_VALUED_TYPE = "IntegerValuedReal"
_GUID_NAMESPACE = uuid.UUID("6b3c2a64-6f1e-4d3c-9a57-5e1f0c7a9b21")
#: set COSIM_FAST_PATH=0 to keep every FMI call of the FMUs on their Python path (the reference)
FAST_PATH_ENV = "COSIM_FAST_PATH"
#: module (in sys.modules) through which a new slave is handed to the FMU's C shim: its dict
#: ``slaves`` maps the creating thread's ident to a weak reference (cosim/shim/fast_path.h)
HANDOFF_MODULE = "servo_cosim_fast_path"
#: names and C signatures (Cython's __pyx_capi__ capsule names) of a model's per-step functions
FAST_PATH_FUNCTIONS = (("fast_outputs", "int (PyObject *, double const *, double *, double *)"),
                       ("fast_advance", "int (PyObject *, double const *, double *, double *, double)"))


def _hand_to_shim(slave) -> None:
    """Leave ``slave`` where the FMU's C shim, which called its constructor on this thread, finds it."""
    registry = sys.modules.get(HANDOFF_MODULE)
    if registry is None:
        registry = types.ModuleType(HANDOFF_MODULE, "new FMU slaves by thread, for the FMUs' C shim")
        registry.slaves = {}
        registry = sys.modules.setdefault(HANDOFF_MODULE, registry)
    registry.slaves[threading.get_ident()] = weakref.ref(slave)


@dataclass(frozen=True)
class Port:
    """An input or output of an FMU.

    ``depends_on`` (outputs only) lists the inputs the output depends on directly
    (``()`` for an output computed from internal state alone, ``None`` for all inputs);
    it becomes the ``dependencies`` attribute of ModelStructure/Outputs.

    ``initial_depends_on`` (outputs only) lists the knowns, inputs and parameters, that the
    value read in Initialization Mode depends on (the state is then the initial state, a
    function of the parameters); ``None``: the inputs of ``depends_on`` and every
    parameter. It becomes the ``dependencies`` attribute of ModelStructure/InitialUnknowns.
    ``initial_constant`` names those of them that enter that value with a constant factor
    (``theta = theta0``): ``dependenciesKind="constant"`` for them, ``"dependent"`` for the
    others (the attribute is written only where one is constant).
    """

    name: str
    unit: str
    description: str
    start: float = 0.0
    depends_on: Optional[tuple] = None
    initial_depends_on: Optional[tuple] = None
    initial_constant: tuple = ()


def where(exc: BaseException) -> str:
    """``" (file.py:N in function)"``: the last frame of ``exc``'s traceback in the model's own
    code (outside this module, the standard library and the installed packages, such as
    numpy's), else its last frame; ``""`` without a traceback. Our failure messages end with it,
    so that an exception in a subclass's :meth:`advance` says where it rose."""
    import sysconfig
    import traceback
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return ""
    paths = sysconfig.get_paths()
    library = tuple({os.path.normcase(os.path.realpath(paths[k])) + os.sep
                     for k in ("stdlib", "platstdlib", "purelib", "platlib") if paths.get(k)})
    here = os.path.normcase(os.path.realpath(__file__))

    def own(frame) -> bool:
        name = os.path.normcase(os.path.realpath(frame.filename))
        return name != here and not name.startswith(library)
    frame = ([f for f in frames if own(f)] or frames)[-1]
    return f" ({os.path.basename(frame.filename)}:{frame.lineno} in {frame.name})"


def _indices(names, index_of: dict) -> str:
    """The ScalarVariable indices of ``names``, ascending (as FMI 2.0 orders them)."""
    return " ".join(str(i) for i in sorted({index_of[n] for n in names}))


class InvalidValue(Exception):
    """Raised inside the slave for a value out of its allowed range."""


def _port_property(store: str, index: int, doc: str) -> property:
    """Attribute ``name`` of a port: entry ``index`` of the list ``self.<store>``."""
    def fget(self):
        return getattr(self, store)[index]

    def fset(self, value):
        getattr(self, store)[index] = value
    return property(fget, fset, doc=doc)


class ServoSlave(Fmi2Slave):
    """Base class of the project's FMUs (see the module docstring for the contract)."""

    PARAMETERS: Sequence[Parameter] = ()
    INPUTS: Sequence[Port] = ()
    OUTPUTS: Sequence[Port] = ()
    DESCRIPTION: str = ""
    DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)
    #: False when, with the current parameters, no output depends directly on an input: a
    #: vector set of the inputs then leaves the outputs as they are instead of marking them
    #: for recomputation (a subclass may set it in :meth:`initialize_state`)
    inputs_feed_outputs: bool = True
    #: the FMI version the instance is driven in, for the FMI functions its messages name: 2
    #: (pythonfmu's binary), or 3, set on every slave it makes by the FMI 3.0 bridge
    #: (cosim/shim/fmi3_bridge.c), which sets it on a slave whose class declares it
    fmi_version: int = 2

    author = "servo-cosim developers"
    license = "MIT"

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for i, port in enumerate(cls.INPUTS):
            setattr(cls, port.name, _port_property("in_values", i, port.description))
        for i, port in enumerate(cls.OUTPUTS):
            setattr(cls, port.name, _port_property("out_values", i, port.description))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        fallback = fallback_message(__package__)
        if fallback is not None:     # compiled modules shipped but not usable: one line, the pure ones run
            self.log(fallback, Fmi2Status.warning)
        self.in_values = [float(p.start) for p in self.INPUTS]
        self.out_values = [float(p.start) for p in self.OUTPUTS]
        self.description = self.DESCRIPTION
        self.default_experiment = self.DEFAULT_EXPERIMENT
        self.failure: Optional[str] = None
        self.time = 0.0
        self.state: dict = {}
        self._dirty = True
        self._initialized = False
        for p in self.PARAMETERS:
            setattr(self, p.name, p.default)
            self.register_variable(Real(p.name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed,
                                        description=self._describe(p.description, p.source),
                                        setter=self._parameter_setter(p.name)))
        for port in self.INPUTS:
            setattr(self, port.name, port.start)
            self.register_variable(Real(port.name, causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        description=port.description,
                                        setter=self._marking_setter(port.name)))
        for port in self.OUTPUTS:
            setattr(self, port.name, port.start)
            self.register_variable(Real(port.name, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        description=port.description,
                                        getter=self._output_getter(port.name)))
        vr = {v.name: ref for ref, v in self.vars.items()}
        self._in_vrs = [vr[p.name] for p in self.INPUTS]
        self._out_vrs = [vr[p.name] for p in self.OUTPUTS]
        self._out_pos = {vr[p.name]: i for i, p in enumerate(self.OUTPUTS)}
        self._parameter_vrs = [vr[p.name] for p in self.PARAMETERS]
        self.guid = self._interface_guid()
        _hand_to_shim(self)
        if type(self).__init__ is ServoSlave.__init__:   # else the subclass's __init__ calls it last
            self._check_model_description_guid()

    def _check_model_description_guid(self) -> None:
        """Refuse to be instantiated from an FMU whose modelDescription.xml carries another
        GUID than this model's (an edited or mismatched file): the FMI 2.0 GUID check.
        pythonfmu does not pass the importer's fmuGUID to Python; the importer takes it
        from the modelDescription.xml extracted beside ``resources/``, which is read here.
        A subclass that defines ``__init__`` (more variables, hence another GUID) calls
        this at its end."""
        resources = getattr(self, "resources", None)
        if not resources:
            return
        md = os.path.join(os.path.dirname(os.path.abspath(resources)), "modelDescription.xml")
        try:
            from xml.etree.ElementTree import parse
            found = parse(md).getroot().get("guid")
        except (OSError, ValueError, SyntaxError):
            return           # not extracted beside resources/ (or unreadable): nothing to compare
        if found is not None and found.strip("{}") != self.guid.strip("{}"):
            message = (f"{self.modelName}: fmi2Instantiate refused: the modelDescription.xml of this FMU has "
                       f"guid {found!r}, but the model is {self.guid!r} (the file was changed or comes "
                       "from another build)")
            self.log(message, Fmi2Status.fatal)
            raise InvalidValue(message)

    # ----------------------------------------------------------------- variables
    @staticmethod
    def _describe(description: str, source: str) -> str:
        return description if source in ("", "chosen") else f"{description} ({source})"

    def _marking_setter(self, name):
        """Setter that marks the outputs as needing a recomputation."""
        def setter(value):
            setattr(self, name, value)
            self._dirty = True
        return setter

    def fmi_function(self, name: str) -> str:
        """The FMI function ``name`` (``"Reset"``) of the version this instance runs in:
        ``fmi2Reset`` or ``fmi3Reset`` (:attr:`fmi_version`)."""
        return f"fmi{3 if self.fmi_version == 3 else 2}{name}"

    def _parameter_setter(self, name):
        """Setter of a fixed parameter: refused (fmi2Error / fmi3Error, value kept) once
        initialisation has ended, as FMI 2.0 and 3.0 allow fixed parameters to change only
        before that."""
        mark = self._marking_setter(name)

        def setter(value):
            if self._initialized:
                self.log(f"{self.modelName}: parameter {name} is fixed and cannot be set after "
                         f"initialisation (value {value!r} refused, {getattr(self, name)!r} kept; "
                         f"{self.fmi_function('Reset')} and initialise again to change it)", Fmi2Status.error)
                return
            mark(value)
        return setter

    def _output_getter(self, name):
        def getter():
            self._current_outputs()
            return getattr(self, name)
        return getter

    def _current_outputs(self) -> list:
        """``out_values``, recomputed first if an input changed since the last computation."""
        if self._dirty and self.failure is None:
            if self._initialized:
                self._refresh_outputs()
            else:
                self._initialization_outputs()
        return self.out_values

    def get_real(self, vrs):
        """Values of the Real variables ``vrs``: the outputs (all, or any of them) straight
        from ``out_values``, anything else through pythonfmu's per-variable getters."""
        if vrs == self._out_vrs:
            return self._current_outputs()[:]
        if not vrs:
            return []
        pos = self._out_pos
        for vr in vrs:
            if vr not in pos:
                return super().get_real(vrs)
        out = self._current_outputs()
        return [out[pos[vr]] for vr in vrs]

    def set_real(self, vrs, values):
        """Set Real variables: the whole input vector in one assignment to ``in_values``
        (outputs then recomputed lazily), anything else through pythonfmu's setters."""
        if vrs == self._in_vrs and len(values) == len(vrs):
            self.in_values[:] = values
            if self.inputs_feed_outputs or not self._initialized:
                self._dirty = True
            return
        super().set_real(vrs, values)

    def _initialization_outputs(self):
        """Outputs read in Initialization Mode (FMI 2.0 InitialUnknowns): computed from the
        current parameters and inputs, provisionally (the state is initialised again when
        initialisation ends). Masters such as libcosim take the values read here as the
        values at the start time. If the parameters are not valid yet, the outputs keep
        their previous values (errors are reported by fmi2ExitInitializationMode)."""
        try:
            self.check_parameters()
            self.initialize_state()
            self.update_outputs()
            self._dirty = False
        except Exception:
            pass

    def _refresh_outputs(self):
        self._dirty = False
        self.update_outputs()

    def parameter_values(self) -> dict:
        """Current parameter values by name."""
        return {p.name: float(getattr(self, p.name)) for p in self.PARAMETERS}

    def input_values(self) -> dict:
        """Current input values by name."""
        return {p.name: float(getattr(self, p.name)) for p in self.INPUTS}

    # ------------------------------------------------------------- FMI callbacks
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        """The first step must start at ``start_time`` (see :meth:`do_step`)."""
        self.time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self.check_parameters()
            self.initialize_state()
            self._initialized = True
            self._refresh_outputs()
        except InvalidValue as exc:
            self.fail(str(exc))
        except Exception as exc:  # a bug must not become fmi2Fatal (pythonfmu destroys the instance)
            self.fail(f"{self.modelName}: {type(exc).__name__} during initialisation: {exc}{where(exc)}")

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failure is not None:
            self.log(f"{self.modelName}: cannot step after an earlier failure: {self.failure}",
                     Fmi2Status.error)
            return False
        if not 0.0 < step_size < math.inf:       # a finite number > 0 (NaN fails)
            self.fail(f"{self.modelName}: doStep with communicationStepSize = {step_size!r} s at "
                      f"t = {current_time!r} s; it must be a finite number > 0")
            return False
        now = self.time
        tol = STEP_TIME_TOLERANCE * (now if now > 1.0 else (-now if now < -1.0 else 1.0))
        if not -tol <= current_time - now <= tol:   # |t - now| <= tol * max(1, |now|); NaN fails
            self.fail(f"{self.modelName}: doStep from currentCommunicationPoint = {current_time!r} s, but "
                      f"the FMU is at t = {self.time!r} s (a step starts where the previous one ended, at the "
                      "start time or at a restored FMU state)")
            return False
        try:
            self.check_inputs(current_time)
            if self._dirty:
                self._refresh_outputs()
            self.advance(current_time, step_size)
        except InvalidValue as exc:
            self.fail(str(exc))
            return False
        except Exception as exc:  # a bug must not become fmi2Fatal (pythonfmu destroys the instance)
            self.fail(f"{self.modelName}: {type(exc).__name__} in the step from t = {current_time:.9g} s: {exc}"
                      f"{where(exc)}")
            return False
        self.time = current_time + step_size
        self._dirty = False
        return True

    def fail(self, message: str) -> None:
        """Record a failure and log it with status fmi2Error."""
        self.failure = message
        self.log(message, Fmi2Status.error)

    # ------------------------------------------------------------- FMU state
    def _get_fmu_state(self) -> dict:
        """Snapshot of the complete instance: every variable, ``self.state``, time, flags.

        A deep copy made of JSON types only, so that pythonfmu can serialise it
        (fmi2SerializeFMUstate) and later changes of the instance do not alter it.
        """
        snapshot = {
            "variables": {v.name: getattr(self, v.local_name) for v in self.vars.values()},
            "state": self.state, "time": self.time, "failure": self.failure,
            "dirty": self._dirty, "initialized": self._initialized,
        }
        return json.loads(json.dumps(snapshot))

    def _set_fmu_state(self, snapshot: dict) -> None:
        """Restore a snapshot of :meth:`_get_fmu_state` (also into a fresh instance)."""
        snapshot = json.loads(json.dumps(snapshot))
        for name, value in snapshot["variables"].items():
            setattr(self, name, value)
        self._initialized = bool(snapshot["initialized"])
        if self._initialized:
            self.initialize_state()  # objects derived from the parameters
        self.state = snapshot["state"]
        self.time = snapshot["time"]
        self.failure = snapshot["failure"]
        self._dirty = bool(snapshot["dirty"])

    # ---------------------------------------------------- the C per-step path
    def fast_path_model(self):
        """``(module, model, state)`` for the C per-step path, or None (the default) where the
        model has none: ``module`` exports ``fast_outputs`` and ``fast_advance``
        (:data:`FAST_PATH_FUNCTIONS`) in its compiled twin's ``__pyx_capi__``; ``model`` is
        the object they take; ``state`` the floats of the instance's state that they update
        (empty where ``model`` holds the state itself). Subclasses override, with
        :meth:`fast_path_restore`."""
        return None

    def fast_path_restore(self, state: list, sampled: bool) -> None:
        """Take back ``state`` (the floats :meth:`fast_path_model` gave, as the C path left
        them); ``sampled``: the C path computed the outputs at least once."""

    def _fast_path_open(self):
        """The C per-step path's view of this instance, for the FMU's shim (cosim/shim/fast_path.h),
        or None where it does not apply: the compiled model's two functions (capsules), the
        model object, the ports' value references, the time, the flags, the port values and
        the state. From then on the shim answers fmi2SetReal of the inputs, fmi2GetReal of
        the outputs and fmi2DoStep itself, with this class's semantics, until another call
        comes or a check fails: it then calls :meth:`_fast_path_close` first, and the
        Python path takes the call (which reports any failure, as without the C path). The
        parameters' values go too: they are fixed once initialisation has ended, so the shim
        answers fmi2GetReal of them. None: not now (before initialisation has ended, after a
        failure); False: never for this instance (no compiled model functions here, or
        :data:`FAST_PATH_ENV` is 0)."""
        if os.environ.get(FAST_PATH_ENV, "") == "0":
            return False
        cls = type(self)
        if any(getattr(cls, name) is not getattr(ServoSlave, name)
               for name in ("do_step", "check_inputs", "get_real", "set_real", "_current_outputs")):
            return False         # a subclass that changes the per-step semantics keeps them in Python
        if not self._initialized or self.failure is not None:
            return None
        hooks = self.fast_path_model()
        if hooks is None:
            return False
        module, model, state = hooks
        capi = getattr(module, "__pyx_capi__", None)
        if not isinstance(capi, dict) or any(name not in capi for name, _ in FAST_PATH_FUNCTIONS):
            return False         # the pure module runs (no compiled twin here)
        floats = lambda values: tuple(float(v) for v in values)  # noqa: E731
        return (tuple(capi[name] for name, _ in FAST_PATH_FUNCTIONS),
                tuple(signature for _, signature in FAST_PATH_FUNCTIONS), model,
                (tuple(self._in_vrs), tuple(self._out_vrs), tuple(self._parameter_vrs)),
                float(self.time), STEP_TIME_TOLERANCE, bool(self._dirty), bool(self.inputs_feed_outputs),
                (floats(self.in_values), floats(self.out_values),
                 floats(getattr(self, p.name) for p in self.PARAMETERS)),
                floats(state))

    def _fast_path_close(self, time_, dirty, in_values, out_values, state, sampled) -> None:
        """Take the instance back from the C per-step path (see :meth:`_fast_path_open`)."""
        self.time = time_
        self._dirty = bool(dirty)
        self.in_values[:] = in_values
        self.out_values = list(out_values)
        self.fast_path_restore(list(state), bool(sampled))

    # --------------------------------------------------------------- checks
    def check_parameters(self) -> None:
        """Raise :class:`InvalidValue` naming every parameter out of its range."""
        problems = [msg for p in self.PARAMETERS if (msg := p.check(getattr(self, p.name)))]
        problems += self.check_parameter_relations()
        if problems:
            raise InvalidValue(f"{self.modelName}: " + "; ".join(problems))

    def check_parameter_relations(self) -> list:
        """Checks that involve several parameters; subclasses override. Returns messages."""
        return []

    def check_inputs(self, t: float) -> None:
        """Raise :class:`InvalidValue` if an input is NaN or infinite."""
        if all(map(math.isfinite, self.in_values)):
            return
        for port, value in zip(self.INPUTS, self.in_values):
            if not math.isfinite(value):
                raise InvalidValue(f"{self.modelName}: input {port.name} = {value} at t = {t:.9g} s "
                                   "is not finite")

    # ------------------------------------------------------------ model hooks
    def initialize_state(self) -> None:
        """Set ``self.state`` from the parameters (end of initialisation)."""

    def advance(self, t: float, h: float) -> None:
        """Advance the internal state from ``t`` to ``t + h`` with the inputs held."""
        raise NotImplementedError

    def update_outputs(self) -> None:
        """Compute the outputs from the internal state and the current inputs."""

    # -------------------------------------------------------- model description
    def _interface_guid(self) -> str:
        """A GUID derived from model name and interface: stable across builds."""
        h = hashlib.sha256(self.modelName.encode())
        for v in self.vars.values():
            h.update(repr((v.name, str(v.causality), str(v.variability))).encode())
        for port in tuple(self.INPUTS) + tuple(self.OUTPUTS):
            h.update(port.unit.encode())
        for p in self.PARAMETERS:
            h.update(repr((p.name, p.unit, p.default)).encode())
        return str(uuid.uuid5(_GUID_NAMESPACE, h.hexdigest()))

    def _units_by_name(self) -> dict:
        units = {p.name: p.unit for p in self.PARAMETERS}
        units.update({p.name: p.unit for p in tuple(self.INPUTS) + tuple(self.OUTPUTS)})
        return units

    def to_xml(self, model_options: dict = dict()) -> Element:
        root = super().to_xml(model_options)
        if "Python" not in (root.get("description") or ""):
            root.set("description", (root.get("description", "") + " " + RUNTIME_REQUIREMENTS).strip())
        epoch = os.environ.get("SOURCE_DATE_EPOCH")
        if epoch:
            root.set("generationDateAndTime",
                     time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(int(epoch))))
        else:
            root.attrib.pop("generationDateAndTime", None)
        units = self._units_by_name()
        params = {p.name: p for p in self.PARAMETERS}

        # UnitDefinitions go right after the CoSimulation element.
        unit_defs = Element("UnitDefinitions")
        for unit in sorted({u for u in units.values() if u}):
            unit_el = SubElement(unit_defs, "Unit", {"name": unit})
            base = base_unit_attributes(unit)
            if base:
                SubElement(unit_el, "BaseUnit", base)
        cs_index = list(root).index(root.find("CoSimulation"))
        root.insert(cs_index + 1, unit_defs)
        if any(p.integer for p in self.PARAMETERS):
            # Real parameters that take whole numbers only (counts, switches, seeds) refer
            # to this type, so that a master can refuse 0.5 before anything runs
            type_defs = Element("TypeDefinitions")
            SubElement(SubElement(type_defs, "SimpleType", {
                "name": INTEGER_VALUED_TYPE,
                "description": "a Real that takes whole numbers only (a count, a switch or a seed)"}), "Real")
            root.insert(cs_index + 2, type_defs)

        index_of = {}
        for i, sv in enumerate(root.find("ModelVariables"), start=1):
            name = sv.get("name")
            index_of[name] = i
            real = sv.find("Real")
            if real is None:
                continue
            if units.get(name):
                real.set("unit", units[name])
            p = params.get(name)
            if p is not None:
                if p.integer:
                    real.set("declaredType", INTEGER_VALUED_TYPE)
                if p.xml_min is not None:
                    real.set("min", f"{p.xml_min:.16g}")
                if p.xml_max is not None:
                    real.set("max", f"{p.xml_max:.16g}")
                exclusive = {"minExclusive": p.low is not None and not p.low_inclusive,
                             "maxExclusive": p.high is not None and not p.high_inclusive}
                if any(exclusive.values()):
                    # FMI min/max are inclusive: the exclusive ends (R > 0) as a vendor
                    # annotation, which a master may read to refuse the bound value itself
                    tool = SubElement(SubElement(sv, "Annotations"), "Tool", {"name": EXCLUSIVE_BOUNDS_TOOL})
                    SubElement(tool, "Range", {k: "true" for k, v in exclusive.items() if v})

        parameters = [sv.get("name") for sv in root.find("ModelVariables") if sv.get("causality") == "parameter"]
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = SubElement(structure, "Outputs")
        initial = SubElement(structure, "InitialUnknowns")
        for port in self.OUTPUTS:
            # explicit everywhere (an empty list for none): some importers warn without it,
            # and OMSimulator takes a missing list at initialisation as "every input", which
            # closes an algebraic loop through any feedback connection
            SubElement(outputs, "Unknown", {"index": str(index_of[port.name]),
                                            "dependencies": _indices(self.direct_inputs(port), index_of)})
            knowns = self.initial_knowns(port, parameters)
            attrs = {"index": str(index_of[port.name]), "dependencies": _indices(knowns, index_of)}
            if port.initial_constant:
                attrs["dependenciesKind"] = " ".join(
                    "constant" if n in port.initial_constant else "dependent"
                    for n in sorted(set(knowns), key=index_of.__getitem__))
            SubElement(initial, "Unknown", attrs)
        return root

    def direct_inputs(self, port: Port) -> tuple:
        """The inputs ``port`` depends on directly at a communication point."""
        return tuple(p.name for p in self.INPUTS) if port.depends_on is None else tuple(port.depends_on)

    def initial_knowns(self, port: Port, parameters: Sequence[str]) -> tuple:
        """The inputs and parameters (``parameters``: every variable of causality parameter)
        that the value of ``port`` read in Initialization Mode depends on; ValueError for a
        declaration that names anything else."""
        if port.initial_depends_on is None:
            knowns = self.direct_inputs(port) + tuple(parameters)
        else:
            knowns = tuple(port.initial_depends_on)
        allowed = {p.name for p in self.INPUTS} | set(parameters)
        for name in knowns:
            if name not in allowed:
                raise ValueError(f"{self.modelName}: output {port.name}: initial dependency {name!r} is neither an "
                                 "input nor a parameter")
        for name in port.initial_constant:
            if name not in knowns:
                raise ValueError(f"{self.modelName}: output {port.name}: {name!r} is declared constant but is not "
                                 "among its initial dependencies")
        return knowns
