"""Physics of the plant as plain functions, against known analytic results."""
import math

import numpy as np
import pytest

from fmu_sources.servo import lugre
from fmu_sources.servo.parameters import Parameter, validate
from fmu_sources.servo import plant_model
from fmu_sources.servo.plant_model import (EXPONENTIAL, PLANT_PARAMETERS, RK4, PlantParams, advance,
                                           derivatives, friction, outputs)

P = PlantParams()


@pytest.fixture(autouse=True)
def fresh_steppers():
    """Each test builds its own steppers: advance() caches them in a module global, which would
    otherwise carry steppers (and any bug in building them) over from an earlier test."""
    plant_model._STEPPERS.clear()
    yield


def run(p, u, T_load, duration, h=1e-3, x0=(0.0, 0.0, 0.0, 0.0), integrator=EXPONENTIAL):
    x = x0
    xs = [x]
    for _ in range(int(round(duration / h))):
        x = advance(x, u, T_load, h, p, max_substep=1e-4, integrator=integrator)
        xs.append(x)
    return np.asarray(xs)


@pytest.mark.parametrize("v", [-1.0, -0.05, -0.004, 0.002, 0.01, 0.3, 2.0])
def test_lugre_steady_state_at_constant_velocity(v):
    """At constant v the bristle settles and T_f -> sgn(v) g(v) + sigma2 v."""
    z = 0.0
    dt = 1e-5
    for _ in range(int(2.0 / dt)):  # explicit Euler on dz/dt; rate sigma0 |v| / g < 1/dt
        g = lugre.stribeck(v, P.F_c, P.F_s, P.v_s)
        z += dt * lugre.bristle_rate(v, z, P.sigma0, g)
    # sgn(v) g(v) + sigma2 v with the defaults written out (F_c 2.5, F_s 2.3, v_s 0.01, sigma2 2.5)
    expected = math.copysign(2.5 - 0.2 * math.exp(-(v / 0.01) ** 2), v) + 2.5 * v
    if abs(v) * P.sigma0 / P.F_c * 2.0 > 20:  # settled: more than 20 time constants g / (sigma0 |v|)
        assert friction(v, z, P) == pytest.approx(expected, rel=1e-6)
    assert lugre.steady_state_friction(v, P.F_c, P.F_s, P.v_s, P.sigma2) == pytest.approx(expected)
    z_ss = lugre.steady_state_bristle(v, P.F_c, P.F_s, P.v_s, P.sigma0)
    assert friction(v, z_ss, P) == pytest.approx(expected, rel=1e-12)


def test_lugre_functions_by_hand():
    """Each LuGre function at one point, the arithmetic done by hand."""
    # T_f = sigma0 z + sigma1 zdot + sigma2 v = 260 * 0.004 + 2.5 * (-0.2) + 2.5 * 0.1
    assert lugre.friction_torque(0.1, 0.004, -0.2, 260.0, 2.5, 2.5) == pytest.approx(1.04 - 0.5 + 0.25)
    assert lugre.friction_torque(-0.1, 0.0, 0.3, 260.0, 4.0, 2.0) == pytest.approx(1.2 - 0.2)
    # dz/dt = v - sigma0 |v| z / g = -0.1 - 260 * 0.1 * 0.004 / 2.4
    assert lugre.bristle_rate(-0.1, 0.004, 260.0, 2.4) == pytest.approx(-0.1 - 0.104 / 2.4)
    assert lugre.bristle_rate(0.1, -0.004, 260.0, 2.4) == pytest.approx(0.1 + 0.104 / 2.4)
    # steady state at v = -0.01: z = -(2.5 - 0.2/e) / 260, T = -(2.5 - 0.2/e) - 2.5 * 0.01
    g = 2.5 - 0.2 / math.e
    assert lugre.steady_state_bristle(-0.01, 2.5, 2.3, 0.01, 260.0) == pytest.approx(-g / 260.0)
    assert lugre.steady_state_friction(-0.01, 2.5, 2.3, 0.01, 2.5) == pytest.approx(-g - 0.025)
    assert lugre.steady_state_friction(0.02, 2.0, 3.0, 0.01, 1.0) == pytest.approx(2.0 + math.exp(-4.0) + 0.02)
    assert lugre.steady_state_bristle(0.0, 2.5, 2.3, 0.01, 260.0) == 0.0
    assert lugre.steady_state_friction(0.0, 2.5, 2.3, 0.01, 2.5) == 0.0
    # the bristle rate vanishes at the steady state
    assert lugre.bristle_rate(-0.01, -g / 260.0, 260.0, g) == pytest.approx(0.0, abs=1e-15)


def test_stribeck_curve_limits():
    assert lugre.stribeck(0.0, 2.5, 2.3, 0.01) == pytest.approx(2.3)
    assert lugre.stribeck(1.0, 2.5, 2.3, 0.01) == pytest.approx(2.5)
    assert lugre.stribeck(0.01, 2.5, 2.3, 0.01) == pytest.approx(2.5 - 0.2 * math.exp(-1.0))
    assert lugre.stribeck(-0.02, 2.0, 3.0, 0.01) == pytest.approx(2.0 + math.exp(-4.0))


def test_presliding_stiffness_is_sigma0():
    """A tiny torque at rest deflects the shaft by T / sigma0 (presliding spring)."""
    torque = 1e-3  # N.m, far below breakaway: the |omega| z / g term is negligible
    u = torque * P.R / P.K_m
    xs = run(P, u, 0.0, duration=8.0)
    theta_end = xs[-1, 0]
    assert abs(xs[-1, 1]) < 1e-8
    assert theta_end == pytest.approx(torque / P.sigma0, rel=2e-3)
    # and the friction balances the motor torque
    assert outputs(tuple(xs[-1]), u, P)[3] == pytest.approx(torque, rel=1e-4)


@pytest.mark.parametrize("load", [1.0, 2.0, -2.2])
def test_load_below_breakaway_does_not_slide(load):
    """|T_load| < min(F_c, F_s): the shaft only deflects in presliding and comes to rest."""
    xs = run(P, 0.0, load, duration=5.0)
    assert np.max(np.abs(xs[:, 0])) < 0.05  # presliding deflection, no gross motion
    assert abs(xs[-1, 1]) < 1e-6
    assert abs(xs[-1, 0] - xs[-1000, 0]) < 1e-6  # at rest over the last second: no creep
    # settles where the bristles carry the load: sigma0 z = -T_load
    assert P.sigma0 * xs[-1, 3] == pytest.approx(-load, rel=1e-3)


def test_load_above_breakaway_slides():
    xs = run(P, 0.0, 3.0, duration=2.0)
    assert xs[-1, 1] < -0.1 and xs[-1, 0] < -0.1


def _frictionless(**kw):
    # sigma0 tiny and no damping terms: friction below 1e-9 N.m over the run.
    return PlantParams(sigma0=1e-12, sigma1=0.0, sigma2=0.0, **kw)


def test_reduced_motor_without_friction_matches_closed_form():
    """L = 0: omega' = -a omega + b u, so omega = (b u / a)(1 - e^{-a t})."""
    p = _frictionless(L=0.0)
    a, b, _, _ = p.reduced_coefficients()
    u, T = 2.0, 3.0
    xs = run(p, u, 0.0, duration=T)
    t = np.arange(len(xs)) * 1e-3
    w_ss = b * u / a
    omega = w_ss * (1 - np.exp(-a * t))
    theta = w_ss * (t - (1 - np.exp(-a * t)) / a)
    assert np.max(np.abs(xs[:, 1] - omega)) < 1e-10
    assert np.max(np.abs(xs[:, 0] - theta)) < 1e-10


@pytest.mark.parametrize("integrator, theta_tol", [(RK4, 1e-9), (EXPONENTIAL, 1e-8)])
def test_full_motor_without_friction_matches_closed_form(integrator, theta_tol):
    """L > 0: the (omega, i_a) step response of the 2nd-order linear motor, in closed form,
    for both integrators (0.1 ms internal steps, 0.5 s, theta reaches 0.28 rad)."""
    p = _frictionless()
    u = 1.5
    A = np.array([[-p.beta / p.J, p.K_m / p.J], [-p.K_b / p.L, -p.R / p.L]])
    bvec = np.array([0.0, u / p.L])
    x_ss = -np.linalg.solve(A, bvec)
    lam, V = np.linalg.eig(A)  # two real, distinct eigenvalues for these parameters
    assert np.all(np.isreal(lam))
    lam, V = lam.real, V.real
    c = np.linalg.solve(V, -x_ss)  # x(0) = 0
    xs = run(p, u, 0.0, duration=0.5, integrator=integrator)
    t = np.arange(len(xs)) * 1e-3
    modes = np.exp(np.outer(t, lam)) * c
    x = x_ss + modes @ V.T
    theta = x_ss[0] * t + ((np.exp(np.outer(t, lam)) - 1) / lam * c) @ V[0]
    assert np.max(np.abs(xs[:, 1] - x[:, 0])) < 1e-7
    # the current transient (L/R = 0.2 ms) is resolved by 0.1 ms steps to 1e-4 relative
    assert np.max(np.abs(xs[:, 2] - x[:, 1])) < 1e-4 * np.max(np.abs(x[:, 1]))
    assert np.max(np.abs(xs[:, 0] - theta)) < theta_tol


def test_reduced_coefficients_of_defaults():
    a, b, c, d = P.reduced_coefficients()
    assert a == pytest.approx((0.01 * 0.5 + 1.0) / 0.5)
    assert b == pytest.approx(2.0)
    assert c == d == 1.0


def test_derivative_terms():
    x = (0.1, 0.02, 1.5, 0.003)
    u, TL = 4.0, 0.7
    dth, dom, di, dz = derivatives(x, u, TL, P)
    g = 2.5 - 0.2 * math.exp(-4.0)
    zdot = 0.02 - 260 * 0.02 * 0.003 / g
    Tf = 260 * 0.003 + 2.5 * zdot + 2.5 * 0.02
    assert dth == 0.02
    assert dz == pytest.approx(zdot)
    assert dom == pytest.approx(1.0 * 1.5 - 0.01 * 0.02 - 0.7 - Tf)
    assert di == pytest.approx((4.0 - 0.5 * 1.5 - 1.0 * 0.02) / 1e-4)


def test_parameter_table_ranges():
    names = [p.name for p in PLANT_PARAMETERS]
    assert names == ["R", "L", "K_m", "K_b", "J", "beta", "sigma0", "sigma1", "sigma2", "F_c", "F_s", "v_s"]
    bad = validate(PLANT_PARAMETERS, {"R": 0.0, "L": -1e-3, "J": -1.0, "v_s": 0.0, "F_c": 0.0, "K_m": 2.0})
    assert len(bad) == 5
    assert any("R = 0" in m and "R > 0" in m for m in bad)
    assert any("L = -0.001" in m and "L >= 0" in m for m in bad)
    assert validate(PLANT_PARAMETERS, {p.name: p.default for p in PLANT_PARAMETERS}) == []
    assert PlantParams.from_mapping({p.name: p.default for p in PLANT_PARAMETERS}) == P


def test_integer_parameter_is_checked_by_its_table_entry():
    p = Parameter("n", "1", 3.0, "a count", low=1.0, high=9.0, integer=True)
    assert p.check(4.0) is None
    assert p.check(2.5) == "parameter n = 2.5 is not an integer"
    assert "is out of range; allowed range: 1 <= n <= 9" in p.check(0.5)
    assert Parameter("x", "1", 3.0, "a real", low=1.0, high=9.0).check(2.5) is None


def test_reduced_coefficients_by_hand():
    """a = (beta R + K_m K_b)/(J R), b = K_m/(J R), c = d = 1/J with no unit values."""
    p = PlantParams(R=2.0, K_m=3.0, K_b=0.5, J=4.0, beta=0.1)
    assert p.reduced_coefficients() == pytest.approx(((0.2 + 1.5) / 8.0, 3.0 / 8.0, 0.25, 0.25))
    assert not p.reduced and PlantParams(L=0.0).reduced
    # the reduced model's algebraic current, (u - K_b omega) / R
    from fmu_sources.servo.plant_model import algebraic_current
    assert algebraic_current(3.0, 2.0, p) == pytest.approx((3.0 - 1.0) / 2.0)


def test_friction_ratio_relation_word_for_word():
    """F_s/F_c must lie in [1e-6, 1e6] (beyond, g(0) rounds the Stribeck curve to 0 or inf); the
    bounds themselves are allowed; values outside their own ranges are left to those checks."""
    relations = plant_model.parameter_relations
    assert relations(PlantParams()) == []
    assert relations(PlantParams(F_c=1e6, F_s=1.0)) == [] and relations(PlantParams(F_c=1.0, F_s=1e6)) == []
    assert relations(PlantParams(F_c=1.0, F_s=1.0000001e6)) == [
        "parameters F_s = 1e+06 N.m and F_c = 1 N.m: their ratio F_s/F_c = 1e+06 is out of range; "
        "allowed range: 1e-06 <= F_s/F_c <= 1e+06"]
    assert relations(PlantParams(F_c=2.5e7, F_s=2.0)) == [
        "parameters F_s = 2 N.m and F_c = 2.5e+07 N.m: their ratio F_s/F_c = 8e-08 is out of range; "
        "allowed range: 1e-06 <= F_s/F_c <= 1e+06"]
    assert relations(PlantParams(F_c=1.0, F_s=5e-7)) == [
        "parameters F_s = 5e-07 N.m and F_c = 1 N.m: their ratio F_s/F_c = 5e-07 is out of range; "
        "allowed range: 1e-06 <= F_s/F_c <= 1e+06"]
    for bad in (dict(F_c=0.0), dict(F_s=0.0), dict(F_c=-1.0), dict(F_s=-1.0), dict(F_c=math.inf),
                dict(F_s=math.nan), dict(F_c=math.nan, F_s=1e300)):
        assert relations(PlantParams(**bad)) == [], bad
