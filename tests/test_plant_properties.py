"""Property-based checks of the plant physics (hypothesis) over parameter sets and
random piecewise-constant inputs: finiteness, the bristle bound and dissipativity of the
friction."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fmu_sources.servo import plant_model
from fmu_sources.servo.plant_model import PlantParams, advance, derivatives, friction

H = 1e-3


@pytest.fixture(autouse=True)
def fresh_steppers():
    """Each test builds its own steppers: advance() caches them in a module global, which would
    otherwise carry steppers (and any bug in building them) over from an earlier test."""
    plant_model._STEPPERS.clear()
    yield


def scaled(default, low=0.2, high=5.0):
    return st.floats(min_value=default * low, max_value=default * high, allow_nan=False)


params = st.builds(
    PlantParams,
    R=scaled(0.5), L=st.one_of(st.just(0.0), scaled(1e-4)), K_m=scaled(1.0), K_b=scaled(1.0),
    J=scaled(1.0), beta=scaled(0.01, 0.0, 10.0), sigma0=scaled(260.0), sigma1=scaled(2.5, 0.0, 2.0),
    sigma2=scaled(2.5, 0.0, 2.0), F_c=scaled(2.5), F_s=scaled(2.3), v_s=scaled(0.01, 0.5, 10.0))

segments = st.lists(st.tuples(st.integers(20, 400), st.floats(-6.0, 6.0), st.floats(-5.0, 5.0)),
                    min_size=1, max_size=6)


def simulate(p, segs, z0=0.0):
    x = (0.0, 0.0, 0.0, z0)
    rows = []
    for n, u, TL in segs:
        for _ in range(n):
            om, z = x[1], x[3]
            zdot = derivatives(x, u, TL, p)[3]
            rows.append((om, z, zdot, friction(om, z, p)))
            x = advance(x, u, TL, H, p, max_substep=1e-4)
    om, z = x[1], x[3]
    rows.append((om, z, derivatives(x, 0.0, 0.0, p)[3], friction(om, z, p)))
    return np.asarray(rows)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=params, segs=segments, z_frac=st.floats(-1.0, 1.0))
def test_plant_stays_finite_and_bristle_bounded(p, segs, z_frac):
    """|z| <= max(F_c, F_s) / sigma0 is invariant (a friction bound follows from it)."""
    f_max = max(p.F_c, p.F_s)
    z0 = z_frac * f_max / p.sigma0
    rows = simulate(p, segs, z0)
    assert np.all(np.isfinite(rows))
    om, z, zdot, T_f = rows.T
    assert np.all(np.abs(z) <= f_max / p.sigma0 * (1 + 1e-9))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(segs=segments, z_frac=st.floats(-1.0, 1.0))
def test_friction_is_dissipative_for_default_parameters(segs, z_frac):
    """int T_friction omega dt >= -sigma0 z0^2 / 2 (the bristles return at most their energy)."""
    p = PlantParams()
    z0 = z_frac * max(p.F_c, p.F_s) / p.sigma0
    # fine sampling so that the trapezoid rule resolves the power T_f omega
    x = (0.0, 0.0, 0.0, z0)
    work = 0.0
    dt = 1e-4
    prev = friction(x[1], x[3], p) * x[1]
    for n, u, TL in segs:
        for _ in range(n * 10):
            x = advance(x, u, TL, dt, p, max_substep=1e-4)
            power = friction(x[1], x[3], p) * x[1]
            work += 0.5 * dt * (prev + power)
            prev = power
            assert work >= -p.sigma0 * z0 ** 2 / 2 - 1e-7
