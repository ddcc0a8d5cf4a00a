"""Signal sources that feed FMU inputs.

Contract: every signal is an immutable object with a vectorised method
``value(t, order=0)`` returning the signal (order 0) or its exact first (1) or second (2)
time derivative at time(s) ``t`` [s] as a float or a numpy array of the shape of ``t``.
Units are those of the fed input (order 0), per second (order 1), per second squared
(order 2). Discontinuities (step edges, ramp corners, table breakpoints) contribute no
Dirac terms: derivatives are the one-sided (right) derivative of the piecewise formula.

``make_signal(spec, base_dir, where)`` builds a signal from the data of a system file (a
dict with ``kind`` = sine | step | ramp | constant | table | multisine | moves and the kind's
fields) and raises ``ConfigError`` with one clear line for malformed data: a missing
required field (the line lists the kind's fields), an unknown field, a value that is not a
number or not finite (naming the field). A table is read from a CSV ``file`` (the format:
:func:`load_table_csv`) or given inline as ``times`` and ``values`` lists.

Fields of each kind. A field is **required** when any default would change what the
experiment means -- the size, the time scale or the shape of the signal (a default
amplitude of 1 would make a 0.05 rad reference 1 rad; a default interpolation would make
a table of load steps ramps). A default is kept only where the plain reading of the kind
gives it::

    kind       field          required / default   why
    sine       amplitude      required             the size of the signal, in the input's unit
               frequency      required [Hz]        its time scale
               phase          0 [rad]              "a sine" starts at 0 rising at t = 0
               offset         0                    "a sine" is centred on zero
    step       time           required [s]         when it steps (at 0 it would be a constant)
               after          required             the level it steps to
               before         0                    a step starts from rest
    ramp       slope          required [unit/s]    the rate
               start          0 [s]                a ramp starts with the run (t = 0)
               offset         0                    from zero
               stop           never [s]            a ramp goes on (JSON null = never)
    constant   value          required             the only field (0 would be no source)
    table      file, or       required             the points: a CSV time,value, or two lists
               times, values                       of one length, times strictly increasing
               interpolation  required             'linear' or 'hold' (zero-order hold): a
                                                   table of steps read linearly is ramps
    multisine  amplitudes     required             the size of each component
               frequencies    required [Hz]        >= 0, one per amplitude
               phases         zeros [rad]          as for sine
               offset         0                    as for sine
    moves      times          required [s]         when each point is reached (increasing)
               positions      required             the points (minimum-jerk between them)

All numbers are finite (``inf``/``nan`` refused); booleans are not numbers.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .boundary import DECIMAL, quote
from .errors import ConfigError

MAX_ORDER = 2
#: a table file larger than this, or with more data rows, is refused before it is read
MAX_TABLE_BYTES = 64 * 1024 * 1024
MAX_TABLE_ROWS = 1_000_000


def _check_order(order: int) -> int:
    if order not in (0, 1, 2):
        raise ConfigError(f"derivative order must be 0, 1 or 2, got {quote(order)}")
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


#: the number syntax of a table cell: optional sign, ASCII digits, optional fraction, optional
#: exponent (``0``, ``-1.5``, ``.5``, ``2.``, ``1e-3``, ``+4E+02``); nothing else (no ``1_0``,
#: no Arabic-Indic or full-width digits, no hexadecimal, no blanks inside)
#: (the syntax of every number written as text: cosim.boundary.DECIMAL)
NUMBER = re.compile(DECIMAL.pattern.removesuffix(r"\Z"))
#: words Python's float reads that are not finite numbers: refused as non-finite
_NON_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)
#: the characters a table line may not hold: every control character but TAB (C0, DEL, C1:
#: U+000B, U+000C, U+001C-U+001E, U+0085 ...), the Unicode line and paragraph separators and
#: every space separator but the plain space (no-break space, em space ...)
_FORBIDDEN = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\u2028\u2029"
                        "\u00a0\u1680\u2000-\u200a\u202f\u205f\u3000]")
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_BLANKS = re.compile(r"[ \t]*")
#: the common row, two unquoted numbers (and a comment): read without splitting it into cells
_PLAIN_ROW = re.compile(r"[ \t]*(%s)[ \t]*,[ \t]*(%s)[ \t]*(?:#.*)?" % (NUMBER.pattern, NUMBER.pattern), re.DOTALL)
#: a table body of ``number,number`` rows, one a line (\n), no blanks, quotes or comments: the
#: characters of a number and one comma a line (the numbers are checked by float(), which
#: reads exactly NUMBER among these characters)
_STRICT_BODY = re.compile(r"[0-9.eE+-]*,[0-9.eE+-]*(?:\n[0-9.eE+-]*,[0-9.eE+-]*)*")
TABLE_FORMAT = ("a row is 'time,value', two plain decimal numbers (optional sign, digits, optional "
                "fraction and exponent: 0, -1.5, 2.5e-3), each optionally in double quotes")


def _split_cells(row: str) -> list[str] | None:
    """The cells of ``row`` (quotes removed), None if its quoting is malformed (a quote
    inside a cell, text after a closing quote, no closing quote). A quoted row is split no
    further than a third cell (it is refused anyway). One pass, linear in the row's length."""
    if '"' not in row:
        return [c.strip(" \t") for c in row.split(",")]
    cells: list[str] = []
    pos, n = 0, len(row)
    while len(cells) < 3:
        pos = _BLANKS.match(row, pos).end()
        if pos < n and row[pos] == '"':
            j = row.find('"', pos + 1)
            if j < 0:
                return None                            # no closing quote
            cells.append(row[pos + 1:j])
            pos = _BLANKS.match(row, j + 1).end()
            if pos < n and row[pos] != ",":
                return None                            # text after the closing quote
        else:
            j = row.find(",", pos)
            end = n if j < 0 else j
            cell = row[pos:end]
            if '"' in cell:
                return None                            # a quote inside an unquoted cell
            cells.append(cell.strip(" \t"))
            pos = end
        if pos >= n:
            break
        pos += 1                                       # the comma
    return cells


def _is_header(cells: list[str]) -> bool:
    """The header rule: every cell begins with a letter and is no word float() reads (inf, nan)."""
    return all(c[:1].isalpha() and not _NON_FINITE.fullmatch(c) for c in cells)


def _char_name(ch: str) -> str:
    import unicodedata
    names = {"\t": "tab", "\x0b": "vertical tab", "\x0c": "form feed", "\x1c": "file separator",
             "\x1d": "group separator", "\x1e": "record separator", "\x1f": "unit separator",
             "\x85": "next line", "\x7f": "delete"}
    return f"U+{ord(ch):04X} ({names.get(ch) or unicodedata.name(ch, 'control character').lower()})"


def load_table_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV of two columns ``time,value`` (one optional header line, '#' comments).

    The format (:data:`TABLE_FORMAT`):

      * The file is UTF-8 text (a leading byte-order mark is dropped), read with
        :func:`cosim.boundary.read_bytes`: a regular file of at most MAX_TABLE_BYTES.
      * Lines end at ``\\n``, ``\\r\\n`` or ``\\r`` and at nothing else; a line holding
        another control character (TAB excepted) or a Unicode line, paragraph or space
        separator other than the plain space is refused with its line and column.
      * ``#`` starts a comment to the end of the line; blank lines are skipped.
      * A row is two cells separated by a comma; blanks (spaces, tabs) around a cell are
        dropped; a whole cell may be in double quotes (``"0.5"``, ``"t, s"``), and no
        other quote may be in a row (no ``""`` escape).
      * A data cell is a plain decimal number, :data:`NUMBER`: optional sign, ASCII digits,
        optional fraction and exponent. ``inf``/``nan`` are refused as not finite; ``1_0``,
        ``0x10``, Arabic-Indic or full-width digits as malformed.
      * Header: the first non-comment row is a header, and skipped, if and only if each of its
        cells (quotes removed) begins with a letter and is not ``inf``/``nan``
        (``time,T_load``, ``"t [s]","load [N.m]"``). Any other row is data: a first row with
        a typo (``0,1O``) or with quoted numbers (``"0.0","1.0"``) is never dropped.
      * At most MAX_TABLE_ROWS data rows, at least one; time strictly increasing.

    Every refusal is a ConfigError of one line naming the file and, for a row, the line
    number, quoting the row shortened by :func:`cosim.boundary.quote`.
    """
    from .boundary import decode_utf8, quote, read_bytes
    path = Path(path)
    data = read_bytes(path, "table file", MAX_TABLE_BYTES)
    if b"\0" in data:
        raise ConfigError(f"table file {path}: binary data (NUL bytes), not a CSV text file")
    text = decode_utf8(data, f"table file {path}")
    bad = _FORBIDDEN.search(text)
    if bad is not None:
        breaks = list(_LINE_BREAK.finditer(text, 0, bad.start()))
        lineno, col = len(breaks) + 1, bad.start() - (breaks[-1].end() if breaks else 0) + 1
        raise ConfigError(f"{path}:{lineno}: character {_char_name(bad.group())} at column {col}: a table line "
                          f"may hold no control or separator character but tab and space (lines end at \\n, "
                          f"\\r\\n or \\r)")
    plain = _read_plain_table(path, text)
    if plain is not None:
        return plain
    times: list[float] = []
    values: list[float] = []
    first = True
    for lineno, raw in enumerate(_LINE_BREAK.split(text), start=1):
        plain = _PLAIN_ROW.fullmatch(raw)
        if plain is not None:      # two plain numbers: the same cells the general path finds
            first = False
            cells = [plain.group(1), plain.group(2)]
        else:
            cells = _cells_of(path, lineno, raw, first)
            if cells is None:
                continue
            first = False
            if not cells:
                continue           # the header
        t, v = float(cells[0]), float(cells[1])
        if not (math.isfinite(t) and math.isfinite(v)):
            row = raw.strip(" \t")
            raise ConfigError(f"{path}:{lineno}: non-finite value in row {quote(row)} (beyond the largest float); "
                              f"times and values must be finite numbers")
        if times and t <= times[-1]:
            raise ConfigError(f"{path}:{lineno}: time {quote(t)} is not greater than the previous time {times[-1]!r} (time must be strictly increasing)")
        times.append(t)
        values.append(v)
        if len(times) > MAX_TABLE_ROWS:
            raise ConfigError(f"{path}:{lineno}: more than {MAX_TABLE_ROWS} data rows")
    if not times:
        raise ConfigError(f"table file {path}: no data rows")
    return np.asarray(times), np.asarray(values)


def _read_plain_table(path: Path, text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The common table, an optional header line and then only ``number,number`` rows (no
    blanks, quotes, comments or blank lines but one line end at the end), read in one pass
    (about 3 times faster than row by row: a table of 10^6 rows in 0.6 s); None for any other
    table and for one with a refusal other than too many rows, which the row-by-row read
    reads. The same rows, numbers and refusals as the row-by-row read."""
    text = text.replace("\r\n", "\n").replace("\r", "\n")     # the same lines: \r\n, \r and \n end one
    if text.endswith("\n"):
        text = text[:-1]
    first, _, rest = text.partition("\n")
    offset = 1                                    # the line number of the first row of ``body``
    if _STRICT_BODY.fullmatch(first):
        body = text
    elif _PLAIN_ROW.fullmatch(first) is None and _cells_of(path, 1, first, True) == []:
        body, offset = rest, 2                    # a header
    else:
        return None
    if not body or not _STRICT_BODY.fullmatch(body):
        return None
    try:
        numbers = np.array(list(map(float, body.replace("\n", ",").split(","))))
    except ValueError:
        return None
    times, values = numbers[0::2].copy(), numbers[1::2].copy()
    n = min(len(times), MAX_TABLE_ROWS + 1)       # the row-by-row read stops at the row beyond the limit
    if not (np.isfinite(numbers[:2 * n]).all() and (times[1:n] > times[:n - 1]).all()):
        return None
    if len(times) > MAX_TABLE_ROWS:
        raise ConfigError(f"{path}:{offset + MAX_TABLE_ROWS}: more than {MAX_TABLE_ROWS} data rows")
    return times, values


def _cells_of(path: Path, lineno: int, raw: str, first: bool) -> list[str] | None:
    """The two number cells of line ``raw``; None for a blank or comment line, [] for the
    header (``first``: no row before it); ConfigError for anything else."""
    from .boundary import quote
    line = raw.split("#", 1)[0].strip(" \t")
    if not line:
        return None
    row = raw.strip(" \t")
    cells = _split_cells(line)
    if cells is None:
        raise ConfigError(f"{path}:{lineno}: malformed row {quote(row)}: a quoted cell must be a whole cell "
                          f"(\"0.5\"), no quote inside it; {TABLE_FORMAT}")
    if len(cells) != 2:
        got = len(cells) if len(cells) < 3 or '"' not in line else "more than 2"
        raise ConfigError(f"{path}:{lineno}: expected 2 columns 'time,value', got {got}: {quote(row)}")
    if first and _is_header(cells):
        return []
    for name, cell in zip(("time", "value"), cells):
        if NUMBER.fullmatch(cell):
            continue
        if _NON_FINITE.fullmatch(cell):
            raise ConfigError(f"{path}:{lineno}: non-finite value in row {quote(row)}: the {name} "
                              f"{quote(cell)}; times and values must be finite numbers")
        raise ConfigError(f"{path}:{lineno}: malformed row {quote(row)} (numbers expected): the {name} "
                          f"{quote(cell, 40)} is not a number; {TABLE_FORMAT}")
    return cells


#: Every kind's fields: name -> the default, or REQUIRED. A field is required when any
#: default would change what the experiment means (the size, the time scale or the shape of
#: the signal); a default is kept only where the plain reading of the kind's name gives it
#: (a sine without phase or offset, a step from zero, a ramp from zero at t = 0 that never
#: stops, a multisine of zero phases). See the module docstring for the reasons.
REQUIRED = object()
SOURCE_FIELDS = {
    "sine": {"amplitude": REQUIRED, "frequency": REQUIRED, "phase": 0.0, "offset": 0.0},
    "step": {"time": REQUIRED, "after": REQUIRED, "before": 0.0},
    "ramp": {"slope": REQUIRED, "start": 0.0, "offset": 0.0, "stop": None},
    "constant": {"value": REQUIRED},
    # 'file' or ('times' and 'values'): one of the two is required (checked in make_signal)
    "table": {"file": None, "times": None, "values": None, "interpolation": REQUIRED},
    "multisine": {"amplitudes": REQUIRED, "frequencies": REQUIRED, "phases": None, "offset": 0.0},
    "moves": {"times": REQUIRED, "positions": REQUIRED},
}
_FIELDS = {kind: set(fields) for kind, fields in SOURCE_FIELDS.items()}
INTERPOLATIONS = ("linear", "hold")


def signal_kinds() -> list[str]:
    return list(_FIELDS)


def kind_fields(kind: str) -> str:
    """The fields of ``kind`` in words, for messages: required ones first, then the defaults."""
    if kind == "table":
        return ("table fields: 'file' (a CSV time,value) or 'times' and 'values' (lists), and "
                "'interpolation' ('linear' or 'hold'), all required")
    spec = SOURCE_FIELDS[kind]
    req = [f"'{k}'" for k, d in spec.items() if d is REQUIRED]
    opt = [f"'{k}' (default {'zeros' if k == 'phases' else 'never' if k == 'stop' else repr(d)})"
           for k, d in spec.items() if d is not REQUIRED]
    text = f"{kind} fields: {', '.join(req)} required"
    return text + (f"; {', '.join(opt)} optional" if opt else "")


def _missing(where: str, kind: str, key: str, what: str = "") -> ConfigError:
    return ConfigError(f"{where}: '{key}'{what} is required ({kind_fields(kind)})")


def _num(where: str, key: str, v: Any) -> float:
    from .boundary import quote
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: '{key}' must be a number, got {quote(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{where}: '{key}' must be finite, got {quote(v)}")
    return v


def _num_list(where: str, key: str, v: Any) -> np.ndarray:
    """A non-empty list of finite numbers (at most MAX_TABLE_ROWS) as a float array."""
    from .boundary import quote
    if not isinstance(v, (list, tuple)) or not v:
        raise ConfigError(f"{where}: '{key}' must be a non-empty list of numbers, got {quote(v)}")
    if len(v) > MAX_TABLE_ROWS:
        raise ConfigError(f"{where}: '{key}' has {len(v)} entries, more than {MAX_TABLE_ROWS}")
    return np.array([_num(where, f"{key}[{i}]", x) for i, x in enumerate(v)], dtype=float)


def _same_length(where: str, arrays: Mapping[str, np.ndarray]) -> None:
    (k0, a0), *rest = arrays.items()
    for k, a in rest:
        if len(a) != len(a0):
            raise ConfigError(f"{where}: '{k}' has {len(a)} entries but '{k0}' has {len(a0)}")


def _increasing(where: str, times: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise ConfigError(f"{where}: times[{j}] = {quote(float(times[j]))} is not greater than times[{j - 1}] = "
                          f"{float(times[j - 1])!r} (times must be strictly increasing)")


def _interpolation(where: str, fields: Mapping[str, Any]) -> str:
    from .boundary import quote
    if "interpolation" not in fields:
        raise _missing(where, "table", "interpolation", " ('linear' or 'hold')")
    interp = fields["interpolation"]
    if interp not in INTERPOLATIONS:
        raise ConfigError(f"{where}: interpolation must be 'linear' or 'hold', got {quote(interp)}")
    return interp


def make_signal(spec: Mapping[str, Any], base_dir: Path | None = None, where: str | None = None):
    """Build a signal from ``spec`` (``kind`` plus the kind's fields, extra keys refused).

    Relative table ``file`` paths are resolved against ``base_dir``. A refusal is one line
    that starts with ``where`` (default ``"<kind> source"``; a system passes
    ``"source #2 (sine)"``), names the field and, for a missing one, lists the kind's fields.
    """
    from .boundary import quote
    from .errors import suggest
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in _FIELDS:
        raise ConfigError(f"{where + ': ' if where else ''}unknown source kind {quote(kind)}"
                          f"{suggest(str(kind), _FIELDS)}")
    where = where or f"{kind} source"
    fields = {k: v for k, v in spec.items() if k != "kind"}
    extra = set(fields) - _FIELDS[kind]
    if extra:
        bad = sorted(map(str, extra))[0]
        raise ConfigError(f"{where}: unknown field {quote(bad)}{suggest(bad, sorted(_FIELDS[kind]))}")
    if kind == "table":
        if "interpolation" in fields:
            _interpolation(where, fields)
        inline = "times" in fields or "values" in fields
        if inline:
            if "file" in fields:
                raise ConfigError(f"{where}: give either 'file' or 'times' and 'values', not both")
            if "times" not in fields or "values" not in fields:
                raise ConfigError(f"{where}: inline tables need both 'times' and 'values' lists")
            times, values = _num_list(where, "times", fields["times"]), _num_list(where, "values", fields["values"])
            _same_length(where, {"times": times, "values": values})
            _increasing(where, times)
            return Table(times, values, _interpolation(where, fields), "<inline table>")
        if "file" not in fields:
            raise _missing(where, kind, "file", " (path of a CSV time,value) or inline 'times' and 'values'")
        if not isinstance(fields["file"], str) or not fields["file"]:
            raise ConfigError(f"{where}: 'file' must be the path of a CSV time,value, got {quote(fields['file'])}")
        interp = _interpolation(where, fields)
        p = Path(fields["file"])
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
        times, values = load_table_csv(p)
        return Table(times, values, interp, str(p))
    for key, default in SOURCE_FIELDS[kind].items():
        if default is REQUIRED and key not in fields:
            raise _missing(where, kind, key, " (a list of numbers)" if kind in ("multisine", "moves") else "")
    if kind == "multisine":
        arrays = {k: _num_list(where, k, fields[k]) for k in ("amplitudes", "frequencies", "phases") if k in fields}
        _same_length(where, arrays)
        if np.any(arrays["frequencies"] < 0):
            raise ConfigError(f"{where}: frequencies must be >= 0 Hz, got {quote(fields['frequencies'])}")
        phases = arrays.get("phases", np.zeros_like(arrays["frequencies"]))
        return Multisine(arrays["amplitudes"], arrays["frequencies"], phases,
                         _num(where, "offset", fields.get("offset", 0.0)))
    if kind == "moves":
        times, pos = _num_list(where, "times", fields["times"]), _num_list(where, "positions", fields["positions"])
        _same_length(where, {"times": times, "positions": pos})
        _increasing(where, times)
        return Moves(times, pos)
    nums = {k: (None if (k == "stop" and fields.get(k, d) is None) else _num(where, k, fields.get(k, d)))
            for k, d in SOURCE_FIELDS[kind].items()}
    if kind == "sine":
        return Sine(**nums)
    if kind == "step":
        return Step(**nums)
    if kind == "ramp":
        r = Ramp(**nums)
        if r.stop is not None and r.stop < r.start:
            raise ConfigError(f"{where}: stop {r.stop} is before start {r.start}")
        return r
    return Constant(nums["value"])
