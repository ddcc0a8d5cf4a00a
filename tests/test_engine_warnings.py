"""The warnings of a sweep and a benchmark are Python warnings (cosim.CosimWarning).

They are issued with ``warnings.warn`` in the process that plans the study (the cases' worker
processes issue none), in the words of the caller: ``cosim.parameter_sweep`` and
``cosim.benchmark`` give them to ``warnings.catch_warnings(record=True)`` (they were printed
straight to stderr, where Python code could neither record nor filter them), and the command
prints each once as one line ``cosim: warning: ...`` before its first line on stdout.
"""
from __future__ import annotations

import shutil
import warnings

import pytest

import cosim
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

WINDOW = ("the measures' window starts at t = 2 s, not before stop_time = 0.2 s: the cases will have no "
          "measures (give {option})")
NOTE = "scenario {case} parameters not applied, controller Fake has no {names} (run without them; the runs' " \
       "message in scorecard.csv says so)"
NOTES = [NOTE.format(case="actuator_limit", names="u_max"), NOTE.format(case="mismatch_minus30", names="a, b"),
         NOTE.format(case="mismatch_plus30", names="a, b")]


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("engine_warnings_fmus"), fmu_path, ("DCMotor", "AFSMC", "Sensor"))


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """A controller FMU without u_max, a and b, which some robustness scenarios set."""
    path = tmp_path_factory.mktemp("engine_warnings_fake") / "Fake.fmu"
    shutil.copy(build_fmus()["fakectrl"], path)
    return path


def recorded(call):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = call()
    return result, [(w.category, str(w.message)) for w in caught]


def test_a_sweeps_window_warning_is_recorded_as_a_cosim_warning(fmu_dir):
    _, caught = recorded(lambda: cosim.parameter_sweep({"plant.F_c": [1.5]}, stop_time=0.2, workers=1,
                                                       fmu_dir=fmu_dir))
    assert caught == [(cosim.CosimWarning, WINDOW.format(option="window_start="))]     # the keyword's name


def test_a_benchmarks_skipped_parameters_are_recorded_as_cosim_warnings(fmu_dir, fake):
    result, caught = recorded(lambda: cosim.benchmark([str(fake)], suite="robustness", stop_time=0.2,
                                                      baselines=(), workers=2, fmu_dir=fmu_dir))
    assert caught == [(cosim.CosimWarning, note) for note in NOTES]
    assert len(result.scorecard) == 12            # every run of the suite ran


def test_the_sweep_command_prints_the_warning_once_as_one_line(fmu_dir, tmp_path):
    p = run_cli("sweep", "--grid", "plant.F_c=1.5,2.5", "--stop-time", "0.2", "--workers", "1", "--no-progress",
                "--out", "out", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == ["cosim: warning: " + WINDOW.format(option="--window-start")]


def test_the_bench_command_prints_each_warning_once_as_one_line(fmu_dir, fake, tmp_path):
    p = run_cli("bench", "--controllers", str(fake), "--suite", "robustness", "--baselines", "none",
                "--stop-time", "0.2", "--workers", "2", "--no-progress", "--out", "out", cwd=tmp_path,
                fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == ["cosim: warning: " + note for note in NOTES]
    # refused once the plan is made (the folder holds something else): the one error line, no warning
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine\n")
    p = run_cli("bench", "--controllers", str(fake), "--suite", "robustness", "--baselines", "none",
                "--stop-time", "0.2", "--no-progress", "--out", "other", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error: --out") and "not empty" in lines[0], p.stderr
