"""The AFSMC's identified friction part (fmu_sources/servo/friction_id.py), in-process.

Against independent references: the LuGre law itself (the friction model is exact for a
constant Stribeck level), exact least squares on noise-free synthetic data, and closed loops
of the product's plant stepper and control law on a reference and a load that appear
nowhere else in the project (the split must converge where the load is no function of the
state), plus a 100 s run that fails if the coefficients drift.
"""
from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from fmu_sources.servo import control_laws as cl
from fmu_sources.servo import friction_id as fid
from fmu_sources.servo.afsmc_fast import AfsmcKernel
from fmu_sources.servo.controller_parameters import AFSMC_PARAMETERS, afsmc_config, defaults_of
from fmu_sources.servo.plant_model import PlantParams, friction, make_stepper, outputs

H = 1e-3


def test_the_friction_model_is_the_lugre_law_at_constant_stribeck_level():
    """T = sigma0 z + sigma1 dz/dt + sigma2 omega equals g zeta - sigma1 |omega| zeta +
    (sigma1 + sigma2) omega with zeta = sigma0 z / g, for F_s = F_c (g constant)."""
    rnd = random.Random(3)
    for _ in range(200):
        F = rnd.uniform(0.5, 5.0)
        p = PlantParams(sigma0=rnd.uniform(50, 500), sigma1=rnd.uniform(0, 5), sigma2=rnd.uniform(0, 5),
                        F_c=F, F_s=F, J=rnd.uniform(0.5, 2.0))
        d = 1.0 / p.J
        omega = rnd.uniform(-2, 2)
        zeta = rnd.uniform(-1, 1)
        z = zeta * F / p.sigma0
        c = [d * F, -d * p.sigma1, d * (p.sigma1 + p.sigma2)]
        assert fid.friction_part(c, omega, zeta) == pytest.approx(d * friction(omega, z, p), rel=1e-12, abs=1e-12)


def _synthetic(c_true, n, seed, load=lambda k: 0.0, s=lambda k: 0.0, c_after=None):
    """Run :func:`identify` on a residual that is exactly the friction model (plus ``load``),
    pushed through the same two stages the observer applies, on a three-sine orbit;
    ``c_after = (k0, c)`` changes the true coefficients at sample k0."""
    cfg = fid.FrictionIdConfig()
    st = fid.initial_state(cfg)
    st["id_g"] = fid.step_gains(cfg, H)
    a = -math.expm1(-H / 0.0045)
    rng = np.random.default_rng(seed)
    freqs = rng.uniform(0.3, 2.5, 3)
    y1 = y = 0.0
    zeta, theta_prev = 0.0, 0.0
    for k in range(n):
        t = k * H
        theta = sum(0.04 * math.sin(2 * math.pi * f * t + i) for i, f in enumerate(freqs))
        omega = sum(0.04 * 2 * math.pi * f * math.cos(2 * math.pi * f * t + i) for i, f in enumerate(freqs))
        zeta = cl.bristle_update(zeta, theta - theta_prev, 2.5 / 260) if k else 0.0
        theta_prev = theta
        c = c_after[1] if c_after and k >= c_after[0] else c_true
        r = fid.friction_part(c, omega, zeta) + load(k)
        y1 += a * (r - y1)
        y += a * (y1 - y)
        st = fid.identify(cfg, st, a, y, omega, zeta, theta, s(k))
    return st


def test_identify_recovers_the_coefficients_from_exact_data():
    c_true = [2.3, -1.7, 4.1]
    st = _synthetic(c_true, 20000, 1)
    assert st["id_c"][:3] == pytest.approx(c_true, rel=0.02)
    assert abs(st["id_c"][3]) < 0.5                 # no load: no position load
    m = np.array(st["id_P"]).reshape(fid.N_COEF, fid.N_COEF)
    assert np.allclose(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0)       # covariance positive definite


def test_a_slow_load_does_not_enter_the_friction_coefficients():
    """A 0.7 Hz load of 8 rad/s2 (twice the friction), no function of the state: the high band
    barely sees it and in the low band it is uncorrelated with the regressors."""
    c_true = [2.3, -1.7, 4.1]
    st = _synthetic(c_true, 30000, 2, load=lambda k: 8.0 * math.sin(2 * math.pi * 0.7 * k * H + 0.3))
    assert st["id_c"][0] == pytest.approx(c_true[0], rel=0.05)
    assert st["id_c"][1] == pytest.approx(c_true[1], abs=0.4)
    assert st["id_c"][2] == pytest.approx(c_true[2], abs=0.6)


def test_a_load_in_phase_with_the_position_goes_to_the_load():
    """Like the paper's load (a multiple of theta on the orbit, here 150 theta, up to 15 rad/s2):
    its coefficient k_theta takes it, the friction coefficients stay right."""
    c_true = [2.3, -1.7, 4.1]
    freqs = np.random.default_rng(5).uniform(0.3, 2.5, 3)     # the orbit of _synthetic(seed=5)
    theta = lambda k: sum(0.04 * math.sin(2 * math.pi * f * k * H + i) for i, f in enumerate(freqs))
    st = _synthetic(c_true, 20000, 5, load=lambda k: 150.0 * theta(k))
    assert st["id_c"][0] == pytest.approx(c_true[0], abs=0.1)
    assert st["id_c"][2] == pytest.approx(c_true[2], abs=0.3)
    assert st["id_c"][3] == pytest.approx(150.0, rel=0.02)


def test_each_band_is_weighted_by_its_own_residual_variance():
    """A 0.8 Hz load of 20 rad/s2 (5 x the friction) makes the low band's residual large: its
    variance grows and its weight falls, the high band's stays small."""
    st = _synthetic([2.3, -1.7, 4.1], 20000, 9, load=lambda k: 20.0 * math.sin(2 * math.pi * 0.8 * k * H))
    sig_high, sig_low = st["id_sig"]
    assert 0.0 < sig_high < 1e-2 * sig_low
    assert st["id_c"][0] == pytest.approx(2.3, rel=0.05)


def test_a_burst_weighs_less_than_quiet_data():
    """A load step of 20 rad/s2 (5 x the friction) at 10 s with the gate held open: its edge
    raises the bands' residual variances, so its samples weigh little and the coefficients
    stay to 1e-3 (with unit weights, as in plain least squares, c_c ends 0.5 % off and c_v 0.3 %)."""
    c_true = [2.3, -1.7, 4.1]
    step = lambda k: 20.0 if k >= 10000 else 0.0
    st = _synthetic(c_true, 20000, 3, load=step)
    assert st["id_c"][0] == pytest.approx(c_true[0], rel=1e-3)
    assert st["id_c"][2] == pytest.approx(c_true[2], rel=1e-3)


def test_the_gate_freezes_the_coefficients():
    """While |s| >= s_gate nothing adapts (the transient of a load step or of the start)."""
    st = _synthetic([2.3, -1.7, 4.1], 3000, 4, s=lambda k: 0.01)
    assert st["id_c"] == [0.0] * fid.N_COEF
    st = _synthetic([2.3, -1.7, 4.1], 3000, 4, s=lambda k: 0.0099)
    assert st["id_c"][0] > 1.0


def test_the_gate_opens_gate_hold_after_the_transient():
    """|s| above the gate for 50 ms, then below: nothing adapts for gate_hold = 0.2 s more."""
    c_true = [2.3, -1.7, 4.1]
    early = _synthetic(c_true, 249, 8, s=lambda k: 0.02 if k < 50 else 0.0)
    assert early["id_c"] == [0.0] * fid.N_COEF and early["id_hold"][0] > 0.0
    late = _synthetic(c_true, 400, 8, s=lambda k: 0.02 if k < 50 else 0.0)
    assert late["id_c"][0] != 0.0 and late["id_hold"][0] <= 0.0


def test_projection_on_lugre_signs():
    assert fid.project([-1.0, 0.5, 3.0, -7.0], 20.0, 20.0) == [0.0, 0.0, 3.0, -7.0]
    assert fid.project([30.0, -9.0, 3.0, 1.0], 20.0, 20.0) == [20.0, -3.0, 3.0, 1.0]    # c_s >= -c_v
    assert fid.project([1.0, -1.0, 50.0, 0.0], 20.0, 20.0) == [1.0, -1.0, 20.0, 0.0]
    assert fid.project([1.0, -1.0, -2.0, 0.0], 20.0, 20.0) == [1.0, 0.0, 0.0, 0.0]


def test_rls_update_is_the_weighted_least_squares_step():
    """Against the textbook formulas in matrix form (numpy)."""
    rng = np.random.default_rng(3)
    m = rng.normal(size=(4, 4))
    P = m @ m.T + np.eye(4)
    c, phi, e, s2 = rng.normal(size=4), rng.normal(size=4), 0.7, 0.3
    c2, P2 = fid.rls_update(list(c), list(P.ravel()), list(phi), e, s2)
    k = P @ phi / (s2 + phi @ P @ phi)
    assert c2 == pytest.approx(list(c + k * e), rel=1e-12)
    assert P2 == pytest.approx(list((P - np.outer(k, phi @ P)).ravel()), rel=1e-10, abs=1e-12)


def test_covariance_guard_and_trace_bound():
    cfg = fid.FrictionIdConfig()
    st = fid.initial_state(cfg)
    st["id_g"] = fid.step_gains(cfg, H)
    st["id_c"] = [-1.0, 0.0, 50.0, 0.0]        # outside the bounds: projected at the next update
    st["id_P"] = [-1.0] + [0.0] * 15            # not positive definite: restarted
    out = fid.identify(cfg, st, 0.2, 1.0, 0.1, 0.5, 0.01, 0.0)
    assert out["id_c"][0] == 0.0 and out["id_c"][2] == cfg.visc_max
    assert out["id_P"] == list((cfg.p_id * np.eye(fid.N_COEF)).ravel())
    assert st["id_c"] == [-1.0, 0.0, 50.0, 0.0]     # pure: the input state is unchanged
    assert fid.initial_state(cfg)["id_P"] == list((cfg.p_id * np.eye(fid.N_COEF)).ravel())
    # a diagonal entry at exactly zero is out of the positive cone too
    _, P = fid.bound_and_project(cfg, [1.0, -1.0, 2.0, 0.0], [0.0] + [0.0] * 4 + [1.0] + [0.0] * 4 + [1.0]
                                 + [0.0] * 4 + [1.0])
    assert P == list((cfg.p_id * np.eye(fid.N_COEF)).ravel())
    big = dict(fid.initial_state(cfg), id_g=fid.step_gains(cfg, H), id_P=fid._identity(300.0))
    out = fid.identify(cfg, big, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0)   # no excitation: P / lambda
    assert sum(out["id_P"][i * 5] for i in range(4)) == pytest.approx(fid.P_TRACE_FACTOR * cfg.p_id)


def _low_pass(x, a):
    """One first-order low-pass stage along the samples (axis 0): ``y_k = y_k-1 + a (x_k - y_k-1)``,
    ``y_-1 = 0``."""
    out, acc = np.empty_like(x), np.zeros(x.shape[1:])
    for k in range(len(x)):
        acc = acc + a * (x[k] - acc)
        out[k] = acc
    return out


def _bands_by_hand(cfg, a_obs, samples):
    """Independent transcription of the filters of :func:`fid.identify`: the regressors
    (zeta, |omega| zeta, omega, theta) through the observer's two low-pass stages (y arrives
    low-passed already, as the observer's output), then the high band (HP_ORDER high-pass
    stages at tau_id) and the low band (one at tau_low), as numpy arrays over the samples;
    returns (x, the high band, the low band, the high band's low-pass states per stage, the
    low band's low-pass state)."""
    a_hp, a_lo = fid.step_gains(cfg, H)[:2]
    x = np.array([[zeta, abs(omega) * zeta, omega, theta, y] for y, omega, zeta, theta in samples])
    x[:, :4] = _low_pass(_low_pass(x[:, :4], a_obs), a_obs)
    high, stages = x, []
    for _ in range(fid.HP_ORDER):
        lp = _low_pass(high, a_hp)
        stages.append(lp[-1])
        high = high - lp
    lf = _low_pass(x, a_lo)
    return x, high, x - lf, np.array(stages).T, lf[-1]


def test_the_bands_are_the_documented_filters():
    """The state after a run of samples with the gate shut (no update) holds exactly the
    filters' states of an independent transcription; the first open sample sets each band's
    variance to its own squared prediction error (the coefficients start at zero, so the error
    is the band's y)."""
    cfg = fid.FrictionIdConfig()
    rng = np.random.default_rng(11)
    samples = [(rng.normal(), rng.normal(0, 0.2), rng.uniform(-1, 1), rng.normal(0, 0.05)) for _ in range(60)]
    a_obs = 0.2
    st = dict(fid.initial_state(cfg), id_g=fid.step_gains(cfg, H))
    for y, omega, zeta, theta in samples:
        st = fid.identify(cfg, st, a_obs, y, omega, zeta, theta, 1.0)       # |s| above the gate
    x, high, low, stages, lf = _bands_by_hand(cfg, a_obs, samples)
    assert st["id_c"] == [0.0] * fid.N_COEF and st["id_sig"] == [-1.0, -1.0]
    assert st["id_lp"][1::2] == pytest.approx(list(x[-1, :4]), rel=1e-12, abs=1e-15)
    assert st["id_hp"] == pytest.approx(list(stages.ravel()), rel=1e-12, abs=1e-15)   # channel-major
    assert st["id_lf"] == pytest.approx(list(lf), rel=1e-12, abs=1e-15)
    # gate_hold = 0: the next sample below the gate updates, its variances its own squared errors
    cfg0 = dataclasses.replace(cfg, gate_hold=0.0)
    st = dict(fid.initial_state(cfg0), id_g=fid.step_gains(cfg0, H))
    for i, (y, omega, zeta, theta) in enumerate(samples):
        st = fid.identify(cfg0, st, a_obs, y, omega, zeta, theta, 1.0 if i < len(samples) - 1 else 0.0)
    # the high band first, from c = 0 and P = p_id I; then the low band, with the updated c
    phi, e_high = high[-1, :4], high[-1, 4]
    s2_high = max(e_high ** 2, fid.SIGMA2_FLOOR)
    c1 = cfg.p_id * phi * e_high / (s2_high + cfg.p_id * phi @ phi)
    e_low = low[-1, 4] - low[-1, :4] @ c1
    assert st["id_sig"] == pytest.approx([s2_high, max(e_low ** 2, fid.SIGMA2_FLOOR)], rel=1e-9)
    assert st["id_c"] != [0.0] * fid.N_COEF


def test_the_gate_is_open_strictly_below_s_gate_and_from_gate_hold_on():
    """|s| == s_gate counts as above (nothing adapts, and the hold restarts), and the gate
    opens as soon as gate_hold has passed, at equality too."""
    c_true = [2.3, -1.7, 4.1]
    at = _synthetic(c_true, 249, 8, s=lambda k: 0.01 if k < 50 else 0.0)       # s_gate = 0.01
    assert at["id_c"] == [0.0] * fid.N_COEF and at["id_hold"][0] > 0.0
    cfg = dataclasses.replace(fid.FrictionIdConfig(), gate_hold=0.0)
    st = dict(fid.initial_state(cfg), id_g=fid.step_gains(cfg, H))
    for k in range(5):
        st = fid.identify(cfg, st, 0.2, 1.0, 0.1, 0.5, 0.01, cfg.s_gate)
    assert st["id_c"] == [0.0] * fid.N_COEF
    cfg = dataclasses.replace(fid.FrictionIdConfig(), gate_hold=2 * H)          # 2 steps, exact in binary
    st = dict(fid.initial_state(cfg), id_g=fid.step_gains(cfg, H))
    st = fid.identify(cfg, st, 0.2, 1.0, 0.1, 0.5, 0.01, 1.0)                   # above: hold = 2 h
    st = fid.identify(cfg, st, 0.2, 1.0, 0.1, 0.5, 0.01, 0.0)                   # h left
    assert st["id_c"] == [0.0] * fid.N_COEF and st["id_hold"][0] == H
    st = fid.identify(cfg, st, 0.2, 1.0, 0.1, 0.5, 0.01, 0.0)                   # gate_hold passed: open
    assert st["id_hold"][0] == 0.0 and st["id_c"] != [0.0] * fid.N_COEF


def test_a_first_tiny_sample_does_not_throw_the_coefficients():
    """At rest the bands carry round-off: the variance floor keeps the first update small."""
    cfg = fid.FrictionIdConfig()
    st = dict(fid.initial_state(cfg), id_g=fid.step_gains(cfg, H))
    for k in range(200):
        st = fid.identify(cfg, st, 0.2, 1e-7 * math.sin(k), 1e-6, 1e-6 * math.cos(k), 1e-9, 0.0)
    assert max(abs(c) for c in st["id_c"]) < 1.0


def test_step_gains_are_exact_poles():
    cfg = fid.FrictionIdConfig(tau_id=0.02, T_id=3.0, tau_low=0.4, T_noise=7.0)
    a_hp, a_lo, lam, a_sig, h = fid.step_gains(cfg, 2e-3)
    assert h == 2e-3
    assert 1 - a_hp == pytest.approx(math.exp(-0.1)) and 1 - a_lo == pytest.approx(math.exp(-2e-3 / 0.4))
    assert lam == pytest.approx(math.exp(-2e-3 / 3.0)) and 1 - a_sig == pytest.approx(math.exp(-2e-3 / 7.0))


# ------------------------------------------------------------------ closed loops
def closed_loop(t_end, ref, load, overrides=None, plant=None):
    """The product's plant stepper and AFSMC kernel at 1 ms; rows (t, T_f, T_L, T_f_hat, T_L_hat, e)."""
    p = plant or PlantParams()
    cfg = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), **(overrides or {})))
    kern = AfsmcKernel(cfg)
    step = make_stepper(p, 2.5e-4)
    x = (0.0, 0.0, 0.0, 0.0)
    st = cl.afsmc_initial_state(cfg)
    n = int(round(t_end / H))
    rows = np.empty((n + 1, 6))
    norms = []
    for k in range(n + 1):
        t = k * H
        th, om, _, tf = outputs(x, 0.0, p)
        r = ref(t)
        smp = kern.evaluate(st, r[0], r[1], r[2], th, om)
        rows[k] = (t, tf, load(t), smp["T_friction_hat"], smp["T_load_hat"], th - r[0])
        if k < n:
            st = kern.advance(st, smp, H)
            x = step(x, smp["u"], load(t), H)
        if k % 1000 == 0:
            norms.append(math.sqrt(sum(c * c for c in st.get("id_c", ())[:3])))
    return rows, norms


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v))))


def window(rows, t0, t1):
    r = rows[(rows[:, 0] >= t0 - 1e-9) & (rows[:, 0] <= t1 + 1e-9)]
    f_err = _rms(r[:, 3] - r[:, 1]) / _rms(r[:, 1])
    l_err = _rms(r[:, 4] - r[:, 2]) / max(_rms(r[:, 2]), _rms(r[:, 1]))
    return f_err, l_err


def chirpy_reference(t):
    """Two sines at 0.45 and 1.3 Hz (an orbit of no test elsewhere)."""
    w1, w2 = 2 * math.pi * 0.45, 2 * math.pi * 1.3
    return (0.04 * math.sin(w1 * t) + 0.025 * math.sin(w2 * t + 1.0),
            0.04 * w1 * math.cos(w1 * t) + 0.025 * w2 * math.cos(w2 * t + 1.0),
            -0.04 * w1 * w1 * math.sin(w1 * t) - 0.025 * w2 * w2 * math.sin(w2 * t + 1.0))


def gusty_load(t):
    """A load that is no function of the state: offset, a 0.23 Hz swing and a 1.9 Hz ripple."""
    return -3.0 + 4.0 * math.sin(2 * math.pi * 0.23 * t + 0.4) + 1.5 * math.sin(2 * math.pi * 1.9 * t)


def test_the_split_converges_on_a_load_that_is_no_function_of_the_state():
    rows, _ = closed_loop(20.0, chirpy_reference, gusty_load)
    f_err, l_err = window(rows, 18.0, 20.0)
    assert f_err <= 0.15 and l_err <= 0.15
    # with the paper's law the friction rules take what the observer leaves: no split
    rows0, _ = closed_loop(20.0, chirpy_reference, gusty_load, {"estimator": 0.0})
    f0, _ = window(rows0, 18.0, 20.0)
    assert f0 > 2 * f_err and f0 > 0.3


def paper_reference(t):
    w = 2 * math.pi
    return 0.05 * math.sin(w * t), 0.05 * w * math.cos(w * t), -0.05 * w * w * math.sin(w * t)


def test_the_friction_coefficients_settle_and_stay_on_a_long_run():
    """Paper scenario, 100 s: the friction estimate is right in every late window and the
    coefficients' norm stops moving once converged (no drift)."""
    rows, norms = closed_loop(100.0, paper_reference, lambda t: 10.0 * math.sin(2 * math.pi * t))
    for t0 in (8.0, 38.0, 68.0, 98.0):
        f_err, l_err = window(rows, t0, t0 + 2.0)
        assert f_err <= 0.06, t0
        assert l_err <= 0.06, t0
    late = norms[40:]
    assert max(late) - min(late) <= 0.005 * max(late)
    assert float(np.max(np.abs(rows[20000:, 5]))) < 6e-5


def test_the_kernel_runs_the_identified_law_exactly():
    """The FMU's kernel and the reference functions give the same samples, bit for bit."""
    cfg = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), u_max=3.0))
    kern = AfsmcKernel(cfg)
    rnd = random.Random(11)
    a = b = cl.afsmc_initial_state(cfg)
    for k in range(400):
        ref = paper_reference(k * H)        # near the reference (|s| below the gate), so the law adapts
        inputs = [*ref, ref[0] + rnd.gauss(0, 2e-5), ref[1] + rnd.gauss(0, 2e-4)]
        sa = cl.afsmc_evaluate(cfg, a, *inputs)
        sb = kern.evaluate(b, *inputs)
        assert sa == sb
        a, b = cl.afsmc_advance(cfg, a, sa, H), kern.advance(b, sb, H)
        assert a == b
    assert any(c != 0.0 for c in a["id_c"])


def test_other_step_sizes_keep_the_filters_exact():
    """The gains follow the step actually taken (a 2 ms run identifies the same friction)."""
    cfg = dataclasses.replace(afsmc_config(defaults_of(AFSMC_PARAMETERS)))
    st = cl.afsmc_initial_state(cfg)
    smp = cl.afsmc_evaluate(cfg, st, 0.0, 0.1, 0.0, 0.0, 0.0)
    st2 = cl.afsmc_advance(cfg, st, smp, 2e-3)
    assert st2["id_g"] == fid.step_gains(cfg.friction_id, 2e-3)
