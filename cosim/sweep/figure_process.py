"""The figures of a sweep drawn by a process started as the sweep starts, so that
matplotlib's import (about 0.5 s, more than half of the figures' cost) runs while this
process plans the sweep and the cases run, not after the last case.

Contract:

* ``FigureProcess.start()`` returns a started FigureProcess, or None (the figures are then
  drawn in this process, :func:`cosim.sweep.plots.make_figures`) when matplotlib is imported
  here already (drawing here costs less than importing it again elsewhere), this process
  may use one CPU only (the process could never run beside the cases: it would only add
  its own start-up), or no process can be started. The process is started as the sweep's
  local workers are (:func:`cosim.sweep.execute.start_method`: forked where that is safe,
  else from the fork server), ignores Ctrl-C (this process handles it) and ends with this
  process. It imports matplotlib and :mod:`cosim.sweep.plots` at once, at the priority of
  this process (the import takes CPU time the cases do not use; where they use every CPU,
  a share of it, as drawing here after them would take all of it), and waits for a job.
* ``submit(plan, rows, out)`` sends the job and returns at once (the sweep sends it as its
  last case ends, so that the figures are drawn while its workers end);
  ``draw(plan, rows, out)`` sends it unless sent and returns the paths written: the files
  ``make_figures(plan, rows, out)`` writes here (the same function on the same rows, the
  plan's figure part: :func:`figure_plan`). If the process died, could not import
  matplotlib or reported an error, the figures are drawn here by ``make_figures``, so a
  figure is never lost and an error is raised here exactly as without the process.
* ``close()`` ends the process if it still runs (no job: the sweep was refused, failed or
  interrupted, or drew no figures) and reaps it. Always call it: no process is left behind.

Protocol (a multiprocessing Pipe): the job ``(plan, rows, out)``, or None to end; the
answer ``("ok", [paths])`` or ``("error", text)``.
"""
from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: seconds to wait for an ended process to be reaped
CLOSE_TIMEOUT_S = 5.0


@dataclass
class FigurePlan:
    """What :func:`cosim.sweep.plots.make_figures` reads of a sweep's Plan: its name, design,
    the base system and the models (without their parsed modelDescription, which the
    figures do not read) of each controller label."""
    name: str
    design: Any
    variants: dict
    models: dict


def figure_plan(plan) -> FigurePlan:
    """The figure part of a Plan (:class:`FigurePlan`), small and picklable."""
    return FigurePlan(plan.name, plan.design, dict(plan.variants),
                      {label: {inst: dataclasses.replace(m, description=None) for inst, m in models.items()}
                       for label, models in plan.models.items()})


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def worth_starting() -> bool:
    """Whether a figure process would save time: matplotlib is not imported here yet and
    this process may use two CPUs or more."""
    return "matplotlib" not in sys.modules and _usable_cpus() >= 2


def _serve(conn, client_pid: int) -> None:
    """The process: import, then draw one job (see the module docstring)."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from . import execute
    execute._WORKDIR.clear()           # forked: the client's, if any, is not this process's
    execute.die_with(client_pid)
    error = None
    try:
        from matplotlib.backends import backend_agg  # noqa: F401  (most of the cost)
        from matplotlib import figure  # noqa: F401
        from . import plots
    except BaseException as e:         # noqa: BLE001  (the client draws instead)
        error = f"{type(e).__name__}: {e}"
    try:
        job = conn.recv()
    except (EOFError, OSError):
        return
    if job is None:
        return
    if error is not None:
        conn.send(("error", error))
        return
    plan, rows, out = job
    try:
        written = plots.make_figures(plan, rows, Path(out))
    except BaseException as e:         # noqa: BLE001
        conn.send(("error", f"{type(e).__name__}: {e}"))
        return
    conn.send(("ok", [str(p) for p in written]))


class FigureProcess:
    """A started figure process (see the module docstring)."""

    def __init__(self, proc, conn):
        self.proc, self.conn = proc, conn
        self._sent = None           # the rows of the job sent, once sent

    @classmethod
    def start(cls) -> "FigureProcess | None":
        """A started process where it is worth it (:func:`worth_starting`), else None."""
        return cls.launch() if worth_starting() else None

    @classmethod
    def launch(cls) -> "FigureProcess | None":
        """A started process; None if none can be started."""
        from .execute import main_script_hidden, mp_context
        import warnings
        try:
            ctx = mp_context()
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(there, os.getpid()), name="cosim-sweep-figures", daemon=True)
            sys.stdout.flush()         # a forked copy would write what is buffered again
            sys.stderr.flush()
            with main_script_hidden(), warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)   # fork beside numpy's BLAS threads
                proc.start()
            there.close()
        except Exception:
            return None
        return cls(proc, here)

    def submit(self, plan, rows: list[dict], out: Path) -> None:
        """Send the job and return at once (the process draws while this one goes on)."""
        if self._sent is None:
            self._sent = list(rows)
            try:
                self.conn.send((figure_plan(plan), self._sent, str(out)))
            except (OSError, ValueError):
                pass                    # dead: draw() draws here

    def draw(self, plan, rows: list[dict], out: Path) -> list[Path]:
        """The figures of ``rows`` in ``out``, drawn by the process (the job :meth:`submit`
        sent if its rows are these, else these) or, failing that, here."""
        from .plots import make_figures
        answer = None
        try:
            if self._sent is not None and self._sent != rows:
                raise ValueError("another job was sent")
            self.submit(plan, rows, out)
            while answer is None:
                if self.conn.poll(0.05):
                    answer = self.conn.recv()
                elif not self.proc.is_alive() and not self.conn.poll(0):
                    break
        except (EOFError, OSError, ValueError):
            answer = None
        finally:
            self.close()
        if answer is not None and answer[0] == "ok":
            return [Path(p) for p in answer[1]]
        return make_figures(plan, rows, out)      # the process failed: here, errors and all

    def close(self) -> None:
        if self.proc.is_alive():
            try:
                self.conn.send(None)
            except (OSError, ValueError):
                pass
            self.proc.join(0.2)
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(CLOSE_TIMEOUT_S)
        try:
            self.conn.close()
        except OSError:
            pass
