"""The recorded control signal is the voltage the plant got (issue 20).

Row k of results.csv holds every connected input as set for step k and its source output
as the instance it feeds got it, so ``controller.u[k] == plant.u[k]`` in every row,
whatever the controller's feedthrough and for both algorithms:

* a plain pythonfmu controller that computes ``u`` in ``do_step`` (the fixture
  ``cosimtest_dostepctrl``): before the fix, Gauss-Seidel recorded the value read before
  its doStep, one row late (``controller.u[k+1] == plant.u[k]``, 1.5 V apart);
* our own controllers (``u`` computed when the inputs are set and held over the step):
  before the fix, Jacobi recorded the value computed from the inputs of step k while the
  plant got the one of step k-1 (0.44 V apart on the paper scenario), FMI and direct
  backends alike.

Every other connection (``plant.theta -> controller.theta``) must agree as well, and the
measure of the control signal follows the recorded column.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.metrics import total_variation_per_s
from cosim.recorder import read_columns
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

STOP = "2.05"
PAIRS = [("controller.u", "plant.u"), ("plant.theta", "controller.theta"), ("plant.omega", "controller.omega")]


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("recorded_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def _run(tmp_path, fmu_dir, *args):
    out = tmp_path / "run"
    p = run_cli("run", *args, "--stop-time", STOP, "--out", str(out), "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    header = (out / "results.csv").open().readline().strip().split(",")
    return read_columns(out / "results.csv", header), json.loads((out / "metrics.json").read_text())


def _check_agree(cols, metrics):
    for source, target in PAIRS:
        np.testing.assert_array_equal(cols[source], cols[target], err_msg=f"{source} vs {target}")
    assert np.max(np.abs(np.diff(cols["controller.u"]))) > 0        # a signal, not a constant
    tv = total_variation_per_s(cols["plant.u"], cols["time"], 2.0)
    assert metrics["control_tv_per_s"] == pytest.approx(tv, rel=1e-12)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_controller_that_computes_u_in_do_step_is_recorded_in_its_row(tmp_path, fmu_dir, algorithm):
    ctrl = build_fmus()["dostepctrl"]
    cols, metrics = _run(tmp_path, fmu_dir, "--controller", str(ctrl), "--algorithm", algorithm)
    _check_agree(cols, metrics)
    # and u is the PD law of the inputs of the row before (computed in the previous doStep)
    e = cols["controller.theta"] - cols["controller.theta_ref"]
    de = cols["controller.omega"] - cols["controller.omega_ref"]
    law = cols["controller.alpha_ref"] - 400.0 * e - 40.0 * de
    if algorithm == "gauss-seidel":      # computed in this step's doStep, before the plant's
        np.testing.assert_allclose(cols["controller.u"][:-1], law[:-1], rtol=1e-12, atol=1e-12)
    else:                                # Jacobi: the plant steps from the values after step k-1
        np.testing.assert_allclose(cols["controller.u"][1:], law[:-1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("algorithm,backend", [("jacobi", "fmi"), ("jacobi", "direct")])
def test_our_controller_is_recorded_as_the_plant_got_it(tmp_path, fmu_dir, algorithm, backend):
    cols, metrics = _run(tmp_path, fmu_dir, "--algorithm", algorithm, "--backend", backend)
    _check_agree(cols, metrics)
