"""cosim sweep end to end on real FMUs (DCMotor + the fakectrl PD fixture, 0.5 s runs):
local processes and a real dask LocalCluster give the same summary, a worker killed in a
case has the case completed elsewhere, --resume runs only the missing cases, failures
are recorded, --keep-runs and the figures."""
import csv
import json

import pytest

from cosim import sweep
from cosim.cli import main as cli_main
from cosim.compare import with_controller
from cosim.master import run_system
from cosim.sweep.design import apply_params
from cosim.system_files import load_builtin_system
from fixtures.build_test_fmus import build_fmus

MEASURES = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
            "friction_nrmse", "load_nrmse", "lumped_nrmse")



def sweep_main(argv) -> int:
    """``cosim sweep ARGV`` in this process."""
    return cli_main(["sweep", *argv])

@pytest.fixture(scope="module")
def fmus(fmu_path):
    return {"plant": str(fmu_path("DCMotor")), "ctrl": str(build_fmus()["fakectrl"]),
            "faulty": str(build_fmus()["faulty"])}


def base_args(fmus, out, *extra):
    return ["--plant", fmus["plant"], "--controllers", fmus["ctrl"], "--stop-time", "0.5",
            "--window-start", "0.1", "--no-progress", "--out", str(out), *extra]


GRID = ["--grid", "plant.sigma0=200:320:3", "--grid", "source.2.amplitude=0,10"]


def read_summary(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def values(rows):
    keys = ("case_id", "controller", "plant.sigma0", "source.2.amplitude", *MEASURES, "status")
    return sorted(tuple(r[k] for k in keys) for r in rows)


def test_local_and_dask_agree_and_lost_workers_cases_are_rerun(tmp_path, fmus, monkeypatch, capsys):
    pytest.importorskip("distributed")
    marker_local, marker_dask = tmp_path / "crashed_local", tmp_path / "crashed_dask"
    monkeypatch.setenv(sweep.ENV_CRASH, f"2:{marker_local}")
    assert sweep_main(base_args(fmus, tmp_path / "local", *GRID, "--workers", "2")) == 0
    monkeypatch.setenv(sweep.ENV_CRASH, f"3:{marker_dask}")
    assert sweep_main(base_args(fmus, tmp_path / "dask", *GRID, "--workers", "2", "--dask", "local")) == 0
    assert marker_local.is_file() and marker_dask.is_file()   # a worker did die in each run
    local = read_summary(tmp_path / "local" / "summary.csv")
    dask = read_summary(tmp_path / "dask" / "summary.csv")
    assert len(local) == len(dask) == 6
    assert all(r["status"] == "ok" for r in local + dask)
    assert values(local) == values(dask)                     # deterministic, bit for bit
    # the killed worker's case was completed by another process
    crashed_pid = marker_local.read_text()
    assert local[2]["worker"] != crashed_pid and local[2]["attempts"] == "2"
    assert dask[3]["worker"] != marker_dask.read_text()
    # rows in design order after the sweep, parameters as given on the command line
    assert [float(r["plant.sigma0"]) for r in local] == [200.0, 200.0, 260.0, 260.0, 320.0, 320.0]
    assert list(local[0])[:4] == ["case_id", "controller", "plant.sigma0", "source.2.amplitude"]
    # reused (fmi2Reset) instances give what a fresh `cosim run` gives
    system = load_builtin_system("paper")
    system.instances["plant"].fmu = fmus["plant"]
    system = with_controller(system, fmus["ctrl"])
    system.stop_time, system.metrics.window_start, system.figures = 0.5, 0.1, []
    row = local[5]
    case = apply_params(system, {"plant.sigma0": float(row["plant.sigma0"]),
                                 "source.2.amplitude": float(row["source.2.amplitude"])})
    fresh = run_system(case, tmp_path / "fresh", figures=False).metrics
    for m in MEASURES:
        assert (repr(fresh[m]) if fresh[m] is not None else "") == row[m], m
    assert (tmp_path / "local" / "heatmap_rms_tracking_error.png").stat().st_size > 5000
    sweep_json = json.loads((tmp_path / "local" / "sweep.json").read_text())
    assert len(sweep_json["cases"]) == 6 and sweep_json["digest"]


def test_resume_after_interruption_runs_only_missing_cases(tmp_path, fmus, monkeypatch, capsys):
    out = tmp_path / "sw"
    monkeypatch.setenv(sweep.ENV_INTERRUPT, "2")
    assert sweep_main(base_args(fmus, out, *GRID, "--workers", "2", "--no-figures")) == 130
    err = capsys.readouterr().err
    assert "rerun with --resume" in err
    first = read_summary(out / "summary.csv")
    assert len(first) == 2 and all(r["status"] == "ok" for r in first)
    # without --resume the folder is refused
    monkeypatch.delenv(sweep.ENV_INTERRUPT)
    assert sweep_main(base_args(fmus, out, *GRID, "--no-figures")) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert sweep_main(base_args(fmus, out, *GRID, "--workers", "2", "--no-figures", "--resume")) == 0
    text = capsys.readouterr().out
    assert "6 cases, 2 already in summary.csv, 4 to run" in text
    final = read_summary(out / "summary.csv")
    assert len(final) == 6 and len({r["case_id"] for r in final}) == 6
    by_id = {r["case_id"]: r for r in final}
    for r in first:                       # the finished cases were not run again
        assert by_id[r["case_id"]] == r
    assert sweep_main(base_args(fmus, out, *GRID, "--no-figures", "--resume")) == 0
    assert "6 already in summary.csv, 0 to run" in capsys.readouterr().out
    # a resume with another base system is refused
    assert sweep_main(base_args(fmus, out, *GRID, "--no-figures", "--resume", "--set", "plant.R=0.6")) == 2
    assert "holds another study" in capsys.readouterr().err


def test_failing_cases_are_recorded_and_the_sweep_goes_on(tmp_path, fmus, capsys):
    system = tmp_path / "faulty.toml"
    system.write_text(f'stop_time = 0.5\nstep = 0.01\n[instances.f]\nfmu = "{fmus["faulty"]}"\n'
                      '[[sources]]\nkind = "constant"\nvalue = 1.0\ntargets = { "f.u" = 0 }\n')
    out = tmp_path / "sw"
    rc = sweep_main(["--system", str(system), "--grid", "f.fail_at=-1,0.2", "--grid", "f.mode=0,1,2",
                     "--workers", "2", "--no-progress", "--out", str(out)])
    assert rc == 0
    rows = read_summary(out / "summary.csv")
    assert len(rows) == 6
    for r in rows:
        if float(r["f.fail_at"]) < 0:
            assert r["status"] == "ok" and r["message"] == ""
        else:
            assert r["status"] == "failed" and ("fmi2DoStep" in r["message"] or "non-finite" in r["message"]), r
    assert "(3 failed)" in capsys.readouterr().out


def test_keep_runs_one_dimensional_and_monte_carlo_figures(tmp_path, fmus, capsys):
    out = tmp_path / "one"
    assert sweep_main(base_args(fmus, out, "--grid", "controller.kp=100:400:log3", "--workers", "1",
                                "--keep-runs")) == 0
    rows = read_summary(out / "summary.csv")
    assert [float(r["controller.kp"]) for r in rows] == [100.0, 200.0, 400.0]
    for r in rows:
        run = out / "runs" / r["case_id"]
        metrics = json.loads((run / "metrics.json").read_text())
        assert metrics["status"] == "ok" and repr(metrics["rms_tracking_error"]) == r["rms_tracking_error"]
        assert (run / "results.csv").read_text().count("\n") == 1 + 501 and (run / "system.json").is_file()
    assert (out / "sweep_controller.kp.png").stat().st_size > 5000
    out = tmp_path / "mc"
    assert sweep_main(base_args(fmus, out, "--random", "plant.F_c=uniform:2:3", "--random",
                                "plant.sigma0=normal:260:20", "--samples", "4", "--seed", "3",
                                "--workers", "2")) == 0
    rows = read_summary(out / "summary.csv")
    assert len(rows) == 4 and all(2 <= float(r["plant.F_c"]) <= 3 for r in rows)
    assert (out / "histograms.png").stat().st_size > 5000


def test_cases_not_kept_give_the_measures_of_kept_ones_to_the_bit(tmp_path, fmus):
    """A case whose rows nobody reads accumulates its measures as they are recorded, with no
    results file (cosim.recorder.TapRecorder); a kept case reads them back from its file: the
    same numbers, in every format of --keep-runs."""
    grid = [*GRID, "--workers", "1"]
    assert sweep_main(base_args(fmus, tmp_path / "tap", *grid)) == 0
    tap = values(read_summary(tmp_path / "tap" / "summary.csv"))
    assert all(row[-1] == "ok" for row in tap)
    for fmt in ("csv", "npz"):
        out = tmp_path / fmt
        assert sweep_main(base_args(fmus, out, *grid, "--keep-runs", "--results", fmt)) == 0
        assert values(read_summary(out / "summary.csv")) == tap
