"""Figures from a figures spec (matplotlib, Agg backend, PNG).

Contract: ``make_figures(figures, csv_path, out_dir, subtitle="")`` draws one PNG per
``FigureSpec`` into ``out_dir`` and returns the written paths; it is
``prepare_figures(figures, csv_path)`` (the file read once) then ``draw_figure`` per figure,
which a caller may also share out between processes; ``subtitle`` (what ran:
the system's name and the model of each instance, :func:`run_subtitle`) is printed under
every title. Each series is a recorded column or the
difference of two columns ("a.x - b.y"; no other expressions, nothing is eval'd).
x axis: "time [s]"; y axis: the figure's ``ylabel`` (which should carry the unit).
Only the needed columns are read from the CSV, block by block; a run of more than
``MAX_PLOT_BUCKETS`` rows is drawn from its min/max envelope (each bucket of consecutive
rows keeps its smallest and largest value, in time order), so chattering stays visible
and memory stays bounded for any run length.

A series that reverses direction at most of its samples (a chattering control input) would
draw as a solid block: it is drawn as a band (min to max per pixel column) with its mean
as a line, and a detail panel beside the figure shows the last ``DETAIL_ROWS`` rows of the
run at full resolution (:func:`chatters`, :func:`draw_series`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .output import save_figure

from .recorder import READ_BLOCK_ROWS, count_rows, iter_column_blocks
from .system import FigureSpec

#: above this many rows, each series is drawn from the min/max of this many buckets
MAX_PLOT_BUCKETS = 5000
#: a series that reverses direction at more than this fraction of its samples chatters
CHATTER_REVERSALS = 0.25
#: rows of the detail window of a chattering series (the end of the run)
DETAIL_ROWS = 100
#: columns of the band of a chattering series
BAND_COLUMNS = 700


def _series_columns(figures: list[FigureSpec]) -> list[str]:
    cols = []
    for f in figures:
        for s in f.series:
            a, b = s.operands()
            cols += [a] + ([b] if b else [])
    return cols


def series_values(series, cols: dict[str, np.ndarray]) -> np.ndarray:
    """Values of one SeriesSpec from a dict of columns."""
    a, b = series.operands()
    return cols[a] - cols[b] if b else cols[a]


def envelope(t: np.ndarray, y: np.ndarray, bucket: int) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of ``y(t)``: per run of ``bucket`` rows, the rows of its minimum and
    maximum, in time order (2 points per bucket; the input itself if ``bucket`` <= 1)."""
    if bucket <= 1 or len(y) <= 2:
        return t, y
    n = len(y)
    full = n // bucket
    idx = []
    if full:
        rows = y[: full * bucket].reshape(full, bucket)
        base = np.arange(full) * bucket
        i, j = base + rows.argmin(axis=1), base + rows.argmax(axis=1)
        idx.append(np.column_stack([np.minimum(i, j), np.maximum(i, j)]).ravel())
    if n > full * bucket:
        tail = y[full * bucket:]
        i, j = full * bucket + int(tail.argmin()), full * bucket + int(tail.argmax())
        idx.append(np.array([min(i, j), max(i, j)]))
    idx = np.concatenate(idx)
    return t[idx], y[idx]


def read_decimated(csv_path, columns: list[str], functions: list) -> list[tuple[np.ndarray, np.ndarray]]:
    """(time, values) of each ``function(cols)`` over a results.csv, read block by block and
    reduced to its :func:`envelope` when the file has more than MAX_PLOT_BUCKETS rows."""
    return read_curves(csv_path, columns, functions)[0]


def read_curves(csv_path, columns: list[str], functions: list, window_rows: int = 0):
    """(:func:`read_decimated`, :func:`read_window` with ``window_rows`` rows) of a results.csv
    in one pass over the file (the window: None for every function when ``window_rows`` is 0)."""
    rows = count_rows(csv_path)
    bucket = max(1, -(-rows // MAX_PLOT_BUCKETS))
    block = max(bucket, (READ_BLOCK_ROWS // bucket) * bucket)   # buckets never straddle blocks
    parts: list = [([], []) for _ in functions]
    last = None
    for cols in iter_column_blocks(csv_path, ["time"] + list(columns), block):
        for (ts, ys), fn in zip(parts, functions):
            t, y = envelope(cols["time"], fn(cols), bucket)
            ts.append(t)
            ys.append(y)
        if window_rows:
            last = _tail(last, cols, window_rows)
    join = (lambda a: np.concatenate(a) if a else np.zeros(0))
    curves = [(join(ts), join(ys)) for ts, ys in parts]
    if not window_rows:
        return curves, [None] * len(functions)
    if last is None:
        return curves, [(np.zeros(0), np.zeros(0)) for _ in functions]
    return curves, [(last["time"], fn(last)) for fn in functions]


def _tail(last: dict | None, cols: dict, rows: int) -> dict:
    """The last ``rows`` rows of the blocks read so far (``last``: those of the blocks before)."""
    if last is not None and len(cols["time"]) < rows:   # a short block: keep the tail of the one before
        cols = {k: np.concatenate([last[k], v]) for k, v in cols.items()}
    return {k: v[-rows:] for k, v in cols.items()}


def chatters(y: np.ndarray, min_rows: int = 1000) -> bool:
    """True when ``y`` has at least ``min_rows`` samples and reverses direction at more than
    CHATTER_REVERSALS of them (a line through it would fill the plot as a solid block)."""
    if len(y) < min_rows:
        return False
    d = np.sign(np.diff(np.asarray(y, dtype=float)))
    d = d[d != 0]
    return len(d) > 1 and float(np.mean(d[1:] != d[:-1])) > CHATTER_REVERSALS


def band(t: np.ndarray, y: np.ndarray, columns: int = BAND_COLUMNS):
    """(t, min, max, mean) of ``y`` over ``columns`` runs of consecutive samples."""
    k = max(1, -(-len(y) // columns))
    n = (len(y) // k) * k
    if n == 0:
        return t, y, y, y
    r = np.asarray(y[:n], dtype=float).reshape(-1, k)
    return np.asarray(t[:n]).reshape(-1, k).mean(axis=1), r.min(axis=1), r.max(axis=1), r.mean(axis=1)


def read_window(csv_path, columns: list[str], functions: list, rows: int = DETAIL_ROWS):
    """(time, values) of each ``function(cols)`` over the last ``rows`` rows of a results.csv
    (read block by block; memory is one block)."""
    last = None
    for cols in iter_column_blocks(csv_path, ["time"] + list(columns)):
        last = _tail(last, cols, rows)
    if last is None:
        return [(np.zeros(0), np.zeros(0)) for _ in functions]
    return [(last["time"], fn(last)) for fn in functions]


#: a figure shows its measure window in a panel of its own when the curves span less than
#: this fraction of their whole-run range there (a start-up transient hides the rest)
ZOOM_RANGE = 0.2
#: line styles of a figure's series in turn: a curve drawn over another stays visible
LINE_STYLES = ("-", "--", "-.", ":")


def with_measure_window(figures: list[FigureSpec], metrics) -> list[FigureSpec]:
    """``figures`` with ``zoom_from`` set to the measure window's start (``metrics``: a
    cosim.system.MetricsSpec or None)."""
    import dataclasses
    start = getattr(metrics, "window_start", None)
    if start is None:
        return list(figures)
    return [dataclasses.replace(f, zoom_from=float(start)) for f in figures]


def _zoom(f: FigureSpec, parts: list):
    """(t0, t1) of the measure window when the figure needs its own panel for it, else None:
    the window holds samples and the curves span there less than ZOOM_RANGE of their range."""
    if f.zoom_from is None:
        return None
    lo_all, hi_all, lo_w, hi_w, t_end = np.inf, -np.inf, np.inf, -np.inf, -np.inf
    for (t, y), _, _ in parts:
        if not len(t):
            continue
        finite = np.isfinite(y)
        if not finite.any():
            continue
        lo_all, hi_all = min(lo_all, float(np.min(y[finite]))), max(hi_all, float(np.max(y[finite])))
        w = finite & (t >= f.zoom_from)
        if w.sum() >= 2:
            lo_w, hi_w = min(lo_w, float(np.min(y[w]))), max(hi_w, float(np.max(y[w])))
            t_end = max(t_end, float(t[-1]))
    if not (hi_w > lo_w and hi_all > lo_all) or hi_w - lo_w >= ZOOM_RANGE * (hi_all - lo_all):
        return None
    return f.zoom_from, t_end


def draw_series(ax, t: np.ndarray, y: np.ndarray, label: str = "", color=None, linewidth: float = 1.0,
                linestyle: str = "-") -> bool:
    """Plot one series on ``ax``: a line, or for a chattering series its band and mean.
    Returns True when it drew a band."""
    if chatters(y):
        tb, lo, hi, mean = band(t, y)
        line, = ax.plot(tb, mean, color=color, linewidth=linewidth,
                        label=f"{label} (line: mean, band: min to max)" if label else "mean; band: min to max")
        ax.fill_between(tb, lo, hi, color=line.get_color(), alpha=0.3, linewidth=0)
        return True
    ax.plot(t, y, label=label or None, color=color, linewidth=linewidth, linestyle=linestyle)
    return False


def run_subtitle(system_name: str, models: dict) -> str:
    """What ran, for figure titles: the system's name and ``instance = model`` for each
    instance (``models``: instance -> model name)."""
    parts = [system_name.strip()] if system_name and system_name.strip() else []
    if models:
        parts.append(", ".join(f"{inst} = {model}" for inst, model in models.items()))
    return "; ".join(parts)


def variable_units(paths: dict) -> dict[str, str]:
    """``"instance.variable" -> unit`` from the modelDescriptions of ``paths`` (instance ->
    FMU file); variables without a unit are left out."""
    from fmpy import read_model_description
    units = {}
    for inst, path in paths.items():
        try:
            md = read_model_description(str(path))
        except Exception:                 # a figure never fails a run over a label
            continue
        for v in md.modelVariables:
            unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
            if unit:
                units[f"{inst}.{v.name}"] = unit
    return units


def _title(fig, ax, title: str, subtitle: str) -> None:
    if title:
        fig.suptitle(title, fontsize=11)
    if subtitle:
        ax.set_title(subtitle, fontsize=8, loc="left", color="0.3")


#: PNG zlib level: 1 writes a figure in a fraction of the time of the default 6, files about a
#: third larger (a figure is written once and looked at, not archived)
PNG_COMPRESS_LEVEL = 1


def _draw_figure(f: FigureSpec, parts: list, path: Path, dpi: int, subtitle: str) -> Path:
    """Draw one figure (its series' (curve, dense, detail window)) and write it to ``path``."""
    # figures as objects of their own on the Agg canvas: no pyplot (its import and its global
    # figure registry are not needed to write PNG files)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    windows = [w for _, _, w in parts]
    zax = None
    zoom = None
    if any(d for _, d, _ in parts):
        fig = Figure(figsize=(9.6, 3.9))
        ax, dax = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 1]})
    else:
        zoom = _zoom(f, parts)
        fig = Figure(figsize=(7.0, 6.0 if zoom else 3.9))
        if zoom:
            ax, zax = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3, 2]})
        else:
            ax = fig.subplots()
        dax = None
    FigureCanvasAgg(fig)
    for i, (s, ((t, y), _, _)) in enumerate(zip(f.series, parts)):
        draw_series(ax, t, y, s.label, color=f"C{i}", linestyle=LINE_STYLES[i % len(LINE_STYLES)])
    if zax is not None:
        t0, t1 = zoom
        for i, (s, ((t, y), _, _)) in enumerate(zip(f.series, parts)):
            w = t >= t0
            zax.plot(t[w], y[w], color=f"C{i}", linewidth=1.0, linestyle=LINE_STYLES[i % len(LINE_STYLES)])
        zax.set_xlim(t0, t1)
        zax.set_xlabel("time [s]")
        zax.set_ylabel(f.ylabel)
        zax.grid(True, alpha=0.3)
        zax.set_title(f"the measure window, t >= {t0:g} s, at its own scale", fontsize=8, loc="left", color="0.3")
        ax.axvline(t0, color="0.5", linewidth=0.8, linestyle=":")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f.ylabel)
    _title(fig, ax, f.title, subtitle)
    ax.grid(True, alpha=0.3)
    if dax is not None:
        for i, (s, (tw, yw)) in enumerate(zip(f.series, windows)):
            dax.plot(tw, yw, color=f"C{i}", linewidth=0.8, marker=".", markersize=2)
        if len(windows) and len(windows[0][0]):
            t0, t1 = float(windows[0][0][0]), float(windows[0][0][-1])
            ax.axvspan(t0, t1, color="0.5", alpha=0.25, linewidth=0)
            dax.set_title(f"detail: last {len(windows[0][0])} samples", fontsize=8, loc="right")
        dax.set_xlabel("time [s]")
        dax.grid(True, alpha=0.3)
        dax.tick_params(labelsize=8)
        dax.xaxis.set_major_locator(MaxNLocator(3))
    fig.tight_layout()
    fig.set_layout_engine(None)
    # the legend inside the axes, placed after the layout: the layout pass does not need its
    # extent, and its "best" place is searched once (at the draw), not twice
    if len(f.series) > 1 or f.series[0].label or dax is not None:
        ax.legend(loc="best", fontsize=8)
    save_figure(fig, path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return path


def prepare_figures(figures: list[FigureSpec], csv_path: str | Path) -> list[list]:
    """What each figure draws, read from a results.csv in one pass: per figure, per series,
    ``((t, y), dense, detail window)`` (the argument ``parts`` of :func:`draw_figure`)."""
    series = [s for f in figures for s in f.series]
    functions = [lambda c, s=s: series_values(s, c) for s in series]
    # the curves and the detail window of a chattering series in one pass over the file (the
    # window is read for every series, cheap next to the pass; used where a series chatters)
    curves, windows = read_curves(csv_path, _series_columns(figures), functions, DETAIL_ROWS)
    dense = [chatters(y) for _, y in curves]
    details = windows if any(dense) else [None] * len(series)
    parts_iter = iter(zip(curves, dense, details))
    return [[next(parts_iter) for _ in f.series] for f in figures]


def draw_figure(f: FigureSpec, parts: list, out_dir: str | Path, dpi: int = 120, subtitle: str = "") -> Path:
    """Draw one figure from its :func:`prepare_figures` parts into ``out_dir / f.file``."""
    from .boundary import child_file
    return _draw_figure(f, parts, child_file(out_dir, f.file, "figure file", (".png",)), dpi, subtitle)


def make_figures(figures: list[FigureSpec], csv_path: str | Path, out_dir: str | Path,
                 dpi: int = 120, subtitle: str = "") -> list[Path]:
    if not figures:
        return []
    prepared = prepare_figures(figures, csv_path)
    return [draw_figure(f, parts, out_dir, dpi, subtitle) for f, parts in zip(figures, prepared)]
