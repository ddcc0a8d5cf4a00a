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
draw as a solid block: it is drawn as a translucent band (min to max per pixel column) with
its mean as a line, and a detail panel beside the figure shows the last ``DETAIL_ROWS`` rows
of the run at full resolution (:func:`chatters`, :func:`draw_series`).

What a reader sees is built as a matplotlib Figure first (:func:`build_figure`, which
``cosim compare``'s overlays use too), then written: the series in colours and line styles
of their own; the measure window at its own scale in a second panel where the start-up
hides it (:func:`with_measure_window`); title and subtitle wrapped or shrunk to the figure's
width (:func:`fit_text`); the legend where it covers no data (:func:`place_legend`); tick
labels that carry their whole value, without an offset (:func:`plain_tick_labels`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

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
        line, = ax.plot(tb, mean, color=color, linewidth=linewidth, linestyle=linestyle,
                        label=f"{label} (line: mean, band: min to max)" if label else "mean; band: min to max")
        # translucent: curves drawn before or over it (another controller's) stay visible
        ax.fill_between(tb, lo, hi, color=line.get_color(), alpha=0.25, linewidth=0)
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


def runs_subtitle(system_name: str, models: Mapping[str, Mapping[str, str]]) -> str:
    """What ran in several runs (a comparison, a sweep), for their figures: the system's name
    and the model of each instance as each run ran it (``models``: run label -> instance ->
    model name, e.g. from the runs' metrics.json). An instance that ran the same model in every
    run is named once (``plant = TwoInertiaDrive``); one that differs lists the model of each
    run in the order of the runs, with the run's label where it is not the model's name
    (``controller = AFSMC, SMC, PID``; ``controller = LeadLag (mine), PID``)."""
    per_inst: dict[str, dict[str, str]] = {}
    for label, inst_models in models.items():
        for inst, model in inst_models.items():
            per_inst.setdefault(inst, {})[label] = model
    named = {}
    for inst, by_run in per_inst.items():
        if len(set(by_run.values())) == 1:
            named[inst] = next(iter(by_run.values()))
        else:
            named[inst] = ", ".join(model if model.lower() == label.lower() else f"{model} ({label})"
                                    for label, model in by_run.items())
    return run_subtitle(system_name, named)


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


#: smallest font size [pt] a title or subtitle is shrunk to before a word of it is broken
MIN_TITLE_SIZE = 6.0
#: the legend's place inside the axes, in the order they are tried; the first that covers no
#: drawn data is taken (else the y range is extended above the data to make room)
LEGEND_PLACES = ("upper right", "upper left", "lower left", "lower right", "center right", "center left",
                 "lower center", "upper center")


def plain_tick_labels(*axes) -> None:
    """Tick labels that each carry their whole value on the linear axes of ``axes``: no
    offset (``+2.129e1`` beside ticks 0.001-0.004) and no ``1e-5`` multiplier at the end of
    the axis, which a reader misses or misreads; a small value reads ``2.5e-5`` at its tick."""
    from matplotlib.ticker import ScalarFormatter

    class WholeValues(ScalarFormatter):
        def __init__(self):
            super().__init__(useOffset=False, useMathText=False)

        def __call__(self, x, pos=None):
            s = super().__call__(x, pos)
            # the power of ten the labels are scaled by (a private name since matplotlib 3.11)
            power = getattr(self, "_orderOfMagnitude", None)
            if power is None:
                power = self.orderOfMagnitude
            if not power or not s:
                return s
            return "0" if float(s.replace("\N{MINUS SIGN}", "-")) == 0 else self.fix_minus(f"{s}e{power}")

        def get_offset(self):
            return ""

    for ax in axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "linear":
                axis.set_major_formatter(WholeValues())


def _dollars(s: str) -> int:
    """Unescaped '$' in ``s`` (an even number > 0: matplotlib draws it as mathtext)."""
    return s.count("$") - s.count("\\$")


def _words(paragraph: str) -> list[str]:
    """The words of a line of a title, ``name = value`` kept as one (``plant = DCMotor``), and
    a mathtext span ``$...$`` never cut."""
    out: list[str] = []
    for token in paragraph.split():
        if out and (_dollars(out[-1]) % 2 or out[-1].endswith(" =") or token == "="):
            out[-1] = f"{out[-1]} {token}"
        else:
            out.append(token)
    return out


def fit_text(text, width: float, renderer, min_size: float = MIN_TITLE_SIZE) -> bool:
    """Wrap the matplotlib Text ``text`` at its spaces into lines at most ``width`` display
    units wide (``name = value`` kept on one line where it fits); a word wider than that
    shrinks the font (down to ``min_size``), and a word still wider at that size is broken.
    Returns True when the text or its size changed. The text as first given is kept
    (``fit_text`` again rewraps it, to another width).

    Words are measured at each size tried (a width does not scale with the font size:
    hinting rounds each glyph to whole pixels), each once per size; a line is the sum of its
    words and spaces, less 2 % for what kerning may add."""
    source = getattr(text, "_cosim_source", None)
    if source is None:
        source = text._cosim_source = (text.get_text(), text.get_fontsize(), {})
    paragraphs, size0, measured = source[0].split("\n"), source[1], source[2]
    prop = text.get_fontproperties().copy()

    def measure(s: str, size: float) -> float:       # display units, at ``size``
        key = (s, size)
        if key not in measured:
            n = _dollars(s)
            prop.set_size(size)
            measured[key] = renderer.get_text_width_height_descent(s, prop, ismath=bool(n and n % 2 == 0))[0]
        return measured[key]

    width = 0.98 * width
    size = size0
    while size > min_size and any(measure(w, size) > width for p in paragraphs for w in p.split()):
        size = max(min_size, size - 0.5)
    wide = lambda s: measure(s, size)
    space = wide("a a") - 2 * wide("a")
    lines = []
    for paragraph in paragraphs:
        line, line_width = "", 0.0
        for unit in _words(paragraph):
            for w in (unit.split() if wide(unit) > width and "$" not in unit else [unit]):
                while wide(w) > width and len(w) > 1 and "$" not in w:     # only at the smallest size
                    k = max((i for i in range(1, len(w)) if wide(w[:i]) <= width), default=1)
                    if line:
                        lines.append(line)
                    lines.append(w[:k])
                    line, line_width, w = "", 0.0, w[k:]
                if line and line_width + space + wide(w) > width:
                    lines.append(line)
                    line, line_width = w, wide(w)
                elif line:
                    line, line_width = f"{line} {w}", line_width + space + wide(w)
                else:
                    line, line_width = w, wide(w)
        lines.append(line)
    wrapped = "\n".join(lines)
    changed = wrapped != text.get_text() or size != text.get_fontsize()
    text.set_text(wrapped)
    text.set_fontsize(size)
    return changed


def _title(fig, ax, title: str, subtitle: str) -> None:
    if title:
        fig.suptitle(title, fontsize=11)
    if subtitle:
        ax.set_title(subtitle, fontsize=8, loc="left", color="0.3")


def fit_titles(fig, ax, renderer, right=None) -> bool:
    """Fit the figure's title into the figure's width and the subtitle of ``ax`` (its left
    title) into the width from the axes' left edge to ``right`` (a display x; default: the
    figure's right edge, less a margin), by :func:`fit_text`; True when one changed."""
    margin = 0.08 * fig.dpi
    changed = False
    if fig._suptitle is not None and fig._suptitle.get_text():
        changed |= fit_text(fig._suptitle, fig.bbox.width - 2 * margin, renderer)
    sub = ax._left_title                  # the subtitle: set_title(..., loc="left")
    if sub.get_text():
        edge = fig.bbox.x1 - margin if right is None else right
        changed |= fit_text(sub, edge - ax.get_position().x0 * fig.bbox.width, renderer)
    return changed


def _data_paths(ax) -> list:
    """(display path, filled) of what ``ax`` draws as data: its lines and bands (markers of
    its own, e.g. the measure window's start, are left out: gid "cosim-marker")."""
    from matplotlib.path import Path as MPath
    out = []
    for line in ax.get_lines():
        if line.get_gid() == "cosim-marker" or not line.get_visible():
            continue
        xy = np.asarray(line.get_xydata(), dtype=float)
        xy = xy[np.isfinite(xy).all(axis=1)]
        if len(xy):
            out.append((MPath(line.get_transform().transform(xy)), False))
    for coll in ax.collections:
        if coll.get_gid() == "cosim-marker":
            continue
        tr = coll.get_transform()
        for p in coll.get_paths():
            if len(p.vertices):
                out.append((MPath(tr.transform(p.vertices)), True))
    return out


def covers_data(legend, ax, renderer, paths: list | None = None) -> bool:
    """True when ``legend``'s box (with a small margin) meets a line or band drawn on ``ax``
    (``paths``: :func:`_data_paths` of ``ax`` as it is now, if known already)."""
    from matplotlib.transforms import Bbox
    box = legend.get_window_extent(renderer)
    pad = 0.02 * ax.figure.dpi
    box = Bbox.from_extents(box.x0 - pad, box.y0 - pad, box.x1 + pad, box.y1 + pad)
    return any(path.intersects_bbox(box, filled=filled) for path, filled in (_data_paths(ax) if paths is None else paths))


def _set_loc(legend, loc: str) -> None:
    if hasattr(legend, "set_loc"):              # matplotlib >= 3.8
        legend.set_loc(loc)
    else:
        legend._loc = type(legend).codes[loc]


def place_legend(ax, renderer, **kwargs):
    """A legend on ``ax`` where it covers no drawn data: the first of LEGEND_PLACES free of
    data, else the upper corner that needs the least room, made by extending the y range above
    the data (the data keep their shape; the axes get headroom). Call it once the layout is
    done (the places are measured in display units)."""
    legend = ax.legend(loc=LEGEND_PLACES[0], **kwargs)
    paths = _data_paths(ax)                     # the same for every place, at these limits
    for loc in LEGEND_PLACES:
        _set_loc(legend, loc)
        if not covers_data(legend, ax, renderer, paths):
            return legend
    lo, hi = ax.get_ylim()
    best = None
    for loc in ("upper right", "upper left"):
        _set_loc(legend, loc)
        for k in range(1, 41):
            ax.set_ylim(lo, hi + 0.05 * k * (hi - lo))
            if not covers_data(legend, ax, renderer):
                break
        if best is None or k < best[1]:
            best = (loc, k)
    _set_loc(legend, best[0])
    ax.set_ylim(lo, hi + 0.05 * best[1] * (hi - lo))
    return legend


#: PNG zlib level: 1 writes a figure in a fraction of the time of the default 6, files about a
#: third larger (a figure is written once and looked at, not archived)
PNG_COMPRESS_LEVEL = 1


def _legend_label(label: str, y: np.ndarray) -> str:
    """A series' legend entry; one that is 0 at every sample says so (the estimate of a
    controller without an estimator is drawn, as a line on the zero axis)."""
    y = np.asarray(y, dtype=float)
    if label and len(y) > 1 and np.all(y[np.isfinite(y)] == 0) and np.isfinite(y).any():
        return f"{label} (0 throughout)"
    return label


def build_figure(f: FigureSpec, parts: list, subtitle: str = "", dpi: float = 120):
    """The matplotlib Figure (on an Agg canvas, laid out, not written) of one figure spec
    from its series' ``((t, y), dense, detail window)`` (:func:`prepare_figures`):

    * the series on one axes, each in a colour and line style of its own, a chattering one
      as band and mean (:func:`draw_series`), with a detail panel of the last samples beside;
    * with ``f.zoom_from`` set and a start-up that hides the rest (:func:`_zoom`), a second
      panel below: the measure window at its own scale;
    * title and subtitle wrapped or shrunk to the figure's width (:func:`fit_titles`), the
      legend where it covers no data (:func:`place_legend`), tick labels without an offset
      (:func:`plain_tick_labels`).

    ``dpi``: the resolution the figure will be written at; laid out at it, the figure is
    not measured again when it is written."""
    # figures as objects of their own on the Agg canvas: no pyplot (its import and its global
    # figure registry are not needed to write PNG files)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    windows = [w for _, _, w in parts]
    dense = any(d for _, d, _ in parts)
    zoom = _zoom(f, parts)
    fig = Figure(figsize=(9.6 if dense else 7.0, 6.0 if zoom else 3.9), dpi=dpi)
    grid = fig.add_gridspec(2 if zoom else 1, 2 if dense else 1,
                            width_ratios=[3, 1] if dense else None, height_ratios=[3, 2] if zoom else None)
    ax = fig.add_subplot(grid[0, 0])
    dax = fig.add_subplot(grid[0, 1]) if dense else None
    zax = fig.add_subplot(grid[1, :]) if zoom else None
    FigureCanvasAgg(fig)
    style = lambda i: {"color": f"C{i}", "linestyle": LINE_STYLES[i % len(LINE_STYLES)]}
    for i, (s, ((t, y), _, _)) in enumerate(zip(f.series, parts)):
        draw_series(ax, t, y, _legend_label(s.label, y), **style(i))
    if zax is not None:
        t0, t1 = zoom
        for i, ((t, y), _, _) in enumerate(parts):
            w = t >= t0
            draw_series(zax, t[w], y[w], **style(i))
        zax.set_xlim(t0, t1)
        zax.set_xlabel("time [s]")
        zax.set_ylabel(f.ylabel)
        zax.grid(True, alpha=0.3)
        zax.set_title(f"the measure window, t >= {t0:g} s, at its own scale", fontsize=8, loc="left", color="0.3")
        ax.axvline(t0, color="0.5", linewidth=0.8, linestyle=":", gid="cosim-marker")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f.ylabel)
    _title(fig, ax, f.title, subtitle)
    ax.grid(True, alpha=0.3)
    if dax is not None:
        for i, (tw, yw) in enumerate(windows):
            if tw is not None:
                dax.plot(tw, yw, color=f"C{i}", linewidth=0.8, marker=".", markersize=2)
        shown = [w for w in windows if w is not None and len(w[0])]
        if shown:
            t0, t1 = float(shown[0][0][0]), float(shown[0][0][-1])
            ax.axvspan(t0, t1, color="0.5", alpha=0.25, linewidth=0, gid="cosim-marker")
            dax.set_title(f"detail: last {len(shown[0][0])} samples", fontsize=8, loc="right")
        dax.set_xlabel("time [s]")
        dax.grid(True, alpha=0.3)
        dax.tick_params(labelsize=8)
        dax.xaxis.set_major_locator(MaxNLocator(3))
    plain_tick_labels(*fig.axes)
    renderer = fig.canvas.get_renderer()
    # fitted to the axes as they will be (estimated), then checked on the layout; the subtitle
    # beside a detail panel ends where the main axes end (the panel's title is on its right)
    right = lambda: None if dax is None else ax.get_position().x1 * fig.bbox.width
    fit_titles(fig, ax, renderer, right=right())
    fig.tight_layout()
    if fit_titles(fig, ax, renderer, right=right()):
        fig.tight_layout()
    fig.set_layout_engine(None)
    # the legend inside the axes, placed after the layout: the layout pass does not need its
    # extent, and where it covers no data is measured on the axes as they are drawn
    if len(f.series) > 1 or f.series[0].label or dax is not None:
        place_legend(ax, renderer, fontsize=8)
    return fig


def _draw_figure(f: FigureSpec, parts: list, path: Path, dpi: int, subtitle: str) -> Path:
    """Draw one figure (:func:`build_figure`) and write it to ``path``."""
    save_figure(build_figure(f, parts, subtitle, dpi), path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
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
