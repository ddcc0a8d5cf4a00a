"""Figures drawn by worker processes (cosim/figure_worker.py): the same PNG files as drawn
in-process, a worker that dies or fails leaves its figures to this process (never lost,
the same error), and no worker outlives its run."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli_helpers import copy_fmus, run_cli
from cosim.errors import ConfigError
from cosim.figure_worker import FigureWorkers, default_workers
from cosim.plots import make_figures
from cosim.system import system_from_dict

FIGURES = ["fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png",
           "fig6_control.png"]


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("figw_fmus"), fmu_path, ("DCMotor", "AFSMC"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fmu_dir):
    """The paper run (3 s) drawn by the command with one worker and with none."""
    out = tmp_path_factory.mktemp("figw_runs")
    for n in (1, 0):
        p = run_cli("run", "--stop-time", "3", "--out", str(out / f"w{n}"), cwd=out, fmu_dir=fmu_dir,
                    COSIM_FIGURE_WORKERS=n)
        assert p.returncode == 0, p.stderr
    return out


def system_of(run: Path):
    return system_from_dict(json.loads((run / "system.json").read_text()))


def test_the_command_draws_the_same_files_with_a_worker(runs):
    for name in FIGURES:
        a, b = (runs / "w1" / name).read_bytes(), (runs / "w0" / name).read_bytes()
        assert a[:8] == b"\x89PNG\r\n\x1a\n" and a == b, name
    assert sorted(p.name for p in (runs / "w1").iterdir()) == sorted(
        FIGURES + [".cosim-manifest.json", "metrics.json", "results.csv", "system.json"])


def drawn_in_process(runs, tmp_path):
    """(run, its figures, the folder make_figures drew them into, an empty folder for the others)."""
    run = runs / "w0"
    figures = system_of(run).figures
    ref, out = tmp_path / "ref", tmp_path / "out"
    ref.mkdir()
    out.mkdir()
    make_figures(figures, run / "results.csv", ref, subtitle="what ran")
    return run, figures, ref, out


def wait_ready(workers, timeout=120.0):
    """Until every worker has said it is ready (a worker still warming up when the figures
    are submitted to it is ended on a busy machine, and its share drawn here)."""
    import time
    from cosim.figure_worker import _ready
    end = time.monotonic() + timeout
    while not all(_ready(p) for p in workers.procs):
        assert time.monotonic() < end, "the workers never said they were ready"
        time.sleep(0.05)


def test_workers_draw_what_make_figures_draws(runs, tmp_path):
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    with FigureWorkers(2) as workers:
        procs = list(workers.procs)
        assert len(procs) == 2
        wait_ready(workers)
        workers.submit(figures, run / "results.csv", out, subtitle="what ran")
        paths = workers.wait()
    assert [p.name for p in paths] == FIGURES
    assert all(p.returncode == 0 for p in procs)
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def test_the_workers_draw_from_the_data_read_here(runs, tmp_path, monkeypatch):
    """submit reads the results here and hands each worker its figures' data in a private
    temporary file: the worker does not read results.csv (moved away here once submitted),
    draws the same bytes, and the files are gone after wait."""
    import shutil
    import tempfile
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    csv = tmp_path / "copy" / "results.csv"
    csv.parent.mkdir()
    shutil.copy(run / "results.csv", csv)
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    with FigureWorkers(2) as workers:
        workers.submit(figures, csv, out, subtitle="what ran")
        files = sorted(temp.iterdir())
        csv.unlink()
        paths = workers.wait()
    assert [p.name for p in paths] == FIGURES
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert len(files) == 2 and all(f.name.startswith("cosim-figure-data-") for f in files)
    assert list(temp.iterdir()) == []


def test_the_figures_data_comes_back_bit_for_bit(tmp_path):
    import numpy as np
    from cosim.figure_worker import read_parts, write_parts
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 7)
    parts = [[((t, rng.normal(size=7)), False, None), ((t, np.array([np.nan, -0.0, 1e-310, np.inf, 1, 2, 3])), True,
                                                        (t[-3:], rng.normal(size=3)))],
             [((np.zeros(0), np.zeros(0)), False, (np.zeros(0), np.zeros(0)))]]
    path = write_parts(parts)
    try:
        assert path.stat().st_mode & 0o077 == 0                # this user's only (mkstemp)
        back = read_parts(path)
    finally:
        path.unlink()
    assert len(back) == 2 and [len(f) for f in back] == [2, 1]
    for fa, fb in zip(parts, back):
        for ((ta, ya), da, wa), ((tb, yb), db, wb) in zip(fa, fb):
            assert da is db and ta.tobytes() == tb.tobytes() and ya.tobytes() == yb.tobytes()
            assert (wa is None) == (wb is None)
            if wa is not None:
                assert wa[0].tobytes() == wb[0].tobytes() and wa[1].tobytes() == wb[1].tobytes()


def test_a_worker_that_is_stopped_does_not_hold_up_submit(runs, tmp_path):
    """The data goes through a file: submit returns though the worker reads nothing."""
    import signal
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    with FigureWorkers(1) as workers:
        wait_ready(workers)
        workers.procs[0].send_signal(signal.SIGSTOP)
        try:
            workers.submit(figures, run / "results.csv", out, subtitle="what ran")
        finally:
            workers.procs[0].send_signal(signal.SIGCONT)
        paths = workers.wait()
    assert [p.name for p in paths] == FIGURES


def test_a_dead_worker_leaves_its_figures_to_this_process(runs, tmp_path):
    run = runs / "w0"
    figures = system_of(run).figures
    with FigureWorkers(1) as workers:
        workers.procs[0].kill()
        workers.procs[0].wait()
        workers.submit(figures, run / "results.csv", tmp_path, subtitle="x")
        paths = workers.wait()
    assert [p.name for p in paths] == FIGURES and all(p.is_file() for p in paths)


def test_a_failing_figure_raises_here_as_without_workers(runs, tmp_path):
    run = runs / "w0"
    figures = system_of(run).figures
    figures[1].series[0].column = "plant.no_such_column"
    with pytest.raises(ConfigError) as without:
        make_figures(figures, run / "results.csv", tmp_path / "a")
    with FigureWorkers(1) as workers:
        workers.submit(figures, run / "results.csv", tmp_path, subtitle="")
        with pytest.raises(ConfigError) as with_workers:
            workers.wait()
    assert str(with_workers.value) == str(without.value) and "no_such_column" in str(without.value)


def test_close_ends_workers_that_got_no_job():
    workers = FigureWorkers(2)
    procs = list(workers.procs)
    workers.close()
    assert procs and all(p.returncode is not None for p in procs) and workers.procs == []


def test_number_of_workers(monkeypatch, capsys):
    from cosim import processes
    monkeypatch.setattr(processes, "_WARNED", set())
    monkeypatch.setenv("COSIM_FIGURE_WORKERS", "3")
    assert default_workers() == 3
    monkeypatch.setenv("COSIM_FIGURE_WORKERS", "0")
    assert default_workers() == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("COSIM_FIGURE_WORKERS", "many")        # not a count: the default rule
    import matplotlib  # noqa: F401                               # imported here: drawn here
    assert default_workers() == 0
    assert default_workers() == 0
    assert capsys.readouterr().err == ("cosim: warning: $COSIM_FIGURE_WORKERS = 'many' is not a whole number "
                                       ">= 0; ignored (the default applies)\n")          # one line, once
    assert FigureWorkers(0).procs == []


def test_no_worker_where_python_is_embedded_in_another_program(monkeypatch):
    """sys.executable is then the host program (an FMI tool, say): it must not be started."""
    from cosim.processes import python_executable
    assert python_executable() is not None                      # this test's own interpreter
    monkeypatch.setattr("sys.executable", "/opt/tool/bin/fmi-host")
    assert python_executable() is None
    workers = FigureWorkers(1)
    assert workers.procs == []
    workers.close()


def _split_possible() -> bool:
    import os
    from cosim.processes import usable_cpus
    return hasattr(os, "fork") and usable_cpus() >= 2


@pytest.mark.skipif(not _split_possible(), reason="needs os.fork and two usable CPUs")
@pytest.mark.parametrize("helper", ["works", "fails", "dies"])
def test_draw_shared_writes_what_make_figures_writes(runs, tmp_path, monkeypatch, helper):
    """A worker's share drawn by it and a forked helper: the same bytes as make_figures; a
    helper that raises or is killed leaves its figures to the worker, which draws them."""
    import os
    import signal
    from cosim import figure_worker, plots
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    parent, drawn_by = os.getpid(), tmp_path / "drawn_by"
    drawn_by.mkdir()
    real = plots.draw_figure

    def draw(f, parts, out_dir, dpi=120, subtitle=""):
        (drawn_by / f"{f.file}.{os.getpid()}").touch()
        if os.getpid() != parent and helper == "fails":
            raise RuntimeError("helper fails on purpose")
        if os.getpid() != parent and helper == "dies":
            os.kill(os.getpid(), signal.SIGKILL)
        return real(f, parts, out_dir, dpi, subtitle)

    monkeypatch.setattr(plots, "draw_figure", draw)
    paths = figure_worker.draw_shared(figures, run / "results.csv", out, subtitle="what ran")
    assert [p.name for p in paths] == [f.file for f in figures]
    for f in figures:
        assert (out / f.file).read_bytes() == (ref / f.file).read_bytes(), f.file
    drawers = {p.name.rsplit(".", 1)[1] for p in drawn_by.iterdir()}
    assert len(drawers) == 2, drawers                     # the work was shared
    by_parent = {p.name.rsplit(".", 1)[0] for p in drawn_by.iterdir() if p.name.endswith(f".{parent}")}
    expected = {f.file for f in figures} if helper != "works" else {f.file for f in figures[0::2]}
    assert by_parent == expected


@pytest.mark.parametrize("argv, draws", [
    (["run"], True), (["run", "--stop-time", "2", "--out", "x"], True), (["run", "--no-figures"], False),
    (["run", "-h"], False), (["run", "--help"], False), (["run", "--list-scenarios"], False),
    (["sweep", "--param", "plant.R=1,2"], False), (["compare"], False), ([], False), (["--version"], False),
])
def test_which_command_lines_start_a_worker_before_parsing(argv, draws):
    from cosim.cli import _draws_figures
    assert _draws_figures(argv) is draws


def _spy_workers(monkeypatch):
    from cosim import cli
    started = []
    real = cli._figure_workers

    def spy():
        w = real()
        started.append(list(w.procs))
        return w
    monkeypatch.setattr(cli, "_figure_workers", spy)
    monkeypatch.setenv("COSIM_FIGURE_WORKERS", "1")
    return cli, started


@pytest.mark.parametrize("argv", [["run", "--bogus"], ["run", "--stop-time", "-1"], ["run", "--set", "plant.nope=1"]])
def test_a_refused_run_ends_the_worker_started_for_it(monkeypatch, capsys, argv):
    """``cosim run`` starts its figure worker before the command line is parsed; a command
    line refused then (by the parser, or by the checks of the run) leaves no process behind."""
    cli, started = _spy_workers(monkeypatch)
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = e.code
    assert code == 2
    assert len(started) == 1 and len(started[0]) == 1
    assert all(p.returncode is not None for p in started[0])
    assert cli._EARLY_WORKERS == []
    assert len([ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("cosim")]) == 1


def test_a_run_uses_the_worker_started_before_parsing(monkeypatch, tmp_path, fmu_path, capsys):
    fmus = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC"))
    monkeypatch.setenv("COSIM_FMU_DIR", str(fmus))
    cli, started = _spy_workers(monkeypatch)
    assert cli.main(["run", "--stop-time", "0.3", "--out", str(tmp_path / "run")]) == 0
    assert len(started) == 1 and all(p.returncode is not None for p in started[0])
    assert sorted(p.name for p in (tmp_path / "run").glob("*.png")) == [
        "fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png", "fig6_control.png"]


LINUX = __import__("sys").platform.startswith("linux")

_SPY_WORKER = r"""
import json, os, sys, threading
import cosim.figure_worker as w
seen = {"main": os.getpriority(os.PRIO_PROCESS, threading.get_native_id())}
real_warm_up, real_draw = w._warm_up, w.draw_shared
def warm_up():
    seen["warm_up"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    real_warm_up()
def draw(*a, **k):
    seen["draw"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    sys.stderr.write(json.dumps(seen) + "\n")
    sys.stderr.flush()
    return real_draw(*a, **k)
w._warm_up, w.draw_shared = warm_up, draw
w.main()
"""


@pytest.mark.skipif(not LINUX, reason="a nice value per thread is Linux's")
def test_the_warm_up_runs_at_the_lowest_priority_and_the_drawing_does_not(runs, tmp_path):
    """The worker's warm-up (matplotlib's import, a throw-away figure) leaves the CPUs to the
    run and its results writer; the job is drawn at the priority the worker started with."""
    import os
    import subprocess
    import sys
    from cosim.figure_worker import READY_LINE, RESULT_PREFIX, _figure_dicts
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    proc = subprocess.Popen([sys.executable, "-c", _SPY_WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == READY_LINE      # warm: the job comes after the warm-up
        job = {"figures": _figure_dicts(figures), "csv": str(run / "results.csv"), "out": str(out), "dpi": 120,
               "subtitle": "what ran"}
        answer, err = proc.communicate(json.dumps(job) + "\n", timeout=120)
    finally:
        proc.kill()
        proc.wait()
    seen = json.loads(err.strip().splitlines()[-1])
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert seen == {"main": base, "warm_up": 19, "draw": base}
    assert json.loads(answer.strip().splitlines()[-1][len(RESULT_PREFIX):])["ok"]
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def stopped_worker(monkeypatch, idle: float, can_restore: bool):
    """One worker, stopped (SIGSTOP) before it could say it is ready, on a machine with
    ``idle`` CPUs left, where a priority can (or cannot) be given back."""
    import signal
    from cosim import figure_worker
    monkeypatch.setattr(figure_worker, "idle_cpus", lambda: idle)
    monkeypatch.setattr(figure_worker, "can_restore_priority", lambda: can_restore)
    workers = FigureWorkers(1)
    workers.procs[0].send_signal(signal.SIGSTOP)
    assert figure_worker._ready(workers.procs[0]) is False
    return workers


@pytest.mark.skipif(not LINUX, reason="the warm-up runs at a lower priority on Linux only")
def test_a_worker_still_warming_up_on_a_busy_machine_gets_no_job(runs, tmp_path, monkeypatch):
    """At the lowest priority, its warm-up would wait for the machine's other jobs: the
    figures are drawn here at once, the same files, and the worker is ended."""
    import signal
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    with stopped_worker(monkeypatch, idle=0.0, can_restore=False) as workers:
        proc = workers.procs[0]
        workers.submit(figures, run / "results.csv", out, subtitle="what ran")
        proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL
        paths = workers.wait()
    assert [p.name for p in paths] == FIGURES
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


@pytest.mark.skipif(not LINUX, reason="the warm-up runs at a lower priority on Linux only")
@pytest.mark.parametrize("idle, can_restore", [(1.0, False), (0.0, True)])
def test_a_worker_still_warming_up_gets_the_job_where_it_can_finish(runs, tmp_path, monkeypatch, idle, can_restore):
    """A CPU is left for its warm-up, or the worker gives the warm-up its priority back as
    the job arrives: the worker draws the figures."""
    import signal
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    with stopped_worker(monkeypatch, idle=idle, can_restore=can_restore) as workers:
        proc = workers.procs[0]
        workers.submit(figures, run / "results.csv", out, subtitle="what ran")
        assert proc.poll() is None
        proc.send_signal(signal.SIGCONT)
        paths = workers.wait()
        assert proc.returncode == 0
    assert [p.name for p in paths] == FIGURES
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


@pytest.mark.parametrize("platform", ["linux", "darwin"])
def test_the_default_number_of_workers(monkeypatch, platform):
    """None on a single usable CPU (the worker could never run beside the run: it would only
    add its own start-up); else one on Linux, where its warm-up takes only CPU time nothing
    else wants, however busy the machine is; elsewhere one only when a CPU is idle."""
    import sys
    from cosim import figure_worker
    monkeypatch.delenv("COSIM_FIGURE_WORKERS", raising=False)
    monkeypatch.delitem(sys.modules, "matplotlib", raising=False)
    monkeypatch.setattr(sys, "platform", platform)
    monkeypatch.setattr(figure_worker, "usable_cpus", lambda: 1)
    monkeypatch.setattr(figure_worker, "idle_cpus", lambda: 1.0)
    assert default_workers() == 0
    monkeypatch.setattr(figure_worker, "usable_cpus", lambda: 2)
    assert default_workers() == 1
    monkeypatch.setattr(figure_worker, "idle_cpus", lambda: -2.0)     # every CPU busy
    assert default_workers() == (1 if platform == "linux" else 0)


@pytest.mark.skipif(not LINUX, reason="/proc/PID/task")
def test_idle_cpus_leaves_out_the_low_priority_threads_of_helpers():
    """A helper's thread at the lowest priority takes only a CPU nothing else wants: the
    results writer and the figure worker's decisions do not count it as a task that wants one."""
    import subprocess
    import sys
    import time
    from cosim import processes
    spin = [sys.executable, "-c", "while True: pass"]
    low = subprocess.Popen(["nice", "-n", "19", *spin])
    normal = subprocess.Popen(spin)         # at this test's own priority (nice 10 under `nice pytest`)
    try:                                    # (ended first of all below, whatever fails here)
        processes.add_background(low.pid)
        processes.add_background(normal.pid)
        end = time.monotonic() + 10
        while processes.background_running() != 1:      # the low one, running (a spin is always runnable)
            assert time.monotonic() < end
            time.sleep(0.01)
        processes.discard_background(low.pid)
        assert processes.background_running() == 0
    finally:
        for p in (low, normal):
            p.kill()
            p.wait()
        for p in (low, normal):
            processes.discard_background(p.pid)


def _forking():
    from cosim.figure_worker import can_fork
    return can_fork()


def _threads_nice(pid: int) -> list:
    """The nice values of the threads of ``pid`` (Linux)."""
    import os
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                out.append(int(f.read().rsplit(")", 1)[1].split()[16]))
        except (OSError, ValueError, IndexError):
            pass
    return out


@pytest.mark.skipif(not _forking(), reason="a worker is forked on Linux from a process without other threads")
def test_a_forked_worker_draws_what_make_figures_draws(runs, tmp_path):
    """The ``cosim`` command forks its worker (numpy and the readers imported once); it warms
    up at the lowest priority as a started one does and draws the same bytes."""
    import time
    from cosim.figure_worker import ForkedWorker, _ready
    import threading
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    if not _forking():
        pytest.skip(f"other threads run in this process: {[t.name for t in threading.enumerate()]}")
    with FigureWorkers(1, fork=True) as workers:
        proc = workers.procs[0]
        assert isinstance(proc, ForkedWorker)
        with open(f"/proc/{proc.pid}/cmdline", "rb") as f:
            assert b"cosim.figure_worker" not in f.read()              # no new interpreter
        niced, end = False, time.monotonic() + 120
        while not _ready(proc):
            niced = niced or 19 in _threads_nice(proc.pid)
            assert time.monotonic() < end
            time.sleep(0.001)
        assert niced                                                  # its warm-up thread
        workers.submit(figures, run / "results.csv", out, subtitle="what ran")
        paths = workers.wait()
        assert proc.returncode == 0
    assert [p.name for p in paths] == FIGURES
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


@pytest.mark.skipif(not _forking(), reason="a worker is forked on Linux from a process without other threads")
def test_a_forked_worker_is_ended_with_its_run():
    """Ended and reaped by close() when no job came; ended when the process that forked it
    ends without closing it (its job pipe closes, and Linux's parent-death signal)."""
    import os
    import subprocess
    import sys
    import threading
    import time
    if not _forking():
        pytest.skip(f"other threads run in this process: {[t.name for t in threading.enumerate()]}")
    workers = FigureWorkers(2, fork=True)
    procs = list(workers.procs)
    workers.close()
    assert len(procs) == 2 and all(p.returncode is not None for p in procs)
    for p in procs:
        with pytest.raises(ChildProcessError):
            os.waitpid(p.pid, os.WNOHANG)                     # reaped: no zombie left
    script = ("import os, sys\nfrom cosim.figure_worker import FigureWorkers\nw = FigureWorkers(1, fork=True)\n"
              "print(w.procs[0].pid, flush=True)\nos._exit(0)\n")
    cp = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    pid = int(cp.stdout.split()[0])
    end = time.monotonic() + 30
    while os.path.exists(f"/proc/{pid}") and "Z" not in open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1][:3]:
        assert time.monotonic() < end, "the forked worker outlived the process that forked it"
        time.sleep(0.02)
