"""A foreign plant with the bare interface (u, T_load -> theta, omega; no i_a, no
T_friction: tests/fixtures/cosimtest_bareplant.py) through ``cosim run --plant``.

The paper system's measures and figures name ``plant.T_friction``. With a plant that has
no such variable the run still runs: the measures and figure series that need the
missing column are dropped (friction_nrmse, lumped_nrmse, fig2's "true" series), one
warning line names them, metrics.json lists them under ``skipped`` and keeps every other
measure. The same plant failing mid-run gives exit 1, every complete row and
``"status": "failed"``. A wrong column in a system file whose FMUs are the ones it names
stays an error (exit 2).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.recorder import read_columns
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

STOP = "3"


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("bare_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC"))


@pytest.fixture(scope="module")
def bare():
    return build_fmus()["bareplant"]


def warnings_of(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "warning" in line]


def test_bare_plant_runs_with_the_measures_it_can_feed(tmp_path, fmu_dir, bare):
    out = tmp_path / "run"
    p = run_cli("run", "--plant", str(bare), "--stop-time", STOP, "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    lines = warnings_of(p.stderr)
    assert len(lines) == 1, p.stderr
    assert "plant.T_friction" in lines[0] and "friction_nrmse" in lines[0] and "lumped_nrmse" in lines[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["steps"] == 3000
    assert metrics["skipped"]["columns"] == ["plant.T_friction"]
    assert sorted(metrics["skipped"]["measures"]) == ["friction_nrmse", "lumped_nrmse"]
    assert metrics["skipped"]["series"] == ["fig2_friction.png: true"]
    assert "friction_nrmse" not in metrics and "lumped_nrmse" not in metrics
    header = (out / "results.csv").open().readline().strip().split(",")
    assert header[:5] == ["time", "plant.u", "plant.T_load", "plant.theta", "plant.omega"]
    assert "plant.T_friction" not in header
    cols = read_columns(out / "results.csv", header)
    t = cols["time"]
    assert len(t) == 3001
    # the measures that remain are computed from the recorded columns
    w = t >= 2.0 - 1e-9
    e = cols["plant.theta"][w] - cols["controller.theta_ref"][w]
    assert metrics["max_tracking_error"] == pytest.approx(np.abs(e).max(), rel=1e-12)
    assert metrics["rms_tracking_error"] == pytest.approx(math.sqrt(np.mean(e * e)), rel=1e-9)
    load = cols["controller.T_load_hat"][w] - cols["plant.T_load"][w]
    assert metrics["load_nrmse"] == pytest.approx(math.sqrt(np.mean(load ** 2) / np.mean(cols["plant.T_load"][w] ** 2)),
                                                  rel=1e-9)
    assert metrics["max_tracking_error"] < 0.05      # the controller tracks this plant
    # every figure is drawn; the friction figure with its estimate only
    for name in ("fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png",
                 "fig6_control.png"):
        assert (out / name).stat().st_size > 1000, name


def test_bare_plant_failing_mid_run_keeps_complete_rows(tmp_path, fmu_dir, bare):
    out = tmp_path / "run"
    p = run_cli("run", "--plant", str(bare), "--set", "plant.fail_at=1.5", "--stop-time", STOP, "--out", str(out),
                "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and "1.5" in metrics["message"]
    assert metrics["skipped"]["measures"]
    header = (out / "results.csv").open().readline().strip().split(",")
    cols = read_columns(out / "results.csv", header)
    t = cols["time"]
    assert len(t) == 1500 and t[-1] == pytest.approx(1.499)   # rows of the steps done (0..1499)
    for c in header:
        assert np.all(np.isfinite(cols[c])), c


def test_a_wrong_column_in_a_users_system_file_stays_an_error(tmp_path, fmu_dir):
    """The user's file names its own FMUs: a misspelt column is a mistake, not a plant
    that lacks it."""
    system = tmp_path / "mine.toml"
    system.write_text("""
stop_time = 0.1
step = 0.001
connections = [{ from = "plant.theta", to = "controller.theta" }, { from = "plant.omega", to = "controller.omega" },
               { from = "controller.u", to = "plant.u" }]
[instances.plant]
fmu = "DCMotor"
[instances.controller]
fmu = "AFSMC"
[metrics]
window_start = 0.0
tracking = { actual = "plant.thetta", reference = "controller.theta_ref" }
""")
    out = tmp_path / "run"
    p = run_cli("run", "--system", str(system), "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2, p.stderr
    assert "plant.thetta" in p.stderr and "theta" in p.stderr
    assert not out.exists()


def test_exclusive_bounds_refused_before_the_run(tmp_path, fmu_dir):
    """R > 0 and eta > 0: the bound value itself is refused by the master (exit 2, the
    true range, no run folder), like any value beyond it."""
    for setting, expected in (("plant.R=0", "R > 0"), ("controller.eta=0", "eta > 0"),
                              ("controller.eta=-1", "eta > 0")):
        out = tmp_path / setting.replace("=", "_")
        p = run_cli("run", "--set", setting, "--stop-time", "0.01", "--out", str(out), "--no-figures",
                    cwd=tmp_path, fmu_dir=fmu_dir)
        assert p.returncode == 2, (setting, p.stderr)
        assert expected in p.stderr and p.stderr.count("\n") == 1, p.stderr
        assert not out.exists()


def test_a_value_refused_at_initialisation_writes_no_run_folder(tmp_path, fmu_dir):
    """b = 0 passes every declared range but the controller refuses it when initialisation
    ends (u = .../b): exit 1 with the FMU's message, and no run folder (nothing ran)."""
    out = tmp_path / "run"
    p = run_cli("run", "--set", "controller.b=0", "--stop-time", "0.01", "--out", str(out), "--no-figures",
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 1, p.stderr
    assert "b != 0" in p.stderr and "Traceback" not in p.stderr
    assert not out.exists()


def test_sweep_with_a_bare_plant_drops_what_cosim_run_drops(tmp_path, fmu_dir, bare):
    """`cosim sweep --plant` refused the bare plant (exit 2: no plant.T_friction); now it
    warns once, as `cosim run --plant` does, and every case has the measures of that run:
    friction_nrmse and lumped_nrmse empty in summary.csv, 'skipped' in sweep.json and in
    the case's metrics.json."""
    out = tmp_path / "sweep"
    p = run_cli("sweep", "--plant", str(bare), "--grid", "controller.eta=2e-4", "--stop-time", STOP, "--keep-runs",
                "--no-figures", "--no-progress", "--workers", "1", "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    lines = warnings_of(p.stderr)
    assert len(lines) == 1 and "plant.T_friction" in lines[0] and "sweep.json" in lines[0], p.stderr
    assert "(0 failed)" in p.stdout
    desc = json.loads((out / "sweep.json").read_text())
    assert sorted(desc["skipped"][""]["measures"]) == ["friction_nrmse", "lumped_nrmse"]
    [row] = list(__import__("csv").DictReader((out / "summary.csv").open()))
    assert row["status"] == "ok" and row["friction_nrmse"] == "" and row["lumped_nrmse"] == ""
    run = tmp_path / "run"
    p = run_cli("run", "--plant", str(bare), "--set", "controller.eta=2e-4", "--stop-time", STOP, "--no-figures",
                "--out", str(run), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    single = json.loads((run / "metrics.json").read_text())
    case = json.loads((out / "runs" / row["case_id"] / "metrics.json").read_text())
    assert case["skipped"]["columns"] == ["plant.T_friction"]
    for m in ("rms_tracking_error", "max_tracking_error", "control_tv_per_s", "load_nrmse"):
        assert float(row[m]) == single[m], m
    assert "friction_nrmse" not in case and "lumped_nrmse" not in case


def test_compare_warns_once_and_an_exported_archive_runs(tmp_path, fmu_dir, bare):
    """compare printed the same warning once per controller; export-ssp wrote measures the
    plant cannot feed, so `cosim run --system` of the archive was refused (exit 2)."""
    p = run_cli("compare", "--plant", str(bare), "--controllers", "afsmc,smc",
                "--stop-time", STOP, "--no-figures", "--out", str(tmp_path / "cmp"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert len(warnings_of(p.stderr)) == 1, p.stderr
    ssp = tmp_path / "bare.ssp"
    p = run_cli("export-ssp", str(ssp), "--plant", str(bare), "--stop-time", STOP, cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    p = run_cli("run", "--system", str(ssp), "--no-figures", "--out", str(tmp_path / "run"), cwd=tmp_path,
                fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["status"] == "ok" and "friction_nrmse" not in metrics and metrics["rms_tracking_error"] > 0
