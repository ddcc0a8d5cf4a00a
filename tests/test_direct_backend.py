"""The direct backend (cosim/direct.py): the built-in models' classes in-process, no FMI layer.

Same master, same step semantics: the paper scenario gives the same trajectories as the
FMI backend (here bit for bit), failures give the same SimulationError, FMU files not
built from this project's sources are refused with one line. Also the plant's integrator
choice (parameter ``integrator``).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.cli import main as cli_main
from cosim.errors import ConfigError, SimulationError
from cosim.master import run_system
from cosim.recorder import read_columns, read_header
from cosim.system_files import load_builtin_system

STOP = 3.0


def paper(stop=STOP):
    s = load_builtin_system("paper")
    s.stop_time = stop
    return s


@pytest.fixture(scope="module")
def both_runs(tmp_path_factory):
    out = {}
    for backend in ("fmi", "direct"):
        d = tmp_path_factory.mktemp(backend)
        r = run_system(paper(), d, figures=False, backend=backend)
        assert r.status == "ok" and r.steps == 3000
        out[backend] = d
    return out


def test_same_trajectories_in_both_backends(both_runs):
    cols = read_header(both_runs["fmi"] / "results.csv")
    assert cols == read_header(both_runs["direct"] / "results.csv")
    a = read_columns(both_runs["fmi"] / "results.csv", cols)
    b = read_columns(both_runs["direct"] / "results.csv", cols)
    for c in cols:
        assert len(a[c]) == 3001
        assert np.max(np.abs(a[c] - b[c])) <= 1e-12, c
    # measured: identical files
    assert (both_runs["fmi"] / "results.csv").read_bytes() == (both_runs["direct"] / "results.csv").read_bytes()
    # a real closed loop, not a trivial trajectory
    assert np.ptp(a["plant.theta"]) > 0.09 and np.ptp(a["controller.u"]) > 1.0


def test_metrics_record_the_backend(both_runs):
    for backend, d in both_runs.items():
        m = json.loads((d / "metrics.json").read_text())
        assert m["backend"] == backend and m["status"] == "ok"


def _failure(backend, tmp_path, instance="plant", **params):
    s = paper(0.05)
    s.instances[instance].parameters.update(params)
    with pytest.raises(SimulationError) as exc:
        run_system(s, tmp_path / backend, figures=False, backend=backend)
    return exc.value


def test_invalid_parameter_gives_the_same_error(tmp_path):
    # b = 0 is within every declared range; the controller itself refuses it when
    # initialisation ends (u = .../b), on both backends, and nothing ran: no run folder
    e_fmi = _failure("fmi", tmp_path, "controller", b=0.0)
    e_dir = _failure("direct", tmp_path, "controller", b=0.0)
    assert str(e_dir) == str(e_fmi)
    assert (e_dir.instance, e_dir.function, e_dir.status) == ("controller", "fmi2ExitInitializationMode", "error")
    assert "b != 0" in str(e_dir)
    assert not (tmp_path / "direct").exists() and not (tmp_path / "fmi").exists()


def test_exclusive_bound_is_refused_before_either_backend_runs(tmp_path):
    # R = 0: the modelDescription's min is the closure of R > 0, the vendor annotation
    # marks it exclusive, so the master refuses it before anything runs
    for backend in ("fmi", "direct"):
        s = paper(0.05)
        s.instances["plant"].parameters["R"] = 0.0
        with pytest.raises(ConfigError, match=r"allowed range: R > 0"):
            run_system(s, tmp_path / backend, figures=False, backend=backend)
        assert not (tmp_path / backend).exists()


def test_failing_step_gives_the_same_error(fmu_path):
    """A step the slave refuses (non-finite input: logged error, do_step False)."""
    from cosim.direct import DirectInstance
    from cosim.fmu_loader import FmuInstance, ModelInfo
    info = ModelInfo.read(fmu_path("DCMotor"))
    errors = []
    for inst in (FmuInstance("plant", info), DirectInstance("plant", info, "DCMotor")):
        try:
            inst.instantiate(0.0, 1.0)
            inst.enter_initialization()
            inst.exit_initialization()
            inst.set_inputs(np.array([math.nan, 0.0]))
            with pytest.raises(SimulationError) as exc:
                inst.do_step(0.0, 1e-3)
            errors.append(exc.value)
        finally:
            inst.close()
    e_fmi, e_dir = errors
    assert str(e_dir) == str(e_fmi)
    assert (e_dir.function, e_dir.status, e_dir.time) == ("fmi2DoStep", "error", 0.0)
    assert "input u = nan" in str(e_dir)


def test_diverged_output_gives_the_same_error(tmp_path):
    e_fmi = _failure("fmi", tmp_path, omega0=1e150)
    e_dir = _failure("direct", tmp_path, omega0=1e150)
    assert str(e_dir) == str(e_fmi)


def test_foreign_fmu_is_refused(tmp_path):
    from fixtures.build_test_fmus import build_fmus
    s = paper(0.05)
    s.instances["controller"].fmu = str(build_fmus()["fakectrl"])
    with pytest.raises(ConfigError) as exc:
        run_system(s, tmp_path / "x", figures=False, backend="direct")
    msg = str(exc.value)
    assert "\n" not in msg and "controller" in msg and "--backend fmi" in msg
    assert not (tmp_path / "x").exists()


def test_our_built_fmu_file_runs_directly(fmu_path, tmp_path):
    s = paper(0.05)
    s.instances["plant"].fmu = str(fmu_path("DCMotor"))
    r = run_system(s, tmp_path / "x", figures=False, backend="direct")
    assert r.status == "ok" and r.steps == 50


def test_cli_backend_option(tmp_path, capsys):
    assert cli_main(["run", "--backend", "direct", "--stop-time", "0.05", "--no-figures",
                     "--out", str(tmp_path / "run")]) == 0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["backend"] == "direct"
    with pytest.raises(SystemExit):
        cli_main(["run", "--backend", "cuda"])


# ------------------------------------------------------------------ plant integrators
def test_integrators_agree_and_exponential_resolves_the_current():
    from fmu_sources.servo.plant_model import EXPONENTIAL, RK4, PlantParams, make_stepper
    p = PlantParams()
    fine = make_stepper(p, 2.5e-6, RK4)
    exp = make_stepper(p, 2.5e-4, EXPONENTIAL)
    rk4 = make_stepper(p, 2.5e-4, RK4)
    x_f = x_e = x_r = (0.0, 0.0, 0.0, 0.0)
    err_e = err_r = 0.0
    for k in range(300):
        u, tl = 3.0 * math.sin(6.0 * k * 1e-3), 0.5
        x_f, x_e, x_r = fine(x_f, u, tl, 1e-3), exp(x_e, u, tl, 1e-3), rk4(x_r, u, tl, 1e-3)
        err_e = max(err_e, abs(x_e[0] - x_f[0]), abs(x_e[2] - x_f[2]) * 1e-3)
        err_r = max(err_r, abs(x_r[0] - x_f[0]))
    assert err_e < 1e-7 and err_r < 1e-7


def test_exponential_phi_functions_are_continuous():
    from fmu_sources.servo.plant_model import _phi123
    lo, hi = _phi123(-0.5 + 1e-12), _phi123(-0.5 - 1e-12)
    for a, b in zip(lo, hi):
        assert a == pytest.approx(b, rel=1e-10)
    assert _phi123(0.0) == pytest.approx((1.0, 0.5, 1.0 / 6.0), rel=1e-15)


def test_integrator_parameter_is_checked(driver, fmu_path):
    from fmpy.fmi1 import FMICallException
    plant = driver(fmu_path("DCMotor"))
    with pytest.raises(FMICallException):
        plant.initialize({"integrator": 0.5})


def test_rk4_integrator_through_the_fmu(driver, fmu_path):
    """integrator = 0 selects classical RK4 (the electrical pole bounds the step)."""
    a, b = driver(fmu_path("DCMotor")), driver(fmu_path("DCMotor"))
    a.initialize({"integrator": 0.0})
    b.initialize({"integrator": 1.0})
    for d in (a, b):
        d.set({"u": 3.0, "T_load": 0.5})
    for k in range(200):
        a.step(k * 1e-3, 1e-3)
        b.step(k * 1e-3, 1e-3)
    ta, tb = a.get(["theta"])[0], b.get(["theta"])[0]
    assert ta != tb and abs(ta - tb) < 1e-6 and ta > 0.01
