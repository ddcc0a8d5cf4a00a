"""Fuzzy basis functions: normalised products of Gaussian memberships (paper eq. 1-4).

Plain numpy, no fuzzy-logic dependency and no knowledge of FMI.

For ``n`` inputs ``x = (x_1, ..., x_n)``, input ``i`` having ``m_i`` Gaussian
memberships with centres ``c_i^k`` and a common width ``sigma_i``::

    mu_i^k(x_i) = exp(-(x_i - c_i^k)^2 / (2 sigma_i^2))                      (Gaussian)

and one rule ``l = (k_1, ..., k_n)`` per point of the full grid (``M = prod m_i`` rules),
the fuzzy basis functions of eq. 4 are::

    xi_l(x) = prod_i mu_i^{k_i}(x_i) / sum_{l'} prod_i mu_i^{k'_i}(x_i)

and the fuzzy system of eq. 1-3 is ``y = theta^T xi(x)`` (centre-average defuzzification
with consequents ``theta``). On a full grid the denominator factorises,
``sum_l prod_i mu_i^{k_i} = prod_i sum_k mu_i^k``, so ``xi`` is the outer product of the
per-input normalised memberships; this module computes it that way, in the log domain,
so that an input far outside its partition (all memberships underflowing) still gives a
well-defined basis (the edge rule takes weight 1). Properties used by the controller and
checked by the tests: ``xi_l > 0``, ``sum_l xi_l = 1``, ``xi`` is C-infinity in ``x``.

Rules are flattened in C order (last input fastest): rule ``l = k_1 m_2 ... m_n + ... + k_n``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np


def gaussian(x, centre, width):
    """Gaussian membership exp(-(x - centre)^2 / (2 width^2)) (elementwise)."""
    r = (np.asarray(x, dtype=float) - centre) / width
    return np.exp(-0.5 * r * r)


def uniform_partition(low: float, high: float, count: int, overlap: float) -> Tuple[np.ndarray, float]:
    """Centres of ``count`` memberships evenly spaced on ``[low, high]`` and their width.

    The width is ``overlap`` times the spacing of the centres (``overlap = 0.5``: two
    neighbours cross at exp(-1/2) ~ 0.61). With ``count == 1`` there is one centre at the
    middle of the interval and the width is the interval's length (the single basis
    function is then the constant 1).
    """
    if count < 1:
        raise ValueError(f"a partition needs at least one membership, got {count}")
    if not (high > low):
        raise ValueError(f"empty interval [{low}, {high}]")
    if not overlap > 0.0:
        raise ValueError(f"overlap must be > 0, got {overlap}")
    if count == 1:
        return np.array([0.5 * (low + high)]), float(high - low)
    centres = np.linspace(low, high, int(count))
    return centres, float(overlap * (centres[1] - centres[0]))


def normalised_memberships(x: float, centres: np.ndarray, width: float) -> np.ndarray:
    """mu^k(x) / sum_k mu^k(x) for one input, computed stably in the log domain."""
    r = (float(x) - centres) / width
    log_mu = -0.5 * r * r
    log_mu = log_mu - log_mu.max()
    mu = np.exp(log_mu)
    return mu / mu.sum()


@dataclass(frozen=True)
class GaussianGrid:
    """A fuzzy basis on the full grid of Gaussian memberships of several inputs.

    Attributes:
        centres: one array of membership centres per input.
        widths: one Gaussian width per input (same unit as the input).
    """

    centres: Tuple[np.ndarray, ...]
    widths: Tuple[float, ...]

    def __post_init__(self):
        # plain-float copies for :meth:`basis` (numpy on arrays of 5-9 entries is slower
        # than Python); not fields: equality and the repr stay those of the arrays
        object.__setattr__(self, "_parts", tuple((tuple(float(v) for v in c), float(w))
                                                  for c, w in zip(self.centres, self.widths)))

    @classmethod
    def uniform(cls, spans: Sequence[Tuple[float, float]], counts: Sequence[int],
                overlap: float) -> "GaussianGrid":
        """Grid with ``counts[i]`` memberships evenly spaced on ``spans[i] = (low, high)``."""
        parts = [uniform_partition(lo, hi, n, overlap) for (lo, hi), n in zip(spans, counts)]
        return cls(tuple(c for c, _ in parts), tuple(w for _, w in parts))

    @property
    def shape(self) -> Tuple[int, ...]:
        """Number of memberships per input."""
        return tuple(len(c) for c in self.centres)

    @property
    def size(self) -> int:
        """Number of rules M (= number of basis functions)."""
        return int(np.prod(self.shape))

    def __call__(self, x: Sequence[float]) -> np.ndarray:
        """The basis vector xi(x) of eq. 4 (length :attr:`size`, sums to 1)."""
        if len(x) != len(self.centres):
            raise ValueError(f"expected {len(self.centres)} inputs, got {len(x)}")
        xi = np.ones(1)
        for xv, c, w in zip(x, self.centres, self.widths):
            xi = np.multiply.outer(xi, normalised_memberships(xv, c, w)).ravel()
        return xi

    def basis(self, x: Sequence[float]) -> List[float]:
        """:meth:`__call__` as a list of floats, in plain Python (the controller's fast path).

        The same operations in the same order as :func:`normalised_memberships` and the
        outer products, so it equals ``self(x)`` to a few ulp (math.exp against numpy's
        exp, a sequential against numpy's pairwise sum).
        """
        parts = self._parts
        if len(x) != len(parts):
            raise ValueError(f"expected {len(parts)} inputs, got {len(x)}")
        exp = math.exp
        xi = [1.0]
        for xv, (centres, w) in zip(x, parts):
            xv = float(xv)
            logs = []
            for c in centres:
                r = (xv - c) / w
                logs.append(-0.5 * r * r)
            top = max(logs)
            mu = [exp(v - top) for v in logs]
            total = 0.0
            for m in mu:
                total += m
            mu = [m / total for m in mu]
            xi = [a * m for a in xi for m in mu]
        return xi

    def odd_list(self, xi: Sequence[float]) -> List[float]:
        """:meth:`odd_part` for a list (same operations): (xi - xi[::-1]) / 2 elementwise."""
        return [0.5 * (a - b) for a, b in zip(xi, reversed(xi))]

    def mirror_index(self) -> np.ndarray:
        """Index of the rule mirrored through the grid centre, ``(k_i) -> (m_i - 1 - k_i)``.

        For a grid symmetric about the origin in every input, rule ``mirror_index()[l]``
        sits at ``-c_l``; ``xi(-x)[l] == xi(x)[mirror_index()[l]]``.
        """
        return np.arange(self.size)[::-1].copy()

    def odd_part(self, xi: np.ndarray) -> np.ndarray:
        """(xi(x) - xi(-x)) / 2 for a grid symmetric about the origin.

        A fuzzy system with odd consequents (``theta[mirror] = -theta``) is an odd function
        of ``x``; its gradient with respect to the consequents is this vector, and an
        adaptive law driven by it keeps odd consequents odd.
        """
        return 0.5 * (xi - xi[self.mirror_index()])


def fuzzy_output(weights: Sequence[float], xi: np.ndarray) -> float:
    """The fuzzy system output y = theta^T xi (eq. 3)."""
    return float(np.dot(np.asarray(weights, dtype=float), xi))


def is_symmetric(grid: GaussianGrid, tol: float = 1e-12) -> bool:
    """True when every input's centres are symmetric about 0."""
    return all(np.allclose(c, -c[::-1], atol=tol) for c in grid.centres)


__all__ = ["gaussian", "uniform_partition", "normalised_memberships", "GaussianGrid",
           "fuzzy_output", "is_symmetric"]
