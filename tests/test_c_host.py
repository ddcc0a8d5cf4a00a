"""DCMotor.fmu in a host that is not Python: tests/c_host/fmi_host.c, compiled here with the
system C compiler, dlopen()s the FMU's binary and drives it through the FMI 2.0 C API.

How the C process gets Python: the FMU's shim (cosim/shim/fmi2_shim.c) loads libpython
itself (the build's library, or $SERVO_FMU_LIBPYTHON) and starts the interpreter with the
build's PYTHONHOME and site-packages where the host sets none, so no LD_PRELOAD and no
variable is needed on the build machine (``test_c_host_needs_no_environment`` runs under
``env -i``). What happens elsewhere and with several FMUs: tests/test_c_host_runtime.py.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.master import run_system
from cosim.recorder import read_columns
from cosim.system import system_from_dict

HERE = Path(__file__).parent
N, H = 2000, 1e-3


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("c_host") / "fmi_host"
    subprocess.run([cc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "fmi_host.c"),
                    "-ldl", "-lm"], check=True)
    return exe


def python_env(numpy=False):
    env = {"PATH": "/usr/bin:/bin", "PYTHONHOME": sys.base_prefix}
    if numpy:
        env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    return env


def run_host(host, fmu, tmp_path, env, params=()):
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    for so in (unzip / "binaries" / "linux64").iterdir():
        so.chmod(0o755)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    csv = tmp_path / "c_host.csv"
    args = [str(host), str(unzip), md.coSimulation.modelIdentifier, md.guid, str(csv), str(N), repr(H),
            *[str(vr[n]) for n in ("u", "T_load", "theta", "omega", "i_a", "T_friction")],
            *[f"{vr[k]}={v!r}" for k, v in params]]
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
    return proc, csv


def test_c_host_trajectory_equals_our_master(host, fmu_path, tmp_path):
    fmu = fmu_path("DCMotor")
    proc, csv = run_host(host, fmu, tmp_path, python_env(), params=[("sigma0", 300.0)])
    assert proc.returncode == 0, proc.stderr
    c = np.genfromtxt(csv, delimiter=",", names=True)
    assert len(c) == N + 1
    system = system_from_dict({
        "stop_time": N * H, "step": H,
        "instances": {"plant": {"fmu": str(fmu), "parameters": {"sigma0": 300.0}}},
        "sources": [{"kind": "sine", "amplitude": 2.0, "frequency": 0.5, "targets": {"plant.u": 0}},
                    {"kind": "sine", "amplitude": 1.0, "frequency": 1.0, "targets": {"plant.T_load": 0}}]})
    run_system(system, tmp_path / "ours", figures=False)
    ours = read_columns(tmp_path / "ours" / "results.csv",
                        ["time", "plant.u", "plant.theta", "plant.omega", "plant.i_a", "plant.T_friction"])
    np.testing.assert_allclose(c["time"], ours["time"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["u"], ours["plant.u"], rtol=0, atol=1e-14)
    for name in ("theta", "omega", "i_a", "T_friction"):
        err = np.abs(c[name] - ours[f"plant.{name}"]).max()
        scale = np.abs(ours[f"plant.{name}"]).max()
        assert err <= 1e-12 * max(scale, 1.0), f"{name}: C host vs master differ by {err:.3g}"
    assert np.abs(c["theta"]).max() > 1e-2   # the motor moved


def run_controller_as_plant(host, fmu, tmp_path, env):
    """Drive a controller FMU through the host's plant-shaped loop (10 steps): only the
    instantiate/initialise/step path is exercised, with whatever it outputs."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    # the plant interface mapped onto controller variables of the same causality
    remap = {"u": "theta", "T_load": "omega", "theta": "u", "omega": "s", "i_a": "f_hat", "T_friction": "T_load_hat"}
    args = [str(host), str(unzip), md.coSimulation.modelIdentifier, md.guid, str(tmp_path / "a.csv"), "10", "0.001",
            *[str(vr[remap[n]]) for n in ("u", "T_load", "theta", "omega", "i_a", "T_friction")]]
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = np.genfromtxt(tmp_path / "a.csv", delimiter=",", names=True)
    assert len(rows) == 11 and np.all(np.isfinite(rows["theta"]))


def test_c_host_with_numpy_on_the_path_loads_a_numpy_fmu(host, fmu_path, tmp_path):
    """AFSMC, whose bundled code imports numpy, in the C host with PYTHONHOME and
    PYTHONPATH = site-packages set by the host."""
    run_controller_as_plant(host, fmu_path("AFSMC"), tmp_path, python_env(numpy=True))


def test_c_host_needs_no_environment(host, fmu_path, tmp_path):
    """With nothing set (env -i: no PYTHONHOME, PYTHONPATH or LD_PRELOAD) the shim loads
    libpython and points the embedded interpreter at the environment that built the FMU."""
    run_controller_as_plant(host, fmu_path("AFSMC"), tmp_path, {})
