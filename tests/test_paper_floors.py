"""Paper-scenario floors (docs/design.md sections 4-5), measured with the built FMUs in fmpy.

Each controller FMU is run against the plant FMU (DCMotor) by a minimal fmpy loop at a
1 ms step for 10 s: the controller samples the plant outputs and the reference at t, its
u is applied to the plant over [t, t+h), and each row is recorded at t. The measures of
docs/design.md section 5 are computed over t >= 2 s by the small numpy helpers below.
"""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest


W = 2.0 * math.pi
H = 1e-3
T_END = 10.0
WINDOW = 2.0
COLUMNS = ("time", "theta", "theta_ref", "u", "T_friction", "T_load", "T_friction_hat", "T_load_hat",
           "s", "f_hat")


def reference(t: float) -> tuple:
    """theta_ref = 0.05 sin(2 pi t) [rad] and its exact derivatives."""
    return 0.05 * math.sin(W * t), 0.05 * W * math.cos(W * t), -0.05 * W * W * math.sin(W * t)


def load_torque(t: float) -> float:
    """T_load = 10 sin(2 pi t) [N.m]."""
    return 10.0 * math.sin(W * t)


def _open(path, name):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    unzipdir = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    return fmu, refs, unzipdir


def run_pair(plant_fmu, controller_fmu, t_end=T_END, h=H, controller_parameters=None) -> dict:
    """Run plant and controller with fmpy; return the recorded columns as arrays."""
    plant, pr, pdir = _open(plant_fmu, "plant")
    ctrl, cr, cdir = _open(controller_fmu, "controller")
    try:
        for fmu in (plant, ctrl):
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
        for name, value in (controller_parameters or {}).items():
            ctrl.setReal([cr[name]], [value])
        for fmu in (plant, ctrl):
            fmu.exitInitializationMode()
        c_in = [cr[n] for n in ("theta_ref", "omega_ref", "alpha_ref", "theta", "omega")]
        c_out = [cr[n] for n in ("u", "T_friction_hat", "T_load_hat", "s", "f_hat")]
        p_out = [pr[n] for n in ("theta", "omega", "T_friction")]
        p_in = [pr["u"], pr["T_load"]]
        n = int(round(t_end / h))
        rows = np.empty((n + 1, len(COLUMNS)))
        for k in range(n + 1):
            t = k * h
            theta, omega, t_fric = plant.getReal(p_out)
            r = reference(t)
            ctrl.setReal(c_in, [r[0], r[1], r[2], theta, omega])
            if k < n:
                ctrl.doStep(t, h)
            u, tf_hat, tl_hat, s, f_hat = ctrl.getReal(c_out)
            tl = load_torque(t)
            rows[k] = (t, theta, r[0], u, t_fric, tl, tf_hat, tl_hat, s, f_hat)
            if k < n:
                plant.setReal(p_in, [u, tl])
                plant.doStep(t, h)
        return {name: rows[:, i] for i, name in enumerate(COLUMNS)}
    finally:
        for fmu, d in ((plant, pdir), (ctrl, cdir)):
            try:
                fmu.terminate()
                fmu.freeInstance()
            except Exception:
                pass
            shutil.rmtree(d, ignore_errors=True)


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def measures(run: dict, window: float = WINDOW) -> dict:
    """The measures of docs/design.md section 5 over t >= window."""
    m = run["time"] >= window - 1e-9
    r = {k: v[m] for k, v in run.items()}
    err = r["theta"] - r["theta_ref"]
    est = r["T_friction_hat"] + r["T_load_hat"]
    true = r["T_friction"] + r["T_load"]
    return {
        "rms_tracking_error": _rms(err),
        "max_tracking_error": float(np.max(np.abs(err))),
        "control_tv_per_s": float(np.sum(np.abs(np.diff(r["u"])))) / (r["time"][-1] - window),
        "friction_nrmse": _rms(r["T_friction_hat"] - r["T_friction"]) / _rms(r["T_friction"]),
        "load_nrmse": _rms(r["T_load_hat"] - r["T_load"]) / _rms(r["T_load"]),
        "lumped_nrmse": _rms(est - true) / _rms(true),
        "max_abs_f": float(np.max(np.abs(true))),  # |c T_load + d T_friction| with c = d = 1/J = 1
    }


@pytest.fixture(scope="session")
def paper_fmus(fmu_path):
    """The session's builds of the plant and the three controllers (conftest.fmu_path)."""
    return {m: fmu_path(m) for m in ("DCMotor", "AFSMC", "SMC", "PID")}


@pytest.fixture(scope="session")
def paper_results(paper_fmus):
    return {c: measures(run_pair(paper_fmus["DCMotor"], paper_fmus[c])) for c in ("AFSMC", "SMC", "PID")}


@pytest.fixture(scope="session")
def paper_law_results(paper_fmus):
    """The AFSMC with ``estimator = 0``: the fuzzy friction rules adapted by the paper's law alone."""
    return measures(run_pair(paper_fmus["DCMotor"], paper_fmus["AFSMC"], controller_parameters={"estimator": 0.0}))


# Floors about 20 % above what the default AFSMC measures through the FMUs (rms 2.50e-5 rad,
# TV 21 V/s, nrmse friction 0.019, load 0.053, lumped 0.046; benchmarks/split_study.py), so that a
# broken estimator (wrong sign, band, memory or default) fails them; SMC, which has no estimator,
# measures rms 3.20e-4 rad and TV 11900 V/s and meets none of them.
def test_afsmc_tracks_within_floor(paper_results):
    # measured 2.50e-5 rad (identified friction, load observer, boundary layer phi = 4/3 w h);
    # SMC 3.2e-4, PID 1.05e-4
    assert paper_results["AFSMC"]["rms_tracking_error"] <= 3.0e-5
    assert paper_results["PID"]["rms_tracking_error"] > 3.0e-5  # the floor needs the estimator


def test_afsmc_estimates_within_floors(paper_results):
    """The paper's figures 2 and 3: friction and load each on top of its true torque."""
    m = paper_results["AFSMC"]
    # measured: friction 0.019, load 0.053 (the observer's 9 ms lag on a 1 Hz load), lumped 0.046
    assert m["friction_nrmse"] <= 0.023
    assert m["load_nrmse"] <= 0.065
    assert m["lumped_nrmse"] <= 0.055


def test_the_papers_law_is_one_parameter_away(paper_law_results, paper_results):
    """``estimator = 0`` gives back the fuzzy friction rules under the paper's adaptive law (the
    earlier default, measured before the identified split: friction 0.660, load 0.204, lumped
    0.052, rms 2.82e-5): the lumped estimate is as good, the split is not."""
    m = paper_law_results
    assert m["friction_nrmse"] == pytest.approx(0.660, abs=0.01)
    assert m["load_nrmse"] == pytest.approx(0.204, abs=0.01)
    assert m["lumped_nrmse"] == pytest.approx(0.052, abs=0.003)
    assert m["rms_tracking_error"] == pytest.approx(2.82e-5, rel=0.03)
    assert m["friction_nrmse"] > 10 * paper_results["AFSMC"]["friction_nrmse"]


def test_afsmc_chatters_far_less_than_smc(paper_results):
    a, s = paper_results["AFSMC"], paper_results["SMC"]
    # measured 21.3 V/s: inside |s| < phi = 4/3 w h the switching term is linear, no sample-to-sample
    # flip of w/b; with phi = 0 (the literal sgn) it is 1050 V/s, SMC 11900
    assert a["control_tv_per_s"] <= 26.0
    assert a["control_tv_per_s"] <= s["control_tv_per_s"] / 100.0
    assert s["rms_tracking_error"] >= 9 * a["rms_tracking_error"]  # measured 11.3


def test_baselines_report_no_estimates_and_pid_tracks(paper_results):
    for name in ("SMC", "PID"):
        assert paper_results[name]["lumped_nrmse"] == pytest.approx(1.0)
    # the tuned PID is a sound baseline: it tracks the paper scenario stably
    assert paper_results["PID"]["max_tracking_error"] < 5e-3


def test_smc_gain_dominates_measured_bound(paper_results):
    """The SMC default gain is at least SMC_MARGIN x the measured bound of |f| (J = 1: f = T_L + T_f)."""
    from fmu_sources.servo.controller_parameters import F_BOUND_MEASURED, SMC_MARGIN, SMC_W_DEFAULT
    from fmu_sources.servo.plant_model import PlantParams
    assert PlantParams().J == 1.0
    measured = paper_results["AFSMC"]["max_abs_f"]
    assert F_BOUND_MEASURED == pytest.approx(measured, rel=0.02)
    assert SMC_W_DEFAULT >= SMC_MARGIN * measured
