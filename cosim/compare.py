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
from .plots import read_decimated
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


def overlay_figures(runs: Mapping[str, Path], system: System, out_dir: Path) -> list:
    """Tracking error and control input of every run on shared axes (PNG)."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    spec = system.metrics
    written = []
    plots = []
    if spec is not None and spec.tracking:
        plots.append(("compare_tracking_error.png", "Tracking error", "error [rad]",
                      lambda c: c[spec.tracking[0]] - c[spec.tracking[1]],
                      list(spec.tracking)))
    if spec is not None and spec.control:
        plots.append(("compare_control_input.png", "Control input", "voltage [V]",
                      lambda c: c[spec.control], [spec.control]))
    for file, title, ylabel, value, columns in plots:
        fig, axes = plt.subplots(len(runs), 1, figsize=(7.0, 1.9 * len(runs) + 0.6), sharex=True,
                                 squeeze=False)
        for ax, (label, csv_path) in zip(axes[:, 0], runs.items()):
            (t, y), = read_decimated(csv_path, columns, [value])
            ax.plot(t, y, linewidth=0.6)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title}: {label}", fontsize=9)
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("time [s]")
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
