"""Run the same scenario with several controllers and tabulate the measures side by side.

``compare_controllers(system, controllers, out_dir, ...)`` runs one co-simulation per
controller (each in ``out_dir/<label>/``), then writes ``comparison.csv`` and
``comparison.md`` (one row per controller, one column per measure) and overlay figures
of the tracking error and of the control input, which show the chattering of each law.
"""
from __future__ import annotations

import copy
import csv
import io
import math
from pathlib import Path
from typing import Callable, Mapping, Optional

from .master import run_system
from .output import atomic_write_text, save_figure
from .plots import DETAIL_ROWS, chatters, draw_series, read_curves, run_subtitle, variable_units
from .system import System

MEASURES = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
            "friction_nrmse", "load_nrmse", "lumped_nrmse")


def with_controller(system: System, fmu: str, instance: str = "controller") -> System:
    """Copy of ``system`` whose ``instance`` runs ``fmu`` (a built-in model name or a path).

    Parameters set on the old controller are dropped: another controller has other ones.
    """
    new = copy.deepcopy(system)
    spec = new.instances[instance]
    new.instances[instance] = type(spec)(fmu, {})
    new.swapped = set(new.swapped) | {instance}
    return new


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.4g}"


def write_table(rows: Mapping[str, Mapping], out_dir: Path, measures=MEASURES) -> tuple:
    """Write comparison.csv and comparison.md from label -> metrics; return both paths."""
    csv_path, md_path = out_dir / "comparison.csv", out_dir / "comparison.md"
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["controller", *measures])
    for label, m in rows.items():
        w.writerow([label, *("" if m.get(k) is None else repr(float(m[k])) for k in measures)])
    atomic_write_text(csv_path, buf.getvalue())
    lines = ["| controller | " + " | ".join(measures) + " |",
             "| --- |" + " --- |" * len(measures)]
    for label, m in rows.items():
        lines.append(f"| {label} | " + " | ".join(_fmt(m.get(k)) for k in measures) + " |")
    atomic_write_text(md_path, "\n".join(lines) + "\n")
    return csv_path, md_path


def _run_units(csv_path: Path) -> dict:
    """Variable units of a run, from the FMUs its metrics.json names."""
    import json
    try:
        fmus = json.loads((Path(csv_path).parent / "metrics.json").read_text()).get("fmus", {})
    except (OSError, ValueError):
        return {}
    return variable_units({inst: f["path"] for inst, f in fmus.items() if isinstance(f, dict) and "path" in f})


def overlay_figures(runs: Mapping[str, Path], system: System, out_dir: Path) -> list:
    """Tracking error and control input of every run, one panel per run on a shared time
    axis (PNG). A chattering series is drawn as band and mean, with a detail panel of the
    end of the run beside it (cosim.plots.draw_series); units from the modelDescriptions."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    spec = system.metrics
    units = _run_units(next(iter(runs.values()))) if runs else {}
    unit = lambda col: f" [{units[col]}]" if col in units else ""
    written = []
    plots = []
    if spec is not None and spec.tracking:
        plots.append(("compare_tracking_error.png", "Tracking error",
                      f"{spec.tracking[0]} - {spec.tracking[1]}", "error" + unit(spec.tracking[0]),
                      lambda c: c[spec.tracking[0]] - c[spec.tracking[1]], list(spec.tracking)))
    if spec is not None and spec.control:
        plots.append(("compare_control_input.png", "Control input", spec.control,
                      spec.control.split(".", 1)[-1] + unit(spec.control), lambda c: c[spec.control],
                      [spec.control]))
    subtitle = run_subtitle(system.name, {})
    for file, title, what, ylabel, value, columns in plots:
        # the curve and the detail window of each run in one pass over its file
        read = {label: read_curves(csv_path, columns, [value], DETAIL_ROWS) for label, csv_path in runs.items()}
        curves = {label: c[0] for label, (c, _) in read.items()}
        detail = any(chatters(y) for _, y in curves.values())
        ncols = 2 if detail else 1
        fig, axes = plt.subplots(len(runs), ncols, figsize=(9.6 if detail else 7.0, 2.0 * len(runs) + 0.9),
                                 squeeze=False, gridspec_kw={"width_ratios": [3, 1]} if detail else None)
        for row, label in enumerate(runs):
            ax = axes[row, 0]
            t, y = curves[label]
            banded = draw_series(ax, t, y, "", linewidth=0.7)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.set_title(f"{label}" + (" (line: mean, band: min to max)" if banded else ""), fontsize=9, loc="left")
            ax.grid(True, alpha=0.3)
            if row < len(runs) - 1:
                ax.tick_params(labelbottom=False)
            if detail:
                tw, yw = read[label][1][0]
                dax = axes[row, 1]
                dax.plot(tw, yw, linewidth=0.7, marker=".", markersize=2)
                dax.grid(True, alpha=0.3)
                dax.tick_params(labelsize=7)
                dax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(3))
                if len(tw):
                    ax.axvspan(float(tw[0]), float(tw[-1]), color="0.5", alpha=0.25, linewidth=0)
                    if row == 0:
                        dax.set_title(f"detail: last {len(tw)} samples", fontsize=8, loc="right")
                if row == len(runs) - 1:
                    dax.set_xlabel("time [s]")
        for row in range(len(runs) - 1):
            axes[row, 0].sharex(axes[-1, 0])
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(f"{title} ({what}) of each controller" + (f"\n{subtitle}" if subtitle else ""), fontsize=10)
        fig.tight_layout()
        path = out_dir / file
        save_figure(fig, path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def compare_controllers(system: System, controllers: Mapping[str, str], out_dir, *,
                        fmu_dir=None, progress_factory: Optional[Callable] = None,
                        figures: bool = True, backend: str = "fmi") -> dict:
    """Run ``system`` once per controller (label -> model name or FMU path).

    Returns label -> :class:`~cosim.master.RunResult`. Writes the table files and, if
    ``figures``, the overlay figures into ``out_dir``. ``progress_factory(label)`` may
    return a progress callback for that run (with a ``done()`` method).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    for label, fmu in controllers.items():
        progress = progress_factory(label) if progress_factory else None
        try:
            results[label] = run_system(with_controller(system, fmu), out_dir / label, fmu_dir=fmu_dir,
                                        progress=progress, figures=figures, backend=backend)
        finally:
            if progress is not None:
                progress.done()
    write_table({k: r.metrics for k, r in results.items()}, out_dir)
    if figures:
        overlay_figures({k: r.run_dir / "results.csv" for k, r in results.items()}, system, out_dir)
    return results
