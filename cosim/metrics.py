"""Generic result measures (DESIGN.md section 5), computed from recorded columns.

Contract: pure numpy functions of 1-D arrays; the window is every recorded row with
t >= window_start (a row within 1e-9 of the window start counts as inside). Units are
those of the columns. NaN is returned where a measure is undefined (empty window, zero
reference RMS); ``json_safe`` turns NaN/inf into None for metrics.json.

``compute_metrics(spec, csv_path)`` evaluates a ``MetricsSpec``:
  rms_tracking_error  = sqrt(mean((actual - reference)^2))             [unit of actual]
  max_tracking_error  = max(|actual - reference|)                       [unit of actual]
  control_tv_per_s    = sum(|diff(u)|) / (t_last - window_start)        [unit of u / s]
  <key>_nrmse         = rms(estimate - truth) / rms(truth)              [-], per estimate
  lumped_nrmse        = nrmse(sum of all estimates, sum of all truths)  [-], if any estimates
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .recorder import read_columns
from .system import MetricsSpec

WINDOW_TOL = 1e-9


def window_mask(t: np.ndarray, window_start: float) -> np.ndarray:
    """Boolean mask of the rows with t >= window_start (tolerance 1e-9 relative)."""
    t = np.asarray(t, dtype=float)
    tol = WINDOW_TOL * max(1.0, abs(window_start))
    return t >= window_start - tol


def rms(x: np.ndarray) -> float:
    """sqrt(mean(x^2)); NaN for an empty array."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def max_abs(x: np.ndarray) -> float:
    """max(|x|); NaN for an empty array."""
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x))) if x.size else math.nan


def nrmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """rms(estimate - truth) / rms(truth); NaN if rms(truth) == 0 or empty."""
    den = rms(truth)
    if not den or math.isnan(den):
        return math.nan
    return rms(np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)) / den


def total_variation_per_s(u: np.ndarray, t: np.ndarray, window_start: float) -> float:
    """sum(|diff(u)|) over the window rows / (t_last - window_start) [unit of u per s]."""
    t = np.asarray(t, dtype=float)
    m = window_mask(t, window_start)
    if m.sum() < 1:
        return math.nan
    length = float(t[m][-1]) - window_start
    if length <= 0:
        return math.nan
    return float(np.sum(np.abs(np.diff(np.asarray(u, dtype=float)[m])))) / length


def measures(spec: MetricsSpec, cols: dict[str, np.ndarray]) -> dict[str, float]:
    """All measures of ``spec`` from a dict of columns (must include 'time')."""
    t = cols["time"]
    m = window_mask(t, spec.window_start)
    out: dict[str, float] = {}
    if spec.tracking:
        e = cols[spec.tracking[0]][m] - cols[spec.tracking[1]][m]
        out["rms_tracking_error"] = rms(e)
        out["max_tracking_error"] = max_abs(e)
    if spec.control:
        out["control_tv_per_s"] = total_variation_per_s(cols[spec.control], t, spec.window_start)
    if spec.estimates:
        est_sum = np.zeros(int(m.sum()))
        tru_sum = np.zeros(int(m.sum()))
        for key, e in spec.estimates.items():
            est, tru = cols[e.estimate][m], cols[e.truth][m]
            out[f"{key}_nrmse"] = nrmse(est, tru)
            est_sum = est_sum + est
            tru_sum = tru_sum + tru
        out["lumped_nrmse"] = nrmse(est_sum, tru_sum)
    return out


def compute_metrics(spec: MetricsSpec | None, csv_path: str | Path) -> dict[str, float]:
    """Measures of ``spec`` read from a results.csv (only the needed columns are read)."""
    if spec is None:
        return {}
    cols = read_columns(csv_path, ["time"] + spec.columns())
    return measures(spec, cols)


def json_safe(obj: Any) -> Any:
    """Replace non-finite floats by None, recursively (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
