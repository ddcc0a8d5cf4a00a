"""Swapped halves, through ``cosim run --plant/--controller`` as a user runs it:

* our controller (AFSMC) drives a plant FMU that is not ours: tests/fixtures/cosimtest_inertia.py,
  plain pythonfmu, rigid inertia with Coulomb friction and 20 % more inertia than the plant
  the controller's model assumes;
* our plant (DCMotor) is driven by a controller FMU that is not ours: the ``fakectrl`` PD
  fixture (u = alpha_ref - 400 e - 40 de, no integral action, no compensation).

Bounds (paper scenario, reference amplitude 0.05 rad, window t >= 2 s):
* AFSMC on the foreign plant: its adaptive compensation absorbs the mismatch, so the error
  must stay far below the amplitude: max |e| <= 5e-3 rad (10 %), measured 1.4e-3 (RMS 3.5e-4);
* PD on our plant: without integral action the lumped disturbance f (friction + load,
  |f| <= 12.6 rad/s2, docs/design.md) leaves an error of order |f| / (b kp) = 12.6 / (2 * 400)
  = 0.016 rad: max |e| <= 0.02 rad and RMS <= 0.016 rad, measured 0.0154 / 0.0106 (an error
  of that amplitude, roughly sinusoidal, has RMS amplitude / sqrt(2)).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.recorder import read_columns
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus, declare_no_feedthrough

HERE = Path(__file__).parent
STOP = "5"
PLANT_COLS = ["plant.u", "plant.T_load", "plant.theta", "plant.omega", "plant.i_a", "plant.T_friction"]
CTRL_COLS = ["controller.theta_ref", "controller.omega_ref", "controller.alpha_ref", "controller.theta",
             "controller.omega", "controller.u", "controller.s", "controller.f_hat",
             "controller.T_friction_hat", "controller.T_load_hat"]


cosim = run_cli


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("swap_fmus"), fmu_path, ("DCMotor", "AFSMC"))


@pytest.fixture(scope="module")
def inertia_fmu(tmp_path_factory):
    from pythonfmu import FmuBuilder
    out = tmp_path_factory.mktemp("inertia")
    fmu = Path(FmuBuilder.build_FMU(HERE / "fixtures" / "cosimtest_inertia.py", dest=out))
    declare_no_feedthrough(fmu)
    return fmu


def check_run(out, plant_fmu=None, controller_fmu=None):
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["steps"] == 5000
    header = (out / "results.csv").open().readline().strip().split(",")
    assert header == ["time"] + PLANT_COLS + CTRL_COLS
    cols = read_columns(out / "results.csv", header)
    t = cols["time"]
    assert len(t) == 5001 and t[0] == 0.0 and t[-1] == pytest.approx(5.0)
    for c in header:
        assert np.all(np.isfinite(cols[c])), c
    np.testing.assert_array_equal(cols["plant.theta"], cols["controller.theta"])
    np.testing.assert_allclose(cols["controller.theta_ref"], 0.05 * np.sin(2 * np.pi * t), atol=1e-15)
    np.testing.assert_allclose(cols["plant.T_load"], 10 * np.sin(2 * np.pi * t), atol=1e-13)
    if plant_fmu:
        assert metrics["fmus"]["plant"]["path"] == str(plant_fmu)
    if controller_fmu:
        assert metrics["controller"] == str(controller_fmu)
    e = (cols["plant.theta"] - cols["controller.theta_ref"])[t >= 2.0]
    return cols, metrics, np.abs(e).max(), np.sqrt(np.mean(e ** 2))


def test_our_controller_drives_a_foreign_plant(tmp_path, fmu_dir, inertia_fmu):
    out = tmp_path / "run"
    p = cosim("run", "--plant", str(inertia_fmu), "--stop-time", STOP, "--out", str(out), "--no-figures",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    cols, metrics, emax, erms = check_run(out, plant_fmu=inertia_fmu)
    print(f"AFSMC on the foreign plant: max |e| = {emax:.3g} rad, rms = {erms:.3g} rad")
    assert emax <= 5e-3, emax
    assert metrics["max_tracking_error"] == pytest.approx(emax, rel=1e-12)
    # u is what the plant got (the controller's held output of the step)
    np.testing.assert_array_equal(cols["plant.u"], cols["controller.u"])


def test_a_foreign_controller_drives_our_plant(tmp_path, fmu_dir):
    pd = build_fmus()["fakectrl"]
    out = tmp_path / "run"
    p = cosim("run", "--controller", str(pd), "--stop-time", STOP, "--out", str(out), "--no-figures",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    cols, metrics, emax, erms = check_run(out, controller_fmu=pd)
    assert emax <= 0.02 and erms <= 0.016, (emax, erms)
    assert np.all(cols["controller.f_hat"] == 0.0)   # the PD reports no estimates


def test_both_halves_foreign(tmp_path, fmu_dir, inertia_fmu):
    pd = build_fmus()["fakectrl"]
    out = tmp_path / "run"
    p = cosim("run", "--plant", str(inertia_fmu), "--controller", str(pd), "--stop-time", STOP,
              "--out", str(out), "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    _, _, emax, _ = check_run(out, plant_fmu=inertia_fmu, controller_fmu=pd)
    assert emax <= 0.02
