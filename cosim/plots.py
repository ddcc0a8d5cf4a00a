"""Figures from a figures spec (matplotlib, Agg backend, PNG).

Contract: ``make_figures(figures, csv_path, out_dir)`` draws one PNG per ``FigureSpec``
into ``out_dir`` and returns the written paths. Each series is a recorded column or the
difference of two columns ("a.x - b.y"; no other expressions, nothing is eval'd).
x axis: "time [s]"; y axis: the figure's ``ylabel`` (which should carry the unit).
Only the needed columns are read from the CSV.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .recorder import read_columns
from .system import FigureSpec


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


def make_figures(figures: list[FigureSpec], csv_path: str | Path, out_dir: str | Path,
                 dpi: int = 120) -> list[Path]:
    if not figures:
        return []
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    cols = read_columns(csv_path, ["time"] + _series_columns(figures))
    t = cols["time"]
    out_dir = Path(out_dir)
    written = []
    for f in figures:
        fig, ax = plt.subplots(figsize=(7.0, 3.6))
        try:
            for s in f.series:
                ax.plot(t, series_values(s, cols), label=s.label, linewidth=1.0)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(f.ylabel)
            if f.title:
                ax.set_title(f.title)
            ax.grid(True, alpha=0.3)
            if len(f.series) > 1 or f.series[0].label:
                ax.legend(loc="best")
            fig.tight_layout()
            path = out_dir / f.file
            fig.savefig(path, dpi=dpi)
            written.append(path)
        finally:
            plt.close(fig)
    return written
