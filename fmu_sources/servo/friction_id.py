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
regressors pass through the same ``G``. Two bands separate friction from load:

* **High band** (``c_c``, ``c_s``): ``y`` (less the viscous estimate's share) and the
  regressors are high-passed by
  ``HP_ORDER = 3`` first-order stages of time constant ``tau_id`` (corner about 10 Hz at
  15 ms). Friction changes at every velocity reversal within a few presliding
  displacements ``z_c``, so it has content there; a load whose spectrum lies below the corner
  (sines of a few Hz, ramps, offsets; the paper's 1 Hz sine passes with gain 1e-3) does not.
  Recursive least squares with exponential forgetting (memory ``T_id``), the covariance
  ``[P00, P01, P11]`` updated in its symmetric form, its trace bounded by ``10 p_id``,
  ``c_c >= 0`` (projection).
* **Low band** (``c_v``): ``omega`` is too smooth to be seen above the corner, so the viscous
  coefficient is fitted to what the high-band terms leave of ``y``, with the *reference*
  velocity as regressor (the measured one responds to the load in closed loop and would be
  correlated with it): both high-passed once at ``tau_visc`` (drops constant loads), scalar
  RLS with memory ``T_visc``, ``0 <= c_v <= visc_max``. It is unbiased for every load that is
  uncorrelated with ``omega_ref`` over the memory, the paper's ``10 sin(2 pi t)`` against
  ``omega_ref ~ cos(2 pi t)`` included.

Both updates run only while ``|s| < s_gate``: in the transient of a load step or at start-up
the residual carries the load's fast edge, which the high band would take for friction.

What cannot be split: a load that is itself a function of the state on the orbit, with content
above the corner or in phase with ``omega_ref`` (a viscous-like load), is indistinguishable
from friction by any estimator; the estimate is then the model-consistent split.

Sampled-data contract (as the rest of :mod:`.control_laws`): :func:`identify` is a pure
function of the identification state at ``t`` and the values sampled at ``t``; it returns
the new state and ``(c_c, c_s, c_v)``. The state is a dict of flat float lists (FMU state
saves it as it is); :func:`advance_gains` stores the per-step filter gains once ``h`` is known.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: number of first-order high-pass stages of the high band
HP_ORDER = 3
#: the covariance trace of the high band is kept below this multiple of ``p_id``
P_TRACE_FACTOR = 10.0
#: initial variance of the viscous coefficient, as a fraction of ``p_id`` (its cap is 10 x that)
PV_FRACTION = 0.1


@dataclass(frozen=True)
class FrictionIdConfig:
    """Parameters of the identification (see the module docstring; units there).

    ``tau_id`` [s] high-pass stage time constant, ``T_id`` [s] memory of the high band,
    ``tau_visc`` [s] high-pass of the low band, ``T_visc`` [s] its memory, ``p_id`` [-]
    initial covariance (per coefficient), ``s_gate`` [rad/s] adaptation gate on ``|s|``,
    ``visc_max`` [1/s] upper bound of ``c_v``.
    """

    tau_id: float = 0.015
    T_id: float = 2.0
    tau_visc: float = 0.5
    T_visc: float = 10.0
    p_id: float = 100.0
    s_gate: float = 0.01
    visc_max: float = 20.0


def initial_state(cfg: FrictionIdConfig) -> dict:
    """All filters at zero, coefficients zero, covariance ``p_id I`` (high band) and
    ``PV_FRACTION p_id`` (low band); gains unset until the first step is known."""
    return {"id_lp": [0.0] * 6, "id_hp": [0.0] * (4 * HP_ORDER), "id_lf": [0.0, 0.0],
            "id_c": [0.0, 0.0, 0.0], "id_P": [cfg.p_id, 0.0, cfg.p_id], "id_Pv": [PV_FRACTION * cfg.p_id],
            "id_g": [0.0, 0.0, 0.0, 0.0]}


def step_gains(cfg: FrictionIdConfig, h: float) -> list:
    """``[a_hp, a_lf, lambda_hp, lambda_lf]`` for a step ``h`` [s]: high-pass stage gains
    ``1 - exp(-h/tau)`` (poles exact for any step) and forgetting factors ``exp(-h/T)``."""
    return [-math.expm1(-h / cfg.tau_id), -math.expm1(-h / cfg.tau_visc),
            math.exp(-h / cfg.T_id), math.exp(-h / cfg.T_visc)]


def friction_part(c: list, omega: float, zeta: float) -> float:
    """f_F = c_c zeta + c_s |omega| zeta + c_v omega [rad/s2]."""
    return c[0] * zeta + c[1] * abs(omega) * zeta + c[2] * omega


def identify(cfg: FrictionIdConfig, st: dict, a_obs: float, y: float, omega: float, zeta: float,
             omega_ref: float, s: float) -> dict:
    """Identification state after the sample at ``t`` (pure; ``st`` is not changed).

    ``a_obs`` is the observer's stage gain of the step that ended at ``t`` (the regressors get
    the same two low-pass stages as the residual), ``y`` [rad/s2] the low-passed residual at
    ``t``, ``omega`` [rad/s] and ``zeta`` [-] the measured state, ``omega_ref`` [rad/s] the
    reference velocity, ``s`` [rad/s] the sliding variable. Call it from the second sample on
    (after :func:`step_gains` has set the gains of the first step).
    """
    a_hp, a_lf, lam_h, lam_v = st["id_g"]
    lp = list(st["id_lp"])
    hp = list(st["id_hp"])
    lf = list(st["id_lf"])
    c_c, c_s, c_v = st["id_c"]
    P = st["id_P"]
    Pv = st["id_Pv"][0]
    # the regressors zeta, |omega| zeta and the instrument omega_ref through G (two stages)
    r = (zeta, abs(omega) * zeta, omega_ref)
    g = [0.0, 0.0, 0.0]
    for i in range(3):
        lp[2 * i] += a_obs * (r[i] - lp[2 * i])
        lp[2 * i + 1] += a_obs * (lp[2 * i] - lp[2 * i + 1])
        g[i] = lp[2 * i + 1]
    # high band: HP_ORDER stages x - LP(x) on both regressors, the instrument and y; the viscous
    # term's own high-band part (c_v times the instrument's) is taken out of y
    x = [g[0], g[1], g[2], y]
    for j in range(4):
        v = x[j]
        for k in range(HP_ORDER):
            n = j * HP_ORDER + k
            hp[n] += a_hp * (v - hp[n])
            v = v - hp[n]
        x[j] = v
    p1, p2, p3, yh = x
    yh -= c_v * p3
    gate = abs(s) < cfg.s_gate
    if gate:
        e = yh - p1 * c_c - p2 * c_s
        P00, P01, P11 = P
        v0 = P00 * p1 + P01 * p2          # P phi (P symmetric)
        v1 = P01 * p1 + P11 * p2
        den = lam_h + p1 * v0 + p2 * v1
        c_c += v0 * e / den
        c_s += v1 * e / den
        # P <- (P - P phi phi^T P / den) / lambda, in the symmetric form (stays positive definite)
        P = [(P00 - v0 * v0 / den) / lam_h, (P01 - v0 * v1 / den) / lam_h, (P11 - v1 * v1 / den) / lam_h]
        trace = P[0] + P[2]
        limit = P_TRACE_FACTOR * cfg.p_id
        if trace > limit:
            P = [v * (limit / trace) for v in P]
        if not (P[0] > 0.0 and P[2] > 0.0 and P[0] * P[2] - P[1] * P[1] > 0.0):
            P = [cfg.p_id, 0.0, cfg.p_id]      # round-off took it out of the positive cone: restart
        if c_c < 0.0:
            c_c = 0.0
    # low band: the viscous coefficient from the remainder, omega_ref as regressor
    rem = y - (g[0] * c_c + g[1] * c_s)
    lf[0] += a_lf * (rem - lf[0])
    rem_h = rem - lf[0]
    lf[1] += a_lf * (g[2] - lf[1])
    w_h = g[2] - lf[1]
    if gate:
        e = rem_h - w_h * c_v
        k = Pv * w_h / (lam_v + w_h * Pv * w_h)
        c_v += k * e
        Pv = min((Pv - k * w_h * Pv) / lam_v, 10.0 * PV_FRACTION * cfg.p_id)
        c_v = max(0.0, min(cfg.visc_max, c_v))
    return {"id_lp": lp, "id_hp": hp, "id_lf": lf, "id_c": [c_c, c_s, c_v], "id_P": list(P), "id_Pv": [Pv],
            "id_g": st["id_g"]}


__all__ = ["HP_ORDER", "P_TRACE_FACTOR", "PV_FRACTION", "FrictionIdConfig", "initial_state", "step_gains",
           "friction_part", "identify"]
