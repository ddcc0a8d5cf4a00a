"""Streaming CSV recorder and reader of recorded columns.

Contract:
  * ``CsvRecorder(path, columns, block_rows)`` writes the header ``columns`` at once,
    then rows in blocks. The block is one preallocated flat list ``buf`` of floats
    (``block_rows`` rows of ``width = len(columns)`` values); ``next_row()`` returns the
    offset in ``buf`` where the row being filled starts (column ``j`` is
    ``buf[offset + j]``), ``commit()`` marks it complete (``commit_rows(n)``: n rows
    filled one after the other, at most the rest of the block). A block of complete rows is
    written with ``'%.17g'`` (round-trips every float exactly; cosim.row_format, in C where
    it can be) and flushed when it is
    full, on ``flush()`` and on ``close()``. An uncommitted (partly filled) row is never
    written, so the file never holds a truncated row. Memory: one block. ``tap``, if set,
    is called with ``(buf, n)`` for each block of ``n`` rows written (the measures of a run
    are accumulated so, cosim.metrics.RecordedMeasures).
    ``expected_rows`` (about how many rows the run writes; None: unknown) lets a long run
    hand its blocks to a writer process on an idle core instead (cosim.results_writer:
    the same bytes, in the file once ``close`` has returned; ``writer_cpu_s`` is its CPU
    time then); a failure of that writer raises ``OSError`` once, from ``flush`` or
    ``close``, as a failed write here does.
  * ``read_columns(path, names)`` reads only the named columns back as float arrays.
  * ``iter_column_blocks(path, names, rows)`` yields the same columns block by block
    (at most ``rows`` rows each), so a reader of a long run needs one block of memory;
    ``count_rows(path)`` counts the data rows without parsing them.
  * ``TapRecorder(columns, block_rows, tap)`` fills the same block and hands it to ``tap``
    only, with no file (a sweep case whose rows nobody reads).
  * The readers take a results.npz as well (a path ending in ``.npz``: cosim.results_npz,
    the binary format of ``--results npz``) and give the same arrays; ``recorder_for(path,
    ...)`` is the recorder of the format the path's name ends in, ``RESULTS_FILES`` the
    file name of each format, ``results_file(folder)`` a run folder's results file.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from .errors import ConfigError
from .row_block import RowBlock
from .row_format import row_formatter

DEFAULT_BLOCK_ROWS = 500
#: rows per block when results are read back (a few MB whatever the run length)
READ_BLOCK_ROWS = 10_000
#: a run's results file in each format (``--results``; csv is the default)
RESULTS_FILES = {"csv": "results.csv", "npz": "results.npz"}


def _npz(path) -> bool:
    return str(path).lower().endswith(".npz")


def recorder_for(path: str | Path, columns: list[str], block_rows: int = DEFAULT_BLOCK_ROWS,
                 expected_rows: int | None = None):
    """The recorder of the format ``path`` names: a :class:`~cosim.results_npz.NpzRecorder`
    for ``*.npz``, else a :class:`CsvRecorder` (the same interface)."""
    if _npz(path):
        from .results_npz import NpzRecorder
        return NpzRecorder(path, columns, block_rows, expected_rows)
    return CsvRecorder(path, columns, block_rows, expected_rows)


def results_file(folder: str | Path) -> Path:
    """The results file of the run folder ``folder``: its results.csv, else its results.npz,
    else (neither exists) the results.csv path."""
    folder = Path(folder)
    for name in RESULTS_FILES.values():
        if (folder / name).is_file():
            return folder / name
    return folder / RESULTS_FILES["csv"]


class TapRecorder(RowBlock):
    """A recorder without a file: each block of complete rows goes to ``tap`` only (``(buf,
    n)``, as the file recorders call it), for a run whose rows nobody reads (a sweep case
    that is not kept: its measures are accumulated by a :class:`cosim.metrics.RecordedMeasures`
    tap, to the bit what they would be read back from a file)."""

    def __init__(self, columns: list[str], block_rows: int = DEFAULT_BLOCK_ROWS, tap=None):
        super().__init__(columns, block_rows)
        self.tap = tap
        self.rows_written = 0

    def flush(self) -> None:
        if self._n:
            n, self._n = self._n, 0
            if self.tap is not None:
                self.tap(self.buf, n)
            self.rows_written += n

    def close(self) -> None:
        self.flush()


class CsvRecorder(RowBlock):
    def __init__(self, path: str | Path, columns: list[str], block_rows: int = DEFAULT_BLOCK_ROWS,
                 expected_rows: int | None = None):
        super().__init__(columns, block_rows)
        self.path = Path(path)
        self.rows_written = 0
        #: called with (buf, n) for every block of n complete rows as it is written (see
        #: cosim.metrics.RecordedMeasures), or None
        self.tap = None
        # cosim/row_format.c compiled (first use) now, before a run's loop, not in it
        self._format_rows = row_formatter()
        self._f = open(self.path, "w", newline="")
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()
        self._writer = None
        self._broken: OSError | None = None    # the writer's failure, raised once
        self.writer_cpu_s = 0.0
        if expected_rows is not None:
            from .results_writer import ResultsWriter, use_writer
            if use_writer(int(expected_rows), self.width):
                self._writer = ResultsWriter.start(self.path, self.width)

    def flush(self) -> None:
        if self._f is None or self._broken is not None:
            return
        if self._n:
            if self._writer is not None:
                try:
                    self._writer.send(self.buf, self._n)
                except OSError as exc:       # reported once; what the writer had is written
                    self._writer.kill()
                    self._writer, self._broken, self._n = None, exc, 0
                    raise
            else:
                # the bytes np.savetxt(fmt="%.17g", delimiter=",") writes, a block at once
                self._f.write(self._format_rows(self.buf, self._n, self.width))
            if self.tap is not None:
                self.tap(self.buf, self._n)
            self.rows_written += self._n
            self._n = 0
        self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            try:
                self.flush()
                if self._writer is not None:
                    self._writer.close()           # everything handed over is written
                    self.writer_cpu_s = self._writer.cpu_s
            finally:
                if self._writer is not None:
                    self._writer.kill()            # a no-op once it has finished
                    self._writer = None
                self._f.close()
                self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_header(path: str | Path) -> list[str]:
    if _npz(path):
        from . import results_npz
        return results_npz.read_header(path)
    with open(path) as f:
        return f.readline().rstrip("\n").split(",")


def _column_indices(path: str | Path, names: list[str]) -> list[int]:
    header = read_header(path)
    missing = [n for n in names if n not in header]
    if missing:
        from .errors import suggest
        raise ConfigError(f"{path}: no column '{missing[0]}'{suggest(missing[0], header)}")
    return [header.index(n) for n in names]


def read_columns(path: str | Path, names: Iterable[str]) -> dict[str, np.ndarray]:
    """Named columns of a results.csv as 1-D float arrays (empty arrays if no rows)."""
    if _npz(path):
        from . import results_npz
        return results_npz.read_columns(path, names)
    names = list(dict.fromkeys(names))
    idx = _column_indices(path, names)
    if not names:
        return {}
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=idx, ndmin=2)
    if data.size == 0:
        return {n: np.zeros(0) for n in names}
    return {n: data[:, i].copy() for i, n in enumerate(names)}


def iter_column_blocks(path: str | Path, names: Iterable[str],
                       rows: int = READ_BLOCK_ROWS) -> Iterator[dict[str, np.ndarray]]:
    """The columns of :func:`read_columns`, as consecutive blocks of at most ``rows`` rows."""
    if _npz(path):
        from . import results_npz
        yield from results_npz.iter_column_blocks(path, names, rows)
        return
    names = list(dict.fromkeys(names))
    idx = _column_indices(path, names)
    if not names:
        return
    rows = max(1, int(rows))
    with open(path) as f:
        f.readline()
        while True:
            # one block of lines at a time (memory: one block); none left: done, without
            # loadtxt's UserWarning about no data (silencing it with catch_warnings would reset
            # Python's once-per-call-site record of the user's warnings)
            block = list(itertools.islice(f, rows))
            lines = [line for line in block if line.strip()]
            if lines:
                data = np.loadtxt(lines, delimiter=",", usecols=idx, ndmin=2)
                yield {n: data[:, i] for i, n in enumerate(names)}
            if len(block) < rows:
                return


def has_rows(path: str | Path) -> bool:
    """Whether a results.csv holds a data row after its header (a line that is not blank)."""
    if _npz(path):
        from . import results_npz
        return results_npz.has_rows(path)
    with open(path, "rb") as f:
        f.readline()
        return any(line.strip() for line in f)


def count_rows(path: str | Path) -> int:
    """Number of data rows (lines after the header) of a results.csv."""
    if _npz(path):
        from . import results_npz
        return results_npz.count_rows(path)
    n = 0
    with open(path, "rb") as f:
        f.readline()
        while True:
            chunk = f.read(1 << 20)
            if not chunk:
                return n
            n += chunk.count(b"\n")
