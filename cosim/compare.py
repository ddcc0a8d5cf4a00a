"""Run the same scenario with several controllers and tabulate the measures side by side.

``compare_controllers(system, controllers, out_dir, ...)`` runs one co-simulation per
controller (each in ``out_dir/<label>/``), then writes ``comparison.csv`` and
``comparison.md`` (one row per controller, one column per measure) and overlay figures
of the tracking error and of the control input: every controller on the same axes, at the
same scale (with the measure window at its own scale where the start-up hides it), which
show the size and the chattering of each law side by side (:func:`comparison_figures`).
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
from .plots import DETAIL_ROWS, chatters, read_curves, runs_subtitle, variable_units
from .system import System

MEASURES = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
            "friction_nrmse", "load_nrmse", "lumped_nrmse")
#: resolution of the overlay figures [dots per inch]
OVERLAY_DPI = 110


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


def _run_record(csv_path: Path) -> dict:
    """The metrics.json beside a run's results.csv ({} when it cannot be read)."""
    import json
    try:
        data = json.loads((Path(csv_path).parent / "metrics.json").read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _fmus(record: dict) -> dict:
    fmus = record.get("fmus")
    return {inst: f for inst, f in fmus.items() if isinstance(f, dict)} if isinstance(fmus, dict) else {}


def _run_units(csv_path: Path) -> dict:
    """Variable units of a run, from the FMUs its metrics.json names."""
    return variable_units({inst: f["path"] for inst, f in _fmus(_run_record(csv_path)).items() if "path" in f})


def overlay_plots(spec, unit) -> list:
    """(file, title, ylabel, series text, columns, value function) of each overlay figure of a
    comparison: the tracking error (``spec.tracking``: the two columns it is the difference of)
    and the control input (``spec.control``), for a ``MetricsSpec`` ``spec`` (None: none);
    ``unit(column)`` gives the axis label's unit text. Shared by :func:`comparison_figures`
    and a comparison's notebook display (cosim.notebook)."""
    plots = []
    if spec is not None and spec.tracking:
        what = f"{spec.tracking[0]} - {spec.tracking[1]}"
        plots.append(("compare_tracking_error.png", f"Tracking error ({what}) of each controller",
                      "error" + unit(spec.tracking[0]), what, list(spec.tracking),
                      lambda c: c[spec.tracking[0]] - c[spec.tracking[1]]))
    if spec is not None and spec.control:
        plots.append(("compare_control_input.png", f"Control input ({spec.control}) of each controller",
                      spec.control.split(".", 1)[-1] + unit(spec.control), spec.control, [spec.control],
                      lambda c: c[spec.control]))
    return plots


def comparison_figures(runs: Mapping[str, Path], system: System) -> list:
    """(file name, matplotlib Figure) of each overlay figure of the runs (label -> results.csv):
    the tracking error and the control input of every run on one shared axes, one colour and
    line style per run and a legend (cosim.plots.build_figure, as the run figures are drawn); a
    chattering series is drawn as a translucent band and its mean, with a detail panel of the
    end of the runs beside; where the start-up hides the measure window (metrics.window_start),
    a second panel shows the window at its own scale. The subtitle names the system and the
    model of each instance as each run ran it (from the runs' metrics.json); the axes' units
    come from the modelDescriptions. A run whose results lack a column is left out of the figure."""
    from .plots import build_figure, with_measure_window
    from .recorder import read_header
    from .system import FigureSpec, SeriesSpec

    spec = system.metrics
    records = {label: _run_record(csv_path) for label, csv_path in runs.items()}
    units = _run_units(next(iter(runs.values()))) if runs else {}
    unit = lambda col: f" [{units[col]}]" if col in units else ""
    subtitle = runs_subtitle(system.name, {label: {inst: str(f.get("model_name") or f.get("fmu") or "")
                                                   for inst, f in _fmus(r).items()}
                                           for label, r in records.items()})
    out = []
    for file, title, ylabel, what, columns, value in overlay_plots(spec, unit):
        drawn = {label: p for label, p in runs.items() if set(columns) <= set(read_header(p))}
        if not drawn:
            continue
        # the curve and the detail window of each run in one pass over its file
        parts = []
        for csv_path in drawn.values():
            (curve,), (window,) = read_curves(csv_path, columns, [value], DETAIL_ROWS)
            parts.append((curve, chatters(curve[1]), window))
        figure = FigureSpec(file=file, title=title, ylabel=ylabel,
                            series=[SeriesSpec(label=label, expr=what) for label in drawn])
        [figure] = with_measure_window([figure], spec)
        out.append((file, build_figure(figure, parts, subtitle, dpi=OVERLAY_DPI)))
    return out


def overlay_figures(runs: Mapping[str, Path], system: System, out_dir: Path) -> list:
    """Write the overlay figures of :func:`comparison_figures` into ``out_dir`` (PNG); return
    their paths."""
    from .plots import PNG_COMPRESS_LEVEL
    written = []
    for file, fig in comparison_figures(runs, system):
        path = Path(out_dir) / file
        save_figure(fig, path, dpi=OVERLAY_DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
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
