"""AfsmcKernel (fmu_sources/servo/afsmc_fast.py) against the reference afsmc_evaluate/advance.

The kernel is the FMU's hot path; the pure functions are the reference. On random
configurations (grid sizes, load input, learning rates, boundary layer, voltage limit,
sigma-modification, projection) and random closed-loop-like input sequences, every sample
and every state must equal the reference's exactly (same keys, floats equal to the bit).
"""
from __future__ import annotations

import math
import random

import pytest

from fmu_sources.servo.afsmc_fast import AfsmcKernel
from fmu_sources.servo.control_laws import afsmc_advance, afsmc_evaluate, afsmc_initial_state
from fmu_sources.servo.controller_parameters import AFSMC_PARAMETERS, afsmc_config, defaults_of


def random_values(rnd: random.Random) -> dict:
    v = defaults_of(AFSMC_PARAMETERS)
    v["n_omega"] = float(rnd.randint(1, 9))
    v["n_zeta"] = float(rnd.randint(1, 7))
    v["n_q"] = float(rnd.randint(1, 21))
    v["n_theta"] = float(rnd.randint(1, 9))
    v["load_input"] = float(rnd.choice([0, 1]))
    v["obs_order"] = float(rnd.choice([1, 2]))
    v["tau_obs"] = rnd.choice([0.002, 0.0045, 0.02])
    v["load_rate"] = rnd.choice([0.0, 0.0, 0.5, 2.0])
    v["friction_rate"] = rnd.choice([0.1, 1.0, 3.0])
    v["phi"] = rnd.choice([0.0, 0.0, 0.05])
    v["u_max"] = rnd.choice([0.0, 0.0, 2.0])
    v["sigma_mod"] = rnd.choice([0.0, 0.0, 0.0, 0.5])
    v["theta_max"] = rnd.choice([0.0, 0.0, 0.0, 20.0])
    v["mf_overlap"] = rnd.choice([0.5, 0.8, 1.3])
    return v


def run_both(cfg, rnd: random.Random, steps: int, h: float):
    kernel = AfsmcKernel(cfg)
    ref = fast = afsmc_initial_state(cfg)
    theta = omega = 0.0
    for k in range(steps):
        t = k * h
        ref_in = (0.05 * math.sin(2 * math.pi * t), 0.1 * math.pi * math.cos(2 * math.pi * t),
                  -0.2 * math.pi ** 2 * math.sin(2 * math.pi * t), theta, omega)
        a = afsmc_evaluate(cfg, ref, *ref_in)
        b = kernel.evaluate(fast, *ref_in)
        assert a == b, (k, {key: (a[key], b[key]) for key in a if a[key] != b.get(key)})
        assert list(a) == list(b)
        ref, fast = afsmc_advance(cfg, ref, a, h), kernel.advance(fast, b, h)
        assert ref == fast, (k, {key: (ref[key], fast[key]) for key in ref if ref[key] != fast.get(key)})
        # a plant-like response with noise, reversals and rests (zeta and the observer move)
        omega = 0.9 * omega + 0.1 * (ref_in[1] + rnd.gauss(0.0, 0.05)) if rnd.random() > 0.05 else 0.0
        theta = theta + h * omega if rnd.random() > 0.1 else theta
    return ref


@pytest.mark.parametrize("seed", range(12))
def test_kernel_equals_the_reference(seed):
    rnd = random.Random(seed)
    cfg = afsmc_config(random_values(rnd))
    final = run_both(cfg, rnd, 300, rnd.choice([1e-3, 5e-4, 2e-3]))
    if cfg.friction_grid.size > 1:                          # (one rule: its odd part is 0)
        assert any(w != 0.0 for w in final["theta_F"])      # the weights really adapted


def test_kernel_equals_the_reference_with_defaults_and_for_smc():
    rnd = random.Random(99)
    run_both(afsmc_config(defaults_of(AFSMC_PARAMETERS)), rnd, 500, 1e-3)
    run_both(afsmc_config(defaults_of(AFSMC_PARAMETERS), adaptive=False), rnd, 50, 1e-3)


def test_kernel_reports_non_finite_values_like_the_reference():
    cfg = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    state = afsmc_initial_state(cfg)
    with pytest.raises(FloatingPointError, match="AFSMC: non-finite") as ref:
        afsmc_evaluate(cfg, state, 0.0, 0.0, 1e308, 0.0, -1e308)
    with pytest.raises(FloatingPointError, match="AFSMC: non-finite") as fast:
        AfsmcKernel(cfg).evaluate(state, 0.0, 0.0, 1e308, 0.0, -1e308)
    assert str(ref.value) == str(fast.value)
