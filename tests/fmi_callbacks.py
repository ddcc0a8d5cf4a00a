"""FMI 2.0 callback structures for tests that drive FMUs with fmpy directly.

The ctypes thunks are created once per process and never freed: fmpy's printf proxy
(``fmpy.logging.addLoggerProxy``) keeps the last logger it saw in a C static, and an FMU
may call its callbacks after the Python object that made them is gone, so per-instance
thunks would dangle (heap corruption at process exit). Each structure gets its own
``componentEnvironment``, through which messages reach their sink.
"""
from ctypes import byref

from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

_SINKS = {}
_THUNKS = {}


def _dispatch(env, name, status, category, message):
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink(status, message.decode("utf-8", "replace"))


def make_callbacks(sink):
    """Callbacks whose logger calls ``sink(status: int, message: str)``."""
    if not _THUNKS:
        _THUNKS["logger"] = fmi2CallbackLoggerTYPE(_dispatch)
        _THUNKS["allocate"] = fmi2CallbackAllocateMemoryTYPE(calloc)
        _THUNKS["free"] = fmi2CallbackFreeMemoryTYPE(free)
    key = len(_SINKS) + 1
    _SINKS[key] = sink
    cb = fmi2CallbackFunctions()
    cb.logger = _THUNKS["logger"]
    cb.allocateMemory = _THUNKS["allocate"]
    cb.freeMemory = _THUNKS["free"]
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
    except Exception:  # pragma: no cover - the proxy only formats printf arguments
        pass
    return cb
