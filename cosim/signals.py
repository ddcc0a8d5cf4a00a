"""Signal sources that feed FMU inputs.

Contract: every signal is an immutable object with a vectorised method
``value(t, order=0)`` returning the signal (order 0) or its exact first (1) or second (2)
time derivative at time(s) ``t`` [s] as a float or a numpy array of the shape of ``t``.
Units are those of the fed input (order 0), per second (order 1), per second squared
(order 2). Discontinuities (step edges, ramp corners, table breakpoints) contribute no
Dirac terms: derivatives are the one-sided (right) derivative of the piecewise formula.

``make_signal(spec, base_dir)`` builds a signal from the data of a system file (a dict
with ``kind`` = sine | step | ramp | constant | table | multisine | moves and the kind's
fields) and raises ``ConfigError`` with one clear line for malformed data. A table is
read from a CSV ``file`` or given inline as ``times`` and ``values`` lists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError

MAX_ORDER = 2
#: a table file larger than this, or with more data rows, is refused before it is read
MAX_TABLE_BYTES = 64 * 1024 * 1024
MAX_TABLE_ROWS = 1_000_000


def _check_order(order: int) -> int:
    if order not in (0, 1, 2):
        raise ConfigError(f"derivative order must be 0, 1 or 2, got {order!r}")
    return int(order)


def _out(t, arr):
    """Return a Python float for scalar t, an array otherwise."""
    arr = np.asarray(arr, dtype=float)
    return float(arr) if np.ndim(t) == 0 else arr


@dataclass(frozen=True)
class Sine:
    """y(t) = offset + A sin(2 pi f t + phase).

    amplitude A [input unit], frequency f [Hz], phase [rad], offset [input unit].
    Derivatives: d^n y/dt^n = A (2 pi f)^n sin(2 pi f t + phase + n pi/2), n = 1, 2.
    """
    amplitude: float = 1.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0

    def value(self, t, order: int = 0):
        order = _check_order(order)
        w = 2.0 * math.pi * self.frequency
        arg = w * np.asarray(t, dtype=float) + self.phase
        if order == 0:
            y = self.offset + self.amplitude * np.sin(arg)
        elif order == 1:
            y = self.amplitude * w * np.cos(arg)
        else:
            y = -self.amplitude * w * w * np.sin(arg)
        return _out(t, y)


@dataclass(frozen=True)
class Step:
    """y(t) = before for t < time, after for t >= time. Derivatives are 0.

    time [s]; before, after [input unit].
    """
    time: float = 0.0
    before: float = 0.0
    after: float = 1.0

    def value(self, t, order: int = 0):
        order = _check_order(order)
        ta = np.asarray(t, dtype=float)
        if order > 0:
            return _out(t, np.zeros_like(ta))
        return _out(t, np.where(ta < self.time, self.before, self.after))


@dataclass(frozen=True)
class Ramp:
    """y(t) = offset + slope * (clip(t, start, stop) - start).

    start [s] (default 0), slope [input unit/s], offset [input unit], stop [s] or None
    (never stops). dy/dt = slope for start <= t < stop, else 0; d2y/dt2 = 0.
    """
    start: float = 0.0
    slope: float = 1.0
    offset: float = 0.0
    stop: float | None = None

    def value(self, t, order: int = 0):
        order = _check_order(order)
        ta = np.asarray(t, dtype=float)
        stop = math.inf if self.stop is None else self.stop
        if order == 0:
            y = self.offset + self.slope * (np.clip(ta, self.start, stop) - self.start)
        elif order == 1:
            y = np.where((ta >= self.start) & (ta < stop), self.slope, 0.0)
        else:
            y = np.zeros_like(ta)
        return _out(t, y)


@dataclass(frozen=True)
class Constant:
    """y(t) = value [input unit]; derivatives are 0."""
    value_: float = 0.0

    def value(self, t, order: int = 0):
        order = _check_order(order)
        ta = np.asarray(t, dtype=float)
        return _out(t, np.full_like(ta, self.value_ if order == 0 else 0.0))


@dataclass(frozen=True, eq=False)
class Table:
    """Tabulated signal y(t) from points (times[i], values[i]), times strictly increasing.

    interpolation "linear": y = linear interpolation, held constant outside the table;
    dy/dt = slope of the segment containing t (0 outside), d2y/dt2 = 0.
    interpolation "hold" (zero-order hold): y = values[i] for times[i] <= t < times[i+1],
    values[0] before the table; derivatives 0.
    """
    times: np.ndarray
    values: np.ndarray
    interpolation: str = "linear"
    source: str = "<table>"

    def value(self, t, order: int = 0):
        order = _check_order(order)
        ta = np.asarray(t, dtype=float)
        tt, vv = self.times, self.values
        if self.interpolation == "hold":
            if order > 0:
                return _out(t, np.zeros_like(ta))
            i = np.clip(np.searchsorted(tt, ta, side="right") - 1, 0, len(tt) - 1)
            return _out(t, vv[i])
        if order == 0:
            return _out(t, np.interp(ta, tt, vv))
        if order == 2 or len(tt) < 2:
            return _out(t, np.zeros_like(ta))
        slopes = np.diff(vv) / np.diff(tt)
        i = np.searchsorted(tt, ta, side="right") - 1
        inside = (i >= 0) & (i < len(tt) - 1)
        return _out(t, np.where(inside, slopes[np.clip(i, 0, len(slopes) - 1)], 0.0))


@dataclass(frozen=True, eq=False)
class Multisine:
    """y(t) = offset + sum_k A_k sin(2 pi f_k t + phi_k).

    amplitudes A_k [input unit], frequencies f_k [Hz], phases phi_k [rad] (arrays of one
    length K >= 1), offset [input unit].
    Derivatives: d^n y/dt^n = sum_k A_k (2 pi f_k)^n sin(2 pi f_k t + phi_k + n pi/2).
    """
    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray
    offset: float = 0.0

    def value(self, t, order: int = 0):
        order = _check_order(order)
        ta = np.asarray(t, dtype=float)
        w = 2.0 * math.pi * self.frequencies
        arg = np.multiply.outer(ta, w) + self.phases + order * (math.pi / 2.0)
        y = np.sin(arg) @ (self.amplitudes * w ** order)
        if order == 0:
            y = y + self.offset
        return _out(t, y)


@dataclass(frozen=True, eq=False)
class Moves:
    """Smooth point-to-point motion through (times[i], positions[i]), times strictly increasing.

    Between consecutive points a minimum-jerk (quintic) segment of duration T_i:
    y = p_i + (p_{i+1} - p_i) s(tau), tau = (t - t_i) / T_i, s = 10 tau^3 - 15 tau^4 + 6 tau^5,
    so velocity and acceleration are zero at every point; y = positions[0] before times[0]
    and positions[-1] after times[-1] [input unit].
    dy/dt = dp s'(tau) / T_i with s' = 30 tau^2 - 60 tau^3 + 30 tau^4;
    d2y/dt2 = dp s''(tau) / T_i^2 with s'' = 60 tau - 180 tau^2 + 120 tau^3 (0 outside).
    """
    times: np.ndarray
    positions: np.ndarray

    def value(self, t, order: int = 0):
        order = _check_order(order)
        ta = np.asarray(t, dtype=float)
        tt, pp = self.times, self.positions
        if len(tt) < 2:
            return _out(t, np.full_like(ta, pp[0] if order == 0 else 0.0))
        i = np.clip(np.searchsorted(tt, ta, side="right") - 1, 0, len(tt) - 2)
        dur = tt[i + 1] - tt[i]
        tau = np.clip((ta - tt[i]) / dur, 0.0, 1.0)
        dp = pp[i + 1] - pp[i]
        if order == 0:
            y = pp[i] + dp * tau ** 3 * (10.0 + tau * (-15.0 + 6.0 * tau))
        elif order == 1:
            y = dp * 30.0 * tau ** 2 * (1.0 - tau) ** 2 / dur
        else:
            y = dp * tau * (60.0 + tau * (-180.0 + 120.0 * tau)) / (dur * dur)
        return _out(t, y)


def load_table_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV of two columns ``time,value`` (one optional header line, '#' comments).

    Refuses, with one line naming the file and line: a missing file, a file that is not
    a regular file, larger than MAX_TABLE_BYTES or not UTF-8 text, more than MAX_TABLE_ROWS
    rows, an empty table, malformed or truncated rows, NaN/inf, time not strictly increasing.
    """
    path = Path(path)
    try:
        st = path.stat()
        if not path.is_file():
            raise ConfigError(f"table file {path}: not a regular file")
        if st.st_size > MAX_TABLE_BYTES:
            raise ConfigError(f"table file {path}: {st.st_size} bytes exceed the limit of {MAX_TABLE_BYTES} bytes")
        with open(path, "rb") as f:
            data = f.read(MAX_TABLE_BYTES + 1)
    except OSError as e:
        raise ConfigError(f"table file {path}: cannot read ({e.strerror or e})")
    if len(data) > MAX_TABLE_BYTES:
        raise ConfigError(f"table file {path}: more than {MAX_TABLE_BYTES} bytes")
    if b"\0" in data:
        raise ConfigError(f"table file {path}: binary data (NUL bytes), not a CSV text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"table file {path}: not UTF-8 text (byte {e.start})") from None
    if text.startswith("\ufeff"):     # a byte order mark (spreadsheet export): the first row was lost
        text = text[1:]
    times: list[float] = []
    values: list[float] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != 2:
            raise ConfigError(f"{path}:{lineno}: expected 2 columns 'time,value', got {len(cells)}: {raw.strip()!r}")
        try:
            t, v = float(cells[0]), float(cells[1])
        except ValueError:
            if not times and lineno == _first_content_line(text) and not any(map(_is_number, cells)):
                continue  # header line (no cell a number: '0,abc' is a malformed row, not a header)
            raise ConfigError(f"{path}:{lineno}: malformed row {raw.strip()!r} (numbers expected)")
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ConfigError(f"{path}:{lineno}: non-finite value in row {raw.strip()!r}")
        if times and t <= times[-1]:
            raise ConfigError(f"{path}:{lineno}: time {t!r} is not greater than the previous time {times[-1]!r} (time must be strictly increasing)")
        times.append(t)
        values.append(v)
        if len(times) > MAX_TABLE_ROWS:
            raise ConfigError(f"{path}:{lineno}: more than {MAX_TABLE_ROWS} data rows")
    if not times:
        raise ConfigError(f"table file {path}: no data rows")
    return np.asarray(times), np.asarray(values)


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _first_content_line(text: str) -> int:
    for lineno, raw in enumerate(text.splitlines(), start=1):
        if raw.split("#", 1)[0].strip():
            return lineno
    return 0


_FIELDS = {
    "sine": {"amplitude", "frequency", "phase", "offset"},
    "step": {"time", "before", "after"},
    "ramp": {"start", "slope", "offset", "stop"},
    "constant": {"value"},
    "table": {"file", "interpolation", "times", "values"},
    "multisine": {"offset", "amplitudes", "frequencies", "phases"},
    "moves": {"times", "positions"},
}


def signal_kinds() -> list[str]:
    return list(_FIELDS)


def _num(kind: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{kind} source: '{key}' must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{kind} source: '{key}' must be finite, got {v!r}")
    return v


def _num_list(kind: str, key: str, v: Any) -> np.ndarray:
    """A non-empty list of finite numbers (at most MAX_TABLE_ROWS) as a float array."""
    if not isinstance(v, (list, tuple)) or not v:
        raise ConfigError(f"{kind} source: '{key}' must be a non-empty list of numbers, got {v!r}")
    if len(v) > MAX_TABLE_ROWS:
        raise ConfigError(f"{kind} source: '{key}' has {len(v)} entries, more than {MAX_TABLE_ROWS}")
    return np.array([_num(kind, f"{key}[{i}]", x) for i, x in enumerate(v)], dtype=float)


def _same_length(kind: str, arrays: Mapping[str, np.ndarray]) -> None:
    (k0, a0), *rest = arrays.items()
    for k, a in rest:
        if len(a) != len(a0):
            raise ConfigError(f"{kind} source: '{k}' has {len(a)} entries but '{k0}' has {len(a0)}")


def _increasing(kind: str, times: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise ConfigError(f"{kind} source: times[{j}] = {float(times[j])!r} is not greater than times[{j - 1}] = "
                          f"{float(times[j - 1])!r} (times must be strictly increasing)")


def make_signal(spec: Mapping[str, Any], base_dir: Path | None = None):
    """Build a signal from ``spec`` (``kind`` plus the kind's fields, extra keys refused).

    Relative table ``file`` paths are resolved against ``base_dir``.
    """
    from .errors import suggest
    kind = spec.get("kind")
    if kind not in _FIELDS:
        raise ConfigError(f"unknown source kind {kind!r}{suggest(str(kind), _FIELDS)}")
    fields = {k: v for k, v in spec.items() if k != "kind"}
    extra = set(fields) - _FIELDS[kind]
    if extra:
        bad = sorted(extra)[0]
        raise ConfigError(f"{kind} source: unknown field '{bad}'{suggest(bad, sorted(_FIELDS[kind]))}")
    if kind == "table":
        interp = fields.get("interpolation", "linear")
        if interp not in ("linear", "hold"):
            raise ConfigError(f"table source: interpolation must be 'linear' or 'hold', got {interp!r}")
        inline = "times" in fields or "values" in fields
        if inline:
            if "file" in fields:
                raise ConfigError("table source: give either 'file' or 'times' and 'values', not both")
            if "times" not in fields or "values" not in fields:
                raise ConfigError("table source: inline tables need both 'times' and 'values' lists")
            times, values = _num_list(kind, "times", fields["times"]), _num_list(kind, "values", fields["values"])
            _same_length(kind, {"times": times, "values": values})
            _increasing(kind, times)
            return Table(times, values, interp, "<inline table>")
        if "file" not in fields or not isinstance(fields["file"], str):
            raise ConfigError("table source: 'file' (path of a CSV time,value) or inline 'times' and 'values' is required")
        p = Path(fields["file"])
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
        times, values = load_table_csv(p)
        return Table(times, values, interp, str(p))
    if kind == "multisine":
        for key in ("amplitudes", "frequencies"):
            if key not in fields:
                raise ConfigError(f"multisine source: '{key}' (a list of numbers) is required")
        arrays = {k: _num_list(kind, k, fields[k]) for k in ("amplitudes", "frequencies", "phases") if k in fields}
        _same_length(kind, arrays)
        if np.any(arrays["frequencies"] < 0):
            raise ConfigError(f"multisine source: frequencies must be >= 0 Hz, got {fields['frequencies']!r}")
        phases = arrays.get("phases", np.zeros_like(arrays["frequencies"]))
        return Multisine(arrays["amplitudes"], arrays["frequencies"], phases,
                         _num(kind, "offset", fields.get("offset", 0.0)))
    if kind == "moves":
        for key in ("times", "positions"):
            if key not in fields:
                raise ConfigError(f"moves source: '{key}' (a list of numbers) is required")
        times, pos = _num_list(kind, "times", fields["times"]), _num_list(kind, "positions", fields["positions"])
        _same_length(kind, {"times": times, "positions": pos})
        _increasing(kind, times)
        return Moves(times, pos)
    nums = {k: (None if (k == "stop" and v is None) else _num(kind, k, v)) for k, v in fields.items()}
    if kind == "sine":
        return Sine(**nums)
    if kind == "step":
        return Step(**nums)
    if kind == "ramp":
        r = Ramp(**nums)
        if r.stop is not None and r.stop < r.start:
            raise ConfigError(f"ramp source: stop {r.stop} is before start {r.start}")
        return r
    return Constant(nums.get("value", 0.0))
