"""How a local sweep starts its processes: workers forked from the client (where that is safe)
or started by the fork server write the same files, byte for byte; a forked worker takes
nothing of the client's own state; the sweep's figures drawn by the figure process (started
as the sweep starts) are the files drawn in this process, also when that process dies, and
the process never outlives the sweep. The sweeps run in this process (what they write is
the point); DCMotor + the fakectrl PD fixture, 0.3 s cases."""
import csv
import json
import os
import re
import subprocess
import sys

import pytest

from cosim import sweep
from cosim.cli import main as cli_main
from cosim.sweep import execute, figure_process
from fixtures.build_test_fmus import build_fmus

#: columns of summary.csv that hold timings or process names, not results
VARYING = ("wall_time_s", "loop_time_s", "worker")


@pytest.fixture(scope="module")
def fmus(fmu_path):
    return {"plant": str(fmu_path("DCMotor")), "ctrl": str(build_fmus()["fakectrl"])}


def run(fmus, out, *extra) -> int:
    return cli_main(["sweep", "--plant", fmus["plant"], "--controllers", fmus["ctrl"], "--stop-time", "0.3",
                     "--window-start", "0.1", "--no-progress", "--out", str(out),
                     "--grid", "plant.sigma0=200:320:3", *extra])


def results(out):
    """summary.csv without its timing columns, and every kept run's files, as bytes."""
    with open(out / "summary.csv", newline="") as f:
        rows = [{k: v for k, v in r.items() if k not in VARYING} for r in csv.DictReader(f)]
    files = {}
    for p in sorted((out / "runs").rglob("*")):
        if p.name == "metrics.json":      # its wall_time_s is the loop's time
            files[str(p.relative_to(out))] = {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_time_s"}
        elif p.is_file():                 # system.json names the worker's copy of each FMU
            files[str(p.relative_to(out))] = re.sub(rb"cosim_worker_\d+_[^/]+", b"cosim_worker", p.read_bytes())
    return rows, files


def test_start_method_forks_only_where_safe(monkeypatch):
    monkeypatch.delenv(execute.ENV_START, raising=False)
    monkeypatch.setattr(execute, "fmu_code_loaded", lambda: False)
    monkeypatch.setattr(execute.threading, "active_count", lambda: 1)   # (an earlier Dask test leaves threads)
    assert execute.start_method() == "fork"
    monkeypatch.setattr(execute, "fmu_code_loaded", lambda: True)    # an FMU ran in this process
    assert execute.start_method() == "forkserver"
    monkeypatch.setattr(execute, "fmu_code_loaded", lambda: False)
    monkeypatch.setattr(execute.threading, "active_count", lambda: 2)  # another Python thread
    assert execute.start_method() == "forkserver"
    monkeypatch.setenv(execute.ENV_START, "fork")
    assert execute.start_method() == "fork"


CLIENT = r"""
import sys
from pathlib import Path
from cosim.cli import main
from cosim.sweep import execute
mine = Path(sys.argv[1])
execute._WORKDIR[:] = [mine]          # the client's own worker folder (as after an in-process case)
sys.exit(main(sys.argv[2:]))
"""


def test_forked_and_fork_server_workers_write_the_same_bytes(tmp_path, fmus):
    # the client's own worker folder: a forked worker must neither use it nor remove it when it
    # ends. The client is a process of its own, as cosim sweep is: this test's process may hold
    # an earlier test's FMU code (pytest-xdist orders the tests as it likes), which a forced
    # fork would hand to the workers and which cosim sweep never loads
    mine = tmp_path / "client_workdir"
    mine.mkdir()
    got = {}
    for method in ("fork", "forkserver"):
        out = tmp_path / method
        p = subprocess.run([sys.executable, "-c", CLIENT, str(mine), "sweep", "--plant", fmus["plant"],
                            "--controllers", fmus["ctrl"], "--stop-time", "0.3", "--window-start", "0.1",
                            "--no-progress", "--out", str(out), "--grid", "plant.sigma0=200:320:3",
                            "--workers", "2", "--keep-runs", "--no-figures"], capture_output=True, text=True,
                           timeout=300, env={**os.environ, execute.ENV_START: method, "MPLBACKEND": "Agg"})
        assert p.returncode == 0, p.stderr
        got[method] = results(out)
        assert mine.is_dir() and list(mine.iterdir()) == []
    rows, files = got["fork"]
    assert len(rows) == 3 and all(r["status"] == "ok" for r in rows)
    assert len([f for f in files if f.endswith("results.csv")]) == 3
    assert got["fork"] == got["forkserver"]


def started_drawers(monkeypatch):
    """Every FigureProcess the sweeps of this test start (always started, whatever this
    process imported already)."""
    started = []
    launch = figure_process.FigureProcess.launch.__func__

    def spy(cls):
        d = launch(cls)
        started.append(d)
        return d

    monkeypatch.setattr(figure_process, "worth_starting", lambda: True)
    monkeypatch.setattr(figure_process.FigureProcess, "launch", classmethod(spy))
    return started


@pytest.mark.parametrize("method", ["fork", "forkserver"])
def test_figures_of_the_figure_process_are_those_drawn_here(tmp_path, fmus, monkeypatch, capsys, method):
    monkeypatch.setenv(execute.ENV_START, method)
    started = started_drawers(monkeypatch)
    assert run(fmus, tmp_path / "there", "--workers", "2") == 0
    assert len(started) == 1 and started[0] is not None and not started[0].proc.is_alive()
    monkeypatch.setattr(figure_process, "worth_starting", lambda: False)
    assert run(fmus, tmp_path / "here", "--workers", "2") == 0
    assert len(started) == 1                         # this one drew in this process
    there = (tmp_path / "there" / "sweep_plant.sigma0.png").read_bytes()
    assert len(there) > 5000 and there == (tmp_path / "here" / "sweep_plant.sigma0.png").read_bytes()
    assert "figures: " in capsys.readouterr().out
    # no case left to run: the job goes to the process when the figures are due
    monkeypatch.setattr(figure_process, "worth_starting", lambda: True)
    (tmp_path / "there" / "sweep_plant.sigma0.png").unlink()
    assert run(fmus, tmp_path / "there", "--workers", "2", "--resume") == 0
    assert "0 to run" in capsys.readouterr().out and len(started) == 2 and not started[1].proc.is_alive()
    assert (tmp_path / "there" / "sweep_plant.sigma0.png").read_bytes() == there


def test_a_dead_figure_process_loses_no_figure(tmp_path, fmus, monkeypatch, capsys):
    assert run(fmus, tmp_path / "here", "--workers", "1") == 0
    draw = figure_process.FigureProcess.draw

    def killed_first(self, plan, rows, out):
        self.proc.kill()
        self.proc.join()
        return draw(self, plan, rows, out)

    started = started_drawers(monkeypatch)
    monkeypatch.setattr(figure_process.FigureProcess, "draw", killed_first)
    assert run(fmus, tmp_path / "dead", "--workers", "1") == 0
    assert len(started) == 1 and started[0].proc.exitcode is not None
    assert ((tmp_path / "dead" / "sweep_plant.sigma0.png").read_bytes()
            == (tmp_path / "here" / "sweep_plant.sigma0.png").read_bytes())


def test_the_figure_process_ends_with_an_interrupted_or_refused_sweep(tmp_path, fmus, monkeypatch, capsys):
    started = started_drawers(monkeypatch)
    monkeypatch.setenv(sweep.ENV_INTERRUPT, "1")
    assert run(fmus, tmp_path / "int", "--workers", "1") == 130
    monkeypatch.delenv(sweep.ENV_INTERRUPT)
    assert run(fmus, tmp_path / "bad", "--set", "plant.nosuch=1") == 2     # refused after the start
    assert len(started) == 2
    for d in started:
        assert d is not None and d.proc.exitcode is not None          # ended and reaped
    assert not list((tmp_path / "int").glob("*.png")) and not (tmp_path / "bad").exists()


UNGUARDED = """\
import cosim
with open({marker!r}, "a") as f:     # at the top level, no `if __name__ == "__main__":`
    f.write("ran\\n")
r = cosim.parameter_sweep({{"plant.sigma0": [200.0, 300.0]}}, plant={plant!r}, controllers={ctrl!r},
                          stop_time=0.2, window_start=0.1, workers=2, figures=True, out={out!r})
print(len(r.rows) if hasattr(r, "rows") else "done")
"""


@pytest.mark.parametrize("method", ["fork", "forkserver"])
def test_a_script_without_a_main_guard_runs_once(tmp_path, fmus, method):
    """The worker processes, the fork server and the figure process never run the caller's
    script again (spawn and forkserver run the main module in a new process)."""
    import subprocess
    import sys
    from cli_helpers import cli_env
    marker = tmp_path / "ran.txt"
    script = tmp_path / "study.py"
    script.write_text(UNGUARDED.format(marker=str(marker), plant=fmus["plant"], ctrl=fmus["ctrl"],
                                       out=str(tmp_path / "out")))
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env=cli_env(tmp_path, **{execute.ENV_START: method}))
    assert p.returncode == 0, p.stderr
    assert marker.read_text() == "ran\n"
    assert (tmp_path / "out" / "sweep_plant.sigma0.png").is_file()
