#!/usr/bin/env python3
"""Variants of the AFSMC's friction identification that were tried and not adopted (issue 19).

The numbers of docs/controller_design.md's "Tried for these and not adopted". Each variant is
a replacement of :func:`fmu_sources.servo.friction_id.identify` installed in this study's own
processes only (``control_laws.identify``); the product is not changed. The runs are the split
study's in-process closed loops (the product's plant stepper and AFSMC kernel, 1 ms, 30 s),
judged on the converged window [28, 30] s:

* ``dev``: the development set of ``afsmc_design_study.py`` (19 cases, the paper case first);
* ``train`` / ``test``: the standard suite's 15 load x reference families on seeds 0-4 /
  100-104 (``cosim bench --seeds train|test``), their sources evaluated on the 1 ms grid.

Variants (``VARIANTS``; all other settings are the product's):

* ``default``: the product's law, unchanged (no replacement installed): the high band and the
  low band (``y`` and the regressors high-passed once at ``tau_low``), a fixed gate ``s_gate``;
* ``widening-gate``: the gate widens e-fold per ``T_gate = 2 s`` while it blocks the updates
  and narrows back to ``s_gate`` at that rate while they run (a wrong estimate that makes
  ``|s|`` jump at every reversal can then no longer shut out its own correction);
* ``whitened``: the low band replaced by a whitened band (generalised least squares): an AR(2)
  model of the equation error ``y - x'c`` fitted by recursive least squares over ``T_AR = 2 s``
  (covariance ``100 I`` at the start, trace kept <= ``AR_TRACE = 10``) while ``|s|`` is below
  the gate, ``y`` and the regressors filtered by its prediction-error polynomial
  ``1 - a1 q^-1 - a2 q^-2``, weighted by its own residual variance (which starts at the high
  band's), under the widening gate; ``whitened-own-start``: its variance starting at its own
  first squared error, as the other band's; ``whitened-fixed-gate``: that, under the fixed gate;
* ``directional``: forgetting only along each band's sample (the covariance inflated by
  ``(1/lambda - 1) w w' / (phi' w)``, ``w = P phi`` after the update), no exponential forgetting;
  ``directional-weighted``: the same, scaled by the sample's share of information
  ``phi'P phi / (sigma2 + phi'P phi)`` (``P`` before the update);
* ``low-band-2``: the low band high-passed by two stages at ``tau_low`` instead of one;
* ``long-run-variance``: each band's weight for coloured noise, its variance multiplied by
  ``(1 + rho) / (1 - rho)`` (the long-run variance of an AR(1) error), ``rho`` the lag-1
  autocorrelation of its prediction error (running means over ``T_rho = 2 s``, kept in
  [0, 0.999]);
* ``huber``: a robust weight, a sample's variance raised to ``|e| sigma_b / 2`` where its
  prediction error is more than twice the band's running deviation ``sigma_b``.

``--check`` first verifies that this file's re-implementation of the product's law (the
``default`` settings run through the replacement) gives the product's trajectory bit for bit on
the paper case (3 s).

Usage: ``python benchmarks/estimator_variants.py [--check] [--quick] [--variants a,b] [--sets dev,train,test]
[--out benchmarks/results/estimator_variants.md]``, or ``--trace VARIANT:CASE`` (a development
case ``moves-offset-15`` or a suite case ``noise-sine-s101``: its coefficients, AR polynomial,
band variances and gate every 1.5 s) (about 1 minute per variant on ``dev`` and 4 per
suite set on 2 cores). The report keeps the results of earlier invocations for other
(variant, set) pairs in ``estimator_variants.json`` beside it.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

import split_study as S  # noqa: E402
from afsmc_design_study import CASES  # noqa: E402
from fmu_sources.servo import control_laws as cl  # noqa: E402
from fmu_sources.servo import friction_id as F  # noqa: E402

LOADS = ("noise", "steps", "ramps", "offset", "sine")
REFS = ("sine", "multisine", "moves")
SEEDS = {"train": range(0, 5), "test": range(100, 105)}
T_END = 30.0
LIMIT = 0.3
#: the whitened band: order of the AR model, its initial covariance (per coefficient), its trace bound
AR_ORDER = 2
AR_P0 = 100.0
AR_TRACE = 10.0


@dataclass(frozen=True)
class Variant:
    """How the replacement differs from the product's law (the defaults are the product's)."""

    whitened: bool = False               # the second band whitened by an AR(2) model instead of the low band
    gate_widens: bool = False            # the gate widens e-fold per T_gate while it blocks
    whitened_start: str = "high"         # the whitened band's variance starts at: "high" band's | "own" first error
    T_AR: float = 2.0                    # [s] memory of the AR model
    T_gate: float = 2.0                  # [s]
    low_stages: int = 1
    forgetting: str = "exponential"      # exponential | directional | directional-weighted
    ar_trace: float = AR_TRACE           # 0: no bound
    T_rho: float = 0.0                   # [s] > 0: each band's variance times (1 + rho) / (1 - rho), rho over T_rho
    rho_max: float = 0.999               # the bound of that rho
    huber: float = 0.0                   # > 0: a sample's variance raised to |e| sigma_b / huber where |e| > huber sigma_b


VARIANTS = {
    "default": None,
    "widening-gate": Variant(gate_widens=True),
    "whitened": Variant(whitened=True, gate_widens=True),
    "whitened-own-start": Variant(whitened=True, gate_widens=True, whitened_start="own"),
    "whitened-fixed-gate": Variant(whitened=True, whitened_start="own"),
    "directional": Variant(forgetting="directional"),
    "directional-weighted": Variant(forgetting="directional-weighted"),
    "low-band-2": Variant(low_stages=2),
    "long-run-variance": Variant(T_rho=2.0),
    "huber": Variant(huber=2.0),
}
#: cases the docs name, tabled for every variant that ran them
NAMED = ("paper-paper-0", "moves-steps-13", "sine-const-5", "moves-offset-15", "ramps-sine-s104",
         "noise-moves-s101", "noise-moves-s102", "noise-sine-s101", "sine-moves-s0", "noise-moves-s0",
         "noise-multisine-s4", "noise-sine-s3")


def _rls(c, P, phi, e, sigma2, lam, forgetting):
    """friction_id.rls_update, plus directional forgetting where asked: with ``v = P phi``,
    ``q = phi' v`` and ``den = sigma2 + q`` (before the update), the updated covariance gains
    ``(1/lambda - 1) sigma2 / (den q) v v'`` (= ``(1/lambda - 1) w w' / (phi' w)`` for ``w`` =
    the updated ``P phi``), times ``q / den`` for ``directional-weighted``."""
    if forgetting == "exponential":
        return F.rls_update(c, P, phi, e, sigma2)
    n = F.N_COEF
    v = [sum(P[i * n + j] * phi[j] for j in range(n)) for i in range(n)]
    q = sum(phi[i] * v[i] for i in range(n))
    den = sigma2 + q
    g = e / den
    c = [c[i] + v[i] * g for i in range(n)]
    P = [P[i * n + j] - v[i] * v[j] / den for i in range(n) for j in range(n)]
    if q > 0.0:
        k = (1.0 / lam - 1.0) * sigma2 / (den * q)
        if forgetting == "directional-weighted":
            k *= q / den
        P = [P[i * n + j] + k * v[i] * v[j] for i in range(n) for j in range(n)]
    return c, P


def _high_pass(store: list, j: int, order: int, a: float, u: float) -> float:
    """Channel ``j`` through ``order`` first-order high-pass stages of gain ``a`` (their low-pass
    states ``store[j * order + k]``, updated): friction_id.identify's operations for both bands."""
    for k in range(order):
        m = j * order + k
        store[m] += a * (u - store[m])
        u = u - store[m]
    return u


def _ar_update(a, Pa, hist, r, lam, bound):
    """One step of the AR model's recursive least squares, forgetting ``lam``: the equation
    error ``r`` predicted from the last ``AR_ORDER`` ones ``hist`` (newest first). With
    ``w = Pa hist`` and ``den = lam + hist' w``: ``a + w (r - hist' a) / den`` and
    ``(Pa - w w' / den) / lam``, its trace then kept <= ``bound`` (0: no bound)."""
    m = AR_ORDER
    w = [0.0] * m
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += Pa[i * m + j] * hist[j]
        w[i] = acc
    den = lam
    for i in range(m):
        den += hist[i] * w[i]
    e = r
    for i in range(m):
        e -= a[i] * hist[i]
    a = [a[i] + w[i] * e / den for i in range(m)]
    Pa = [(Pa[i * m + j] - w[i] * w[j] / den) / lam for i in range(m) for j in range(m)]
    if bound > 0:
        trace = 0.0
        for i in range(m):
            trace += Pa[i * m + i]
        if trace > bound:
            Pa = [p * (bound / trace) for p in Pa]
    return a, Pa


def make_identify(v: Variant):
    """An ``identify(cfg, st, a_obs, y, omega, zeta, theta, s)`` for variant ``v``: the
    operations of friction_id.identify, with the variant's changes (its own state under keys
    of its own, absent from the product's initial state until the first call)."""
    n = F.N_COEF
    m = AR_ORDER

    def identify(cfg, st, a_obs, y, omega, zeta, theta, s):
        a_hp, a_lo, lam, a_sig, h = st["id_g"]
        lp = list(st["id_lp"])
        hp = list(st["id_hp"])
        sig = list(st["id_sig"])
        c = st["id_c"]
        r = (zeta, abs(omega) * zeta, omega, theta)
        x = [0.0] * (n + 1)
        for i in range(n):
            lp[2 * i] += a_obs * (r[i] - lp[2 * i])
            lp[2 * i + 1] += a_obs * (lp[2 * i] - lp[2 * i + 1])
            x[i] = lp[2 * i + 1]
        x[n] = y
        xh = [0.0] * (n + 1)
        for j in range(n + 1):
            xh[j] = _high_pass(hp, j, F.HP_ORDER, a_hp, x[j])
        gate = st.get("id_gate", [cfg.s_gate])[0]
        extra = {}
        if v.whitened:
            wh = list(st.get("id_wh", [0.0] * ((n + 1) * m)))
            a = st.get("id_a", [0.0] * m)
            Pa = st.get("id_aP", [AR_P0 if i == j else 0.0 for i in range(m) for j in range(m)])
            r_hist = st.get("id_rh", [0.0] * m)
            err = x[n]
            for i in range(n):
                err -= x[i] * c[i]
            if abs(s) < gate:
                a, Pa = _ar_update(a, Pa, r_hist, err, math.exp(-h / v.T_AR), v.ar_trace)
            second = [0.0] * (n + 1)
            for j in range(n + 1):
                u = x[j]
                for k in range(m):
                    u -= a[k] * wh[j * m + k]
                second[j] = u
                for k in range(m - 1, 0, -1):
                    wh[j * m + k] = wh[j * m + k - 1]
                wh[j * m] = x[j]
            extra.update(id_wh=wh, id_a=list(a), id_aP=list(Pa), id_rh=[err] + list(r_hist[:m - 1]))
            lf = st["id_lf"]
        else:
            lf = list(st["id_lf"])
            if len(lf) < (n + 1) * v.low_stages:
                lf = [0.0] * ((n + 1) * v.low_stages)
            second = [_high_pass(lf, j, v.low_stages, a_lo, x[j]) for j in range(n + 1)]
        hold = st["id_hold"][0]
        if abs(s) < gate:
            hold = hold - h
        else:
            hold = cfg.gate_hold
        is_open = hold <= 0.0 and abs(s) < gate
        if v.gate_widens:
            gate = gate * math.exp(-h / v.T_gate if is_open else h / v.T_gate)
            if gate < cfg.s_gate:
                gate = cfg.s_gate
            extra["id_gate"] = [gate]
        P = st["id_P"]
        rho = list(st.get("id_rho", [0.0] * 6))     # per band: mean e_k e_k-1, mean e_k^2, e_k-1
        if is_open:
            for b in range(2):
                band = xh if b == 0 else second
                e = band[n]
                for i in range(n):
                    e -= band[i] * c[i]
                if b == 1 and v.whitened and v.whitened_start == "high" and sig[1] < 0.0:
                    sig[1] = sig[0]
                s2 = e * e if sig[b] < 0.0 else sig[b] + a_sig * (e * e - sig[b])
                if s2 < F.SIGMA2_FLOOR:
                    s2 = F.SIGMA2_FLOOR
                sig[b] = s2
                if v.huber > 0.0 and abs(e) > v.huber * math.sqrt(s2):
                    s2 = abs(e) * math.sqrt(s2) / v.huber
                if v.T_rho > 0.0:
                    a_r = -math.expm1(-h / v.T_rho)
                    rho[3 * b] += a_r * (e * rho[3 * b + 2] - rho[3 * b])
                    rho[3 * b + 1] += a_r * (e * e - rho[3 * b + 1])
                    rho[3 * b + 2] = e
                    r1 = rho[3 * b] / rho[3 * b + 1] if rho[3 * b + 1] > 0.0 else 0.0
                    r1 = min(v.rho_max, max(0.0, r1))
                    s2 = s2 * (1.0 + r1) / (1.0 - r1)
                c, P = _rls(c, P, band, e, s2, lam, v.forgetting)
            if v.forgetting == "exponential":
                P = [p / lam for p in P]
            c, P = F.bound_and_project(cfg, c, P)
        out = {"id_lp": lp, "id_hp": hp, "id_lf": lf, "id_c": list(c), "id_P": list(P), "id_sig": sig,
               "id_g": st["id_g"], "id_hold": [hold]}
        out.update(extra)
        if v.T_rho > 0.0:
            out["id_rho"] = rho
        return out

    return identify


def _install(name: str) -> None:
    """Pool initialiser: the variant's identify in place of the product's (this process only)."""
    v = VARIANTS[name]
    if v is not None:
        cl.identify = make_identify(v)


def suite_signals(name: str, T: float = T_END, h: float = S.H):
    """(t, (theta_ref, omega_ref, alpha_ref), T_load) of the suite case ``load-ref-sSEED``."""
    from cosim.bench.suite import generated_case
    from cosim.signals import make_signal
    load, ref, seed = name.split("-")
    case = generated_case(load, ref, int(seed[1:]))
    t = np.arange(0.0, T + h / 2, h)
    strip = (lambda d: {k: val for k, val in d.items() if k != "targets"})
    rs, ls = make_signal(strip(case.sources[0])), make_signal(strip(case.sources[1]))
    reference = tuple(np.asarray(rs.value(t, o), float) for o in (0, 1, 2))
    return t, reference, np.asarray(ls.value(t, 0), float)


def _job(arg):
    kind, case, T = arg
    cfg = S.config("default (estimator = 1)")
    if kind == "dev":
        t, ref, L = S.make_case(*case, T=T)
        label = "-".join(map(str, case))
    else:
        t, ref, L = suite_signals(case, T)
        label = case
    rows, _ = S.simulate(cfg, t, ref, L)
    w = S.window(rows, T - 2.0, T)
    p = S.window(rows, 2.0, 10.0)
    return {"case": label, "friction": w["fric"], "load": w["load_scaled"], "lumped": w["lump"],
            "rms": w["rms"], "paper_friction": p["fric"]}


def run_set(variant: str, which: str, quick: bool = False) -> list[dict]:
    """Every case of ``which`` under ``variant`` (``quick``: the first two cases, 3 s)."""
    T = 3.0 if quick else T_END
    jobs = [("dev", c, T) for c in CASES] if which == "dev" else [
        ("suite", f"{l}-{r}-s{s}", T) for s in SEEDS[which] for l in LOADS for r in REFS]
    if quick:
        jobs = jobs[:2]
    with ProcessPoolExecutor(2, initializer=_install, initargs=(variant,)) as ex:
        return list(ex.map(_job, jobs))


def check_reimplementation() -> None:
    """The replacement with the product's settings gives the product's run bit for bit."""
    t, ref, L = S.make_case("paper", "paper", 0, T=3.0)
    cfg = S.config("default (estimator = 1)")
    product, _ = S.simulate(cfg, t, ref, L)
    saved = cl.identify
    cl.identify = make_identify(Variant())
    try:
        mine, _ = S.simulate(cfg, t, ref, L)
    finally:
        cl.identify = saved
    if not np.array_equal(product, mine):
        raise SystemExit("estimator_variants: the re-implementation differs from friction_id.identify")
    print("check: the re-implementation of the product's law is bit-identical on the paper case (3 s)")


def trace(spec: str, every: float = 1.5, T: float = T_END) -> None:
    """Print, every ``every`` s of a run of ``T`` s of the case, the coefficients, the AR
    polynomial (whitened variants), each band's residual variance and the gate: ``spec`` =
    ``VARIANT:CASE``. The product's law is back in place afterwards."""
    from afsmc_design_study import make_case
    from fmu_sources.servo.afsmc_fast import AfsmcKernel
    from fmu_sources.servo.plant_model import make_stepper, outputs
    variant, case = spec.split(":", 1)
    saved = cl.identify
    _install(variant)
    try:
        _trace(case, every, T, make_case, AfsmcKernel, make_stepper, outputs)
    finally:
        cl.identify = saved


def _trace(case, every, T, make_case, AfsmcKernel, make_stepper, outputs):
    if case.count("-") == 2 and case.rsplit("-", 1)[1].isdigit():
        r, l, sd = case.split("-")
        t, ref, L = make_case(r, l, int(sd), T=T)
    else:
        t, ref, L = suite_signals(case, T)
    cfg = S.config("default (estimator = 1)")
    kern, step, x, st = AfsmcKernel(cfg), make_stepper(S.P, 2.5e-4), (0.0,) * 4, cl.afsmc_initial_state(cfg)
    k_every = int(round(every / S.H))
    for k in range(len(t)):
        th, om, _, _ = outputs(x, 0.0, S.P)
        smp = kern.evaluate(st, ref[0][k], ref[1][k], ref[2][k], th, om)
        if k % k_every == 0:
            c, a = st["id_c"], st.get("id_a", [])
            print(f"t {t[k]:5.1f}  c " + " ".join(f"{v:8.3f}" for v in c) + "  ar " + " ".join(f"{v:7.4f}" for v in a)
                  + "  band variances " + " ".join(f"{v:.2e}" for v in st["id_sig"]) + f"  gate {st.get('id_gate', [cfg.friction_id.s_gate])[0]:.4f}")
        if k < len(t) - 1:
            st = kern.advance(st, smp, S.H)
            x = step(x, smp["u"], L[k], S.H)


def summary(rows: list[dict]) -> dict:
    f = [r["friction"] for r in rows]
    return {"n": len(rows), "misses": sum(x > LIMIT for x in f), "worst": max(f), "mean": float(np.mean(f)),
            "worst_load": max(r["load"] for r in rows),
            "missed": [(r["case"], round(r["friction"], 3)) for r in rows if r["friction"] > LIMIT]}


def render(results: dict) -> str:
    lines = ["# Friction-identification variants tried and not adopted (issue 19)", "",
             "Generated by `python benchmarks/estimator_variants.py`; do not edit. In-process closed "
             "loops of 30 s; friction nrmse over the converged window [28, 30] s; a miss is above "
             f"{LIMIT}. `dev`: the development set (19 cases); `train` / `test`: the standard suite's "
             "15 families on seeds 0-4 / 100-104.", "",
             "| variant | set | cases | misses | worst | mean | worst load (scaled) | worst rms tracking error [rad] | paper case: friction, paper window / converged | the misses |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key in sorted(results, key=lambda k: (list(VARIANTS).index(k.split("|")[0]), k.split("|")[1])):
        variant, which = key.split("|")
        rows = results[key]
        s = summary(rows)
        paper = next((r for r in rows if r["case"] == "paper-paper-0"), None)
        pc = f"{paper['paper_friction']:.3f} / {paper['friction']:.3f}" if paper else ""
        missed = ", ".join(f"`{c}` {f}" for c, f in s["missed"])
        lines.append(f"| {variant} | {which} | {s['n']} | {s['misses']} | {s['worst']:.3f} | {s['mean']:.4f} | "
                     f"{s['worst_load']:.3f} | {max(r['rms'] for r in rows):.2e} | {pc} | {missed} |")
    lines += ["", "Named cases (friction nrmse, converged window; blank: not run in that variant's sets):", "",
              "| variant | " + " | ".join(f"`{c}`" for c in NAMED) + " |",
              "| --- | " + " | ".join("---" for _ in NAMED) + " |"]
    for variant in VARIANTS:
        found = {r["case"]: r["friction"] for k, rows in results.items() if k.split("|")[0] == variant for r in rows}
        if found:
            lines.append(f"| {variant} | " + " | ".join(f"{found[c]:.3f}" if c in found else "" for c in NAMED) + " |")
    lines.append("")
    lines.append("Settings of the variants: " + "; ".join(
        f"`{k}`: " + (", ".join(f"{a}={b}" for a, b in asdict(v).items()) if v else "the product's law")
        for k, v in VARIANTS.items()) + ".")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--sets", default="dev,train,test")
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke test: --check, then the default and whitened variants on two development cases of 3 s")
    ap.add_argument("--trace", metavar="VARIANT:CASE", help="print one case's coefficients over time, then stop")
    ap.add_argument("--out", default=str(HERE / "results" / "estimator_variants.md"))
    a = ap.parse_args(argv)
    variants = [v for v in a.variants.split(",") if v]
    sets = [s for s in a.sets.split(",") if s]
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"--variants: unknown variant {v!r}; allowed: {', '.join(VARIANTS)}")
    for s in sets:
        if s not in ("dev", "train", "test"):
            ap.error(f"--sets: unknown set {s!r}; allowed: dev, train, test")
    if a.trace:
        if a.trace.split(":", 1)[0] not in VARIANTS or ":" not in a.trace:
            ap.error(f"--trace: expected VARIANT:CASE with VARIANT one of {', '.join(VARIANTS)}; got {a.trace!r}")
        trace(a.trace)
        return 0
    if a.quick:
        variants, sets = ["default", "whitened"], ["dev"]
    if a.check or a.quick:
        check_reimplementation()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    store = out.with_suffix(".json")
    results = json.loads(store.read_text()) if store.exists() else {}
    for v in variants:
        for s in sets:
            rows = run_set(v, s, a.quick)
            results[f"{v}|{s}"] = rows
            sm = summary(rows)
            print(f"{v:22s} {s:5s} misses {sm['misses']:2d}/{sm['n']} worst {sm['worst']:.3f} mean {sm['mean']:.4f}",
                  flush=True)
            store.write_text(json.dumps(results, indent=1))
    out.write_text(render(results))
    print(f"written: {out}")
    if a.quick:                  # the trace's own path, on 2 s of the paper case
        trace("whitened:paper-paper-0", every=1.0, T=2.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
