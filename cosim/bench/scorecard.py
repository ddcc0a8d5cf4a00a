"""The scorecard of ``cosim bench``: per-case measures, ratios to the baselines, per
controller median and worst; written as scorecard.csv, scorecard.md and figures.

scorecard.csv -- one row per (case, controller): ``case, family, load_family,
ref_family, seed, seed_set`` (train / test / other, empty for seedless cases),
``controller, status`` (ok / failed / skipped), ``message``, then for each window W
(``paper``, ``converged``) the measures ``W_rms_tracking_error`` [rad],
``W_max_tracking_error`` [rad], ``W_control_tv_per_s`` [V/s], ``W_friction_nrmse``,
``W_load_nrmse``, ``W_lumped_nrmse`` [-] and, for each baseline B run, the ratios
``W_rms_vs_B``, ``W_max_vs_B``, ``W_tv_vs_B`` = this controller's measure / B's on the
same case (< 1: better than B), and ``split_r2``: the share of the case's load explained by
the reference's position and velocity (cosim/bench/identifiability.py; from 0.9 on the case is
marked "split not identifiable": no estimator can tell such a load from friction by the data).
Empty cells: not available (failed run, no estimate output, zero denominator).

The summary (scorecard.md) gives per controller and window the median and the worst
(largest) value over the cases where the controller ran, and how many runs failed; a
failed run is counted, never silently dropped. The friction and load nrmse are summarised
over the cases whose split is identifiable, and listed for every case.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Iterable

from ..output import atomic_target, atomic_write_text, save_figure
from .identifiability import R2_LIMIT, identifiable

MEASURES = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
            "friction_nrmse", "load_nrmse", "lumped_nrmse")
UNITS = {"rms_tracking_error": "rad", "max_tracking_error": "rad", "control_tv_per_s": "V/s",
         "friction_nrmse": "-", "load_nrmse": "-", "lumped_nrmse": "-"}
RATIOS = {"rms": "rms_tracking_error", "max": "max_tracking_error", "tv": "control_tv_per_s"}
WINDOWS = ("paper", "converged")
CASE_COLUMNS = ["case", "family", "load_family", "ref_family", "seed", "seed_set", "controller", "status", "message"]


def measure_columns() -> list[str]:
    return [f"{w}_{m}" for w in WINDOWS for m in MEASURES]


def ratio_columns(baselines: Iterable[str]) -> list[str]:
    return [f"{w}_{r}_vs_{b}" for w in WINDOWS for b in baselines for r in RATIOS]


def _f(v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else math.nan


def build_rows(plan, results: dict[str, dict]) -> list[dict]:
    """Scorecard rows (dicts of floats/strings, NaN = n/a) in plan order.

    ``results``: run_id -> raw row (``status``, ``message``, ``W_measure`` strings).
    """
    rows = []
    by_case: dict[str, dict[str, dict]] = {}
    for run in plan.runs:
        raw = results.get(run.run_id)
        c = run.case
        row = {"case": c.name, "family": c.family, "load_family": c.load_family, "ref_family": c.ref_family,
               "seed": "" if c.seed is None else c.seed, "seed_set": plan.seed_set(c.seed),
               "controller": run.controller, "split_r2": plan.split_r2.get(c.name, math.nan)}
        if run.skipped:
            row.update(status="skipped", message=run.skipped)
        elif raw is None:
            row.update(status="missing", message="not run")
        else:
            message = raw.get("message", "")
            note = getattr(run, "note", "")
            row.update(status=raw.get("status", "failed"),
                       message=f"{note}; {message}" if note and message else (note or message))
        ok = row["status"] == "ok"
        for col in measure_columns():
            row[col] = _f(raw.get(col)) if ok and raw is not None else math.nan
        rows.append(row)
        by_case.setdefault(c.name, {})[run.controller] = row
    for row in rows:
        for b in plan.baselines:
            base = by_case[row["case"]].get(b)
            for w in WINDOWS:
                for r, m in RATIOS.items():
                    row[f"{w}_{r}_vs_{b}"] = _ratio(row[f"{w}_{m}"], base[f"{w}_{m}"] if base else math.nan)
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def write_csv(rows: list[dict], baselines: list[str], path: Path) -> None:
    cols = CASE_COLUMNS + measure_columns() + ratio_columns(baselines) + ["split_r2"]
    with atomic_target(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(r.get(c, "")) for c in cols])


def _stats(values: list[float]) -> tuple[float, float]:
    import numpy as np
    v = np.array([x for x in values if math.isfinite(x)])
    return (float(np.median(v)), float(v.max())) if v.size else (math.nan, math.nan)


def summary(rows: list[dict], controllers: list[str], baselines: list[str]) -> dict:
    """controller -> {"ok", "failed", "skipped", column -> (median, worst)}."""
    out = {}
    for lab in controllers:
        sel = [r for r in rows if r["controller"] == lab]
        d = {"runs": len(sel), "ok": sum(r["status"] == "ok" for r in sel),
             "failed": sum(r["status"] not in ("ok", "skipped") for r in sel),
             "skipped": sum(r["status"] == "skipped" for r in sel)}
        for col in measure_columns() + ratio_columns(baselines):
            d[col] = _stats([r.get(col, math.nan) for r in sel if r["status"] == "ok"])
        split = [r for r in sel if r["status"] == "ok" and identifiable(r.get("split_r2", math.nan)) is not False]
        d["identifiable"] = len(split)
        for w in WINDOWS:
            for m in ("friction_nrmse", "load_nrmse"):
                d[f"{w}_{m}_identifiable"] = _stats([r.get(f"{w}_{m}", math.nan) for r in split])
        out[lab] = d
    return out


def _g(v: float) -> str:
    return f"{v:.3g}" if isinstance(v, float) and math.isfinite(v) else "n/a"


def write_markdown(plan, rows: list[dict], path: Path, figures: list[Path]) -> None:
    ctrls = list(plan.controllers)
    stats = summary(rows, ctrls, plan.baselines)
    w = plan.windows
    seeds = "seedless" if not plan.case_seeds else f"seeds {plan.seed_label()}"
    lines = [f"# Controller scorecard: suite `{plan.suite}`", "",
             f"Generated by `cosim bench --suite {plan.suite} --seeds {plan.seed_text} --controllers "
             f"{' '.join(ctrls)} --stop-time {plan.stop_time:g}`.", "",
             f"- cases: {len(plan.cases)} ({seeds}); each run once for {plan.stop_time:g} s",
             f"- paper window: t in [{w['paper'][0]:g}, {w['paper'][1]:g}] s; converged window: "
             f"t in [{w['converged'][0]:g}, {w['converged'][1]:g}] s",
             f"- baselines: {', '.join(plan.baselines) or 'none'}; a ratio is the controller's measure over the "
             f"baseline's on the same case (< 1: better)",
             "- median and worst (largest) over the cases each controller ran; failed runs are counted apart", ""]
    lines += ["## Summary", ""]
    for win in WINDOWS:
        lines += [f"### {win} window (t in [{w[win][0]:g}, {w[win][1]:g}] s)", ""]
        head = ["controller", "ok / runs"]
        cols = []
        for m in ("rms_tracking_error", "max_tracking_error", "control_tv_per_s", "lumped_nrmse"):
            cols.append(f"{win}_{m}")
            head.append(f"{m} [{UNITS[m]}] median / worst")
        for b in plan.baselines:
            for r in ("rms", "tv"):
                cols.append(f"{win}_{r}_vs_{b}")
                head.append(f"{r} / {b} median / worst")
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for lab in ctrls:
            s = stats[lab]
            cells = [lab, f"{s['ok']} / {s['runs']}" + (f" ({s['failed']} failed)" if s["failed"] else "")
                     + (f" ({s['skipped']} skipped)" if s["skipped"] else "")]
            cells += [f"{_g(s[c][0])} / {_g(s[c][1])}" for c in cols]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    est_ctrls = [lab for lab in ctrls if any(math.isfinite(r.get("paper_friction_nrmse", math.nan))
                                             for r in rows if r["controller"] == lab)]
    if est_ctrls:
        n_not = sum(identifiable(plan.split_r2.get(c.name, math.nan)) is False for c in plan.cases)
        lines += ["### Friction and load estimates", "",
                  f"nrmse of each estimate against its true torque, median / worst over the cases whose split is "
                  f"identifiable ({len(plan.cases) - n_not} of {len(plan.cases)}; marked below where at least "
                  f"{R2_LIMIT:g} of the load's energy is a combination of theta_ref and omega_ref).", "",
                  "| controller | cases | " + " | ".join(f"{win} {m} median / worst" for win in WINDOWS
                                                     for m in ("friction_nrmse", "load_nrmse")) + " |",
                  "|" + "---|" * (2 + 2 * len(WINDOWS))]
        for lab in est_ctrls:
            s = stats[lab]
            cells = [lab, str(s["identifiable"])]
            cells += [f"{_g(s[f'{win}_{m}_identifiable'][0])} / {_g(s[f'{win}_{m}_identifiable'][1])}"
                      for win in WINDOWS for m in ("friction_nrmse", "load_nrmse")]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Per case (paper window | converged window)", "",
              "rms tracking error [rad] per controller; `x` = failed, `-` = skipped.", ""]
    head = ["case", "family"] + [f"{lab} paper" for lab in ctrls] + [f"{lab} converged" for lab in ctrls]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    by = {(r["case"], r["controller"]): r for r in rows}

    def cell(r, col):
        if r is None or r["status"] == "skipped":
            return "-"
        if r["status"] != "ok":
            return "x"
        return _g(r[col])

    for case in plan.cases:
        cells = [case.name, case.family]
        cells += [cell(by.get((case.name, lab)), "paper_rms_tracking_error") for lab in ctrls]
        cells += [cell(by.get((case.name, lab)), "converged_rms_tracking_error") for lab in ctrls]
        lines.append("| " + " | ".join(cells) + " |")
    if est_ctrls:
        lines += ["", "Friction and load nrmse per case (paper | converged window); `split` marks the cases "
                  "whose load is a function of the orbit (share of its energy explained by theta_ref and "
                  "omega_ref in brackets), where no estimator can tell it from friction by the data.", ""]
        head = ["case", "split"] + [f"{lab} {m} {win}" for lab in est_ctrls for m in ("friction", "load")
                                    for win in WINDOWS]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for case in plan.cases:
            r2 = plan.split_r2.get(case.name, math.nan)
            mark = {True: "", False: f"not identifiable ({r2:.2f})", None: "n/a"}[identifiable(r2)]
            cells = [case.name, mark]
            cells += [cell(by.get((case.name, lab)), f"{win}_{m}_nrmse") for lab in est_ctrls
                      for m in ("friction", "load") for win in WINDOWS]
            lines.append("| " + " | ".join(cells) + " |")
    bad = [r for r in rows if r["status"] not in ("ok",)]
    if bad:
        lines += ["", "## Runs that did not complete", ""]
        lines += [f"- {r['case']} / {r['controller']}: {r['status']}: {r['message']}" for r in bad]
    if figures:
        lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    lines += ["", "Columns of scorecard.csv: see `cosim bench --help` and cosim/bench/scorecard.py.", ""]
    atomic_write_text(path, "\n".join(lines))


# ---------------------------------------------------------------------- figures
def make_figures(plan, rows: list[dict], out: Path) -> list[Path]:
    """ratios.png (per controller: rms and TV ratio to each baseline, every case, log
    scale) and cases_<window>.png (rms, TV, lumped nrmse per case and controller, log)."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    import numpy as np

    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    def log_axis(ax):
        """Log y axis labelled with plain numbers: 1-2-5 ticks over up to 2 decades, else decades."""
        ax.set_yscale("log")
        lo, hi = ax.get_ylim()
        subs = (1.0, 2.0, 5.0) if hi / lo <= 300 else (1.0,)
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=subs))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())

    ctrls = list(plan.controllers)
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return []
    written = []
    colors = {lab: f"C{i}" for i, lab in enumerate(ctrls)}
    seeds = f", seeds {plan.seed_label()}" if plan.case_seeds else ""
    title = f"suite '{plan.suite}'{seeds}, {len(plan.cases)} cases"

    others = {b: [c for c in ctrls if c != b] for b in plan.baselines}
    panels = [(b, r) for b in plan.baselines if others[b] for r in ("rms", "tv")]
    if panels:
        fig, axes = plt.subplots(len(WINDOWS), len(panels), figsize=(3.6 * len(panels) + 0.8, 3.4 * len(WINDOWS)),
                                 squeeze=False)
        rng = np.random.default_rng(0)
        for i, win in enumerate(WINDOWS):
            for j, (b, r) in enumerate(panels):
                ax = axes[i, j]
                labs = others[b]
                for k, lab in enumerate(labs):
                    v = np.array([x[f"{win}_{r}_vs_{b}"] for x in ok if x["controller"] == lab])
                    v = v[np.isfinite(v) & (v > 0)]
                    if v.size:
                        ax.scatter(k + rng.uniform(-0.18, 0.18, v.size), v, s=10, alpha=0.6, color=colors[lab])
                        ax.plot([k - 0.3, k + 0.3], [np.median(v)] * 2, color="k", lw=2)
                ax.axhline(1.0, color="0.4", ls="--", lw=1)
                log_axis(ax)
                ax.set_xticks(range(len(labs)), labs)
                ax.set_xlim(-0.6, len(labs) - 0.4)
                name = "rms tracking error" if r == "rms" else "control total variation"
                ax.set_title(f"{name} / {b}'s\n{win} window [{plan.windows[win][0]:g}, {plan.windows[win][1]:g}] s",
                             fontsize=9)
                ax.set_ylabel("ratio (log; < 1 better than baseline)", fontsize=8)
                ax.grid(True, which="both", axis="y", alpha=0.3)
        fig.suptitle(f"Ratios to the baselines per case (bar = median) -- {title}", fontsize=10)
        fig.tight_layout()
        p = out / "ratios.png"
        save_figure(fig, p, dpi=110)
        plt.close(fig)
        written.append(p)

    names = [c.name for c in plan.cases]
    x = np.arange(len(names))
    by = {(r["case"], r["controller"]): r for r in ok}
    panels = [("rms_tracking_error", "rms tracking error [rad]"),
              ("control_tv_per_s", "control total variation [V/s]"),
              ("lumped_nrmse", "lumped estimate nrmse [-]")]
    for win in WINDOWS:
        fig, axes = plt.subplots(len(panels), 1, figsize=(max(7.0, 0.16 * len(names) + 3), 8.2), sharex=True)
        for ax, (m, label) in zip(axes, panels):
            for k, lab in enumerate(ctrls):
                v = np.array([by[(n, lab)][f"{win}_{m}"] if (n, lab) in by else np.nan for n in names])
                good = np.isfinite(v) & (v > 0)
                if good.any():
                    ax.plot(x[good], v[good], "o", ms=3.5, color=colors[lab], label=lab, alpha=0.85)
            log_axis(ax)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=8, ncol=len(ctrls), loc="best")
        axes[-1].set_xticks(x, names, rotation=90, fontsize=6 if len(names) > 30 else 8)
        axes[-1].set_xlim(-0.5, len(names) - 0.5)
        fig.suptitle(f"Per case, {win} window t in [{plan.windows[win][0]:g}, {plan.windows[win][1]:g}] s -- {title}",
                     fontsize=10)
        fig.tight_layout()
        p = out / f"cases_{win}.png"
        save_figure(fig, p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
