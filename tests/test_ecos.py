"""The exported SSP in Ecos (https://github.com/Ecos-platform/ecos), a C++ co-simulation
engine: its ``ecos`` command line runs the FMUs in a process without Python, with an
empty environment.

Optional: runs only where ``ecospy`` (PyPI) is installed and its binary loads (it needs
Debian's ``libtbb12``); CI does not install it. Ecos 0.7.2 applies an SSP's parameter
values only for a parameter set named on its command line (``--parameterSet``; our
export names every inline set ``parameters``), which is what the README tells users.

Ecos's fixed-step algorithm feeds every instance the values after the previous step, as
our ``jacobi``: its CSV (printed with 6 decimals) equals our run to 1e-6, the plant's
states row for row and the controller's ``u`` one row later in ours (Ecos records an output
as it reads after the step, ours records the voltage the plant got over the step).

CI installs ecospy and libtbb12 (.ci/run), and there this test must run: a skip fails it
(``ci_must_run``, tests/conftest.py).
"""
from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cosim.recorder import read_columns
from cli_helpers import copy_fmus, run_cli


def _ecos_binary():
    spec = importlib.util.find_spec("ecospy")
    if spec is None or not spec.submodule_search_locations:
        return None
    exe = Path(list(spec.submodule_search_locations)[0]) / "binaries" / "ecos"
    if not exe.is_file():
        return None
    if not os.access(exe, os.X_OK):
        try:
            exe.chmod(0o755)
        except OSError:
            return None
    probe = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    return exe if probe.returncode == 0 else None


ECOS = _ecos_binary()
# CI installs ecospy and libtbb12 (.ci/run): there a skip is a failure (tests/conftest.py)
pytestmark = [pytest.mark.ci_must_run("ecos"),
              pytest.mark.skipif(ECOS is None, reason="ecospy (with Debian's libtbb12) is not installed")]


def test_ecos_runs_the_exported_ssp_like_our_jacobi_master(tmp_path, fmu_path):
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC", "SineSignal"))
    ssp = tmp_path / "paper.ssp"
    common = ["--stop-time", "1", "--set", "plant.sigma0=300", "--set", "controller.K_d=12"]
    p = run_cli("export-ssp", *common, str(ssp), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    p = run_cli("run", *common, "--algorithm", "jacobi", "--out", str(tmp_path / "ours"), "--no-figures",
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    work = tmp_path / "ecos"
    work.mkdir()
    proc = subprocess.run([str(ECOS), "simulate", "--path", str(ssp), "--stepSize", "0.001", "--stopTime", "1",
                           "--parameterSet", "parameters", "-l", "warn"],
                          cwd=work, env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = list(csv.DictReader((work / "paper.csv").open(), skipinitialspace=True))
    assert float(rows[-1]["plant::sigma0[REAL]"]) == 300.0 and float(rows[-1]["controller::K_d[REAL]"]) == 12.0
    t = np.array([float(r["time"]) for r in rows])
    ours = read_columns(tmp_path / "ours" / "results.csv", ["time", "plant.theta", "plant.omega", "controller.u"])
    k = np.rint(t / 1e-3).astype(int)
    np.testing.assert_allclose(ours["time"][k], t, atol=1e-12)
    for ecos_name, our_name in (("plant::theta[REAL]", "plant.theta"), ("plant::omega[REAL]", "plant.omega")):
        e = np.array([float(r[ecos_name]) for r in rows])
        assert np.abs(e - ours[our_name][k]).max() <= 1e-6 * max(1.0, np.abs(e).max()), ecos_name
    # Ecos records every variable as it reads after a step, the inputs of the next step set
    # (its CSV row t_k: the controller's u computed from the plant's outputs at t_k). Our
    # results.csv row k holds the voltage the plant got over [t_k, t_k + h), which under
    # Jacobi is the controller's output from the step before: row k+1 holds what Ecos shows
    # at t_k. Like with like: Ecos's u at t_k against our u at t_(k+1).
    u = np.array([float(r["controller::u[REAL]"]) for r in rows])
    ours_u = ours["controller.u"]
    inside = k + 1 < len(ours_u)
    scale = max(1.0, np.abs(u).max())
    assert np.abs(u[inside] - ours_u[k[inside] + 1]).max() <= 1e-6 * scale
    # ... and the two records are one step apart, not equal: the comparison fails if either moves
    assert np.abs(u - ours_u[k]).max() > 1e-3 * scale
    assert np.abs([float(r["plant::theta[REAL]"]) for r in rows]).max() > 0.04   # it tracked the reference
