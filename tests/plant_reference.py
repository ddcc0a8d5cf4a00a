"""Independent reference solution of the plant equations (docs/design.md section 2).

Written from the equations, not from ``fmu_sources``: the tests compare the FMU against
this, so a mistake in the project's physics cannot hide in both. Integrated with
``scipy.integrate.solve_ivp`` (Radau, rtol 1e-10), one call per interval of constant
input, evaluated at the communication points through the solver's dense output on
steps kept short by ``max_step``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

DEFAULTS = dict(R=0.5, L=1e-4, K_m=1.0, K_b=1.0, J=1.0, beta=0.01, sigma0=260.0,
                sigma1=2.5, sigma2=2.5, F_c=2.5, F_s=2.3, v_s=0.01)


def rhs(x, u, T_load, P):
    """dx/dt for x = (theta, omega, i_a, z) of the full model, or (theta, omega, z) if L == 0."""
    if P["L"] == 0.0:
        theta, omega, z = x
        i_a = (u - P["K_b"] * omega) / P["R"]
    else:
        theta, omega, i_a, z = x
    g = P["F_c"] + (P["F_s"] - P["F_c"]) * math.exp(-(omega / P["v_s"]) ** 2)
    zdot = omega - P["sigma0"] * abs(omega) * z / g
    T_f = P["sigma0"] * z + P["sigma1"] * zdot + P["sigma2"] * omega
    domega = (P["K_m"] * i_a - P["beta"] * omega - T_load - T_f) / P["J"]
    if P["L"] == 0.0:
        return [omega, domega, zdot]
    di = (u - P["R"] * i_a - P["K_b"] * omega) / P["L"]
    return [omega, domega, di, zdot]


def simulate(segments, h, P=None, rtol=1e-10, atol=1e-12, max_step=1e-3):
    """Reference (theta, omega) at t = k h for piecewise-constant inputs.

    ``segments`` is a list of (duration, u, T_load); every duration must be a multiple
    of ``h``. Returns (t, theta, omega) arrays with one entry per communication point.
    """
    P = {**DEFAULTS, **(P or {})}
    x = [0.0, 0.0, 0.0] if P["L"] == 0.0 else [0.0, 0.0, 0.0, 0.0]
    ts, thetas, omegas = [0.0], [0.0], [0.0]
    t0 = 0.0
    for duration, u, T_load in segments:
        n = int(round(duration / h))
        assert abs(n * h - duration) < 1e-12, "segment not a multiple of the step"
        t_eval = [(k + 1) * h for k in range(n)]
        sol = solve_ivp(lambda t, y: rhs(y, u, T_load, P), (0.0, n * h), x, method="Radau",
                        rtol=rtol, atol=atol, t_eval=t_eval, max_step=max_step,
                        jac=None)
        assert sol.success, sol.message
        ts.extend(t0 + np.asarray(t_eval))
        thetas.extend(sol.y[0])
        omegas.extend(sol.y[1])
        x = list(sol.y[:, -1])
        t0 += n * h
    return np.asarray(ts), np.asarray(thetas), np.asarray(omegas)
