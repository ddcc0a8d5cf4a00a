"""The per-step FMI calls of :class:`cosim.fmu_loader.FmuInstance`: from C where possible.

Contract:

* :func:`calls_for(dll, component, in_vrs, out_vrs[, fmi])` returns an object with ``set(values)
  -> status`` (one fmi2SetReal of all inputs), ``get() -> list | None`` (one fmi2GetReal of
  all outputs; None when the status is above fmi2Warning, which ``status`` then holds) and
  ``step(t, h) -> status`` (fmi2DoStep with noSetFMUStatePriorToCurrentPoint = fmi2True); with
  ``fmi=3`` the same through fmi3SetFloat64, fmi3GetFloat64 and fmi3DoStep (a step that asks
  for event handling, termination or an early return has status fmi3Error).
* Two implementations make the same C calls with the same arguments in the same order, so
  a run gives the same bytes with either: :class:`CtypesCalls` (ctypes, always available)
  and ``_fmi_calls.Calls`` (``cosim/fmi_calls.c``, a CPython extension that calls the
  functions' addresses directly: about 0.75 us less per call than ctypes' argument
  marshalling, seven calls per step of the paper system).
* The extension is compiled on first use with the C compiler the FMU builds use (``$CC``,
  else ``cc`` or ``gcc``) and Python's headers, into the compile cache
  (:func:`cosim.build.compile_cache_dir`, keyed by its source, the interpreter and the
  compiler), and loaded from there afterwards. Where it cannot be built or loaded (no
  compiler, no headers, a read-only cache), :func:`calls_for` uses ctypes without a word:
  only the speed differs. :func:`backend` says which one runs.
* The extension also holds ``Loop``, the compiled fixed-step loop over instances whose calls
  are all its ``Calls`` (the contract in ``cosim/fmi_calls.c``; driven by
  :mod:`cosim.compiled_loop`). It is compiled with ``-ffp-contract=off``: t_k = start + k*h
  is rounded as Python rounds it, never fused into one multiply-add.
* ``COSIM_FMI_CALLS=ctypes`` forces the ctypes implementation (``c``, the default, uses the
  extension where it can be had; any other value is ignored with one warning line).
"""
from __future__ import annotations

from ctypes import PyDLL, byref, c_bool, c_double, c_int, c_size_t, c_uint, c_void_p, cast
from pathlib import Path

from .c_extension import CExtension

SOURCE = Path(__file__).resolve().with_name("fmi_calls.c")
MODULE = "_fmi_calls"
ENV = "COSIM_FMI_CALLS"
COMPILE_FLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")   # no fused multiply-add: t_k as Python computes it
#: FMI version -> the per-step functions (set the inputs, get the outputs, step)
NAMES = {2: ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep"), 3: ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")}
_EXTENSION = CExtension(SOURCE, MODULE, COMPILE_FLAGS)


def _c_function(dll, name: str):
    """A fresh ctypes pointer to ``name`` in ``dll`` returning ``int`` (fmi2Status), without
    ``argtypes``: the caller passes ctypes objects of the exact C types of the FMI 2.0
    signature (``c_void_p`` for the component, arrays for the pointers, ``c_size_t``,
    ``c_double``, ``int`` for an fmi2Boolean), which libffi passes as they are (with
    ``argtypes`` ctypes converts every argument again on every call). Called with the GIL
    held (the library opened again as a ``ctypes.PyDLL``): the master is single-threaded,
    and a pythonfmu FMU takes the GIL back at once in every call."""
    f = PyDLL(dll._name, handle=dll._handle)[name]
    f.restype = c_int
    return f


class CtypesCalls:
    """The per-step calls through ctypes (the module docstring's contract)."""

    #: the FMI version whose functions (NAMES) it calls
    VERSION = 2

    def __init__(self, dll, component: int, in_vrs, out_vrs):
        self._component = c_void_p(component)   # a bare int would be passed as a 32-bit C int
        self._set = _c_function(dll, NAMES[self.VERSION][0])
        self._get = _c_function(dll, NAMES[self.VERSION][1])
        self._step = _c_function(dll, NAMES[self.VERSION][2])
        self._in_vr = (c_uint * len(in_vrs))(*in_vrs)
        self._out_vr = (c_uint * len(out_vrs))(*out_vrs)
        self._in_buf = (c_double * len(in_vrs))()
        self._out_buf = (c_double * len(out_vrs))()
        self._n_in, self._n_out = c_size_t(len(in_vrs)), c_size_t(len(out_vrs))
        self._h, self._c_h = None, c_double(0.0)
        self.status = 0

    def set(self, values) -> int:
        self._in_buf[:] = values
        self.status = self._set(self._component, self._in_vr, self._n_in, self._in_buf)
        return self.status

    def get(self):
        self.status = self._get(self._component, self._out_vr, self._n_out, self._out_buf)
        return None if self.status > 1 else self._out_buf[:]

    def step(self, t: float, h: float) -> int:
        if h != self._h:                    # the step's c_double, made once per step size
            self._h, self._c_h = h, c_double(h)
        self.status = self._step(self._component, c_double(t), self._c_h, 1)
        return self.status


class CtypesCalls3(CtypesCalls):
    """The FMI 3.0 per-step calls through ctypes."""

    VERSION = 3

    def __init__(self, dll, component: int, in_vrs, out_vrs):
        super().__init__(dll, component, in_vrs, out_vrs)
        self._flags = [c_bool() for _ in range(3)]
        self._last = c_double()
        self._outs = [byref(f) for f in self._flags] + [byref(self._last)]

    def set(self, values) -> int:
        self._in_buf[:] = values
        self.status = self._set(self._component, self._in_vr, self._n_in, self._in_buf, self._n_in)
        return self.status

    def get(self):
        self.status = self._get(self._component, self._out_vr, self._n_out, self._out_buf, self._n_out)
        return None if self.status > 1 else self._out_buf[:]

    def step(self, t: float, h: float) -> int:
        if h != self._h:
            self._h, self._c_h = h, c_double(h)
        status = self._step(self._component, c_double(t), self._c_h, c_bool(True), *self._outs)
        if status <= 1 and any(f.value for f in self._flags):
            status = 3          # an event, a termination or an early return: not a step the master can take
        self.status = status
        return status


def _requested() -> str:
    from .processes import choice_setting
    return choice_setting(ENV, ("c", "ctypes"), "c")


def extension_path() -> Path:
    """Where the compiled extension is kept (in the compile cache, keyed by what it is built from)."""
    return _EXTENSION.path()


def extension():
    """The ``_fmi_calls`` module (compiled and cached on first use; a cached file that does
    not load is compiled again once), or None where it cannot be had; tried once per process
    (:class:`cosim.c_extension.CExtension`)."""
    return _EXTENSION.load()


def loaded_extension():
    """The ``_fmi_calls`` module if :func:`extension` has loaded it in this process, else None."""
    return _EXTENSION.loaded()


def backend() -> str:
    """'c' when :func:`calls_for` gives the extension's calls, else 'ctypes'."""
    return "c" if _requested() == "c" and extension() is not None else "ctypes"


def calls_for(dll, component: int, in_vrs, out_vrs, fmi: int = 2):
    """The per-step calls of one instance (``dll``: fmpy's library object; ``component``:
    the fmi2Component / fmi3Instance as an int; value references of the inputs and the
    outputs; ``fmi``: the FMU's FMI version, 2 or 3)."""
    names = NAMES[fmi]
    if _requested() == "c":
        ext = extension()
        if ext is not None:
            def address(name):
                return cast(getattr(dll, name), c_void_p).value
            return ext.Calls(component, *(address(n) for n in names), list(in_vrs), list(out_vrs), fmi)
    return (CtypesCalls3 if fmi == 3 else CtypesCalls)(dll, component, in_vrs, out_vrs)


__all__ = ["CtypesCalls", "CtypesCalls3", "NAMES", "backend", "calls_for", "extension", "extension_path", "loaded_extension"]
