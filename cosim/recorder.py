"""Streaming CSV recorder and reader of recorded columns.

Contract:
  * ``CsvRecorder(path, columns, block_rows)`` writes the header ``columns`` at once,
    then rows in blocks: ``next_row()`` returns a writable float row (numpy view),
    ``commit()`` marks it complete. A block of complete rows is written with
    ``'%.17g'`` (round-trips every float exactly) and flushed when it is full, on
    ``flush()`` and on ``close()``. An uncommitted (partly filled) row is never written,
    so the file never holds a truncated row. Memory: one block.
  * ``read_columns(path, names)`` reads only the named columns back as float arrays.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from .errors import ConfigError

DEFAULT_BLOCK_ROWS = 500


class CsvRecorder:
    def __init__(self, path: str | Path, columns: list[str], block_rows: int = DEFAULT_BLOCK_ROWS):
        self.path = Path(path)
        self.columns = list(columns)
        self._buf = np.zeros((max(1, int(block_rows)), len(self.columns)))
        self._n = 0
        self.rows_written = 0
        self._f = open(self.path, "w", newline="")
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()

    def next_row(self) -> np.ndarray:
        """The row being filled (overwritten until committed)."""
        return self._buf[self._n]

    def commit(self) -> None:
        self._n += 1
        if self._n == len(self._buf):
            self.flush()

    def flush(self) -> None:
        if self._f is None:
            return
        if self._n:
            np.savetxt(self._f, self._buf[: self._n], fmt="%.17g", delimiter=",")
            self.rows_written += self._n
            self._n = 0
        self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            try:
                self.flush()
            finally:
                self._f.close()
                self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_header(path: str | Path) -> list[str]:
    with open(path) as f:
        return f.readline().rstrip("\n").split(",")


def read_columns(path: str | Path, names: Iterable[str]) -> dict[str, np.ndarray]:
    """Named columns of a results.csv as 1-D float arrays (empty arrays if no rows)."""
    header = read_header(path)
    names = list(dict.fromkeys(names))
    missing = [n for n in names if n not in header]
    if missing:
        from .errors import suggest
        raise ConfigError(f"{path}: no column '{missing[0]}'{suggest(missing[0], header)}")
    idx = [header.index(n) for n in names]
    if not names:
        return {}
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=idx, ndmin=2)
    if data.size == 0:
        return {n: np.zeros(0) for n in names}
    return {n: data[:, i].copy() for i, n in enumerate(names)}
