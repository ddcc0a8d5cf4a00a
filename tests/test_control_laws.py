"""Control laws as plain functions: hand-computed values, adaptive-law sign, Lyapunov decrease."""
import math

import numpy as np
import pytest

from fmu_sources.servo import control_laws as cl
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, PID_PARAMETERS, afsmc_config,
                                                     defaults_of, pid_config)
from fmu_sources.servo.fuzzy import GaussianGrid
from fmu_sources.servo.plant_model import PlantParams


@pytest.mark.parametrize("inputs", [
    (0.05, 0.2, -1.0, 0.04, 0.3),
    (-0.01, 0.0, 3.0, 0.02, -0.5),
    (0.0, 0.0, 0.0, 0.0, 0.0),
])
def test_sliding_mode_terms_by_hand(inputs):
    th_r, om_r, al_r, th, om = inputs
    lam, a, b, K_d, w = 20.0, 2.01, 2.0, 10.0, 1.5
    e, de, s, alpha_r = cl.sliding_variables(th_r, om_r, al_r, th, om, lam)
    assert e == pytest.approx(th - th_r)
    assert de == pytest.approx(om - om_r)
    assert s == pytest.approx((om - om_r) + lam * (th - th_r))
    assert alpha_r == pytest.approx(al_r - lam * (om - om_r))
    sgn = (s > 0) - (s < 0)
    f_hat = 0.7
    u = cl.sliding_mode_voltage(om, s, alpha_r, f_hat, a, b, K_d, w, 0.0)
    assert u == pytest.approx((a * om + f_hat + alpha_r - K_d * s - w * sgn) / b)


def test_worked_vector_numbers():
    """theta_ref=0.05, omega_ref=0.2, alpha_ref=-1, theta=0.04, omega=0.3:
    e=-0.01, de=0.1, s=0.1-0.2=-0.1, alpha_r=-1-2=-3, u=(0.603+0-3+1+1.5)/2=0.0515."""
    e, de, s, alpha_r = cl.sliding_variables(0.05, 0.2, -1.0, 0.04, 0.3, 20.0)
    assert (e, de, s, alpha_r) == pytest.approx((-0.01, 0.1, -0.1, -3.0))
    assert cl.sliding_mode_voltage(0.3, s, alpha_r, 0.0, 2.01, 2.0, 10.0, 1.5, 0.0) == pytest.approx(0.0515)
    # boundary layer phi = 0.2: sat(-0.5) = -0.5, so the switching term is +0.75 instead of +1.5
    assert cl.sliding_mode_voltage(0.3, s, alpha_r, 0.0, 2.01, 2.0, 10.0, 1.5, 0.2) == pytest.approx(0.0515 - 0.375)


def test_switching_saturation_and_projection():
    assert cl.switching_function(0.3, 0.0) == 1.0 and cl.switching_function(-1e-9, 0.0) == -1.0
    assert cl.switching_function(0.0, 0.0) == 0.0 and cl.switching_function(0.05, 0.1) == 0.5
    assert cl.saturate(30.0, 24.0) == 24.0 and cl.saturate(-30.0, 24.0) == -24.0 and cl.saturate(30.0, 0.0) == 30.0
    xi = np.array([0.25, 0.75])
    assert cl.adapt_weights([1.0, 2.0], xi, 0.1, 1e-3, 1e-4) == pytest.approx([1.0 - 0.25, 2.0 - 0.75])
    assert cl.adapt_weights([1.0, 2.0], xi, 0.1, 1e-3, 1e-4, frozen=True) == [1.0, 2.0]
    assert cl.adapt_weights([1.0, 2.0], xi, 0.1, 1e-3, 1e-4, theta_max=1.2) == pytest.approx([0.75, 1.2])
    # sigma-modification: exact solution of dth/dt = -sigma th - s xi / eta over h
    sig, h = 5.0, 1e-3
    got = cl.adapt_weights([1.0, 2.0], xi, 0.1, h, 1e-4, sigma_mod=sig)
    dec = math.exp(-sig * h)
    assert got == pytest.approx([1.0 * dec - (1 - dec) / sig * 1e3 * 0.25, 2.0 * dec - (1 - dec) / sig * 1e3 * 0.75])


def test_adaptation_anti_windup():
    # u saturated high (u_unsat > u_max), b > 0: s < 0 would raise f_hat and u further -> frozen
    assert cl.adaptation_frozen(-0.1, 2.0, 30.0, 24.0)
    assert not cl.adaptation_frozen(0.1, 2.0, 30.0, 24.0)
    assert cl.adaptation_frozen(0.1, 2.0, -30.0, 24.0)
    assert not cl.adaptation_frozen(-0.1, 2.0, 20.0, 24.0)
    assert not cl.adaptation_frozen(-0.1, 2.0, 30.0, 0.0)


def test_bristle_state():
    z_c = 0.01
    assert cl.bristle_update(0.0, 0.01, z_c) == pytest.approx(1.0 - math.exp(-1.0))
    assert cl.bristle_update(1.0, 0.5, z_c) == pytest.approx(1.0)
    assert cl.bristle_update(1.0, -0.5, z_c) == pytest.approx(-1.0)
    # rate independence: one big step equals many small ones in the same direction
    z = 0.3
    for _ in range(100):
        z = cl.bristle_update(z, -1e-4, z_c)
    assert z == pytest.approx(cl.bristle_update(0.3, -1e-2, z_c), rel=1e-12)
    for d in np.linspace(-0.1, 0.1, 41):
        assert -1.0 <= cl.bristle_update(-0.9, d, z_c) <= 1.0


def _in_process_plant_with_constant_disturbance(f_true, t_end=4.0, h=1e-3, eta=1e-4):
    """Reduced plant domega = -a omega + b u - f_true (constant unknown f_true), one fuzzy rule set.

    Returns the estimate history and V of eq. 22 (theta* = f_true on every rule, since the
    basis sums to 1) along the run.
    """
    a, b = 2.01, 2.0
    grid = GaussianGrid.uniform([(-0.02, 0.02)], [3], 0.8)
    weights = [0.0] * grid.size
    theta, omega = 0.0, 0.0
    f_hats, V = [], []
    for k in range(int(round(t_end / h))):
        t = k * h
        th_r, om_r, al_r = 0.02 * math.sin(t), 0.02 * math.cos(t), -0.02 * math.sin(t)
        e, de, s, alpha_r = cl.sliding_variables(th_r, om_r, al_r, theta, omega, 20.0)
        xi = grid((theta,))
        f_hat = float(np.dot(weights, xi))
        u = cl.sliding_mode_voltage(omega, s, alpha_r, f_hat, a, b, 10.0, 0.0, 0.0)
        f_hats.append(f_hat)
        V.append(cl.lyapunov(s, weights, [f_true] * grid.size, eta))
        weights = cl.adapt_weights(weights, xi, s, h, eta)
        # exact-enough integration of the plant over the step (u held), 10 Euler sub-steps
        for _ in range(10):
            acc = -a * omega + b * u - f_true
            theta += 0.1 * h * omega
            omega += 0.1 * h * acc
    return np.array(f_hats), np.array(V)


@pytest.mark.parametrize("f_true", [3.0, -5.0])
def test_adaptive_law_converges_to_constant_disturbance(f_true):
    f_hat, V = _in_process_plant_with_constant_disturbance(f_true)
    assert f_hat[-1] == pytest.approx(f_true, abs=0.02 * abs(f_true))
    # V of eq. 22 decreases along the run, up to the discretisation of the sampled law:
    # the single-step increases sum to a small fraction of V(0) and shrink with h (~ h^2)
    def rises(V):
        d = np.diff(V)
        return float(np.sum(d[d > 0.0])) / V[0]
    assert rises(V) <= 0.15
    assert V[-1] < 0.2 * V[0]  # what remains is the unexcited part of the weight error
    assert V[-1] <= 1.01 * V[len(V) // 4]
    f_fine, V_fine = _in_process_plant_with_constant_disturbance(f_true, t_end=1.0, h=2e-4)
    assert f_fine[-1] == pytest.approx(f_true, abs=0.02 * abs(f_true))
    assert rises(V_fine) <= 0.1 * rises(V)


def test_adaptive_law_wrong_sign_would_diverge():
    """Sanity of the test itself: with the sign flipped the estimate runs away from f."""
    grid = GaussianGrid.uniform([(-1.0, 1.0)], [3], 0.8)
    xi = grid((0.0,))
    w = cl.adapt_weights([0.0] * 3, xi, -0.1, 1e-3, 1e-4)  # s < 0 (f_hat < f): estimate must rise
    assert float(np.dot(w, xi)) > 0.0


def test_afsmc_sample_and_advance_consistent():
    cfg = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    state = cl.afsmc_initial_state(cfg)
    # load rules start at their centres: the identity map of the observer output q
    np.testing.assert_array_equal(state["theta_L"], cfg.load_grid.centres[0])
    smp = cl.afsmc_evaluate(cfg, state, 0.01, 0.1, 0.0, 0.0, 0.0)
    a, b, c, d = PlantParams().reduced_coefficients()
    # zero friction weights, q = 0 at the first sample (symmetric grid: f_L = 0)
    e, de, s, alpha_r = cl.sliding_variables(0.01, 0.1, 0.0, 0.0, 0.0, 20.0)
    assert smp["q"] == 0.0 and smp["T_load_hat"] == pytest.approx(0.0, abs=1e-12)
    assert smp["u"] == pytest.approx((alpha_r - 10.0 * s + 1.5) / b)
    assert sum(smp["xi_F"]) == pytest.approx(1.0) and sum(smp["xi_L"]) == pytest.approx(1.0)
    new = cl.afsmc_advance(cfg, state, smp, 1e-3)
    # load rules fixed (load_rate = 0); friction rules: odd part, eta_F = eta / friction_rate
    assert new["theta_L"] == state["theta_L"]
    odd = cfg.friction_grid.odd_part(np.array(smp["xi_F"]))
    np.testing.assert_allclose(new["theta_F"], -(1e-3 * cfg.friction_rate / 1e-4) * s * odd)
    # evaluate is pure: same inputs and state give the same sample
    assert cl.afsmc_evaluate(cfg, state, 0.01, 0.1, 0.0, 0.0, 0.0) == smp
    smp2 = cl.afsmc_evaluate(cfg, new, 0.01, 0.1, 0.0, 0.0, 0.2)
    # observer by hand: q(h) = alpha (b u - a omega - f_F - (omega(h) - omega(0))/h), q(0) = 0
    alpha = 1.0 - math.exp(-1e-3 / cfg.tau_obs)
    assert smp2["q"] == pytest.approx(alpha * (b * smp["u"] - 0.0 - smp["f_F"] - 0.2 / 1e-3), rel=1e-12)
    assert smp2["T_load_hat"] == pytest.approx(float(np.dot(new["theta_L"], cfg.load_grid((smp2["q"],)))) / d)


def test_afsmc_position_load_rules_adapt_by_the_paper_law():
    """load_input = 0 (earlier design): load rules on theta, from zero, at 1/eta * load_rate."""
    v = dict(defaults_of(AFSMC_PARAMETERS), load_input=0.0, load_rate=1.0)
    cfg = afsmc_config(v)
    state = cl.afsmc_initial_state(cfg)
    assert state["theta_L"] == [0.0] * int(v["n_theta"])
    smp = cl.afsmc_evaluate(cfg, state, 0.01, 0.1, 0.0, 0.02, 0.0)
    np.testing.assert_allclose(smp["xi_L"], cfg.load_grid((0.02,)), rtol=1e-12)
    new = cl.afsmc_advance(cfg, state, smp, 1e-3)
    np.testing.assert_allclose(new["theta_L"], -(1e-3 / 1e-4) * smp["s"] * np.array(smp["xi_L"]))


def test_pid_terms_by_hand():
    v = defaults_of(PID_PARAMETERS)
    v["u_max"] = 5.0
    cfg = pid_config(v)
    st = cl.pid_initial_state()
    smp = cl.pid_evaluate(cfg, st, 0.01, 0.2, 1.0, 0.0, 0.1)
    ff = (1.0 + cfg.a * 0.2) / cfg.b
    unsat = ff + cfg.K_p * 0.01 + 0.0 + cfg.K_der * 0.1
    assert smp["u_unsat"] == pytest.approx(unsat) and smp["u"] == 5.0
    new = cl.pid_advance(cfg, st, smp, 1e-3)
    # back-calculation pulls the integrator back while saturated
    assert new["I"] == pytest.approx(1e-3 * cfg.K_i * 0.01 + (1e-3 / cfg.T_t) * (5.0 - unsat))
    smp2 = cl.pid_evaluate(cfg, new, 0.01, 0.2, 1.0, 0.0, 0.1)
    assert smp2["D"] == pytest.approx(smp["D"])  # constant input: filter at its steady state
    g = cl.pid_tuning(2.0, 2.0, 50.0, 10.0)
    # closed loop s^3 + (a + b K_der) s^2 + b K_p s + b K_i = (s + 50)^3
    assert np.allclose([2.0 + 2.0 * g["K_der"], 2.0 * g["K_p"], 2.0 * g["K_i"]], [150.0, 7500.0, 125000.0])


def test_pid_anti_windup_limits_overshoot():
    """Reduced plant, large step with a tight limit: back-calculation keeps I bounded."""
    v = defaults_of(PID_PARAMETERS)
    results = {}
    for T_t in (v["T_t"], 1e9):  # with / effectively without anti-windup
        v.update(u_max=3.0, T_t=T_t, k_ff=0.0)
        cfg = pid_config(v)
        st = cl.pid_initial_state()
        theta = omega = 0.0
        peak = 0.0
        for k in range(3000):
            smp = cl.pid_evaluate(cfg, st, 0.5, 0.0, 0.0, theta, omega)
            st = cl.pid_advance(cfg, st, smp, 1e-3)
            for _ in range(10):
                theta, omega = theta + 1e-4 * omega, omega + 1e-4 * (-cfg.a * omega + cfg.b * smp["u"])
            peak = max(peak, theta)
        results[T_t > 1e8] = peak
    # without anti-windup the integrator winds up: overshoot > 100 %; back-calculation
    # cuts it to less than a quarter of that
    assert results[True] - 0.5 > 0.5
    assert results[False] - 0.5 < 0.25 * (results[True] - 0.5)
