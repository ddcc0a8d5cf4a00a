"""``cosim bench`` end to end as a user runs it (a subprocess): the tiny suite, 1 s runs,
the built-in controllers, a foreign controller FMU (the fakectrl PD fixture) and a copy of
SMC.fmu under another name; the scorecard's files, columns and values; --resume; bad
input is one line and exit 2 (checked in-process, and once as a process)."""
import csv
import math
import shutil
import zlib
from pathlib import Path

import pytest

from cli_helpers import cli_in_process, copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

from cosim.bench.plan import windows_for
from cosim.bench.scorecard import MEASURES
from cosim.bench.suite import case_system, suite_cases

CONTROLLERS = ("afsmc", "smc", "pid")


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("bench_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID", "Sensor"))


@pytest.fixture(scope="module")
def bench(tmp_path_factory, fmu_dir):
    """One tiny-suite bench with five controllers, shared by the checks below."""
    cwd = tmp_path_factory.mktemp("bench")
    mine = cwd / "my_smc.fmu"
    shutil.copy(fmu_dir / "SMC.fmu", mine)
    pd = cwd / "pd_ctrl.fmu"
    shutil.copy(build_fmus()["fakectrl"], pd)
    args = ("bench", "--controllers", *CONTROLLERS, str(pd), str(mine), "--suite", "tiny", "--seeds", "train",
            "--stop-time", "1", "--workers", "1", "--out", "out")
    p = run_cli(*args, cwd=cwd, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return cwd, cwd / "out", p, args


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def assert_png(path):
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    length = int.from_bytes(data[8:12], "big")
    assert data[12:16] == b"IHDR" and zlib.crc32(data[12:16 + length]) == int.from_bytes(data[16 + length:20 + length], "big")
    assert int.from_bytes(data[16:20], "big") > 400 and len(data) > 10000


def test_scorecard_files_and_columns(bench):
    cwd, out, p, _ = bench
    for name in ("scorecard.csv", "scorecard.md", "runs.csv", "bench.json"):
        assert (out / name).is_file(), name
    for name in ("ratios.png", "cases_paper.png", "cases_converged.png"):
        assert_png(out / name)
    rows = read_csv(out / "scorecard.csv")
    cases = [c.name for c in suite_cases("tiny", [0])]
    labels = [*CONTROLLERS, "pd_ctrl", "my_smc"]
    assert [(r["case"], r["controller"]) for r in rows] == [(c, lab) for c in cases for lab in labels]
    assert all(r["status"] == "ok" and r["seed_set"] == "train" and r["seed"] == "0" for r in rows)
    for w in ("paper", "converged"):
        for m in MEASURES:
            assert f"{w}_{m}" in rows[0]
        for b in ("smc", "pid"):
            for r in ("rms", "max", "tv"):
                assert f"{w}_{r}_vs_{b}" in rows[0]
    for r in rows:
        for w in ("paper", "converged"):
            assert 0 < float(r[f"{w}_rms_tracking_error"]) <= float(r[f"{w}_max_tracking_error"]) < 0.1
            assert float(r[f"{w}_control_tv_per_s"]) > 0
    md = (out / "scorecard.md").read_text()
    assert "suite `tiny`" in md and "[0.2, 1] s" in md and "[0.8, 1] s" in md
    assert "cases: 2 (seeds 0)" in md and "![ratios](ratios.png)" in md
    assert "paper window" in p.stdout and "written:" in p.stdout


def test_ratios_are_one_against_itself_and_consistent(bench):
    _, out, _, _ = bench
    rows = read_csv(out / "scorecard.csv")
    by = {(r["case"], r["controller"]): r for r in rows}
    for r in rows:
        for w in ("paper", "converged"):
            for ratio, m in (("rms", "rms_tracking_error"), ("tv", "control_tv_per_s")):
                for b in ("smc", "pid"):
                    expect = float(r[f"{w}_{m}"]) / float(by[(r["case"], b)][f"{w}_{m}"])
                    assert float(r[f"{w}_{ratio}_vs_{b}"]) == pytest.approx(expect, rel=1e-12)
            if r["controller"] in ("smc", "my_smc"):       # the same FMU under two names: identical runs
                assert float(r[f"{w}_rms_vs_smc"]) == 1.0 and float(r[f"{w}_tv_vs_smc"]) == 1.0
            if r["controller"] == "pid":
                assert float(r[f"{w}_rms_vs_pid"]) == 1.0
            if r["controller"] == "pd_ctrl":               # estimates are 0: nrmse exactly 1
                assert float(r[f"{w}_lumped_nrmse"]) == pytest.approx(1.0)
            if r["controller"] == "afsmc":
                assert 0 < float(r[f"{w}_lumped_nrmse"]) < 1.5


def test_windows_match_a_plain_run_of_the_same_case(bench, fmu_dir, tmp_path):
    """The scorecard's numbers are those of `cosim run` on the same system over the same window."""
    from cosim.master import run_system
    _, out, _, _ = bench
    rows = {(r["case"], r["controller"]): r for r in read_csv(out / "scorecard.csv")}
    case = suite_cases("tiny", [0])[1]
    for win, (a, b) in windows_for(1.0).items():
        system = case_system(case, "SMC")
        system.stop_time = 1.0
        system.metrics.window_start, system.metrics.window_end = a, b
        res = run_system(system, tmp_path / win, fmu_dir=fmu_dir, figures=False)
        for m in ("rms_tracking_error", "max_tracking_error", "control_tv_per_s", "lumped_nrmse"):
            assert float(rows[(case.name, "smc")][f"{win}_{m}"]) == pytest.approx(res.metrics[m], rel=1e-9)


def test_resume_runs_nothing_more_and_keeps_the_scorecard(bench, fmu_dir):
    cwd, out, _, args = bench
    before = (out / "scorecard.csv").read_text()
    p = run_cli(*args, "--resume", cwd=cwd, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert "10 runs already in runs.csv, 0 to run" in p.stdout
    assert (out / "scorecard.csv").read_text() == before
    # a bench cut short: the runs missing from runs.csv are run again, with the same results
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:-3]) + lines[-3][:20])      # last row cut mid-line
    p = run_cli(*args, "--resume", cwd=cwd, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert "7 runs already in runs.csv, 3 to run" in p.stdout
    assert (out / "scorecard.csv").read_text() == before
    p = run_cli(*args, cwd=cwd, fmu_dir=fmu_dir)      # same folder without --resume: refused
    assert p.returncode == 2 and "--resume" in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("extra, expected", [
    (["--suite", "tinyy"], "--suite 'tinyy': unknown suite (valid: standard, robustness, tiny; did you mean 'tiny'?)"),
    (["--seeds", "train,x"], "--seeds"),
    (["--seeds", "-3"], "--seeds"),
    (["--stop-time", "0"], "--stop-time"),
    (["--controllers", "missing.fmu"], "file not found"),
    (["--controllers", "{notfmu}"], "not an FMU"),
    (["--controllers", "{plant}"], "not a controller FMU of this interface: no Real input theta_ref"),
    (["--controllers", "smc", "SMC"], "'smc' is given twice"),
    (["--workers", "0"], "--workers"),
    (["--out", ""], "--out '': an empty path"),
    (["--out", "{notfmu}"], "exists and is not a folder"),
    (["--fmu-dir", "{notfmu}"], "--fmu-dir"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, fmu_dir, extra, expected):
    """What the command refuses (in-process: the same exit code and stderr; the refusal by the
    command as a process: test_a_refusal_by_the_command_is_one_line_on_its_stderr)."""
    bad_input(tmp_path, fmu_dir, extra, expected, cli_in_process)


def test_a_refusal_by_the_command_is_one_line_on_its_stderr(tmp_path, fmu_dir):
    bad_input(tmp_path, fmu_dir, ["--suite", "tinyy"], "--suite 'tinyy': unknown suite", run_cli)


def bad_input(tmp_path, fmu_dir, extra, expected, runner):
    notfmu = tmp_path / "text.fmu"
    notfmu.write_text("not a zip\n")
    extra = [e.format(notfmu=notfmu, plant=fmu_dir / "DCMotor.fmu") for e in extra]
    args = ["bench", "--suite", "tiny", "--stop-time", "0.2", "--out", "o"]
    if "--controllers" not in extra:
        args += ["--controllers", "smc"]
    p = runner(*args, *extra, cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: error:") and expected in lines[0], p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "o").exists()


def test_foreign_controller_without_scenario_parameters_runs_without_them(fmu_dir, tmp_path):
    """The fakectrl PD has neither u_max nor a, b: the scenarios that set them run for it without
    them (it was skipped, 3 of 12 cases), each said in a note that reaches scorecard.csv; SMC
    gets the scenario's values."""
    from cosim.bench.plan import BenchPlan
    from cosim.bench.scorecard import build_rows
    plan = BenchPlan([str(build_fmus()["fakectrl"])], "robustness", "train", 1.0, baselines=["smc"],
                     fmu_dir=fmu_dir)
    assert not any(r.skipped for r in plan.runs)
    noted = {r.case.name: r for r in plan.runs if r.note}
    assert set(noted) == {"actuator_limit", "mismatch_minus30", "mismatch_plus30"}
    assert all(r.controller != "smc" for r in noted.values())
    label = noted["actuator_limit"].controller
    assert noted["actuator_limit"].note == f"scenario actuator_limit parameters not applied, controller {label} has no u_max"
    assert noted["mismatch_plus30"].note.endswith("has no a, b")
    assert noted["actuator_limit"].system.instances["controller"].parameters == {}
    smc = next(r for r in plan.runs if r.controller == "smc" and r.case.name == "actuator_limit")
    assert smc.system.instances["controller"].parameters == {"u_max": 5.0}
    assert set(smc.system.metrics.estimates) == {"friction", "load"}
    rows = build_rows(plan, {r.run_id: {"status": "ok"} for r in plan.runs})
    assert {r["message"] for r in rows if r["case"] in noted and r["controller"] != "smc"} == \
        {r.note for r in noted.values()}
    assert {r["message"] for r in rows if r["case"] not in noted or r["controller"] == "smc"} == {""}
