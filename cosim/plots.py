"""Figures from a figures spec (matplotlib, Agg backend, PNG).

Contract: ``make_figures(figures, csv_path, out_dir)`` draws one PNG per ``FigureSpec``
into ``out_dir`` and returns the written paths. Each series is a recorded column or the
difference of two columns ("a.x - b.y"; no other expressions, nothing is eval'd).
x axis: "time [s]"; y axis: the figure's ``ylabel`` (which should carry the unit).
Only the needed columns are read from the CSV, block by block; a run of more than
``MAX_PLOT_BUCKETS`` rows is drawn from its min/max envelope (each bucket of consecutive
rows keeps its smallest and largest value, in time order), so chattering stays visible
and memory stays bounded for any run length.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .output import save_figure

from .recorder import READ_BLOCK_ROWS, count_rows, iter_column_blocks
from .system import FigureSpec

#: above this many rows, each series is drawn from the min/max of this many buckets
MAX_PLOT_BUCKETS = 5000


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
    rows = count_rows(csv_path)
    bucket = max(1, -(-rows // MAX_PLOT_BUCKETS))
    block = max(bucket, (READ_BLOCK_ROWS // bucket) * bucket)   # buckets never straddle blocks
    parts: list = [([], []) for _ in functions]
    for cols in iter_column_blocks(csv_path, ["time"] + list(columns), block):
        for (ts, ys), fn in zip(parts, functions):
            t, y = envelope(cols["time"], fn(cols), bucket)
            ts.append(t)
            ys.append(y)
    join = (lambda a: np.concatenate(a) if a else np.zeros(0))
    return [(join(ts), join(ys)) for ts, ys in parts]


def make_figures(figures: list[FigureSpec], csv_path: str | Path, out_dir: str | Path,
                 dpi: int = 120) -> list[Path]:
    if not figures:
        return []
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    series = [s for f in figures for s in f.series]
    curves = iter(read_decimated(csv_path, _series_columns(figures),
                                 [lambda c, s=s: series_values(s, c) for s in series]))
    out_dir = Path(out_dir)
    written = []
    for f in figures:
        fig, ax = plt.subplots(figsize=(7.0, 3.6))
        try:
            for s in f.series:
                t, y = next(curves)
                ax.plot(t, y, label=s.label, linewidth=1.0)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(f.ylabel)
            if f.title:
                ax.set_title(f.title)
            ax.grid(True, alpha=0.3)
            if len(f.series) > 1 or f.series[0].label:
                ax.legend(loc="best")
            fig.tight_layout()
            path = out_dir / f.file
            save_figure(fig, path, dpi=dpi)
            written.append(path)
        finally:
            plt.close(fig)
    return written
