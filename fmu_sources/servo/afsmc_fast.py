"""The AFSMC's per-sample computation, specialised once per configuration (the FMU's hot path).

:class:`AfsmcKernel` ``(cfg).evaluate(state, theta_ref, omega_ref, alpha_ref, theta, omega)``
and ``.advance(state, sample, h)`` return exactly what the reference functions
:func:`~.control_laws.afsmc_evaluate` and :func:`~.control_laws.afsmc_advance` return for
the same arguments: the same dict keys, and every float equal to the last bit, because
every value is computed by the same floating-point operations in the same order
(tests/test_afsmc_fast.py checks it on random configurations and trajectories). It is
faster by doing per configuration what the reference does per call:

* the membership centres and widths as plain float tuples, one specialised loop per input
  instead of the general grid walk (:meth:`~.fuzzy.GaussianGrid.basis`), the first
  input's memberships taken as they are (the reference multiplies them by 1.0);
* the dot products ``theta^T xi`` and the odd part of the friction regressor fused with
  the weight update (no intermediate lists), the constant learning rates divided once;
* the observer's gain ``1 - exp(-h/tau)`` computed once per step size.

Options that are rare in a run (sigma-modification, projection, a grid with more than two
inputs) use the reference helpers themselves, so they stay exact too, and so does the
identified friction part (``estimator = 1``, :mod:`.friction_id`), which has no fuzzy
friction rules to specialise.
"""
from __future__ import annotations

import math
from typing import Mapping

from .control_laws import (ESTIMATOR_PAPER, LOAD_OBSERVER, AfsmcConfig, _check_finite, adapt_weights, adaptation_frozen,
                           afsmc_advance, afsmc_evaluate, observer_update)


def _memberships(xv: float, centres: tuple, width: float, exp=math.exp) -> list:
    """Normalised memberships of one input: the operations of GaussianGrid.basis."""
    logs = []
    for c in centres:
        r = (xv - c) / width
        logs.append(-0.5 * r * r)
    top = max(logs)
    mu = [exp(v - top) for v in logs]
    total = 0.0
    for m in mu:
        total += m
    return [m / total for m in mu]


class AfsmcKernel:
    """Fast, exact evaluate/advance of one :class:`AfsmcConfig` (see the module docstring)."""

    def __init__(self, cfg: AfsmcConfig):
        self.cfg = cfg
        self._parts_F = tuple((tuple(float(v) for v in c), float(w))
                              for c, w in zip(cfg.friction_grid.centres, cfg.friction_grid.widths))
        self._parts_L = tuple((tuple(float(v) for v in c), float(w))
                              for c, w in zip(cfg.load_grid.centres, cfg.load_grid.widths))
        # the fast path covers the shapes the FMUs build with the fuzzy friction rules (estimator 0):
        # friction (omega, zeta), load (q or theta); the identified friction part (estimator 1) has
        # no friction rules to specialise and runs the reference functions themselves
        self._fast = (cfg.adaptive and cfg.estimator == ESTIMATOR_PAPER and len(self._parts_F) == 2
                      and len(self._parts_L) == 1)
        self._eta_F = cfg.eta / cfg.friction_rate
        self._eta_L = cfg.eta / cfg.load_rate if cfg.load_rate > 0.0 else 0.0
        self._plain_update = cfg.theta_max <= 0.0
        self._observer = cfg.load_input == LOAD_OBSERVER
        self._two_stage = cfg.obs_order == 2
        self._gain_h = None
        self._gain = (0.0, 0.0)

    # ------------------------------------------------------------------ evaluate
    def evaluate(self, state: Mapping, theta_ref: float, omega_ref: float, alpha_ref: float,
                 theta: float, omega: float) -> dict:
        """:func:`afsmc_evaluate` (same result)."""
        cfg = self.cfg
        if not self._fast:
            return afsmc_evaluate(cfg, state, theta_ref, omega_ref, alpha_ref, theta, omega)
        zeta = state["zeta"]
        q1 = q = 0.0
        if state["has_prev"]:
            displacement = theta - state["theta_prev"]      # bristle_update, inlined
            if displacement != 0.0:
                sg = 1.0 if displacement > 0.0 else -1.0
                zeta = sg + (zeta - sg) * math.exp(-abs(displacement) / cfg.z_c)
            q1 = q = state["obs_p"] - state["obs_k"] * omega
            if self._two_stage:
                q = state["obs_m"] + state["obs_a"] * (q1 - state["obs_m"])
        lam = cfg.lam                                        # sliding_variables, inlined
        e = theta - theta_ref
        de = omega - omega_ref
        s = de + lam * e
        alpha_r = alpha_ref - lam * de
        (c_om, w_om), (c_z, w_z) = self._parts_F
        mu_om = _memberships(float(omega), c_om, w_om)
        mu_z = _memberships(float(zeta), c_z, w_z)
        xi_F = [a * m for a in mu_om for m in mu_z]
        (c_l, w_l), = self._parts_L
        xi_L = _memberships(float(q if self._observer else theta), c_l, w_l)
        f_F = 0.0
        for x, y in zip(state["theta_F"], xi_F):
            f_F += x * y
        f_L = 0.0
        for x, y in zip(state["theta_L"], xi_L):
            f_L += x * y
        f_hat = f_F + f_L
        phi = cfg.phi                                        # switching_function, inlined
        if phi > 0.0:
            sw = max(-1.0, min(1.0, s / phi))
        else:
            sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        u_unsat = (cfg.a * omega + f_hat + alpha_r - cfg.K_d * s - cfg.w * sw) / cfg.b
        u_max = cfg.u_max
        u = max(-u_max, min(u_max, u_unsat)) if u_max > 0.0 else u_unsat
        d = cfg.d
        sample = {"u": u, "s": s, "f_hat": f_hat, "T_friction_hat": f_F / d,
                  "T_load_hat": f_L / d, "u_unsat": u_unsat, "zeta": zeta, "theta": theta, "e": e,
                  "omega": omega, "q": q, "q1": q1, "f_F": f_F, "xi_F": xi_F, "xi_L": xi_L,
                  "y": 0.0, "y1": 0.0, "ident": None}
        isfinite = math.isfinite
        if not (isfinite(u) and isfinite(s) and isfinite(f_hat) and isfinite(u_unsat) and isfinite(zeta)
                and isfinite(e) and isfinite(f_F) and isfinite(f_L) and isfinite(theta) and isfinite(q)):
            _check_finite("AFSMC", {k: v for k, v in sample.items() if isinstance(v, float)})
        return sample

    # ------------------------------------------------------------------ advance
    def advance(self, state: Mapping, sample: Mapping, h: float) -> dict:
        """:func:`afsmc_advance` (same result)."""
        cfg = self.cfg
        if not self._fast:
            return afsmc_advance(cfg, state, sample, h)
        new = dict(state)
        new["zeta"] = sample["zeta"]
        new["theta_prev"] = sample["theta"]
        new["has_prev"] = 1.0
        if self._observer:
            if h != self._gain_h:
                alpha = -math.expm1(-h / cfg.tau_obs)
                self._gain, self._gain_h = (alpha, alpha / h), h
            alpha, k = self._gain
            q1 = sample["q1"]
            new["obs_p"] = (q1 + alpha * (cfg.b * sample["u"] - cfg.a * sample["omega"] - sample["f_F"]
                                          - q1) + k * sample["omega"])
            new["obs_k"] = k
            new["obs_m"], new["obs_a"] = sample["q"], alpha
        s = sample["s"]
        frozen = adaptation_frozen(s, cfg.b, sample["u_unsat"], cfg.u_max)
        xi_F = sample["xi_F"]
        if not self._plain_update:
            if cfg.friction_odd:
                xi_F = cfg.friction_grid.odd_list(xi_F)
            new["theta_F"] = adapt_weights(state["theta_F"], xi_F, s, h, self._eta_F, cfg.sigma_mod,
                                           cfg.theta_max, frozen)
            if cfg.load_rate > 0.0:
                new["theta_L"] = adapt_weights(state["theta_L"], sample["xi_L"], s, h, self._eta_L,
                                               cfg.sigma_mod, cfg.theta_max, frozen)
            return new
        # adapt_weights without projection, exact for held s and xi: theta e^(-sigma h) - k r with
        # k = (1 - e^(-sigma h))/sigma (s/eta) for sigma_mod > 0, else theta - h (s/eta) r
        sig = cfg.sigma_mod
        theta_F, theta_L = state["theta_F"], state["theta_L"]
        if sig > 0.0:
            decay = math.exp(-sig * h)
            gain = (1.0 - decay) / sig
            theta_F = [w * decay for w in theta_F]
            if cfg.load_rate > 0.0:
                theta_L = [w * decay for w in theta_L]
        else:
            gain = h
        k = gain * (0.0 if frozen else s / self._eta_F)
        if cfg.friction_odd:       # r = the odd part 0.5 (xi - reversed(xi)), as GaussianGrid.odd_list
            new["theta_F"] = [w - k * (0.5 * (a - b)) for w, a, b in zip(theta_F, xi_F, reversed(xi_F))]
        else:
            new["theta_F"] = [w - k * r for w, r in zip(theta_F, xi_F)]
        if cfg.load_rate > 0.0:
            k = gain * (0.0 if frozen else s / self._eta_L)
            new["theta_L"] = [w - k * r for w, r in zip(theta_L, sample["xi_L"])]
        return new


__all__ = ["AfsmcKernel", "observer_update"]
