"""The figures of a run drawn by worker processes started before the run, so that
matplotlib's import (most of a figure's cost in a fresh process) and the drawing run on
the other core while this process co-simulates and computes the measures.

Contract:

* ``FigureWorkers(n, fork=False)`` starts ``n`` processes ``python -m cosim.figure_worker``
  (the interpreter of this process, this ``cosim`` package first on its path; ``n=None``:
  :func:`default_workers`); with ``fork=True`` (the ``cosim`` command, a process of its
  own) they are forked from this process where that is safe (:func:`can_fork`: Linux, no
  other Python thread), after numpy and :mod:`cosim.plots` are imported here, so a worker
  has only matplotlib to import (:func:`fork_worker`). Each imports :mod:`cosim.plots`,
  then matplotlib, then draws one throw-away figure in memory (the font and text caches
  loaded), each step only while the job has not arrived (after it, a step would only delay
  the job), says it is ready (a line ``READY_LINE`` on its stdout) and waits for one job on
  its stdin. On Linux that warm-up runs in a thread of its own at the lowest priority
  (nice 19: Linux keeps a nice value per thread), so that it only takes CPU time the run and
  its results writer leave idle; the thread that reads the job and draws keeps the priority
  the worker started with, so the drawing after the loop runs at once. Nothing is started
  when ``n`` is 0 or this process's interpreter is not a Python executable
  (:func:`cosim.processes.python_executable`: Python embedded in another program).
* ``submit(figures, csv_path, out_dir, dpi, subtitle)`` reads the figures' data
  (:func:`cosim.plots.prepare_figures`, in this process: it waits for the workers anyway, and
  a worker is often still importing matplotlib then), sends each worker its share of the
  figures with their data (round robin, in order) and returns; ``wait()`` returns the
  written paths in the order of ``figures``. A worker still warming up when the figures are submitted
  gives its warm-up thread its priority back as the job arrives, where the system lets a
  process raise a priority (root with CAP_SYS_NICE, or an RLIMIT_NICE that allows it:
  :func:`can_restore_priority`); where it does not, and no CPU would be left for the
  warm-up once this process waits (:func:`_cpu_for_warm_up`: at the lowest priority it
  would wait for the machine's other jobs), the worker gets no job: it is ended, and its
  share is drawn in this process. The worker draws its share with :func:`draw_shared` (with
  two CPUs, it and a forked copy of it each draw half): the files are those an in-process
  :func:`cosim.plots.make_figures` writes (the same function on the same rows). A share
  whose worker could not start, died, or reported an error is drawn in this process by
  ``make_figures``, so a figure is never lost and an error is raised here exactly as
  without workers.
* ``close()`` (also on leaving ``with``) kills every worker that is still running (one
  that got no job, or whose answer was not collected: a run that failed, was interrupted
  or has no figures) and reaps them all. Always call it: no process is left behind.

Protocol (one line each way, JSON): the job ``{"figures": [...], "csv": path, "out": dir,
"dpi": n, "subtitle": text, "parts": path}`` (figures as in system.json; ``parts``, the
file of the figures' data that ``submit`` read while the worker may still be importing
matplotlib (:func:`write_parts`; removed by ``wait`` and ``close``); without it, the worker
reads ``csv`` itself); the answer ``{"ok": true,
"written": [paths]}`` or ``{"ok": false, "error": text}`` on the worker's stdout, prefixed
by ``RESULT_PREFIX`` (anything else a library prints there is ignored).

``COSIM_FIGURE_WORKERS`` (an integer >= 0; any other value is ignored with one warning line
on stderr) overrides the number of workers
(:func:`default_workers`: 1 when this process may use two CPUs or more and matplotlib is not
imported yet, on a platform other than Linux only when a CPU is idle as the run starts; else 0).
"""
from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import threading
import warnings
import weakref
from pathlib import Path

from .processes import add_background, discard_background, idle_cpus, ignored_setting, python_executable, usable_cpus

#: the line of the worker's stdout that carries its answer starts with this
RESULT_PREFIX = "cosim-figure-worker:"
#: the worker's line on stdout once it is warm (matplotlib imported, a figure drawn)
READY_LINE = "cosim-figure-worker-ready"
#: the nice value of the worker's warm-up thread (Linux), the lowest priority there is
WARM_UP_NICE = 19
#: seconds to wait for a killed worker to be reaped
CLOSE_TIMEOUT_S = 5.0
ENV_WORKERS = "COSIM_FIGURE_WORKERS"


def default_workers() -> int:
    """Workers for one run's figures: ``$COSIM_FIGURE_WORKERS`` if set to an integer >= 0;
    else 0 when matplotlib is imported in this process already (drawing here costs less
    than importing it again elsewhere) or this process may use one CPU only (the worker
    could never run beside the run: it would only add its own start-up); else, on Linux,
    1: its warm-up runs at the lowest priority (:func:`start_warm_up`), so it takes only CPU
    time nothing else wants, however busy the machine, and a worker not ready when the loop
    ends on a machine with no CPU left for it is ended and the figures drawn here
    (:meth:`FigureWorkers.submit`); elsewhere (a nice value per process: the warm-up would
    compete with the run) 1 when a CPU of this process's is idle now (:func:`idle_cpus` >= 1),
    else 0."""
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
    if usable_cpus() < 2:
        return 0
    return 1 if sys.platform.startswith("linux") or idle_cpus() >= 1.0 else 0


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


def write_parts(parts: list) -> Path:
    """:func:`cosim.plots.prepare_figures` output (per figure, per series, ``((t, y), dense,
    detail window)``) written to a new private temporary file (``mkstemp``: this user only) of
    the system's temporary folder: the arrays and, as a JSON text array, the flags (per
    figure, per series ``[dense, has a window]``) in one ``.npz`` archive. Through a file, not
    the job's pipe: a pipe holds 64 KiB, and a worker that is stopped or stuck must not keep
    this process waiting in ``submit``. :func:`read_parts` gives back the same arrays, bit
    for bit. The caller removes the file."""
    import tempfile

    import numpy as np
    arrays, series = {}, []
    for i, figure in enumerate(parts):
        flags = []
        for j, ((t, y), dense, window) in enumerate(figure):
            arrays[f"t{i}_{j}"], arrays[f"y{i}_{j}"] = np.asarray(t), np.asarray(y)
            if window is not None:
                arrays[f"wt{i}_{j}"], arrays[f"wy{i}_{j}"] = np.asarray(window[0]), np.asarray(window[1])
            flags.append([bool(dense), window is not None])
        series.append(flags)
    arrays["series"] = np.array(json.dumps(series))
    fd, name = tempfile.mkstemp(prefix="cosim-figure-data-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    return Path(name)


def read_parts(path: str | Path) -> list:
    """The parts :func:`write_parts` wrote to ``path`` (arrays only: nothing is unpickled)."""
    import numpy as np
    with np.load(path, allow_pickle=False) as a:
        series = json.loads(str(a["series"]))
        return [[((a[f"t{i}_{j}"], a[f"y{i}_{j}"]), bool(dense),
                  (a[f"wt{i}_{j}"], a[f"wy{i}_{j}"]) if has_window else None)
                 for j, (dense, has_window) in enumerate(flags)] for i, flags in enumerate(series)]


def _ready(proc) -> bool | None:
    """Whether the worker ``proc`` has said it is ready (:data:`READY_LINE` on its stdout,
    read here without waiting); None where that cannot be known without waiting (no
    ``select`` on pipes: Windows) or the worker has closed its stdout (it died: its share is
    drawn here by :meth:`FigureWorkers.wait`)."""
    ready = getattr(proc, "cosim_ready", False)
    if ready:
        return True
    try:
        import select
        while select.select([proc.stdout], [], [], 0)[0]:
            line = proc.stdout.readline()
            if not line:
                return None
            if line.strip() == READY_LINE:
                proc.cosim_ready = True
                return True
    except (OSError, ValueError, TypeError, ImportError):
        return None
    return False


_CAN_RESTORE: list = []


def can_restore_priority() -> bool:
    """Whether a thread of this process (and so of a worker it starts: the same user,
    capabilities and limits) given the lowest priority can be given its priority back:
    tried once per process on a thread of its own (Linux; False elsewhere)."""
    if not _CAN_RESTORE:
        result = []

        def attempt() -> None:
            tid = threading.get_native_id()
            try:
                base = os.getpriority(os.PRIO_PROCESS, tid)
                result.append(lower_thread_priority() and restore_priority(tid, base))
            except (OSError, AttributeError):
                result.append(False)
        thread = threading.Thread(target=attempt, name="cosim-priority-probe", daemon=True)
        thread.start()
        thread.join()
        _CAN_RESTORE.append(bool(result and result[0]))
    return _CAN_RESTORE[0]


def _cpu_for_warm_up() -> bool:
    """Whether a CPU is left for the workers still warming up once this process waits: at
    the lowest priority they only get one that no other task wants (:func:`idle_cpus`, which
    leaves their own warm-up threads out)."""
    return idle_cpus() >= 1.0


class ForkedWorker:
    """What :class:`FigureWorkers` uses of a ``subprocess.Popen`` (``pid``, ``stdin``,
    ``stdout``, ``returncode``, ``poll``, ``wait``, ``kill``, ``send_signal``), for a worker
    forked from this process (:func:`fork_worker`)."""

    def __init__(self, pid: int, stdin, stdout):
        self.pid, self.stdin, self.stdout = pid, stdin, stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:          # reaped elsewhere: its status is lost
                self.returncode = -1
            else:
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if timeout is None:
            while self.returncode is None:
                try:
                    _, status = os.waitpid(self.pid, 0)
                    self.returncode = os.waitstatus_to_exitcode(status)
                except ChildProcessError:
                    self.returncode = -1
                except InterruptedError:       # pragma: no cover  (retried by Python itself)
                    continue
            return self.returncode
        import time
        end = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() > end:
                raise subprocess.TimeoutExpired(f"figure worker {self.pid}", timeout)
            time.sleep(0.002)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:         # pragma: no cover  (ended meanwhile)
                pass

    def kill(self) -> None:
        import signal
        self.send_signal(signal.SIGKILL)


#: the workers forked from this process: a worker forked later closes this process's ends of
#: their pipes (it must not hold another worker's job open after this process has ended)
_FORKED: "weakref.WeakSet[ForkedWorker]" = weakref.WeakSet()


def _open_fds(workers) -> set:
    """This process's open ends of the pipes of ``workers``."""
    fds = set()
    for w in list(workers):
        for f in (w.stdin, w.stdout):
            try:
                if not f.closed:
                    fds.add(f.fileno())
            except (OSError, ValueError):
                pass
    return fds


def can_fork() -> bool:
    """Whether a worker may be forked from this process instead of started afresh: Linux (a
    forked process without exec is safe there, not on macOS), and no other Python thread
    (one might hold a lock the copy would then wait for forever)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork") and threading.active_count() == 1


def fork_worker() -> ForkedWorker | None:
    """A worker forked from this process, :func:`serve` on two pipes; None if no pipe or
    process can be made. The copy shares what this process imported: numpy and
    :mod:`cosim.plots` are imported first (this process uses them anyway), so the worker
    only imports matplotlib, at the lowest priority, about half of a fresh worker's warm-up."""
    import cosim.plots  # noqa: F401
    try:
        job_r, job_w = os.pipe()
    except OSError:
        return None
    try:
        ans_r, ans_w = os.pipe()
    except OSError:
        os.close(job_r)
        os.close(job_w)
        return None
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    others = _open_fds(_FORKED)
    try:
        with warnings.catch_warnings():
            # Python 3.12+ warns when a process with other threads forks: here numpy's BLAS
            # pool, whose fork handlers make that safe (no other Python thread: can_fork)
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
    except OSError:
        for fd in (job_r, job_w, ans_r, ans_w):
            os.close(fd)
        return None
    if pid == 0:                                      # the worker: serve, never return
        try:
            import signal
            for fd in (job_w, ans_r, *others):
                try:
                    os.close(fd)
                except OSError:
                    pass
            # not the command's stdin and stdout: a reader of its output (cosim run | tee)
            # must not wait for this process (stderr is kept, as a started worker's)
            null = os.open(os.devnull, os.O_RDWR)
            os.dup2(null, 0)
            os.dup2(null, 1)
            os.close(null)
            _die_with_parent()
            if os.getppid() != parent:              # the parent ended before the request took
                os._exit(1)
            for name in ("SIGTERM", "SIGHUP"):       # a handler of the command's: not the worker's
                if hasattr(signal, name):
                    signal.signal(getattr(signal, name), signal.SIG_DFL)
            os.environ.pop("MPLBACKEND", None)      # drawn with Agg whatever the user's default is
            serve(os.fdopen(job_r, "r"), os.fdopen(ans_w, "w"))
        except BaseException:                        # noqa: BLE001  (the parent draws its share)
            pass
        finally:
            os._exit(1)
    os.close(job_r)
    os.close(ans_w)
    worker = ForkedWorker(pid, os.fdopen(job_w, "w"), os.fdopen(ans_r, "r"))
    _FORKED.add(worker)
    return worker


def _prepared_here(figures, csv_path) -> list | None:
    """The figures' data read here (:func:`cosim.plots.prepare_figures`; this process waits for
    the workers anyway, and a worker is often still importing matplotlib when the job comes),
    or None where reading fails: the worker then reads the file and reports what is wrong."""
    from .plots import prepare_figures
    try:
        return prepare_figures(figures, csv_path)
    except Exception:                       # noqa: BLE001  (reported by the worker, or drawn here)
        return None


class FigureWorkers:
    """Worker processes for one run's figures (see the module docstring)."""

    def __init__(self, n: int | None = None, fork: bool = False):
        n = default_workers() if n is None else max(0, int(n))
        self.procs: list = []
        self._jobs: list = []           # (proc or None, [figure indices])
        self._figures: list = []
        self._args: tuple = ()
        self._data_files: list[Path] = []     # the figures' data handed to the workers (write_parts)
        exe = python_executable()          # None where Python is embedded in another program
        if n == 0 or exe is None:
            return
        env = dict(os.environ)
        here = str(Path(__file__).resolve().parent.parent)     # the folder holding this cosim package
        env["PYTHONPATH"] = os.pathsep.join([here] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        env.pop("MPLBACKEND", None)     # the worker draws with Agg whatever the user's default is
        for _ in range(n):
            if fork and can_fork():
                proc = fork_worker()
                if proc is not None:
                    self.procs.append(proc)
                    add_background(proc.pid)
                    continue
            try:
                self.procs.append(subprocess.Popen(
                    [exe, "-m", "cosim.figure_worker"], stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, env=env, text=True, close_fds=True))
            except OSError:
                break
            add_background(self.procs[-1].pid)      # its warm-up leaves the CPUs to the run's processes

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def submit(self, figures, csv_path, out_dir, dpi: int = 120, subtitle: str = "") -> None:
        """Hand the figures and their data to the workers (:meth:`wait` collects them)."""
        self._figures = list(figures)
        self._args = (str(Path(csv_path).absolute()), str(Path(out_dir).absolute()), int(dpi), str(subtitle))
        procs = [p for p in self.procs if p.poll() is None]
        waiting = [p for p in procs if _ready(p) is False]
        if waiting and not _cpu_for_warm_up() and not can_restore_priority():
            for p in waiting:          # its warm-up would wait for the machine's other jobs: drawn here
                p.kill()
            procs = [p for p in procs if p not in waiting]
        shares = [list(range(i, len(self._figures), len(procs))) for i in range(len(procs))] if procs else []
        prepared = _prepared_here(self._figures, self._args[0]) if procs and self._figures else None
        self._jobs = []
        for proc, share in zip(procs, shares):
            if not share:
                continue
            job = {"figures": _figure_dicts([self._figures[i] for i in share]), "csv": self._args[0],
                   "out": self._args[1], "dpi": self._args[2], "subtitle": self._args[3]}
            if prepared is not None:
                try:
                    self._data_files.append(write_parts([prepared[i] for i in share]))
                    job["parts"] = str(self._data_files[-1])
                except (OSError, ValueError):     # no temporary file: the worker reads the results
                    pass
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
        self._remove_data_files()
        return [written[i] for i in range(len(self._figures))]

    def _remove_data_files(self) -> None:
        for path in self._data_files:
            try:
                path.unlink(missing_ok=True)
            except OSError:
                pass
        self._data_files = []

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
            discard_background(proc.pid)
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
        self._remove_data_files()


def _warm_up() -> None:
    """Draw a small figure into memory and encode it: matplotlib's modules, the font and its
    text layout loaded before the job arrives."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .png import figure_bytes

    fig = Figure(figsize=(2, 1.5), dpi=50)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="x")
    ax.set_xlabel("time [s]")
    ax.set_title("warm-up", fontsize=8)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    figure_bytes(fig, fig.dpi)              # drawn and encoded as a job's figure is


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


def draw_shared(figures, csv_path, out_dir, dpi: int = 120, subtitle: str = "", prepared: list | None = None) -> list[Path]:
    """The files :func:`cosim.plots.make_figures` writes, drawn by this process and a forked
    helper at once where that can be faster.

    The results are read once (:func:`cosim.plots.prepare_figures`); with two figures or more,
    ``os.fork`` available and two usable CPUs (the parent run waits meanwhile), a forked copy of
    this process (matplotlib imported and warm) draws every second figure while this one draws
    the others; the same function on the same data, so the same bytes. A helper that fails or
    dies is reported by its exit status, and its figures are then drawn here: a figure is never
    lost, and an error is raised here as ``make_figures`` raises it. ``prepared``: the
    figures' :func:`cosim.plots.prepare_figures` parts, if read already (the file is not read
    then)."""
    from .plots import prepare_figures
    figures = list(figures)
    if not figures:
        return []
    prepared = prepare_figures(figures, csv_path) if prepared is None else prepared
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


def _job_waiting(job_in=None) -> bool:
    """True when the job is on ``job_in`` (None: stdin) already (the run ended before this
    worker was ready)."""
    try:
        import select
        return bool(select.select([sys.stdin if job_in is None else job_in], [], [], 0)[0])
    except (OSError, ValueError, TypeError):   # no select on this stream (Windows pipes)
        return False


def lower_thread_priority(tid: int | None = None, nice: int = WARM_UP_NICE) -> bool:
    """Give the thread ``tid`` of this process (None: the calling thread), and only it, the
    nice value ``nice`` (never a higher priority than it has); True if done. Linux only,
    where a nice value belongs to a thread (``setpriority`` of a thread id): elsewhere it
    belongs to the whole process, whose drawing must keep its priority, so nothing is
    changed there."""
    if not sys.platform.startswith("linux") or not hasattr(os, "setpriority"):
        return False
    try:
        tid = threading.get_native_id() if tid is None else tid
        os.setpriority(os.PRIO_PROCESS, tid, max(nice, os.getpriority(os.PRIO_PROCESS, tid)))
        return True
    except (OSError, AttributeError):
        return False


def restore_priority(tid: int, nice: int) -> bool:
    """Give the thread ``tid`` of this process the nice value ``nice`` again; True if done
    (False where the system does not let this process raise a priority: :func:`can_restore_priority`)."""
    try:
        os.setpriority(os.PRIO_PROCESS, tid, nice)
        return os.getpriority(os.PRIO_PROCESS, tid) == nice
    except (OSError, AttributeError):
        return False


def _warm_up_all(job_arrived: threading.Event | None, job_in, answers) -> None:
    """The worker's warm-up: :mod:`cosim.plots` (numpy, the readers), then matplotlib, then a
    throw-away figure, each step only while the job is not there yet on ``job_in`` (a step
    after it would only delay it: the job's own drawing imports what it needs); then the
    ready line on ``answers``. Never raises: the job's own drawing reports what is wrong."""
    def job_there() -> bool:
        return (job_arrived is not None and job_arrived.is_set()) or _job_waiting(job_in)

    try:
        import cosim.plots  # noqa: F401
        if not job_there():
            from matplotlib.backends import backend_agg  # noqa: F401
            from matplotlib import figure  # noqa: F401
            if not job_there():
                _warm_up()
    except Exception:
        pass
    try:
        answers.write(READY_LINE + "\n")
        answers.flush()
    except (OSError, ValueError):
        pass


def start_warm_up(job_in=None, answers=None) -> tuple:
    """(the thread warming up at the lowest priority, the event to set when the job has
    arrived on ``job_in``), or (None, None) after warming up in this thread, where a thread
    of its own would not run at a lower priority (not Linux); the ready line goes to
    ``answers`` (None: stdin and stdout). The event's ``nice`` is the priority the worker
    started with, which the thread gets back when the job arrives where that is allowed
    (:func:`restore_priority`)."""
    job_in = sys.stdin if job_in is None else job_in
    answers = sys.stdout if answers is None else answers
    if not sys.platform.startswith("linux"):
        _warm_up_all(None, job_in, answers)
        return None, None
    job_arrived = threading.Event()
    try:
        job_arrived.nice = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    except (OSError, AttributeError):
        job_arrived.nice = None
    thread = threading.Thread(target=_warm_up_all, args=(job_arrived, job_in, answers), name="cosim-figure-warm-up",
                              daemon=True)
    thread.start()
    lower_thread_priority(thread.native_id)      # before the job can arrive (it is read after this)
    return thread, job_arrived


def main() -> int:
    """The worker started as ``python -m cosim.figure_worker``: :func:`serve` on its stdin and
    stdout."""
    serve(sys.stdin, sys.stdout)
    return 0                                 # pragma: no cover  (serve leaves with os._exit)


def serve(job_in, answers) -> None:
    """The worker: warm up (a thread at the lowest priority, :func:`start_warm_up`), read one
    job from ``job_in``, wait for the warm-up to end (at the worker's own priority where that
    can be given back), draw the job at the worker's own priority, answer on ``answers``,
    and leave the process (``os._exit``). Ctrl-C is the parent's to handle (it ends the
    worker); a parent that dies closes the job's pipe, and the worker exits."""
    import signal
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        pass
    thread, job_arrived = start_warm_up(job_in, answers)
    line = job_in.readline()
    if not line.strip():                     # closed without a job: the run needs no figures
        os._exit(0)                          # (the warm-up thread may be importing still)
    if thread is not None:
        job_arrived.set()
        if thread.is_alive() and job_arrived.nice is not None:     # the rest of it at the worker's priority
            restore_priority(thread.native_id, job_arrived.nice)
        thread.join()                        # its imports are the drawing's
    # what is alive now (matplotlib's modules and caches) lives until the process ends:
    # out of the collector's reach, its pages are not written by collections, neither here
    # nor in the forked helper of draw_shared (copy-on-write), and no collection walks it
    gc.freeze()
    try:
        job = json.loads(line)
        paths = draw_shared(_figure_specs(job["figures"]), job["csv"], job["out"], dpi=int(job["dpi"]),
                            subtitle=job["subtitle"], prepared=read_parts(job["parts"]) if job.get("parts") else None)
        answer = {"ok": True, "written": [str(p) for p in paths]}
    except BaseException as exc:             # noqa: BLE001  (reported; the parent draws it again)
        answer = {"ok": False, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
    answers.write(RESULT_PREFIX + json.dumps(answer) + "\n")
    answers.flush()
    # the parent reads until this process's stdout closes: leave now, without the teardown
    # of an interpreter that imported matplotlib (a tenth of a second; the files are closed)
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
