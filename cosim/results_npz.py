"""results.npz: a run's rows as binary float64 columns, the option ``--results npz`` of
``cosim run`` (``results="npz"`` of the Python API) for long runs and sweeps; results.csv
stays the default.

The file is a NumPy ``.npz`` archive as ``numpy.savez`` writes one: a zip archive whose
members are stored (not compressed), one ``<column>.npy`` per column of results.csv, named
exactly as the column (``time``, ``plant.theta``, ...), in results.csv's column order, each
a 1-D float64 array with one element per row. ``numpy.load("results.npz")["plant.theta"]``
reads a column; the values are the run's to the last bit, those of results.csv (whose
``%.17g`` round-trips every float).

Contract:

* ``NpzRecorder(path, columns, block_rows, expected_rows=None)``: the interface of
  :class:`cosim.recorder.CsvRecorder` (``buf``, ``next_row``, ``commit``, ``flush``,
  ``close``, ``tap``, ``rows_written``, ``writer_cpu_s``). Each block of complete rows is
  appended, column after column, to one raw file in a hidden temporary folder beside
  ``path`` (``.results.npz.<pid>-*.tmp``, removed by cosim.output's clean-up if the process
  is killed); ``close`` packs the columns into the archive, through a temporary name renamed
  into place, and removes the folder. Memory: one block while running, one block while
  packing, whatever the run's length. Unlike results.csv, the file appears only when the run
  ends (a failed or interrupted run's rows before the failure are packed as CSV keeps them);
  an ``OSError`` of a write is raised from ``flush`` or ``close`` as the CSV recorder raises it.
* The reader, for a file that may come from anywhere (``cosim.load``, figures and measures
  of a run folder): :func:`read_header`, :func:`count_rows`, :func:`has_rows`,
  :func:`read_columns`, :func:`iter_column_blocks` and :func:`read_all` do what
  cosim.recorder's functions of the same names do for results.csv (the same arrays, block
  by block the same layout). The file is checked before anything is read into memory: a
  regular file; a zip archive; at most :data:`MAX_COLUMNS` members, each stored
  (uncompressed) and not encrypted, named ``<name>.npy`` with a name given once that a
  results.csv header could hold (no comma, no control character, at most
  :data:`MAX_NAME` characters); each an ``.npy`` array (format 1.0 or 2.0, its header
  parsed by NumPy's own reader, which evaluates no code and reads no pickle) of dtype
  float64 and one dimension; all of one length; the member's size that of its header and
  data. A member's CRC-32 is checked as it is read to its end. Anything else is a
  :class:`~cosim.errors.ConfigError` of one line naming the file and what is wrong
  (``results.npz: not a results.npz: member 'plant.theta.npy' is an array of int64; ...``).
"""
from __future__ import annotations

import io
import os
import re
import shutil
import sys
import tempfile
import zipfile
from array import array
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from .boundary import check_regular_file, quote, shown_path
from .errors import ConfigError
from .row_block import RowBlock

#: the name of a run's binary results file
FILE_NAME = "results.npz"
#: most columns (members) a results.npz may hold
MAX_COLUMNS = 100_000
#: longest column name
MAX_NAME = 1024
#: rows per block when results are read back (as cosim.recorder.READ_BLOCK_ROWS)
READ_BLOCK_ROWS = 10_000
_DESCR = "<f8" if sys.byteorder == "little" else ">f8"       # array("d") is native
_BAD_NAME = re.compile(r"[,\x00-\x1f\x7f\u0085\u2028\u2029]")
#: a fixed date for the members: the same run gives the same bytes
_DATE = (1980, 1, 1, 0, 0, 0)


def _npy_header(rows: int) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": _DESCR, "fortran_order": False, "shape": (int(rows),)})
    return buf.getvalue()


class NpzRecorder(RowBlock):
    """Rows recorded as float64 columns, packed into a results.npz on close (see the module)."""

    def __init__(self, path: str | Path, columns: list[str], block_rows: int = 500,
                 expected_rows: int | None = None):
        super().__init__(columns, block_rows)
        self.path = Path(path)
        self.rows_written = 0
        self.tap = None
        self.writer_cpu_s = 0.0
        self._blocks: list[int] = []             # rows of each block written, in order
        self._broken = False                     # a write failed: nothing more is written
        self._parts = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.{os.getpid()}-", suffix=".tmp",
                                            dir=self.path.parent))
        try:
            self._f = open(self._parts / "columns.f64", "wb")
        except OSError:
            shutil.rmtree(self._parts, ignore_errors=True)
            raise

    def flush(self) -> None:
        """Append the complete rows of the block to the columns' file: column 0's values of
        the block, then column 1's, ..."""
        if self._f is None or self._broken or not self._n:
            return
        n, w = self._n, self.width
        rows = self.buf[: n * w]
        self._n = 0
        try:
            self._f.write(b"".join(array("d", rows[j::w]).tobytes() for j in range(w)))
            self._f.flush()
        except OSError:              # raised once; the blocks before it are packed on close
            self._broken = True
            raise
        self._blocks.append(n)
        if self.tap is not None:
            self.tap(self.buf, n)
        self.rows_written += n

    def close(self) -> None:
        """Pack the rows written into ``path`` (through a temporary name) and remove the
        temporary folder; idempotent."""
        if self._f is None:
            return
        error = None
        try:
            try:
                self.flush()
            except OSError as e:     # the blocks before it are still packed, then it is raised
                error = e
            self._f.close()
            self._pack()             # the complete blocks (bytes after the last one are not used)
        finally:
            if not self._f.closed:
                self._f.close()
            self._f = None
            shutil.rmtree(self._parts, ignore_errors=True)
        if error is not None:
            raise error

    def _pack(self) -> None:
        from .output import atomic_target
        rows, w = self.rows_written, self.width
        header = _npy_header(rows)
        with atomic_target(self.path) as tmp, open(self._parts / "columns.f64", "rb") as src, \
                zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
            for j, name in enumerate(self.columns):
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_DATE)
                info.compress_type = zipfile.ZIP_STORED
                info.file_size = len(header) + 8 * rows
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=info.file_size > zipfile.ZIP64_LIMIT) as out:
                    out.write(header)
                    start = 0                      # where the block starts in the columns' file
                    for n in self._blocks:
                        src.seek(start + 8 * n * j)
                        out.write(src.read(8 * n))
                        start += 8 * n * w

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------- reading
def _refuse(path, what: str) -> ConfigError:
    return ConfigError(f"{shown_path(path)}: not a results.npz: {what}")


class _Archive:
    """A checked results.npz (see the module): its ``columns`` (name -> zip member, in order),
    the ``offsets`` of each column's data in its member, and ``rows``."""

    def __init__(self, path: str | Path):
        self.path = check_regular_file(path, "results file")
        try:
            self.zf = zipfile.ZipFile(self.path)
        except zipfile.BadZipFile:
            raise _refuse(self.path, "not a zip archive") from None
        except (zipfile.LargeZipFile, NotImplementedError, EOFError, ValueError, OSError) as e:
            raise _refuse(self.path, f"broken zip archive: {' '.join(str(e).split())[:200]}") from None
        try:
            self._check()
        except BaseException:
            self.zf.close()
            raise

    def _check(self) -> None:
        infos = self.zf.infolist()
        size = os.path.getsize(self.path)
        if len(infos) > MAX_COLUMNS:
            raise _refuse(self.path, f"{len(infos)} members exceed the limit of {MAX_COLUMNS} columns")
        self.columns: dict[str, zipfile.ZipInfo] = {}
        self.offsets: dict[str, int] = {}
        self.dtypes: dict[str, np.dtype] = {}
        rows = None
        for info in infos:
            member = info.filename
            name = member[:-4] if member.endswith(".npy") else ""
            if not name:
                raise _refuse(self.path, f"member {quote(member)} is not <column>.npy")
            if len(name) > MAX_NAME or _BAD_NAME.search(name):
                raise _refuse(self.path, f"member {quote(member)}: a column name has at most {MAX_NAME} characters, "
                                         "no comma and no control character")
            if name in self.columns:
                raise _refuse(self.path, f"column {quote(name)} appears twice")
            if info.flag_bits & 0x1:
                raise _refuse(self.path, f"member {quote(member)} is encrypted")
            if info.compress_type != zipfile.ZIP_STORED:
                raise _refuse(self.path, f"member {quote(member)} is compressed; a results.npz holds stored "
                                         "members (numpy.savez, not savez_compressed)")
            if info.compress_size != info.file_size or info.header_offset + info.compress_size > size:
                # a stored member's bytes are in the file: no size it declares can exceed the file's
                raise _refuse(self.path, f"member {quote(member)} declares {info.file_size} bytes, more than the "
                                         "archive holds")
            n, offset = self._npy(info)
            if rows is None:
                rows = n
            elif n != rows:
                raise _refuse(self.path, f"column {quote(name)} has {n} rows, {quote(next(iter(self.columns)))} "
                                         f"{rows}")
            self.columns[name] = info
            self.offsets[name] = offset
        if not self.columns:
            raise _refuse(self.path, "no column")
        self.rows = rows

    def _npy(self, info: zipfile.ZipInfo) -> tuple[int, int]:
        """(rows, offset of the data) of a member holding a 1-D float64 .npy array."""
        member = info.filename
        fmt = np.lib.format
        try:
            with self.zf.open(info) as f:
                version = fmt.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = fmt.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, fortran, dtype = fmt.read_array_header_2_0(f)
                else:                         # 3.0 only for field names beyond Latin-1: never a column
                    raise ValueError(f"npy format {version[0]}.{version[1]} is not 1.0 or 2.0")
                offset = f.tell()
        except (ValueError, TypeError, SyntaxError, EOFError, OSError, zipfile.BadZipFile, UnicodeDecodeError) as e:
            raise _refuse(self.path, f"member {quote(member)} is not an .npy array: "
                                     f"{' '.join(str(e).split())[:200]}") from None
        if dtype.kind != "f" or dtype.itemsize != 8:
            raise _refuse(self.path, f"member {quote(member)} is an array of {dtype}; a column is float64")
        if len(shape) != 1:
            raise _refuse(self.path, f"member {quote(member)} is an array of shape {shape}; a column has one "
                                     "dimension")
        rows = int(shape[0])
        if info.file_size != offset + 8 * rows:
            raise _refuse(self.path, f"member {quote(member)} holds {info.file_size - offset} bytes of data for "
                                     f"{rows} rows of 8 bytes")
        self.dtypes[member] = dtype              # float64 of either byte order
        return rows, offset

    def names(self, wanted: Iterable[str]) -> list[str]:
        names = list(dict.fromkeys(wanted))
        missing = [n for n in names if n not in self.columns]
        if missing:
            from .errors import suggest
            raise ConfigError(f"{self.path}: no column '{missing[0]}'{suggest(missing[0], list(self.columns))}")
        return names

    def blocks(self, names: list[str], rows: int) -> Iterator[np.ndarray]:
        """(n, len(names)) C-ordered float64 arrays of consecutive rows, ``rows`` at most each."""
        streams = {}
        try:
            for n in names:
                f = self.zf.open(self.columns[n])
                streams[n] = f
                f.read(self.offsets[n])                    # the .npy header, checked already
            done = 0
            while done < self.rows:
                k = min(rows, self.rows - done)
                data = np.empty((k, len(names)))
                for i, n in enumerate(names):
                    raw = streams[n].read(8 * k)
                    if len(raw) != 8 * k:
                        raise EOFError(f"column {n!r} ends after {done + len(raw) // 8} rows")
                    data[:, i] = np.frombuffer(raw, dtype=self.dtypes[self.columns[n].filename])
                done += k
                if done == self.rows:
                    for f in streams.values():             # to the member's end: its CRC-32 is checked
                        f.read(1)
                yield data
        except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
            raise _refuse(self.path, f"damaged: {' '.join(str(e).split())[:200]}") from None
        finally:
            for f in streams.values():
                f.close()

    def close(self) -> None:
        self.zf.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_header(path: str | Path) -> list[str]:
    """The column names of a results.npz, in order."""
    with _Archive(path) as a:
        return list(a.columns)


def count_rows(path: str | Path) -> int:
    with _Archive(path) as a:
        return a.rows


def has_rows(path: str | Path) -> bool:
    return count_rows(path) > 0


def read_columns(path: str | Path, names: Iterable[str]) -> dict[str, np.ndarray]:
    """Named columns as 1-D float arrays (empty if no rows), as cosim.recorder.read_columns."""
    with _Archive(path) as a:
        names = a.names(names)
        if not names:
            return {}
        parts = list(a.blocks(names, max(a.rows, 1)))
        if not parts:
            return {n: np.zeros(0) for n in names}
        return {n: parts[0][:, i].copy() for i, n in enumerate(names)}


def iter_column_blocks(path: str | Path, names: Iterable[str],
                       rows: int = READ_BLOCK_ROWS) -> Iterator[dict[str, np.ndarray]]:
    """The columns of :func:`read_columns` as consecutive blocks of at most ``rows`` rows:
    views of one C-ordered array per block, as cosim.recorder.iter_column_blocks gives them
    for results.csv (the measures are the same to the last bit)."""
    with _Archive(path) as a:
        names = a.names(names)
        if not names:
            return
        for data in a.blocks(names, max(1, int(rows))):
            yield {n: data[:, i] for i, n in enumerate(names)}


def read_all(path: str | Path) -> np.ndarray:
    """Every column as one structured array (one float64 field per column, named as the
    column), as cosim.api.read_results gives results.csv."""
    with _Archive(path) as a:
        names = list(a.columns)
        out = np.empty(a.rows, dtype=[(n, "f8") for n in names])
        done = 0
        for data in a.blocks(names, READ_BLOCK_ROWS):
            for i, n in enumerate(names):
                out[n][done:done + len(data)] = data[:, i]
            done += len(data)
        return out
