"""Physics of a two-inertia drive with a flexible shaft: plain functions, no FMI.

State ``x = (theta_m, omega_m, theta_l, omega_l, i_a)``: motor angle and speed [rad, rad/s],
load angle and speed [rad, rad/s], armature current [A]. Inputs: voltage ``u`` [V], load
torque ``T_load`` [N.m] acting on the load inertia::

    L di_a/dt          = u - R i_a - K_b omega_m
    J_m domega_m/dt    = K_m i_a - T_shaft - beta_m omega_m
    J_l domega_l/dt    = T_shaft - T_load - T_friction
    T_shaft            = k_s (theta_m - theta_l) + d_s (omega_m - omega_l)
    T_friction         = F_c tanh(omega_l / v_eps) + sigma2 omega_l    (smooth Coulomb + viscous)

:func:`step` integrates one communication step with the inputs held, by classical RK4 on
``n`` equal sub-steps chosen so that every sub-step is below ``max_substep`` and a quarter
of the fastest time constant (electrical L/R, shaft 1/omega_shaft, friction J_l v_eps/F_c).
"""
from __future__ import annotations

import math

#: parameter name -> (default, unit, description)
PARAMETERS = {
    "R": (0.5, "Ohm", "armature resistance"),
    "L": (1e-4, "H", "armature inductance"),
    "K_m": (1.0, "N.m/A", "motor torque constant"),
    "K_b": (1.0, "V.s/rad", "back-emf constant"),
    "J_m": (0.5, "kg.m2", "motor-side inertia"),
    "J_l": (0.5, "kg.m2", "load-side inertia"),
    "k_s": (1.0e5, "N.m/rad", "shaft stiffness (shaft resonance sqrt(k_s (1/J_m + 1/J_l)) = 632 rad/s)"),
    "d_s": (50.0, "N.m.s/rad", "shaft damping (damping ratio of the shaft mode 0.16)"),
    "beta_m": (0.01, "N.m.s/rad", "motor bearing viscous damping"),
    "F_c": (2.5, "N.m", "Coulomb friction at the load"),
    "sigma2": (2.5, "N.m.s/rad", "viscous friction at the load"),
    "v_eps": (1e-3, "rad/s", "velocity scale of the smooth Coulomb friction (tanh)"),
    "max_substep": (1e-4, "s", "largest internal RK4 step"),
}


def friction(omega_l: float, p: dict) -> float:
    """Load-side friction torque [N.m]."""
    return p["F_c"] * math.tanh(omega_l / p["v_eps"]) + p["sigma2"] * omega_l


def derivative(x, u: float, T_load: float, p: dict):
    """dx/dt of the state (theta_m, omega_m, theta_l, omega_l, i_a)."""
    theta_m, omega_m, theta_l, omega_l, i_a = x
    T_shaft = p["k_s"] * (theta_m - theta_l) + p["d_s"] * (omega_m - omega_l)
    return (omega_m,
            (p["K_m"] * i_a - T_shaft - p["beta_m"] * omega_m) / p["J_m"],
            omega_l,
            (T_shaft - T_load - friction(omega_l, p)) / p["J_l"],
            (u - p["R"] * i_a - p["K_b"] * omega_m) / p["L"])


def substeps(h: float, p: dict) -> int:
    """Number of RK4 sub-steps for a communication step h (see module docstring)."""
    omega_shaft = math.sqrt(p["k_s"] * (1 / p["J_m"] + 1 / p["J_l"]))
    fastest = min(p["L"] / p["R"], 1 / omega_shaft, p["J_l"] * p["v_eps"] / p["F_c"])
    return max(1, math.ceil(h / min(p["max_substep"], 0.25 * fastest)))


def step(x, u: float, T_load: float, h: float, p: dict):
    """The state after h seconds with u and T_load held (RK4, :func:`substeps` sub-steps)."""
    n = substeps(h, p)
    dt = h / n
    for _ in range(n):
        k1 = derivative(x, u, T_load, p)
        k2 = derivative([a + 0.5 * dt * b for a, b in zip(x, k1)], u, T_load, p)
        k3 = derivative([a + 0.5 * dt * b for a, b in zip(x, k2)], u, T_load, p)
        k4 = derivative([a + dt * b for a, b in zip(x, k3)], u, T_load, p)
        x = [a + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x
