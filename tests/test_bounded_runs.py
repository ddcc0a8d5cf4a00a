"""Nothing hangs, one Ctrl-C is enough, every failure is one line (``cosim`` as a subprocess).

A parameter set too stiff for the plant fails its step with fmi2Error naming the
parameter, within seconds; one SIGINT while steps are long ends the run promptly with
exit 130 and complete rows; a damaged FMU binary, a changed GUID, a fraction or a boolean
for a whole-number parameter are refused before the run in one line (exit 2), with no run
folder and the working folder unchanged; an algebraic loop is reported in one line.
"""
import json
import math
import os
import signal
import subprocess
import time
import zipfile

import pytest

from cli_helpers import COSIM, cli_env, copy_fmus, interactive_sigint, run_cli
from fixtures.build_test_fmus import build_fmus, faulty_system
from fmu_sources.servo.plant_model import (MAX_SUBSTEPS, PlantParams, SubstepLimitError, make_stepper)


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("bounded_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def cosim(*args, cwd, fmu_dir, timeout=120):
    return run_cli(*args, cwd=cwd, fmu_dir=fmu_dir, private_tmp=True, timeout=timeout)


def one_line(p, code):
    assert p.returncode == code, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    lines = [l for l in p.stderr.splitlines() if not l.startswith("t = ")]   # progress lines
    assert len(lines) == 1 and lines[0].startswith("cosim: "), p.stderr
    return lines[0]


def complete_rows(run):
    text = (run / "results.csv").read_text()
    assert text.endswith("\n")
    lines = text.splitlines()
    assert all(len(l.split(",")) == len(lines[0].split(",")) for l in lines)
    m = json.loads((run / "metrics.json").read_text())
    assert m["status"] == "failed" and m["steps_done"] == len(lines) - 1
    return m


# ------------------------------------------------------------------ plant cost bound
@pytest.mark.parametrize("integrator", [0, 1])
@pytest.mark.parametrize("L", [1e-4, 0.0])
def test_stepper_refuses_a_step_beyond_the_substep_cap(integrator, L):
    """sigma0 = 1e9 at 1 rad/s needs ~3e6 internal steps per ms: refused at once, naming
    sigma0; the same step with the paper's sigma0 runs; 1e308 (overflowing rates) too."""
    ok = make_stepper(PlantParams(L=L), 2.5e-4, integrator)((0.0, 1.0, 0.0, 0.0), 1.0, 0.0, 1e-3)
    assert all(math.isfinite(v) for v in ok)
    for s0 in (1e9, 1e308):
        step = make_stepper(PlantParams(L=L, sigma0=s0), 2.5e-4, integrator)
        with pytest.raises(SubstepLimitError, match=rf"more than {MAX_SUBSTEPS} internal steps.*sigma0 = 1e\+"):
            step((0.0, 1.0, 0.0, 0.0), 1.0, 0.0, 1e-3)


def test_state_diverging_inside_a_step_is_named_as_such():
    """K_m = 1e308: omega overflows within the step; the error says the state diverged
    and lists the parameters instead of blaming a rate."""
    step = make_stepper(PlantParams(K_m=1e308), 2.5e-4, 0)
    with pytest.raises(SubstepLimitError, match=r"state diverged.*omega = nan.*K_m = 1e\+308"):
        x = (0.0, 1.0, 0.0, 0.0)
        for _ in range(5):
            x = step(x, 10.0, 0.0, 1e-3)


def test_substep_cap_counts_every_internal_step():
    """A step just below MAX_SUBSTEPS internal steps (set by max_substep) runs, one just
    above is refused naming max_substep; the next step is counted afresh."""
    h = 1e-2
    step = make_stepper(PlantParams(), h / (MAX_SUBSTEPS - 100), 0)
    for _ in range(2):
        step((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, h)
    with pytest.raises(SubstepLimitError, match="max_substep"):
        step((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, h * (MAX_SUBSTEPS + 100) / (MAX_SUBSTEPS - 100))


def test_stiff_parameter_set_answers_within_seconds(fmu_dir, tmp_path):
    """--set plant.sigma0=1e308 never finished its first step; now the step fails with
    fmi2Error naming sigma0 (exit 1, one line); a timeout of 120 s detects a hang."""
    p = cosim("run", "--set", "plant.sigma0=1e308", "--no-figures", "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir)
    msg = one_line(p, 1)
    assert "'plant'" in msg and "fmi2DoStep" in msg and "'error'" in msg and "sigma0 = 1e+308" in msg
    complete_rows(tmp_path / "run")
    assert list((tmp_path / "tmp").iterdir()) == []


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) of process ``pid`` so far (Linux /proc; elsewhere the wall clock)."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return time.monotonic()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def interrupt_running(args, out, tmp_path, fmu_dir, ready, timeout, **env):
    """Start ``cosim ARGS``, wait until its results.csv exists and then until ``ready(proc)``
    (polled, at most 60 s), send one SIGINT; return the finished process and the seconds it
    took to end after it."""
    proc = subprocess.Popen([*COSIM, *args], cwd=tmp_path, env=cli_env(fmu_dir, tmp_path, private_tmp=True, **env),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=interactive_sigint)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (out / "results.csv").exists():
            time.sleep(0.05)
        while time.time() < deadline and proc.poll() is None and not ready(proc):
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=timeout)
        waited = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), waited


def after_cpu(seconds):
    """``ready`` once the process has spent ``seconds`` more CPU time than when first asked
    (several slow steps done, however loaded the machine is)."""
    start = []

    def ready(proc):
        now = cpu_seconds(proc.pid)
        start[:] = start or [now]
        return now - start[0] >= seconds
    return ready


def test_one_sigint_in_long_steps_ends_the_run_promptly(fmu_dir, tmp_path):
    """Steps of 10 ms with internal steps of at most 2e-7 s: 50000 internal steps, about
    half a second, per step (the run would take minutes). One SIGINT ends the run within
    seconds, exit 130, complete rows only."""
    out = tmp_path / "run"
    # interrupted after about three slow steps of CPU time (it waited 4 s, "even when loaded")
    p, waited = interrupt_running(["run", "--step", "0.01", "--set", "plant.max_substep=2e-7", "--no-figures",
                                   "--out", str(out)], out, tmp_path, fmu_dir, ready=after_cpu(1.5), timeout=30)
    assert "interrupted" in one_line(p, 130)
    assert waited < 10, waited
    m = complete_rows(out)
    assert m["message"].startswith("interrupted at t=") and m["steps_done"] > 0
    assert list((tmp_path / "tmp").iterdir()) == []


# ------------------------------------------------------------------ damaged FMUs
def rewrite_fmu(src, dst, member, change):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            zout.writestr(info, change(data) if info.filename == member else data)
    return dst


def refused_before_the_run(p, tmp_path, *words):
    msg = one_line(p, 2)
    for w in words:
        assert w in msg, (w, msg)
    assert sorted(x.name for x in tmp_path.iterdir() if x.name != "bad.fmu") == ["tmp"]   # no run folder
    assert list((tmp_path / "tmp").iterdir()) == []
    return msg


def test_damaged_binary_is_one_line_before_the_run(fmu_dir, tmp_path):
    """One byte of the ELF header changed: fmpy changed into the extracted binaries folder
    and did not change back, so the relative run folder went wrong and a traceback hid the
    real error. Now: the loader's own message, exit 2, nothing written."""
    def flip(data):
        data = bytearray(data)
        data[1] ^= 0xFF
        return bytes(data)
    bad = rewrite_fmu(fmu_dir / "DCMotor.fmu", tmp_path / "bad.fmu", "binaries/linux64/DCMotor.so", flip)
    p = cosim("run", "--plant", str(bad), "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir)
    refused_before_the_run(p, tmp_path, "'plant'", "invalid ELF header")


def test_changed_guid_is_noticed_before_the_run(fmu_dir, tmp_path):
    md = zipfile.ZipFile(fmu_dir / "DCMotor.fmu").read("modelDescription.xml").decode()
    guid = md.split('guid="')[1].split('"')[0]
    other = ("0" if guid[0] != "0" else "1") + guid[1:]
    bad = rewrite_fmu(fmu_dir / "DCMotor.fmu", tmp_path / "bad.fmu", "modelDescription.xml",
                      lambda d: d.replace(guid.encode(), other.encode()))
    p = cosim("run", "--plant", str(bad), "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir)
    refused_before_the_run(p, tmp_path, "'plant'", "fmi2Instantiate", other, guid)


@pytest.mark.parametrize("value", ["0.5", "true", "1.000001"])
def test_whole_number_parameter_refused_before_the_run(fmu_dir, tmp_path, value):
    p = cosim("run", "--set", f"plant.integrator={value}", "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir)
    refused_before_the_run(p, tmp_path, "plant.integrator", "whole numbers", "0 <= integrator <= 1")


def test_whole_number_parameter_accepts_whole_values(fmu_dir, tmp_path):
    p = cosim("run", "--set", "plant.integrator=0", "--stop-time", "0.1", "--no-figures", "--out", "run",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr


# ------------------------------------------------------------------ algebraic loop
def loop_system(tmp_path, extra=""):
    gain = build_fmus()["gain"]
    path = tmp_path / "loop.toml"
    path.write_text(f"""stop_time = 0.01
step = 0.001
{extra}
connections = [["a.y", "b.u"], ["b.y", "a.u"]]
[instances.a]
fmu = "{gain}"
parameters = {{ k = 0.5 }}
[instances.b]
fmu = "{gain}"
parameters = {{ k = 0.5 }}
""")
    return path


def test_algebraic_loop_is_reported_in_one_line(fmu_dir, tmp_path):
    p = cosim("run", "--system", str(loop_system(tmp_path)), "--no-figures", "--out", "r1",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: warning: algebraic loop a -> b -> a"), p.stderr
    assert "order" in lines[0] and "jacobi" in lines[0]
    for extra, args in (("", ["--algorithm", "jacobi"]), ('order = ["b", "a"]', [])):
        p = cosim("run", "--system", str(loop_system(tmp_path, extra)), "--no-figures", *args,
                  "--out", f"r{len(extra)}{len(args)}", cwd=tmp_path, fmu_dir=fmu_dir)
        assert p.returncode == 0 and "algebraic" not in p.stderr, p.stderr


def test_no_warning_without_a_loop(fmu_dir, tmp_path):
    p = cosim("run", "--stop-time", "0.1", "--no-figures", "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0 and p.stderr == "", p.stderr


def after_busy(marker, seconds=0.3) -> bool:
    """True ``seconds`` after ``marker`` was created (well inside the busy loop)."""
    return time.time() - marker.stat().st_mtime >= seconds


def test_one_sigint_inside_a_60_s_python_step_ends_the_run_within_seconds(fmu_dir, tmp_path):
    """A step that busy-loops 60 s in an FMU's Python code: the step boundary is far away,
    so the interrupt is delivered inside the step (it waited the 60 s before); the FMU
    reports an error for that step, the master reports the interrupt: exit 130, one line,
    every row before the step kept."""
    fmus = build_fmus()
    path = faulty_system(tmp_path / "slow.toml", fmus, mode=3, stop_time=10.0, step=0.01)
    out, marker = tmp_path / "run", tmp_path / "busy"
    # inside the 60 s step that starts at t = 0.5 s: the FMU creates the marker as it begins it
    # (it waited 6 s, "even when loaded")
    p, waited = interrupt_running(["run", "--system", str(path), "--out", str(out)], out, tmp_path, fmu_dir,
                                  ready=lambda proc: marker.exists() and after_busy(marker), timeout=50,
                                  COSIMTEST_BUSY_MARKER=marker)
    assert "interrupted" in one_line(p, 130)
    assert waited < 10, waited
    m = complete_rows(out)
    assert m["message"] == "interrupted at t=0.5 s" and m["steps_done"] == 50
    assert list((tmp_path / "tmp").iterdir()) == []
