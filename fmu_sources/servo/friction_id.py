"""Identification of the AFSMC's friction part from the residual of the reduced model (no FMI).

Units: rad, rad/s, rad/s2 (the reduced model's accelerations), s. The friction part is the
LuGre law written with the controller's normalised bristle state ``zeta`` in [-1, 1]
(:func:`~.control_laws.bristle_update`), linear in three coefficients::

    f_F = c_c zeta + c_s |omega| zeta + c_v omega                         [rad/s2] (= d T_friction)

LuGre (docs/design.md section 2) with ``zeta = sigma0 z / g``, ``dz/dt = omega - |omega| zeta``
gives ``T = g zeta - sigma1 |omega| zeta + (sigma1 + sigma2) omega`` exactly where the Stribeck
level ``g`` is constant, so ``c_c = d g`` (Coulomb), ``c_s = -d sigma1`` and ``c_v = d (sigma1 +
sigma2)`` (viscous). A fuzzy system of (omega, zeta) with free consequents cannot be used here:
on a periodic orbit it represents a load at the reference's frequency exactly (measured: 99.999 %
of the paper's load lies in the span of the 7 x 5 rules), so no data can split it from friction.

The measurement is the residual of the reduced model ``r = b u - a omega - domega/dt = f_F +
f_L`` (``f_L = c T_load``), low-passed by the two stages of the load observer (``y = G r``,
computed without differentiating omega, as :func:`~.control_laws.observer_update`); the
regressors pass through the same ``G``. A fourth regressor, the position ``theta``, stands for
a load in phase with the position (a spring, the paper's ``10 sin(2 pi t) = 200 theta_ref``):
its coefficient ``k_theta`` belongs to the load, so such a load is not taken for friction.

One recursive least squares estimates ``c = (c_c, c_s, c_v, k_theta)`` from two bands of the
same equation, each a scalar measurement per sample:

* **High band**: ``y`` and the regressors high-passed by ``HP_ORDER = 3`` first-order stages
  of ``tau_id`` (corner about 10 Hz at 15 ms). Friction changes at every velocity reversal
  within a few presliding displacements ``z_c``; a load of a few Hz barely passes.
* **Low band**: ``y`` and the regressors high-passed once at ``tau_low`` (drops constant
  loads and the slow part of ramps). Here a load is large, but where it is no function of
  the state it is uncorrelated with the regressors and averages out over the memory.

Each band's update is weighted by the inverse of its own residual variance ``sigma_b^2``
(running mean of the squared prediction error over ``T_noise``): the band the load corrupts
least carries the most weight, case by case (the paper's reversals in the high band; a
smooth orbit under a load in the same band as the motion in the low band), and within a band
the samples of a burst (the edge of a load step) weigh less than the quiet ones. This is the
maximum-likelihood weighting of measurements of unknown, changing noise levels (its cost: a
sudden change of the friction itself looks like noise too, and is followed slowly). Exponential
forgetting over ``T_id``; the covariance ``P`` (N_COEF x N_COEF, symmetric) updated in its
symmetric form, its trace bounded by ``P_TRACE_FACTOR p_id`` and restarted if round-off takes
it out of the positive cone. Projection on LuGre's signs (``sigma_i >= 0``) in a box:
``0 <= c_c <= coulomb_max``, ``0 <= c_v <= visc_max``, ``-c_v <= c_s <= 0``.

Both updates run only while ``|s| < s_gate``, and not before ``gate_hold`` has passed since
``|s|`` was last above it: in the transient of a load step or at start-up the residual carries
the load's fast edge, which the high band would take for friction, and the high band's own
response to that edge lasts a few ``HP_ORDER tau_id`` after ``s`` is back.

What cannot be split: a load that is itself a function of the velocity and bristle state on
the orbit (a viscous-like load) is indistinguishable from friction by any estimator; the
estimate is then the model-consistent split.

Sampled-data contract (as the rest of :mod:`.control_laws`): :func:`identify` is a pure
function of the identification state at ``t`` and the values sampled at ``t``; it returns
the new state. The state is a dict of flat float lists (FMU state saves it as it is);
``id_g`` holds the per-step filter gains, set by :func:`step_gains` once ``h`` is known.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: number of first-order high-pass stages of the high band
HP_ORDER = 3
#: number of coefficients: c_c, c_s, c_v (the friction part) and k_theta (a load in phase with theta)
N_COEF = 4
#: the covariance trace is kept below this multiple of ``p_id``
P_TRACE_FACTOR = 10.0
#: floor of a band's residual variance [(rad/s2)^2]: on exact or vanishing data (at rest) the
#: weight stays finite and a first tiny sample cannot throw the coefficients far
SIGMA2_FLOOR = 1e-8


@dataclass(frozen=True)
class FrictionIdConfig:
    """Parameters of the identification (see the module docstring; units there).

    ``tau_id`` [s] high-pass stage time constant of the high band, ``T_id`` [s] memory of the
    least squares, ``tau_low`` [s] high-pass of the low band, ``T_noise`` [s] memory of each
    band's residual variance, ``p_id`` [-] initial covariance (per coefficient), ``s_gate``
    [rad/s] adaptation gate on ``|s|``, ``visc_max`` [1/s] upper bound of ``c_v``,
    ``gate_hold`` [s] how long the gate stays closed after ``|s|`` was last above ``s_gate``,
    ``coulomb_max`` [rad/s2] upper bound of ``c_c``.
    """

    tau_id: float = 0.015
    T_id: float = 20.0
    tau_low: float = 0.2
    T_noise: float = 0.5
    p_id: float = 30.0
    s_gate: float = 0.01
    visc_max: float = 20.0
    gate_hold: float = 0.2
    coulomb_max: float = 20.0


def _identity(v: float) -> list:
    """Row-major N_COEF x N_COEF matrix ``v I``."""
    return [v if i == j else 0.0 for i in range(N_COEF) for j in range(N_COEF)]


def initial_state(cfg: FrictionIdConfig) -> dict:
    """All filters at zero, coefficients zero, covariance ``p_id I`` (row-major), both
    residual variances unset (``-1``: the first prediction error sets them), gains unset until
    the first step is known, the gate open (``id_hold``: time left before it opens)."""
    n = N_COEF
    return {"id_lp": [0.0] * (2 * n), "id_hp": [0.0] * ((n + 1) * HP_ORDER), "id_lf": [0.0] * (n + 1),
            "id_c": [0.0] * n, "id_P": _identity(cfg.p_id), "id_sig": [-1.0, -1.0],
            "id_g": [0.0, 0.0, 0.0, 0.0, 0.0], "id_hold": [0.0]}


def step_gains(cfg: FrictionIdConfig, h: float) -> list:
    """``[a_hp, a_lo, lambda, a_sig, h]`` for a step ``h`` [s]: the bands' high-pass stage
    gains ``1 - exp(-h/tau)`` (poles exact for any step), the forgetting factor
    ``exp(-h/T_id)``, the variances' averaging gain ``1 - exp(-h/T_noise)`` and the step
    itself (the gate's clock)."""
    return [-math.expm1(-h / cfg.tau_id), -math.expm1(-h / cfg.tau_low),
            math.exp(-h / cfg.T_id), -math.expm1(-h / cfg.T_noise), h]


def friction_part(c: list, omega: float, zeta: float) -> float:
    """f_F = c_c zeta + c_s |omega| zeta + c_v omega [rad/s2]."""
    return c[0] * zeta + c[1] * abs(omega) * zeta + c[2] * omega


def project(c: list, visc_max: float, coulomb_max: float) -> list:
    """LuGre's signs in a box: ``0 <= c_c <= coulomb_max``, ``0 <= c_v <= visc_max``,
    ``-c_v <= c_s <= 0`` (``sigma_0, sigma_1, sigma_2 >= 0``); ``k_theta`` free (load)."""
    c_v = max(0.0, min(visc_max, c[2]))
    return [max(0.0, min(coulomb_max, c[0])), max(-c_v, min(0.0, c[1])), c_v, c[3]]


def rls_update(c: list, P: list, phi: list, e: float, sigma2: float) -> tuple:
    """One weighted least-squares measurement ``phi' c + e`` of variance ``sigma2``:
    ``v = P phi``, ``den = sigma2 + phi' v``, returns ``c + v e / den`` and ``P - v v' / den``
    (the symmetric form; ``P`` row-major and symmetric, ``phi`` may be longer than N_COEF)."""
    n = N_COEF
    v = [0.0] * n
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i * n + j] * phi[j]
        v[i] = acc
    den = sigma2
    for i in range(n):
        den += phi[i] * v[i]
    g = e / den
    c = [c[i] + v[i] * g for i in range(n)]
    P = [P[i * n + j] - v[i] * v[j] / den for i in range(n) for j in range(n)]
    return c, P


def bound_and_project(cfg: FrictionIdConfig, c: list, P: list) -> tuple:
    """The end of an update: the covariance's trace kept <= ``P_TRACE_FACTOR p_id`` (scaled
    down as a whole), ``P`` restarted at ``p_id I`` where round-off took a diagonal entry out
    of the positive cone, and the coefficients projected (:func:`project`)."""
    n = N_COEF
    trace = 0.0
    for i in range(n):
        trace += P[i * n + i]
    limit = P_TRACE_FACTOR * cfg.p_id
    if trace > limit:
        P = [v * (limit / trace) for v in P]
    for i in range(n):
        if not P[i * n + i] > 0.0:      # round-off took it out of the positive cone: restart
            P = _identity(cfg.p_id)
            break
    return project(c, cfg.visc_max, cfg.coulomb_max), P


def identify(cfg: FrictionIdConfig, st: dict, a_obs: float, y: float, omega: float, zeta: float,
             theta: float, s: float) -> dict:
    """Identification state after the sample at ``t`` (pure; ``st`` is not changed).

    ``a_obs`` is the observer's stage gain of the step that ended at ``t`` (the regressors get
    the same two low-pass stages as the residual), ``y`` [rad/s2] the low-passed residual at
    ``t``, ``omega`` [rad/s], ``zeta`` [-] and ``theta`` [rad] the measured state, ``s``
    [rad/s] the sliding variable. Call it from the second sample on (after
    :func:`step_gains` has set the gains of the first step).
    """
    a_hp, a_lo, lam, a_sig, h = st["id_g"]
    n = N_COEF
    lp = list(st["id_lp"])
    hp = list(st["id_hp"])
    lf = list(st["id_lf"])
    sig = list(st["id_sig"])
    c = st["id_c"]
    # the regressors zeta, |omega| zeta, omega, theta through G (two stages), then y
    r = (zeta, abs(omega) * zeta, omega, theta)
    x = [0.0] * (n + 1)
    for i in range(n):
        lp[2 * i] += a_obs * (r[i] - lp[2 * i])
        lp[2 * i + 1] += a_obs * (lp[2 * i] - lp[2 * i + 1])
        x[i] = lp[2 * i + 1]
    x[n] = y
    # the two bands: HP_ORDER stages x - LP(x) at tau_id, one stage at tau_low
    xh = [0.0] * (n + 1)
    xl = [0.0] * (n + 1)
    for j in range(n + 1):
        v = x[j]
        for k in range(HP_ORDER):
            m = j * HP_ORDER + k
            hp[m] += a_hp * (v - hp[m])
            v = v - hp[m]
        xh[j] = v
        lf[j] += a_lo * (x[j] - lf[j])
        xl[j] = x[j] - lf[j]
    hold = st["id_hold"][0]
    if abs(s) < cfg.s_gate:
        hold = hold - h
    else:
        hold = cfg.gate_hold
    P = st["id_P"]
    if hold <= 0.0 and abs(s) < cfg.s_gate:
        for b in range(2):
            band = xh if b == 0 else xl
            e = band[n]
            for i in range(n):
                e -= band[i] * c[i]
            s2 = e * e if sig[b] < 0.0 else sig[b] + a_sig * (e * e - sig[b])
            if s2 < SIGMA2_FLOOR:
                s2 = SIGMA2_FLOOR
            sig[b] = s2
            c, P = rls_update(c, P, band, e, s2)
        c, P = bound_and_project(cfg, c, [v / lam for v in P])
    return {"id_lp": lp, "id_hp": hp, "id_lf": lf, "id_c": list(c), "id_P": list(P), "id_sig": sig,
            "id_g": st["id_g"], "id_hold": [hold]}


__all__ = ["HP_ORDER", "N_COEF", "P_TRACE_FACTOR", "SIGMA2_FLOOR", "FrictionIdConfig", "initial_state",
           "step_gains", "friction_part", "project", "rls_update", "bound_and_project", "identify"]
