"""Figures of a sweep (``cosim sweep``, unless ``--no-figures``), from its summary rows.

* one varied parameter: every measure against it (``sweep_<name>.png``);
* a two-parameter grid: one heat map per measure, one panel per controller
  (``heatmap_<measure>.png``); a measure that spans more than a decade is coloured on a
  log scale, so that small values (a good controller's errors) are told apart too;
* random parameters: the distribution of every measure (``histograms.png``), with bins
  shared by the controllers (log-spaced when the values span more than a decade).

Axes carry units: a measure's from the columns its metrics spec names (tracking error in
the unit of the tracked output, control total variation in the control's unit per second,
nrmse dimensionless), a parameter's from its FMU's modelDescription or, for a signal field
``source.N.field``, from the input the signal feeds; tick labels carry their whole value (no
offset). Titles name the study, the system and the model each instance ran (the controllers
in turn), wrapped to the figure's width; the controllers' curves differ in colour, line style
and marker, and their legend covers no curve.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..output import save_figure
from ..plots import LINE_STYLES, fit_text, place_legend, plain_tick_labels, runs_subtitle, variable_units
from .execute import MEASURES

#: source fields whose unit is that of the fed input; the others have fixed units
_SIGNAL_VALUE_FIELDS = {"amplitude", "offset", "value", "before", "after"}
_SIGNAL_FIXED_UNITS = {"frequency": "Hz", "phase": "rad", "start": "s", "stop": "s", "step_time": "s"}
#: markers of the controllers' curves in turn (with cosim.plots.LINE_STYLES)
MARKERS = ("o", "s", "^", "D", "v")


def _num(r: dict, key: str) -> float:
    try:
        return float(r.get(key, ""))
    except ValueError:
        return math.nan


def measure_unit(measure: str, spec, units: dict) -> str:
    """Unit of a measure of ``spec`` (cosim.system.MetricsSpec), "" if unknown, "-" for ratios."""
    if measure.endswith("_nrmse"):
        return "-"
    if spec is None:
        return ""
    if measure in ("rms_tracking_error", "max_tracking_error") and spec.tracking:
        return units.get(spec.tracking[0], "")
    if measure == "control_tv_per_s" and spec.control:
        u = units.get(spec.control, "")
        return f"{u}/s" if u else "1/s"
    return ""


def parameter_unit(name: str, system, units: dict) -> str:
    """Unit of a varied parameter: ``inst.param`` from the modelDescription, ``source.N.field``
    from the field's meaning and the input the source feeds."""
    parts = name.split(".")
    if parts[0] == "source" and len(parts) == 3 and parts[1].isdigit():
        i, field = int(parts[1]) - 1, parts[2]
        if not 0 <= i < len(system.sources):
            return ""
        fed = [t for t, order in system.sources[i].targets.items() if order == 0]
        fed_unit = units.get(fed[0], "") if fed else ""
        if field in _SIGNAL_VALUE_FIELDS:
            return fed_unit
        if field == "slope":
            return f"{fed_unit}/s" if fed_unit else ""
        return _SIGNAL_FIXED_UNITS.get(field, "")
    return units.get(name, "")


def histogram_bins(values, count: int):
    """Bin edges shared by every controller's histogram: log-spaced when the values are
    positive and span more than a decade, else linear; (edges, log)."""
    import numpy as np
    lo, hi = float(np.min(values)), float(np.max(values))
    if hi <= lo:
        pad = 0.01 * (abs(lo) or 1.0)
        return np.linspace(lo - pad, hi + pad, 3), False
    log = lo > 0 and hi / lo > 10
    return (np.geomspace(lo, hi, count + 1) if log else np.linspace(lo, hi, count + 1)), log


def heatmap_norm(vmin: float, vmax: float):
    """Colour scale of a heat map: logarithmic when the values are positive and span more
    than a decade (error ratios, errors of very different controllers), else linear."""
    from matplotlib.colors import LogNorm, Normalize
    if vmin > 0 and vmax / vmin > 10:
        return LogNorm(vmin, vmax)
    return Normalize(vmin, vmax if vmax > vmin else vmin + 1.0)


def distinct_labels(values, digits: int = 3) -> list[str]:
    """The values as labels of at least ``digits`` significant digits and as many more (up to
    12) as tell different values apart (2, 2.001, 2.002: not 2, 2, 2)."""
    for d in range(digits, 13):
        labels = [f"{v:.{d}g}" for v in values]
        if len(set(labels)) == len(set(values)):
            return labels
    return labels


def _cell(v: float) -> str:
    """A heat-map cell's value: whole numbers from 100 up, two significant digits below."""
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.2g}"


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def make_figures(plan, rows: list[dict], out: Path) -> list[Path]:
    """Measure against parameter (1-D), heat maps (2-D grid), histograms (Monte Carlo), written
    into ``out`` (PNG, :func:`sweep_figures`); their paths."""
    written = []
    for name, fig, tight in sweep_figures(plan, rows):
        path = Path(out) / name
        save_figure(fig, path, dpi=110, **({"bbox_inches": "tight"} if tight else {}))
        written.append(path)
    return written


def _short(v: float, _pos=None) -> str:
    """A tick label of a log axis: 0.02, 500, 5e-5 (no 5x10^-5 in mathtext: labels stay apart)."""
    if v <= 0:
        return ""
    if 1e-3 <= v < 1e4:
        return f"{v:g}"
    mantissa, exponent = f"{v:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}".replace("-", "\N{MINUS SIGN}")


def log_tick_labels(axis) -> None:
    """Labels of a log axis that do not run into each other: within about a decade and a half,
    ticks at 1, 2 and 5 times each power of ten, labelled short (``5e-5``), and no labels on
    the minor ticks (matplotlib labels them all on a short log axis, in mathtext, overlapping)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    lo, hi = sorted(axis.get_view_interval())
    if lo > 0 and math.log10(hi / lo) <= 1.5:
        axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(_short))
    axis.set_minor_formatter(NullFormatter())


def _suptitle(fig, text: str) -> None:
    """The figure's title, wrapped (or shrunk) to the figure's width (cosim.plots.fit_text)."""
    fit_text(fig.suptitle(text, fontsize=9), fig.bbox.width - 0.16 * fig.dpi, fig.canvas.get_renderer())


def _figure(**kwargs):
    """A matplotlib Figure on an Agg canvas of its own (no pyplot: no global figure registry)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def sweep_figures(plan, rows: list[dict]) -> list[tuple]:
    """(file name, matplotlib Figure, whether it is written with a tight bounding box) of each
    figure of the sweep (see the module docstring); tick labels carry their whole value (no
    offset such as ``+2.129e1``: cosim.plots.plain_tick_labels)."""
    import numpy as np
    from matplotlib.colors import LogNorm
    from matplotlib.ticker import MaxNLocator

    design = plan.design
    labels = design.controllers or [None]
    ok = [r for r in rows if r.get("status") == "ok"]
    measures = [m for m in MEASURES if any(math.isfinite(_num(r, m)) for r in ok)]
    if not ok or not measures:
        return []
    first = next(iter(plan.variants))
    system = plan.variants[first]
    units = variable_units({inst: m.path for inst, m in plan.models[first].items()})
    m_label = {m: _label(m, measure_unit(m, system.metrics, units)) for m in measures}
    p_label = lambda name: _label(name, parameter_unit(name, system, units))
    # the system and the model each instance ran (the controller of each variant)
    what = runs_subtitle(system.name or "system", {label: {inst: m.model_name for inst, m in models.items()}
                                                    for label, models in plan.models.items()})

    def of(label):
        return [r for r in ok if label is None or r.get("controller") == label]

    def axis_format(ax, log: bool):
        if not log:
            ax.xaxis.set_major_locator(MaxNLocator(4))
        else:
            log_tick_labels(ax.xaxis)
        plain_tick_labels(ax)
        ax.tick_params(labelsize=8)

    written = []
    ncol = min(3, len(measures))
    nrow = math.ceil(len(measures) / ncol)
    safe = lambda s: "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in s)
    if design.random:
        fig = _figure(figsize=(4.4 * ncol, 3.3 * nrow + 0.9))
        axes = fig.subplots(nrow, ncol, squeeze=False)
        for ax, m in zip(axes.flat, measures):
            values = {label: np.array([v for v in (_num(r, m) for r in of(label)) if math.isfinite(v)])
                      for label in labels}
            allv = np.concatenate([v for v in values.values() if v.size])
            bins, log = histogram_bins(allv, min(40, max(8, int(2 * np.sqrt(allv.size)))))
            for label, v in values.items():
                if v.size:
                    ax.hist(v, bins=bins, alpha=0.6, label=label or "cases")
            if log:
                ax.set_xscale("log")
            axis_format(ax, log)
            ax.set_xlabel(m_label[m], fontsize=9)
            ax.set_ylabel("cases", fontsize=9)
            ax.grid(True, alpha=0.3)
        axes.flat[0].legend(fontsize=8)
        for ax in list(axes.flat)[len(measures):]:
            ax.set_visible(False)
        names = ", ".join(f"{r.name} ~ {r.dist.text}" for r in design.random)
        title = f"{plan.name}: distribution of each measure over {len(ok)} cases of {what}"
        _suptitle(fig, f"{title}. Random: {names}")
        fig.tight_layout()
        written.append(("histograms.png", fig, False))
    elif len(design.grid) == 1:
        axis = design.grid[0]
        fig = _figure(figsize=(4.4 * ncol, 3.3 * nrow + 0.6))
        axes = fig.subplots(nrow, ncol, squeeze=False)
        for ax, m in zip(axes.flat, measures):
            for i, label in enumerate(labels):
                pts = sorted((_num(r, axis.name), _num(r, m)) for r in of(label))
                if pts:     # a line style and marker each: equal curves stay told apart
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], linestyle=LINE_STYLES[i % len(LINE_STYLES)],
                            marker=MARKERS[i % len(MARKERS)], ms=3, label=label or m)
            if axis.log:
                ax.set_xscale("log")
            axis_format(ax, axis.log)
            ax.set_xlabel(p_label(axis.name), fontsize=9)
            ax.set_ylabel(m_label[m], fontsize=9)
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(measures):]:
            ax.set_visible(False)
        _suptitle(fig, f"{plan.name}: measures against {axis.name}; {what}")
        fig.tight_layout()
        fig.set_layout_engine(None)
        if design.controllers:      # after the layout: placed where it covers no curve
            place_legend(axes.flat[0], fig.canvas.get_renderer(), fontsize=8)
        written.append((f"sweep_{safe(axis.name)}.png", fig, False))
    elif len(design.grid) == 2:
        ax0, ax1 = design.grid
        for m in measures:
            fig = _figure(figsize=(4.4 * len(labels) + 1.4, 4.3), layout="constrained")
            axes = fig.subplots(1, len(labels), squeeze=False)
            grids = []
            for label in labels:
                z = np.full((len(ax1.values), len(ax0.values)), np.nan)
                for r in of(label):
                    try:
                        i = ax1.values.index(_num(r, ax1.name))
                        j = ax0.values.index(_num(r, ax0.name))
                    except ValueError:
                        continue
                    z[i, j] = _num(r, m)
                grids.append(z)
            finite = np.concatenate([g[np.isfinite(g)] for g in grids])
            vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            norm = heatmap_norm(vmin, vmax)
            log = isinstance(norm, LogNorm)
            for ax, label, z in zip(axes[0], labels, grids):
                im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", norm=norm, cmap="viridis")
                ax.set_xticks(range(len(ax0.values)), distinct_labels(ax0.values), fontsize=8)
                ax.set_yticks(range(len(ax1.values)), distinct_labels(ax1.values), fontsize=8)
                ax.set_xlabel(p_label(ax0.name), fontsize=9)
                ax.set_ylabel(p_label(ax1.name), fontsize=9)
                ax.set_title(label or m, fontsize=10)
                for (i, j), v in np.ndenumerate(z):
                    bright = np.isfinite(v) and float(norm(v)) > 0.6     # viridis is light at the top
                    ax.text(j, i, "fail" if not np.isfinite(v) else _cell(v), ha="center", va="center",
                            fontsize=7, color="k" if bright else "w")
            bar = fig.colorbar(im, ax=list(axes[0]), shrink=0.9)
            bar.set_label(m_label[m] + (" (log scale)" if log else ""), fontsize=9)
            if not log:
                plain_tick_labels(bar.ax)
            _suptitle(fig, f"{plan.name}: {m_label[m]} over {ax0.name} x {ax1.name}; {what}")
            written.append((f"heatmap_{m}.png", fig, True))
    return written
