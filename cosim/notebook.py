"""How a result shows itself in a Jupyter notebook: its measures as an HTML table, its key figure inline.

Contract: :func:`run_html`, :func:`comparison_html`, :func:`sweep_html` and :func:`bench_html`
take a :class:`~cosim.api.RunResult`, ``Comparison``, ``SweepResult`` or ``BenchResult`` (read
through their attributes only: this module does not import the API) and return one HTML
fragment; each class's ``_repr_html_`` calls its function, which Jupyter shows as the cell's
output.

* A value is shown to 4 significant digits, its full value (``repr``) in the cell's
  ``data-value`` and ``title`` (shown on hover); an undefined measure (None or NaN) as
  "undefined", with the run's note on why; a measure's unit, where the FMUs name it, beside it.
* Every text that comes from a file or a caller (system names, controller labels, parameter
  names, messages) is HTML-escaped: a label ``<script>`` shows as that text.
* The figure is a PNG inside the HTML (``<img src="data:image/png;base64,...">``): for a run,
  the system's figure of its tracking error (the paper's fig. 5), else its first figure; for a
  comparison, the overlay of every controller's tracking error; both are drawn in memory from
  the trajectories (matplotlib's Agg canvas, no pyplot, the process's backend unchanged, no
  file written), at ``DPI`` dots per inch. A sweep or a benchmark shows the figure its folder
  holds (a study kept in memory has none).
* Long tables show their first ``MAX_ROWS`` rows and say how many more there are.
* Nothing here raises: a figure that cannot be drawn is replaced by a one-line note, and a
  result that cannot be shown at all gives its ``repr`` and the reason.
"""
from __future__ import annotations

import base64
import functools
import html
import io
import math
import numbers
from pathlib import Path

import numpy as np

#: rows a table shows before "N more rows"
MAX_ROWS = 20
#: resolution of the inline figures [dots per inch]: about 560 x 310 pixels for a run's figure
DPI = 80
#: the first bytes of every PNG file
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: columns of summary.csv that describe how a case ran rather than what it measured
SWEEP_BOOKKEEPING = ("wall_time_s", "loop_time_s", "worker", "attempts")
#: measures of the benchmark summary (per window, median and worst over the cases)
BENCH_SUMMARY = ("rms_tracking_error", "control_tv_per_s", "lumped_nrmse")
#: characters of a message shown in a table cell (the whole message on hover)
MESSAGE_CHARS = 160

_STYLE = ("<style>.cosim-result table{border-collapse:collapse;margin:0.3em 0}"
          ".cosim-result td,.cosim-result th{padding:2px 8px;border-bottom:1px solid #ddd}"
          ".cosim-result td.num{text-align:right;font-family:monospace}"
          ".cosim-result .failed{color:#b00020;font-weight:bold}"
          ".cosim-result .note{color:#555;font-size:90%}</style>")


def esc(value) -> str:
    """``value`` as text, HTML-escaped (quotes too, so that it may stand in an attribute)."""
    return html.escape(str(value), quote=True)


def _undefined(v) -> bool:
    return v is None or (isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isnan(float(v)))


def value_text(v) -> str:
    """A value as a table shows it: a real number to 4 significant digits, None or NaN as
    "undefined", anything else as its text (not yet escaped)."""
    if _undefined(v):
        return "undefined"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return f"{float(v):.4g}"
    return str(v)


def cell(v, tag: str = "td") -> str:
    """One table cell: a number right-aligned with its full value in ``data-value`` and
    ``title``; a long text cut to MESSAGE_CHARS characters (the whole text in ``title``)."""
    if isinstance(v, numbers.Real) and not isinstance(v, bool):
        if _undefined(v):
            full = "nan"
        else:
            full = str(int(v)) if isinstance(v, numbers.Integral) else repr(float(v))
        return f'<{tag} class="num" data-value="{esc(full)}" title="{esc(full)}">{esc(value_text(v))}</{tag}>'
    if v is None:
        return f'<{tag} class="num" data-value="none">undefined</{tag}>'
    text = str(v)
    if len(text) > MESSAGE_CHARS:
        return f'<{tag} title="{esc(text)}">{esc(text[:MESSAGE_CHARS - 3])}...</{tag}>'
    return f"<{tag}>{esc(text)}</{tag}>"


def table(header, rows, max_rows: int = MAX_ROWS, what: str = "rows") -> str:
    """An HTML table of ``header`` (texts) and ``rows`` (lists of values, :func:`cell`); past
    ``max_rows`` rows, a note says how many more ``what`` the result holds."""
    rows = list(rows)
    head = "<tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>"
    body = "".join("<tr>" + "".join(cell(v) for v in r) + "</tr>" for r in rows[:max_rows])
    more = len(rows) - max_rows
    note = f'<p class="note">{more} more {esc(what)} ({len(rows)} in all)</p>' if more > 0 else ""
    return f'<div style="overflow-x:auto"><table><thead>{head}</thead><tbody>{body}</tbody></table></div>{note}'


def note(text: str) -> str:
    """A one-line note (escaped) under a table."""
    return f'<p class="note">{esc(text)}</p>'


def png_img(data: bytes, alt: str) -> str:
    """``<img>`` of a PNG given as bytes (refused unless it is one: ValueError)."""
    if not data.startswith(PNG_SIGNATURE):
        raise ValueError("not a PNG image")
    src = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
    return f'<img style="max-width:100%" alt="{esc(alt)}" src="{src}"/>'


def figure_png(fig) -> bytes:
    """A matplotlib Figure (on its own Agg canvas) as PNG bytes, written to memory (by
    :mod:`cosim.png` where it writes what savefig would, else by savefig)."""
    from .png import figure_bytes, save_options
    options = save_options(fig, {"format": "png", "dpi": DPI})
    if options is not None:
        return figure_bytes(fig, *options)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _guarded(draw, alt: str) -> str:
    """The image ``draw()`` returns (PNG bytes, or None for none), or a one-line note why not."""
    try:
        data = draw()
        return "" if data is None else png_img(data, alt)
    except Exception as e:                 # a notebook cell never fails over its figure
        return note(f"figure not shown: {type(e).__name__}: {' '.join(str(e).split())[:200]}")


def _shown(render):
    """Decorator: a function that never raises; past an error, the result's repr and why."""
    @functools.wraps(render)
    def safe(obj) -> str:
        try:
            return f'<div class="cosim-result">{_STYLE}{render(obj)}</div>'
        except Exception as e:
            try:
                text = repr(obj)
            except Exception:
                text = object.__repr__(obj)
            why = note(f"cannot show this result as HTML: {type(e).__name__}: {e}")
            return f'<div class="cosim-result">{why}<pre>{esc(text)}</pre></div>'
    return safe


# ---------------------------------------------------------------------- what ran, units
def _fmus(metrics: dict) -> dict:
    fmus = metrics.get("fmus")
    return {i: f for i, f in fmus.items() if isinstance(f, dict)} if isinstance(fmus, dict) else {}


def _models(metrics: dict) -> dict:
    """instance -> the model name of the FMU it ran."""
    return {i: str(f.get("model_name") or f.get("fmu") or "") for i, f in _fmus(metrics).items()}


def _units(metrics: dict) -> dict:
    """Variable units from the modelDescriptions of the FMUs a run's record names ({} where
    they are gone)."""
    from .plots import variable_units
    return variable_units({i: f["path"] for i, f in _fmus(metrics).items() if f.get("path")})


def _measure_unit(measure: str, spec, units: dict) -> str:
    """A measure's unit (cosim.sweep.plots.measure_unit: the sweep's axes are labelled alike),
    "" where it cannot be told: a unit is a label, never a reason not to show the table."""
    try:
        from .sweep.plots import measure_unit
        return measure_unit(measure, spec, units)
    except Exception:
        return ""


def _curve(t: np.ndarray, y: np.ndarray):
    """One series as cosim.plots.prepare_figures reads it from a file: ``((t, y), dense, window)``,
    (t, y) reduced to its min/max envelope past MAX_PLOT_BUCKETS rows, the last DETAIL_ROWS rows."""
    from .plots import DETAIL_ROWS, MAX_PLOT_BUCKETS, chatters, envelope
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    curve = envelope(t, y, max(1, -(-len(t) // MAX_PLOT_BUCKETS)))
    return curve, chatters(curve[1]), (t[-DETAIL_ROWS:], y[-DETAIL_ROWS:])


def key_figure(system):
    """The figure spec a run shows: the one whose series is the tracking error (actual -
    reference of the system's metrics), else the first; None for a system without figures."""
    figures = list(getattr(system, "figures", None) or [])
    tracking = getattr(getattr(system, "metrics", None), "tracking", None)
    if tracking:
        for f in figures:
            if any(s.operands() == tuple(tracking) for s in f.series):
                return f
    return figures[0] if figures else None


def _run_png(result):
    """The key figure of a run, drawn from its trajectories (PNG bytes; None without one)."""
    import dataclasses

    from .plots import build_figure, run_subtitle, series_values, with_measure_window
    f = key_figure(result.system)
    if f is None:
        return None
    traj = result.trajectories
    names = set(traj.dtype.names or ())
    drawn = [s for s in f.series if {c for c in s.operands() if c} <= names]
    if not drawn or "time" not in names or len(traj) == 0:
        raise ValueError(f"the results hold no column of {f.file}")
    cols = {c: traj[c] for s in drawn for c in s.operands() if c}
    parts = [_curve(traj["time"], series_values(s, cols)) for s in drawn]
    if not any(dense for _, dense, _ in parts):
        parts = [(c, d, None) for c, d, _ in parts]
    f = dataclasses.replace(f, series=drawn, title=f.title_of(drawn))
    [f] = with_measure_window([f], result.system.metrics)
    return figure_png(build_figure(f, parts, run_subtitle(result.system.name, _models(result.metrics)), dpi=DPI))


def _what_ran(system, metrics: dict) -> str:
    name = getattr(system, "name", "") or ""
    models = ", ".join(f"{i} = {m}" for i, m in _models(metrics).items())
    return "; ".join(esc(x) for x in (name, models) if x)


def _status(status: str) -> str:
    return f'<span class="{"" if status == "ok" else "failed"}">{esc(status or "unknown")}</span>'


# ---------------------------------------------------------------------- a run
@_shown
def run_html(result) -> str:
    """A RunResult: status (a failed run's message), steps and stop time, what ran (system
    name, instance = model), the measures (measure, value, unit) and the key figure."""
    m = result.metrics
    stop = f"t = {esc(value_text(m['stop_time']))} s" if "stop_time" in m else ""
    if result.status == "ok":
        steps = f"{result.steps} steps" + (f" to {stop}" if stop else "")
    else:
        steps = f"after {result.steps} steps" + (f" of a run to {stop}" if stop else "")
    what = _what_ran(result.system, m)
    head = (f"<p><b>cosim run</b>: {_status(result.status)}, {steps}" + (f" &mdash; {what}" if what else "") + "</p>")
    if result.status != "ok" and result.message:
        head += f'<p class="failed">{esc(result.message)}</p>'
    measures = result.measures
    units = _units(m) if measures else {}
    spec = getattr(result.system, "metrics", None)
    out = [head]
    if measures:
        out.append(table(["measure", "value", "unit"],
                         [[k, v, _measure_unit(k, spec, units)] for k, v in measures.items()], max_rows=len(measures)))
    if m.get("measures_note"):
        out.append(note(str(m["measures_note"])))
    if m.get("unfed_inputs"):
        out.append(note("inputs nothing feeds: " + ", ".join(map(str, m["unfed_inputs"]))))
    out.append(_guarded(lambda: _run_png(result), "key figure of the run"))
    if result.folder is not None:
        out.append(note(f"run folder: {result.folder}"))
    return "".join(out)


# ---------------------------------------------------------------------- a comparison
def _comparison_png(comparison):
    """The overlay of every controller's tracking error (cosim.compare's first overlay), from
    the trajectories (PNG bytes; None where the system defines no tracking)."""
    from .compare import overlay_plots
    from .plots import build_figure, runs_subtitle, with_measure_window
    from .system import FigureSpec, SeriesSpec
    results = comparison.results
    if not results:
        return None
    system = comparison.system
    units = _units(next(iter(results.values())).metrics)
    plots = overlay_plots(system.metrics, lambda col: f" [{units[col]}]" if col in units else "")
    if not plots:
        return None
    file, title, ylabel, what, columns, value = plots[0]
    drawn = {label: r for label, r in results.items() if {"time", *columns} <= set(r.columns)}
    if not drawn:
        raise ValueError(f"no run holds the columns {', '.join(columns)}")
    parts = [_curve(r["time"], value({c: r[c] for c in columns})) for r in drawn.values()]
    figure = FigureSpec(file=file, title=title, ylabel=ylabel,
                        series=[SeriesSpec(label=label, expr=what) for label in drawn])
    [figure] = with_measure_window([figure], system.metrics)
    subtitle = runs_subtitle(system.name, {label: _models(r.metrics) for label, r in results.items()})
    return figure_png(build_figure(figure, parts, subtitle, dpi=DPI))


@_shown
def comparison_html(comparison) -> str:
    """A Comparison: a row per controller (status, steps, each measure with its unit) and the
    overlay of the tracking errors."""
    from .compare import MEASURES
    results = comparison.results
    first = next(iter(results.values()), None)
    units = _units(first.metrics) if first is not None else {}
    spec = getattr(comparison.system, "metrics", None)
    header = ["controller", "status", "steps"] + [
        f"{m} [{u}]" if (u := _measure_unit(m, spec, units)) else m for m in MEASURES]
    rows = [[label, r.status, r.steps] + [r.metrics.get(m) for m in MEASURES] for label, r in results.items()]
    name = getattr(comparison.system, "name", "") or ""
    out = [f"<p><b>cosim compare</b>: {len(results)} controllers" + (f" &mdash; {esc(name)}" if name else "") + "</p>",
           table(header, rows, what="controllers")]
    for label, r in results.items():
        if r.status != "ok" and r.message:
            out.append(f'<p class="failed">{esc(label)}: {esc(r.message)}</p>')
    for text in dict.fromkeys(r.metrics.get("measures_note") for r in results.values()):
        if text:
            out.append(note(str(text)))
    out.append(_guarded(lambda: _comparison_png(comparison), "tracking error of each controller"))
    if comparison.folder is not None:
        out.append(note(f"comparison folder: {comparison.folder}"))
    return "".join(out)


# ---------------------------------------------------------------------- a sweep, a benchmark
def _rows(arr: np.ndarray, names) -> list[list]:
    """Rows of a structured array, the fields ``names``, as Python values."""
    return [[arr[n][i].item() for n in names] for i in range(len(arr))]


def _folder_png(figures, prefer: str):
    """The bytes of the first figure file whose name holds ``prefer``, else of the first one
    (None without any)."""
    paths = [Path(p) for p in figures or ()]
    if not paths:
        return None
    path = next((p for p in paths if prefer in p.name), paths[0])
    return path.read_bytes()


def _figure_or_note(result, prefer: str, kind: str) -> str:
    if result.folder is None:
        return note(f"figures: none in memory; a {kind} run with out=FOLDER draws them there")
    return _guarded(lambda: _folder_png(result.figures, prefer), f"{kind} figure")


@_shown
def sweep_html(sweep) -> str:
    """A SweepResult: cases and failed count, what varied, summary.csv (without its
    bookkeeping columns, first MAX_ROWS rows) and a figure from its folder."""
    d = sweep.description if isinstance(sweep.description, dict) else {}
    arr = sweep.summary
    names = [n for n in (arr.dtype.names or ()) if n not in SWEEP_BOOKKEEPING]
    if "message" in names and not sweep.failed:
        names.remove("message")
    varied = [str(g.get("name")) for key in ("grid", "random") for g in d.get(key) or () if isinstance(g, dict)]
    failed = sweep.failed
    head = ("<p><b>cosim sweep</b>" + (f" {esc(d['study'])}" if d.get("study") else "") + f": {len(arr)} cases, "
            + (f'<span class="failed">{failed} failed</span>' if failed else "0 failed")
            + (f"; varied: {esc(', '.join(varied))}" if varied else "") + "</p>")
    out = [head, table(names, _rows(arr, names))]
    out.append(_figure_or_note(sweep, "rms_tracking_error", "sweep"))
    if sweep.folder is not None:
        out.append(note(f"sweep folder: {sweep.folder}"))
    return "".join(out)


def bench_summary(bench) -> tuple[list[str], list[list]]:
    """Per controller (in the scorecard's order): runs, failed, and for each window and each of
    BENCH_SUMMARY the median over the cases it ran (ok), as (header, rows)."""
    arr = bench.scorecard
    fields = set(arr.dtype.names or ())
    windows = [w for w in (bench.windows or {"paper": None, "converged": None})
               if any(f.startswith(f"{w}_") for f in fields)]
    columns = [f"{w}_{m}" for w in windows for m in BENCH_SUMMARY if f"{w}_{m}" in fields]
    header = ["controller", "runs", "failed"] + [f"{c} (median)" for c in columns]
    rows = []
    for label in dict.fromkeys(arr["controller"].tolist()):
        sel = arr[arr["controller"] == label]
        ok = sel[sel["status"] == "ok"]
        failed = int(np.sum((sel["status"] != "ok") & (sel["status"] != "skipped")))
        medians = []
        for c in columns:
            v = ok[c][np.isfinite(ok[c])]
            medians.append(float(np.median(v)) if v.size else None)
        rows.append([label, len(sel), failed] + medians)
    return header, rows


@_shown
def bench_html(bench) -> str:
    """A BenchResult: suite, seeds, windows; per controller the medians of the scorecard; the
    whole scorecard (first MAX_ROWS rows, folded); a figure from its folder."""
    d = bench.description if isinstance(bench.description, dict) else {}
    arr = bench.scorecard
    windows = ", ".join(f"{w} [{value_text(a)}, {value_text(b)}] s" for w, (a, b) in bench.windows.items())
    head = ("<p><b>cosim bench</b>" + (f": suite {esc(d['suite'])}" if d.get("suite") else "")
            + (f", seeds {esc(d.get('seed_text') or d.get('seeds'))}" if d.get("seeds") is not None else "")
            + f", {len(arr)} runs" + (f"; windows: {esc(windows)}" if windows else "") + "</p>")
    names = list(arr.dtype.names or ())
    out = [head, table(*bench_summary(bench), what="controllers"),
           f"<details><summary>scorecard: {len(arr)} rows, {len(names)} columns</summary>"
           f"{table(names, _rows(arr, names))}</details>"]
    out.append(_figure_or_note(bench, "ratios", "benchmark"))
    if bench.folder is not None:
        out.append(note(f"benchmark folder: {bench.folder}"))
    return "".join(out)
