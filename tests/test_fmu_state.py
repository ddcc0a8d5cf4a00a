"""FMU state (fmi2GetFMUstate / SetFMUstate / Serialize / DeSerialize) of every FMU of ours.

Save at t1, run to t2, restore, run to t2 again: bit-for-bit identical outputs; a
serialised state restored into a fresh instance continues identically; two instances of
the same FMU in one process never share state.
"""
import math

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.build import discover_models

H = 1e-3


def reference(t):
    w = 2 * math.pi
    return {"theta_ref": 0.05 * math.sin(w * t), "omega_ref": 0.05 * w * math.cos(w * t),
            "alpha_ref": -0.05 * w * w * math.sin(w * t)}


class Loop:
    """The paper loop (controller first, then plant) driven step by step through fmpy."""

    def __init__(self, driver, fmu_path, controller):
        self.plant = driver(fmu_path("DCMotor"), instance_name="plant")
        self.ctrl = driver(fmu_path(controller), instance_name="controller")
        self.plant.initialize()
        self.ctrl.initialize(inputs=reference(0.0))

    def step(self, k):
        t = k * H
        theta, omega = self.plant.get(["theta", "omega"])
        self.ctrl.set({**reference(t), "theta": theta, "omega": omega})
        self.ctrl.step(t, H)
        u, f_hat = self.ctrl.get(["u", "f_hat"])
        self.plant.set({"u": u, "T_load": 10 * math.sin(2 * math.pi * t)})
        self.plant.step(t, H)
        return [u, f_hat, *self.plant.get(["theta", "omega", "i_a", "T_friction"])]

    def run(self, k0, k1):
        return np.array([self.step(k) for k in range(k0, k1)])


@pytest.mark.parametrize("controller", ["AFSMC", "SMC", "PID"])
def test_save_restore_is_bit_identical(driver, fmu_path, controller):
    loop = Loop(driver, fmu_path, controller)
    loop.run(0, 300)
    saved = (loop.plant.fmu.getFMUstate(), loop.ctrl.fmu.getFMUstate())
    first = loop.run(300, 600)
    loop.plant.fmu.setFMUstate(saved[0])
    loop.ctrl.fmu.setFMUstate(saved[1])
    again = loop.run(300, 600)
    assert np.array_equal(first, again)
    assert np.ptp(first[:, 2]) > 0.01  # the loop really moved
    loop.plant.fmu.freeFMUstate(saved[0])
    loop.ctrl.fmu.freeFMUstate(saved[1])


@pytest.mark.parametrize("controller", ["AFSMC", "PID"])
def test_serialized_state_continues_in_a_fresh_instance(driver, fmu_path, controller):
    loop = Loop(driver, fmu_path, controller)
    loop.run(0, 400)
    blobs = []
    for fmu in (loop.plant.fmu, loop.ctrl.fmu):
        state = fmu.getFMUstate()
        blobs.append(fmu.serializeFMUstate(state))
        fmu.freeFMUstate(state)
    expected = loop.run(400, 700)

    fresh = Loop(driver, fmu_path, controller)
    for fmu, blob in zip((fresh.plant.fmu, fresh.ctrl.fmu), blobs):
        state = fmu.deSerializeFMUstate(blob)
        fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
    assert np.array_equal(fresh.run(400, 700), expected)


def test_instances_do_not_share_state(driver, fmu_path):
    a = Loop(driver, fmu_path, "AFSMC")
    b_ctrl = driver(fmu_path("AFSMC"), instance_name="other")
    b_ctrl.initialize({"eta": 1e-3})
    a.run(0, 200)
    b_ctrl.set({"theta": 0.01, "omega": 0.0})
    b_ctrl.step(0.0, H)
    u_b = b_ctrl.get(["u"])[0]
    # b has not learned anything from a's run: its f_hat is 0 (to round-off) at its first step
    assert abs(b_ctrl.get(["f_hat"])[0]) < 1e-12
    assert a.ctrl.get(["f_hat"])[0] != 0.0
    assert math.isfinite(u_b)


def test_every_fmu_declares_state_capabilities(fmu_path):
    for model in discover_models():
        md = read_model_description(str(fmu_path(model)))
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate, model
