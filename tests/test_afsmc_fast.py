"""AfsmcKernel (fmu_sources/servo/afsmc_fast.py) against the reference afsmc_evaluate/advance.

The kernel is the FMU's hot path; the pure functions are the reference. On random
configurations (grid sizes, load input, learning rates, boundary layer, voltage limit,
sigma-modification, projection) and random closed-loop-like input sequences, every sample
and every state must equal the reference's exactly (same keys, floats equal to the bit).
"""
from __future__ import annotations

import dataclasses
import math
import random

import pytest

from fmu_sources.servo import afsmc_fast
from fmu_sources.servo.afsmc_fast import AfsmcKernel
from fmu_sources.servo.control_laws import adaptation_frozen, afsmc_advance, afsmc_evaluate, afsmc_initial_state
from fmu_sources.servo.fuzzy import GaussianGrid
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
    v["estimator"] = 0.0        # the fuzzy friction rules: the kernel's specialised path
    return v


def run_both(cfg, rnd: random.Random, steps: int, h: float, samples: list | None = None, amplitude: float = 1.0):
    kernel = AfsmcKernel(cfg)
    ref = fast = afsmc_initial_state(cfg)
    theta = omega = 0.0
    for k in range(steps):
        t = k * h
        ref_in = (amplitude * 0.05 * math.sin(2 * math.pi * t), amplitude * 0.1 * math.pi * math.cos(2 * math.pi * t),
                  -amplitude * 0.2 * math.pi ** 2 * math.sin(2 * math.pi * t), theta, omega)
        a = afsmc_evaluate(cfg, ref, *ref_in)
        b = kernel.evaluate(fast, *ref_in)
        if samples is not None:
            samples.append((a, ref))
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
    cfg = afsmc_config(edge_values())
    state = afsmc_initial_state(cfg)
    with pytest.raises(FloatingPointError, match="AFSMC: non-finite") as ref:
        afsmc_evaluate(cfg, state, 0.0, 0.0, 1e308, 0.0, -1e308)
    with pytest.raises(FloatingPointError, match="AFSMC: non-finite") as fast:
        AfsmcKernel(cfg).evaluate(state, 0.0, 0.0, 1e308, 0.0, -1e308)
    assert str(ref.value) == str(fast.value)


def test_kernel_reports_a_non_finite_u_unsat_behind_a_finite_limited_u():
    """Each value is checked, not only u: with a voltage limit, u stays finite while u_unsat is not."""
    cfg = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), u_max=2.0))
    state = afsmc_initial_state(cfg)
    with pytest.raises(FloatingPointError, match="u_unsat") as ref:
        afsmc_evaluate(cfg, state, 0.0, 0.0, math.inf, 0.0, 0.0)
    with pytest.raises(FloatingPointError, match="u_unsat") as fast:
        AfsmcKernel(cfg).evaluate(state, 0.0, 0.0, math.inf, 0.0, 0.0)
    assert str(ref.value) == str(fast.value)
    assert str(fast.value).startswith("AFSMC: non-finite value(s) {'u_unsat': inf}")


def test_kernel_switching_term_is_zero_on_the_surface():
    """s == 0 exactly (no boundary layer): sgn(0) = 0, so u has no switching term."""
    cfg = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), phi=0.0, w=3.0))
    state = afsmc_initial_state(cfg)
    for args in ((0.1, 0.2, 1.5, 0.1, 0.2), (-0.3, -1.0, 0.0, -0.3, -1.0)):
        a = afsmc_evaluate(cfg, state, *args)
        b = AfsmcKernel(cfg).evaluate(state, *args)
        assert a == b and b["s"] == 0.0
        assert b["u"] == pytest.approx((cfg.a * args[4] + b["f_hat"] + args[2]) / cfg.b, rel=1e-15)


def edge_values(**changes) -> dict:
    return dict(defaults_of(AFSMC_PARAMETERS), **{"estimator": 0.0, **changes})


def test_kernel_equals_the_reference_on_the_edges_of_its_options():
    """Options the random configurations leave at one value: d, a voltage limit below 1 V,
    a projection bound below 1, friction rules not constrained to be odd, and the
    anti-windup freeze together with sigma-modification and adapted load rules."""
    rnd = random.Random(5)
    samples: list = []
    # d != 1: the torque estimates are f / d
    run_both(afsmc_config(edge_values(d=2.5, load_rate=1.0)), rnd, 200, 1e-3, samples)
    assert any(abs(a["T_friction_hat"] * 2.5 - a["f_F"]) < 1e-15 and a["f_F"] != 0.0 for a, _ in samples)
    # a limit below 1 V that the controller hits
    samples.clear()
    run_both(afsmc_config(edge_values(u_max=0.5)), rnd, 200, 1e-3, samples, amplitude=4.0)
    assert any(abs(a["u_unsat"]) > 0.5 and abs(a["u"]) == 0.5 for a, _ in samples)
    # a projection bound below 1 that the weights reach
    final = run_both(afsmc_config(edge_values(theta_max=0.02, friction_rate=3.0)), rnd, 300, 1e-3, amplitude=4.0)
    assert max(abs(w) for w in final["theta_F"]) == 0.02
    # friction rules without the odd constraint (plain update), then with sigma-modification
    for sigma_mod in (0.0, 0.5):
        cfg = dataclasses.replace(afsmc_config(edge_values(sigma_mod=sigma_mod)), friction_odd=False)
        final = run_both(cfg, rnd, 200, 1e-3, amplitude=4.0)
        assert final["theta_F"] != [-w for w in reversed(final["theta_F"])]
    # saturated and pushing further: adaptation frozen, on the plain and the general update
    for changes in (dict(u_max=0.3, load_rate=1.0), dict(u_max=0.3, load_rate=1.0, sigma_mod=0.5),
                    dict(u_max=0.3, load_rate=1.0, theta_max=50.0)):
        cfg = afsmc_config(edge_values(**changes))
        samples.clear()
        run_both(cfg, rnd, 300, 1e-3, samples, amplitude=8.0)
        assert any(adaptation_frozen(a["s"], cfg.b, a["u_unsat"], cfg.u_max) for a, _ in samples)
        assert any(not adaptation_frozen(a["s"], cfg.b, a["u_unsat"], cfg.u_max) and a["s"] != 0.0
                   for a, _ in samples)


def test_kernel_falls_back_to_the_reference_exactly_for_other_shapes():
    """A grid of another shape than the FMUs build goes to the reference, errors included;
    an SMC configuration (adaptive False) with grids still has no estimate."""
    cfg = afsmc_config(edge_values())
    three = GaussianGrid.uniform([(-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)], [2, 2, 2], 0.8)
    two = GaussianGrid.uniform([(-1.0, 1.0), (-1.0, 1.0)], [2, 3], 0.8)
    for odd in (dataclasses.replace(cfg, friction_grid=three), dataclasses.replace(cfg, load_grid=two),
                dataclasses.replace(cfg, friction_grid=GaussianGrid.uniform([(-1.0, 1.0)], [3], 0.8))):
        state = afsmc_initial_state(odd)
        with pytest.raises(ValueError) as ref:
            afsmc_evaluate(odd, state, 0.0, 0.1, 0.0, 0.0, 0.0)
        with pytest.raises(ValueError) as fast:
            AfsmcKernel(odd).evaluate(state, 0.0, 0.1, 0.0, 0.0, 0.0)
        assert str(fast.value) == str(ref.value) and str(ref.value).startswith("expected ")
    smc = dataclasses.replace(cfg, adaptive=False)
    sample = run_both(smc, random.Random(3), 20, 1e-3)
    assert sample["theta_F"] == [0.0] * cfg.friction_grid.size


def test_the_fmu_configurations_run_the_kernel_not_the_reference(monkeypatch):
    """The FMUs' shapes (adaptive, friction on (omega, zeta), one load input) must take the
    specialised loop, and the update without a projection (with or without sigma-modification)
    must not go through adapt_weights: a kernel that quietly delegated would still be bit-equal,
    and the FMU's hot path would be the reference's speed."""
    def refuse(*args, **kwargs):
        raise AssertionError("the reference was called")
    monkeypatch.setattr(afsmc_fast, "afsmc_evaluate", refuse)
    monkeypatch.setattr(afsmc_fast, "afsmc_advance", refuse)
    monkeypatch.setattr(afsmc_fast, "adapt_weights", refuse)
    for changes in ({}, dict(load_input=0.0, load_rate=1.0), dict(obs_order=1.0, u_max=2.0, phi=0.05),
                    dict(sigma_mod=0.5), dict(sigma_mod=0.5, load_rate=1.0)):
        cfg = afsmc_config(edge_values(**changes))
        kernel, state = AfsmcKernel(cfg), afsmc_initial_state(cfg)
        for k in range(3):
            sample = kernel.evaluate(state, 0.01, 0.1, 0.0, 0.002 * k, 0.05)
            state = kernel.advance(state, sample, 1e-3)
    # a projection bound: the general update, adapt_weights
    for changes in (dict(theta_max=1.0), dict(theta_max=0.5, load_rate=1.0), dict(theta_max=1.0, sigma_mod=0.5)):
        cfg = afsmc_config(edge_values(**changes))
        kernel, state = AfsmcKernel(cfg), afsmc_initial_state(cfg)
        sample = kernel.evaluate(state, 0.01, 0.1, 0.0, 0.0, 0.05)
        with pytest.raises(AssertionError, match="the reference was called"):
            kernel.advance(state, sample, 1e-3)
