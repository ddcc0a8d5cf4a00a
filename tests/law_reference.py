"""The AFSMC law written out from docs/design.md section 3 for the tests (not the product's code).

Memberships come from the config's grids through ``GaussianGrid.__call__`` (the plain numpy
form of eq. 1-4, itself checked by hand in test_fuzzy.py), never the fast ``basis`` that the
controller runs, so these expectations hold for any choice of memberships.
"""
from __future__ import annotations

import math

import numpy as np


def afsmc_expected(cfg, state, inputs):
    """u, s, f_hat, the estimates, zeta and the regressors of one sample of the AFSMC.

    ``state`` holds theta_F, theta_L, zeta, theta_prev, has_prev and the load observer's
    obs_p, obs_k (q = obs_p - obs_k omega once there is a previous sample); ``inputs`` is
    (theta_ref, omega_ref, alpha_ref, theta, omega).
    """
    th_r, om_r, al_r, th, om = inputs
    d = th - state["theta_prev"]
    zeta = state["zeta"]
    if state["has_prev"] and d != 0.0:   # exact bristle law over the measured displacement
        sg = math.copysign(1.0, d)
        zeta = sg + (zeta - sg) * math.exp(-abs(d) / cfg.z_c)
    e, de = th - th_r, om - om_r
    s = de + cfg.lam * e
    xi_F = cfg.friction_grid((om, zeta))
    q1 = state["obs_p"] - state["obs_k"] * om if state["has_prev"] else 0.0
    q = q1
    if state["has_prev"] and cfg.obs_order == 2:   # second first-order stage
        q = state["obs_m"] + state["obs_a"] * (q1 - state["obs_m"])
    xi_L = cfg.load_grid((q if cfg.load_input == 1 else th,))
    f_F = float(np.dot(state["theta_F"], xi_F))
    f_L = float(np.dot(state["theta_L"], xi_L))
    sw = (s > 0) - (s < 0)                  # sgn(s), or the boundary layer sat(s / phi)
    if cfg.phi > 0.0:
        sw = min(1.0, max(-1.0, s / cfg.phi))
    u = (cfg.a * om + f_F + f_L + (al_r - cfg.lam * de) - cfg.K_d * s - cfg.w * sw) / cfg.b
    return dict(u=u, s=s, f_hat=f_F + f_L, T_friction_hat=f_F / cfg.d, T_load_hat=f_L / cfg.d, zeta=zeta,
                xi_F=xi_F, xi_L=xi_L, q=q, q1=q1, f_F=f_F, omega=om)


def afsmc_weights_after(cfg, state, sample, h):
    """(theta_F, theta_L) at t + h of dtheta/dt = -(1/eta_i) s xi - sigma_mod theta for held s and xi:
    theta e^(-sigma h) - (1 - e^(-sigma h))/sigma (s xi / eta_i), which is theta - (h/eta_i) s xi at
    sigma_mod = 0. The friction rules on the odd part of xi_F (odd consequents) with
    eta_F = eta / friction_rate, the load rules with eta_L = eta / load_rate (unchanged for
    load_rate = 0); no projection or saturation."""
    s, sig = sample["s"], cfg.sigma_mod
    decay = math.exp(-sig * h)
    gain = (1.0 - decay) / sig if sig > 0.0 else h     # integral of e^(-sigma tau) over the step
    xi_F = np.asarray(sample["xi_F"])
    odd = 0.5 * (xi_F - xi_F[::-1])
    theta_F = np.asarray(state["theta_F"]) * decay - (gain * cfg.friction_rate / cfg.eta) * s * odd
    theta_L = np.asarray(state["theta_L"])
    if cfg.load_rate > 0.0:
        theta_L = theta_L * decay - (gain * cfg.load_rate / cfg.eta) * s * np.asarray(sample["xi_L"])
    return theta_F, theta_L


def observer_after(cfg, sample, u, h):
    """(p, k, m, a) of the load observer after a step. First stage q1(t+h) = p - k omega(t+h): the
    filter tau dq1/dt + q1 = b u - a omega - f_F - domega/dt with its pole exact for the step,
    q1(t+h) = q1 + alpha (b u - a omega - f_F - (omega(t+h) - omega)/h - q1), alpha = 1 - exp(-h/tau);
    second stage q(t+h) = m + a (q1(t+h) - m) with m = q(t), a = alpha."""
    alpha = 1.0 - math.exp(-h / cfg.tau_obs)
    q1, om = sample["q1"], sample["omega"]
    k = alpha / h
    return q1 + alpha * (cfg.b * u - cfg.a * om - sample["f_F"] - q1) + k * om, k, sample["q"], alpha
