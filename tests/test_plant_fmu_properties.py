"""Property-based checks of the plant FMU through fmpy (what any FMI master sees), over
parameter sets in their documented ranges (the ranges of tests/test_plant_properties.py)
and random piecewise-constant inputs u, T_load held over each 1 ms step.

Checked at every communication point, from outputs alone:

* every output (theta, omega, i_a, T_friction) is finite;
* the friction torque stays within its physical bound

      |T_friction| <= F_max + sigma1 (1 + F_max / F_min) |omega| + sigma2 |omega|,
      F_max = max(F_c, F_s),  F_min = min(F_c, F_s).

  Why: T_friction = sigma0 z + sigma1 dz/dt + sigma2 omega with
  dz/dt = omega - sigma0 |omega| z / g(omega). The set |z| <= F_max / sigma0 is invariant
  (at its edge dz/dt has the sign opposing z, since g <= F_max), and the FMU starts in it
  (z0 is drawn inside it), so |sigma0 z| <= F_max. As g(omega) >= F_min,
  |dz/dt| <= |omega| + |omega| sigma0 |z| / F_min <= (1 + F_max / F_min) |omega|, which is
  the 2 |omega| of the usual statement when F_s = F_c. z and dz/dt are internal; omega
  is an output, so this bound is checkable by any master.
"""
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

H = 1e-3


def scaled(default, low=0.2, high=5.0):
    return st.floats(min_value=default * low, max_value=default * high, allow_nan=False)


params = st.fixed_dictionaries({
    "R": scaled(0.5), "L": st.one_of(st.just(0.0), scaled(1e-4)), "K_m": scaled(1.0), "K_b": scaled(1.0),
    "J": scaled(1.0), "beta": scaled(0.01, 0.0, 10.0), "sigma0": scaled(260.0), "sigma1": scaled(2.5, 0.0, 2.0),
    "sigma2": scaled(2.5, 0.0, 2.0), "F_c": scaled(2.5), "F_s": scaled(2.3), "v_s": scaled(0.01, 0.5, 10.0)})

segments = st.lists(st.tuples(st.integers(20, 150), st.floats(-6.0, 6.0), st.floats(-5.0, 5.0)),
                    min_size=1, max_size=4)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(p=params, segs=segments, z_frac=st.floats(-1.0, 1.0))
def test_plant_fmu_finite_and_friction_bounded(driver, fmu_path, p, segs, z_frac):
    f_max, f_min = max(p["F_c"], p["F_s"]), min(p["F_c"], p["F_s"])
    z0 = z_frac * f_max / p["sigma0"]
    d = driver(fmu_path("DCMotor"))
    d.initialize({**p, "z0": z0})
    names = ["theta", "omega", "i_a", "T_friction"]
    rows = [d.get(names)]
    k = 0
    for n, u, tl in segs:
        d.set({"u": u, "T_load": tl})
        for _ in range(n):
            d.step(k * H, H)
            k += 1
            rows.append(d.get(names))
    d.close()
    y = np.asarray(rows)
    assert np.all(np.isfinite(y))
    om, T_f = y[:, 1], y[:, 3]
    bound = f_max + p["sigma1"] * (1.0 + f_max / f_min) * np.abs(om) + p["sigma2"] * np.abs(om)
    assert np.all(np.abs(T_f) <= bound * (1 + 1e-9) + 1e-12), float(np.max(np.abs(T_f) - bound))
    assert math.isfinite(float(y[-1, 0]))
