#!/usr/bin/env python3
"""Design study of the controllers: the measurements behind docs/controller_design.md.

Runs the paper scenario (docs/design.md section 4) in-process, with the plain plant functions
(``plant_model.advance``) and the control-law functions (no FMI), at a 1 ms sample time,
and prints (and writes as JSON with ``--out``) the measures of docs/design.md section 5 over
t >= 2 s for:

1. ``bounds``: least-squares bounds on the periodic orbit (t >= 2 s of a default AFSMC run)
   of each fuzzy structure (true torque fitted by the basis; no estimator can do better
   with that structure): friction by xi(omega), friction by the odd xi(omega, zeta), load
   by xi(theta);
2. ``afsmc``: adaptive runs of candidate structures (friction basis, odd constraint,
   friction learning-rate ratio, presliding displacement z_c);
3. ``smc``: the bound of |f| = |c T_load + d T_friction| and SMC runs for several switching gains;
4. ``pid``: the default tuning's loop margins (ZOH-discretised full plant, 1 ms) and runs.

Usage: ``python benchmarks/controller_design.py [--out results.json] [--quick] [--stop-time S]``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmu_sources.servo import control_laws as cl  # noqa: E402
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, F_BOUND_MEASURED, PID_N,  # noqa: E402
                                                     PID_OMEGA_0, PID_PARAMETERS, SMC_PARAMETERS,
                                                     afsmc_config, defaults_of, pid_config)
from fmu_sources.servo.fuzzy import GaussianGrid  # noqa: E402
from fmu_sources.servo.plant_model import RK4, PlantParams, advance, outputs  # noqa: E402

P = PlantParams()
A, B, C, D = P.reduced_coefficients()
W = 2.0 * math.pi
H = 1e-3
WINDOW = 2.0


def reference(t):
    return 0.05 * math.sin(W * t), 0.05 * W * math.cos(W * t), -0.05 * W * W * math.sin(W * t)


def simulate(kind, cfg, t_end=10.0, h=H):
    """Closed loop, controller sampled at t and held; rows (t, theta, theta_ref, u, T_f, T_L, T_f_hat, T_L_hat, omega, zeta)."""
    if kind == "pid":
        evaluate, adv, state = cl.pid_evaluate, cl.pid_advance, cl.pid_initial_state()
    else:
        evaluate, adv, state = cl.afsmc_evaluate, cl.afsmc_advance, cl.afsmc_initial_state(cfg)
    x = (0.0, 0.0, 0.0, 0.0)
    n = int(round(t_end / h))
    rows = np.zeros((n + 1, 10))
    for k in range(n + 1):
        t = k * h
        th, om, _, t_f = outputs(x, 0.0, P)
        r = reference(t)
        smp = evaluate(cfg, state, r[0], r[1], r[2], th, om)
        t_l = 10.0 * math.sin(W * t)
        rows[k] = (t, th, r[0], smp["u"], t_f, t_l, smp["T_friction_hat"], smp["T_load_hat"], om,
                   smp.get("zeta", 0.0))
        if k < n:
            state = adv(cfg, state, smp, h)
            x = advance(x, smp["u"], t_l, h, P, 2.5e-5, RK4)
    return rows


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v))))


def measures(rows, window=WINDOW):
    m = rows[:, 0] >= window - 1e-9
    r = rows[m]
    err = r[:, 1] - r[:, 2]
    est, true = r[:, 6] + r[:, 7], r[:, 4] + r[:, 5]
    return {"rms_tracking_error": _rms(err), "max_tracking_error": float(np.max(np.abs(err))),
            "control_tv_per_s": float(np.sum(np.abs(np.diff(r[:, 3])))) / (r[-1, 0] - window),
            "friction_nrmse": _rms(r[:, 6] - r[:, 4]) / _rms(r[:, 4]),
            "load_nrmse": _rms(r[:, 7] - r[:, 5]) / _rms(r[:, 5]),
            "lumped_nrmse": _rms(est - true) / _rms(true),
            "max_abs_f": float(np.max(np.abs(C * r[:, 5] + D * r[:, 4])))}


def ls_nrmse(X, y):
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return _rms(X @ coef - y) / _rms(y)


def bounds(rows, cfg):
    """Least-squares bounds of the fuzzy structures on the recorded orbit (t >= 2 s)."""
    r = rows[rows[:, 0] >= WINDOW]
    theta, t_f, t_l, omega, zeta = r[:, 1], r[:, 4], r[:, 5], r[:, 8], r[:, 9]
    g_om = GaussianGrid.uniform([cfg.friction_grid.centres[0][[0, -1]]], [len(cfg.friction_grid.centres[0])], 0.8)
    X_om = np.array([g_om((o,)) for o in omega])
    X_oz = np.array([cfg.friction_grid.odd_part(cfg.friction_grid((o, z))) for o, z in zip(omega, zeta)])
    X_th = np.array([cfg.load_grid((t,)) for t in theta])
    return {"friction_by_omega": ls_nrmse(X_om, t_f), "friction_by_omega_zeta_odd": ls_nrmse(X_oz, t_f),
            "load_by_theta": ls_nrmse(X_th, t_l)}


def pid_margins(gains, h=H, p=P):
    """Phase margin [deg], crossover [rad/s], gain margin [dB] and max sensitivity of the sampled PID loop."""
    import scipy.signal as sig

    A_ = np.array([[0, 1, 0], [0, -p.beta / p.J, p.K_m / p.J], [0, -p.K_b / p.L, -p.R / p.L]])
    B_ = np.array([[0], [0], [1 / p.L]])
    Ad, Bd, *_ = sig.cont2discrete((A_, B_, np.eye(3), np.zeros((3, 1))), h, "zoh")
    w = np.logspace(-1, math.log10(math.pi / h * 0.999), 4000)
    loop = []
    for z in np.exp(1j * w * h):
        g = np.linalg.solve(z * np.eye(3) - Ad, Bd).ravel()
        c_theta = gains["K_p"] + gains["K_i"] * h / (z - 1)
        c_omega = h * gains["K_der"] / (gains["T_f"] + h - gains["T_f"] / z)
        loop.append(c_theta * g[0] + c_omega * g[1])
    loop = np.array(loop)
    mag, ph = np.abs(loop), np.degrees(np.unwrap(np.angle(loop)))
    ic = np.where(np.diff(np.sign(mag - 1.0)))[0][-1]
    pm = (180.0 + ph[ic] + 180.0) % 360.0 - 180.0
    ip = np.where(np.diff(np.sign(ph + 180.0)))[0]
    gm = float(-20 * np.log10(mag[ip[-1]])) if len(ip) else math.inf
    return {"crossover_rad_s": float(w[ic]), "phase_margin_deg": float(pm), "gain_margin_db": gm,
            "max_sensitivity": float(np.max(1.0 / np.abs(1.0 + loop)))}


def _job(job):
    name, kind, cfg, t_end = job
    rows = simulate(kind, cfg, t_end=t_end)
    out = measures(rows)
    if name == "AFSMC default":
        out["bounds"] = bounds(rows, cfg)
    return name, out


def jobs(quick=False):
    base = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    om_only = replace(base, friction_grid=GaussianGrid.uniform([(-0.4, 0.4), (-1.0, 1.0)], [7, 1], 0.8))
    out = [("AFSMC default", "afsmc", base),
           ("AFSMC friction xi(omega) only", "afsmc", om_only),
           ("AFSMC friction_rate 1 (uniform eta)", "afsmc", replace(base, friction_rate=1.0)),
           ("AFSMC friction consequents free (not odd), rate 1", "afsmc", replace(base, friction_rate=1.0, friction_odd=False)),
           ("AFSMC z_c x 0.5", "afsmc", replace(base, z_c=0.5 * base.z_c)),
           ("AFSMC z_c x 2", "afsmc", replace(base, z_c=2.0 * base.z_c))]
    smc = defaults_of(SMC_PARAMETERS)
    for w in ((20.0,) if quick else (15.0, 20.0, 30.0)):
        out.append((f"SMC w={w:g}", "smc", afsmc_config(dict(smc, w=w), adaptive=False)))
    out.append(("PID default", "pid", pid_config(defaults_of(PID_PARAMETERS))))
    return out[:1] + out[-3:] if quick else out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--quick", action="store_true", help="default designs only")
    ap.add_argument("--stop-time", type=float, default=10.0,
                    help=f"simulated time per design [s], > {WINDOW:g} (default 10, the paper scenario)")
    args = ap.parse_args(argv)
    if not args.stop_time > WINDOW + 0.1:
        ap.error(f"--stop-time {args.stop_time:g}: must be > {WINDOW + 0.1:g} s (the measures start at {WINDOW:g} s)")
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = dict(pool.map(_job, [(*job, args.stop_time) for job in jobs(args.quick)]))
    results["PID margins"] = {f"omega_0={w0:g}": pid_margins(cl.pid_tuning(A, B, w0, PID_N))
                              for w0 in (60.0, PID_OMEGA_0, 100.0)}
    results["SMC bound"] = {"max_abs_f_measured": results["AFSMC default"]["max_abs_f"],
                            "F_BOUND_MEASURED (table)": F_BOUND_MEASURED}
    for name, m in results.items():
        print(f"{name}:")
        for k, v in m.items():
            print(f"    {k}: " + (json.dumps({a: round(b, 4) for a, b in v.items()}) if isinstance(v, dict) else f"{v:.4g}"))
    if args.out:
        args.out.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
