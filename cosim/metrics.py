"""Generic result measures (docs/design.md section 5), computed from recorded columns.

Contract: pure numpy functions of 1-D arrays; the window is every recorded row with
window_start <= t <= window_end (window_end None: to the last row; a row within 1e-9 of
either end counts as inside). Units are
those of the columns. NaN is returned where a measure is undefined (empty window, zero
reference RMS); ``json_safe`` turns NaN/inf into None for metrics.json.

``compute_metrics(spec, csv_path)`` evaluates a ``MetricsSpec`` from the file, block by
block (``StreamingMeasures``: sums of squares, maxima and the last sample carried from
block to block, so memory stays one block whatever the run length; equal to
``measures`` on the whole columns up to round-off):
  rms_tracking_error  = sqrt(mean((actual - reference)^2))             [unit of actual]
  max_tracking_error  = max(|actual - reference|)                       [unit of actual]
  control_tv_per_s    = sum(|diff(u)|) / (t_last - window_start)        [unit of u / s]
                        (t_last: the last row inside the window)
  <key>_nrmse         = rms(estimate - truth) / rms(truth)              [-], per estimate
  lumped_nrmse        = nrmse(sum of all estimates, sum of all truths)  [-], if any estimates

Where a measure is undefined it is NaN (null in metrics.json, the reason in
``measures_note``): every measure needs at least one row in the window, the total
variation at least ``MIN_TV_ROWS`` = 2 (a difference); an nrmse is undefined when the
truth is zero over the window to round-off: rms(truth) <= ``ZERO_RMS_REL`` (1e-9) times
the largest |truth| of every row given (the whole run), so that a one-row window at a
zero crossing of a sine load (10 sin(4 pi) = -4.9e-15 N.m at t = 2 s) gives null, not
3.7e+14.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .recorder import READ_BLOCK_ROWS, iter_column_blocks
from .system import MetricsSpec

WINDOW_TOL = 1e-9
#: rows the total variation per second needs in the window (one difference)
MIN_TV_ROWS = 2
#: an nrmse is undefined when rms(truth) over the window <= ZERO_RMS_REL * max |truth| of the run
ZERO_RMS_REL = 1e-9


def window_mask(t: np.ndarray, window_start: float, window_end: float | None = None) -> np.ndarray:
    """Boolean mask of the rows with window_start <= t (<= window_end if given), each
    end with a tolerance of 1e-9 relative."""
    t = np.asarray(t, dtype=float)
    tol = WINDOW_TOL * max(1.0, abs(window_start))
    m = t >= window_start - tol
    if window_end is not None:
        m &= t <= window_end + WINDOW_TOL * max(1.0, abs(window_end))
    return m


def rms(x: np.ndarray) -> float:
    """sqrt(mean(x^2)); NaN for an empty array."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def max_abs(x: np.ndarray) -> float:
    """max(|x|); NaN for an empty array."""
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x))) if x.size else math.nan


def nrmse(estimate: np.ndarray, truth: np.ndarray, scale: float | None = None) -> float:
    """rms(estimate - truth) / rms(truth); NaN if empty or if rms(truth) <= ZERO_RMS_REL *
    ``scale`` (the truth is zero to round-off; ``scale``: the largest |truth| of the run,
    default that of ``truth``; rms(truth) == 0 is always undefined)."""
    den = rms(truth)
    if scale is None:
        scale = max_abs(truth)
    if not den or math.isnan(den) or den <= ZERO_RMS_REL * scale:
        return math.nan
    return rms(np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)) / den


def total_variation_per_s(u: np.ndarray, t: np.ndarray, window_start: float,
                          window_end: float | None = None) -> float:
    """sum(|diff(u)|) over the window rows / (t_last - window_start) [unit of u per s]."""
    t = np.asarray(t, dtype=float)
    m = window_mask(t, window_start, window_end)
    if m.sum() < MIN_TV_ROWS:
        return math.nan
    length = float(t[m][-1]) - window_start
    if length <= 0:
        return math.nan
    return float(np.sum(np.abs(np.diff(np.asarray(u, dtype=float)[m])))) / length


def measures(spec: MetricsSpec, cols: dict[str, np.ndarray]) -> dict[str, float]:
    """All measures of ``spec`` from a dict of columns (must include 'time')."""
    t = cols["time"]
    m = window_mask(t, spec.window_start, spec.window_end)
    out: dict[str, float] = {}
    if spec.tracking:
        e = cols[spec.tracking[0]][m] - cols[spec.tracking[1]][m]
        out["rms_tracking_error"] = rms(e)
        out["max_tracking_error"] = max_abs(e)
    if spec.control:
        out["control_tv_per_s"] = total_variation_per_s(cols[spec.control], t, spec.window_start, spec.window_end)
    if spec.estimates:
        est_sum = np.zeros(int(m.sum()))
        tru_sum = np.zeros(int(m.sum()))
        lump_scale = np.zeros(len(t))
        for key, e in spec.estimates.items():
            est, tru = cols[e.estimate][m], cols[e.truth][m]
            out[f"{key}_nrmse"] = nrmse(est, tru, max_abs(cols[e.truth]))
            est_sum = est_sum + est
            tru_sum = tru_sum + tru
            lump_scale = lump_scale + np.asarray(cols[e.truth], dtype=float)
        out["lumped_nrmse"] = nrmse(est_sum, tru_sum, max_abs(lump_scale))
    return out


class StreamingMeasures:
    """The measures of :func:`measures`, accumulated over consecutive blocks of rows.

    ``add(cols)`` takes one block (dict of equal-length arrays with 'time'), ``result()``
    returns the measures of all blocks so far.
    """

    def __init__(self, spec: MetricsSpec):
        self.spec = spec
        self.n = 0
        self.e2 = 0.0
        self.e_max = math.nan
        self.tv = 0.0
        self.u_last = None
        self.t_last = math.nan
        keys = list(spec.estimates)
        self.d2 = dict.fromkeys(keys, 0.0)
        self.t2 = dict.fromkeys(keys, 0.0)
        self.lump_d2 = 0.0
        self.lump_t2 = 0.0
        self.scale = dict.fromkeys(keys, 0.0)      # max |truth| over every row added
        self.lump_scale = 0.0

    def add(self, cols: dict[str, np.ndarray]) -> None:
        spec = self.spec
        t = cols["time"]
        if spec.estimates and len(t):
            lump = 0.0
            for key, es in spec.estimates.items():
                truth = np.asarray(cols[es.truth], dtype=float)
                self.scale[key] = max(self.scale[key], float(np.max(np.abs(truth))))
                lump = lump + truth
            self.lump_scale = max(self.lump_scale, float(np.max(np.abs(lump))))
        m = window_mask(t, spec.window_start, spec.window_end)
        k = int(m.sum())
        if not k:
            return
        self.n += k
        self.t_last = float(t[m][-1])
        if spec.tracking:
            e = cols[spec.tracking[0]][m] - cols[spec.tracking[1]][m]
            self.e2 += float(np.dot(e, e))
            block_max = float(np.max(np.abs(e)))
            self.e_max = block_max if math.isnan(self.e_max) else max(self.e_max, block_max)
        if spec.control:
            u = np.asarray(cols[spec.control], dtype=float)[m]
            if self.u_last is not None:
                self.tv += abs(float(u[0]) - self.u_last)
            self.tv += float(np.sum(np.abs(np.diff(u))))
            self.u_last = float(u[-1])
        if spec.estimates:
            est_sum = np.zeros(k)
            tru_sum = np.zeros(k)
            for key, es in spec.estimates.items():
                est, tru = cols[es.estimate][m], cols[es.truth][m]
                d = est - tru
                self.d2[key] += float(np.dot(d, d))
                self.t2[key] += float(np.dot(tru, tru))
                est_sum += est
                tru_sum += tru
            d = est_sum - tru_sum
            self.lump_d2 += float(np.dot(d, d))
            self.lump_t2 += float(np.dot(tru_sum, tru_sum))

    def result(self) -> dict[str, float]:
        spec = self.spec
        out: dict[str, float] = {}

        def ratio(num, den, scale):
            # den = n rms(truth)^2: undefined at or below round-off zero (ZERO_RMS_REL)
            if not self.n or not den > 0 or math.sqrt(den / self.n) <= ZERO_RMS_REL * scale:
                return math.nan
            return math.sqrt(num / den)

        if spec.tracking:
            out["rms_tracking_error"] = math.sqrt(self.e2 / self.n) if self.n else math.nan
            out["max_tracking_error"] = self.e_max
        if spec.control:
            length = self.t_last - spec.window_start
            out["control_tv_per_s"] = self.tv / length if self.n >= MIN_TV_ROWS and length > 0 else math.nan
        if spec.estimates:
            for key in spec.estimates:
                out[f"{key}_nrmse"] = ratio(self.d2[key], self.t2[key], self.scale[key])
            out["lumped_nrmse"] = ratio(self.lump_d2, self.lump_t2, self.lump_scale)
        return out


class RecordedMeasures:
    """The measures of ``spec`` from the rows as a :class:`~cosim.recorder.CsvRecorder`
    writes them (its ``tap``), so that a run needs not read results.csv back.

    ``RecordedMeasures(spec, columns)`` (``columns``: the recorder's header; KeyError if one
    the spec needs is missing) is called with each written block (``(buf, n)``: the flat
    buffer and its count of complete rows); ``result()`` returns what
    :func:`compute_metrics` returns for the finished file, to the last bit: the same blocks
    (``READ_BLOCK_ROWS`` rows each from the first row), laid out as the file's reader lays
    them out (one C-ordered float64 array of the needed columns, a view per column), with
    the values the file reads back as (``'%.17g'`` round-trips every float exactly)."""

    def __init__(self, spec: MetricsSpec, columns: list[str]):
        self.acc = StreamingMeasures(spec)
        self.names = list(dict.fromkeys(["time"] + spec.columns()))
        pos = {c: i for i, c in enumerate(columns)}
        missing = [n for n in self.names if n not in pos]
        if missing:
            raise KeyError(missing[0])
        self.idx = [pos[n] for n in self.names]
        self.width = len(columns)
        self.block = READ_BLOCK_ROWS
        self.parts: list = []
        self.rows = 0

    def __call__(self, buf: list, n: int) -> None:
        if n <= 0:
            return
        self.parts.append(np.array(buf[: n * self.width], dtype=float).reshape(n, self.width)[:, self.idx])
        self.rows += n
        if self.rows >= self.block:
            data = np.concatenate(self.parts)
            while len(data) >= self.block:
                self._add(np.ascontiguousarray(data[: self.block]))
                data = data[self.block:]
            self.parts, self.rows = ([data] if len(data) else []), len(data)

    def _add(self, data: np.ndarray) -> None:
        self.acc.add({name: data[:, i] for i, name in enumerate(self.names)})

    def result(self) -> dict[str, float]:
        if self.parts:
            self._add(np.ascontiguousarray(np.concatenate(self.parts)))
            self.parts, self.rows = [], 0
        return self.acc.result()


def compute_metrics(spec: MetricsSpec | None, csv_path: str | Path) -> dict[str, float]:
    """Measures of ``spec`` read from a results.csv, block by block (only the needed columns)."""
    if spec is None:
        return {}
    acc = StreamingMeasures(spec)
    for block in iter_column_blocks(csv_path, ["time"] + spec.columns()):
        acc.add(block)
    return acc.result()


def measures_note(spec: MetricsSpec | None, stop_time: float, measures: dict[str, float]) -> str | None:
    """One line saying why measures are undefined (NaN, null in metrics.json), or None.

    A run that ends before the window start has no window at all; otherwise the
    undefined measures are named (a true signal that is zero over the whole window has
    no nrmse; a window of a single row has no total variation per second)."""
    if spec is None:
        return None
    if stop_time < spec.window_start - WINDOW_TOL * max(1.0, abs(spec.window_start)):
        return (f"no measures: the run ends at t = {stop_time:g} s, before the start of the measure window "
                f"t >= {spec.window_start:g} s (the system's [metrics] window_start); run past {spec.window_start:g} s")
    undefined = [k for k, v in measures.items() if isinstance(v, float) and math.isnan(v)]
    if undefined:
        window = (f"t >= {spec.window_start:g} s" if spec.window_end is None
                  else f"{spec.window_start:g} s <= t <= {spec.window_end:g} s")
        return (f"undefined over the window {window}: {', '.join(undefined)} (an nrmse needs a true signal "
                f"that is not zero over the window to round-off, rms(truth) > {ZERO_RMS_REL:g} max |truth|; "
                f"the total variation needs {MIN_TV_ROWS} rows or more in the window)")
    return None


def compute_metrics_windows(spec: MetricsSpec, csv_path: str | Path,
                            windows: dict[str, tuple[float, float | None]]) -> dict[str, dict[str, float]]:
    """The measures of ``spec`` over each named window ``(start, end or None)``, from one
    pass over the file: window name -> measures."""
    import dataclasses
    accs = {name: StreamingMeasures(dataclasses.replace(spec, window_start=float(a),
                                                        window_end=None if b is None else float(b)))
            for name, (a, b) in windows.items()}
    for block in iter_column_blocks(csv_path, ["time"] + spec.columns()):
        for acc in accs.values():
            acc.add(block)
    return {name: acc.result() for name, acc in accs.items()}


def json_safe(obj: Any) -> Any:
    """Replace non-finite floats by None, recursively (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
