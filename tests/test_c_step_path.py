"""The C per-step path of our FMUs (cosim/shim/fast_path.h, issue 33 item 1), FMI 2.0 and 3.0.

Once initialisation has ended, the FMI 2.0 shim answers fmi2SetReal of the inputs, fmi2GetReal
of the outputs and parameters and fmi2DoStep itself, on C arrays, through the compiled model's
``fast_outputs`` / ``fast_advance``; every other call hands the instance back to the Python
slave first. What must hold, and is checked here:

* the model functions compute exactly what the slave's methods compute (bit for bit), in the
  pure modules as the tests import them;
* in an FMU, a plain loop's steps really run on the C path (the Python ``do_step`` is not
  called), and ``COSIM_FAST_PATH=0`` keeps them all in Python;
* a master that mixes in other calls (parameters, a part of the inputs, FMU states, a
  rollback) gets the same values, bit for bit, as on the Python path;
* a failure (an input that is not finite, a bad step size or time, a step after a failure)
  gives the same status and the same message as on the Python path.
"""
from __future__ import annotations

import math
import random
import sys

import numpy as np
import pytest
from fmi3_driver import Fmu3Driver
from fmpy.fmi1 import FMICallException

from fmu_sources.servo import afsmc_identified, plant_model
from fmu_sources.servo.afsmc_identified import IdentifiedKernel
from fmu_sources.servo.control_laws import afsmc_initial_state
from fmu_sources.servo.controller_parameters import AFSMC_PARAMETERS, afsmc_config
from fmu_sources.servo.fmi_slave import FAST_PATH_ENV
from fmu_sources.servo.parameters import defaults
from fmu_sources.servo.plant_model import PLANT_PARAMETERS, PlantParams, make_stepper

H = 1e-3


def bits(values):
    return [float(v).hex() for v in values]


# ------------------------------------------------------------- the model functions
@pytest.mark.parametrize("integrator,L", [(1, None), (0, None), (1, 0.0)])
def test_plant_functions_are_the_steppers_arithmetic(integrator, L):
    values = defaults(PLANT_PARAMETERS)
    if L is not None:
        values["L"] = L
    p = PlantParams.from_mapping(values)
    stepper = make_stepper(p, 2.5e-4, integrator)
    rng = random.Random(7)
    for _ in range(200):
        x = [rng.uniform(-1, 1), rng.uniform(-20, 20), rng.uniform(-2, 2), rng.uniform(-1e-4, 1e-4)]
        u, T_load, h = rng.uniform(-24, 24), rng.uniform(-0.5, 0.5), rng.choice([1e-4, 1e-3, 4e-3])
        out = [0.0] * 4
        assert plant_model.fast_outputs(stepper, [u, T_load], x, out) == 0
        assert bits(out) == bits(stepper.outputs(tuple(x), u))
        expected_state = stepper(tuple(x), u, T_load, h)
        state = list(x)
        assert plant_model.fast_advance(stepper, [u, T_load], state, out, h) == 0
        assert bits(state) == bits(expected_state)
        assert bits(out) == bits(stepper.outputs(expected_state, u))


def test_plant_advance_changes_nothing_when_the_step_fails():
    stepper = make_stepper(PlantParams.from_mapping(defaults(PLANT_PARAMETERS)), 2.5e-4, 1)
    state, out = [0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]
    with pytest.raises(plant_model.SubstepLimitError):
        plant_model.fast_advance(stepper, [math.nan, 0.0], state, out, H)
    assert state == [0.0, 0.0, 0.0, 0.0] and out == [1.0, 2.0, 3.0, 4.0]


def test_afsmc_functions_are_the_kernels_evaluate_and_advance():
    cfg = afsmc_config(defaults(AFSMC_PARAMETERS))
    reference, kernel = IdentifiedKernel(cfg), IdentifiedKernel(cfg)
    for k in (reference, kernel):
        k.load(afsmc_initial_state(cfg))
    theta = omega = 0.0
    for step in range(400):
        t = step * H
        inputs = [0.1 * math.sin(6 * t), 0.6 * math.cos(6 * t), -3.6 * math.sin(6 * t), theta, omega]
        expected = reference.evaluate(*inputs)
        out = [0.0] * 5
        assert afsmc_identified.fast_outputs(kernel, inputs, [], out) == 0
        assert bits(out) == bits(expected)
        reference.advance(H)
        assert afsmc_identified.fast_advance(kernel, inputs, [], out, H) == 0
        assert bits(out) == bits(expected)            # held over the step
        theta += H * omega
        omega += H * (40 * expected[0] - 5 * omega)   # a crude plant, enough to move the law
    assert reference.dump() == kernel.dump()
    assert abs(theta) > 1e-3


# ------------------------------------------------------------------- in an FMU
def reference(t):
    w = 2 * math.pi
    return {"theta_ref": 0.05 * math.sin(w * t), "omega_ref": 0.05 * w * math.cos(w * t),
            "alpha_ref": -0.05 * w * w * math.sin(w * t)}


PLANT_OUT = ["theta", "omega", "i_a", "T_friction"]
CTRL_OUT = ["u", "s", "f_hat", "T_friction_hat", "T_load_hat"]


class Loop:
    """Plant and AFSMC through fmpy, with the call pattern ``mixed`` adds to the plain loop."""

    def __init__(self, fmus, mixed=False):
        self.plant = fmus.open("DCMotor", instance_name="plant")
        self.ctrl = fmus.open("AFSMC", instance_name="controller")
        self.get_state, self.set_state, self.free_state = fmus.state_calls
        self.plant.initialize()
        self.ctrl.initialize(inputs=reference(0.0))
        self.mixed = mixed
        self.saved = None

    def step(self, k):
        t = k * H
        theta, omega = self.plant.get(["theta", "omega"])
        row = []
        if self.mixed and k % 7 == 3:          # outputs with parameters, in another order
            row += self.plant.get(["R", "omega", "J", "theta"]) + self.ctrl.get(["K_d", "s", "lambda"])
        if self.mixed and k % 11 == 5:         # a part of the inputs, then the rest
            self.ctrl.set({"theta": theta})
            row += self.ctrl.get(["u"])
            self.ctrl.set({**reference(t), "omega": omega})
        else:
            self.ctrl.set({**reference(t), "theta": theta, "omega": omega})
        self.ctrl.step(t, H)
        u = self.ctrl.get(["u"])[0]
        self.plant.set({"u": u, "T_load": 10 * math.sin(2 * math.pi * t)})
        if self.mixed and k % 13 == 6:         # an FMU state taken and freed: the instance goes to Python
            state = getattr(self.plant.fmu, self.get_state)()
            getattr(self.plant.fmu, self.free_state)(state)
        self.plant.step(t, H)
        return row + self.plant.get(PLANT_OUT) + self.ctrl.get(CTRL_OUT)

    def run(self, steps):
        rows = []
        for k in range(steps):
            if self.mixed and k == 120:
                self.saved = [getattr(f.fmu, self.get_state)() for f in (self.plant, self.ctrl)]
            if self.mixed and k == 240:        # roll back to k = 120 and run that part again
                getattr(self.plant.fmu, self.set_state)(self.saved[0])
                getattr(self.ctrl.fmu, self.set_state)(self.saved[1])
                for k2 in range(120, 240):
                    rows.append(self.step(k2))
            rows.append(self.step(k))
        return np.array([[float(v).hex() for v in row] for row in rows], dtype=object)


class Fmus:
    """Opens our FMUs of one FMI version (2: the shim, 3: the bridge) through fmpy."""

    def __init__(self, version, driver, fmu_path, fmu3_path):
        self.version, self.driver, self.opened = version, driver, []
        self.path = fmu_path if version == 2 else fmu3_path
        self.state_calls = (("getFMUstate", "setFMUstate", "freeFMUstate") if version == 2 else
                            ("getFMUState", "setFMUState", "freeFMUState"))

    def open(self, model, **kwargs):
        if self.version == 2:
            return self.driver(self.path(model), **kwargs)
        d = Fmu3Driver(self.path(model), **kwargs)
        self.opened.append(d)
        return d


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmus(request, driver, fmu_path, fmu3_path):
    f = Fmus(request.param, driver, fmu_path, fmu3_path)
    yield f
    for d in f.opened:
        d.close()


def bundled_slave_classes():
    """The ServoSlave classes of the FMUs' bundled packages loaded in this process."""
    return [m.ServoSlave for name, m in list(sys.modules.items())
            if name.endswith(".fmi_slave") and name != "fmu_sources.servo.fmi_slave" and hasattr(m, "ServoSlave")]


def count_calls(monkeypatch, method="do_step"):
    """The calls of the bundled ServoSlave classes' ``method`` from now on (a list of their arguments)."""
    calls = []
    for cls in bundled_slave_classes():
        original = getattr(cls, method)

        def counted(self, *args, original=original):
            calls.append(args)
            return original(self, *args)
        monkeypatch.setattr(cls, method, counted)
    return calls


def test_a_plain_loop_steps_on_the_c_path(fmus, monkeypatch):
    monkeypatch.delenv(FAST_PATH_ENV, raising=False)
    warm = Loop(fmus)                          # loads the bundled packages into this process
    warm.run(2)
    calls = count_calls(monkeypatch)
    assert bundled_slave_classes()
    Loop(fmus).run(50)
    assert calls == []                         # no step reached the Python slave

    monkeypatch.setenv(FAST_PATH_ENV, "0")
    Loop(fmus).run(50)
    assert len(calls) == 100                   # both instances, every step


def test_mixed_calls_give_the_python_paths_values(fmus, monkeypatch):
    monkeypatch.setenv(FAST_PATH_ENV, "0")
    expected = Loop(fmus, mixed=True).run(300)
    monkeypatch.delenv(FAST_PATH_ENV)
    steps, handed_back = count_calls(monkeypatch), count_calls(monkeypatch, "_fast_path_close")
    got = Loop(fmus, mixed=True).run(300)
    assert got.shape == expected.shape
    assert (got == expected).all()
    assert steps == []                         # every step on the C path ...
    assert len(handed_back) > 25               # ... and the other calls on the Python path


def failing_calls(fmus, case):
    """(status or 'ok', messages) of each call of ``case`` on a plant instance after 20 steps."""
    plant = fmus.open("DCMotor", instance_name="plant")
    plant.initialize()
    for k in range(20):
        plant.set({"u": 1.0, "T_load": 0.0})
        plant.step(k * H, H)
    outcome = []
    for call in case:
        try:
            call(plant)
            outcome.append("ok")
        except FMICallException as exc:
            outcome.append(exc.status)
    return outcome, [m for m in plant.messages if m[0] != "OK"], bits(plant.get(PLANT_OUT))


T20 = 20 * H
CASES = {
    "input not finite": [lambda p: p.set({"u": math.nan, "T_load": 0.0}), lambda p: p.step(T20, H),
                         lambda p: p.step(T20, H)],
    "step size 0": [lambda p: p.step(T20, 0.0), lambda p: p.step(T20, H)],
    "step size inf": [lambda p: p.step(T20, math.inf)],
    "step from another time": [lambda p: p.step(T20 + 5 * H, H), lambda p: p.step(T20, H)],
    "parameter set after initialisation": [lambda p: p.set({"R": 2.0}), lambda p: p.step(T20, H)],
    "a part of the inputs": [lambda p: p.set({"T_load": 0.3}), lambda p: p.step(T20, H)],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_failures_read_as_on_the_python_path(fmus, monkeypatch, case):
    monkeypatch.setenv(FAST_PATH_ENV, "0")
    expected = failing_calls(fmus, CASES[case])
    monkeypatch.delenv(FAST_PATH_ENV)
    got = failing_calls(fmus, CASES[case])
    assert got == expected
    if case != "a part of the inputs":
        assert expected[1]                     # the case does fail, with a message
