"""What a new user tries first, as subprocesses: the version, the scenarios the README lists,
a scenario file as --system, a run shorter than the measure window, and the build folder
that the run then uses."""
from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest

from cli_helpers import copy_fmus, run_cli
from cosim.metrics import measures_note
from cosim.system import MetricsSpec

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "cosim" / "scenarios"
MEASURES = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s", "friction_nrmse", "load_nrmse",
            "lumped_nrmse")


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("first_use_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID"))


def _metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def test_version_is_the_distributions():
    project = (ROOT / "pyproject.toml").read_text()
    expected = re.search(r'(?m)^version = "([^"]+)"', project).group(1)
    p = run_cli("--version", cwd=ROOT, fmu_dir=ROOT)
    assert p.returncode == 0 and p.stdout.strip() == f"cosim {expected}", (p.stdout, p.stderr)


def test_every_scenario_the_readme_lists_runs(tmp_path, fmu_dir):
    """--scenario paper is the default run; every scenario of the docs' table is listed."""
    listed = run_cli("run", "--list-scenarios", cwd=tmp_path, fmu_dir=fmu_dir)
    assert listed.returncode == 0
    names = {line.split()[0] for line in listed.stdout.splitlines() if line.strip()}
    readme = (ROOT / "README.md").read_text()
    assert "`paper` (the default run)" in readme
    results = (ROOT / "docs" / "results.md").read_text()
    table = re.search(r"### Scenarios\n\n\| scenario \| what changes \|\n\| --- \| --- \|\n((?:\|.*\n)+)", results)
    in_docs = {row.split("|")[1].strip() for row in table.group(1).splitlines()}
    assert "paper" in in_docs and in_docs <= names, in_docs - names
    a = run_cli("run", "--scenario", "paper", "--stop-time", "2.5", "--no-figures", "--out", "a",
                cwd=tmp_path, fmu_dir=fmu_dir)
    b = run_cli("run", "--stop-time", "2.5", "--no-figures", "--out", "b", cwd=tmp_path, fmu_dir=fmu_dir)
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()


def test_a_scenario_file_passed_to_system_runs_as_the_named_scenario(tmp_path, fmu_dir):
    """A copy of a shipped scenario file given to --system runs exactly what --scenario runs,
    its controller parameters set on whichever controller is chosen."""
    shutil.copy(SCENARIOS / "actuator_limit.toml", tmp_path / "limit.toml")
    common = ("--controller", "pid", "--stop-time", "2.5", "--no-figures")
    a = run_cli("run", "--system", "limit.toml", *common, "--out", "a", cwd=tmp_path, fmu_dir=fmu_dir)
    b = run_cli("run", "--scenario", "actuator_limit", *common, "--out", "b", cwd=tmp_path, fmu_dir=fmu_dir)
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    system = json.loads((tmp_path / "a" / "system.json").read_text())
    assert system["instances"]["controller"]["parameters"]["u_max"] == 5.0
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()


def test_a_scenario_file_of_ones_own_with_a_base_file(tmp_path, fmu_dir):
    (tmp_path / "base.toml").write_text((ROOT / "cosim" / "systems" / "paper.toml").read_text())
    (tmp_path / "mine.toml").write_text(
        '[scenario]\ndescription = "heavier friction"\nbase = "base.toml"\n'
        'controller_parameters = { lambda = 25.0 }\n[instances.plant.parameters]\nF_c = 4.0\n')
    p = run_cli("run", "--system", "mine.toml", "--stop-time", "2.2", "--no-figures", "--out", "r",
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    system = json.loads((tmp_path / "r" / "system.json").read_text())
    assert system["instances"]["plant"]["parameters"]["F_c"] == 4.0
    assert system["instances"]["controller"]["parameters"]["lambda"] == 25.0
    (tmp_path / "bad.toml").write_text('[scenario]\nbase = "nosuch"\n')
    bad = run_cli("run", "--system", "bad.toml", cwd=tmp_path, fmu_dir=fmu_dir)
    assert bad.returncode == 2 and "unknown base system 'nosuch'" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize("stop", ["1", "1.5"])
def test_a_run_that_ends_before_the_measure_window_says_why(tmp_path, fmu_dir, stop):
    p = run_cli("run", "--stop-time", stop, "--no-figures", "--out", "r", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    m = _metrics(tmp_path / "r")
    assert all(m[k] is None for k in MEASURES)
    assert f"ends at t = {stop} s" in m["measures_note"] and "t >= 2 s" in m["measures_note"]
    lines = p.stdout.splitlines()
    assert any(m["measures_note"] in line for line in lines), p.stdout
    assert all(line.strip() for line in lines), "a blank line instead of the measures"


def test_a_window_of_one_row_names_what_it_cannot_measure(tmp_path, fmu_dir):
    p = run_cli("run", "--stop-time", "2", "--no-figures", "--out", "r", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    m = _metrics(tmp_path / "r")
    assert m["control_tv_per_s"] is None and isinstance(m["rms_tracking_error"], float)
    assert "control_tv_per_s" in m["measures_note"] and m["measures_note"] in p.stdout


def test_a_full_window_has_no_note(tmp_path, fmu_dir):
    p = run_cli("run", "--stop-time", "2.5", "--no-figures", "--out", "r", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    m = _metrics(tmp_path / "r")
    assert "measures_note" not in m and all(isinstance(m[k], float) for k in MEASURES)


def test_measures_note_names_undefined_measures():
    spec = MetricsSpec(window_start=2.0)
    assert measures_note(spec, 10.0, {"rms_tracking_error": 1e-4, "load_nrmse": 0.1}) is None
    note = measures_note(spec, 10.0, {"rms_tracking_error": 1e-4, "load_nrmse": math.nan})
    assert "load_nrmse" in note and "rms_tracking_error" not in note
    assert "ends at t = 1.5 s" in measures_note(spec, 1.5, {"rms_tracking_error": math.nan})
    assert "ends at" not in measures_note(spec, 2.0, {"control_tv_per_s": math.nan})
    assert measures_note(None, 1.0, {}) is None


def test_cosim_build_writes_where_cosim_run_looks(tmp_path):
    """`cosim build` without --out builds into $COSIM_FMU_DIR, the folder `cosim run` uses,
    and the run then takes that FMU as it is (no rebuild)."""
    from cosim.build import ensure_fmus
    cache = tmp_path / "cache"
    p = run_cli("build", "ConstantSignal", cwd=tmp_path, fmu_dir=cache)
    assert p.returncode == 0, p.stderr
    built = cache / "ConstantSignal.fmu"
    assert built.is_file() and not (tmp_path / "build").exists()
    stamp = built.stat().st_mtime_ns
    assert ensure_fmus(["ConstantSignal"], cache)["ConstantSignal"] == built
    assert built.stat().st_mtime_ns == stamp


def test_compare_of_runs_shorter_than_the_window_says_why(tmp_path, fmu_dir):
    p = run_cli("compare", "--stop-time", "1", "--no-figures", "--out", "c", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert "| afsmc | n/a |" in p.stdout
    assert p.stdout.count("no measures: the run ends at t = 1 s") == 1


def test_output_into_a_closed_pipe_is_quiet(tmp_path, fmu_dir):
    """`cosim run --list-scenarios | head -n 0`: the reader is gone before cosim writes. No
    traceback and no 'Exception ignored' from the closed pipe; exit 141 (128 + SIGPIPE), as a
    shell tool ends."""
    import os
    import subprocess
    from cli_helpers import COSIM, cli_env
    r, w = os.pipe()
    os.close(r)                      # the reader has gone: every write gets EPIPE
    try:
        p = subprocess.run([*COSIM, "run", "--list-scenarios"], stdout=w, stderr=subprocess.PIPE, text=True,
                           cwd=tmp_path, env=cli_env(fmu_dir, tmp_path))
    finally:
        os.close(w)
    assert p.stderr == "", p.stderr
    assert p.returncode == 141


def test_a_build_says_what_it_does_through_logging_and_the_command_on_a_terminal(tmp_path, caplog):
    """The first run was silent for about a minute while it built the FMUs."""
    import logging
    from cosim.build import ensure_fmus
    with caplog.at_level(logging.INFO, logger="cosim.build"):
        ensure_fmus(["PID"], tmp_path / "fmus")
        ensure_fmus(["PID"], tmp_path / "fmus")          # built: nothing to say
    records = [r for r in caplog.records if r.name == "cosim.build"]
    lines = [r.getMessage() for r in records if not hasattr(r, "stage")]
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"building 1 FMU (PID) into {tmp_path / 'fmus'}")
    assert lines[1].startswith("built and validated PID.fmu (1 of 1, ")
    stages = [(r.stage, r.fmu, r.position, r.getMessage(), r.part) for r in records if hasattr(r, "stage")]
    names = [s[0] for s in stages]
    assert names[0] == "compile" and names[-2:] == ["package", "validate"], stages     # each stage said once...
    compiled = stages[1:-2]                                 # ... and the long one, compiling, module by module
    assert compiled and all(s[0] == "compile" for s in compiled), stages
    assert [s[4] for s in compiled] == [(k + 1) / len(compiled) for k in range(len(compiled))]
    assert all(f"of {len(compiled)} modules of PID" in s[3] for s in compiled)
    assert stages[0][3].startswith("compiling PID's modules (") and stages[-1][3] == "validating PID.fmu"
    assert all(s[1:3] == ("PID", (0, 1)) for s in stages)


def test_the_command_shows_the_build_on_a_terminal_and_nothing_extra_elsewhere(tmp_path):
    import os
    import pty
    import select
    import subprocess
    import sys
    from cli_helpers import cli_env
    args = [sys.executable, "-m", "cosim", "run", "--stop-time", "0.01", "--no-figures"]
    master, slave = pty.openpty()
    env = cli_env(tmp_path / "fmus_tty")
    p = subprocess.run(args + ["--out", str(tmp_path / "a")], stderr=slave, stdout=subprocess.PIPE, env=env,
                       cwd=tmp_path, timeout=300)
    os.close(slave)
    text = b""
    while select.select([master], [], [], 0.5)[0]:
        try:
            chunk = os.read(master, 65536)
        except OSError:
            break
        if not chunk:
            break
        text += chunk
    os.close(master)
    assert p.returncode == 0
    lines = text.decode().replace("\r\x1b[K", "\r").split("\n")
    assert lines[0].startswith("cosim: building 2 FMUs (DCMotor, AFSMC) into "), lines
    assert any("cosim: built and validated AFSMC.fmu (2 of 2," in line for line in lines), lines
    # the stages of a build rewrite one progress line in place: a bar, the FMUs built, the stage
    bar = [part for line in lines for part in line.split("\r") if part.startswith("cosim: [")]
    assert any(part.startswith("cosim: [") and "1 of 2 FMUs built" in part and part.endswith("validating AFSMC.fmu")
               for part in bar), bar
    p = subprocess.run(args + ["--out", str(tmp_path / "b")], capture_output=True, text=True,
                       env=cli_env(tmp_path / "fmus_pipe"), cwd=tmp_path, timeout=300)
    assert p.returncode == 0 and "building" not in p.stderr, p.stderr
