"""results.csv rows formatted and written by a helper process on a core of its own.

Writing a row costs the exact 17-digit decimal conversion of each of its values (about half
a microsecond per value with Python's '%.17g', which takes the multiple-precision path of
the conversion for 17 digits; about 0.1 us with cosim/row_format.c). When a CPU is idle,
the recorder hands its blocks of rows to this writer as raw doubles instead, and the
co-simulation goes on while the writer formats and appends them: the same bytes in
results.csv (cosim.row_format's characters: the C conversion where its compiled file loads
in the writer, else the same '%' operation on the same floats), on another core.

Contract:

* ``use_writer(rows, width)``: whether a run of about ``rows`` rows of ``width`` values
  should use a writer: ``$COSIM_RESULTS_WRITER`` = 0 or 1 decides if set (any other value
  is ignored with one warning line on stderr); else only when
  ``rows * width >= MIN_VALUES`` (below, the start of a process costs more than it saves)
  and a CPU is idle now (:func:`cosim.processes.idle_cpus` >= 1; on a busy machine the
  writer would only compete with the run for a core), never where this interpreter is
  embedded in another program (:func:`cosim.processes.python_executable`).
* ``ResultsWriter.start(path, width)`` starts one (this interpreter with ``-S -E``, no import of
  this package) that appends to ``path``, whose header the recorder has written and
  flushed; None if no process can be started (the recorder then writes the rows itself).
* ``send(values, n)`` hands over the first ``n`` rows of the flat list ``values`` (one
  pipe write of ``n * width`` doubles; a full pipe blocks, so the writer is never more
  than a pipe and a block behind). ``OSError`` naming the writer's own message if it
  stopped (a full disk, say): the rows it had were written, as in-process.
* ``close()`` ends the input and waits until everything is written and the writer has
  exited; ``OSError`` with its one-line message if it failed. ``cpu_s`` is then the
  writer's CPU time (user + system), for budgets that count all the work.
* ``kill()`` stops it at once (what it had is written up to the last complete block);
  never raises. Idempotent with ``close``.

The writer ignores SIGINT and SIGTERM: Ctrl-C and termination are the parent's to handle
(the recorder flushes and closes on its way out), and the rows already handed over are
written whatever happens to the parent: a parent that dies closes the pipe, and the
writer writes what it got and exits.
"""
from __future__ import annotations

import struct
import subprocess
import sys
from array import array

ENV_WRITER = "COSIM_RESULTS_WRITER"
#: below this many values (rows x columns) a run formats its rows itself: with the C
#: conversion (cosim/row_format.c, about 0.1 us per value) a writer's start and the pipe cost
#: about what they save below some 60 000 rows of the paper system (a 60 s run at 1 ms), and a
#: third process beside a figure worker slows a short run on two cores (measured: the paper
#: run's loop 0.038 s without a writer, 0.043 to 0.068 s with one)
MIN_VALUES = 1_000_000
#: seconds ``close`` waits for the writer to finish before it is killed
CLOSE_TIMEOUT_S = 300.0

#: the writer: blocks of (uint32 row count, rows x width native doubles) on stdin, each
#: appended to the file as '%.17g' rows at once; its CPU time on stdout at the end
_CHILD = r"""
import os, signal, struct, sys, time
from array import array
for s in (signal.SIGINT, signal.SIGTERM):
    signal.signal(s, signal.SIG_IGN)
path, width, fast = sys.argv[1], int(sys.argv[2]), None
row = ",".join(["%.17g"] * width) + "\n"
if len(sys.argv) > 3:          # cosim/row_format.c compiled: the same characters, faster
    try:
        import importlib.machinery, importlib.util
        loader = importlib.machinery.ExtensionFileLoader("_row_format", sys.argv[3])
        module = importlib.util.module_from_spec(
            importlib.util.spec_from_file_location("_row_format", sys.argv[3], loader=loader))
        loader.exec_module(module)
        fast = module.format_rows
    except Exception:
        fast = None
inp = sys.stdin.buffer
try:
    with open(path, "a", newline="") as f:
        while True:
            head = inp.read(4)
            if len(head) < 4:
                break
            n = struct.unpack("=I", head)[0]
            data = inp.read(8 * n * width)
            if len(data) < 8 * n * width:
                break
            values = array("d")
            values.frombytes(data)
            f.write(fast(values, n, width) if fast is not None else (row * n) % tuple(values))
            f.flush()
except OSError as e:
    sys.stderr.write(f"cannot write {path}: {e.strerror or e}\n")
    sys.exit(1)
# process_time: the process's CPU clock (os.times counts 10 ms ticks: a short job reads 0.0)
sys.stdout.write(repr(time.process_time()) + "\n")
"""


def use_writer(rows: int, width: int) -> bool:
    """Whether a run of about ``rows`` rows of ``width`` values uses a writer (see the module)."""
    from .processes import choice_setting, idle_cpus, python_executable
    text = choice_setting(ENV_WRITER, ("0", "1"), "")
    if text:
        return text == "1"
    if rows * width < MIN_VALUES or python_executable() is None:
        return False
    return idle_cpus() >= 1.0


class ResultsWriter:
    """A writer process appending '%.17g' rows to one results.csv (see the module)."""

    def __init__(self, proc: subprocess.Popen, path: str, width: int):
        self._proc = proc
        self.path = path
        self.width = width
        self.cpu_s = 0.0

    @classmethod
    def start(cls, path, width: int) -> "ResultsWriter | None":
        from .processes import python_executable
        exe = python_executable()
        if exe is None:
            return None
        from .row_format import extension_file
        fast = extension_file()
        try:
            proc = subprocess.Popen([exe, "-S", "-E", "-c", _CHILD, str(path), str(int(width)),
                                     *([fast] if fast else [])],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    close_fds=True)
        except (OSError, ValueError):
            return None
        return cls(proc, str(path), int(width))

    def send(self, values: list, n: int) -> None:
        """Hand over the first ``n`` rows of ``values`` (see the module)."""
        data = array("d", values[: n * self.width]).tobytes()
        try:
            self._proc.stdin.write(struct.pack("=I", n) + data)
            self._proc.stdin.flush()
        except (OSError, ValueError):
            raise OSError(f"{self.path}: the results writer stopped: {self._stopped()}") from None

    def _stopped(self) -> str:
        """The writer's own message once it has exited (it is waited for)."""
        try:
            _, err = self._communicate()
        except (OSError, ValueError, subprocess.TimeoutExpired):
            self.kill()
            return "it did not answer"
        return self._message(err)

    def close(self) -> None:
        """End of the rows: wait until they are written (see the module)."""
        if self._proc.returncode is not None:
            return
        try:
            out, err = self._communicate()
        except subprocess.TimeoutExpired:
            self.kill()
            raise OSError(f"{self.path}: the results writer did not finish within {CLOSE_TIMEOUT_S:g} s") from None
        if self._proc.returncode != 0:
            raise OSError(f"{self.path}: the results writer failed: {self._message(err)}")
        try:
            self.cpu_s = float((out or b"0").decode().strip() or 0.0)
        except ValueError:
            self.cpu_s = 0.0

    def _message(self, err) -> str:
        """The writer's stderr on one line, or its exit status when it said nothing."""
        text = " ".join((err or b"").decode("utf-8", "replace").split())
        return text or f"exit status {self._proc.returncode}"

    def _communicate(self):
        """(stdout, stderr) of the writer once its input is closed and it has exited."""
        # communicate() flushes and closes stdin (the end of the rows; a broken pipe, a writer
        # that is gone, is ignored there), then reads both pipes to the end
        return self._proc.communicate(timeout=CLOSE_TIMEOUT_S)

    def kill(self) -> None:
        """Stop the writer at once and reap it; never raises."""
        try:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait(timeout=5.0)
        except (OSError, subprocess.TimeoutExpired):
            pass
        for stream in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            try:
                if stream is not None:
                    stream.close()
            except OSError:
                pass
