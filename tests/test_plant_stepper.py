"""One physics: the stepper the plant FMU runs is the plain right-hand side, integrated.

``make_stepper`` (what DCMotor.fmu calls in every doStep) inlines the right-hand side
four times per integrator for speed. These tests pin every inlined stage to the plain
:func:`~fmu_sources.servo.plant_model.derivatives` (built from :mod:`~fmu_sources.servo.lugre`)
at random states and parameters, to round-off: one internal step of the stepper equals one
step of a textbook RK4 / Cox-Matthews ETDRK4 written here around ``derivatives``. The plain
functions are in turn checked against hand-computed values (test_plant_physics.py) and
against the independent transcription of the equations in plant_reference.py (here, at
random states, and by trajectories against its Radau solution). So a wrong sign in
``lugre.py`` or in any inlined stage fails here, in process, without building an FMU.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import plant_reference
from fmu_sources.servo import plant_model as pm
from fmu_sources.servo.plant_model import (EXPONENTIAL, RK4, STEP_RATE_PRODUCT, PlantParams, advance,
                                           derivatives, friction, make_stepper, outputs, rate_limits)

# ------------------------------------------------------------------ strategies
params = st.builds(
    PlantParams,
    R=st.floats(0.1, 5.0), L=st.one_of(st.just(0.0), st.floats(1e-5, 1e-2)),
    K_m=st.floats(0.2, 3.0), K_b=st.floats(0.0, 3.0), J=st.floats(0.05, 5.0), beta=st.floats(0.0, 0.5),
    sigma0=st.floats(10.0, 2000.0), sigma1=st.floats(0.0, 10.0), sigma2=st.floats(0.0, 10.0),
    F_c=st.floats(0.5, 5.0), F_s=st.floats(0.5, 6.0), v_s=st.floats(1e-3, 0.2),
)
# velocities from the Stribeck region (|omega| ~ v_s) to gross sliding, both signs and rest
velocity = st.one_of(st.just(0.0), st.floats(1e-4, 10.0).map(lambda v: v), st.floats(-10.0, -1e-4),
                     st.floats(-0.05, 0.05))


def _state(p, omega, z_frac, i_a):
    return (0.3, omega, 0.0 if p.L == 0.0 else i_a, z_frac * max(p.F_c, p.F_s) / p.sigma0)


# --------------------------------------------------- plain integrators, from derivatives
def _phi(z):
    """phi_1, phi_2, phi_3 at z, written from their series / closed forms (not the product's)."""
    if abs(z) < 1.0:
        terms = [z ** k for k in range(40)]
        return tuple(sum(t / math.factorial(k + j) for k, t in enumerate(terms)) for j in (1, 2, 3))
    e = math.exp(z)
    return (e - 1) / z, (e - 1 - z) / z ** 2, (e - 1 - z - z * z / 2) / z ** 3


def plain_rk4(p, x, u, T, h):
    f = lambda y: np.array(derivatives(tuple(y), u, T, p))  # noqa: E731
    x = np.array(x, dtype=float)
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def plain_etdrk4(p, x, u, T, h):
    """Cox and Matthews (2002) ETDRK4 for x' = Lx + N(x), L = diag(0, 0, -R/L, 0)."""
    lin = np.array([0.0, 0.0, -p.R / p.L, 0.0])
    N = lambda y: np.array(derivatives(tuple(y), u, T, p)) - lin * y  # noqa: E731
    x = np.array(x, dtype=float)
    c = lin * h
    E, E2 = np.exp(c), np.exp(c / 2)
    phi = np.array([_phi(v) if v != 0.0 else (1.0, 0.5, 1.0 / 6.0) for v in c]).T
    phih = np.array([_phi(v / 2)[0] if v != 0.0 else 1.0 for v in c])
    Q = 0.5 * h * phih
    Na = N(x)
    a = E2 * x + Q * Na
    Nb = N(a)
    b = E2 * x + Q * Nb
    Nc = N(b)
    cc = E2 * a + Q * (2 * Nc - Na)
    Nd = N(cc)
    p1, p2, p3 = phi
    return E * x + h * ((p1 - 3 * p2 + 4 * p3) * Na + 2 * (p2 - 2 * p3) * (Nb + Nc) + (4 * p3 - p2) * Nd)


def term_scale(p, x, u, T):
    """Sum of the magnitudes of the terms of each derivative (round-off scale)."""
    _, om, i, z = x
    g = min(p.F_c, p.F_s)
    zd = abs(om) + p.sigma0 * abs(om) * abs(z) / g
    mech = (p.K_m * abs(i if p.L else (abs(u) + p.K_b * abs(om)) / p.R) + p.beta * abs(om) + abs(T)
            + p.sigma0 * abs(z) + p.sigma1 * zd + p.sigma2 * abs(om)) / p.J
    elec = (abs(u) + p.R * abs(i) + p.K_b * abs(om)) / p.L if p.L else 0.0
    return np.array([abs(om) + 1e-300, mech, elec, zd]) + 1e-12


def single_internal_step(p, integrator, omega):
    """A step h that the stepper takes as one internal step (below every bound it applies)."""
    base, gain = rate_limits(p, electrical_exact=(integrator == EXPONENTIAL and p.L > 0.0))
    h = min(1e-3, STEP_RATE_PRODUCT / base)
    if omega != 0.0:
        h = min(h, STEP_RATE_PRODUCT / gain / abs(omega))
    return 0.9 * h


def assert_same_step(p, x, u, T, h, got, want):
    # round-off scale of the increments: the terms at both ends of the step
    end = tuple(want) if p.L else (want[0], want[1], 0.0, want[3])
    scale = np.maximum(term_scale(p, x, u, T), term_scale(p, end, u, T)) * h * 4.0
    diff = np.abs(np.asarray(got) - want)
    assert np.all(diff <= 1e-11 * scale + 1e-15 * np.abs(want)), (diff, scale)


# ------------------------------------------------------------------------ the tests
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=params, omega=velocity, z_frac=st.floats(-1.5, 1.5), i_a=st.floats(-20.0, 20.0),
       u=st.floats(-30.0, 30.0), T=st.floats(-10.0, 10.0), integrator=st.sampled_from([RK4, EXPONENTIAL]))
def test_inlined_stages_equal_plain_rhs(p, omega, z_frac, i_a, u, T, integrator):
    """One internal step of the product's stepper = textbook RK4 / ETDRK4 around derivatives()."""
    x = _state(p, omega, z_frac, i_a)
    h = single_internal_step(p, integrator, omega)
    got = make_stepper(p, max_substep=1e-2, integrator=integrator)(x, u, T, h)
    if p.L == 0.0 or integrator == RK4:
        want = plain_rk4(p, x, u, T, h)
    else:
        want = plain_etdrk4(p, x, u, T, h)
    if p.L == 0.0:
        assert got[2] == 0.0
        want[2] = 0.0
    assert_same_step(p, x, u, T, h, got, want)


@pytest.mark.parametrize("integrator", [RK4, EXPONENTIAL])
@pytest.mark.parametrize("L", [1e-4, 0.0])
def test_substeps_are_equal_plain_steps(integrator, L):
    """h = 1 ms with max_substep = 0.1 ms: ten equal internal steps, each the plain one."""
    p = PlantParams(L=L)
    x = (0.01, 0.37, 1.2 if L else 0.0, -0.004)
    u, T, h, n = 2.5, -0.7, 1e-3, 10
    got = make_stepper(p, max_substep=h / n, integrator=integrator)(x, u, T, h)
    want = np.array(x)
    for _ in range(n):
        want = (plain_rk4 if (L == 0.0 or integrator == RK4) else plain_etdrk4)(p, want, u, T, h / n)
    if L == 0.0:
        want[2] = 0.0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    if L:  # and the internal step really is bounded by max_substep: one 1 ms step differs
        one = (plain_rk4 if integrator == RK4 else plain_etdrk4)(p, np.array(x), u, T, h)
        assert abs(one[2] - got[2]) > 1e-6


@settings(max_examples=200, deadline=None)
@given(p=params, omega=velocity, z_frac=st.floats(-1.5, 1.5), i_a=st.floats(-20.0, 20.0),
       u=st.floats(-30.0, 30.0), T=st.floats(-10.0, 10.0))
def test_plain_rhs_equals_independent_transcription(p, omega, z_frac, i_a, u, T):
    """derivatives() (via lugre.py) against plant_reference.rhs, written from docs/design.md section 2."""
    x = _state(p, omega, z_frac, i_a)
    P = {k: getattr(p, k) for k in plant_reference.DEFAULTS}
    got = derivatives(x, u, T, p)
    if p.L == 0.0:
        ref = plant_reference.rhs((x[0], x[1], x[3]), u, T, P)
        want = [ref[0], ref[1], 0.0, ref[2]]
    else:
        want = plant_reference.rhs(x, u, T, P)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * float(np.max(term_scale(p, x, u, T))))
    # the friction the plant reports, against the reference's T_f = J (-(domega) + ...) balance
    i_eff = x[2] if p.L else (u - p.K_b * x[1]) / p.R
    T_f_ref = p.K_m * i_eff - p.beta * x[1] - T - p.J * want[1]
    assert friction(x[1], x[3], p) == pytest.approx(T_f_ref, abs=1e-9 * float(np.max(term_scale(p, x, u, T))))
    th, om, ia, T_f = outputs(x, u, p)
    assert (th, om) == (x[0], x[1]) and ia == pytest.approx(i_eff, rel=1e-14, abs=1e-300)
    assert T_f == pytest.approx(friction(x[1], x[3], p), rel=1e-13, abs=1e-13)
    # what the plant FMU reports: the stepper's outputs, the same operations to the bit
    for integrator in (RK4, EXPONENTIAL):
        assert make_stepper(p, 2.5e-4, integrator).outputs(x, u) == (th, om, ia, T_f)


# Piecewise-constant voltage and load: sliding both ways, reversals, sticking, breakaway.
SEGMENTS = [(0.4, 3.0, 0.0), (0.4, -3.0, 0.0), (0.4, 0.8, 0.0), (0.3, 0.0, 1.5), (0.5, 2.0, -1.0)]


@pytest.mark.parametrize("integrator, L, h, max_substep", [
    (EXPONENTIAL, 1e-4, 1e-3, 2.5e-4), (RK4, 1e-4, 1e-3, 2.5e-4), (EXPONENTIAL, 0.0, 1e-3, 2.5e-4),
    (EXPONENTIAL, 1e-4, 1e-2, 2.5e-4), (RK4, 1e-4, 1e-2, 1e-2),  # RK4: R/L bounds the internal step
])
def test_stepper_trajectory_matches_independent_reference(integrator, L, h, max_substep):
    """advance() (the stepper) against the Radau solution of plant_reference, in process."""
    t, theta_ref, omega_ref = plant_reference.simulate(SEGMENTS, h, P={"L": L})
    p = PlantParams(L=L)
    step = make_stepper(p, max_substep, integrator)  # what DCMotor.fmu calls (advance() caches it)
    x = (0.0, 0.0, 0.0, 0.0)
    th, om = [0.0], [0.0]
    for duration, u, T in SEGMENTS:
        for _ in range(int(round(duration / h))):
            x = step(x, u, T, h)
            th.append(x[0])
            om.append(x[1])
    assert np.ptp(omega_ref) > 0.5  # the profile moves both ways
    assert np.max(np.abs(np.array(th) - theta_ref)) <= 1e-6
    assert np.max(np.abs(np.array(om) - omega_ref)) <= 1e-5


@pytest.mark.parametrize("z", [1e-8, -0.3, 0.49, -0.51, 0.8, -2.0, -7.5])
def test_phi_functions(z):
    """The ETDRK4 coefficients phi_1..3 (series below |z| = 0.5, closed forms beyond)."""
    got = pm._phi123(z)
    want = _phi(z)
    np.testing.assert_allclose(got, want, rtol=1e-13)
    if abs(z) < 1e-6:
        np.testing.assert_allclose(got, (1.0, 0.5, 1.0 / 6.0), rtol=1e-7)


def test_rate_limits_by_hand():
    """base rate and bristle gain of the defaults, computed by hand from the docstring."""
    p = PlantParams()
    base, gain = rate_limits(p)
    assert base == pytest.approx(0.5 / 1e-4)  # R/L dominates when the current is explicit
    assert gain == pytest.approx(260.0 / 2.3 * (1.0 + 2.5 / 1.0))
    base_exact, gain_exact = rate_limits(p, electrical_exact=True)
    assert base_exact == pytest.approx(math.sqrt(260.0))  # sqrt(sigma0/J) = 16.1 > damping 7.01
    assert gain_exact == gain
    heavy = PlantParams(beta=20.0)
    assert rate_limits(heavy, electrical_exact=True)[0] == pytest.approx(20.0 + 2.5 + 2.5 + 1.0 * 1.0 / 0.5)
    assert rate_limits(PlantParams(L=0.0, beta=20.0))[0] == pytest.approx(27.0)
    assert rate_limits(PlantParams(beta=20.0))[0] == pytest.approx(5000.0)
    assert rate_limits(PlantParams(L=0.1, beta=20.0))[0] == pytest.approx(25.0)  # K_m K_b / R not counted
    assert rate_limits(PlantParams(F_s=3.0))[1] == pytest.approx(260.0 / 2.5 * 3.5)


@pytest.mark.parametrize("integrator", [RK4, EXPONENTIAL])
def test_fast_sliding_is_bounded_by_the_bristle_rate(integrator):
    """At 20 rad/s the bristle dynamics have the rate sigma0 |omega| / g ~ 2000 1/s: with
    max_substep at its largest (10 ms) the stepper must still shorten its internal steps
    (rate_limits), and stay on the Radau solution of the independent transcription."""
    from scipy.integrate import solve_ivp
    p = PlantParams()
    u, T, h, n = 24.0, 0.5, 1e-2, 10
    om0 = 20.0
    x0 = (0.0, om0, (u - p.K_b * om0) / p.R, (p.F_c - 1e-4) / p.sigma0)
    P = dict(plant_reference.DEFAULTS)
    sol = solve_ivp(lambda t, y: plant_reference.rhs(y, u, T, P), (0.0, n * h), list(x0), method="Radau",
                    rtol=1e-10, atol=1e-12, t_eval=[(k + 1) * h for k in range(n)], max_step=1e-3)
    assert sol.success
    step = make_stepper(p, max_substep=1e-2, integrator=integrator)
    x = x0
    for k in range(n):
        x = step(x, u, T, h)
        assert abs(x[0] - sol.y[0, k]) <= 1e-6 and abs(x[1] - sol.y[1, k]) <= 1e-5, k
    assert sol.y[1].min() > 15.0  # it really slides fast throughout


def test_advance_runs_the_stepper_it_is_asked_for():
    """advance() is make_stepper(p, max_substep, integrator) applied: bit for bit, per integrator."""
    pm._STEPPERS.clear()
    p = PlantParams()
    x, u, T, h = (0.01, 0.3, 1.1, 0.002), 2.0, 0.4, 1e-3
    results = {}
    for integrator in (RK4, EXPONENTIAL):
        for max_substep in (2.5e-4, 5e-5):  # RK4 itself takes at most 0.5 L/R = 1e-4
            want = make_stepper(p, max_substep, integrator)(x, u, T, h)
            assert advance(x, u, T, h, p, max_substep, integrator) == want
            assert advance(x, u, T, h, p, max_substep, integrator) == want  # cached: the same
            results[integrator, max_substep] = want
    assert len(set(results.values())) == 4  # each choice integrates differently (to round-off)
    assert advance(x, u, T, h, p, 2.5e-4) == results[EXPONENTIAL, 2.5e-4]  # the documented default


def test_rate_limits_scale_with_inertia():
    heavy = PlantParams(J=4.0, L=0.0, beta=100.0)   # damping (100 + 2.5 + 2.5 + 2) / 4 dominates
    assert rate_limits(heavy)[0] == pytest.approx(107.0 / 4.0)
    light = PlantParams(J=4.0, L=0.0)                # presliding sqrt(sigma0 / J) dominates
    base, gain = rate_limits(light)
    assert base == pytest.approx(math.sqrt(65.0))
    assert gain == pytest.approx(260.0 / 2.3 * (1.0 + 2.5 / 4.0))


@pytest.mark.parametrize("integrator", [RK4, EXPONENTIAL])
@pytest.mark.parametrize("L", [1e-4, 0.0])
def test_tiny_step(integrator, L):
    """A communication step far below the internal one (1e-15 s) is one tiny internal step."""
    p = PlantParams(L=L)
    x = (0.1, 0.2, 0.3 if L else 0.0, 0.001)
    got = make_stepper(p, 2.5e-4, integrator)(x, 1.0, 0.0, 1e-15)
    np.testing.assert_allclose(got, x, rtol=0, atol=1e-10)
    assert got[0] == pytest.approx(0.1 + 0.2e-15, abs=1e-20)
