"""The per-step FMI calls from C (cosim/fmi_calls.c) and through ctypes (cosim/fmi_calls.py).

* The extension passes exactly the arguments of the FMI 2.0 signatures and returns the
  statuses: checked against a small C library that records what it was called with (no
  FMU in between), and its argument errors are Python exceptions, not crashes.
* A run gives the same bytes either way (the paper system, and a user's FMU that fails
  mid-run: the same message, the same rows).
* Where it cannot be compiled (no compiler), a run uses ctypes without a word; a bad
  ``COSIM_FMI_CALLS`` gets one warning line and the default.
"""
from __future__ import annotations

import ctypes
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from cli_helpers import copy_fmus, run_cli
from cosim import fmi_calls
from cosim.build import _c_compiler
from fixtures.build_test_fmus import build_fmus, faulty_system

ROOT = Path(__file__).resolve().parents[1]
CC = _c_compiler()                  # the compiler the FMU builds and cosim/fmi_calls.py use
HAVE_COMPILER = bool(CC) and os.path.isfile(os.path.join(sysconfig.get_paths()["include"], "Python.h"))
needs_compiler = pytest.mark.skipif(not HAVE_COMPILER, reason="no C compiler or Python.h here")

RECORDER = r"""
#include <stddef.h>
unsigned int last_vr[8]; size_t last_n; double last_values[8]; double last_t, last_h; int last_flag;
void *last_component; int next_status; int calls;
int fmi2SetReal(void *c, const unsigned int *vr, size_t n, const double *v) {
    calls++; last_component = c; last_n = n;
    for (size_t i = 0; i < n && i < 8; i++) { last_vr[i] = vr[i]; last_values[i] = v[i]; }
    return next_status;
}
int fmi2GetReal(void *c, const unsigned int *vr, size_t n, double *v) {
    calls++; last_component = c; last_n = n;
    for (size_t i = 0; i < n && i < 8; i++) { last_vr[i] = vr[i]; v[i] = vr[i] + 0.25; }
    return next_status;
}
int fmi2DoStep(void *c, double t, double h, int flag) {
    calls++; last_component = c; last_t = t; last_h = h; last_flag = flag;
    return next_status;
}
"""


@pytest.fixture(scope="module")
def recorder(tmp_path_factory):
    """A library with the three FMI functions, recording their arguments."""
    if not HAVE_COMPILER:
        pytest.skip("no C compiler here")
    d = tmp_path_factory.mktemp("recorder")
    (d / "rec.c").write_text(RECORDER)
    subprocess.run([CC, "-shared", "-fPIC", "-O1", "-o", str(d / "librec.so"), str(d / "rec.c")], check=True)
    return ctypes.CDLL(str(d / "librec.so"))


def both(lib):
    component = 0x1234560
    return [fmi_calls.extension().Calls(component, *[ctypes.cast(getattr(lib, f), ctypes.c_void_p).value
                                                     for f in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")],
                                        [7, 3], [11, 0, 4]),
            fmi_calls.CtypesCalls(lib, component, [7, 3], [11, 0, 4])]


@needs_compiler
def test_the_extension_is_built_where_a_compiler_is():
    assert fmi_calls.extension() is not None
    assert fmi_calls.backend() == "c"
    assert fmi_calls.extension_path().is_file()


@needs_compiler
def test_arguments_and_statuses_reach_the_c_functions_as_ctypes_passes_them(recorder):
    for calls in both(recorder):
        ctypes.c_int.in_dll(recorder, "next_status").value = 0
        assert calls.set([1.5, -2]) == 0
        assert ctypes.c_void_p.in_dll(recorder, "last_component").value == 0x1234560
        assert ctypes.c_size_t.in_dll(recorder, "last_n").value == 2
        assert list((ctypes.c_uint * 2).in_dll(recorder, "last_vr")) == [7, 3]
        assert list((ctypes.c_double * 2).in_dll(recorder, "last_values")) == [1.5, -2.0]
        assert calls.get() == [11.25, 0.25, 4.25]
        assert list((ctypes.c_uint * 3).in_dll(recorder, "last_vr")) == [11, 0, 4]
        assert calls.step(0.125, 1e-3) == 0
        assert ctypes.c_double.in_dll(recorder, "last_t").value == 0.125
        assert ctypes.c_double.in_dll(recorder, "last_h").value == 1e-3
        assert ctypes.c_int.in_dll(recorder, "last_flag").value == 1      # noSetFMUStatePriorToCurrentPoint
        ctypes.c_int.in_dll(recorder, "next_status").value = 1            # warning: values still returned
        assert calls.get() == [11.25, 0.25, 4.25] and calls.status == 1
        for status in (2, 3, 4):
            ctypes.c_int.in_dll(recorder, "next_status").value = status
            assert calls.get() is None and calls.status == status
            assert calls.set([0.0, 0.0]) == status and calls.step(0.0, 0.1) == status
        ctypes.c_int.in_dll(recorder, "next_status").value = 0


@needs_compiler
def test_bad_arguments_are_exceptions_before_any_call(recorder):
    calls, _ = both(recorder)
    before = ctypes.c_int.in_dll(recorder, "calls").value
    with pytest.raises(ValueError, match="3 values for 2 inputs"):
        calls.set([1.0, 2.0, 3.0])
    with pytest.raises(TypeError):
        calls.set([1.0, "x"])
    with pytest.raises(TypeError):
        calls.set(5)
    with pytest.raises(TypeError):
        calls.step(0.0)
    assert ctypes.c_int.in_dll(recorder, "calls").value == before
    ext = fmi_calls.extension()
    with pytest.raises(ValueError, match="null pointer"):
        ext.Calls(0, 1, 1, 1, [], [])
    with pytest.raises(OverflowError):
        ext.Calls(1, 1, 1, 1, [2 ** 40], [])
    with pytest.raises(TypeError, match="no keyword arguments"):
        ext.Calls(1, 1, 1, 1, [], [], extra=1)


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("calls_backends_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def _run(tmp_path, fmu_dir, calls, *args):
    out = tmp_path / f"run-{calls}"
    p = run_cli("run", *args, "--no-figures", "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir,
                COSIM_FMI_CALLS=calls)
    return p, out


@needs_compiler
def test_the_paper_run_gives_the_same_bytes_either_way(tmp_path, fmu_dir):
    results = {}
    for calls in ("c", "ctypes"):
        p, out = _run(tmp_path, fmu_dir, calls, "--stop-time", "1")
        assert p.returncode == 0, p.stderr
        results[calls] = (out / "results.csv").read_bytes()
    assert results["c"] == results["ctypes"]
    assert len(results["c"].splitlines()) == 1002


@needs_compiler
def test_a_failing_fmu_fails_the_same_way_either_way(tmp_path, fmu_dir):
    fmus = build_fmus()
    system = faulty_system(tmp_path / "faulty.toml", fmus, mode=1)
    seen = {}
    for calls in ("c", "ctypes"):
        p, out = _run(tmp_path, fmu_dir, calls, "--system", str(system))
        assert p.returncode == 1
        seen[calls] = ([ln.replace(out.name, "RUN") for ln in p.stderr.splitlines() if ln.startswith("cosim:")],
                       (out / "results.csv").read_bytes())
    assert seen["c"] == seen["ctypes"]
    assert "fmi2DoStep returned status 'discard' at t=0.5" in seen["c"][0][0]


PROBE = "from cosim import fmi_calls; print(fmi_calls.backend())"


def test_without_a_compiler_the_calls_go_through_ctypes_silently(tmp_path, fmu_dir):
    """No compiler: ctypes, nothing on stderr."""
    env = {**os.environ, "CC": str(tmp_path / "no-such-cc"), "COSIM_COMPILE_CACHE": str(tmp_path / "cache"),
           "PYTHONPATH": str(ROOT)}
    env.pop(fmi_calls.ENV, None)
    p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env)
    assert (p.returncode, p.stdout.strip(), p.stderr) == (0, "ctypes", "")
    # a compile cache that cannot be created (a file is in the way): the same, in a whole run
    # (with the FMUs built already: the compiler itself is not changed, so they are not rebuilt)
    (tmp_path / "file").write_text("")
    p = run_cli("run", "--stop-time", "0.2", "--no-figures", "--out", str(tmp_path / "run"), cwd=tmp_path,
                fmu_dir=fmu_dir, COSIM_COMPILE_CACHE=str(tmp_path / "file" / "cache"), COSIM_FMI_CALLS="c")
    assert p.returncode == 0 and "warning" not in p.stderr.lower(), p.stderr
    assert (tmp_path / "run" / "results.csv").is_file()


@needs_compiler
def test_a_bad_setting_gets_one_warning_line_and_the_default(tmp_path):
    env = {**os.environ, fmi_calls.ENV: "fastest", "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", PROBE + "; print(fmi_calls.backend())"], capture_output=True,
                       text=True, env=env)
    assert p.returncode == 0 and p.stdout.split() == ["c", "c"]
    assert p.stderr.splitlines() == [
        "cosim: warning: $COSIM_FMI_CALLS = 'fastest' is not c or ctypes; ignored (the default applies)"]
    env[fmi_calls.ENV] = "ctypes"
    p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env)
    assert (p.stdout.strip(), p.stderr) == ("ctypes", "")


@needs_compiler
def test_a_damaged_cached_extension_is_compiled_again(tmp_path):
    env = {**os.environ, "COSIM_COMPILE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    env.pop(fmi_calls.ENV, None)
    probe = "from cosim import fmi_calls; print(fmi_calls.backend(), fmi_calls.extension_path())"
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    backend, path = p.stdout.split()
    assert backend == "c" and Path(path).is_file() and Path(path).parent == tmp_path / "cache"
    Path(path).write_bytes(b"not a shared library")
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert p.stdout.split()[0] == "c" and p.stderr == ""
    assert Path(path).read_bytes() != b"not a shared library"


C_FMU_SOURCE = ROOT / "tests" / "c_fmu" / "cgain.c"
C_FMU_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="CGain" guid="{5f0c1f4e-3b7d-4c55-9a8e-0c9a7c1d2e11}"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="cgain" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="k" valueReference="0" causality="parameter" variability="tunable"><Real start="2"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="1" causality="parameter" variability="tunable"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="fail_status" valueReference="2" causality="parameter" variability="tunable"><Real start="2"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="3" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="n" valueReference="5" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies="4"/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5" dependencies="1 4"/>
      <Unknown index="6" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def c_fmu(tmp_path_factory):
    """tests/c_fmu/cgain.c built into an FMU: an FMU with no Python inside."""
    if not HAVE_COMPILER:
        pytest.skip("no C compiler here")
    import zipfile

    import fmpy
    d = tmp_path_factory.mktemp("cgain")
    lib = d / "cgain.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([CC, "-shared", "-fPIC", "-O1", f"-I{headers}", "-o", str(lib), str(C_FMU_SOURCE)], check=True)
    fmu = d / "CGain.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", C_FMU_DESCRIPTION)
        z.write(lib, f"binaries/{fmpy.platform}/cgain.so")
    return fmu


def _c_system(tmp_path, fmu, **params):
    values = ", ".join(f"{k} = {v}" for k, v in params.items())
    path = tmp_path / "cgain.toml"
    path.write_text(f"""stop_time = 1.0
step = 0.1
[instances.g]
fmu = "{fmu}"
parameters = {{ {values} }}
[[sources]]
kind = "sine"
amplitude = 1.5
frequency = 1.0
targets = {{ "g.u" = 0 }}
""")
    return path


@needs_compiler
def test_a_c_fmu_runs_the_same_either_way(tmp_path, fmu_dir, c_fmu):
    """An FMU without Python inside: the same rows, y = k u read in the row of u, n counting steps."""
    import numpy as np
    system = _c_system(tmp_path, c_fmu, k=3.0)
    out = {}
    for calls in ("c", "ctypes"):
        p, run = _run(tmp_path, fmu_dir, calls, "--system", str(system))
        assert p.returncode == 0, p.stderr
        out[calls] = (run / "results.csv").read_bytes()
    assert out["c"] == out["ctypes"]
    data = np.loadtxt(tmp_path / "run-c" / "results.csv", delimiter=",", skiprows=1)
    assert data.shape == (11, 4)
    np.testing.assert_allclose(data[:, 1], 1.5 * np.sin(2 * np.pi * data[:, 0]), atol=1e-12)
    np.testing.assert_array_equal(data[:, 2], 3.0 * data[:, 1])
    np.testing.assert_array_equal(data[:, 3], np.arange(11.0))


@needs_compiler
@pytest.mark.parametrize("status, name", [(2, "discard"), (3, "error")])
def test_a_c_fmu_that_fails_fails_the_same_way_either_way(tmp_path, fmu_dir, c_fmu, status, name):
    system = _c_system(tmp_path, c_fmu, fail_at=0.5, fail_status=status)
    seen = {}
    for calls in ("c", "ctypes"):
        p, out = _run(tmp_path, fmu_dir, calls, "--system", str(system))
        assert p.returncode == 1, p.stderr
        seen[calls] = ([ln.replace(out.name, "RUN") for ln in p.stderr.splitlines() if ln.startswith("cosim:")],
                       (out / "results.csv").read_bytes())
    assert seen["c"] == seen["ctypes"]
    (line,), rows = seen["c"]
    assert f"instance 'g' (CGain): fmi2DoStep returned status '{name}' at t=0.5 s" in line
    assert "cgain: failing on purpose at t=0.5" in line
    assert len(rows.splitlines()) == 1 + 5          # the header and the rows of t = 0 ... 0.4
