"""Signal shapes as plain scalar functions of time: the math of the signal FMUs.

Each function returns the signal (``order`` 0) or its exact first (1) or second (2) time
derivative at time ``t`` [s]. They are state-free: the value at ``t`` depends on ``t`` and
the parameters only. Discontinuities (step edges, ramp corners, table breakpoints)
contribute no Dirac terms: derivatives are the one-sided (right) derivative of the
piecewise formula.

The formulas are the same as those of ``cosim/signals.py`` (the master's built-in
sources); the FMUs cannot import that package (an FMU bundles only ``fmu_sources/servo``),
so the formulas are repeated here and ``tests/test_libcosim.py`` checks that both agree to
round-off on dense grids.
"""
from __future__ import annotations

import bisect
import math
import re
from typing import Sequence

NO_STOP = 1e300  #: ramp ``stop`` meaning "never stops"


def _order(order: int) -> int:
    if order not in (0, 1, 2):
        raise ValueError(f"derivative order must be 0, 1 or 2, got {order!r}")
    return order


def sine(t: float, amplitude: float, frequency: float, phase: float, offset: float, order: int = 0) -> float:
    """y = offset + A sin(2 pi f t + phase); d^n y/dt^n = A (2 pi f)^n sin(... + n pi/2)."""
    _order(order)
    w = 2.0 * math.pi * frequency
    arg = w * t + phase
    if order == 0:
        return offset + amplitude * math.sin(arg)
    if order == 1:
        return amplitude * w * math.cos(arg)
    return -amplitude * w * w * math.sin(arg)


def step(t: float, time: float, before: float, after: float, order: int = 0) -> float:
    """y = before for t < time, after for t >= time; derivatives 0."""
    _order(order)
    if order > 0:
        return 0.0
    return before if t < time else after


def ramp(t: float, start: float, slope: float, offset: float, stop: float = NO_STOP, order: int = 0) -> float:
    """y = offset + slope (clip(t, start, stop) - start); dy/dt = slope on [start, stop)."""
    _order(order)
    if order == 0:
        return offset + slope * (min(max(t, start), stop) - start)
    if order == 1:
        return slope if start <= t < stop else 0.0
    return 0.0


def constant(t: float, value: float, order: int = 0) -> float:
    """y = value; derivatives 0."""
    _order(order)
    return value if order == 0 else 0.0


def table(t: float, times: Sequence[float], values: Sequence[float], hold: bool = False,
          order: int = 0) -> float:
    """Tabulated signal, ``times`` strictly increasing.

    Linear: interpolation, held constant outside the table; dy/dt = slope of the segment
    containing t (0 outside), d2y/dt2 = 0. Hold (zero-order hold): y = values[i] for
    times[i] <= t < times[i+1], values[0] before the table; derivatives 0.
    """
    _order(order)
    n = len(times)
    i = bisect.bisect_right(times, t) - 1          # times[i] <= t < times[i+1]
    if hold:
        if order > 0:
            return 0.0
        return float(values[min(max(i, 0), n - 1)])
    if order == 2:
        return 0.0
    if order == 1:
        if n < 2 or i < 0 or i >= n - 1:
            return 0.0
        return (values[i + 1] - values[i]) / (times[i + 1] - times[i])
    if i < 0:
        return float(values[0])
    if i >= n - 1:
        return float(values[-1])
    # same operations as numpy.interp: slope * (t - t_i) + y_i
    slope = (values[i + 1] - values[i]) / (times[i + 1] - times[i])
    return slope * (t - times[i]) + values[i]


#: a number of a table text: optional sign, ASCII digits, optional fraction and exponent
#: (the master's table CSV reads the same syntax, cosim/signals.py); not ``1_0``, not
#: Arabic-Indic or full-width digits, which Python's float() would read
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
#: the words float() reads that are not finite
_NON_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)\Z", re.IGNORECASE)
#: what separates the two numbers of a point: spaces, tabs, commas (a CR of a CRLF line too)
_BLANKS = re.compile(r"[ \t\r,]+")


def _quote(text: str, limit: int = 80) -> str:
    r = repr(text)
    return r if len(r) <= limit else f"{r[:limit]}... ({len(text)} characters)"


def parse_table(text: str) -> tuple[list, list]:
    """Parse ``"t0 y0; t1 y1; ..."`` (pairs separated by ';' or newlines, numbers by ',',
    spaces or tabs; a number is an optional sign, ASCII digits, an optional fraction and
    exponent). Raises ValueError naming the problem (empty, malformed, non-finite, time not
    strictly increasing), quoting the point shortened to 80 characters."""
    times: list = []
    values: list = []
    for k, chunk in enumerate(text.replace("\n", ";").split(";"), start=1):
        chunk = chunk.strip(" \t\r")
        if not chunk:
            continue
        cells = [c for c in _BLANKS.split(chunk) if c]
        if len(cells) != 2:
            raise ValueError(f"table point #{k} {_quote(chunk)}: expected 'time value'")
        if not all(_NUMBER.match(c) or _NON_FINITE.match(c) for c in cells):
            raise ValueError(f"table point #{k} {_quote(chunk)}: numbers expected") from None
        t, v = float(cells[0]), float(cells[1])
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ValueError(f"table point #{k} {_quote(chunk)}: non-finite value")
        if times and t <= times[-1]:
            raise ValueError(f"table point #{k}: time {t!r} is not greater than the previous time {times[-1]!r}")
        times.append(t)
        values.append(v)
    if not times:
        raise ValueError("table has no points")
    return times, values


def format_table(times: Sequence[float], values: Sequence[float]) -> str:
    """Inverse of :func:`parse_table`, exact (repr of the floats)."""
    return "; ".join(f"{float(t)!r} {float(v)!r}" for t, v in zip(times, values))
