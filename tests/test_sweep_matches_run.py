"""Every case of a sweep runs exactly the system a single ``cosim run`` with the same base
(scenario file, ``--scenario``, a study naming a scenario file), controller and ``--set``
runs: same parameters in system.json, same results.csv. The commands run in this process
(cli_in_process: what they compute and write is the point, not the process).

Before the fix a sweep with ``--controller`` dropped the scenario's controller parameters
(``controller_parameters = { u_max = 5.0 }``): its cases ran the controller unsaturated.
"""
from __future__ import annotations

import json

import pytest

from cli_helpers import cli_in_process as run_cli, copy_fmus

SCENARIO = """\
[scenario]
description = "a scenario with controller parameters"
base = "paper"
controller_parameters = { u_max = 5.0 }
[instances.plant.parameters]
F_c = 3.0
"""
STOP = "0.4"


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("match_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID"))


def parameters(run_dir):
    d = json.loads((run_dir / "system.json").read_text())
    return {k: v["parameters"] for k, v in d["instances"].items()}


def sweep_runs(out):
    """controller label -> its (single) case run folder of a sweep in ``out``."""
    desc = json.loads((out / "sweep.json").read_text())
    return {c["controller"]: out / "runs" / c["case_id"] for c in desc["cases"]}


def run_one(tmp_path, fmu_dir, name, base, controller, sets):
    out = tmp_path / name
    p = run_cli("run", *base, "--controller", controller, *sum((["--set", s] for s in sets), []),
                "--stop-time", STOP, "--no-figures", "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return out


def check_same(run_dir, case_dir):
    assert parameters(case_dir) == parameters(run_dir)
    assert (case_dir / "results.csv").read_text() == (run_dir / "results.csv").read_text()


@pytest.mark.parametrize("how", ["system-file", "study-file"])
def test_one_point_sweep_of_a_scenario_file_equals_cosim_run(tmp_path, fmu_dir, how):
    (tmp_path / "scen").mkdir()
    scen = tmp_path / "scen" / "limit.toml"
    scen.write_text(SCENARIO)
    sets = ["plant.sigma1=2.0"] if how == "study-file" else []
    if how == "system-file":
        where = ["--system", str(scen)]
    else:   # the study names the scenario file relative to itself
        (tmp_path / "scen" / "study.toml").write_text('name = "s"\nsystem = "limit.toml"\n'
                                                      '[sets]\n"plant.sigma1" = 2.0\n')
        where = ["--study", str(tmp_path / "scen" / "study.toml")]
    p = run_cli("sweep", *where, "--controllers", "afsmc,smc", "--grid", "plant.J=1.5", "--stop-time", STOP,
                "--keep-runs", "--no-figures", "--no-progress", "--workers", "1", "--out", str(tmp_path / "sw"),
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    cases = sweep_runs(tmp_path / "sw")
    for ctrl in ("afsmc", "smc"):
        run = run_one(tmp_path, fmu_dir, f"run-{ctrl}", ["--system", str(scen)], ctrl, ["plant.J=1.5", *sets])
        assert parameters(run)["controller"] == {"u_max": 5.0}
        check_same(run, cases[ctrl])


def test_sweep_of_a_named_scenario_with_set_equals_cosim_run(tmp_path, fmu_dir):
    p = run_cli("sweep", "--scenario", "actuator_limit", "--controllers", "pid", "--grid", "plant.J=1.5",
                "--set", "controller.u_max=6", "--stop-time", STOP, "--keep-runs", "--no-figures", "--no-progress",
                "--workers", "1", "--out", str(tmp_path / "sw"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    run = run_one(tmp_path, fmu_dir, "run", ["--scenario", "actuator_limit"], "pid",
                  ["plant.J=1.5", "controller.u_max=6"])
    assert parameters(run)["controller"] == {"u_max": 6.0}
    check_same(run, sweep_runs(tmp_path / "sw")["pid"])


def test_a_signal_field_set_in_cosim_run_as_in_a_sweep(tmp_path, fmu_dir):
    """A sweep varies source.2.amplitude; `cosim run --set source.2.amplitude=...` was
    refused (unknown instance 'source'), so no single case could be reproduced."""
    p = run_cli("sweep", "--grid", "source.2.amplitude=4.5", "--stop-time", STOP, "--keep-runs", "--no-figures",
                "--no-progress", "--workers", "1", "--out", str(tmp_path / "sw"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    desc = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    case = tmp_path / "sw" / "runs" / desc["cases"][0]["case_id"]
    out = tmp_path / "run"
    p = run_cli("run", "--set", "source.2.amplitude=4.5", "--stop-time", STOP, "--no-figures", "--out", str(out),
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "system.json").read_text())["sources"][1]["amplitude"] == 4.5
    assert (case / "results.csv").read_text() == (out / "results.csv").read_text()
    p = run_cli("run", "--set", "source.2.amplitud=4.5", "--stop-time", STOP, cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and "did you mean 'amplitude'" in p.stderr, p.stderr
