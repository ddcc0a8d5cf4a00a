"""results.csv rows as text: ``'%.17g'`` per value, formatted in C where it can be.

Contract:

* ``row_template(width)`` is the ``%`` template of one row: ``width`` times ``%.17g``
  joined by commas, a newline at the end (what ``np.savetxt(fmt="%.17g", delimiter=",")``
  writes; ``%.17g`` round-trips every double exactly).
* ``format_rows(values, n, width) -> str`` is ``(row_template(width) * n) %
  tuple(values[:n * width])``: the first ``n`` rows of the flat sequence ``values`` (a list
  of floats, or an ``array('d')``). It gives exactly those characters either way: through
  ``_row_format`` (``cosim/row_format.c``, an exact conversion in 128-bit integers that is
  about ten times faster than Python's, compiled and cached on first use as
  :class:`cosim.c_extension.CExtension`), or through the ``%`` operator itself where the
  extension cannot be had or ``$COSIM_ROW_FORMAT=python`` asks for it (``c``, the default,
  uses the extension where it can; any other value is ignored with one warning line).
* ``row_formatter()`` is the function ``format_rows`` calls at this moment (the
  extension's or the ``%`` operator's), for a caller that formats many blocks.
* ``extension_file()`` is the extension's compiled file, or None where it cannot be had:
  the results writer (cosim.results_writer, a process that does not import this package)
  loads it from there.
"""
from __future__ import annotations

from pathlib import Path

from .c_extension import CExtension

ENV = "COSIM_ROW_FORMAT"
SOURCE = Path(__file__).resolve().with_name("row_format.c")
MODULE = "_row_format"
#: the flags of cosim/fmi_calls.c (no fast-math: isfinite and signbit must keep their meaning)
COMPILE_FLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")
_EXTENSION = CExtension(SOURCE, MODULE, COMPILE_FLAGS)


def row_template(width: int) -> str:
    return ",".join(["%.17g"] * width) + "\n"


def _use_c() -> bool:
    from .processes import choice_setting
    return choice_setting(ENV, ("c", "python"), "c") == "c"


def formatter():
    """The function ``format_rows`` calls: the extension's, or None for the ``%`` operator."""
    if not _use_c():
        return None
    ext = _EXTENSION.load()
    return ext.format_rows if ext is not None else None


def _percent_rows(values, n: int, width: int) -> str:
    return (row_template(width) * n) % tuple(values[: n * width])


def row_formatter():
    """The function ``format_rows`` uses now: the extension's (compiled and loaded here on
    first use), else the ``%`` operator's; a recorder takes it once, before its run's loop."""
    fast = formatter()
    return fast if fast is not None else _percent_rows


def format_rows(values, n: int, width: int) -> str:
    """The first ``n`` rows of ``values`` (``width`` values each) as results.csv text."""
    return row_formatter()(values, n, width)


def extension_file() -> str | None:
    """The compiled ``_row_format`` file (compiled now if needed), or None (see the module)."""
    if formatter() is None:
        return None
    return str(_EXTENSION.path())


__all__ = ["ENV", "extension_file", "format_rows", "formatter", "row_formatter", "row_template"]
