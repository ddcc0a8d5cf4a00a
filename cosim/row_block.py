"""The block of rows a recorder fills (cosim.recorder's contract), shared by the recorders.

``RowBlock(columns, block_rows)`` holds ``columns``, ``width = len(columns)``, ``block_rows``
and ``buf``, one preallocated flat list of ``block_rows * width`` floats; ``next_row()`` is the
offset in ``buf`` of the row being filled, ``commit()`` marks it complete and
``commit_rows(n)`` the ``n`` rows filled one after the other; a full block is handed to the
subclass's ``flush()``, which writes it (:class:`cosim.recorder.CsvRecorder`,
:class:`cosim.results_npz.NpzRecorder`).
"""
from __future__ import annotations


class RowBlock:
    """The block a recorder fills (the module's contract): ``columns``, ``width``,
    ``block_rows``, the flat list ``buf`` and the rows committed in it; a subclass writes a
    full block in its ``flush()``. Shared by :class:`cosim.recorder.CsvRecorder` and
    :class:`cosim.results_npz.NpzRecorder`."""

    def __init__(self, columns: list[str], block_rows: int):
        self.columns = list(columns)
        self.width = len(self.columns)
        self.block_rows = max(1, int(block_rows))
        self.buf = [0.0] * (self.block_rows * self.width)
        self._n = 0

    def next_row(self) -> int:
        """Offset in ``buf`` of the row being filled (overwritten until committed)."""
        return self._n * self.width

    def commit(self) -> None:
        self._n += 1
        if self._n == self.block_rows:
            self.flush()

    def commit_rows(self, n: int) -> None:
        """``commit()`` of the ``n`` rows filled from ``next_row()`` on, one after the other
        (at most the rows left in the block: the block is written once it is full)."""
        if n <= 0:
            return
        if self._n + n > self.block_rows:
            raise ValueError(f"commit_rows: {n} rows, {self.block_rows - self._n} left in the block")
        self._n += n
        if self._n == self.block_rows:
            self.flush()

    def flush(self) -> None:
        raise NotImplementedError
