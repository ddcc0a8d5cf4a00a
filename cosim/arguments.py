"""The Python API's argument checks and its words (used by :mod:`cosim.api`).

Every public function of the API checks its arguments at its top with the validators
here, before anything is read, built, written or run. A refusal is a
:class:`~cosim.errors.ConfigError` of one line that starts with the keyword argument's name
and says what is allowed and what was given::

    stop_time: must be a finite number > 0, got 1e+400
    figures: must be True or False, got 'no'
    params['plant.R']: must be a finite number or a boolean, got inf

The contract of the validators:

* a **number** is any real number type -- ``int``, ``float``, a :class:`numbers.Real`
  (``fractions.Fraction``), a numpy integer or floating scalar -- but never a ``bool``; it is
  converted to ``float`` and must be finite (an ``int`` too large for a float is refused);
* a **flag** is ``True`` or ``False`` (a numpy bool too), nothing else (``"no"`` is refused);
* a **text** is a ``str`` that is not empty or blank; a **choice** one of a fixed set;
* a **path** is a ``str`` or an :class:`os.PathLike` (a :class:`pathlib.Path`) that is not
  empty or blank and holds no NUL character;
* a **count** is an integer (``int``, a numpy integer; not a bool, not a float) >= a minimum;
* a **callback** is a callable or ``None``;
* **params** is a mapping ``"instance.parameter"`` -> number or bool (or the command
  line's list of ``"name=value"`` texts).

:func:`api_words` turns a message written for the command line, which shares the
functions below the API (``--set 'motor.R=1.0': unknown instance``, ``pass --overwrite``),
into the API's words (``params={'motor.R': 1.0}: unknown instance``, ``pass
overwrite=True``).
"""
from __future__ import annotations

import ast
import contextvars
import math
import numbers
import os
import re
from decimal import Context
from typing import Any, Iterable, Mapping

from .boundary import quote
from .errors import ConfigError

#: whose words a refusal is in: "cli" while the command line runs a command (its messages
#: name its options; :func:`command_line_words`), "api" inside a call of a public function
#: from any other caller (the keyword arguments), None outside both
VOICE: contextvars.ContextVar = contextvars.ContextVar("cosim_voice", default=None)


#: longest path an argument may name (Linux's PATH_MAX)
MAX_PATH = 4096


def command_line_words():
    """Context manager of the ``cosim`` command: everything it calls refuses in its options' words."""
    import contextlib

    @contextlib.contextmanager
    def scope():
        token = VOICE.set("cli")
        try:
            yield
        finally:
            VOICE.reset(token)
    return scope()

__all__ = ["api_words", "callback", "caller_words", "choice", "count", "flag", "is_number", "number", "optional_number", "params",
           "path", "positive", "shown", "text"]


# ---------------------------------------------------------------------- showing a value
def shown(value: Any) -> str:
    """``value`` as a refusal quotes it: its repr, shortened (:func:`cosim.boundary.quote`);
    an integer too large for a float in scientific notation (``1e+400``, not 401 digits)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        try:
            big = abs(int(value)) >= 10 ** 16
        except (TypeError, ValueError):
            big = False
        if big:
            return f"{Context(prec=6).create_decimal(int(value)).normalize():g}"
    try:
        return quote(value)
    except Exception:           # noqa: BLE001 - a value whose repr fails is still refused in one line
        return f"<a {type(value).__name__}>"


def _refuse(name: str, wanted: str, value: Any) -> ConfigError:
    return ConfigError(f"{name}: must be {wanted}, got {shown(value)}")


# ---------------------------------------------------------------------- numbers
def _is_bool(value: Any) -> bool:
    """True for a bool, numpy's bool included (``np.True_``: not a Python bool)."""
    return isinstance(value, bool) or (type(value).__module__ == "numpy" and type(value).__name__ in ("bool_", "bool"))


def is_number(value: Any) -> bool:
    """True for a real number of any type (int, float, numbers.Real, numpy integer or
    floating scalar) that is not a bool (numpy's bool included)."""
    return not _is_bool(value) and isinstance(value, numbers.Real)


def _as_float(value: Any) -> float | None:
    """``float(value)`` of a real number if it is finite, else None."""
    if not is_number(value):
        return None
    try:
        v = float(value)
    except (OverflowError, TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def number(value: Any, name: str) -> float:
    """``value`` as a finite float (see the module's contract); ConfigError otherwise."""
    v = _as_float(value)
    if v is None:
        raise _refuse(name, "a finite number", value)
    return v


def optional_number(value: Any, name: str) -> float | None:
    """None, or ``value`` as a finite float."""
    return None if value is None else number(value, name)


def positive(value: Any, name: str, *, optional: bool = True) -> float | None:
    """``value`` as a finite float > 0 (None passes when ``optional``); ConfigError otherwise."""
    if value is None and optional:
        return None
    v = _as_float(value)
    if v is None or v <= 0:
        raise _refuse(name, "a finite number > 0", value)
    return v


def count(value: Any, name: str, *, minimum: int = 1, optional: bool = True) -> int | None:
    """``value`` as an int >= ``minimum`` (an int or a numpy integer; not a bool, not a
    float such as 1.5 or 2.0); None passes when ``optional``."""
    if value is None and optional:
        return None
    if not isinstance(value, numbers.Integral) or _is_bool(value) or int(value) < minimum:
        raise _refuse(name, f"an integer >= {minimum}", value)
    return int(value)


# ---------------------------------------------------------------------- flags, texts, paths
def flag(value: Any, name: str) -> bool:
    """``value`` if it is True or False (a numpy bool too); ConfigError otherwise."""
    if _is_bool(value):
        return bool(value)
    raise _refuse(name, "True or False", value)


def text(value: Any, name: str, *, optional: bool = True, wanted: str = "a non-empty string") -> str | None:
    """``value`` if it is a str that is not empty or blank (None passes when ``optional``)."""
    if value is None and optional:
        return None
    if not isinstance(value, str) or not value.strip():
        raise _refuse(name, wanted, value)
    return value


def choice(value: Any, name: str, choices: Iterable[str], *, optional: bool = True) -> str | None:
    """``value`` if it is one of ``choices`` (None passes when ``optional``)."""
    choices = tuple(choices)
    if value is None and optional:
        return None
    if not isinstance(value, str) or value not in choices:
        listed = " or ".join(", ".join(repr(c) for c in choices).rsplit(", ", 1))
        raise _refuse(name, listed, value)
    return value


def path(value: Any, name: str, *, optional: bool = True, what: str = "a path") -> Any:
    """``value`` if it is a str or os.PathLike naming a path (not empty or blank, no NUL);
    None passes when ``optional``. The value is returned as given."""
    if value is None and optional:
        return None
    wanted = f"{what} (a str or os.PathLike)"
    if not isinstance(value, (str, os.PathLike)):
        raise _refuse(name, wanted, value)
    try:
        fs = os.fspath(value)
    except TypeError:
        raise _refuse(name, wanted, value) from None
    if not isinstance(fs, str):
        raise _refuse(name, wanted, value)
    if not fs.strip():
        if VOICE.get() == "cli":      # the command's option, as its other refusals of an empty value
            raise ConfigError(f"--{name.replace('_', '-')} {fs!r}: an empty path; give {what}")
        raise ConfigError(f"{name}: must not be empty: give {what}, got {shown(value)}")
    if "\0" in fs:
        raise ConfigError(f"{name}: a path holds no NUL character, got {shown(value)}")
    if len(fs) > MAX_PATH:
        raise ConfigError(f"{name}: a path of at most {MAX_PATH} characters, got {shown(value)}")
    return value


def callback(value: Any, name: str) -> Any:
    """``value`` if it is callable or None; ConfigError otherwise (refused before the run,
    not when it is first called in the middle of one)."""
    if value is not None and not callable(value):
        raise _refuse(name, "a callable (a function) or None", value)
    return value


# ---------------------------------------------------------------------- params
def params(value: Any, name: str = "params") -> dict[str, float | bool] | list[str] | None:
    """None; a mapping of ``"instance.parameter"`` (a non-empty str) -> a finite number (as
    float) or a bool; or a list or tuple of ``"name=value"`` texts (what the command line
    gives). The mapping comes back as a dict of floats and bools."""
    if value is None:
        return None
    wanted = "a dict of 'instance.parameter' -> number or boolean, such as {'plant.sigma0': 300.0}"
    if isinstance(value, Mapping):
        out: dict[str, float | bool] = {}
        for k, v in value.items():
            if not isinstance(k, str) or not k.strip():
                raise ConfigError(f"{name}: a key must be a name 'instance.parameter', got {shown(k)}")
            if _is_bool(v):
                out[k] = bool(v)
                continue
            f = _as_float(v)
            if f is None:
                raise ConfigError(f"{name}[{k!r}]: must be a finite number or a boolean, got {shown(v)}")
            out[k] = f
        return out
    if isinstance(value, (list, tuple)) and all(isinstance(s, str) for s in value):
        return list(value)
    raise _refuse(name, wanted, value)


# ---------------------------------------------------------------------- the API's words
#: options of the command line -> the API's keyword arguments
OPTIONS = {"stop-time": "stop_time", "step": "step", "algorithm": "algorithm", "backend": "backend",
           "system": "system", "scenario": "scenario", "plant": "plant", "controller": "controller",
           "controllers": "controllers", "fmu-dir": "fmu_dir", "out": "out", "window-start": "window_start",
           "workers": "workers", "dask": "dask", "samples": "samples", "seed": "seed", "seeds": "seeds",
           "suite": "suite", "baselines": "baselines", "grid": "grid", "random": "random", "study": "study",
           "file": "files", "set": "params", "connect-timeout": "connect_timeout",
           "results": "results"}
#: switches of the command line -> the API's keyword argument and value
SWITCHES = {"overwrite": "overwrite=True", "resume": "resume=True", "retry-failed": "retry_failed=True",
            "keep-runs": "keep_runs=True", "no-figures": "figures=False", "no-progress": "progress=False"}

_QUOTED = r"'(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\""
_SET = re.compile(r"(?<![\w-])--set (%s)" % _QUOTED)
_VALUE = {"algorithm": r"gauss-seidel|jacobi", "backend": r"fmi|direct", "results": r"csv|npz"}
_FLAG = re.compile(r"(?<![\w-])--([a-z][a-z-]*)(?![\w-])( (?=['\"0-9-])| [A-Z]+\b)?")


def _set_text(quoted: str) -> str:
    """``'plant.R=1.0'`` (a ``--set`` text as a message quotes it) as ``params={'plant.R': 1.0}``."""
    try:
        s = ast.literal_eval(quoted)
    except (ValueError, SyntaxError):
        return f"params {quoted}"
    if not isinstance(s, str) or "=" not in s:
        return f"params item {quoted}"
    key, value = s.split("=", 1)
    v = value.strip()
    if v.lower() in ("true", "false"):
        shown_value = "True" if v.lower() == "true" else "False"
    else:
        try:
            shown_value = repr(float(v))
        except ValueError:
            shown_value = repr(v)
    return f"params={{{key.strip()!r}: {shown_value}}}"


def caller_words(message: str, controller: str = "controller") -> str:
    """``message`` in the words of whoever called the public function running now: the
    API's (:func:`api_words`) inside a call from Python code, as written (the command line's
    options) otherwise (:data:`VOICE`). For what an engine says while it runs, such as a
    warning (``give --window-start`` -> ``give window_start=``)."""
    return api_words(message, controller) if VOICE.get() == "api" else message


def api_words(message: str, controller: str = "controller") -> str:
    """``message`` with the command line's options in the API's words: ``--set 'a.b=1'`` ->
    ``params={'a.b': 1.0}``, ``--overwrite`` -> ``overwrite=True``, ``--out 'x'`` ->
    ``out='x'``, ``--stop-time`` -> ``stop_time``, ``give --window-start`` -> ``give
    window_start=``, ``export-ssp 'f.ssp'`` -> ``file='f.ssp'``. ``controller``: the keyword
    that ``--controller`` is in the function at hand (``controllers`` for a study)."""
    if "--" not in message and "export-ssp '" not in message:
        return message
    out = _SET.sub(lambda m: _set_text(m.group(1)), message)
    out = out.replace("--set target", "params key")
    out = re.sub(r"(?<![\w-])--set (?=\w)", "params: ", out)
    out = re.sub(r"\(--scenario [\w-]+, (scenario=(?:%s))\)" % _QUOTED, r"(\1)", out)
    for opt, values in _VALUE.items():
        out = re.sub(r"(?<![\w-])--%s (%s)\b" % (opt, values), lambda m, o=opt: f"{o}={m.group(1)!r}", out)
    out = re.sub(r"(?<![\w-])--controller ([A-Za-z]\w*(?:,[A-Za-z]\w*)+)\b",
                 lambda m: f"controllers={m.group(1).split(',')!r}", out)
    out = re.sub(r"another --out\b", "another out folder", out)
    out = re.sub(r"export-ssp (?=['\"])", "file=", out)

    def flag_word(m: re.Match) -> str:
        opt, after = m.group(1), m.group(2) or ""
        if opt in SWITCHES:
            return SWITCHES[opt] + after
        if opt not in OPTIONS:
            return m.group(0)
        kw = controller if opt == "controller" else OPTIONS[opt]
        if after == " ":                        # a value follows: --out 'x' -> out='x'
            return f"{kw}="
        if after:                               # a metavar: --out DIR -> out
            return kw
        before = m.string[max(0, m.start() - 5):m.start()]
        rest = m.string[m.end():m.end() + 1]
        if before.endswith("give ") and rest in ("", ")"):        # (give --window-start)
            return f"{kw}="
        return kw

    return _FLAG.sub(flag_word, out)
