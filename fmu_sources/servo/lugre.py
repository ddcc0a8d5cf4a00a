"""LuGre dynamic friction (Canudas de Wit, Olsson, Astrom, Lischinsky 1995).

Plain functions of floats, with no knowledge of FMI. Units: velocity ``v`` [rad/s],
bristle deflection ``z`` [rad], torques [N.m], ``sigma0`` [N.m/rad],
``sigma1``, ``sigma2`` [N.m.s/rad].

    g(v)       = F_c + (F_s - F_c) exp(-(v / v_s)^2)          (Stribeck curve)
    dz/dt      = v - sigma0 |v| z / g(v)                        (bristle dynamics)
    T_friction = sigma0 z + sigma1 dz/dt + sigma2 v

At constant velocity the bristle state settles to ``z_ss = sgn(v) g(v) / sigma0`` and
the friction to ``sgn(v) g(v) + sigma2 v`` (see :func:`steady_state_friction`).
"""
from __future__ import annotations

import math


def stribeck(v: float, F_c: float, F_s: float, v_s: float) -> float:
    """Stribeck curve g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2) [N.m]."""
    r = v / v_s
    return F_c + (F_s - F_c) * math.exp(-r * r)


def bristle_rate(v: float, z: float, sigma0: float, g: float) -> float:
    """dz/dt = v - sigma0 |v| z / g  [rad/s], with ``g = stribeck(v, ...)``."""
    return v - sigma0 * abs(v) * z / g


def friction_torque(v: float, z: float, zdot: float, sigma0: float, sigma1: float,
                    sigma2: float) -> float:
    """T_friction = sigma0 z + sigma1 dz/dt + sigma2 v  [N.m]."""
    return sigma0 * z + sigma1 * zdot + sigma2 * v


def steady_state_bristle(v: float, F_c: float, F_s: float, v_s: float, sigma0: float) -> float:
    """Bristle deflection at constant velocity v: sgn(v) g(v) / sigma0 [rad]."""
    if v == 0.0:
        return 0.0
    return math.copysign(stribeck(v, F_c, F_s, v_s) / sigma0, v)


def steady_state_friction(v: float, F_c: float, F_s: float, v_s: float, sigma2: float) -> float:
    """Friction at constant velocity v: sgn(v) g(v) + sigma2 v [N.m]."""
    if v == 0.0:
        return 0.0
    return math.copysign(stribeck(v, F_c, F_s, v_s), v) + sigma2 * v
