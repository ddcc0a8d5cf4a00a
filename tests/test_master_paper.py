"""The shipped paper system runs end to end with stand-in FMUs of the same interface
(the real DCMotor/AFSMC FMUs are built elsewhere)."""

import json

import numpy as np
import pytest

from cosim.loop import derive_order
from cosim.master import load_models, run_system
from cosim.recorder import read_columns
from cosim.system_files import load_builtin_system
from fixtures.build_test_fmus import build_fmus


@pytest.fixture(scope="module")
def resolver():
    f = build_fmus()
    return lambda names, fmu_dir: {"DCMotor": f["fakeplant"], "AFSMC": f["fakectrl"]}


def test_paper_system_schema():
    s = load_builtin_system("paper")
    assert list(s.instances) == ["plant", "controller"]
    assert (s.stop_time, s.step, s.algorithm, s.n_steps) == (10.0, 1e-3, "gauss-seidel", 10000)
    assert [f.file for f in s.figures] == ["fig2_friction.png", "fig3_load.png", "fig4_position.png",
                                           "fig5_tracking_error.png", "fig6_control.png"]
    assert s.sources[0].targets == {"controller.theta_ref": 0, "controller.omega_ref": 1, "controller.alpha_ref": 2}


def test_paper_system_runs(resolver, tmp_path):
    s = load_builtin_system("paper")
    s.stop_time = 3.0
    models = load_models(s.validate(), resolver)
    assert derive_order(s, models) == ["controller", "plant"]
    r = run_system(s, tmp_path, resolver=resolver)
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("rms_tracking_error", "max_tracking_error", "control_tv_per_s", "friction_nrmse",
                "load_nrmse", "lumped_nrmse", "status", "wall_time_s", "steps", "controller", "fmus"):
        assert key in m
    assert m["status"] == "ok" and m["steps"] == 3000 and m["controller"].endswith("CosimTestFakeCtrl.fmu")
    assert m["friction_nrmse"] == 1.0 and m["lumped_nrmse"] == 1.0      # stand-in estimates are 0
    # the stand-in PD tracks to 0.016 rad rms (measured); a motor that never moves scores 0.0353
    assert r.metrics["rms_tracking_error"] < 0.02
    for f in s.figures:
        assert (tmp_path / f.file).stat().st_size > 1000
    c = read_columns(tmp_path / "results.csv", ["time", "plant.u", "controller.u", "plant.theta",
                                                 "controller.theta", "controller.theta_ref", "plant.T_load"])
    assert len(c["time"]) == 3001
    window = c["time"] >= 2.0 - 1e-9
    err = c["plant.theta"][window] - c["controller.theta_ref"][window]
    assert r.metrics["rms_tracking_error"] == pytest.approx(float(np.sqrt(np.mean(err ** 2))), rel=1e-9)
    assert r.metrics["max_tracking_error"] == pytest.approx(float(np.max(np.abs(err))), rel=1e-9)
    assert np.ptp(c["plant.theta"][window]) > 0.05  # it moves (measured 0.068; reference 0.1 rad peak to peak)
    assert np.array_equal(c["plant.u"], c["controller.u"])         # u applied over [t_k, t_k+h)
    assert np.array_equal(c["plant.theta"], c["controller.theta"])  # theta(t_k) sampled at t_k
    np.testing.assert_allclose(c["controller.theta_ref"], 0.05 * np.sin(2 * np.pi * c["time"]), atol=1e-15)
    np.testing.assert_allclose(c["plant.T_load"], 10 * np.sin(2 * np.pi * c["time"]), atol=1e-13)
