"""Faults a real loop meets, through the ``cosim`` command (subprocess, as a user runs it).

An FMU that returns discard or error mid-run, an FMU whose Python code raises (fmi2Fatal
in pythonfmu 0.7), a NaN from a sensor, a controller that diverges (master-side bound,
system ``[limits]``), and Ctrl-C: each stops the run with one message naming the
instance, the time and the cause; results.csv keeps every complete row up to the failing
step (never a truncated one); metrics.json says ``"status": "failed"`` with the message;
the exit code is 1 (130 for Ctrl-C).
"""
import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import COSIM, cli_env, copy_fmus, interactive_sigint, run_cli
from fixtures.build_test_fmus import build_fmus, faulty_system

PAPER = Path(__file__).parents[1] / "cosim" / "systems" / "paper.toml"


def cosim(*args, cwd, fmu_dir):
    return run_cli(*args, cwd=cwd, fmu_dir=fmu_dir, private_tmp=True, timeout=300)


@pytest.fixture(scope="module")
def fmus():
    return build_fmus()


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("fault_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def check_failed(tmp_path, p, *, code, words, rows=None):
    """Exit code, one-line message naming ``words``, complete rows only, metrics.json failed."""
    assert p.returncode == code, (p.returncode, p.stdout, p.stderr)
    err = [l for l in p.stderr.splitlines() if l.startswith("cosim:")]
    assert len(err) == 1, p.stderr
    for w in words:
        assert w in err[0], (w, err[0])
    run = tmp_path / "run"
    text = (run / "results.csv").read_text()
    assert text.endswith("\n")
    lines = text.splitlines()
    width = len(lines[0].split(","))
    assert all(len(l.split(",")) == width for l in lines)
    data = np.loadtxt(run / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    assert np.all(np.isfinite(data))
    m = json.loads((run / "metrics.json").read_text())
    assert m["status"] == "failed" and m["steps_done"] == len(lines) - 1
    if rows is not None:
        assert len(lines) - 1 == rows
    assert list((tmp_path / "tmp").iterdir()) == []          # extraction folders removed
    return m, err[0]


def faulty_file(tmp_path, fmus, mode, fail_at=0.5):
    return faulty_system(tmp_path / "faulty.toml", fmus, mode, fail_at)


def test_discard_mid_run(fmus, fmu_dir, tmp_path):
    p = cosim("run", "--system", str(faulty_file(tmp_path, fmus, 1)), "--out", str(tmp_path / "run"),
              cwd=tmp_path, fmu_dir=fmu_dir)
    m, msg = check_failed(tmp_path, p, code=1, words=["'flt'", "fmi2DoStep", "'discard'", "t=0.5"], rows=5)
    assert m["message"] in msg


@pytest.mark.parametrize("attempt", [1, 2])
def test_python_exception_in_an_fmu_exits_1_not_a_crash(fmus, fmu_dir, tmp_path, attempt):
    """pythonfmu 0.7 turns the exception into fmi2Fatal; the master then must not call
    fmi2FreeInstance (that crashed the process at exit, rc 139, in 3 runs out of 3)."""
    p = cosim("run", "--system", str(faulty_file(tmp_path, fmus, 0)), "--out", str(tmp_path / "run"),
              cwd=tmp_path, fmu_dir=fmu_dir)
    check_failed(tmp_path, p, code=1, words=["'flt'", "fmi2DoStep", "'fatal'", "t=0.5"], rows=5)


def test_error_from_our_plant_mid_run(fmus, fmu_dir, tmp_path):
    """A load of 1e300 N.m from t = 0.5 s: the DCMotor's state diverges; it logs an error and
    returns fmi2Error (through the build's shim), naming itself, the time and the load (it
    was an OverflowError of (omega/v_s)**2 before the stepper squared by a product)."""
    (tmp_path / "load.csv").write_text("time,T_load\n0,0\n0.5,1e300\n")
    text = PAPER.read_text().replace('''[[sources]]
kind = "sine"
amplitude = 10.0          # [N.m]
frequency = 1.0           # [Hz]''', '''[[sources]]
kind = "table"
file = "load.csv"
interpolation = "hold"''')
    (tmp_path / "s.toml").write_text(text)
    p = cosim("run", "--system", str(tmp_path / "s.toml"), "--controller", str(fmus["fakectrl"]),
              "--stop-time", "1", "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    _, msg = check_failed(tmp_path, p, code=1, words=["'plant'", "fmi2DoStep", "'error'", "t=0.5", "DCMotor:", "state diverged",
                                                           "T_load = 1e+300 N.m"],
                          rows=500)


def sensor_system(tmp_path, fmus, extra=""):
    text = PAPER.read_text().replace('''connections = [
  { from = "plant.theta", to = "controller.theta" },''', '''connections = [
  { from = "plant.theta", to = "sensor.u" },
  { from = "sensor.y", to = "controller.theta" },''')
    assert "sensor.u" in text
    text = text.replace("[instances.plant]", f'''[instances.sensor]
fmu = "{fmus['faulty']}"
parameters = {{ fail_at = 0.25, mode = 2 }}

[instances.plant]''') + extra
    (tmp_path / "s.toml").write_text(text)
    return tmp_path / "s.toml"


def test_nan_from_a_sensor(fmus, fmu_dir, tmp_path):
    """A theta sensor between plant and AFSMC outputs NaN from t = 0.25 s: the master stops
    at the first read of it, naming the sensor, its output and the time."""
    p = cosim("run", "--system", str(sensor_system(tmp_path, fmus)), "--stop-time", "1", "--no-figures",
              "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    check_failed(tmp_path, p, code=1, words=["'sensor'", "output 'y' = nan", "non-finite", "t=0.25"], rows=250)


def test_diverging_controller_stopped_by_limits(fmus, fmu_dir, tmp_path):
    """AFSMC with the sign of b wrong pushes the motor away; [limits] plant.theta = 1 rad
    stops the run when |theta| first exceeds it, naming instance, variable, value, bound, time."""
    path = tmp_path / "diverge.toml"
    path.write_text(PAPER.read_text().replace("[instances.plant]", '''[limits]
"plant.theta" = 1.0

[instances.plant]'''))
    p = cosim("run", "--system", str(path), "--set", "controller.b=-2.0", "--no-figures",
              "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    m, msg = check_failed(tmp_path, p, code=1, words=["'plant'", "output 'theta' =", "out-of-bounds",
                                                      "|theta| <= 1.0"])
    t_fail = float(msg.split(" at t=")[1].split(" s")[0])
    data = np.loadtxt(tmp_path / "run" / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    header = (tmp_path / "run" / "results.csv").open().readline().strip().split(",")
    theta = data[:, header.index("plant.theta")]
    assert np.all(np.abs(theta) <= 1.0) and abs(theta[-1]) > 0.5 and 0 < t_fail < 10.0


def test_default_output_bound(fmus, tmp_path):
    """Without [limits], |output| <= 1e6 guards every output; limits are validated."""
    from cosim.errors import ConfigError, SimulationError
    from cosim.master import load_models, run_system
    from cosim.system import system_from_dict
    base = {"stop_time": 1.0, "step": 0.1, "instances": {"g": {"fmu": str(fmus["gain"]), "parameters": {"k": 1.0}}},
            "sources": [{"kind": "ramp", "slope": 4e6, "targets": {"g.u": 0}}]}
    with pytest.raises(SimulationError, match=r"at t=0.3.*output .y. = 1200000.0+2 is beyond its bound \|y\| <= 1000000.0"):
        run_system(system_from_dict(base), tmp_path / "a", figures=False)
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["status"] == "failed"
    run_system(system_from_dict({**base, "limits": {"default": float("inf")}}), tmp_path / "b", figures=False)
    for bad, text in ((({"g.u": 1.0}), "is input, not output"), ({"g.y": -1.0}, "must be a number > 0"),
                      ({"h.y": 1.0}, "unknown instance 'h'")):
        with pytest.raises(ConfigError, match=text):
            load_models(system_from_dict({**base, "limits": bad}))


def test_ctrl_c_keeps_complete_rows_and_says_interrupted(fmus, fmu_dir, tmp_path):
    """SIGINT after the run has started: exit 130, metrics.json failed with 'interrupted at
    t=...', results.csv holds complete rows only, one per step done."""
    out = tmp_path / "run"
    proc = subprocess.Popen([*COSIM, "run", "--controller", str(fmus["fakectrl"]), "--stop-time", "60",
                             "--no-figures", "--out", str(out)],
                            cwd=tmp_path, env=cli_env(fmu_dir, tmp_path, private_tmp=True), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=interactive_sigint)
    try:
        deadline = time.time() + 60
        csv = out / "results.csv"
        while time.time() < deadline:          # wait until at least two blocks of rows are written
            if csv.exists() and csv.stat().st_size > 200_000:
                break
            time.sleep(0.05)
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    p = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    m, msg = check_failed(tmp_path, p, code=130, words=["interrupted"])
    assert m["message"].startswith("interrupted at t=")
    t = float(m["message"].split("t=")[1].split()[0])
    assert 0 < t < 60 and m["steps_done"] == round(t / 1e-3)
