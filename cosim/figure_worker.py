"""The figures of a run drawn by worker processes started before the run, so that
matplotlib's import (most of a figure's cost in a fresh process) and the drawing run on
the other core while this process co-simulates and computes the measures.

Contract:

* ``FigureWorkers(n)`` starts ``n`` processes ``python -m cosim.figure_worker`` (the
  interpreter of this process, this ``cosim`` package first on its path; ``n=None``:
  :func:`default_workers`). Each imports matplotlib and :mod:`cosim.plots`, draws one
  throw-away figure in memory (the font and text caches loaded) unless the job is waiting
  already, and waits for one job on its stdin. Nothing is started when ``n`` is 0 or this
  process's interpreter is not a Python executable (:func:`cosim.processes.python_executable`:
  Python embedded in another program).
* ``submit(figures, csv_path, out_dir, dpi, subtitle)`` sends each worker its share of the
  figures (round robin, in order) and returns at once; ``wait()`` returns the written paths
  in the order of ``figures``. The worker draws its share with :func:`draw_shared` (with
  two CPUs, it and a forked copy of it each draw half): the files are those an in-process
  :func:`cosim.plots.make_figures` writes (the same function on the same rows). A share
  whose worker could not start, died, or reported an error is drawn in this process by
  ``make_figures``, so a figure is never lost and an error is raised here exactly as
  without workers.
* ``close()`` (also on leaving ``with``) kills every worker that is still running (one
  that got no job, or whose answer was not collected: a run that failed, was interrupted
  or has no figures) and reaps them all. Always call it: no process is left behind.

Protocol (one line each way, JSON): the job ``{"figures": [...], "csv": path, "out": dir,
"dpi": n, "subtitle": text}`` (figures as in system.json); the answer ``{"ok": true,
"written": [paths]}`` or ``{"ok": false, "error": text}`` on the worker's stdout, prefixed
by ``RESULT_PREFIX`` (anything else a library prints there is ignored).

``COSIM_FIGURE_WORKERS`` (an integer >= 0; any other value is ignored with one warning line
on stderr) overrides the number of workers
(:func:`default_workers`: 1 when a CPU is idle when the run starts and matplotlib is not
imported yet, else 0).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

from .processes import idle_cpus, ignored_setting, python_executable, usable_cpus

#: the line of the worker's stdout that carries its answer starts with this
RESULT_PREFIX = "cosim-figure-worker:"
#: seconds to wait for a killed worker to be reaped
CLOSE_TIMEOUT_S = 5.0
ENV_WORKERS = "COSIM_FIGURE_WORKERS"


def default_workers() -> int:
    """Workers for one run's figures: ``$COSIM_FIGURE_WORKERS`` if set to an integer >= 0;
    else 0 when matplotlib is imported in this process already (drawing here costs less
    than importing it again elsewhere); else 1 when a CPU of this process's is idle now
    (:func:`idle_cpus` >= 1: one co-simulates, one draws), else 0: on a machine whose cores
    are all busy a worker would only add its own start-up to the CPU time."""
    text = os.environ.get(ENV_WORKERS, "").strip()
    if text:
        try:
            n = int(text)
        except ValueError:
            n = -1
        if n >= 0:
            return n
        ignored_setting(ENV_WORKERS, text, "a whole number >= 0")
    if "matplotlib" in sys.modules:       # imported here already: drawing here is cheaper
        return 0
    return 1 if idle_cpus() >= 1.0 else 0


def _figure_dicts(figures) -> list[dict]:
    out = []
    for f in figures:
        series = []
        for s in f.series:
            sd = {"label": s.label}
            sd.update({"column": s.column} if s.column is not None else {"expr": s.expr})
            series.append(sd)
        out.append({"file": f.file, "title": f.title, "ylabel": f.ylabel, "series": series,
                    "zoom_from": f.zoom_from})
    return out


def _figure_specs(dicts: list[dict]):
    from .system import FigureSpec, SeriesSpec
    return [FigureSpec(file=d["file"], title=d["title"], ylabel=d["ylabel"],
                       series=[SeriesSpec(label=s["label"], column=s.get("column"), expr=s.get("expr"))
                               for s in d["series"]], zoom_from=d.get("zoom_from")) for d in dicts]


class FigureWorkers:
    """Worker processes for one run's figures (see the module docstring)."""

    def __init__(self, n: int | None = None):
        n = default_workers() if n is None else max(0, int(n))
        self.procs: list = []
        self._jobs: list = []           # (proc or None, [figure indices])
        self._figures: list = []
        self._args: tuple = ()
        exe = python_executable()          # None where Python is embedded in another program
        if n == 0 or exe is None:
            return
        env = dict(os.environ)
        here = str(Path(__file__).resolve().parent.parent)     # the folder holding this cosim package
        env["PYTHONPATH"] = os.pathsep.join([here] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        env.pop("MPLBACKEND", None)     # the worker draws with Agg whatever the user's default is
        for _ in range(n):
            try:
                self.procs.append(subprocess.Popen(
                    [exe, "-m", "cosim.figure_worker"], stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, env=env, text=True, close_fds=True))
            except OSError:
                break

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def submit(self, figures, csv_path, out_dir, dpi: int = 120, subtitle: str = "") -> None:
        """Hand the figures to the workers (returns at once; :meth:`wait` collects them)."""
        self._figures = list(figures)
        self._args = (str(Path(csv_path).absolute()), str(Path(out_dir).absolute()), int(dpi), str(subtitle))
        procs = [p for p in self.procs if p.poll() is None]
        shares = [list(range(i, len(self._figures), len(procs))) for i in range(len(procs))] if procs else []
        self._jobs = []
        for proc, share in zip(procs, shares):
            if not share:
                continue
            job = {"figures": _figure_dicts([self._figures[i] for i in share]), "csv": self._args[0],
                   "out": self._args[1], "dpi": self._args[2], "subtitle": self._args[3]}
            try:
                proc.stdin.write(json.dumps(job) + "\n")
                proc.stdin.close()
            except OSError:                 # the worker died: its share is drawn here
                proc = None
            self._jobs.append((proc, share))
        done = {i for _, share in self._jobs for i in share}
        rest = [i for i in range(len(self._figures)) if i not in done]
        if rest:
            self._jobs.append((None, rest))

    def wait(self) -> list[Path]:
        """The figures' paths, in the order given to :meth:`submit`, once all are written."""
        from .plots import make_figures
        csv, out, dpi, subtitle = self._args
        written: dict[int, Path] = {}
        redo: list[int] = []
        for proc, share in self._jobs:
            answer = self._answer(proc) if proc is not None else None
            if answer is not None and answer.get("ok") and len(answer.get("written", ())) == len(share):
                written.update({i: Path(p) for i, p in zip(share, answer["written"])})
            else:
                redo += share
        if redo:                          # drawn here, as without workers (errors raised here)
            redo.sort()
            paths = make_figures([self._figures[i] for i in redo], csv, out, dpi=dpi, subtitle=subtitle)
            written.update(zip(redo, paths))
        self._jobs = []
        return [written[i] for i in range(len(self._figures))]

    @staticmethod
    def _answer(proc) -> dict | None:
        try:
            text = proc.stdout.read()
            proc.wait()
        except (OSError, ValueError):
            return None
        for line in reversed(text.splitlines()):
            if line.startswith(RESULT_PREFIX):
                try:
                    return json.loads(line[len(RESULT_PREFIX):])
                except ValueError:
                    return None
        return None

    def close(self) -> None:
        """End every worker still running (see the module docstring); never raises. A worker
        that got no job, or whose answer was not collected, is killed at once; one that
        answered is reaped."""
        for proc in self.procs:
            try:
                if proc.poll() is None:
                    proc.kill()
                proc.wait(timeout=CLOSE_TIMEOUT_S)
            except (OSError, subprocess.TimeoutExpired):
                pass
            for stream in (proc.stdin, proc.stdout):
                try:
                    if stream is not None:
                        stream.close()
                except OSError:
                    pass
        self.procs = []


def _warm_up() -> None:
    """Draw a small figure into memory: matplotlib's modules, the font and its text layout
    loaded before the job arrives."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 1.5))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="x")
    ax.set_xlabel("time [s]")
    ax.set_title("warm-up", fontsize=8)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(io.BytesIO(), format="png", dpi=50, pil_kwargs={"compress_level": 1})


def _die_with_parent() -> None:
    """Linux: ask for SIGKILL when the process that forked this one ends (a worker killed by
    ``close`` takes its helper with it); elsewhere nothing."""
    try:
        import ctypes
        import signal
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError, TypeError, ValueError):
        pass


def _draw_share(figures, prepared, indices, out, dpi, subtitle) -> dict:
    from .plots import draw_figure
    return {i: draw_figure(figures[i], prepared[i], out, dpi, subtitle) for i in indices}


def draw_shared(figures, csv_path, out_dir, dpi: int = 120, subtitle: str = "") -> list[Path]:
    """The files :func:`cosim.plots.make_figures` writes, drawn by this process and a forked
    helper at once where that can be faster.

    The results are read once (:func:`cosim.plots.prepare_figures`); with two figures or more,
    ``os.fork`` available and two usable CPUs (the parent run waits meanwhile), a forked copy of
    this process (matplotlib imported and warm) draws every second figure while this one draws
    the others; the same function on the same data, so the same bytes. A helper that fails or
    dies is reported by its exit status, and its figures are then drawn here: a figure is never
    lost, and an error is raised here as ``make_figures`` raises it."""
    from .plots import prepare_figures
    figures = list(figures)
    if not figures:
        return []
    prepared = prepare_figures(figures, csv_path)
    everything = list(range(len(figures)))
    if len(figures) < 2 or not hasattr(os, "fork") or usable_cpus() < 2:
        done = _draw_share(figures, prepared, everything, out_dir, dpi, subtitle)
        return [done[i] for i in everything]
    mine, theirs = everything[0::2], everything[1::2]
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    with warnings.catch_warnings():
        # Python 3.12+ warns when a process with other threads forks: here numpy's BLAS pool,
        # whose fork handlers make that safe, and a child that only draws and exits
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:                                    # the helper: its share, then its exit status
        code = 1
        try:
            _die_with_parent()
            if os.getppid() != parent:              # the parent ended before the request took
                os._exit(1)
            _draw_share(figures, prepared, theirs, out_dir, dpi, subtitle)
            code = 0
        except BaseException:                       # noqa: BLE001  (drawn again by the parent)
            pass
        finally:
            os._exit(code)
    try:
        done = _draw_share(figures, prepared, mine, out_dir, dpi, subtitle)
    finally:
        _, status = os.waitpid(pid, 0)
    helper_ok = os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    if helper_ok:
        done.update({i: Path(out_dir) / figures[i].file for i in theirs})
    else:
        done.update(_draw_share(figures, prepared, theirs, out_dir, dpi, subtitle))
    return [done[i] for i in everything]


def _job_waiting() -> bool:
    """True when the job is on stdin already (the run ended before this worker was ready)."""
    try:
        import select
        return bool(select.select([sys.stdin], [], [], 0)[0])
    except (OSError, ValueError, TypeError):   # no select on this stream (Windows pipes)
        return False


def main() -> int:
    """The worker: warm up, read one job from stdin, draw it, answer on stdout. Ctrl-C is
    the parent's to handle (it ends the worker); a parent that dies closes the worker's
    stdin, and the worker exits."""
    import signal
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        pass
    try:
        import cosim.plots  # noqa: F401  (numpy, the readers)
        if not _job_waiting():               # else the warm-up would only delay the job
            _warm_up()
    except Exception:
        pass                                 # the job's own drawing reports what is wrong
    line = sys.stdin.readline()
    if not line.strip():                     # closed without a job: the run needs no figures
        return 0
    try:
        job = json.loads(line)
        paths = draw_shared(_figure_specs(job["figures"]), job["csv"], job["out"], dpi=int(job["dpi"]),
                            subtitle=job["subtitle"])
        answer = {"ok": True, "written": [str(p) for p in paths]}
    except BaseException as exc:             # noqa: BLE001  (reported; the parent draws it again)
        answer = {"ok": False, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
    sys.stdout.write(RESULT_PREFIX + json.dumps(answer) + "\n")
    sys.stdout.flush()
    # the parent reads until this process's stdout closes: leave now, without the teardown
    # of an interpreter that imported matplotlib (a tenth of a second; the files are closed)
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
