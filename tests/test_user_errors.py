"""An exception in a user's FMU (``cosim build Model.py``) names the user's file and line.

The FMU itself says where (cosim/build_user.py, the generated entry module): one error line
``Model.do_step at t = 0.5 s: ZeroDivisionError: float division by zero (Model.py:N in law)``
naming the last frame in the user's own files (the script, a module bundled beside it; not
numpy's nor a temporary path), after the traceback at debug level, and the call fails with
fmi2Error (pythonfmu alone makes it fmi2Fatal and logs no file or line). So any FMI master
gets the line (fmpy here); ours puts it in its one-line SimulationError, in metrics.json,
and draws the figures of the rows before the failure while still failing with exit code 1.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli_helpers import copy_fmus, run_cli

MODEL = '''"""A controller whose code raises: where = 0 in do_step from t = 0.5 s, 1 at initialisation,
2 in a helper module, 3 inside numpy, 4 when an output is read from t = 0.5 s; its constructor
raises where COSIM_TEST_RAISE_IN_INIT is set (a resource the machine lacks)."""
import os

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

import helper

INPUTS = ("theta_ref", "omega_ref", "alpha_ref", "theta", "omega")
OUTPUTS = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")


def law(theta_ref, theta, t, where):
    if t >= 0.5:
        if where == 0:
            return 1.0 / (t - t)          # RAISE-LAW
        if where == 2:
            return helper.gain(t)
        if where == 3:
            return float(np.linalg.inv(np.zeros((2, 2)))[0, 0])     # RAISE-NUMPY
    return 50.0 * (theta_ref - theta)


class Model(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.where = 0.0
        self.register_variable(Real("where", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        for name in INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        for name in OUTPUTS[1:]:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self._u = 0.0
        self._t = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    getter=self._get_u))
        if os.environ.get("COSIM_TEST_RAISE_IN_INIT"):
            raise RuntimeError("no resource here")           # RAISE-CTOR

    def _get_u(self):
        if self.where == 4 and self._t >= 0.5:
            raise KeyError("no u")                         # RAISE-GETTER
        return self._u

    def exit_initialization_mode(self):
        if self.where == 1:
            raise ValueError("where = 1 refuses to start")   # RAISE-INIT

    def do_step(self, current_time, step_size):
        self._t = current_time
        self._u = law(self.theta_ref, self.theta, current_time, self.where)
        return True
'''

HELPER = '''"""A helper module beside the script."""


def gain(t):
    values = {}
    return values["gain"]            # RAISE-HELPER
'''


def line_of(text: str, mark: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if mark in line)


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("user_errors_builtin"), fmu_path, ("DCMotor",))


@pytest.fixture(scope="module")
def model(tmp_path_factory, fmu_dir):
    """Model.fmu built with ``cosim build Model.py --file helper.py --out DIR``, as a user does."""
    src = tmp_path_factory.mktemp("user_errors_src")
    (src / "Model.py").write_text(MODEL)
    (src / "helper.py").write_text(HELPER)
    p = run_cli("build", "Model.py", "--file", "helper.py", "--out", str(src / "out"), cwd=src, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return src / "out" / "Model.fmu"


def at(mark: str, function: str, text: str = MODEL, file: str = "Model.py") -> str:
    return f"({file}:{line_of(text, mark)} in {function})"


def test_the_command_names_the_file_and_line_and_draws_the_figures_of_the_partial_run(model, fmu_dir, tmp_path):
    run = tmp_path / "run"
    p = run_cli("run", "--controller", str(model), "--stop-time", "1", "--out", str(run), cwd=tmp_path,
                fmu_dir=fmu_dir)
    assert p.returncode == 1, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr                                   # the one line, nothing else
    where = at("RAISE-LAW", "law")
    assert lines[0].startswith("cosim: run failed: instance 'controller' (Model): fmi2DoStep returned status "
                               "'error' at t=0.5 s; last FMU log: ")
    assert f"Model.do_step at t = 0.5 s: ZeroDivisionError: float division by zero {where}" in lines[0]
    assert "Traceback" not in lines[0] and "Fatal py exception" not in lines[0] and "/tmp" not in lines[0]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "failed" and where in metrics["message"] and metrics["steps_done"] == 500
    assert len((run / "results.csv").read_text().splitlines()) == 1 + 500          # the rows before t = 0.5 s
    figures = sorted(f.name for f in run.glob("fig*.png"))
    assert figures == ["fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png",
                       "fig6_control.png"]
    assert all((run / f).stat().st_size > 10_000 for f in figures)


@pytest.mark.parametrize("where, expected", [
    (2, ("Model.do_step at t = 0.5 s: KeyError: 'gain'", at("RAISE-HELPER", "gain", HELPER, "helper.py"))),
    (3, ("Model.do_step at t = 0.5 s: LinAlgError: Singular matrix", at("RAISE-NUMPY", "law"))),
    (4, ("Model.get_real: KeyError: 'no u'", at("RAISE-GETTER", "_get_u"))),
], ids=["helper-module", "inside-numpy", "output-getter"])
def test_the_api_names_the_last_frame_in_the_users_files(model, fmu_dir, where, expected):
    import cosim
    with pytest.raises(cosim.SimulationError) as ei:
        cosim.run(controller=str(model), params={"controller.where": where}, stop_time=1, fmu_dir=fmu_dir)
    err = ei.value
    message = " ".join(expected)
    assert message in str(err), str(err)
    assert err.status == "error" and err.instance == "controller" and err.time == pytest.approx(0.5, abs=2e-3)
    assert any(line.startswith("[ok/logAll] Traceback (most recent call last):") for line in err.log_lines)
    assert err.result is not None and len(err.result.trajectories["time"]) >= 499


def test_an_exception_in_the_constructor_names_the_line(model, fmu_dir, tmp_path):
    """pythonfmu's fmi2Instantiate reports a raising constructor by its type and message only
    (it reads no log before the constructor returns): the message itself names the place, in
    the master's one line and in what any master's logger gets (fmpy's simulate_fmu here)."""
    where = at("RAISE-CTOR", "__init__")
    p = run_cli("run", "--controller", str(model), "--stop-time", "1", "--no-figures", "--out", str(tmp_path / "run"),
                cwd=tmp_path, fmu_dir=fmu_dir, COSIM_TEST_RAISE_IN_INIT=1)
    assert p.returncode == 2
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("cosim: error: instance 'controller' (Model): fmi2Instantiate returned status")
    assert f"RuntimeError('no resource here {where}')" in lines[0]
    r = subprocess.run([sys.executable, "-c", OTHER_MASTER, str(model)], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path, env={**os.environ, "COSIM_TEST_RAISE_IN_INIT": "1"})
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["raised"] and any(where in message for _, message in out["logged"]), out


def test_an_exception_at_initialisation_names_the_line(model, fmu_dir, tmp_path):
    p = run_cli("run", "--controller", str(model), "--set", "controller.where=1", "--stop-time", "1",
                "--out", str(tmp_path / "run"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 1
    assert p.stderr.count("\n") == 1, p.stderr
    assert ("Model.exit_initialization_mode: ValueError: where = 1 refuses to start "
            + at("RAISE-INIT", "exit_initialization_mode")) in p.stderr


OTHER_MASTER = r"""
import json, os, sys
from fmpy import simulate_fmu
logged = []
try:
    simulate_fmu(sys.argv[1], stop_time=1.0, step_size=0.1, output_interval=0.1,
                 logger=lambda c, name, status, category, message: logged.append([status, message.decode()]))
    raised = None
except Exception as e:
    raised = str(e)
print(json.dumps({"raised": raised, "logged": logged}), flush=True)
os._exit(0)
"""


def test_any_fmi_master_gets_the_line_and_fmi2error(model, tmp_path):
    """fmpy's own simulate_fmu, in a process of its own: the FMU logs the line, returns fmi2Error."""
    r = subprocess.run([sys.executable, "-c", OTHER_MASTER, str(model)], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path, env={**os.environ, "MPLBACKEND": "Agg"})
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["raised"] and "status 3 (error)" in out["raised"]
    assert out["logged"] == [[3, "Model.do_step at t = 0.5 s: ZeroDivisionError: float division by zero "
                                 + at("RAISE-LAW", "law")]]


STEPPER = r"""
import json, os, shutil, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
logged = []
from fmi_callbacks import make_callbacks
STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]
callbacks = make_callbacks(lambda status, msg: logged.append([STATUS[status], msg]))
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1], unzipdir=tempfile.mkdtemp()),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
fmu.instantiate(callbacks=callbacks, loggingOn=True)
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
statuses = []
for k in range(8):
    try:
        fmu.doStep(currentCommunicationPoint=k * 0.1, communicationStepSize=0.1)
        statuses.append(0)
    except FMICallException as e:
        statuses.append(e.status)
print(json.dumps({"statuses": statuses, "logged": logged}), flush=True)
os._exit(0)
"""


def test_a_failed_step_is_fmi2error_and_every_later_step_fails_too(model, tmp_path):
    """A master that goes on stepping after fmi2Error gets fmi2Error again, with the first failure
    named; with logging on it also gets the traceback (status ok), the user's files by name."""
    r = subprocess.run([sys.executable, "-c", STEPPER, str(model)], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(Path(__file__).parent)})
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["statuses"] == [0, 0, 0, 0, 0, 3, 3, 3]
    first = "Model.do_step at t = 0.5 s: ZeroDivisionError: float division by zero " + at("RAISE-LAW", "law")
    errors = [m for s, m in out["logged"] if s == "error"]
    assert errors[0] == first
    assert errors[1:] == [f"Model.do_step at t = {t} s: cannot step after an earlier failure: {first}"
                          for t in ("0.6", "0.7")]
    trace = [m for s, m in out["logged"] if s == "ok" and m.startswith("Traceback")]
    assert len(trace) == 1 and f'File "Model.py", line {line_of(MODEL, "RAISE-LAW")}, in law' in trace[0]
    assert "tmp" not in trace[0] and "cosim_user_" not in trace[0]


SERVO_MODEL = '''"""A controller built on our ServoSlave, whose advance raises from t = 0.5 s."""
from fmu_sources.servo.fmi_slave import Port, ServoSlave

UNITS = (("theta_ref", "rad"), ("omega_ref", "rad/s"), ("alpha_ref", "rad/s2"), ("theta", "rad"), ("omega", "rad/s"))


class ServoModel(ServoSlave):
    INPUTS = tuple(Port(name, unit, name) for name, unit in UNITS)
    OUTPUTS = (Port("u", "V", "voltage"), Port("s", "rad/s", "sliding variable"), Port("f_hat", "rad/s2", "none"),
               Port("T_friction_hat", "N.m", "none"), Port("T_load_hat", "N.m", "none"))

    def initialize_state(self):
        self.state = {}

    def update_outputs(self):
        self.out_values = [50.0 * (self.theta_ref - self.theta), 0.0, 0.0, 0.0, 0.0]

    def advance(self, t, h):
        if t >= 0.5:
            self.out_values[0] = 1.0 / (t - t)        # RAISE-SERVO
'''


def test_a_script_on_our_servoslave_names_the_line_too(fmu_dir, tmp_path):
    """ServoSlave catches the exception itself (fmi2Error, later steps refused): its message
    ends with the last frame in the model's code as well."""
    import cosim
    (tmp_path / "ServoModel.py").write_text(SERVO_MODEL)
    p = run_cli("build", "ServoModel.py", "--out", "out", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    with pytest.raises(cosim.SimulationError) as ei:
        cosim.run(controller=str(tmp_path / "out" / "ServoModel.fmu"), stop_time=1, fmu_dir=fmu_dir)
    assert ("ServoModel: ZeroDivisionError in the step from t = 0.5 s: float division by zero "
            + at("RAISE-SERVO", "advance", SERVO_MODEL, "ServoModel.py")) in str(ei.value), str(ei.value)
    assert ei.value.status == "error"
