"""``--fmi 3`` of compare, sweep and bench (and the API's ``fmi=3``): the built-in controllers
and plant of every run in FMI 3.0, with the FMI 2.0 results to the last bit.

* compare: comparison.csv/.md and every controller's results.csv are the FMI 2.0 bytes;
* sweep (a 2-case grid on one local worker, which runs the second case on the instances the
  first one reset): summary.csv's values are the FMI 2.0 ones; sweep.json records the
  version and a --resume with another --fmi is refused, naming what differs;
* bench (--suite tiny, 1 s runs): scorecard.csv is the FMI 2.0 file; bench.json records the
  version, a --resume with another is refused;
* ``--fmi 4`` is one line naming the allowed versions, for each command and in the API.
"""
from __future__ import annotations

import csv
import io
import json

import pytest

import cosim
from cli_helpers import run_cli
from cosim.errors import ConfigError

MODELS = ("DCMotor", "AFSMC", "SMC", "PID")
#: summary.csv columns that are the machine's, not the run's
TIMING = ("wall_time_s", "loop_time_s", "worker")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, fmu_path, fmu3_path):
    """An FMU folder with the FMI 2.0 and FMI 3.0 FMUs of the paper's plant and the three controllers."""
    dest = tmp_path_factory.mktemp("fmus_studies")
    for model in MODELS:
        (dest / f"{model}.fmu").write_bytes(fmu_path(model).read_bytes())
        (dest / f"{model}_fmi3.fmu").write_bytes(fmu3_path(model).read_bytes())
    return dest


def _fmus_of(metrics_file) -> set:
    return {f["fmu"] for f in json.loads(metrics_file.read_text())["fmus"].values()}


def _without_timing(path) -> list[dict]:
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    assert rows
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_compare_fmi3_writes_the_fmi2_tables_and_results(fmus, tmp_path):
    for fmi in ("2", "3"):
        p = run_cli("compare", "--fmi", fmi, "--controllers", "afsmc,smc,pid", "--stop-time", "2.5",
                    "--no-figures", "--out", f"c{fmi}", cwd=tmp_path, fmu_dir=fmus)
        assert p.returncode == 0, p.stderr
    two, three = tmp_path / "c2", tmp_path / "c3"
    for name in ("comparison.csv", "comparison.md", "afsmc/results.csv", "smc/results.csv", "pid/results.csv"):
        assert (three / name).read_bytes() == (two / name).read_bytes(), name
    assert len((three / "pid" / "results.csv").read_text().splitlines()) == 2502
    table = list(csv.DictReader(io.StringIO((three / "comparison.csv").read_text())))
    assert [r["controller"] for r in table] == ["afsmc", "smc", "pid"]
    assert all(float(r["rms_tracking_error"]) > 0 for r in table)      # measured over [2, 2.5] s
    assert _fmus_of(three / "smc" / "metrics.json") == {"SMC_fmi3", "DCMotor_fmi3"}
    assert _fmus_of(two / "smc" / "metrics.json") == {"SMC", "DCMotor"}


def test_api_compare_controllers_fmi3(fmus):
    runs = {fmi: cosim.compare_controllers(["afsmc", "pid"], scenario="friction_double", stop_time=2.2,
                                           fmu_dir=fmus, fmi=fmi) for fmi in (2, 3)}
    assert runs[3].table.tobytes() == runs[2].table.tobytes()
    assert all(r["rms_tracking_error"] > 0 for r in runs[3].rows)
    for label in ("afsmc", "pid"):
        a, b = runs[2].results[label], runs[3].results[label]
        assert a.status == b.status == "ok" and b.trajectories.tobytes() == a.trajectories.tobytes()
        assert b.metrics["fmus"]["controller"]["fmu"] == f"{label.upper()}_fmi3"


def test_sweep_fmi3_gives_the_fmi2_summary_and_resume_checks_the_version(fmus, tmp_path):
    out = {fmi: tmp_path / f"s{fmi}" for fmi in (2, 3)}
    for fmi in (2, 3):
        result = cosim.parameter_sweep({"plant.sigma0": [200.0, 320.0]}, controllers="afsmc", stop_time=1.0,
                                       window_start=0.25, workers=1, fmu_dir=fmus, out=out[fmi], figures=False,
                                       fmi=fmi)
        assert [r["status"] for r in result.rows] == ["ok", "ok"], result.rows
        assert all(r["rms_tracking_error"] > 0 for r in result.rows)
    assert _without_timing(out[3] / "summary.csv") == _without_timing(out[2] / "summary.csv")
    two, three = (json.loads((out[f] / "sweep.json").read_text()) for f in (2, 3))
    assert (two["fmi"], three["fmi"]) == (2, 3)
    assert {i["fmu"] for i in three["systems"]["afsmc"]["instances"].values()} == {"AFSMC_fmi3", "DCMotor_fmi3"}

    args = ("sweep", "--grid", "plant.sigma0=200,320", "--controllers", "afsmc", "--stop-time", "1",
            "--window-start", "0.25", "--workers", "1", "--no-figures", "--no-progress", "--resume")
    same = run_cli(*args, "--fmi", "3", "--out", str(out[3]), cwd=tmp_path, fmu_dir=fmus)
    assert same.returncode == 0 and "2 already in summary.csv, 0 to run" in same.stdout, same.stderr
    other = run_cli(*args, "--fmi", "2", "--out", str(out[3]), cwd=tmp_path, fmu_dir=fmus)
    assert other.returncode == 2 and other.stderr.count("\n") == 1, other.stderr
    assert "--resume:" in other.stderr and "fmi: 3 -> 2" in other.stderr
    # a folder of a version before --fmi existed (no "fmi" recorded) is FMI 2.0
    del two["fmi"]
    (out[2] / "sweep.json").write_text(json.dumps(two))
    older = run_cli(*args, "--fmi", "3", "--out", str(out[2]), cwd=tmp_path, fmu_dir=fmus)
    assert older.returncode == 2 and "fmi: 2 -> 3" in older.stderr, older.stderr


def test_bench_fmi3_gives_the_fmi2_scorecard_and_resume_checks_the_version(fmus, tmp_path):
    args = ("bench", "--controllers", "afsmc", "--baselines", "pid", "--suite", "tiny", "--stop-time", "1",
            "--workers", "1", "--no-figures", "--no-progress")
    for fmi in ("2", "3"):
        p = run_cli(*args, "--fmi", fmi, "--out", f"b{fmi}", cwd=tmp_path, fmu_dir=fmus)
        assert p.returncode == 0, p.stderr
    two, three = tmp_path / "b2", tmp_path / "b3"
    assert (three / "scorecard.csv").read_bytes() == (two / "scorecard.csv").read_bytes()
    rows = list(csv.DictReader(io.StringIO((three / "scorecard.csv").read_text())))
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert all(float(r["paper_rms_tracking_error"]) > 0 for r in rows)
    bench = json.loads((three / "bench.json").read_text())
    assert bench["fmi"] == 3 and bench["controllers"] == {"afsmc": "AFSMC_fmi3", "pid": "PID_fmi3"}
    assert json.loads((two / "bench.json").read_text())["fmi"] == 2
    refused = run_cli(*args, "--fmi", "2", "--out", "b3", "--resume", cwd=tmp_path, fmu_dir=fmus)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert "fmi: 3 -> 2" in refused.stderr
    api = cosim.benchmark("afsmc", suite="tiny", stop_time=1.0, baselines=["pid"], workers=1, fmu_dir=fmus, fmi=3)
    assert api.scorecard.tobytes() == cosim.load(two).scorecard.tobytes()


@pytest.mark.parametrize("command", [("compare",), ("sweep", "--grid", "plant.J=1,2"),
                                     ("bench", "--controllers", "afsmc", "--suite", "tiny")])
@pytest.mark.parametrize("value", ["4", "2,3", "x"])
def test_a_wrong_fmi_is_one_line_naming_the_versions(command, value, tmp_path):
    p = run_cli(*command, "--fmi", value, cwd=tmp_path, fmu_dir=tmp_path / "none")
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert f"--fmi: {value!r}: one FMI version, 2 or 3" in p.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("call", [lambda: cosim.compare_controllers(fmi=4),
                                  lambda: cosim.parameter_sweep({"plant.J": [1, 2]}, fmi=4),
                                  lambda: cosim.benchmark("afsmc", suite="tiny", fmi=4),
                                  lambda: cosim.benchmark("afsmc", suite="tiny", fmi=True)])
def test_api_refuses_a_wrong_fmi(call):
    with pytest.raises(ConfigError, match=r"^fmi=(4|True): the FMI version of the built-in FMUs is 2 \(the default\) "
                                          r"or 3$"):
        call()


def test_backend_direct_with_fmi3_runs_the_classes_of_the_fmi3_fmus(fmus, tmp_path):
    """--backend direct runs the models' classes, the same for both FMI versions: --fmi 3 is
    taken (the FMI 3.0 FMUs' modelDescriptions, their names in metrics.json) and the rows are
    those of every other way of running the same system."""
    runs = {"fmi3-direct": ("--fmi", "3", "--backend", "direct"), "fmi2-direct": ("--backend", "direct"),
            "fmi3": ("--fmi", "3")}
    for out, options in runs.items():
        p = run_cli("run", *options, "--stop-time", "1", "--no-figures", "--out", out, cwd=tmp_path, fmu_dir=fmus)
        assert p.returncode == 0, p.stderr
    rows = {out: (tmp_path / out / "results.csv").read_bytes() for out in runs}
    assert rows["fmi3-direct"] == rows["fmi2-direct"] == rows["fmi3"]
    metrics = json.loads((tmp_path / "fmi3-direct" / "metrics.json").read_text())
    assert metrics["backend"] == "direct" and _fmus_of(tmp_path / "fmi3-direct" / "metrics.json") == {
        "AFSMC_fmi3", "DCMotor_fmi3"}
    # a system naming a model's FMI 3.0 FMU runs directly too, and so does compare
    both = cosim.compare_controllers(["pid"], backend="direct", stop_time=0.5, fmu_dir=fmus, fmi=3)
    alone = cosim.run(controller="pid", stop_time=0.5, fmu_dir=fmus)
    assert both.results["pid"].trajectories.tobytes() == alone.trajectories.tobytes()


def test_a_direct_failure_names_the_fmi3_function_as_the_fmu_does(fmus):
    from cosim.errors import SimulationError
    errors = {}
    for backend in ("fmi", "direct"):
        with pytest.raises(SimulationError) as e:
            cosim.run(params={"controller.b": 0.0}, stop_time=0.5, backend=backend, fmu_dir=fmus, fmi=3)
        errors[backend] = e.value
    assert errors["direct"].function == errors["fmi"].function == "fmi3ExitInitializationMode"
    assert str(errors["direct"]) == str(errors["fmi"])
