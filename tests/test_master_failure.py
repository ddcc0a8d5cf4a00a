"""Failure path: FMU errors, non-finite outputs, interruption."""

import glob
import json
import os
import tempfile

import numpy as np
import pytest

from cosim.errors import SimulationError
from cosim.master import run_system
from cosim.system import system_from_dict
from fixtures.build_test_fmus import build_fmus


@pytest.fixture(scope="module")
def fmus():
    return build_fmus()


def faulty_system(fmus, mode, fail_at=0.5, name="flt", algorithm="gauss-seidel"):
    return system_from_dict({
        "stop_time": 1.0, "step": 0.1, "algorithm": algorithm,
        "instances": {"src": {"fmu": str(fmus["gain"]), "parameters": {"k": 1.0}},
                      name: {"fmu": str(fmus["faulty"]), "parameters": {"fail_at": fail_at, "mode": mode}}},
        "connections": [["src.y", f"{name}.u"]],
        "sources": [{"kind": "ramp", "slope": 1.0, "targets": {"src.u": 0}}],
    })


def leftover_dirs(name):
    return glob.glob(os.path.join(tempfile.gettempdir(), f"cosim_{name}_*"))


def check_failed_run(tmp_path, name, msg, status):
    assert "\n" not in msg
    assert f"'{name}'" in msg and "fmi2DoStep" in msg and f"'{status}'" in msg and "t=0.5" in msg
    assert "failing on purpose" in msg                       # last FMU log lines
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 5                               # rows t=0..0.4, no partial row
    assert all(len(l.split(",")) == len(lines[0].split(",")) for l in lines)
    data = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1)
    assert np.array_equal(data[:, 0], np.arange(5) * 0.1)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "failed" and m["message"] == msg and m["steps_done"] == 5
    assert not leftover_dirs(name)                           # temp dirs removed


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_do_step_discard(fmus, tmp_path, algorithm):
    name = "fltd"
    with pytest.raises(SimulationError) as ei:
        run_system(faulty_system(fmus, 1, name=name, algorithm=algorithm), tmp_path)
    err = ei.value
    assert (err.instance, err.function, err.status, err.time) == (name, "fmi2DoStep", "discard", 0.5)
    check_failed_run(tmp_path, name, str(err), "discard")


FATAL_SCRIPT = r"""
import json, os, sys
sys.path[:0] = [sys.argv[1], sys.argv[2]]
from test_master_failure import faulty_system
from cosim.errors import SimulationError
from cosim.master import run_system
try:
    run_system(faulty_system(json.loads(sys.argv[4]), 0, name="fltf"), sys.argv[3])
    out = {"raised": False}
except SimulationError as e:
    out = {"raised": True, "msg": str(e), "fields": [e.instance, e.function, e.status, e.time]}
print(json.dumps(out), flush=True)
os._exit(0)   # pythonfmu 0.7 can crash the interpreter at exit after a Python exception in an FMU
"""


def test_do_step_fatal_python_exception(fmus, tmp_path):
    """Runs in a subprocess: after a Python exception inside a pythonfmu FMU (fmi2Fatal)
    pythonfmu 0.7 may leave the interpreter to crash at garbage collection."""
    import subprocess
    import sys
    from pathlib import Path
    tests_dir = Path(__file__).parent
    r = subprocess.run([sys.executable, "-c", FATAL_SCRIPT, str(tests_dir.parent), str(tests_dir), str(tmp_path),
                        json.dumps({k: str(v) for k, v in fmus.items()})],
                       capture_output=True, text=True, timeout=120)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["raised"]
    assert out["fields"] == ["fltf", "fmi2DoStep", "fatal", 0.5]
    check_failed_run(tmp_path, "fltf", out["msg"], "fatal")


def test_non_finite_output(fmus, tmp_path):
    with pytest.raises(SimulationError) as ei:
        run_system(faulty_system(fmus, 2, fail_at=0.3, name="nanf"), tmp_path)
    msg = str(ei.value)
    assert "'nanf'" in msg and "output 'y'" in msg and "nan" in msg and "t=0.30000000000000004" in msg
    assert len((tmp_path / "results.csv").read_text().splitlines()) == 1 + 3
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "failed"


def test_keyboard_interrupt(fmus, tmp_path):
    def progress(k, n, t):
        if k == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_system(faulty_system(fmus, 0, fail_at=-1, name="intr"), tmp_path, progress=progress)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "failed" and m["message"].startswith("interrupted at t=0.3")
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 4
    assert all(len(l.split(",")) == len(lines[0].split(",")) for l in lines)
    assert not leftover_dirs("intr")


def test_non_real_variable_is_not_recorded(fmus, tmp_path):
    run_system(faulty_system(fmus, 0, fail_at=-1, name="okf"), tmp_path)
    header = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert header == ["time", "src.u", "src.y", "okf.u", "okf.y"]   # Integer 'count' skipped
