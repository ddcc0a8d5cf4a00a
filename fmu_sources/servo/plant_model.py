"""DC motor with LuGre friction and load torque: parameters, state derivative, stepping.

Plain functions and a frozen parameter record, with no knowledge of FMI; the plant FMU
wraps them, and tests and in-process references call them directly.

State ``x = (theta [rad], omega [rad/s], i_a [A], z [rad])``, inputs ``u`` [V] and
``T_load`` [N.m] (DESIGN.md section 2)::

    L di_a/dt      = u - R i_a - K_b omega
    J domega/dt    = K_m i_a - beta omega - T_load - T_friction
    dtheta/dt      = omega
    dz/dt          = omega - sigma0 |omega| z / g(omega)
    T_friction     = sigma0 z + sigma1 dz/dt + sigma2 omega

With ``L = 0`` the current is algebraic, ``i_a = (u - K_b omega) / R`` (the paper's
reduced model) and ``i_a`` is not a state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from .lugre import friction_torque, stribeck
from .parameters import Parameter, finite, nonnegative, positive

#: The plant's parameters: name, unit, default, range, description, source.
PLANT_PARAMETERS: tuple = (
    positive("R", "Ohm", 0.5, "armature resistance"),
    nonnegative("L", "H", 1e-4, "armature inductance (0 selects the reduced model: current algebraic in u and omega)"),
    positive("K_m", "N.m/A", 1.0, "motor torque constant"),
    nonnegative("K_b", "V.s/rad", 1.0, "back-emf constant"),
    positive("J", "kg.m2", 1.0, "rotor and load inertia"),
    nonnegative("beta", "N.m.s/rad", 0.01, "viscous damping coefficient"),
    positive("sigma0", "N.m/rad", 260.0, "LuGre bristle stiffness", source="paper"),
    nonnegative("sigma1", "N.m.s/rad", 2.5, "LuGre bristle damping", source="paper"),
    nonnegative("sigma2", "N.m.s/rad", 2.5, "LuGre viscous friction coefficient", source="paper"),
    positive("F_c", "N.m", 2.5, "Coulomb friction torque", source="paper"),
    positive("F_s", "N.m", 2.3, "static (breakaway) friction torque; the paper's value is below F_c (inverted Stribeck curve)", source="paper"),
    positive("v_s", "rad/s", 0.01, "Stribeck velocity", source="paper"),
)

#: Initial state, also FMU parameters.
INITIAL_STATE_PARAMETERS: tuple = (
    finite("theta0", "rad", 0.0, "initial shaft angle"),
    finite("omega0", "rad/s", 0.0, "initial shaft velocity"),
    finite("i_a0", "A", 0.0, "initial armature current (ignored when L = 0)"),
    finite("z0", "rad", 0.0, "initial LuGre bristle deflection"),
)

#: Integrator settings.
INTEGRATOR_PARAMETERS: tuple = (
    Parameter("max_substep", "s", 2.5e-5, "largest internal integration step inside one communication step",
              low=1e-7, high=1e-2),
)


@dataclass(frozen=True)
class PlantParams:
    """Validated plant parameters (see :data:`PLANT_PARAMETERS` for units)."""

    R: float = 0.5
    L: float = 1e-4
    K_m: float = 1.0
    K_b: float = 1.0
    J: float = 1.0
    beta: float = 0.01
    sigma0: float = 260.0
    sigma1: float = 2.5
    sigma2: float = 2.5
    F_c: float = 2.5
    F_s: float = 2.3
    v_s: float = 0.01

    @classmethod
    def from_mapping(cls, values) -> "PlantParams":
        """Build from any mapping holding at least the field names."""
        return cls(**{f.name: float(values[f.name]) for f in fields(cls)})

    @property
    def reduced(self) -> bool:
        """True for the reduced model (L = 0, current algebraic)."""
        return self.L == 0.0

    def reduced_coefficients(self) -> tuple:
        """(a, b, c, d) of the reduced model dx2/dt = -a x2 + b u - c T_load - d T_friction.

        a = (beta R + K_m K_b) / (J R) [1/s], b = K_m / (J R) [rad/(V.s2)], c = d = 1/J.
        """
        a = (self.beta * self.R + self.K_m * self.K_b) / (self.J * self.R)
        b = self.K_m / (self.J * self.R)
        return a, b, 1.0 / self.J, 1.0 / self.J


def algebraic_current(u: float, omega: float, p: PlantParams) -> float:
    """Armature current of the reduced model (L = 0): i_a = (u - K_b omega) / R [A]."""
    return (u - p.K_b * omega) / p.R


def friction(omega: float, z: float, p: PlantParams) -> float:
    """LuGre friction torque [N.m] at velocity ``omega`` and bristle state ``z``."""
    g = stribeck(omega, p.F_c, p.F_s, p.v_s)
    zdot = omega - p.sigma0 * abs(omega) * z / g
    return friction_torque(omega, z, zdot, p.sigma0, p.sigma1, p.sigma2)


def derivatives(x: tuple, u: float, T_load: float, p: PlantParams) -> tuple:
    """State derivative (dtheta, domega, di_a, dz) of the full or reduced model.

    For the reduced model (L = 0) the current component of ``x`` is ignored and
    ``di_a`` is returned as 0.
    """
    _, omega, i_a, z = x
    g = p.F_c + (p.F_s - p.F_c) * math.exp(-(omega / p.v_s) ** 2)
    zdot = omega - p.sigma0 * abs(omega) * z / g
    T_f = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * omega
    if p.L == 0.0:
        i_a = (u - p.K_b * omega) / p.R
        di = 0.0
    else:
        di = (u - p.R * i_a - p.K_b * omega) / p.L
    domega = (p.K_m * i_a - p.beta * omega - T_load - T_f) / p.J
    return omega, domega, di, zdot


#: Largest product (internal step) x (fastest local rate) that :func:`advance` allows.
#: RK4 is stable up to 2.78 on the negative real axis; 0.5 keeps it accurate too.
STEP_RATE_PRODUCT = 0.5


def rate_limits(p: PlantParams) -> tuple:
    """(base_rate [1/s], bristle_gain [1/rad]) bounding the model's fastest local rates.

    ``base_rate`` covers the electrical pole R/L, the viscous and back-emf damping and
    the presliding oscillation sqrt(sigma0/J); the bristle dynamics add a rate
    ``bristle_gain * |omega|`` (their Jacobian sigma0 |omega| / g, amplified by the
    bristle damping sigma1 / J in the mechanical equation).
    """
    damping = p.beta + p.sigma1 + p.sigma2 + (p.K_m * p.K_b / p.R if p.L == 0.0 else 0.0)
    rates = [damping / p.J, math.sqrt(p.sigma0 / p.J)]
    if p.L > 0.0:
        rates.append(p.R / p.L)
    g_min = min(p.F_c, p.F_s)
    bristle_gain = p.sigma0 / g_min * (1.0 + p.sigma1 / p.J)
    return max(rates), bristle_gain


def advance(x: tuple, u: float, T_load: float, h: float, p: PlantParams,
            max_substep: float) -> tuple:
    """Integrate the plant over ``h`` seconds with ``u`` and ``T_load`` held constant.

    Classical 4th-order Runge-Kutta on internal steps no longer than ``max_substep``
    nor than ``STEP_RATE_PRODUCT / rate`` for the fastest local rate of the model
    (:func:`rate_limits`, re-evaluated at every internal step from the velocity), so
    the integration stays stable and accurate for any parameter set and any
    communication step; the interval left is always split into equal parts.

    With the defaults the internal step is 0.1 ms (half the electrical time constant
    L/R = 0.2 ms): the position error against a tight-tolerance Radau reference is about
    3e-10 rad over 10 s of stick-slip motion at communication steps of 0.1, 1 and 10 ms
    (``tests/test_plant_reference.py``, ``benchmarks/plant_accuracy.py``). Velocity
    reversals make the right-hand side non-smooth (``|omega|``), which lowers the
    observed order to about 2 there; the small internal step keeps that error far
    below the tolerances.
    """
    base_rate, bristle_gain = rate_limits(p)
    dt_max = min(max_substep, STEP_RATE_PRODUCT / base_rate)
    th, om, ia, z = x
    f = derivatives
    remaining = h
    while True:
        rate_dt = STEP_RATE_PRODUCT / (bristle_gain * abs(om)) if om != 0.0 else dt_max
        n_left = max(1, math.ceil(remaining / min(dt_max, rate_dt) - 1e-9))
        dt = remaining / n_left
        half = 0.5 * dt
        a0, a1, a2, a3 = f((th, om, ia, z), u, T_load, p)
        b0, b1, b2, b3 = f((th + half * a0, om + half * a1, ia + half * a2, z + half * a3), u, T_load, p)
        c0, c1, c2, c3 = f((th + half * b0, om + half * b1, ia + half * b2, z + half * b3), u, T_load, p)
        d0, d1, d2, d3 = f((th + dt * c0, om + dt * c1, ia + dt * c2, z + dt * c3), u, T_load, p)
        sixth = dt / 6.0
        th += sixth * (a0 + 2.0 * (b0 + c0) + d0)
        om += sixth * (a1 + 2.0 * (b1 + c1) + d1)
        ia += sixth * (a2 + 2.0 * (b2 + c2) + d2)
        z += sixth * (a3 + 2.0 * (b3 + c3) + d3)
        if n_left == 1:
            return th, om, ia, z
        remaining -= dt


def outputs(x: tuple, u: float, p: PlantParams) -> tuple:
    """Plant outputs (theta, omega, i_a, T_friction) for state ``x`` and voltage ``u``.

    For the reduced model the current is the algebraic one, consistent with ``u``.
    """
    th, om, ia, z = x
    if p.L == 0.0:
        ia = algebraic_current(u, om, p)
    return th, om, ia, friction(om, z, p)
