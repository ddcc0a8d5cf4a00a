"""The AFSMC estimates a load that is not a function of the state (in-process, short).

Plant: the reduced model ``domega/dt = -a omega + b u - c T_load(t)`` written out here
(no friction, so the lumped term is the load alone), integrated with fine Euler
sub-steps while the controller's ``u`` is held over each 1 ms sample. The load is an
offset, a sine at a frequency the reference does not have and a step: on this orbit it
is no function of (theta, omega), so only an estimator that follows the load in time
can match it.
"""
import math

import numpy as np
import pytest

from fmu_sources.servo import control_laws as cl
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, SMC_PARAMETERS, afsmc_config,
                                                     defaults_of)

A, B, C = 2.01, 2.0, 1.0
H = 1e-3


def load(t):
    return 4.0 + 3.0 * math.sin(2.0 * math.pi * 0.7 * t) - (5.0 if t >= 1.2 else 0.0)


def reference(t):
    w = 2.0 * math.pi * 1.3
    return 0.04 * math.sin(w * t), 0.04 * w * math.cos(w * t), -0.04 * w * w * math.sin(w * t)


def run(values, adaptive=True, t_end=2.0):
    cfg = afsmc_config(values, adaptive=adaptive)
    state = cl.afsmc_initial_state(cfg)
    theta = omega = 0.0
    rows = []
    for k in range(int(round(t_end / H)) + 1):
        t = k * H
        smp = cl.afsmc_evaluate(cfg, state, *reference(t), theta, omega)
        rows.append((t, theta - reference(t)[0], smp["T_load_hat"] + smp["T_friction_hat"], load(t), smp["u"],
                     smp["T_load_hat"]))
        state = cl.afsmc_advance(cfg, state, smp, H)
        T_load = load(t)
        for _ in range(20):
            theta, omega = theta + H / 20 * omega, omega + H / 20 * (-A * omega + B * smp["u"] - C * T_load)
    return np.array(rows)


def nrmse(r, t0=0.5):
    """nrmse of the lumped estimate (T_friction_hat + T_load_hat; here the load alone is true)."""
    m = r[:, 0] >= t0
    return float(np.sqrt(np.mean((r[m, 2] - r[m, 3]) ** 2) / np.mean(r[m, 3] ** 2)))


def rms_error(r, t0=0.5):
    m = r[:, 0] >= t0
    return float(np.sqrt(np.mean(r[m, 1] ** 2)))


def tv_per_s(r, t0=0.5):
    m = r[:, 0] >= t0
    return float(np.sum(np.abs(np.diff(r[m, 4])))) / (r[-1, 0] - t0)


@pytest.fixture(scope="module")
def afsmc():
    return run(dict(defaults_of(AFSMC_PARAMETERS), a=A, b=B, d=C))


@pytest.fixture(scope="module")
def smc():
    return run(dict(defaults_of(SMC_PARAMETERS), a=A, b=B), adaptive=False)


def test_estimate_follows_a_load_that_is_no_function_of_the_state(afsmc):
    # measured 0.160 (0.119 with the paper's law, estimator = 0): the 5 N.m step at 1.2 s (the
    # observer needs a few tau_obs) and, on this plant without friction, the identified friction
    # part's first 0.7 s: it takes up to 5.8 N.m of the offset before it settles (the lumped
    # estimate then errs by up to 1.8 N.m while the observer catches up)
    assert nrmse(afsmc) <= 0.18
    # settled, away from the step: measured max error 0.43 N.m on a load of rms ~3.6 N.m
    m = (afsmc[:, 0] >= 1.0) & (np.abs(afsmc[:, 0] - 1.2) > 0.05)
    assert float(np.max(np.abs(afsmc[m, 2] - afsmc[m, 3]))) <= 0.5


def test_estimator_beats_classical_smc_in_tracking_and_chattering(afsmc, smc):
    # measured: rms 3.64e-5 against 1.51e-4 rad; TV 1408 against 18106 V/s
    assert rms_error(afsmc) <= 0.3 * rms_error(smc)
    assert tv_per_s(afsmc) <= 0.1 * tv_per_s(smc)
    assert np.all(smc[:, 2] == 0.0)  # SMC has no estimator


def test_position_load_rules_cannot_represent_this_load(afsmc):
    """The earlier design (load rules on theta) fails here: measured nrmse 1.04 against 0.160."""
    old = run(dict(defaults_of(AFSMC_PARAMETERS), a=A, b=B, d=C, load_input=0.0, load_rate=1.0,
                   friction_rate=0.3, omega_span=0.4))
    assert nrmse(old) >= 3 * nrmse(afsmc)
