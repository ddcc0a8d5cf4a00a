#!/usr/bin/env python3
"""Design study of the AFSMC compensation: the measurements behind docs/controller_design.md.

In-process closed loops (the product's plant stepper and control-law functions, no FMI),
1 ms sample time, 10 s, measures over t >= 2 s, on a development set of 19 cases that the
design was tuned on: the paper scenario and one seeded case of each pair of reference family
(sine 0.2-3 Hz, multi-sine, smooth point-to-point moves) and load family (band-limited
noise, piecewise constant, ramps, offset plus sine, sine, constant), generated here
(``make_case``). The held-out evaluation is ``benchmarks/bench_floors.py`` (``cosim bench``
on the test seeds of the standard suite and the robustness scenarios, through the FMUs).

Each variant is the default AFSMC with some parameters changed (a JSON object of parameter
values); the report prints per case and, per variant, the worst and median ratios to SMC and
PID and the estimate nrmse, and a 300 s drift check of the friction estimate on the paper case.

The sensor tables run the paper case through the product's sensor model (velocity noise, a
one-sample delay, a 2^16-count encoder, all three: the robustness scenarios' effects).

Usage: ``python benchmarks/afsmc_design_study.py [--quick] [--sensors-only] [--variants FILE.json]``
"""
import argparse
import collections
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmu_sources.servo import control_laws as cl  # noqa: E402
from fmu_sources.servo import sensor_model  # noqa: E402
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, PID_PARAMETERS,  # noqa: E402
                                                     SMC_PARAMETERS, afsmc_config, defaults_of, pid_config)
from fmu_sources.servo.plant_model import PlantParams, make_stepper, outputs  # noqa: E402

H = 1e-3
P = PlantParams()

#: the study's base: the paper's law on the fuzzy friction rules (estimator 0), with which the
#: observer, boundary-layer and sensor tables of docs/controller_design.md were measured; the
#: identified friction part (the default, estimator 1) is measured by benchmarks/split_study.py
BASE = {"estimator": 0.0}

#: the variants of docs/controller_design.md (parameter overrides of the study's base)
VARIANTS = {
    "default": {},
    "phi = 0 (sgn(s), no boundary layer)": {"phi": 0.0},
    "phi = 1.5e-3 (w h)": {"phi": 1.5e-3},
    "phi = 3e-3 (2 w h)": {"phi": 3e-3},
    "sigma_mod = 0.01 (leakage)": {"sigma_mod": 0.01},
    "earlier design (load rules on theta)": {"load_input": 0, "load_rate": 1.0, "friction_rate": 0.3,
                                             "omega_span": 0.4},
    "observer of order 1": {"obs_order": 1},
    "tau_obs 3 ms": {"tau_obs": 0.003},
    "friction_rate 0.3": {"friction_rate": 0.3},
    "load_rate 0.01 (load rules adapt)": {"load_rate": 0.01},
}
def multisine(rng, t, band, amp, n=6):
    f = rng.uniform(band[0], band[1], n); ph = rng.uniform(0, 2*np.pi, n); a = rng.uniform(0.3, 1, n)
    a = a / a.sum() * amp
    w = 2*np.pi*f
    y = sum(ai*np.sin(wi*t+pi) for ai, wi, pi in zip(a, w, ph))
    d1 = sum(ai*wi*np.cos(wi*t+pi) for ai, wi, pi in zip(a, w, ph))
    d2 = sum(-ai*wi*wi*np.sin(wi*t+pi) for ai, wi, pi in zip(a, w, ph))
    return y, d1, d2

def moves(rng, t, amp, T):
    n = int(T/1.0)+2
    times = np.cumsum(rng.uniform(0.4, 1.5, n)); pos = rng.uniform(-amp, amp, n)
    times = np.concatenate([[0.0], times]); pos = np.concatenate([[0.0], pos])
    y = np.zeros_like(t); d1 = np.zeros_like(t); d2 = np.zeros_like(t)
    for i in range(len(times)-1):
        t0, t1 = times[i], times[i+1]; m = (t >= t0) & (t < t1)
        D = t1-t0; s = (t[m]-t0)/D; dp = pos[i+1]-pos[i]
        y[m] = pos[i] + dp*(10*s**3-15*s**4+6*s**5)
        d1[m] = dp*(30*s**2-60*s**3+30*s**4)/D
        d2[m] = dp*(60*s-180*s**2+120*s**3)/D**2
    m = t >= times[-1]; y[m] = pos[-1]
    return y, d1, d2

def make_case(family_ref, family_load, seed, T=10.0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(T/H))+1)*H
    if family_ref == "sine":
        f = rng.uniform(0.2, 3.0); A = rng.uniform(0.02, 0.1); ph = rng.uniform(0, 2*np.pi)
        w = 2*np.pi*f
        ref = (A*np.sin(w*t+ph), A*w*np.cos(w*t+ph), -A*w*w*np.sin(w*t+ph))
    elif family_ref == "multisine":
        ref = multisine(rng, t, (0.2, 2.0), rng.uniform(0.03, 0.1), n=3)
    elif family_ref == "moves":
        ref = moves(rng, t, rng.uniform(0.03, 0.1), T)
    elif family_ref == "paper":
        w = 2*np.pi; ref = (0.05*np.sin(w*t), 0.05*w*np.cos(w*t), -0.05*w*w*np.sin(w*t))
    if family_load == "noise":
        L = multisine(rng, t, (0.1, 3.0), rng.uniform(3, 10), n=8)[0]
    elif family_load == "steps":
        n = int(T)+2; times = np.sort(rng.uniform(0, T, n)); lev = rng.uniform(-8, 8, n)
        L = np.zeros_like(t)
        for ti, li in zip(times, lev): L[t >= ti] = li
    elif family_load == "ramps":
        kn = np.linspace(0, T, int(T/1.5)+2); lev = rng.uniform(-8, 8, len(kn)); lev[0] = 0
        L = np.interp(t, kn, lev)
    elif family_load == "offset":
        L = rng.uniform(-8, 8) + rng.uniform(1, 4)*np.sin(2*np.pi*rng.uniform(0.1, 3)*t + rng.uniform(0, 6))
    elif family_load == "sine":
        L = rng.uniform(3, 10)*np.sin(2*np.pi*rng.uniform(0.1, 3)*t + rng.uniform(0, 6))
    elif family_load == "const":
        L = np.full_like(t, rng.uniform(-8, 8))
    elif family_load == "paper":
        L = 10*np.sin(2*np.pi*t)
    return t, ref, L

def simulate(kind, cfg, t, ref, L, p=P, sensor=None):
    """Closed loop at 1 ms; ``sensor`` (counts_per_rev, noise_std, seed, delay_samples) puts the
    product's measurement model (fmu_sources/servo/sensor_model.py) between plant and controller."""
    if kind == "pid":
        ev, adv, st = cl.pid_evaluate, cl.pid_advance, cl.pid_initial_state()
    else:
        ev, adv, st = cl.afsmc_evaluate, cl.afsmc_advance, cl.afsmc_initial_state(cfg)
    step = make_stepper(p, 2.5e-4)
    sens = sensor_model.initial_state()
    x = (0.0, 0.0, 0.0, 0.0)
    n = len(t)-1
    rows = np.zeros((n+1, 8))
    tr, wr, ar = ref
    for k in range(n+1):
        th, om, _, tf = outputs(x, 0.0, p)
        th_meas, om_meas = th, om
        if sensor is not None:
            th_meas, om_meas = sensor_model.output(sens, th, om, sensor["counts_per_rev"], sensor["noise_std"],
                                                   sensor["seed"], sensor["delay_samples"])
            sens = sensor_model.advance(sens, th, om, sensor["counts_per_rev"], sensor["noise_std"], sensor["seed"])
        smp = ev(cfg, st, tr[k], wr[k], ar[k], th_meas, om_meas)
        rows[k] = (t[k], th, tr[k], smp["u"], tf, L[k], smp["T_friction_hat"], smp["T_load_hat"])
        if k < n:
            st = adv(cfg, st, smp, H)
            x = step(x, smp["u"], L[k], H)
    return rows

def rms(v): return float(np.sqrt(np.mean(np.square(v))))

def measures(rows, t0=2.0, t1=1e9):
    m = (rows[:, 0] >= t0-1e-9) & (rows[:, 0] <= t1+1e-9)
    r = rows[m]; err = r[:, 1]-r[:, 2]
    est, true = r[:, 6]+r[:, 7], r[:, 4]+r[:, 5]
    return dict(rms=rms(err), max=float(np.max(np.abs(err))),
                tv=float(np.sum(np.abs(np.diff(r[:, 3]))))/(r[-1, 0]-r[0, 0]),
                fric=rms(r[:, 6]-r[:, 4])/max(rms(r[:, 4]), 1e-12), load=rms(r[:, 7]-r[:, 5])/max(rms(r[:, 5]), 1e-12),
                lump=rms(est-true)/max(rms(true), 1e-12))

def baselines():
    return {"smc": ("smc", afsmc_config(defaults_of(SMC_PARAMETERS), adaptive=False)),
            "pid": ("pid", pid_config(defaults_of(PID_PARAMETERS)))}


CASES = [("paper", "paper", 0)] + [(r, l, s) for s, (r, l) in enumerate(
    (r, l) for r in ("sine", "multisine", "moves") for l in ("noise", "steps", "ramps", "offset", "sine", "const"))]


def controller(name, overrides):
    """(kind, config): the baseline ``smc`` or ``pid``, else the default AFSMC with ``overrides``."""
    if name in ("smc", "pid"):
        return baselines()[name]
    return "afsmc", afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), **{**BASE, **overrides}))


def job(a):
    name, overrides, case, T = a
    t, ref, L = make_case(*case, T=T)
    return name, case, measures(simulate(*controller(name, overrides), t, ref, L))


#: long runs of the paper case: does the friction estimate settle or drift?
DRIFT_VARIANTS = {"default": {}, "phi = 0 (sgn)": {"phi": 0.0}, "phi = 3e-3": {"phi": 3e-3},
                  "sigma_mod = 0.01 (leakage)": {"sigma_mod": 0.01}}
DRIFT_WINDOWS = (8.0, 38.0, 98.0, 198.0, 298.0)


def drift(a):
    """Friction and lumped nrmse over [t0, t0 + 2] s for each t0 of DRIFT_WINDOWS, paper case, 300 s."""
    name, overrides = a
    t, ref, L = make_case("paper", "paper", 0, T=300.0)
    rows = simulate(*controller(name, overrides), t, ref, L)
    return name, [measures(rows, t0, t0 + 2.0) for t0 in DRIFT_WINDOWS]


def print_drift(drifts):
    print()
    print("| paper case, 300 s: friction / lumped nrmse over | "
          + " | ".join(f"{t0:g}-{t0 + 2:g} s" for t0 in DRIFT_WINDOWS) + " |")
    print("| --- |" + " --- |" * len(DRIFT_WINDOWS))
    for n, ms in drifts:
        print(f"| {n} | " + " | ".join(f"{m['fric']:.2f} / {m['lump']:.3f}" for m in ms) + " |")


#: the robustness scenarios' measurement effects (cosim/scenarios/sensor_*.toml), through the product's
#: sensor model: counts per revolution, omega noise std [rad/s], seed, delay in samples
SENSOR_CASES = {
    "omega noise 0.01 rad/s": dict(counts_per_rev=0.0, noise_std=0.01, seed=1, delay_samples=0),
    "one-sample delay": dict(counts_per_rev=0.0, noise_std=0.0, seed=1, delay_samples=1),
    "2^16-count encoder": dict(counts_per_rev=65536.0, noise_std=0.0, seed=1, delay_samples=0),
    "all three": dict(counts_per_rev=65536.0, noise_std=0.01, seed=1, delay_samples=1),
}
SENSOR_VARIANTS = {"default": {}, "phi = 0": {"phi": 0.0}, "phi = 1.5e-3 (w h)": {"phi": 1.5e-3},
                   "observer of order 1": {"obs_order": 1}, "tau_obs 3 ms": {"tau_obs": 0.003}, "smc": {}}


def print_sensors(results):
    """One table per sensor case: the paper case's measures and the ratios to SMC."""
    for case in SENSOR_CASES:
        s = results[case, "smc"]
        print()
        print(f"| paper case, {case} | rms [rad] | rms/SMC | TV [V/s] | TV/SMC | lumped nrmse |")
        print("| --- | --- | --- | --- | --- | --- |")
        for n in SENSOR_VARIANTS:
            m = results[case, n]
            print(f"| {n} | {m['rms']:.3g} | {m['rms'] / s['rms']:.2f} | {m['tv']:.0f} | {m['tv'] / s['tv']:.3f} | "
                  f"{m['lump']:.3f} |")


def sensor_check(a):
    """Paper case with one of SENSOR_CASES between plant and controller: the measures."""
    case, name = a
    t, ref, L = make_case("paper", "paper", 0)
    return (case, name), measures(simulate(*controller(name, SENSOR_VARIANTS[name]), t, ref, L,
                                           sensor=SENSOR_CASES[case]))


def sensor_jobs():
    return [(c, n) for c in SENSOR_CASES for n in SENSOR_VARIANTS]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=Path, help="JSON object: name -> parameter overrides")
    ap.add_argument("--quick", action="store_true", help="default only, 4 cases of 3 s (the measures over "
                    "t >= 2 s), no drift check: a smoke test")
    ap.add_argument("--sensors-only", action="store_true", help="only the sensor checks (noise, delay, encoder)")
    args = ap.parse_args(argv)
    if args.sensors_only:
        with ProcessPoolExecutor(2) as ex:
            print_sensors(dict(ex.map(sensor_check, sensor_jobs())))
        return 0
    variants = json.loads(args.variants.read_text()) if args.variants else dict(VARIANTS)
    cases, T = CASES, 10.0
    if args.quick:
        variants, cases, T = {"default": {}}, CASES[:4], 3.0
    names = list(variants) + ["smc", "pid"]
    with ProcessPoolExecutor(2) as ex:
        res = list(ex.map(job, [(n, variants.get(n, {}), c, T) for n in names for c in cases]))
        drifts = [] if args.quick else list(ex.map(drift, DRIFT_VARIANTS.items()))
    tab = collections.defaultdict(dict)
    for n, c, m in res:
        tab[c][n] = m
    agg = collections.defaultdict(list)
    for c, d in tab.items():
        print(c)
        for n, m in d.items():
            print(f"   {n:38s} rms {m['rms']:.2e} /smc {m['rms'] / d['smc']['rms']:.2f} /pid {m['rms'] / d['pid']['rms']:.2f}"
                  f" tv/smc {m['tv'] / d['smc']['tv']:.3f} lumped {m['lump']:.3f} load {m['load']:.3f} friction {m['fric']:.3f}")
            agg[n].append((m['rms'] / d['smc']['rms'], m['tv'] / d['smc']['tv'], m['lump'], m['rms'] / d['pid']['rms'],
                           m['fric'], m['load']))
    print()
    print("| variant | worst rms/SMC | worst TV/SMC | worst lumped nrmse | median lumped | worst rms/PID | median rms/PID | paper friction nrmse | paper load nrmse |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in variants:
        v = np.array(agg[n])
        print(f"| {n} | {v[:, 0].max():.2f} | {v[:, 1].max():.3f} | {v[:, 2].max():.3f} | {np.median(v[:, 2]):.3f} | "
              f"{v[:, 3].max():.2f} | {np.median(v[:, 3]):.2f} | {v[0, 4]:.3f} | {v[0, 5]:.3f} |")
    if not args.quick:
        with ProcessPoolExecutor(2) as ex:
            print_sensors(dict(ex.map(sensor_check, sensor_jobs())))
    if drifts:
        print_drift(drifts)
    return 0


if __name__ == "__main__":
    sys.exit(main())
