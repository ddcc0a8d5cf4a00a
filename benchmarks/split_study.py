#!/usr/bin/env python3
"""The friction / load split of the AFSMC: the measurements behind docs/controller_design.md.

In-process closed loops (the product's plant stepper and AFSMC kernel, 1 ms), on the
development set of ``afsmc_design_study.py`` (the paper case and 18 seeded reference x load
cases) run for 30 s, for the default law (``estimator = 1``, the identified LuGre-structured
friction part) and the paper's law on the fuzzy friction rules (``estimator = 0``), with SMC
as the baseline of the ratios. Per case: friction and load nrmse over the paper window
[2, 10] s and the converged window [28, 30] s (the load judged on the larger of the true
load's and friction's rms, as the issue asks), rms and TV against SMC's. Then the paper case
over 300 s (2 s windows from 8 s on) for both laws, the default over 1000 s, and a figure of
both estimates against the truth over 300 s.

Usage: ``python benchmarks/split_study.py [--quick] [--out benchmarks/results/split_study.md]``
(``--quick``: 2 cases of 3 s, one 10 s long run (one window), 3 s mismatch runs, no figure: a smoke test).
"""
import argparse
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from afsmc_design_study import CASES, H, P, make_case  # noqa: E402
from fmu_sources.servo import control_laws as cl  # noqa: E402
from fmu_sources.servo.afsmc_fast import AfsmcKernel  # noqa: E402
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, SMC_PARAMETERS,  # noqa: E402
                                                     afsmc_config, defaults_of)
from fmu_sources.servo.plant_model import make_stepper, outputs  # noqa: E402

LAWS = {"default (estimator = 1)": {}, "paper's law (estimator = 0)": {"estimator": 0.0}}
LONG_WINDOWS = (8.0, 38.0, 98.0, 198.0, 298.0)


def config(name):
    if name == "smc":
        return afsmc_config(defaults_of(SMC_PARAMETERS), adaptive=False)
    return afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), **LAWS[name]))


def simulate(cfg, t, ref, L, every=0):
    """Rows (t, theta, theta_ref, u, T_f, T_L, T_f_hat, T_L_hat); with ``every`` > 0 also the
    norm of the friction coefficients every ``every`` samples."""
    kern = AfsmcKernel(cfg)
    step = make_stepper(P, 2.5e-4)
    x = (0.0, 0.0, 0.0, 0.0)
    st = cl.afsmc_initial_state(cfg)
    n = len(t) - 1
    rows = np.zeros((n + 1, 8))
    norms = []
    tr, wr, ar = ref
    for k in range(n + 1):
        th, om, _, tf = outputs(x, 0.0, P)
        smp = kern.evaluate(st, tr[k], wr[k], ar[k], th, om)
        rows[k] = (t[k], th, tr[k], smp["u"], tf, L[k], smp["T_friction_hat"], smp["T_load_hat"])
        if k < n:
            st = kern.advance(st, smp, H)
            x = step(x, smp["u"], L[k], H)
        if every and k % every == 0:
            w = st["id_c"][:3] if "id_c" in st else st["theta_F"]
            norms.append((t[k], math.sqrt(sum(c * c for c in w))))
    return rows, norms


def rms(v):
    return float(np.sqrt(np.mean(np.square(v))))


def window(rows, t0, t1):
    r = rows[(rows[:, 0] >= t0 - 1e-9) & (rows[:, 0] <= t1 + 1e-9)]
    scale = max(rms(r[:, 5]), rms(r[:, 4]))
    return {"rms": rms(r[:, 1] - r[:, 2]), "tv": float(np.sum(np.abs(np.diff(r[:, 3])))) / (r[-1, 0] - r[0, 0]),
            "fric": rms(r[:, 6] - r[:, 4]) / rms(r[:, 4]), "load": rms(r[:, 7] - r[:, 5]) / rms(r[:, 5]),
            "load_scaled": rms(r[:, 7] - r[:, 5]) / scale,
            "lump": rms(r[:, 6] + r[:, 7] - r[:, 4] - r[:, 5]) / rms(r[:, 4] + r[:, 5])}


def job(a):
    name, case, T = a
    t, ref, L = make_case(*case, T=T)
    rows, _ = simulate(config(name), t, ref, L)
    return name, case, window(rows, 2.0, 10.0), window(rows, T - 2.0, T)


def long_job(a):
    name, T = a
    t, ref, L = make_case("paper", "paper", 0, T=T)
    rows, norms = simulate(config(name), t, ref, L, every=1000)
    wins = [(t0, window(rows, t0, t0 + 2.0)) for t0 in LONG_WINDOWS + (998.0,) if t0 + 2.0 <= T]
    keep = rows[::20] if T <= 300 else None
    return name, T, wins, norms, keep


def mismatch_job(scale, T=10.0):
    """The paper case with the controller's a, b scaled by ``scale`` (the robustness scenarios'
    +-30 % mismatch): lumped nrmse against the true torques and against the torque consistent
    with the controller's model, f + (b_m - b) u - (a_m - a) omega (J = 1)."""
    a, b = P.reduced_coefficients()[:2]
    cfg = afsmc_config(dict(defaults_of(AFSMC_PARAMETERS), a=a * scale, b=b * scale))
    t, ref, L = make_case("paper", "paper", 0, T=T)
    rows, _ = simulate(cfg, t, ref, L)
    m = rows[:, 0] >= 2.0 - 1e-9
    r = rows[m]
    omega = np.gradient(r[:, 1], H)
    est = r[:, 6] + r[:, 7]
    true = r[:, 4] + r[:, 5]
    consistent = true + (cfg.b - b) * r[:, 3] - (cfg.a - a) * omega
    return scale, rms(est - true) / rms(true), rms(est - consistent) / rms(consistent)


def figure(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharey="row", gridspec_kw={"width_ratios": [3, 1]})
    for i, (col, est, name) in enumerate(((4, 6, "friction"), (5, 7, "load"))):
        for j, (a, b) in enumerate(((0.0, 300.0), (296.0, 300.0))):
            ax = axes[i, j]
            m = (rows[:, 0] >= a) & (rows[:, 0] <= b)
            ax.plot(rows[m, 0], rows[m, col], lw=0.8, label="true")
            ax.plot(rows[m, 0], rows[m, est], lw=0.8, label="estimate", alpha=0.85)
            ax.set_xlim(a, b)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{name} torque [N.m]")
        axes[i, 0].legend(loc="upper right", fontsize=8)
    axes[1, 0].set_xlabel("time [s]")
    axes[1, 1].set_xlabel("time [s] (last 4 s)")
    fig.suptitle("Paper scenario, 300 s, default AFSMC: friction and load estimates against the true torques")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "split_study.md")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" / "long_run_estimates.png")
    args = ap.parse_args(argv)
    cases = CASES[:2] if args.quick else CASES
    T = 3.0 if args.quick else 30.0
    long_T = 10.0 if args.quick else 300.0
    with ProcessPoolExecutor(2) as ex:
        longs = [ex.submit(long_job, (n, long_T)) for n in (list(LAWS)[:1] if args.quick else LAWS)]
        if not args.quick:
            longs.append(ex.submit(long_job, ("default (estimator = 1)", 1000.0)))
        res = list(ex.map(job, [(n, c, T) for n in list(LAWS) + ["smc"] for c in cases]))
        mismatch = list(ex.map(mismatch_job, (1.3, 0.7), (3.0 if args.quick else 10.0,) * 2))
        longs = [f.result() for f in longs]
    tab = {(n, c): (p, q) for n, c, p, q in res}
    out = ["# AFSMC friction / load split: development set and long runs", "",
           f"Generated by `python benchmarks/split_study.py{' --quick' if args.quick else ''}` (in-process, "
           f"1 ms, {len(cases)} cases of {T:g} s; the development set of benchmarks/afsmc_design_study.py).", ""]
    for n in LAWS:
        out += [f"## {n}", "",
                "| case | friction paper | friction conv. | load paper | load conv. (on max(load, friction) rms) "
                "| lumped conv. | rms/SMC conv. | TV/SMC conv. |", "|---|---|---|---|---|---|---|---|"]
        agg = []
        for c in cases:
            p, q = tab[(n, c)]
            _, s = tab[("smc", c)]
            row = (p["fric"], q["fric"], p["load"], q["load_scaled"], q["lump"], q["rms"] / s["rms"], q["tv"] / s["tv"])
            agg.append(row)
            out.append(f"| {'-'.join(map(str, c))} | " + " | ".join(f"{v:.3g}" for v in row) + " |")
        a = np.array(agg)
        out.append("| **median** | " + " | ".join(f"{v:.3g}" for v in np.median(a, axis=0)) + " |")
        out.append("| **worst** | " + " | ".join(f"{v:.3g}" for v in np.max(a, axis=0)) + " |")
        out.append(f"\nconverged friction nrmse <= 0.3 on {int(np.sum(a[:, 1] <= 0.3))} of {len(cases)}, "
                   f"load <= 0.3 on {int(np.sum(a[:, 3] <= 0.3))} of {len(cases)}\n")
    out += ["## Paper scenario, long runs: friction / load / lumped nrmse per 2 s window", "",
            "| law, run | " + " | ".join(f"{t0:g}-{t0 + 2:g} s" for t0 in LONG_WINDOWS + (998.0,)) + " | coefficient norm |",
            "|---|" + "---|" * (len(LONG_WINDOWS) + 2)]
    for n, TT, wins, norms, keep in longs:
        cells = {t0: f"{w['fric']:.3f} / {w['load']:.3f} / {w['lump']:.3f}" for t0, w in wins}
        late = [v for tt, v in norms if tt >= 38.0]
        drift = f"{min(late):.4g} .. {max(late):.4g} (t >= 38 s)" if late else ""
        out.append(f"| {n}, {TT:g} s | " + " | ".join(cells.get(t0, "") for t0 in LONG_WINDOWS + (998.0,))
                   + f" | {drift} |")
        if keep is not None and n.startswith("default") and not args.quick:
            figure(keep, args.figure)
    out += ["", "## Model mismatch (paper case, controller a, b scaled; window [2, 10] s)", "",
            "| controller a, b | lumped nrmse vs the true torques | vs the torque consistent with the model |",
            "|---|---|---|"]
    out += [f"| x {sc:g} | {a:.3f} | {c:.3f} |" for sc, a, c in mismatch]
    out.append("")
    args.out.write_text("\n".join(out))
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
