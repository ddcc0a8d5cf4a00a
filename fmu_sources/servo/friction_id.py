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
* **Whitened band** (generalised least squares): the load is the equation error, and it is
  coloured (smooth, most of its power at the frequencies of the motion), so ordinary least
  squares in the motion's band takes its chance correlation with the regressors for
  friction. An ``AR_ORDER = 2`` model of the equation error ``r_k = y_k - x_k' c`` (``x`` the
  regressors through ``G``), ``r_k = a_1 r_{k-1} + a_2 r_{k-2} + w_k``, is fitted by its own
  recursive least squares (memory ``T_AR``, covariance ``AR_P0 I`` at the start, its trace
  kept <= ``AR_TRACE``), and ``y`` and the regressors pass through the prediction-error
  filter ``1 - a_1 q^-1 - a_2 q^-2``: the equation error becomes the innovation ``w``, close
  to white, and the weighted least squares of the whitened band is the maximum-likelihood
  estimate for that noise. A polynomial of order 2 annihilates a constant, a ramp or a
  sinusoid, the loads whose chance correlation the old low band could not average out.

Each band's update is weighted by the inverse of its own residual variance ``sigma_b^2``
(running mean of the squared prediction error over ``T_noise``): the band the load corrupts
least carries the most weight, case by case, and within a band the samples of a burst (the
edge of a load step) weigh less than the quiet ones. This is the maximum-likelihood
weighting of measurements of unknown, changing noise levels (its cost: a sudden change of
the friction itself looks like noise too, and is followed slowly). Exponential forgetting
over ``T_id``; the covariance ``P`` (N_COEF x N_COEF, symmetric) updated in its symmetric
form, its trace bounded by ``P_TRACE_FACTOR p_id`` and restarted if round-off takes it out of
the positive cone. Projection on LuGre's signs (``sigma_i >= 0``) in a box: ``0 <= c_c <=
coulomb_max``, ``0 <= c_v <= visc_max``, ``-c_v <= c_s <= 0``.

Both bands update only while ``|s|`` is below the gate ``g``, and not before ``gate_hold``
has passed since ``|s|`` was last above it: in the transient of a load step or at start-up
the residual carries the load's fast edge, which the high band would take for friction. The
gate starts at ``s_gate`` and widens e-fold per ``T_gate`` while the updates are blocked
(narrowing back to ``s_gate`` at the same rate while they run): a wrong estimate that makes
``|s|`` jump at every reversal, more often than ``gate_hold``, would otherwise shut out the
very data that correct it, forever. The AR model is fitted while ``|s|`` is below the gate
(the hold does not apply to it: its own memory is short).

What cannot be split: a load that is itself a function of the velocity and bristle state on
the orbit (a viscous-like load) is indistinguishable from friction by any estimator; the
estimate is then the model-consistent split.

Sampled-data contract (as the rest of :mod:`.control_laws`): :func:`identify` is a pure
function of the identification state at ``t`` and the values sampled at ``t``; it returns
the new state. The state is a dict of flat float lists (FMU state saves it as it is);
``id_g`` holds the per-step filter gains, set by :func:`step_gains` once ``h`` is known.

Reference: L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice Hall, 1999,
sections 7.6 (generalised least squares, noise-model prefilter) and 11.2 (recursive least
squares with forgetting).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: number of first-order high-pass stages of the high band
HP_ORDER = 3
#: number of coefficients: c_c, c_s, c_v (the friction part) and k_theta (a load in phase with theta)
N_COEF = 4
#: order of the autoregressive model of the equation error (the whitened band's prefilter)
AR_ORDER = 2
#: initial covariance of the AR model's coefficients (per coefficient)
AR_P0 = 100.0
#: the AR model's covariance trace is kept below this
AR_TRACE = 10.0
#: the covariance trace is kept below this multiple of ``p_id``
P_TRACE_FACTOR = 10.0
#: floor of a band's residual variance [(rad/s2)^2]: on exact or vanishing data (at rest) the
#: weight stays finite and a first tiny sample cannot throw the coefficients far
SIGMA2_FLOOR = 1e-8


@dataclass(frozen=True)
class FrictionIdConfig:
    """Parameters of the identification (see the module docstring; units there).

    ``tau_id`` [s] high-pass stage time constant of the high band, ``T_id`` [s] memory of the
    least squares, ``T_AR`` [s] memory of the AR model of the equation error (whitened band),
    ``T_noise`` [s] memory of each band's residual variance, ``p_id`` [-] initial covariance
    (per coefficient), ``s_gate`` [rad/s] adaptation gate on ``|s|`` (its narrowest),
    ``visc_max`` [1/s] upper bound of ``c_v``, ``gate_hold`` [s] how long the gate stays
    closed after ``|s|`` was last above it, ``coulomb_max`` [rad/s2] upper bound of ``c_c``,
    ``T_gate`` [s] the gate widens e-fold per ``T_gate`` while the updates are blocked.
    """

    tau_id: float = 0.015
    T_id: float = 20.0
    T_AR: float = 2.0
    T_noise: float = 0.5
    p_id: float = 30.0
    s_gate: float = 0.01
    visc_max: float = 20.0
    gate_hold: float = 0.2
    coulomb_max: float = 20.0
    T_gate: float = 2.0


def _identity(v: float, n: int = N_COEF) -> list:
    """Row-major n x n matrix ``v I``."""
    return [v if i == j else 0.0 for i in range(n) for j in range(n)]


def initial_state(cfg: FrictionIdConfig) -> dict:
    """All filters and histories at zero, coefficients zero, covariance ``p_id I``
    (row-major), the AR model zero with covariance ``AR_P0 I``, both residual variances unset
    (``-1``: the first prediction error sets them), gains unset until the first step is
    known, the gate open (``id_hold``: time left before it opens) at its narrowest
    (``id_gate = s_gate``).

    ``id_wh`` holds the last ``AR_ORDER`` values of each of the N_COEF + 1 channels through
    ``G`` (newest first), ``id_rh`` the last ``AR_ORDER`` equation errors, ``id_a`` / ``id_aP``
    the AR coefficients and their covariance."""
    n = N_COEF
    return {"id_lp": [0.0] * (2 * n), "id_hp": [0.0] * ((n + 1) * HP_ORDER),
            "id_wh": [0.0] * ((n + 1) * AR_ORDER), "id_rh": [0.0] * AR_ORDER, "id_a": [0.0] * AR_ORDER,
            "id_aP": _identity(AR_P0, AR_ORDER), "id_c": [0.0] * n, "id_P": _identity(cfg.p_id),
            "id_sig": [-1.0, -1.0], "id_g": [0.0] * 7, "id_hold": [0.0], "id_gate": [cfg.s_gate]}


def step_gains(cfg: FrictionIdConfig, h: float) -> list:
    """``[a_hp, lambda_AR, lambda, a_sig, h, widen, narrow]`` for a step ``h`` [s]: the high
    band's stage gain ``1 - exp(-h/tau_id)`` (poles exact for any step), the forgetting
    factors ``exp(-h/T_AR)`` of the AR model and ``exp(-h/T_id)`` of the coefficients, the
    variances' averaging gain ``1 - exp(-h/T_noise)``, the step itself (the gate's clock) and
    the gate's factors per step ``exp(h/T_gate)`` (blocked) and ``exp(-h/T_gate)``."""
    return [-math.expm1(-h / cfg.tau_id), math.exp(-h / cfg.T_AR), math.exp(-h / cfg.T_id),
            -math.expm1(-h / cfg.T_noise), h, math.exp(h / cfg.T_gate), math.exp(-h / cfg.T_gate)]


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


def ar_update(a: list, Pa: list, r_hist: list, r: float, lam: float) -> tuple:
    """One step of the AR model's recursive least squares, forgetting ``lam``: the equation
    error ``r`` predicted from the last ``AR_ORDER`` ones ``r_hist`` (newest first). With
    ``w = Pa r_hist`` and ``den = lam + r_hist' w``: ``a + w (r - r_hist' a) / den`` and
    ``(Pa - w w' / den) / lam``, its trace then kept <= ``AR_TRACE``."""
    m = AR_ORDER
    w = [0.0] * m
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += Pa[i * m + j] * r_hist[j]
        w[i] = acc
    den = lam
    for i in range(m):
        den += r_hist[i] * w[i]
    e = r
    for i in range(m):
        e -= a[i] * r_hist[i]
    a = [a[i] + w[i] * e / den for i in range(m)]
    Pa = [(Pa[i * m + j] - w[i] * w[j] / den) / lam for i in range(m) for j in range(m)]
    trace = 0.0
    for i in range(m):
        trace += Pa[i * m + i]
    if trace > AR_TRACE:
        Pa = [v * (AR_TRACE / trace) for v in Pa]
    return a, Pa


def identify(cfg: FrictionIdConfig, st: dict, a_obs: float, y: float, omega: float, zeta: float,
             theta: float, s: float) -> dict:
    """Identification state after the sample at ``t`` (pure; ``st`` is not changed).

    ``a_obs`` is the observer's stage gain of the step that ended at ``t`` (the regressors get
    the same two low-pass stages as the residual), ``y`` [rad/s2] the low-passed residual at
    ``t``, ``omega`` [rad/s], ``zeta`` [-] and ``theta`` [rad] the measured state, ``s``
    [rad/s] the sliding variable. Call it from the second sample on (after
    :func:`step_gains` has set the gains of the first step).
    """
    a_hp, lam_ar, lam, a_sig, h, widen, narrow = st["id_g"]
    n = N_COEF
    m = AR_ORDER
    lp = list(st["id_lp"])
    hp = list(st["id_hp"])
    wh = list(st["id_wh"])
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
    # the high band: HP_ORDER stages x - LP(x) at tau_id
    xh = [0.0] * (n + 1)
    for j in range(n + 1):
        v = x[j]
        for k in range(HP_ORDER):
            q = j * HP_ORDER + k
            hp[q] += a_hp * (v - hp[q])
            v = v - hp[q]
        xh[j] = v
    # the whitened band: the AR model of the equation error, then its prediction-error filter
    err = x[n]
    for i in range(n):
        err -= x[i] * c[i]
    gate = st["id_gate"][0]
    a, Pa = st["id_a"], st["id_aP"]
    r_hist = st["id_rh"]
    if abs(s) < gate:
        a, Pa = ar_update(a, Pa, r_hist, err, lam_ar)
    xw = [0.0] * (n + 1)
    for j in range(n + 1):
        v = x[j]
        for k in range(m):
            v -= a[k] * wh[j * m + k]
        xw[j] = v
        for k in range(m - 1, 0, -1):
            wh[j * m + k] = wh[j * m + k - 1]
        wh[j * m] = x[j]
    r_hist = [err] + list(r_hist[:m - 1])
    # the gate: closed while |s| >= gate and for gate_hold after; widens while it blocks
    hold = st["id_hold"][0]
    if abs(s) < gate:
        hold = hold - h
    else:
        hold = cfg.gate_hold
    open_ = hold <= 0.0 and abs(s) < gate
    gate = gate * (narrow if open_ else widen)
    if gate < cfg.s_gate:
        gate = cfg.s_gate
    P = st["id_P"]
    if open_:
        for b in range(2):
            band = xh if b == 0 else xw
            e = band[n]
            for i in range(n):
                e -= band[i] * c[i]
            s2 = e * e if sig[b] < 0.0 else sig[b] + a_sig * (e * e - sig[b])
            if s2 < SIGMA2_FLOOR:
                s2 = SIGMA2_FLOOR
            sig[b] = s2
            c, P = rls_update(c, P, band, e, s2)
        P = [v / lam for v in P]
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
        c = project(c, cfg.visc_max, cfg.coulomb_max)
    return {"id_lp": lp, "id_hp": hp, "id_wh": wh, "id_rh": r_hist, "id_a": list(a), "id_aP": list(Pa),
            "id_c": list(c), "id_P": list(P), "id_sig": sig, "id_g": st["id_g"], "id_hold": [hold],
            "id_gate": [gate]}


__all__ = ["HP_ORDER", "N_COEF", "AR_ORDER", "AR_P0", "AR_TRACE", "P_TRACE_FACTOR", "SIGMA2_FLOOR",
           "FrictionIdConfig", "initial_state", "step_gains", "friction_part", "project", "rls_update",
           "ar_update", "identify"]
