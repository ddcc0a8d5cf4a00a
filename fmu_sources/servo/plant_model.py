"""DC motor with LuGre friction and load torque: parameters, state derivative, stepping.

Plain functions and a frozen parameter record, with no knowledge of FMI; the plant FMU
wraps them, and tests and in-process references call them directly.

State ``x = (theta [rad], omega [rad/s], i_a [A], z [rad])``, inputs ``u`` [V] and
``T_load`` [N.m] (docs/design.md section 2)::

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

from .lugre import bristle_rate, friction_torque, stribeck
from .parameters import Parameter, finite, nonnegative, positive

#: Smallest Stribeck velocity [rad/s]: 1e-6 rad/s is far below any encoder's resolution.
V_S_MIN = 1e-6
#: Largest ratio F_s/F_c or F_c/F_s: beyond it g(0) = F_c + (F_s - F_c) is lost to round-off
#: (and to 0, a division by zero, once the ratio passes 2**53).
FRICTION_RATIO_MAX = 1e6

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
    Parameter("v_s", "rad/s", 0.01, "Stribeck velocity (a velocity far below any encoder's resolution "
              "makes no Stribeck effect: v_s >= 1e-6)", low=V_S_MIN, source="paper"),
)

#: Initial state, also FMU parameters.
INITIAL_STATE_PARAMETERS: tuple = (
    finite("theta0", "rad", 0.0, "initial shaft angle"),
    finite("omega0", "rad/s", 0.0, "initial shaft velocity"),
    finite("i_a0", "A", 0.0, "initial armature current (ignored when L = 0)"),
    finite("z0", "rad", 0.0, "initial LuGre bristle deflection"),
)

#: Integrators the plant offers (FMU parameter ``integrator``).
RK4 = 0          #: classical Runge-Kutta 4 on every state (the electrical pole bounds the step)
EXPONENTIAL = 1  #: exponential RK4 (Cox-Matthews ETDRK4): the electrical pole -R/L integrated exactly
INTEGRATORS = {RK4: "classical RK4", EXPONENTIAL: "exponential RK4 (ETDRK4, electrical pole exact)"}
DEFAULT_INTEGRATOR = EXPONENTIAL
DEFAULT_MAX_SUBSTEP = 2.5e-4


#: Integrator settings (accuracy and cost of each choice: benchmarks/results/perf.md).
INTEGRATOR_PARAMETERS: tuple = (
    Parameter("max_substep", "s", DEFAULT_MAX_SUBSTEP, "largest internal integration step inside one communication step "
              "(the model's local rates may bound it further)", low=1e-7, high=1e-2),
    Parameter("integrator", "1", float(DEFAULT_INTEGRATOR), "internal integrator (integer): 0 = classical RK4 (internal step also "
              "bounded by half the electrical time constant L/R), 1 = exponential RK4 (ETDRK4) with the "
              "electrical pole integrated exactly", low=float(RK4), high=float(EXPONENTIAL), integer=True),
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


def parameter_relations(p: PlantParams) -> list:
    """Messages for the checks that involve several parameters (empty list: all hold)."""
    problems = []
    if not (p.F_c > 0.0 and p.F_s > 0.0 and math.isfinite(p.F_c) and math.isfinite(p.F_s)):
        return problems           # out of their own ranges: reported by those checks
    ratio = p.F_s / p.F_c
    if not 1.0 / FRICTION_RATIO_MAX <= ratio <= FRICTION_RATIO_MAX:
        problems.append(f"parameters F_s = {p.F_s:g} N.m and F_c = {p.F_c:g} N.m: their ratio F_s/F_c = {ratio:g} "
                        f"is out of range; allowed range: {1.0 / FRICTION_RATIO_MAX:g} <= F_s/F_c <= "
                        f"{FRICTION_RATIO_MAX:g}")
    return problems


def algebraic_current(u: float, omega: float, p: PlantParams) -> float:
    """Armature current of the reduced model (L = 0): i_a = (u - K_b omega) / R [A]."""
    return (u - p.K_b * omega) / p.R


def friction(omega: float, z: float, p: PlantParams) -> float:
    """LuGre friction torque [N.m] at velocity ``omega`` and bristle state ``z``."""
    g = stribeck(omega, p.F_c, p.F_s, p.v_s)
    zdot = bristle_rate(omega, z, p.sigma0, g)
    return friction_torque(omega, z, zdot, p.sigma0, p.sigma1, p.sigma2)


def derivatives(x: tuple, u: float, T_load: float, p: PlantParams) -> tuple:
    """State derivative (dtheta, domega, di_a, dz) of the full or reduced model.

    The plain right-hand side, built from the functions of :mod:`.lugre`: the stages
    that :func:`make_stepper` inlines for speed are checked against it to round-off
    (tests/test_plant_stepper.py). For the reduced model (L = 0) the current
    component of ``x`` is ignored and ``di_a`` is returned as 0.
    """
    _, omega, i_a, z = x
    g = stribeck(omega, p.F_c, p.F_s, p.v_s)
    zdot = bristle_rate(omega, z, p.sigma0, g)
    T_f = friction_torque(omega, z, zdot, p.sigma0, p.sigma1, p.sigma2)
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
#: Most internal steps one call of a stepper may take (about 0.3-0.8 s of CPU): a
#: parameter set so stiff that a communication step needs more fails that step
#: (:class:`SubstepLimitError`) instead of running for hours.
MAX_SUBSTEPS = 100_000


class SubstepLimitError(ValueError):
    """A communication step needs more than MAX_SUBSTEPS internal steps; the message
    names the parameters behind the fastest rate and what to change."""


def substep_limit_error(p: PlantParams, omega: float, h: float, max_substep: float,
                        electrical_exact: bool, inputs: tuple | None = None) -> SubstepLimitError:
    """The error for a step of ``h`` seconds that would need more than MAX_SUBSTEPS internal
    steps (``inputs``: the step's (u, T_load), named when the state diverged)."""
    if not math.isfinite(omega):
        values = ", ".join(f"{f.name} = {getattr(p, f.name):.3g}" for f in fields(p))
        held = (f" with the inputs u = {inputs[0]:.3g} V, T_load = {inputs[1]:.3g} N.m" if inputs else "")
        return SubstepLimitError(
            f"the state diverged inside a communication step of {h:.3g} s{held} (omega = {omega!r} rad/s): the "
            f"parameter set{' or the inputs are' if inputs else ' is'} not physically meaningful ({values})")
    current_implicit = p.L == 0.0 or electrical_exact
    damping = p.beta + p.sigma1 + p.sigma2 + (p.K_m * p.K_b / p.R if current_implicit else 0.0)
    _, gain = rate_limits(p, electrical_exact)
    rates = {
        f"the bristle dynamics, rate sigma0 |omega| / min(F_c, F_s) (1 + sigma1/J) at omega = {omega:.3g} rad/s "
        f"with sigma0 = {p.sigma0:.3g} N.m/rad, sigma1 = {p.sigma1:.3g} N.m.s/rad, F_c = {p.F_c:.3g} N.m, "
        f"F_s = {p.F_s:.3g} N.m, J = {p.J:.3g} kg.m2": gain * abs(omega),
        f"the presliding oscillation sqrt(sigma0/J) with sigma0 = {p.sigma0:.3g} N.m/rad, J = {p.J:.3g} kg.m2":
            math.sqrt(p.sigma0 / p.J),
        f"the damping (beta + sigma1 + sigma2{' + K_m K_b/R' if current_implicit else ''})/J with J = {p.J:.3g} "
        "kg.m2": damping / p.J,
    }
    if not current_implicit:
        rates[f"the electrical pole R/L with L = {p.L:.3g} H (integrator 1 integrates it exactly)"] = p.R / p.L
    what, rate = max(rates.items(), key=lambda kv: kv[1] if math.isfinite(kv[1]) else math.inf)
    if not rate > 0 or STEP_RATE_PRODUCT / rate >= max_substep:     # max_substep binds first
        what, rate = f"max_substep = {max_substep:.3g} s", 1.0 / max_substep
    return SubstepLimitError(
        f"a communication step of {h:.3g} s needs more than {MAX_SUBSTEPS} internal steps: the fastest local "
        f"rate, {rate:.3g} 1/s, comes from {what}; the plant is too stiff for this parameter set (use "
        "physically meaningful values or a shorter communication step)")


def rate_limits(p: PlantParams, electrical_exact: bool = False) -> tuple:
    """(base_rate [1/s], bristle_gain [1/rad]) bounding the model's fastest local rates.

    ``base_rate`` covers the electrical pole R/L, the viscous and back-emf damping and
    the presliding oscillation sqrt(sigma0/J); the bristle dynamics add a rate
    ``bristle_gain * |omega|`` (their Jacobian sigma0 |omega| / g, amplified by the
    bristle damping sigma1 / J in the mechanical equation). When the current is not
    integrated explicitly (``L = 0``, or ``electrical_exact`` for the exponential
    integrator) R/L bounds nothing and the back-emf loop K_m K_b / R joins the damping.
    """
    current_implicit = p.L == 0.0 or electrical_exact
    damping = p.beta + p.sigma1 + p.sigma2 + (p.K_m * p.K_b / p.R if current_implicit else 0.0)
    rates = [damping / p.J, math.sqrt(p.sigma0 / p.J)]
    if not current_implicit:
        rates.append(p.R / p.L)
    g_min = min(p.F_c, p.F_s)
    bristle_gain = p.sigma0 / g_min * (1.0 + p.sigma1 / p.J)
    return max(rates), bristle_gain


def _phi123(z: float) -> tuple:
    """(phi1, phi2, phi3)(z) = ((e^z - 1)/z, (e^z - 1 - z)/z^2, (e^z - 1 - z - z^2/2)/z^3).

    Taylor series for |z| < 0.5 (no cancellation), closed forms beyond.
    """
    if abs(z) < 0.5:
        p1 = p2 = p3 = 0.0
        zk = 1.0
        for k in range(20):   # phi_j(z) = sum_k z^k / (k + j)!
            p1 += zk / math.factorial(k + 1)
            p2 += zk / math.factorial(k + 2)
            p3 += zk / math.factorial(k + 3)
            zk *= z
        return p1, p2, p3
    ez = math.exp(z)
    return (ez - 1.0) / z, (ez - 1.0 - z) / (z * z), (ez - 1.0 - z - 0.5 * z * z) / (z * z * z)


def make_stepper(p: PlantParams, max_substep: float, integrator: int = DEFAULT_INTEGRATOR) -> "Stepper":
    """``step(x, u, T_load, h) -> x`` integrating the plant over ``h`` with inputs held: a
    :class:`Stepper` (see there)."""
    return Stepper(p, max_substep, integrator)


#: how a Stepper integrates (Stepper.kind)
_REDUCED, _RK4, _EXPONENTIAL = 0, 1, 2


class Stepper:
    """``step(x, u, T_load, h) -> x`` integrating the plant over ``h`` with inputs held.

    The right-hand side (:func:`derivatives`) is inlined with the parameters bound as
    attributes, copied to locals once per call; every inlined stage is checked against
    :func:`derivatives` at random states and parameters, to round-off, by
    tests/test_plant_stepper.py. Internal steps are no longer than ``max_substep``
    nor than ``STEP_RATE_PRODUCT / rate`` for the fastest local rate the method treats
    explicitly (:func:`rate_limits`, re-evaluated at every internal step from the
    velocity); the interval left is always split into equal parts.

    * ``integrator = 0`` (RK4): classical RK4 on all four states; the electrical pole
      R/L counts among the rates (internal step <= 0.5 L/R).
    * ``integrator = 1`` (exponential): Cox-Matthews ETDRK4 with the linear part
      ``-R/L i_a`` of the current equation integrated exactly (phi-functions) and the
      other states by the same stages, which for them are classical RK4. The
      electrical pole then bounds nothing; the back-emf loop (rate K_m K_b/(J R))
      does, as in the reduced model.
    With L = 0 (reduced model) both are classical RK4 on (theta, omega, z).

    Cost bound: one call takes at most :data:`MAX_SUBSTEPS` internal steps; a step that
    needs more raises :class:`SubstepLimitError` (naming the parameter behind the
    fastest rate) before it starts, so no parameter set makes a step run unbounded.

    :meth:`outputs` is :func:`outputs` for this stepper's parameters.

    The ``float`` annotations of locals change nothing in Python; with the declarations of
    ``plant_model.pxd`` they are the C doubles of this module's compiled twin
    (cosim/build.py), which computes the same operations: the class is a C extension type
    there and its internal methods are C calls.
    """

    def __init__(self, p: PlantParams, max_substep: float, integrator: int = DEFAULT_INTEGRATOR):
        self.p = p
        self.max_substep = max_substep
        self.R, self.L, self.K_m, self.K_b, self.J = p.R, p.L, p.K_m, p.K_b, p.J
        self.beta, self.s0, self.s1, self.s2 = p.beta, p.sigma0, p.sigma1, p.sigma2
        self.F_c, self.dF, self.v_s, self.inv_vs = p.F_c, p.F_s - p.F_c, p.v_s, 1.0 / p.v_s
        self.inv_J = 1.0 / p.J
        reduced = p.L == 0.0
        self.exponential = integrator == EXPONENTIAL and not reduced
        self.kind = _REDUCED if reduced else (_EXPONENTIAL if self.exponential else _RK4)
        base_rate, bristle_gain = rate_limits(p, electrical_exact=self.exponential)
        self.dt_max = min(max_substep, STEP_RATE_PRODUCT / base_rate)
        self.inv_gain = STEP_RATE_PRODUCT / bristle_gain
        self.lam = p.R / p.L if not reduced else 0.0
        self.inv_L = 1.0 / p.L if not reduced else 0.0
        self.Kb_L = p.K_b * self.inv_L
        self.KmJ = p.K_m * self.inv_J
        self.inv_R = 1.0 / p.R
        self.taken = 0                # internal steps taken in this call
        self.limit = MAX_SUBSTEPS + 1
        self.step_h = 0.0             # this call's communication step, for the message
        self.step_u = self.step_T = 0.0   # its inputs u and T_load, for the message
        self._cache = {}              # dt -> ETDRK4 coefficients
        self.c_dt = -1.0              # the dt of the coefficients below (none yet)
        self.cE = self.cE2 = self.cQ = self.cf1 = self.cf2 = self.cf3 = 0.0
        self.n_th = self.n_om = self.n_ia = self.n_z = 0.0      # the state run() left
        self.o_th = self.o_om = self.o_ia = self.o_Tf = 0.0     # the outputs output_values() left

    def __call__(self, x, u: float, T_load: float, h: float):
        th: float; om: float; ia: float; z: float
        th, om, ia, z = x
        self.run(th, om, ia, z, u, T_load, h)
        return self.n_th, self.n_om, self.n_ia, self.n_z

    def run(self, th: float, om: float, ia: float, z: float, u: float, T_load: float, h: float):
        """The step of :meth:`__call__` from the state ``(th, om, ia, z)``, which is left in
        ``(n_th, n_om, n_ia, n_z)``: the form the FMU's C per-step path (:func:`fast_advance`)
        calls without a Python object per value. Returns 0."""
        self.taken = 0
        self.step_h = h
        self.step_u = u
        self.step_T = T_load
        if self.kind == _EXPONENTIAL:
            return self._step_exponential(th, om, ia, z, u, T_load, h)
        if self.kind == _RK4:
            return self._step_rk4(th, om, ia, z, u, T_load, h)
        return self._step_reduced(th, om, z, u, T_load, h)

    def outputs(self, x, u: float):
        """:func:`outputs` ``(x, u, p)``: the same operations on this stepper's parameters."""
        th: float; om: float; ia: float; z: float
        th, om, ia, z = x
        self.output_values(th, om, ia, z, u)
        return self.o_th, self.o_om, self.o_ia, self.o_Tf

    def output_values(self, th: float, om: float, ia: float, z: float, u: float):
        """:meth:`outputs` of the state ``(th, om, ia, z)``, left in ``(o_th, o_om, o_ia, o_Tf)``
        (the C per-step path's form, see :meth:`run`). Returns 0."""
        r: float; g: float; zdot: float
        if self.kind == _REDUCED:
            ia = (u - self.K_b * om) / self.R
        r = om / self.v_s
        g = self.F_c + self.dF * math.exp(-r * r)
        zdot = om - self.s0 * abs(om) * z / g
        self.o_Tf = self.s0 * z + self.s1 * zdot + self.s2 * om
        self.o_th = th
        self.o_om = om
        self.o_ia = ia
        return 0

    def _n_substeps(self, om: float, remaining: float):
        """Equal internal steps left for ``remaining`` seconds at velocity ``om`` (counted;
        SubstepLimitError beyond MAX_SUBSTEPS in this call)."""
        rate_dt: float; d: float; n: float
        if om != 0.0:
            rate_dt = self.inv_gain / abs(om)
            d = self.dt_max if self.dt_max < rate_dt else rate_dt
        else:
            d = self.dt_max
        n = remaining / d - 1e-9 if d > 0.0 else math.inf
        self.taken += 1
        if not n + self.taken <= self.limit:      # taken + still needed > MAX_SUBSTEPS; also for inf/nan
            raise substep_limit_error(self.p, om, self.step_h, self.max_substep, self.exponential,
                                      (self.step_u, self.step_T))
        n = math.ceil(n)
        return n if n > 1.0 else 1.0

    def _coefficients(self, dt: float) -> None:
        """cE, cE2, cQ, cf1, cf2, cf3: ETDRK4's coefficients for the internal step ``dt``."""
        z: float; p1h: float; p1: float; p2: float; p3: float
        c = self._cache.get(dt)
        if c is None:
            z = -self.lam * dt
            p1h = _phi123(0.5 * z)[0]
            p1, p2, p3 = _phi123(z)
            c = (math.exp(z), math.exp(0.5 * z), 0.5 * dt * p1h, dt * (p1 - 3.0 * p2 + 4.0 * p3),
                 dt * 2.0 * (p2 - 2.0 * p3), dt * (4.0 * p3 - p2))
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[dt] = c
        self.cE, self.cE2, self.cQ, self.cf1, self.cf2, self.cf3 = c
        self.c_dt = dt

    def _step_reduced(self, th: float, om: float, z: float, u: float, T_load: float, h: float):
        dt: float; o: float; zz: float; r: float; g: float; half: float; sixth: float; remaining: float
        a0: float; a1: float; a3: float; b0: float; b1: float; b3: float; c0: float; c1: float; c3: float
        d0: float; d1: float; d3: float; n_left: float
        K_b: float; beta: float; s0: float; s1: float; s2: float; F_c: float; dF: float; inv_vs: float
        inv_J: float; KmJ: float; inv_R: float
        K_b, beta, s0, s1, s2 = self.K_b, self.beta, self.s0, self.s1, self.s2
        F_c, dF, inv_vs, inv_J, KmJ, inv_R = self.F_c, self.dF, self.inv_vs, self.inv_J, self.KmJ, self.inv_R
        exp = math.exp
        remaining = h
        while True:
            n_left = self._n_substeps(om, remaining)
            dt = remaining / n_left
            half = 0.5 * dt
            # stage 1
            o = om; zz = z
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            a3 = o - s0 * abs(o) * zz / g
            a1 = (KmJ * (u - K_b * o) * inv_R - (beta * o + T_load + s0 * zz + s1 * a3 + s2 * o) * inv_J)
            a0 = o
            # stage 2
            o = om + half * a1; zz = z + half * a3
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            b3 = o - s0 * abs(o) * zz / g
            b1 = (KmJ * (u - K_b * o) * inv_R - (beta * o + T_load + s0 * zz + s1 * b3 + s2 * o) * inv_J)
            b0 = o
            # stage 3
            o = om + half * b1; zz = z + half * b3
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            c3 = o - s0 * abs(o) * zz / g
            c1 = (KmJ * (u - K_b * o) * inv_R - (beta * o + T_load + s0 * zz + s1 * c3 + s2 * o) * inv_J)
            c0 = o
            # stage 4
            o = om + dt * c1; zz = z + dt * c3
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            d3 = o - s0 * abs(o) * zz / g
            d1 = (KmJ * (u - K_b * o) * inv_R - (beta * o + T_load + s0 * zz + s1 * d3 + s2 * o) * inv_J)
            d0 = o
            sixth = dt / 6.0
            th += sixth * (a0 + 2.0 * (b0 + c0) + d0)
            om += sixth * (a1 + 2.0 * (b1 + c1) + d1)
            z += sixth * (a3 + 2.0 * (b3 + c3) + d3)
            if n_left == 1.0:
                self.n_th = th
                self.n_om = om
                self.n_ia = 0.0
                self.n_z = z
                return 0
            remaining -= dt

    def _step_rk4(self, th: float, om: float, ia: float, z: float, u: float, T_load: float, h: float):
        dt: float; i: float; o: float; zz: float; r: float; g: float; half: float; sixth: float; remaining: float
        a0: float; a1: float; a2: float; a3: float; b0: float; b1: float; b2: float; b3: float
        c0: float; c1: float; c2: float; c3: float; d0: float; d1: float; d2: float; d3: float; n_left: float
        R: float; K_m: float; K_b: float; beta: float; s0: float; s1: float; s2: float; F_c: float; dF: float
        inv_vs: float; inv_J: float; inv_L: float
        R, K_m, K_b, beta, s0, s1, s2 = self.R, self.K_m, self.K_b, self.beta, self.s0, self.s1, self.s2
        F_c, dF, inv_vs, inv_J, inv_L = self.F_c, self.dF, self.inv_vs, self.inv_J, self.inv_L
        exp = math.exp
        remaining = h
        while True:
            n_left = self._n_substeps(om, remaining)
            dt = remaining / n_left
            half = 0.5 * dt
            o = om; i = ia; zz = z
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            a3 = o - s0 * abs(o) * zz / g
            a1 = (K_m * i - beta * o - T_load - s0 * zz - s1 * a3 - s2 * o) * inv_J
            a2 = (u - R * i - K_b * o) * inv_L
            a0 = o
            o = om + half * a1; i = ia + half * a2; zz = z + half * a3
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            b3 = o - s0 * abs(o) * zz / g
            b1 = (K_m * i - beta * o - T_load - s0 * zz - s1 * b3 - s2 * o) * inv_J
            b2 = (u - R * i - K_b * o) * inv_L
            b0 = o
            o = om + half * b1; i = ia + half * b2; zz = z + half * b3
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            c3 = o - s0 * abs(o) * zz / g
            c1 = (K_m * i - beta * o - T_load - s0 * zz - s1 * c3 - s2 * o) * inv_J
            c2 = (u - R * i - K_b * o) * inv_L
            c0 = o
            o = om + dt * c1; i = ia + dt * c2; zz = z + dt * c3
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            d3 = o - s0 * abs(o) * zz / g
            d1 = (K_m * i - beta * o - T_load - s0 * zz - s1 * d3 - s2 * o) * inv_J
            d2 = (u - R * i - K_b * o) * inv_L
            d0 = o
            sixth = dt / 6.0
            th += sixth * (a0 + 2.0 * (b0 + c0) + d0)
            om += sixth * (a1 + 2.0 * (b1 + c1) + d1)
            ia += sixth * (a2 + 2.0 * (b2 + c2) + d2)
            z += sixth * (a3 + 2.0 * (b3 + c3) + d3)
            if n_left == 1.0:
                self.n_th = th
                self.n_om = om
                self.n_ia = ia
                self.n_z = z
                return 0
            remaining -= dt

    def _step_exponential(self, th: float, om: float, ia: float, z: float, u: float, T_load: float, h: float):
        # ETDRK4 (Cox and Matthews 2002) with linear part -lam i_a on the current only:
        # N_i = (u - K_b omega) / L; the other components are classical RK4.
        dt: float
        E: float; E2: float; Q: float; f1: float; f2: float; f3: float; o: float; zz: float; r: float; g: float; half: float; sixth: float; remaining: float; u_L: float
        a1: float; a2: float; a3: float; b0: float; b1: float; b2: float; b3: float; c0: float
        c1: float; c2: float; c3: float; d1: float; d2: float; d3: float; i_a: float; i_b: float; i_c: float
        n_left: float
        K_m: float; beta: float; s0: float; s1: float; s2: float; F_c: float; dF: float; inv_vs: float
        inv_J: float; Kb_L: float
        K_m, beta, s0, s1, s2 = self.K_m, self.beta, self.s0, self.s1, self.s2
        F_c, dF, inv_vs, inv_J, Kb_L = self.F_c, self.dF, self.inv_vs, self.inv_J, self.Kb_L
        exp = math.exp
        remaining = h
        u_L = u * self.inv_L
        while True:
            n_left = self._n_substeps(om, remaining)
            dt = remaining / n_left
            half = 0.5 * dt
            if dt != self.c_dt:
                self._coefficients(dt)
            E, E2, Q, f1, f2, f3 = self.cE, self.cE2, self.cQ, self.cf1, self.cf2, self.cf3
            o = om; zz = z
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            a3 = o - s0 * abs(o) * zz / g
            a1 = (K_m * ia - beta * o - T_load - s0 * zz - s1 * a3 - s2 * o) * inv_J
            a2 = u_L - Kb_L * o
            o = om + half * a1; zz = z + half * a3
            i_a = E2 * ia + Q * a2
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            b3 = o - s0 * abs(o) * zz / g
            b1 = (K_m * i_a - beta * o - T_load - s0 * zz - s1 * b3 - s2 * o) * inv_J
            b2 = u_L - Kb_L * o
            b0 = o
            o = om + half * b1; zz = z + half * b3
            i_b = E2 * ia + Q * b2
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            c3 = o - s0 * abs(o) * zz / g
            c1 = (K_m * i_b - beta * o - T_load - s0 * zz - s1 * c3 - s2 * o) * inv_J
            c2 = u_L - Kb_L * o
            c0 = o
            o = om + dt * c1; zz = z + dt * c3
            i_c = E2 * i_a + Q * (2.0 * c2 - a2)
            r = o * inv_vs; g = F_c + dF * exp(-r * r)
            d3 = o - s0 * abs(o) * zz / g
            d1 = (K_m * i_c - beta * o - T_load - s0 * zz - s1 * d3 - s2 * o) * inv_J
            d2 = u_L - Kb_L * o
            sixth = dt / 6.0
            th += sixth * (om + 2.0 * (b0 + c0) + o)
            om += sixth * (a1 + 2.0 * (b1 + c1) + d1)
            ia = E * ia + f1 * a2 + f2 * (b2 + c2) + f3 * d2
            z += sixth * (a3 + 2.0 * (b3 + c3) + d3)
            if n_left == 1.0:
                self.n_th = th
                self.n_om = om
                self.n_ia = ia
                self.n_z = z
                return 0
            remaining -= dt


_STEPPERS: dict = {}


def advance(x: tuple, u: float, T_load: float, h: float, p: PlantParams,
            max_substep: float, integrator: int = DEFAULT_INTEGRATOR) -> tuple:
    """Integrate the plant over ``h`` seconds with ``u`` and ``T_load`` held constant.

    ``integrator`` 0 (RK4): classical RK4 on internal steps no longer than ``max_substep``
    nor than ``STEP_RATE_PRODUCT / rate`` for the fastest local rate of the model
    (:func:`rate_limits`, re-evaluated at every internal step from the velocity), so
    the integration stays stable and accurate for any parameter set and any
    communication step. ``integrator`` 1 (the FMU's default): exponential RK4 with the
    electrical pole exact, so the step is bounded by the mechanical and bristle rates
    only (see :func:`make_stepper`). Accuracy against a tight-tolerance Radau
    reference and cost per step for both, at communication steps of 0.1, 1 and 10 ms:
    ``benchmarks/results/perf.md`` (``tests/test_plant_reference.py`` keeps the
    position within 1e-6 rad, the velocity within 1e-5 rad/s). Velocity reversals
    make the right-hand side non-smooth (``|omega|``), which lowers the observed order
    to about 2 there.
    """
    key = (p, float(max_substep), int(integrator))
    step = _STEPPERS.get(key)
    if step is None:
        if len(_STEPPERS) > 256:
            _STEPPERS.clear()
        step = _STEPPERS[key] = make_stepper(p, max_substep, integrator)
    return step(x, u, T_load, h)


def outputs(x: tuple, u: float, p: PlantParams) -> tuple:
    """Plant outputs (theta, omega, i_a, T_friction) for state ``x`` and voltage ``u``.

    For the reduced model the current is the algebraic one, consistent with ``u``.
    (The friction of :func:`friction`, inlined: this runs once per communication step;
    tests/test_plant_stepper.py checks it against :func:`friction`.)
    """
    th, om, ia, z = x
    if p.L == 0.0:
        ia = (u - p.K_b * om) / p.R
    r = om / p.v_s
    g = p.F_c + (p.F_s - p.F_c) * math.exp(-r * r)
    zdot = om - p.sigma0 * abs(om) * z / g
    return th, om, ia, p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * om


def fast_outputs(model, inputs, state, outputs) -> int:
    """The DCMotor FMU's outputs on its C per-step path (``cosim/shim/fast_path.h``).

    ``model``: the FMU's :class:`Stepper`; ``inputs`` (u [V], T_load [N.m]), ``state``
    (theta [rad], omega [rad/s], i_a [A], z [m]) and ``outputs`` (theta, omega, i_a,
    T_friction [N.m]) are C arrays of doubles in the compiled twin (lists here, which is how
    the tests run it): ``outputs`` = :meth:`Stepper.outputs` ``(state, u)``. Returns 0.
    """
    st = model
    st.output_values(state[0], state[1], state[2], state[3], inputs[0])
    outputs[0] = st.o_th
    outputs[1] = st.o_om
    outputs[2] = st.o_ia
    outputs[3] = st.o_Tf
    return 0


def fast_advance(model, inputs, state, outputs, h) -> int:
    """The DCMotor FMU's step from ``t`` to ``t + h`` [s] on its C per-step path (arrays as in
    :func:`fast_outputs`): ``state`` = :meth:`Stepper.__call__` ``(state, u, T_load, h)``,
    then ``outputs`` from it. Returns 0; 1 when the new state is not finite, and raises what
    the stepper raises, in both cases with ``state`` and ``outputs`` unchanged, so that the
    FMU can replay the step on its Python path, which reports the failure."""
    st = model
    st.run(state[0], state[1], state[2], state[3], inputs[0], inputs[1], h)
    if not (math.isfinite(st.n_th) and math.isfinite(st.n_om) and math.isfinite(st.n_ia)
            and math.isfinite(st.n_z)):
        return 1
    st.output_values(st.n_th, st.n_om, st.n_ia, st.n_z, inputs[0])
    state[0] = st.n_th
    state[1] = st.n_om
    state[2] = st.n_ia
    state[3] = st.n_z
    outputs[0] = st.o_th
    outputs[1] = st.o_om
    outputs[2] = st.o_ia
    outputs[3] = st.o_Tf
    return 0
