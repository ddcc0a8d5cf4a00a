"""Control laws of the servo controllers as plain functions (no FMI).

Units: angles [rad], velocities [rad/s], accelerations [rad/s2], voltage [V], torques
[N.m], time [s]. Reduced model (docs/design.md section 2, paper eq. 7-8)::

    dtheta/dt = omega,   domega/dt = -a omega + b u - f,   f = c T_load + d T_friction

Sliding-mode controller (docs/design.md section 3, paper eq. 12-21 corrected)::

    e = theta - theta_ref,   de = omega - omega_ref
    s = de + lambda e                                             [rad/s]
    alpha_r = alpha_ref - lambda de                               [rad/s2]
    u = ( a omega + f_hat + alpha_r - K_d s - w sw(s) ) / b       [V]

with ``sw(s) = sgn(s)`` (paper) or ``sat(s / phi)`` (boundary layer ``phi > 0``). Then
``ds/dt = -K_d s - w sw(s) + (f_hat - f)``. The AFSMC takes ``f_hat = theta^T xi`` (fuzzy
basis expansion, eq. 1-4) and adapts ``theta`` by eq. 28 corrected,
``dtheta/dt = -(1/eta) s xi``, which makes ``V = (s^2 + eta |theta - theta*|^2)/2``
(eq. 22) non-increasing up to the approximation error; classical SMC takes ``f_hat = 0``.

The AFSMC's compensation is split into a friction part and a load part (see
:func:`afsmc_evaluate` and docs/controller_design.md)::

    f_hat = f_F + f_L,   f_L = theta_L^T xi_L(y)
    T_friction_hat = f_F / d,   T_load_hat = f_L / d                      (c = d = 1/J)

With ``estimator = ESTIMATOR_IDENTIFIED`` (the FMU's default) the friction part is the LuGre
law ``f_F = c_c zeta + c_s |omega| zeta + c_v omega`` whose coefficients
:mod:`.friction_id` identifies from the residual of the reduced model (the observer's two
stages applied to ``b u - a omega - domega/dt``, carried as ``id_p``/``id_m`` like the
observer's ``obs_p``/``obs_m``); with ``ESTIMATOR_PAPER`` it is the fuzzy system
``f_F = theta_F^T xi_F(omega, zeta)`` adapted by the paper's law from ``s``.

``zeta`` in [-1, 1] is a normalised bristle (presliding) state driven by the measured
shaft displacement, the rate-independent LuGre/Dahl bristle law at constant Stribeck
level::

    dzeta/dtheta = (1 - sgn(dtheta) zeta) / z_c      (z_c: presliding displacement [rad])

The input ``y`` of the load rules is, by default (``load_input = 1``), ``q``: the load
acceleration seen by an observer of the reduced model, the residual of the equation of
motion after the friction part, low-pass filtered by ``obs_order`` (1 or 2, default 2)
first-order stages of time constant ``tau_obs``::

    tau_obs dq1/dt + q1 = b u - a omega - f_F - domega/dt,   tau_obs dq/dt + q = q1   [rad/s2]

(``q = q1`` for ``obs_order = 1``), computed without differentiating omega (see
:func:`observer_update`); the second stage filters the noise that a measured velocity
passes into ``q`` (with 0.01 rad/s of noise, lumped nrmse 0.25 -> 0.08 on the paper case;
docs/controller_design.md). The load rules' consequents start at their centres (the
identity map ``f_L = q`` up to the fuzzy interpolation), so the load part follows any
load, whatever its shape, from the first samples on; they adapt by the same law with the
learning rate ``eta / load_rate`` (``load_rate = 0``, the default, keeps the identity).
With ``load_input = 0`` the load rules take the shaft angle ``theta`` and start at zero
(the earlier design, exact only where the load is a function of position).

PID (:func:`pid_evaluate`): ``u = u_ff + K_p e_p + I + D`` with ``e_p = theta_ref - theta``,
``D`` the low-pass filtered derivative action on the measured velocity error and ``I`` an
integrator with back-calculation anti-windup.

Sampled-data semantics shared by all laws: ``*_evaluate(config, state, inputs)`` is a pure
function of the state at the sampling instant ``t`` and the inputs sampled at ``t``; it
returns a *sample* (a dict of floats and lists of floats) holding the outputs, held over
``[t, t + h)``, and what the state update needs. ``*_advance(config, state, sample, h)``
returns the state at ``t + h``, integrating the state equations exactly for inputs held
at their sampled values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .friction_id import FrictionIdConfig, friction_part, identify
from .friction_id import initial_state as friction_id_initial_state
from .friction_id import step_gains
from .fuzzy import GaussianGrid


# ------------------------------------------------------------------ common pieces
def sliding_variables(theta_ref: float, omega_ref: float, alpha_ref: float, theta: float,
                      omega: float, lam: float) -> tuple:
    """(e, de, s, alpha_r): tracking errors, sliding variable and reference acceleration.

    e = theta - theta_ref [rad], de = omega - omega_ref [rad/s],
    s = de + lambda e [rad/s] (eq. 14), alpha_r = alpha_ref - lambda de [rad/s2] (eq. 16-19).
    """
    e = theta - theta_ref
    de = omega - omega_ref
    return e, de, de + lam * e, alpha_ref - lam * de


def switching_function(s: float, phi: float) -> float:
    """sgn(s) for ``phi == 0`` (paper), else the boundary layer sat(s / phi) [-]."""
    if phi > 0.0:
        return max(-1.0, min(1.0, s / phi))
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


def sliding_mode_voltage(omega: float, s: float, alpha_r: float, f_hat: float, a: float,
                         b: float, K_d: float, w: float, phi: float) -> float:
    """Eq. 21 (reaching law ds/dt = -K_d s - w sw(s)): u = (a omega + f_hat + alpha_r - K_d s - w sw(s)) / b [V]."""
    return (a * omega + f_hat + alpha_r - K_d * s - w * switching_function(s, phi)) / b


def saturate(u: float, u_max: float) -> float:
    """u clipped to [-u_max, u_max]; ``u_max == 0`` means no limit."""
    if u_max > 0.0:
        return max(-u_max, min(u_max, u))
    return u


def adapt_weights(weights: Sequence[float], regressor: np.ndarray, s: float, h: float,
                  eta: float, sigma_mod: float = 0.0, theta_max: float = 0.0,
                  frozen: bool = False) -> list:
    """Weights at t + h from the adaptive law with s and the regressor held over the step.

    dtheta/dt = -(1/eta) s xi - sigma_mod theta (eq. 28 corrected, plus the optional
    sigma-modification), integrated exactly for constant ``s`` and ``xi``::

        sigma_mod == 0:  theta(t+h) = theta(t) - (h/eta) s xi
        sigma_mod >  0:  theta(t+h) = theta(t) e^(-sigma h) - (1 - e^(-sigma h))/sigma (s xi / eta)

    ``frozen`` drops the gradient term (anti-windup of the adaptation while the voltage is
    saturated in the direction the update would push). ``theta_max > 0`` projects every
    weight onto [-theta_max, theta_max] afterwards (box projection; for a normalised basis
    it bounds the fuzzy output by theta_max). Returns a list of floats.
    """
    # plain Python on lists (the same elementwise operations as the numpy form:
    # th * decay - k * regressor, th - k * regressor, clip), bit for bit
    if isinstance(weights, np.ndarray):
        weights = weights.tolist()
    if isinstance(regressor, np.ndarray):
        regressor = regressor.tolist()
    g = 0.0 if frozen else s / eta
    if sigma_mod > 0.0:
        decay = math.exp(-sigma_mod * h)
        k = ((1.0 - decay) / sigma_mod) * g
        th = [float(w) * decay - k * r for w, r in zip(weights, regressor)]
    else:
        k = h * g
        th = [float(w) - k * r for w, r in zip(weights, regressor)]
    if theta_max > 0.0:
        lo = -theta_max
        th = [lo if w < lo else (theta_max if w > theta_max else w) for w in th]
    return th


def bristle_update(zeta: float, displacement: float, z_c: float) -> float:
    """Normalised bristle state after a monotone shaft displacement [rad].

    Exact solution of dzeta/dtheta = (1 - sgn(dtheta) zeta) / z_c over ``displacement``:
    ``zeta + = sgn + (zeta - sgn) exp(-|displacement| / z_c)``, ``sgn = sgn(displacement)``.
    It maps [-1, 1] into itself. With ``z_c = g / sigma0`` it is the LuGre bristle
    deflection normalised by its steady state, ``zeta = sigma0 z / g``.
    """
    if displacement == 0.0:
        return zeta
    sg = 1.0 if displacement > 0.0 else -1.0
    return sg + (zeta - sg) * math.exp(-abs(displacement) / z_c)


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    """sum_i a_i b_i in plain Python (lists of a few dozen floats: faster than numpy)."""
    total = 0.0
    for x, y in zip(a, b):
        total += x * y
    return float(total)


def _check_finite(name: str, values: Mapping[str, float]) -> None:
    bad = {k: v for k, v in values.items() if not math.isfinite(v)}
    if bad:
        raise FloatingPointError(f"{name}: non-finite value(s) {bad}")


# ------------------------------------------------------------------------ AFSMC
LOAD_POSITION = 0  #: load rules on the shaft angle theta (earlier design)
LOAD_OBSERVER = 1  #: load rules on the observed load acceleration q (default)
ESTIMATOR_PAPER = 0       #: friction rules of (omega, zeta) adapted by the paper's law from s alone
ESTIMATOR_IDENTIFIED = 1  #: LuGre-structured friction identified from the residual (default)


def observer_update(q: float, omega: float, u: float, f_F: float, a: float, b: float,
                    h: float, tau: float) -> tuple:
    """One sample of the load observer's first stage, split around the next velocity sample.

    The observer is the first-order low-pass filter, with its pole exact for the sample
    time ``h`` (``alpha = 1 - exp(-h/tau)``), of the residual of the reduced model::

        q(t+h) = q + alpha (b u - a omega - f_F - (omega(t+h) - omega)/h - q)    [rad/s2]

    ``u`` [V], ``f_F`` [rad/s2] held over the step, ``omega`` [rad/s] sampled at t. The next
    velocity is not known yet, so this returns ``(p, k)`` with ``q(t+h) = p - k omega(t+h)``:
    ``k = alpha / h`` [1/s], ``p = q + alpha (b u - a omega - f_F - q) + k omega``.
    """
    alpha = -math.expm1(-h / tau)
    k = alpha / h
    return q + alpha * (b * u - a * omega - f_F - q) + k * omega, k


@dataclass(frozen=True)
class AfsmcConfig:
    """Parameters of the adaptive fuzzy sliding-mode controller (units as in the module doc).

    ``friction_grid`` has the inputs (omega [rad/s], zeta [-]); ``load_grid`` the input
    q [rad/s2] (``load_input = LOAD_OBSERVER``) or theta [rad] (``LOAD_POSITION``).
    ``friction_odd`` constrains the friction rule consequents to be odd
    (friction(-omega, -zeta) = -friction(omega, zeta)). ``friction_rate`` scales the
    adaptation gain of the friction rules: their learning rate is eta_F = eta / friction_rate
    (the paper's eta_i of eq. 22 may differ per rule; 1 gives the paper's uniform eta).
    ``tau_obs`` [s] is the time constant of each of the load observer's ``obs_order``
    stages and ``load_rate`` the adaptation
    gain of the load rules relative to ``1/eta`` (0: consequents fixed). Set
    ``adaptive = False`` and ``f_hat`` stays 0 (classical SMC). ``estimator`` chooses the
    friction part: ``ESTIMATOR_PAPER`` (the fuzzy friction rules, adapted by the paper's law
    from ``s``) or ``ESTIMATOR_IDENTIFIED`` (:mod:`.friction_id`, configured by
    ``friction_id``; the friction rules are then not used).
    """

    K_d: float
    w: float
    lam: float
    eta: float
    a: float
    b: float
    d: float
    friction_grid: GaussianGrid
    load_grid: GaussianGrid
    z_c: float
    friction_odd: bool = True
    friction_rate: float = 1.0
    load_input: int = LOAD_OBSERVER
    tau_obs: float = 0.0045
    obs_order: int = 2
    load_rate: float = 0.0
    phi: float = 0.0
    sigma_mod: float = 0.0
    theta_max: float = 0.0
    u_max: float = 0.0
    adaptive: bool = True
    estimator: int = ESTIMATOR_PAPER
    friction_id: FrictionIdConfig = FrictionIdConfig()


def afsmc_initial_state(cfg: AfsmcConfig, zeta0: float = 0.0) -> dict:
    """State at rest: bristle state ``zeta0``, no previous sample, zero friction consequents,
    load consequents at their rule centres (observer input: the identity map) or zero
    (position input); observer output q = 0 at the first sample."""
    if cfg.adaptive and cfg.load_input == LOAD_OBSERVER:
        theta_L = [float(c) for c in cfg.load_grid.centres[0]]
    else:
        theta_L = [0.0] * cfg.load_grid.size
    state = {"theta_F": [0.0] * cfg.friction_grid.size, "theta_L": theta_L,
             "zeta": float(zeta0), "theta_prev": 0.0, "has_prev": 0.0, "obs_p": 0.0, "obs_k": 0.0,
             "obs_m": 0.0, "obs_a": 0.0}
    if cfg.adaptive and cfg.estimator == ESTIMATOR_IDENTIFIED:
        state.update(friction_id_initial_state(cfg.friction_id), id_p=0.0, id_m=0.0)
    return state


def afsmc_evaluate(cfg: AfsmcConfig, state: Mapping, theta_ref: float, omega_ref: float,
                   alpha_ref: float, theta: float, omega: float) -> dict:
    """Sample of the AFSMC at one instant (pure function of state and inputs).

    Returns a dict with the outputs ``u`` [V], ``s`` [rad/s], ``f_hat`` [rad/s2],
    ``T_friction_hat``, ``T_load_hat`` [N.m], and ``u_unsat`` [V], ``zeta`` [-],
    ``theta`` [rad], ``omega`` [rad/s], the observer output ``q`` and its first stage ``q1``
    [rad/s2], the friction part ``f_F`` [rad/s2], the regressors ``xi_F``, ``xi_L`` (lists)
    and ``e`` [rad].
    """
    zeta = state["zeta"]
    identified = cfg.adaptive and cfg.estimator == ESTIMATOR_IDENTIFIED
    q1 = q = y1 = y = 0.0
    if state["has_prev"]:
        zeta = bristle_update(zeta, theta - state["theta_prev"], cfg.z_c)
        q1 = q = state["obs_p"] - state["obs_k"] * omega
        if cfg.obs_order == 2:  # second stage, pole exact for the last step: m + alpha (q1 - m)
            q = state["obs_m"] + state["obs_a"] * (q1 - state["obs_m"])
        if identified:      # the residual itself, through the same stages (no f_F subtracted)
            y1 = y = state["id_p"] - state["obs_k"] * omega
            if cfg.obs_order == 2:
                y = state["id_m"] + state["obs_a"] * (y1 - state["id_m"])
    e, de, s, alpha_r = sliding_variables(theta_ref, omega_ref, alpha_ref, theta, omega, cfg.lam)
    ident = None
    if cfg.adaptive:
        if identified:
            xi_F = []
            if state["has_prev"]:
                ident = identify(cfg.friction_id, state, state["obs_a"], y, omega, zeta, theta, s)
            f_F = friction_part(ident["id_c"] if ident else state["id_c"], omega, zeta)
        else:
            xi_F = cfg.friction_grid.basis((omega, zeta))
            f_F = _dot(state["theta_F"], xi_F)
        xi_L = cfg.load_grid.basis((q if cfg.load_input == LOAD_OBSERVER else theta,))
        f_L = _dot(state["theta_L"], xi_L)
    else:
        xi_F = []
        xi_L = []
        f_F = f_L = 0.0
    f_hat = f_F + f_L
    u_unsat = sliding_mode_voltage(omega, s, alpha_r, f_hat, cfg.a, cfg.b, cfg.K_d, cfg.w, cfg.phi)
    u = saturate(u_unsat, cfg.u_max)
    sample = {"u": u, "s": s, "f_hat": f_hat, "T_friction_hat": f_F / cfg.d,
              "T_load_hat": f_L / cfg.d, "u_unsat": u_unsat, "zeta": zeta, "theta": theta, "e": e,
              "omega": omega, "q": q, "q1": q1, "f_F": f_F, "xi_F": xi_F, "xi_L": xi_L,
              "y": y, "y1": y1, "ident": ident}
    isfinite = math.isfinite
    if not (isfinite(u) and isfinite(s) and isfinite(f_hat) and isfinite(u_unsat) and isfinite(zeta)
            and isfinite(e) and isfinite(f_F) and isfinite(f_L) and isfinite(theta) and isfinite(q)
            and isfinite(y)):
        _check_finite("AFSMC", {k: v for k, v in sample.items() if isinstance(v, float)})
    return sample


def adaptation_frozen(s: float, b: float, u_unsat: float, u_max: float) -> bool:
    """Anti-windup of the adaptation: True when u is saturated and the update would push further.

    The gradient step changes f_hat by -(h/eta) s |xi|^2, hence u by -(h/eta) s |xi|^2 / b:
    it is dropped when that has the sign of the saturation (u_unsat beyond +u_max and
    -s/b > 0, or beyond -u_max and -s/b < 0).
    """
    if u_max <= 0.0 or abs(u_unsat) <= u_max:
        return False
    push = -s / b
    return push * u_unsat > 0.0


def afsmc_advance(cfg: AfsmcConfig, state: Mapping, sample: Mapping, h: float) -> dict:
    """State at t + h: adaptive law over the step with ``s`` and ``xi`` held (exact), bristle
    state at t, load observer (:func:`observer_update`) with the applied (saturated) ``u``."""
    new = dict(state)
    new["zeta"] = sample["zeta"]
    new["theta_prev"] = sample["theta"]
    new["has_prev"] = 1.0
    if not cfg.adaptive:
        return new
    identified = cfg.estimator == ESTIMATOR_IDENTIFIED
    if cfg.load_input == LOAD_OBSERVER:
        new["obs_p"], new["obs_k"] = observer_update(sample["q1"], sample["omega"], sample["u"], sample["f_F"],
                                                     cfg.a, cfg.b, h, cfg.tau_obs)
        new["obs_m"], new["obs_a"] = sample["q"], -math.expm1(-h / cfg.tau_obs)
    if identified:
        # the residual's stages: observer_update without f_F (its gains are the observer's, set
        # above unless the load rules take theta); then the identification's new state
        new["id_p"], k = observer_update(sample["y1"], sample["omega"], sample["u"], 0.0,
                                         cfg.a, cfg.b, h, cfg.tau_obs)
        new["id_m"] = sample["y"]
        if cfg.load_input != LOAD_OBSERVER:
            new["obs_k"], new["obs_a"] = k, -math.expm1(-h / cfg.tau_obs)
        if sample["ident"] is not None:
            new.update(sample["ident"])
        new["id_g"] = step_gains(cfg.friction_id, h)
    frozen = adaptation_frozen(sample["s"], cfg.b, sample["u_unsat"], cfg.u_max)
    if not identified:
        xi_F = sample["xi_F"]
        if cfg.friction_odd:
            xi_F = cfg.friction_grid.odd_list(xi_F)
        new["theta_F"] = adapt_weights(state["theta_F"], xi_F, sample["s"], h, cfg.eta / cfg.friction_rate,
                                       cfg.sigma_mod, cfg.theta_max, frozen)
    if cfg.load_rate > 0.0:
        new["theta_L"] = adapt_weights(state["theta_L"], sample["xi_L"], sample["s"], h,
                                       cfg.eta / cfg.load_rate, cfg.sigma_mod, cfg.theta_max, frozen)
    return new


def lyapunov(s: float, weights: Sequence[float], ideal: Sequence[float], eta) -> float:
    """V = (s^2 + sum_i eta_i (theta_i - theta*_i)^2) / 2 (eq. 22) [rad2/s2].

    ``eta`` is a scalar or one learning rate per weight.
    """
    dth = np.asarray(weights, dtype=float) - np.asarray(ideal, dtype=float)
    return 0.5 * (s * s + float(np.sum(np.asarray(eta, dtype=float) * dth * dth)))


# -------------------------------------------------------------------------- PID
@dataclass(frozen=True)
class PidConfig:
    """PID position controller: gains K_p [V/rad], K_i [V/(rad.s)], K_der [V.s/rad],
    derivative filter T_f [s], anti-windup tracking time T_t [s], limit u_max [V] (0: none),
    reference feedforward gain k_ff [-] with the model a [1/s], b [rad/(V.s2)]."""

    K_p: float
    K_i: float
    K_der: float
    T_f: float
    T_t: float
    u_max: float
    k_ff: float
    a: float
    b: float


def pid_tuning(a: float, b: float, omega_0: float, N: float) -> dict:
    """Gains placing the three closed-loop poles of b/(s(s+a)) under PID at -omega_0.

    With P and I on the position error and D on the velocity (unfiltered), the closed-loop
    characteristic polynomial is s^3 + (a + b K_der) s^2 + b K_p s + b K_i; matching
    (s + omega_0)^3 gives K_der = (3 omega_0 - a) / b [V.s/rad], K_p = 3 omega_0^2 / b [V/rad],
    K_i = omega_0^3 / b [V/(rad.s)]. The derivative filter is T_f = 1 / (N omega_0) [s] and the
    anti-windup tracking time T_t = sqrt(T_i T_d) = sqrt(K_der / K_i) [s] (Astrom and Hagglund).
    """
    K_der = (3.0 * omega_0 - a) / b
    K_p = 3.0 * omega_0 ** 2 / b
    K_i = omega_0 ** 3 / b
    return {"K_p": K_p, "K_i": K_i, "K_der": K_der, "T_f": 1.0 / (N * omega_0),
            "T_t": math.sqrt(K_der / K_i)}


def pid_initial_state() -> dict:
    """Integrator and derivative filter at zero, no previous sample."""
    return {"I": 0.0, "D": 0.0, "h_last": 0.0, "has_prev": 0.0}


def pid_evaluate(cfg: PidConfig, state: Mapping, theta_ref: float, omega_ref: float,
                 alpha_ref: float, theta: float, omega: float) -> dict:
    """Sample of the PID at one instant (pure function of state and inputs).

    e_p = theta_ref - theta, de_p = omega_ref - omega, and::

        D   = (T_f D_prev + h_last K_der de_p) / (T_f + h_last)    (backward-Euler low-pass
              of K_der de_p with time constant T_f; D = K_der de_p at the first sample)
        u_ff = k_ff (alpha_ref + a omega_ref) / b                  (model-based feedforward)
        u   = sat(u_ff + K_p e_p + I + D, u_max)

    Returns ``u``, ``u_unsat``, ``D``, ``e_p`` and the interface outputs ``s`` (the sliding
    variable with lambda = K_p / K_der, reported for comparison), ``f_hat``, ``T_*_hat`` = 0.
    """
    e_p = theta_ref - theta
    de_p = omega_ref - omega
    target = cfg.K_der * de_p
    if state["has_prev"] and state["h_last"] > 0.0:
        D = (cfg.T_f * state["D"] + state["h_last"] * target) / (cfg.T_f + state["h_last"])
    else:
        D = target
    u_ff = cfg.k_ff * (alpha_ref + cfg.a * omega_ref) / cfg.b
    u_unsat = u_ff + cfg.K_p * e_p + state["I"] + D
    u = saturate(u_unsat, cfg.u_max)
    lam = cfg.K_p / cfg.K_der if cfg.K_der > 0.0 else 0.0
    s = -(de_p + lam * e_p)
    sample = {"u": u, "u_unsat": u_unsat, "D": D, "e_p": e_p, "s": s,
              "f_hat": 0.0, "T_friction_hat": 0.0, "T_load_hat": 0.0}
    isfinite = math.isfinite
    if not (isfinite(u) and isfinite(u_unsat) and isfinite(D) and isfinite(e_p) and isfinite(s)):
        _check_finite("PID", sample)
    return sample


def pid_advance(cfg: PidConfig, state: Mapping, sample: Mapping, h: float) -> dict:
    """State at t + h: I += h (K_i e_p + (u - u_unsat) / T_t) (exact for held values; the
    back-calculation gain h / T_t is capped at 1), derivative filter state D."""
    aw = min(1.0, h / cfg.T_t) * (sample["u"] - sample["u_unsat"])
    return {"I": state["I"] + h * cfg.K_i * sample["e_p"] + aw, "D": sample["D"],
            "h_last": float(h), "has_prev": 1.0}
