"""What a reader sees in a matplotlib Figure, measured independently of cosim.plots: how much of
the drawn data a legend covers, offset texts, texts cut off by the figure's edge."""
from __future__ import annotations

import numpy as np


def _dense(xy: np.ndarray, step: float = 1.0) -> np.ndarray:
    """The points of a polyline (display units) with points added so that consecutive points
    are at most ``step`` apart: a segment crossing a box is seen even with no vertex in it."""
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) < 2:
        return xy
    seg = np.diff(xy, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step).astype(int))
    parts = [xy[:-1][i] + seg[i] * np.linspace(0, 1, k, endpoint=False)[:, None] for i, k in enumerate(n)]
    return np.vstack(parts + [xy[-1:]])


def legend_hits(ax, renderer) -> int:
    """Points of the data lines of ``ax`` (its measure-window marker left out) and of the
    outlines of its bands that fall inside its legend's box, the lines sampled every display
    unit; 0 when the legend covers no data."""
    legend = ax.get_legend()
    assert legend is not None
    box = legend.get_window_extent(renderer)
    hits = 0
    paths = [line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
             for line in ax.get_lines() if line.get_gid() != "cosim-marker"]
    paths += [c.get_transform().transform(p.vertices) for c in ax.collections for p in c.get_paths()]
    for xy in paths:
        pts = _dense(np.asarray(xy, dtype=float))
        inside = (pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1)
        hits += int(inside.sum())
    return hits


def offset_texts(fig) -> list[str]:
    """The offset texts (``+2.129e1``, ``1e-5``) of every axis of ``fig``, once drawn."""
    fig.canvas.draw()
    return [t for ax in fig.axes for t in (ax.xaxis.get_offset_text().get_text(),
                                           ax.yaxis.get_offset_text().get_text()) if t]


def outside_figure(fig, texts) -> list[str]:
    """The texts (matplotlib Text objects) whose drawn extent leaves the figure's."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    out = []
    for t in texts:
        box = t.get_window_extent(renderer)
        if box.x0 < fig.bbox.x0 or box.x1 > fig.bbox.x1 or box.y0 < fig.bbox.y0 or box.y1 > fig.bbox.y1:
            out.append(t.get_text())
    return out
