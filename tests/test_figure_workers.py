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


def test_workers_draw_what_make_figures_draws(runs, tmp_path):
    run, figures, ref, out = drawn_in_process(runs, tmp_path)
    with FigureWorkers(2) as workers:
        procs = list(workers.procs)
        assert len(procs) == 2
        workers.submit(figures, run / "results.csv", out, subtitle="what ran")
        paths = workers.wait()
    assert [p.name for p in paths] == FIGURES
    assert all(p.returncode == 0 for p in procs)
    for name in FIGURES:
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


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
