"""The stateful kernel of the default AFSMC (fmu_sources/servo/afsmc_identified.py) against the
reference functions (control_laws.afsmc_evaluate / afsmc_advance, friction_id.identify): every
output and every state value equal to the bit, after every step, on random configurations,
step sizes and trajectories that open and close the identification's gate."""
from __future__ import annotations

import math
import random

import pytest

from fmu_sources.servo import control_laws as cl
from fmu_sources.servo.afsmc_identified import IdentifiedKernel, applies
from fmu_sources.servo.controller_parameters import AFSMC_PARAMETERS, afsmc_config, defaults_of
from test_compiled_modules import bits

OUTPUTS = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")


def random_values(rnd):
    """Random parameter values of the identified law on the observer (applies)."""
    v = dict(defaults_of(AFSMC_PARAMETERS))
    v.update(lam=rnd.uniform(5, 40), K_d=rnd.uniform(2, 20), w=rnd.uniform(0.5, 3), phi=rnd.choice([0.0, 2e-3, 5e-3]),
             u_max=rnd.choice([0.0, 0.0, 4.0]), a=rnd.uniform(1, 3), b=rnd.uniform(1, 3), d=rnd.uniform(0.5, 2),
             obs_order=rnd.choice([1.0, 2.0]), tau_obs=rnd.uniform(2e-3, 8e-3), tau_id=rnd.uniform(0.01, 0.03),
             T_id=rnd.uniform(2, 30), tau_low=rnd.uniform(0.1, 0.5), T_noise=rnd.uniform(0.2, 2),
             s_gate=rnd.uniform(0.005, 0.05), gate_hold=rnd.uniform(0.0, 0.3), visc_max=rnd.uniform(2, 20),
             coulomb_max=rnd.uniform(1, 20), p_id=rnd.uniform(10, 200))
    return v


def random_config(rnd):
    cfg = afsmc_config(random_values(rnd))
    assert applies(cfg)
    return cfg


@pytest.mark.parametrize("seed", range(6))
def test_the_kernel_is_the_reference_to_the_bit(seed):
    rnd = random.Random(seed)
    cfg = random_config(rnd)
    ref_state = _run_both(cfg, cl.afsmc_initial_state(cfg), rnd, 1500)
    assert any(c != 0.0 for c in ref_state["id_c"])


@pytest.mark.parametrize("diagonal", [(0.0, 1.0, 1.0, 1.0), (1.0, 1.0, -1.0, 1.0)])
def test_a_covariance_out_of_the_positive_cone_is_restarted_as_the_reference_does(diagonal):
    """A loaded state whose covariance has a zero or a negative diagonal entry, and whose
    coefficients lie outside the box: the first update restarts and projects them as
    friction_id.identify does, and the run goes on equal to the bit."""
    rnd = random.Random(7)
    cfg = random_config(rnd)
    state = cl.afsmc_initial_state(cfg)
    n = len(state["id_c"])
    state["id_P"] = [diagonal[i] if i == j else 0.0 for i in range(n) for j in range(n)]
    state["id_c"] = [-1.0, 0.5, 1e3, 0.0]
    ref_state = _run_both(cfg, state, rnd, 60)
    assert ref_state["id_c"][0] >= 0.0 and ref_state["id_c"][2] <= cfg.friction_id.visc_max


def _run_both(cfg, ref_state, rnd, steps):
    """The kernel and the reference from ``ref_state`` over ``steps`` samples near a sine
    reference (the gate open, with a burst that closes it at 400-450), compared to the bit
    after every evaluation and every step; returns the reference's last state."""
    kern = IdentifiedKernel(cfg)
    kern.load(ref_state)
    f1, f2 = rnd.uniform(0.3, 2), rnd.uniform(2, 5)
    for k in range(steps):
        h = 1e-3 if k < 1000 else 2e-3
        t = k * 1e-3
        theta_ref = 0.05 * math.sin(2 * math.pi * f1 * t)
        omega_ref = 0.05 * 2 * math.pi * f1 * math.cos(2 * math.pi * f1 * t)
        alpha_ref = -0.05 * (2 * math.pi * f1) ** 2 * math.sin(2 * math.pi * f1 * t)
        # near the reference mostly (gate open), with bursts that close it
        burst = 0.02 if 400 <= k < 450 else 0.0
        theta = theta_ref + rnd.gauss(0, 2e-5) + burst * 0.01
        omega = omega_ref + rnd.gauss(0, 3e-4) + burst * math.sin(2 * math.pi * f2 * t)
        for _ in range(1 + (k % 7 == 0)):           # a second evaluation with the same inputs changes nothing
            want = cl.afsmc_evaluate(cfg, ref_state, theta_ref, omega_ref, alpha_ref, theta, omega)
            got = kern.evaluate(theta_ref, omega_ref, alpha_ref, theta, omega)
        assert bits(list(got)) == bits([want[n] for n in OUTPUTS]), k
        assert bits(kern.dump_sample()) == bits(want), k
        ref_state = cl.afsmc_advance(cfg, ref_state, want, h)
        kern.advance(h)
        assert bits(kern.dump()) == bits(ref_state), k
        assert bits(kern.dump_sample()) == bits(want), k        # the held sample, as the FMU state keeps it
    return ref_state


def test_a_snapshot_restores_the_kernel_exactly():
    """dump/dump_sample into a fresh kernel (an FMU state restored) continue the same run."""
    rnd = random.Random(42)
    cfg = random_config(rnd)
    a = IdentifiedKernel(cfg)
    a.load(cl.afsmc_initial_state(cfg))
    inputs = [(0.01 * math.sin(k / 50), 0.2 * math.cos(k / 50), 0.0, 0.01 * math.sin(k / 50) + 1e-5,
               0.2 * math.cos(k / 50)) for k in range(600)]
    for k in range(300):
        a.evaluate(*inputs[k])
        a.advance(1e-3)
    a.evaluate(*inputs[300])
    b = IdentifiedKernel(cfg)
    b.load(a.dump())
    b.load_sample(a.dump_sample())
    for k in range(300, 600):
        if k > 300:
            assert bits(a.evaluate(*inputs[k])) == bits(b.evaluate(*inputs[k]))
        a.advance(1e-3)
        b.advance(1e-3)
        assert bits(a.dump()) == bits(b.dump())


def test_non_finite_values_give_the_references_error():
    cfg = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    kern = IdentifiedKernel(cfg)
    state = cl.afsmc_initial_state(cfg)
    kern.load(state)
    with pytest.raises(FloatingPointError) as got:
        kern.evaluate(0.0, 0.0, 0.0, 0.0, math.inf)
    with pytest.raises(FloatingPointError) as want:
        cl.afsmc_evaluate(cfg, state, 0.0, 0.0, 0.0, 0.0, math.inf)
    assert str(got.value) == str(want.value)


def test_other_configurations_are_not_taken():
    base = dict(defaults_of(AFSMC_PARAMETERS))
    assert applies(afsmc_config(base))
    for change in ({"estimator": 0.0}, {"load_rate": 0.01}, {"load_input": 0.0}):
        cfg = afsmc_config(dict(base, **change))
        assert not applies(cfg)
        with pytest.raises(ValueError):
            IdentifiedKernel(cfg)
    assert not applies(afsmc_config(base, adaptive=False))
