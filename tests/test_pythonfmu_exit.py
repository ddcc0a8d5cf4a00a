"""A pythonfmu 0.7 FMU built without our shim leaves no exit-time write into freed memory.

Such a library keeps its interpreter holder in a static ``std::shared_ptr`` that the
process destroys at exit, after which the library's own ``finalizePythonInterpreter``
(an ``__attribute__((destructor))``) assigns to it again and decrements a count inside
the freed block. Seen in CI as an abort after a correct run (rc -6, "corrupted
double-linked list"); valgrind names it an invalid read in finalizePythonInterpreter.
``FmuInstance.close`` empties the holder while the instance's library is still loaded
(``fmu_loader._empty_pythonfmu_holder``), so both exit-time rounds find it empty.

The test reads the holder itself: its address comes from the library's symbol table
(``nm``; the static is local, so ``dlsym`` cannot find it) plus the library's load address
(``dladdr`` of its exported finaliser). Before ``close`` the holder points to the
interpreter state; after it, both of its pointers are null.
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fixtures.build_test_fmus import build_fmus

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux") or shutil.which("nm") is None,
                                reason="reads an ELF symbol table with nm (Linux, binutils)")


class _DlInfo(ctypes.Structure):
    _fields_ = [("dli_fname", ctypes.c_char_p), ("dli_fbase", ctypes.c_void_p),
                ("dli_sname", ctypes.c_char_p), ("dli_saddr", ctypes.c_void_p)]


def _holder_address(library: Path, dll) -> int:
    """Address of ``(anonymous namespace)::pyState`` in the loaded ``library``."""
    out = subprocess.run(["nm", "-C", str(library)], capture_output=True, text=True, check=True).stdout
    offsets = [int(line.split()[0], 16) for line in out.splitlines()
               if line.endswith("(anonymous namespace)::pyState")]
    if len(offsets) != 1:
        pytest.skip(f"{library.name}: no single pyState symbol (stripped, or not pythonfmu 0.7)")
    info = _DlInfo()
    libdl = ctypes.CDLL(None)
    libdl.dladdr.argtypes = [ctypes.c_void_p, ctypes.POINTER(_DlInfo)]
    assert libdl.dladdr(ctypes.cast(dll.finalizePythonInterpreter, ctypes.c_void_p), ctypes.byref(info))
    return info.dli_fbase + offsets[0]


@pytest.mark.parametrize("fail", [False, True], ids=["ok", "fatal"])
def test_close_empties_the_interpreter_holder(fail):
    from cosim.errors import SimulationError
    from cosim.fmu_loader import FmuInstance, ModelInfo
    info = ModelInfo.read(build_fmus()["faulty"])
    inst = FmuInstance("flt", info)
    try:
        library = Path(inst.unzip_dir) / "binaries" / "linux64" / f"{info.model_identifier}.so"
        holder = _holder_address(library, inst.slave.dll)
        inst.instantiate(0.0, 1.0)
        inst.set_parameters({"fail_at": 0.0 if fail else -1.0, "mode": 0.0})
        inst.enter_initialization()
        inst.exit_initialization()
        if fail:
            with pytest.raises(SimulationError, match="fatal"):
                inst.do_step(0.0, 0.1)
        else:
            inst.do_step(0.0, 0.1)
        pointer, count = (ctypes.c_void_p * 2).from_address(holder)
        assert pointer and count, "the holder should hold the interpreter state while the instance lives"
    finally:
        inst.close()
    pointer, count = (ctypes.c_void_p * 2).from_address(holder)
    assert pointer is None and count is None, "close() left pythonfmu's holder for the exit-time rounds"
