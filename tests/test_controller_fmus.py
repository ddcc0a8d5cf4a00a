"""The controller FMUs (AFSMC, SMC, PID) built by cosim.build, exercised in fmpy.

Checks: the build validates them (build_fmu raises otherwise); the modelDescription
carries the tables' units, ranges and direct dependencies; out-of-range parameters make
fmi2ExitInitializationMode and NaN inputs make fmi2DoStep return fmi2Error with a clear
logged message; the sampled-data semantics (u held over the step); the state is JSON.
"""
from __future__ import annotations

import json
import math
import shutil

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fmi_callbacks import make_callbacks
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, CONTROLLER_INPUTS, PID_PARAMETERS,
                                                     SMC_PARAMETERS)

CONTROLLERS = ("AFSMC", "SMC", "PID")
TABLES = {"AFSMC": AFSMC_PARAMETERS, "SMC": SMC_PARAMETERS, "PID": PID_PARAMETERS}
OUTPUTS = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")


@pytest.fixture(scope="session")
def controller_fmus(fmu_path):
    """The session's builds (conftest.fmu_path: cosim.build.build_fmu, which validates them)."""
    return {m: fmu_path(m) for m in CONTROLLERS}


class Instance:
    """An fmpy FMU2Slave with a logger that keeps the messages."""

    def __init__(self, path, parameters=None):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.refs = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="ctrl")
        self.messages = []

        cb = make_callbacks(lambda status, message: self.messages.append((status, message)))
        self._cb = cb
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (parameters or {}).items():
            self.set(name, value)

    def set(self, name, value):
        self.fmu.setReal([self.refs[name]], [value])

    def get(self, name):
        return self.fmu.getReal([self.refs[name]])[0]

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self.dir, ignore_errors=True)

    def error_text(self):
        return " | ".join(m for status, m in self.messages if status >= 3)


@pytest.mark.parametrize("model", CONTROLLERS)
def test_interface_matches_tables(controller_fmus, model):
    md = read_model_description(str(controller_fmus[model]))
    by_name = {v.name: v for v in md.modelVariables}
    for p in TABLES[model]:
        v = by_name[p.name]
        assert v.causality == "parameter" and v.variability == "fixed"
        assert (v.unit or "") == p.unit
        assert float(v.start) == pytest.approx(p.default)
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert inputs == [p.name for p in CONTROLLER_INPUTS]
    assert outputs == list(OUTPUTS)
    assert by_name["u"].unit == "V" and by_name["T_load_hat"].unit == "N.m" and by_name["f_hat"].unit == "rad/s2"
    # outputs depend directly on (all) the inputs
    for out in md.outputs:
        assert out.dependencies is None or len(out.dependencies) == 0 or \
            {d.name for d in out.dependencies} == set(inputs)


BAD_PARAMETERS = [
    ("AFSMC", "eta", 0.0, "eta"), ("AFSMC", "lambda", -1.0, "lambda"), ("AFSMC", "b", 0.0, "b != 0"),
    ("AFSMC", "n_theta", 2.5, "not an integer"), ("AFSMC", "K_d", math.nan, "K_d"),
    ("SMC", "w", -1.0, "w"), ("SMC", "b", 0.0, "b != 0"),
    ("PID", "T_f", 0.0, "T_f"), ("PID", "k_ff", 2.0, "k_ff"),
]


@pytest.mark.parametrize("model,name,value,fragment", BAD_PARAMETERS)
def test_out_of_range_parameter_fails_initialization(controller_fmus, model, name, value, fragment):
    inst = Instance(controller_fmus[model], {name: value})
    try:
        with pytest.raises(FMICallException) as info:
            inst.fmu.exitInitializationMode()
        assert info.value.status == 3  # fmi2Error
        text = inst.error_text()
        assert name in text and fragment in text, text
        assert "range" in text or "integer" in text, text
    finally:
        inst.close()


@pytest.mark.parametrize("model", CONTROLLERS)
def test_nan_input_fails_step(controller_fmus, model):
    inst = Instance(controller_fmus[model])
    try:
        inst.fmu.exitInitializationMode()
        inst.fmu.doStep(0.0, 1e-3)
        inst.set("omega", math.nan)
        with pytest.raises(FMICallException) as info:
            inst.fmu.doStep(1e-3, 1e-3)
        assert info.value.status == 3
        text = inst.error_text()
        assert "omega" in text and "not finite" in text and "t = 0.001" in text, text
        with pytest.raises(FMICallException):  # no master can continue after the failure
            inst.fmu.doStep(2e-3, 1e-3)
    finally:
        inst.close()


FIRST_U = {"SMC": 11.0, "AFSMC": 1.75, "PID": 96.0}
# theta = 0.005: s = -0.1; SMC (1 + 20)/2; PID 9600 * 0.005 + I(1 ms) = 48 + 1e-3 * 256000 * 0.01;
# AFSMC: (f_hat + 1 + 1.5)/2 with f_hat from the weights after one step (test_afsmc_fmu_by_hand)
SECOND_U = {"SMC": 10.5, "PID": 48.0 + 2.56, "AFSMC": None}


@pytest.mark.parametrize("model", CONTROLLERS)
def test_output_is_sampled_and_held(controller_fmus, model):
    """u reflects the inputs set at t, stays held after doStep, and the estimates of the baselines are 0."""
    inst = Instance(controller_fmus[model])
    try:
        inst.fmu.exitInitializationMode()
        inst.set("theta_ref", 0.01)
        u0 = inst.get("u")
        # direct feedthrough, by hand for the defaults: e = -0.01, s = lambda e = -0.2, a = 2.01, b = 2
        # SMC (2 + 20)/2, AFSMC with zero weights (2 + 1.5)/2, PID K_p e_p = 9600 * 0.01
        assert u0 == pytest.approx(FIRST_U[model], rel=1e-12)
        inst.fmu.doStep(0.0, 1e-3)
        assert inst.get("u") == u0  # held over the step, not recomputed
        inst.set("theta", 0.005)
        if SECOND_U[model] is not None:
            assert inst.get("u") == pytest.approx(SECOND_U[model], rel=1e-12)  # new sample, new inputs
        else:
            assert inst.get("u") != u0
        if model != "AFSMC":
            assert inst.get("f_hat") == inst.get("T_friction_hat") == inst.get("T_load_hat") == 0.0
    finally:
        inst.close()


@pytest.mark.parametrize("model", CONTROLLERS)
def test_state_is_json(model):
    """The full internal state (weights, filters, held sample) is plain JSON data."""
    import importlib
    cls = getattr(importlib.import_module(f"fmu_sources.{model}"), model)
    slave = cls(instance_name="x")
    slave.exit_initialization_mode()
    slave.theta_ref, slave.omega_ref, slave._dirty = 0.02, 0.1, True
    for k in range(5):
        assert slave.do_step(k * 1e-3, 1e-3)
        slave.theta, slave._dirty = 0.001 * k, True
    restored = json.loads(json.dumps(slave.state))
    assert restored == slave.state
    assert "law" in restored and "held" in restored and "u" in restored["held"]
    if model == "AFSMC":
        law = restored["law"]
        assert law["obs_k"] > 0.0 and any(v != 0.0 for v in law["id_lp"]) and law["id_g"][0] > 0.0


def test_afsmc_fmu_by_hand(controller_fmus):
    """The AFSMC FMU with the paper's law (``estimator = 0``): u, f_hat, estimates and weight update
    over three samples, against the law written out (law_reference.py) with the memberships of
    the default config's grids."""
    from fmu_sources.servo.controller_parameters import afsmc_config, defaults_of
    from law_reference import afsmc_expected, afsmc_weights_after, observer_after

    cfg = afsmc_config({**defaults_of(AFSMC_PARAMETERS), "estimator": 0.0})
    samples = [(0.01, 0.1, 0.0, 0.002, 0.05), (0.012, 0.1, 0.3, 0.003, 0.06), (0.0125, -0.2, 0.1, 0.0026, -0.1)]
    h = 1e-3
    state = {"theta_F": [0.0] * cfg.friction_grid.size, "theta_L": list(cfg.load_grid.centres[0]),
             "zeta": 0.0, "theta_prev": 0.0, "has_prev": 0.0, "obs_p": 0.0, "obs_k": 0.0,
             "obs_m": 0.0, "obs_a": 0.0}
    inst = Instance(controller_fmus["AFSMC"])
    try:
        inst.set("estimator", 0.0)
        inst.fmu.exitInitializationMode()
        for k, values in enumerate(samples):
            for name, v in zip(("theta_ref", "omega_ref", "alpha_ref", "theta", "omega"), values):
                inst.set(name, v)
            want = afsmc_expected(cfg, state, values)
            for name in OUTPUTS:
                assert inst.get(name) == pytest.approx(want[name], rel=1e-11, abs=1e-12), (k, name)
            inst.fmu.doStep(k * h, h)
            theta_F, theta_L = afsmc_weights_after(cfg, state, want, h)
            obs_p, obs_k, obs_m, obs_a = observer_after(cfg, want, want["u"], h)
            state = {"theta_F": list(theta_F), "theta_L": list(theta_L), "zeta": want["zeta"],
                     "theta_prev": values[3], "has_prev": 1.0, "obs_p": obs_p, "obs_k": obs_k,
                     "obs_m": obs_m, "obs_a": obs_a}
        # the case exercises both parts of the compensation
        assert abs(want["T_friction_hat"]) > 1e-3 and abs(want["T_load_hat"]) > 1e-3
    finally:
        inst.close()


def test_afsmc_fmu_runs_the_identified_law(controller_fmus):
    """The default AFSMC FMU (identified friction part) gives, sample by sample, what the
    reference functions afsmc_evaluate / afsmc_advance give (tests/test_friction_id.py checks
    those against LuGre and exact least squares), near a tracked orbit so that the law adapts."""
    import math

    from fmu_sources.servo import control_laws as cl
    from fmu_sources.servo.controller_parameters import afsmc_config, defaults_of

    cfg = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    state = cl.afsmc_initial_state(cfg)
    h = 1e-3
    inst = Instance(controller_fmus["AFSMC"])
    try:
        inst.fmu.exitInitializationMode()
        for k in range(300):
            t = k * h
            w = 2 * math.pi
            ref = (0.05 * math.sin(w * t), 0.05 * w * math.cos(w * t), -0.05 * w * w * math.sin(w * t))
            values = (*ref, ref[0] + 1e-5 * math.sin(37 * t), ref[1] + 3e-4 * math.cos(53 * t))
            for name, v in zip(("theta_ref", "omega_ref", "alpha_ref", "theta", "omega"), values):
                inst.set(name, v)
            want = cl.afsmc_evaluate(cfg, state, *values)
            for name in OUTPUTS:
                assert inst.get(name) == want[name], (k, name)
            inst.fmu.doStep(t, h)
            state = cl.afsmc_advance(cfg, state, want, h)
        assert any(c != 0.0 for c in state["id_c"]) and abs(want["T_friction_hat"]) > 1e-3
    finally:
        inst.close()
