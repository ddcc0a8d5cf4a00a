"""Control laws as plain functions: hand-computed values, adaptive-law sign, Lyapunov decrease."""
import math

import numpy as np
import pytest

from fmu_sources.servo import control_laws as cl
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, PID_PARAMETERS, afsmc_config,
                                                     defaults_of, pid_config)
from fmu_sources.servo.fuzzy import GaussianGrid
from law_reference import afsmc_expected, afsmc_weights_after, observer_after

#: the fuzzy friction rules adapted by the paper's law (estimator 0), which these by-hand tests check
PAPER_LAW = {"estimator": 0.0}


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


def test_adaptive_step_moves_the_estimate_against_s():
    """One step of dtheta/dt = -(1/eta) s xi by hand: f_hat(t+h) = -(h/eta) s |xi|^2 from zero weights.

    s < 0 (the estimate is below f) must raise the estimate, s > 0 lower it.
    """
    xi = [0.2, 0.5, 0.3]                      # a normalised basis, |xi|^2 = 0.38
    w = cl.adapt_weights([0.0] * 3, xi, -0.1, 1e-3, 1e-4)
    assert w == pytest.approx([0.2, 0.5, 0.3])  # -(1e-3/1e-4)(-0.1) xi = +1 xi
    assert float(np.dot(w, xi)) == pytest.approx(0.38)
    w = cl.adapt_weights([1.0, 1.0, 1.0], xi, 0.05, 2e-3, 1e-4)
    assert w == pytest.approx([1.0 - 0.2, 1.0 - 0.5, 1.0 - 0.3])  # -(2e-3/1e-4)(0.05) xi = -1 xi


# non-unit coefficients, so that a multiplication for a division (or a swapped gain) shows
OTHER_GAINS = {"d": 0.5, "a": 1.5, "b": 3.0, "K_d": 7.0, "w": 0.8, "lambda": 15.0, "eta": 2e-4,
               "friction_rate": 0.5, "z_c": 0.02}


@pytest.mark.parametrize("overrides", [{}, OTHER_GAINS], ids=["defaults", "other-gains"])
@pytest.mark.parametrize("inputs", [(0.01, 0.1, -0.5, 0.004, 0.05), (-0.02, 0.2, 1.0, -0.015, -0.12)])
def test_afsmc_sample_and_advance_by_hand(inputs, overrides):
    cfg = afsmc_config({**defaults_of(AFSMC_PARAMETERS), **PAPER_LAW, **overrides})
    rng = np.random.default_rng(5)
    state = cl.afsmc_initial_state(cfg)
    state.update(theta_F=list(rng.normal(0, 2, cfg.friction_grid.size)),
                 theta_L=list(rng.normal(0, 2, cfg.load_grid.size)),
                 zeta=0.3, theta_prev=inputs[3] - 0.002, has_prev=1.0, obs_p=3.0, obs_k=190.0,
                 obs_m=-1.5, obs_a=0.18)
    smp = cl.afsmc_evaluate(cfg, state, *inputs)
    want = afsmc_expected(cfg, state, inputs)
    for key in ("u", "s", "f_hat", "T_friction_hat", "T_load_hat", "zeta", "q", "q1"):
        assert smp[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key
    assert smp["u_unsat"] == smp["u"] and smp["theta"] == inputs[3]
    assert smp["e"] == pytest.approx(inputs[3] - inputs[0], rel=1e-15)
    assert abs(smp["f_hat"]) > 0.1 and abs(smp["zeta"] - 0.3) > 0.05  # the case exercises both parts
    h = 1e-3
    new = cl.afsmc_advance(cfg, state, smp, h)
    # load rules: fixed by default (load_rate = 0); friction rules: the odd part of xi_F
    # (odd consequents), learning rate eta / friction_rate; the load observer's next (p, k)
    theta_F, theta_L = afsmc_weights_after(cfg, state, want, h)
    got = (new["obs_p"], new["obs_k"], new["obs_m"], new["obs_a"])
    assert got == pytest.approx(observer_after(cfg, want, smp["u"], h), rel=1e-12)
    np.testing.assert_allclose(new["theta_L"], theta_L, rtol=1e-12)
    np.testing.assert_allclose(new["theta_F"], theta_F, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(theta_F - state["theta_F"])) > 1e-3  # both parts adapt in this case
    assert (new["zeta"], new["theta_prev"], new["has_prev"]) == (smp["zeta"], inputs[3], 1.0)
    # evaluate is pure: same inputs and state give the same sample
    assert cl.afsmc_evaluate(cfg, state, *inputs) == smp


def test_afsmc_first_sample_has_no_bristle_history():
    """Without a previous sample the bristle state stays zeta0 (no displacement yet)."""
    cfg = afsmc_config({**defaults_of(AFSMC_PARAMETERS), **PAPER_LAW})
    state = cl.afsmc_initial_state(cfg, zeta0=0.4)
    assert state == {"theta_F": [0.0] * 35, "theta_L": [float(c) for c in cfg.load_grid.centres[0]],
                     "zeta": 0.4, "theta_prev": 0.0, "has_prev": 0.0, "obs_p": 0.0, "obs_k": 0.0,
                     "obs_m": 0.0, "obs_a": 0.0}
    assert cl.afsmc_initial_state(cfg)["zeta"] == 0.0  # at rest, bristles relaxed
    smp = cl.afsmc_evaluate(cfg, state, 0.0, 0.0, 0.0, 0.5, 0.0)
    assert smp["zeta"] == 0.4
    # zero friction weights; q = 0 at the first sample and the identity load rules give f_L = 0
    assert smp["q"] == 0.0 and smp["f_hat"] == pytest.approx(0.0, abs=1e-12)
    new = cl.afsmc_advance(cfg, state, smp, 1e-3)
    assert (new["has_prev"], new["theta_prev"], new["zeta"]) == (1.0, 0.5, 0.4)
    # the next sample sees the displacement 0.5 - 0.5 = 0: zeta unchanged; then -0.01: by hand
    assert cl.afsmc_evaluate(cfg, new, 0.0, 0.0, 0.0, 0.5, 0.0)["zeta"] == 0.4
    assert cl.afsmc_evaluate(cfg, new, 0.0, 0.0, 0.0, 0.49, 0.0)["zeta"] == pytest.approx(
        -1.0 + 1.4 * math.exp(-0.01 / cfg.z_c))


def test_smc_mode_has_no_estimate():
    cfg = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), w=20.0), adaptive=False)
    state = cl.afsmc_initial_state(cfg)
    smp = cl.afsmc_evaluate(cfg, state, 0.05, 0.2, -1.0, 0.04, 0.3)
    # s = -0.1, alpha_r = -3: u = (a 0.3 + 0 - 3 + 10 * 0.1 + 20) / b
    assert smp["u"] == pytest.approx((cfg.a * 0.3 - 3.0 + 1.0 + 20.0) / cfg.b)
    assert smp["f_hat"] == smp["T_friction_hat"] == smp["T_load_hat"] == 0.0
    assert smp["xi_F"] == [] and smp["xi_L"] == []
    new = cl.afsmc_advance(cfg, state, smp, 1e-3)
    assert new["theta_F"] == state["theta_F"] and new["theta_L"] == state["theta_L"]
    assert (new["has_prev"], new["theta_prev"]) == (1.0, 0.04)


def test_afsmc_saturation_freezes_adaptation():
    v = dict(defaults_of(AFSMC_PARAMETERS), u_max=1.0, **PAPER_LAW)
    cfg = afsmc_config(v)
    state = cl.afsmc_initial_state(cfg)
    smp = cl.afsmc_evaluate(cfg, state, 0.5, 0.0, 0.0, 0.0, 0.0)  # e = -0.5: s = -10, u far above 1 V
    assert smp["u"] == 1.0 and smp["u_unsat"] > 1.0
    new = cl.afsmc_advance(cfg, state, smp, 1e-3)
    assert new["theta_L"] == state["theta_L"] and new["theta_F"] == state["theta_F"]
    smp = cl.afsmc_evaluate(cfg, state, -0.001, 0.0, 0.0, 0.0, 0.0)  # small error: not saturated
    assert abs(smp["u"]) < 1.0
    assert cl.afsmc_advance(cfg, state, smp, 1e-3)["theta_F"] != state["theta_F"]


def test_afsmc_refuses_non_finite():
    cfg = afsmc_config({**defaults_of(AFSMC_PARAMETERS), **PAPER_LAW})
    with pytest.raises(FloatingPointError, match="AFSMC: non-finite"):
        cl.afsmc_evaluate(cfg, cl.afsmc_initial_state(cfg), 0.0, 0.0, math.inf, 0.0, 0.0)
    # with a voltage limit u stays finite while u_unsat is not: still refused
    limited = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), u_max=5.0, **PAPER_LAW))
    with pytest.raises(FloatingPointError, match="u_unsat"):
        cl.afsmc_evaluate(limited, cl.afsmc_initial_state(limited), 0.0, 0.0, math.inf, 0.0, 0.0)


def test_afsmc_position_load_rules_adapt_by_the_paper_law():
    """load_input = 0 (earlier design): load rules on theta, from zero, at 1/eta * load_rate."""
    v = dict(defaults_of(AFSMC_PARAMETERS), load_input=0.0, load_rate=1.0, sigma_mod=0.0, **PAPER_LAW)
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
    assert new["D"] == smp["D"] and new["h_last"] == 1e-3 and new["has_prev"] == 1.0
    # the derivative filter on a new velocity error: D = (T_f D_prev + h K_der de_p) / (T_f + h)
    smp2 = cl.pid_evaluate(cfg, new, 0.01, 0.2, 1.0, 0.0, 0.3)
    target = cfg.K_der * (0.2 - 0.3)
    assert smp2["D"] == pytest.approx((cfg.T_f * cfg.K_der * 0.1 + 1e-3 * target) / (cfg.T_f + 1e-3))
    assert smp2["u_unsat"] == pytest.approx(ff + cfg.K_p * 0.01 + new["I"] + smp2["D"])
    # s reported for comparison: -(de_p + (K_p/K_der) e_p)
    assert smp2["s"] == pytest.approx(-((0.2 - 0.3) + cfg.K_p / cfg.K_der * 0.01))
    assert smp2["f_hat"] == smp2["T_friction_hat"] == smp2["T_load_hat"] == 0.0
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


def test_pid_numbers_by_hand():
    """Every PID term with round numbers: K_p 100, K_i 1000, K_der 5, T_f 0.01, T_t 0.002, limit 10 V."""
    cfg = cl.PidConfig(K_p=100.0, K_i=1000.0, K_der=5.0, T_f=0.01, T_t=0.002, u_max=10.0, k_ff=0.5,
                       a=2.0, b=4.0)
    st = cl.pid_initial_state()
    smp = cl.pid_evaluate(cfg, st, 0.02, 0.1, 2.0, 0.01, -0.1)
    # e_p = 0.01, de_p = 0.2: D = 5 * 0.2 = 1 (first sample), u_ff = 0.5 (2 + 2 * 0.1) / 4 = 0.275
    assert smp["e_p"] == pytest.approx(0.01) and smp["D"] == pytest.approx(1.0)
    assert smp["u_unsat"] == pytest.approx(0.275 + 1.0 + 0.0 + 1.0) and smp["u"] == smp["u_unsat"]
    assert smp["s"] == pytest.approx(-(0.2 + 20.0 * 0.01))
    new = cl.pid_advance(cfg, st, smp, 1e-3)
    assert new["I"] == pytest.approx(1e-3 * 1000.0 * 0.01)  # unsaturated: no back-calculation
    # second sample, de_p = 0.1: D = (0.01 * 1 + 1e-3 * 0.5) / 0.011
    smp = cl.pid_evaluate(cfg, new, 0.02, 0.1, 2.0, 0.01, 0.0)
    assert smp["D"] == pytest.approx(0.0105 / 0.011)
    # saturated from below: u = -10, back-calculation gain h/T_t capped at 1 for h > T_t
    smp = cl.pid_evaluate(cfg, new, -0.2, 0.0, 0.0, 0.0, 0.0)
    assert smp["u"] == -10.0 and smp["u_unsat"] == pytest.approx(-20.0 + 0.01 + smp["D"])
    after = cl.pid_advance(cfg, new, smp, 0.01)
    assert after["I"] == pytest.approx(0.01 + 0.01 * 1000.0 * -0.2 + 1.0 * (-10.0 - smp["u_unsat"]))
    half = cl.pid_advance(cfg, new, smp, 1e-3)
    assert half["I"] == pytest.approx(0.01 + 1e-3 * 1000.0 * -0.2 + 0.5 * (-10.0 - smp["u_unsat"]))
    # no derivative gain: lambda of the reported s is 0; a zero h_last keeps the unfiltered D
    cfg0 = cl.PidConfig(K_p=100.0, K_i=0.0, K_der=0.0, T_f=0.01, T_t=1.0, u_max=0.0, k_ff=0.0, a=2.0, b=4.0)
    smp = cl.pid_evaluate(cfg0, dict(cl.pid_initial_state(), has_prev=1.0, D=3.0), 0.0, 0.5, 0.0, 0.1, 0.0)
    assert smp["s"] == pytest.approx(-0.5) and smp["D"] == 0.0 and smp["u"] == pytest.approx(-10.0)


def test_pid_refuses_non_finite():
    cfg = pid_config(defaults_of(PID_PARAMETERS))
    with pytest.raises(FloatingPointError, match="PID: non-finite"):
        cl.pid_evaluate(cfg, cl.pid_initial_state(), math.nan, 0.0, 0.0, 0.0, 0.0)
    # with a voltage limit u stays finite while u_unsat (the feedforward of an infinite
    # alpha_ref) is not: every value is checked, not only u
    limited = pid_config(dict(defaults_of(PID_PARAMETERS), u_max=5.0))
    with pytest.raises(FloatingPointError) as exc:
        cl.pid_evaluate(limited, cl.pid_initial_state(), 0.0, 0.0, math.inf, 0.0, 0.0)
    assert str(exc.value) == "PID: non-finite value(s) {'u_unsat': inf}"


def test_generic_pieces_by_hand():
    """sliding_mode_voltage with an estimate, boundary layer edges, saturate inside, lyapunov."""
    # (a omega + f_hat + alpha_r - K_d s - w sgn s) / b = (0.603 + 0.7 - 3 + 1 + 1.5) / 2
    assert cl.sliding_mode_voltage(0.3, -0.1, -3.0, 0.7, 2.01, 2.0, 10.0, 1.5, 0.0) == pytest.approx(0.4015)
    assert cl.sliding_mode_voltage(0.0, 0.2, 1.0, 0.0, 2.01, -4.0, 5.0, 2.0, 0.0) == pytest.approx(
        (1.0 - 1.0 - 2.0) / -4.0)
    assert cl.switching_function(0.1, 0.1) == 1.0 and cl.switching_function(-0.3, 0.1) == -1.0
    assert cl.switching_function(0.3, 0.1) == 1.0
    assert cl.switching_function(-0.02, 0.1) == pytest.approx(-0.2) and cl.switching_function(0.0, 0.1) == 0.0
    assert cl.saturate(5.0, 24.0) == 5.0 and cl.saturate(-5.0, 24.0) == -5.0 and cl.saturate(-30.0, 0.0) == -30.0
    assert cl.saturate(24.0, 24.0) == 24.0
    # V = (s^2 + eta |theta - theta*|^2) / 2 = (0.04 + 2 * (1 + 4)) / 2
    assert cl.lyapunov(0.2, [1.0, 0.0], [0.0, 2.0], 2.0) == pytest.approx(5.02)
    assert cl.lyapunov(0.2, [1.0, 0.0], [0.0, 2.0], [1.0, 3.0]) == pytest.approx(0.5 * (0.04 + 1.0 + 12.0))


def test_adapt_weights_options_by_hand():
    xi = [0.25, 0.75]
    # s < 0 raises the weights: -(1e-3/1e-4)(-0.2) xi = 2 xi
    assert cl.adapt_weights([0.0, 0.0], xi, -0.2, 1e-3, 1e-4) == pytest.approx([0.5, 1.5])
    # projection onto [-1, 1] from both sides
    assert cl.adapt_weights([0.9, -0.9], xi, -0.2, 1e-3, 1e-4, theta_max=1.0) == pytest.approx([1.0, 0.6])
    assert cl.adapt_weights([0.0, -0.5], xi, 0.2, 1e-3, 1e-4, theta_max=1.0) == pytest.approx([-0.5, -1.0])
    # frozen with leakage: only the decay e^{-sigma h} remains
    dec = math.exp(-2.0 * 0.1)
    assert cl.adapt_weights([1.0, -2.0], xi, 0.2, 0.1, 1e-4, sigma_mod=2.0, frozen=True) == pytest.approx(
        [dec, -2.0 * dec])
    # a slow leakage (sigma h small) is still the exact solution
    dec = math.exp(-0.5 * 0.1)
    assert cl.adapt_weights([1.0, 0.0], xi, 0.0, 0.1, 1e-4, sigma_mod=0.5) == pytest.approx([dec, 0.0])
    # numpy inputs give the same list
    assert cl.adapt_weights(np.array([0.0, 0.0]), np.array(xi), -0.2, 1e-3, 1e-4) == pytest.approx([0.5, 1.5])


def test_frozen_and_bristle_edges_by_hand():
    assert cl.adaptation_frozen(-0.01, 2.0, 30.0, 24.0)     # any push into the saturation, however small
    assert not cl.adaptation_frozen(0.0, 2.0, 30.0, 24.0)   # s = 0: no push
    assert not cl.adaptation_frozen(-0.1, 2.0, 24.0, 24.0)   # at the limit, not beyond it
    assert cl.adaptation_frozen(0.1, -2.0, 30.0, 24.0)       # b < 0: s > 0 pushes u up
    assert not cl.adaptation_frozen(-0.1, -2.0, 30.0, 24.0)
    assert not cl.adaptation_frozen(-0.1, 2.0, -30.0, 24.0)
    assert cl.bristle_update(0.37, 0.0, 0.01) == 0.37
    assert cl.bristle_update(0.0, -0.02, 0.01) == pytest.approx(-1.0 + math.exp(-2.0))
    assert cl.bristle_update(0.5, 0.005, 0.01) == pytest.approx(1.0 - 0.5 * math.exp(-0.5))


def test_pid_tuning_and_initial_state_by_hand():
    g = cl.pid_tuning(2.0, 4.0, 10.0, 5.0)
    # K_der = (30 - 2)/4, K_p = 300/4, K_i = 1000/4, T_f = 1/(5 * 10), T_t = sqrt(K_der/K_i)
    assert g == pytest.approx({"K_p": 75.0, "K_i": 250.0, "K_der": 7.0, "T_f": 0.02,
                               "T_t": math.sqrt(7.0 / 250.0)})
    assert cl.pid_initial_state() == {"I": 0.0, "D": 0.0, "h_last": 0.0, "has_prev": 0.0}
    # a small derivative gain still defines lambda = K_p / K_der for the reported s
    cfg = cl.PidConfig(K_p=1.0, K_i=0.0, K_der=0.5, T_f=0.01, T_t=1.0, u_max=0.0, k_ff=0.0, a=2.0, b=4.0)
    assert cl.pid_evaluate(cfg, cl.pid_initial_state(), 0.1, 0.0, 0.0, 0.0, 0.0)["s"] == pytest.approx(-0.2)
