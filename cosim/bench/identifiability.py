"""Can a case's load be told from friction at all? How much of it is a function of the orbit.

On a tracked orbit (theta ~ theta_ref, omega ~ omega_ref) a load that is a combination of the
reference's position and velocity is itself a function of the state, and so is friction: no
estimator can split the two from the data alone; whatever split it reports rests on its own
structure (the AFSMC's: a load in phase with the position is load, and friction is what
changes at reversals; docs/controller_design.md). The paper scenario is such a case:
``10 sin(2 pi t) = 200 theta_ref``.

``load_state_r2(system, start, end)`` evaluates the case's own signals (no run needed): the
source feeding ``plant.T_load`` and the one feeding ``controller.theta_ref`` (order 0) and its
velocity (order 1), on the system's step grid over ``[start, end]``, and returns the uncentred
coefficient of determination of the least-squares fit ``T_load ~ k1 theta_ref + k2 omega_ref``:
``|fit|^2 / |T_load|^2`` in [0, 1] (1: the load is exactly such a combination). NaN where the
system has no such sources or the load is zero. A case with ``r2 >= R2_LIMIT`` is marked
"split not identifiable" in the scorecard.
"""
from __future__ import annotations

import math

import numpy as np

from .suite import LOAD_TARGETS, REF_TARGETS

#: from this share of the load's energy explained by (theta_ref, omega_ref) on, the split is marked
R2_LIMIT = 0.9
LOAD_TARGET = next(iter(LOAD_TARGETS))                                  # the suite's load input
REFERENCE_TARGET = next(t for t, order in REF_TARGETS.items() if order == 0)  # its reference position


def _source(system, target: str):
    for src in system.sources:
        if target in src.targets:
            return src, int(src.targets[target])
    return None, 0


def load_state_r2(system, start: float, end: float) -> float:
    """Share of the load explained by the reference's position and velocity over [start, end]."""
    load, lo = _source(system, LOAD_TARGET)
    ref, ro = _source(system, REFERENCE_TARGET)
    if load is None or ref is None or ro != 0 or not (end > start):
        return math.nan
    h = system.step if system.step > 0 else 1e-3
    t = np.arange(start, end + 0.5 * h, h)
    L = np.asarray(load.make(system.base_dir).value(t, lo), dtype=float)
    sig = ref.make(system.base_dir)
    A = np.column_stack([np.asarray(sig.value(t, 0), dtype=float), np.asarray(sig.value(t, 1), dtype=float)])
    total = float(np.dot(L, L))
    if not total > 0 or not np.all(np.isfinite(A)):
        return math.nan
    coef, *_ = np.linalg.lstsq(A, L, rcond=None)
    fit = A @ coef
    return min(1.0, float(np.dot(fit, fit)) / total)


def identifiable(r2: float) -> bool | None:
    """True / False against :data:`R2_LIMIT`; None when unknown (NaN)."""
    if not math.isfinite(r2):
        return None
    return r2 < R2_LIMIT


__all__ = ["R2_LIMIT", "load_state_r2", "identifiable"]
