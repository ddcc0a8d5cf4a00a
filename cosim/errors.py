"""Exceptions of the co-simulation master.

Contract:
  * ``ConfigError(message)`` -- the system description (file, Python API or a ``--set``
    override) is invalid. ``str(err)`` is ONE line that says what is wrong and, where a
    name is unknown, lists the valid names and the nearest match.
  * ``SimulationError(message, ...)`` -- an FMU call failed or produced a non-finite
    value during a run. ``str(err)`` names the instance, the FMI function, the status,
    the communication time t_k and ends with the FMU's last log lines. The structured
    fields are available as attributes for programmatic use. Raised by the Python API
    (``cosim.run``), it also carries ``result``: a ``cosim.RunResult`` of the rows before
    the failure (None when nothing ran), and ``cosim_folder``: the run folder that keeps
    them (None for a run kept in memory).
  * ``BuildError(message)`` -- an FMU could not be built or failed validation.
  * ``CosimWarning`` -- a warning (``warnings.warn``) about input that runs but may not
    mean what its author meant; ``cosim`` prints ``cosim: warning: <message>``.
  * All three errors are ``CosimError``; ``cosim`` prints ``cosim: error: <message>`` (exit 2)
    for a ConfigError, ``cosim: run failed: <message>`` (exit 1) for a SimulationError and
    ``cosim: build failed: <message>`` (exit 1) for a BuildError.
"""

from __future__ import annotations

import difflib
from typing import Iterable, Sequence


#: characters Python's str.splitlines (and a terminal) take for a line end, beside \n
_LINE_BREAKS = {c: f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"
                for c in "\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


#: longest message of an error: beyond it the middle is cut (the start and the end kept)
MAX_MESSAGE = 2000


def one_line(message) -> str:
    """``message`` as one line: each newline a space, any other line-breaking character (a
    form feed or a U+2028 quoted from an input) shown as its escape, at most MAX_MESSAGE
    characters."""
    text = " ".join(str(message).split("\n"))
    if any(c in text for c in _LINE_BREAKS):
        text = text.translate(str.maketrans(_LINE_BREAKS))
    if len(text) > MAX_MESSAGE:      # a hostile name quoted whole somewhere: still one readable line
        text = f"{text[:MAX_MESSAGE - 200]} ... [{len(text) - MAX_MESSAGE + 200} more characters] ... {text[-150:]}"
    return text


class CosimError(Exception):
    """Base class of all errors raised on purpose by the master."""


class ConfigError(CosimError, ValueError):
    """Input refused before anything ran (a system, an option, a parameter name or value,
    a folder); ``str(err)`` is one line naming the thing and what is allowed, the line
    ``cosim`` prints after ``cosim: error:``."""

    def __init__(self, message: str):
        super().__init__(one_line(message))


class SimulationError(CosimError, RuntimeError):
    """A run failed (an FMU call failed, a value diverged); ``str(err)`` is the line
    ``cosim`` prints after ``cosim: run failed:``. Attributes: ``instance``, ``function``,
    ``status``, ``time``, ``log_lines``; from the Python API also ``result`` (the rows
    before the failure as a ``cosim.RunResult``, or None) and ``cosim_folder`` (the run
    folder keeping them, or None)."""

    def __init__(self, message: str, *, instance: str | None = None,
                 function: str | None = None, status: str | None = None,
                 time: float | None = None, log_lines: Sequence[str] = ()):
        super().__init__(one_line(message))
        self.instance = instance
        self.function = function
        self.status = status
        self.time = time
        self.log_lines = list(log_lines)
        self.result = None          # cosim.RunResult of the rows before the failure (Python API)
        self.cosim_folder = None    # the run folder holding them, if any


class BuildError(CosimError, RuntimeError):
    """An FMU could not be built or failed validation; the message is one line."""


class UserScriptError(ConfigError):
    """A user's pythonfmu script (``cosim build Model.py``, ``cosim.build_fmus``) cannot be
    built: missing, not Python, no slave class, a bundled file that is unsafe; one line
    naming the file. A ConfigError (exit 2 from the command line)."""


class CosimWarning(UserWarning):
    """A run goes ahead but something in its input deserves a look (an input no connection
    feeds, an archive imported without this project's annotation). Issued with
    ``warnings.warn(message, CosimWarning)`` so that Python code can filter or record it;
    the ``cosim`` command prints each one as ``cosim: warning: <message>``."""


def _outside_cosim() -> int:
    """The ``stacklevel`` of the first frame, from warn's caller outwards, that is not inside
    the cosim package: the user's line that called the API (or the command's entry point)."""
    import sys
    frame, level = sys._getframe(2), 2          # 1: warn itself; 2: the cosim function calling it
    while frame is not None:
        name = frame.f_globals.get("__name__", "")
        if name != "cosim" and not name.startswith("cosim."):
            return level
        frame, level = frame.f_back, level + 1
    return level - 1                             # all of the stack is cosim (the command's main)


def warn(message: str) -> None:
    """Issue ``message`` (one line) as a :class:`CosimWarning`, reported at the caller's line
    outside cosim: Python's rules then show a warning once per call site in the user's code
    (a second ``cosim.run(...)`` line with the same FMU warns again), and the warning's
    file and line are the user's, not cosim's."""
    import warnings
    warnings.warn(" ".join(str(message).split()), CosimWarning, stacklevel=_outside_cosim())


def suggest(name: str, valid: Iterable[str]) -> str:
    """Return ' (valid: a, b, c; did you mean 'x'?)' for an unknown ``name``."""
    valid = [str(v) for v in valid]
    listed = ", ".join(valid) if valid else "none"
    if len(listed) > 600:       # a model with thousands of variables, or names from a hostile file
        listed = f"{listed[:500]}, ... ({len(valid)} in all)"
    # difflib is quadratic in the length: a name of 10^6 characters is no typo of a valid one
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5) if len(str(name)) <= 200 else []
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return f" (valid: {listed}{hint})"
