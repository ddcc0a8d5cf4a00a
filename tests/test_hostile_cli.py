"""Hostile command lines through the ``cosim`` entry point, as a careless user types them.

Every refusal is one line on stderr naming the thing and its allowed range, exit 2 (or
exit 1 for a value only the FMU can refuse at initialisation), never a traceback, never a
hang: a parameter so small that (omega/v_s)^2 overflowed inside the plant's step
(``--set plant.v_s=1e-300`` was accepted, then the step raised OverflowError), Gaussian
widths so small that every membership became nan, F_c and F_s so far apart that
g(0) = F_c + (F_s - F_c) rounded to 0 (ZeroDivisionError at initialisation), a stop time
or a step that makes a run of 1e300 steps (it never ended).
"""
from __future__ import annotations

import math

import pytest

from cli_helpers import cli_in_process, copy_fmus, run_cli
from fmu_sources.servo.plant_model import PlantParams, make_stepper, parameter_relations


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("hostile_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def cosim(*args, cwd, fmu_dir, timeout=120):
    return run_cli(*args, cwd=cwd, fmu_dir=fmu_dir, private_tmp=True, timeout=timeout)


def cosim_in_process(*args, cwd, fmu_dir):
    """What the command refuses, through cli_in_process (the same exit code and stderr; its
    temporary folder cwd/tmp too); refusals that guard against a hang or a run of processes
    stay cosim()'s, a process with a timeout."""
    return cli_in_process(*args, cwd=cwd, fmu_dir=fmu_dir, private_tmp=True)


def one_line(p, code):
    assert p.returncode == code, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim"), p.stderr
    return lines[0]


def nothing_written(tmp_path):
    assert sorted(x.name for x in tmp_path.iterdir()) == ["tmp"]
    assert list((tmp_path / "tmp").iterdir()) == []


# ------------------------------------------------------------------ tiny and huge parameters
@pytest.mark.parametrize("assignment, range_text", [
    ("plant.v_s=1e-300", "allowed range: v_s >= 1e-06"),
    ("controller.omega_span=1e-300", "allowed range: omega_span >= 1e-06"),
    ("controller.q_span=1e-300", "allowed range: q_span >= 1e-06"),
    ("controller.mf_overlap=1e-300", "allowed range: mf_overlap >= 0.001"),
])
def test_tiny_parameter_is_refused_with_its_range(tmp_path, fmu_dir, assignment, range_text):
    p = cosim_in_process("run", "--set", assignment, "--stop-time", "0.1", "--no-figures", cwd=tmp_path,
                         fmu_dir=fmu_dir)
    msg = one_line(p, 2)
    assert assignment.split("=")[0] in msg and range_text in msg, msg
    nothing_written(tmp_path)


@pytest.mark.parametrize("integrator", [0, 1])
@pytest.mark.parametrize("L", [1e-4, 0.0])
def test_stepper_does_not_overflow_for_a_tiny_stribeck_velocity(integrator, L):
    """(omega * (1/v_s)) ** 2 raised OverflowError for v_s = 1e-300; squared by a product it
    is inf, exp(-inf) = 0: g is F_c away from rest, as v_s -> 0 means."""
    step = make_stepper(PlantParams(L=L, v_s=1e-300), 2.5e-4, integrator)
    x = (0.0, 0.5, 0.0, 0.0)
    for _ in range(3):
        x = step(x, 1.0, 0.0, 1e-3)
    assert all(math.isfinite(v) for v in x)


def test_friction_levels_too_far_apart_are_refused_naming_both(tmp_path, fmu_dir):
    """F_c = 1e300 made g(0) = F_c + (F_s - F_c) = 0: ZeroDivisionError during
    initialisation. The plant now refuses the ratio, naming F_s, F_c and its range."""
    assert parameter_relations(PlantParams()) == []
    assert parameter_relations(PlantParams(F_c=1e6, F_s=1.0)) == []
    assert "F_s/F_c" in parameter_relations(PlantParams(F_c=1e300))[0]
    assert "F_s/F_c" in parameter_relations(PlantParams(F_s=1e7, F_c=1.0))[0]
    p = cosim_in_process("run", "--set", "plant.F_c=1e300", "--stop-time", "0.1", "--no-figures", cwd=tmp_path,
                         fmu_dir=fmu_dir)
    msg = one_line(p, 1)
    assert "ZeroDivisionError" not in msg and "F_c = 1e+300" in msg
    assert "allowed range: 1e-06 <= F_s/F_c <= 1e+06" in msg, msg


@pytest.mark.parametrize("args", [["--stop-time", "1e300"], ["--stop-time", "1", "--step", "1e-300"],
                                  ["--stop-time", "1e9"]], ids=["stop-1e300", "step-1e-300", "stop-1e9"])
def test_a_run_of_astronomically_many_steps_is_refused(tmp_path, fmu_dir, args):
    """It never ended (a hang); now one line names the step count and its range."""
    p = cosim("run", *args, "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir, timeout=60)
    msg = one_line(p, 2)
    assert "communication steps; allowed range: 1 <= steps <= 1e+07" in msg, msg
    nothing_written(tmp_path)


# ------------------------------------------------------------------ sweep designs
@pytest.mark.parametrize("args, words", [
    (["--random", "plant.J=uniform:1:2", "--samples", "100000000"], ["--samples 100000000", "samples <= 100000"]),
    (["--grid", "plant.J=1:2:100000000"], ["plant.J", "N = 100000000", "N <= 100000"]),
    (["--grid", "plant.J=1:2:1000", "--grid", "plant.R=1:2:1000"], ["1000 x 1000 = 1000000 cases", "cases <= 100000"]),
    (["--grid", "plant.J=1", "--window-start", "1e300"], ["--window-start 1e+300", "stop_time = 10 s"]),
    (["--grid", "plant.J=1", "--set", "plant.R=1", "--set", "plant.R=2"], ["--set plant.R is given twice"]),
], ids=["samples", "grid-N", "grid-product", "window-start", "set-twice"])
def test_sweep_design_out_of_range_is_one_line(tmp_path, fmu_dir, args, words):
    """A design of 1e8 cases was listed forever (even with --dry-run); now refused at once."""
    p = cosim("sweep", *args, "--dry-run", cwd=tmp_path, fmu_dir=fmu_dir, timeout=60)
    msg = one_line(p, 2)
    for w in words:
        assert w in msg, (w, msg)


def test_sweep_whose_window_starts_after_the_stop_time_says_so(tmp_path, fmu_dir):
    p = cosim("sweep", "--grid", "plant.J=1", "--stop-time", "1", "--dry-run", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0 and "no measures" in one_line(p, 0) and "warning" in p.stderr


def test_a_boolean_for_a_real_parameter_is_refused(tmp_path, fmu_dir):
    """--set plant.R=true ran with R = 1."""
    p = cosim_in_process("run", "--set", "plant.R=true", "--stop-time", "0.1", "--no-figures", cwd=tmp_path,
                         fmu_dir=fmu_dir)
    assert "parameter plant.R is Real, got true: give a number; allowed: R > 0" in one_line(p, 2)
    nothing_written(tmp_path)


def test_a_parameter_set_twice_is_refused(tmp_path, fmu_dir):
    """--set plant.R=1 --set plant.R=2 silently ran with R = 2."""
    p = cosim_in_process("run", "--set", "plant.R=1", "--set", " plant.R =2", "--stop-time", "0.1", "--no-figures",
                         cwd=tmp_path, fmu_dir=fmu_dir)
    assert "--set plant.R is given twice" in one_line(p, 2)
    nothing_written(tmp_path)


# ------------------------------------------------------------------ paths
def test_overwrite_never_deletes_an_input_of_the_command(tmp_path, fmu_dir, fmu_path):
    """`run --plant r/motor.fmu --out r --overwrite` replaced r whole: the FMU the user had
    put there was deleted (and system.json named a file that no longer existed)."""
    out = tmp_path / "r ü"                       # a space and a non-ASCII letter on the way
    p = cosim("run", "--stop-time", "0.05", "--no-figures", "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    (out / "motor.fmu").write_bytes(fmu_path("DCMotor").read_bytes())
    p = cosim("run", "--plant", str(out / "motor.fmu"), "--stop-time", "0.05", "--no-figures", "--out", str(out),
              "--overwrite", cwd=tmp_path, fmu_dir=fmu_dir)
    msg = one_line(p, 2)
    assert "holds motor.fmu, an input of this command" in msg, msg
    assert (out / "motor.fmu").is_file() and (out / "results.csv").is_file()
    fmus = out / "fmus"                           # the FMU folder inside the run folder
    copy_fmus(fmus, fmu_path, ("DCMotor", "AFSMC"))
    p = run_cli("compare", "--controllers", "afsmc", "--stop-time", "0.05", "--no-figures", "--out", str(out),
                "--overwrite", cwd=tmp_path, fmu_dir=fmus, private_tmp=True)
    assert "holds fmus, an input of this command" in one_line(p, 2)
    assert sorted(x.name for x in fmus.iterdir()) == ["AFSMC.fmu", "DCMotor.fmu"]


@pytest.mark.parametrize("value, words", [("", "an empty path"), ("afile", "exists and is not a folder"),
                                          ("afile/sub", "cannot create the folder")])
def test_build_into_an_impossible_folder_is_one_line(tmp_path, fmu_dir, value, words):
    """`cosim build --out FILE` ended with exit 1 'File exists'; `--out ''` built into the
    working folder."""
    (tmp_path / "afile").write_text("x")
    p = cosim("build", "DCMotor", "--out", value, cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.count("\n") == 1 and words in p.stderr, p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["afile", "tmp"]


# ------------------------------------------------------------------ table files
def test_table_csv_with_a_byte_order_mark_keeps_its_first_row(tmp_path):
    """A spreadsheet's UTF-8 export starts with a BOM: '\\ufeff0,1' failed to parse and was
    taken for a header, silently dropping the row at t = 0."""
    from cosim.signals import load_table_csv
    f = tmp_path / "load.csv"
    f.write_text("0,1\n1,2\n2,3\n", encoding="utf-8-sig")
    t, v = load_table_csv(f)
    assert list(t) == [0.0, 1.0, 2.0] and list(v) == [1.0, 2.0, 3.0]


def test_table_csv_first_row_with_a_typo_is_no_header(tmp_path):
    """'0,1O' (letter O) was skipped as a header line: the table silently lost its first row."""
    from cosim.errors import ConfigError
    from cosim.signals import load_table_csv
    f = tmp_path / "load.csv"
    f.write_text("0,1O\n1,2\n")
    with pytest.raises(ConfigError, match=r"load.csv:1: malformed row '0,1O'"):
        load_table_csv(f)
    f.write_text("time,T_load\n0,1\n1,2\n")          # a real header is still skipped
    assert list(load_table_csv(f)[0]) == [0.0, 1.0]


def test_a_load_so_large_the_plant_diverges_names_the_inputs(tmp_path, fmu_dir):
    """T_load = 1e308 from a table: the error blamed the parameter set alone."""
    (tmp_path / "big.csv").write_text("time,T_load\n0,1e308\n1,1e308\n")
    (tmp_path / "big.toml").write_text('[scenario]\nbase = "paper"\n[[sources]]\nkind = "sine"\namplitude = 0.05\n'
                                       'frequency = 1.0\ntargets = { "controller.theta_ref" = 0, '
                                       '"controller.omega_ref" = 1, "controller.alpha_ref" = 2 }\n[[sources]]\n'
                                       'kind = "table"\nfile = "big.csv"\ninterpolation = "linear"\ntargets = { "plant.T_load" = 0 }\n')
    p = cosim("run", "--system", str(tmp_path / "big.toml"), "--stop-time", "0.1", "--no-figures", "--out", "r",
              cwd=tmp_path, fmu_dir=fmu_dir)
    msg = one_line(p, 1)
    assert "T_load = 1e+308 N.m" in msg and "or the inputs are not physically meaningful" in msg, msg


# ------------------------------------------------------------------ option values
@pytest.mark.parametrize("args, words", [
    (["run", "--stop-time", "abc"], "cosim run: error: argument --stop-time: invalid float value: 'abc'"),
    (["sweep", "--workers", "1.5"], "cosim sweep: error: argument --workers: invalid int value: '1.5'"),
    (["bench"], "cosim: error: --controllers is required"),
    (["frob"], "cosim: error: argument COMMAND: invalid choice: 'frob'"),
    (["sweep", "--grid", "plant.J=1", "--workers", "100000", "--dry-run"], "allowed range: 1 <= workers <= 1024"),
    (["sweep", "--grid", "plant.J=1", "--workers", "-1", "--dry-run"], "allowed range: 1 <= workers <= 1024"),
    (["sweep", "--grid", "plant.J=1", "--connect-timeout", "inf", "--dry-run"], "0 < connect-timeout <= 3600 s"),
    (["bench", "--controllers", "afsmc", "--workers", "0"], "allowed range: 1 <= workers <= 1024"),
    (["bench", "--controllers", "afsmc", "--connect-timeout", "nan"], "0 < connect-timeout <= 3600 s"),
    (["bench", "--controllers", "afsmc", "--seeds", "1,x"], "--seeds '1,x'"),
    (["run", "--system", ""], "--system '': an empty value"),        # ran the paper scenario for 10 s
    (["run", "--plant", " "], "--plant ' ': an empty value"),
    (["compare", "--controllers", ""], "--controllers '': an empty item in the list"),
    (["sweep", "--study", ""], "--study '': an empty value"),       # said 'nothing to vary'
    (["sweep", "--grid", "plant.J=1", "--controllers", "", "--dry-run"], "--controllers '': an empty item in the list"),
    (["compare", "--controllers", "afsmc,AFSMC", "--stop-time", "0.1"], "'afsmc' is given twice"),
    (["sweep", "--grid", "plant.J=1", "--resume"], "--resume needs --out DIR"),     # started a new sweep
    (["bench", "--controllers", "afsmc", "--resume"], "--resume needs --out DIR"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_option_value_refused_in_one_line(tmp_path, fmu_dir, args, words):
    """argparse printed its usage block before the error; --workers 100000 started a
    Dask LocalCluster of 100000 processes; --connect-timeout inf could wait forever."""
    hang_guarded = "--connect-timeout" in args or "100000" in args      # a regression would wait or spawn
    p = (cosim(*args, cwd=tmp_path, fmu_dir=fmu_dir, timeout=60) if hang_guarded
         else cosim_in_process(*args, cwd=tmp_path, fmu_dir=fmu_dir))
    assert words in one_line(p, 2)
    nothing_written(tmp_path)


@pytest.mark.parametrize("content", [b"x,y\n1,2", b"\xff\xfe\x00garbage"], ids=["foreign-csv", "binary"])
def test_resume_into_a_foreign_summary_leaves_it_as_it_was(tmp_path, fmu_dir, content):
    """--resume 'repaired' a summary.csv not ending in a newline (a row cut by a kill)
    before checking that it was this study's: a foreign file lost its last row, a binary
    one everything."""
    out = tmp_path / "sw"
    out.mkdir()
    (out / "summary.csv").write_bytes(content)
    p = cosim("sweep", "--grid", "plant.J=1", "--stop-time", "0.1", "--out", str(out), "--resume", "--no-progress",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert "are not this study's" in one_line(p, 2)
    assert (out / "summary.csv").read_bytes() == content


# ------------------------------------------------------------------ SIGTERM
@pytest.mark.parametrize("sigint", ["default", "ignored"])
def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path, fmu_dir, sigint):
    """A CI timeout sends SIGTERM: the run died without metrics.json and left its
    .cosim-writing claim. Now it ends as after Ctrl-C: exit 130, one line, complete rows,
    metrics.json 'failed' with the time; also when SIGINT is ignored (a background job)."""
    import json
    import signal
    import subprocess
    import time
    from cli_helpers import COSIM, cli_env

    def preexec():
        signal.signal(signal.SIGINT, signal.SIG_DFL if sigint == "default" else signal.SIG_IGN)

    out = tmp_path / "run"
    proc = subprocess.Popen([*COSIM, "run", "--stop-time", "600", "--no-figures", "--out", str(out)], cwd=tmp_path,
                            env=cli_env(fmu_dir, tmp_path, private_tmp=True), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=preexec)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (out / "results.csv").exists():
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    p = subprocess.CompletedProcess(proc.args, proc.returncode, "", err)
    assert "interrupted" in one_line(p, 130)
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["message"].startswith("interrupted at t=")
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) - 1 == m["steps_done"] and all(l.count(",") == lines[0].count(",") for l in lines)
    assert not (out / ".cosim-writing").exists()


# ------------------------------------------------------------------ two commands, one folder
def test_sweep_into_a_folder_another_command_writes_is_refused(tmp_path, fmu_dir):
    """Two sweeps given the same --out at once both wrote summary.csv (rows of one lost in
    the other's). A sweep claims its folder; the claim of a dead process is taken over."""
    import os
    import subprocess
    out = tmp_path / "sw"
    out.mkdir()
    (out / ".cosim-writing").write_text(str(os.getpid()))          # a live process writes here
    args = ["sweep", "--grid", "plant.J=1", "--stop-time", "0.1", "--no-figures", "--no-progress", "--workers", "1",
            "--out", str(out)]
    p = cosim(*args, cwd=tmp_path, fmu_dir=fmu_dir)
    assert f"another cosim command (process {os.getpid()}) is writing" in one_line(p, 2)
    assert sorted(os.listdir(out)) == [".cosim-writing"]
    dead = subprocess.Popen(["true"])
    dead.wait()
    (out / ".cosim-writing").write_text(str(dead.pid))               # a killed one's claim
    p = cosim(*args, cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(out)) == [".cosim-manifest.json", "summary.csv", "sweep.json"]   # + the record
