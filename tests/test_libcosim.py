"""The FMUs in libcosim (through libcosimpy), an FMI master we did not write.

libcosim's fixed-step algorithm steps every instance from the values after the previous
step and transfers outputs to inputs afterwards: the same coupling as our master's
Jacobi mode. Reference and load come from our signal FMUs (fmu_sources/SineSignal.py)
in libcosim; in our master either from the same signal FMUs or from the built-in
sources (cosim/signals.py). All three runs agree to round-off.

Two things had to be right for that (each checked here):

* FMU outputs read in Initialization Mode (FMI 2.0 InitialUnknowns) are the values at the
  start time: libcosim reads outputs only during its initialisation iterations and does
  not read them again after fmi2ExitInitializationMode, so a controller that reported its
  start value (0) there made the plant's first step run with u = 0 in libcosim;
* a signal FMU's outputs at communication point t equal the master's source values at t.

Time: libcosim keeps time in integer nanoseconds and hands the FMUs t_k = k*1e6 ns / 1e9,
our master t_k = start + k*h; both are within an ulp of each other, so the sources see
the same time to round-off (the measured trajectories agree to < 1e-15 rad).
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

if os.environ.get("CI") == "true":
    import libcosimpy                      # a test requirement CI installs: missing is an error there
else:
    libcosimpy = pytest.importorskip("libcosimpy")

from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from cosim.master import run_system  # noqa: E402
from cosim.recorder import read_columns  # noqa: E402
from cosim.signals import make_signal  # noqa: E402
from cosim.system import system_from_dict  # noqa: E402
from cosim.system_files import load_builtin_system  # noqa: E402

log_output_level(CosimLogLevel.ERROR)

H = 1e-3
STOP = 10.0
N = int(round(STOP / H))
TOL = 1e-9  # rad: the brief's bound; measured ~6e-16

PAPER_LINKS = [("plant.theta", "controller.theta"), ("plant.omega", "controller.omega"),
               ("controller.u", "plant.u"), ("ref.y", "controller.theta_ref"),
               ("ref.dy", "controller.omega_ref"), ("ref.d2y", "controller.alpha_ref"),
               ("load.y", "plant.T_load")]


@pytest.fixture(scope="module")
def fmus(fmu_path):
    # the real AFSMC: a failed build fails these tests, it is never replaced by a stand-in
    return {"plant": fmu_path("DCMotor"), "controller": fmu_path("AFSMC"),
            "ref": fmu_path("SineSignal"), "load": fmu_path("SineSignal")}


def run_libcosim(fmus, stop=STOP):
    """Paper scenario in libcosim; returns (time, theta, omega, u) after each step."""
    ex = CosimExecution.from_step_size(int(round(H * 1e9)))
    idx = {name: ex.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=name))
           for name, path in fmus.items()}
    vr = {n: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for n, i in idx.items()}
    for a, b in PAPER_LINKS:
        (ai, av), (bi, bv) = a.split("."), b.split(".")
        assert ex.connect_real_variables(idx[ai], vr[ai][av], idx[bi], vr[bi][bv]) in (0, True)
    assert ex.real_initial_value(idx["ref"], vr["ref"]["amplitude"], 0.05)
    assert ex.real_initial_value(idx["load"], vr["load"]["amplitude"], 10.0)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    n = int(round(stop / H))
    rows = np.empty((n, 4))
    plant = [vr["plant"][v] for v in ("theta", "omega", "u")]
    for k in range(n):
        assert ex.step(1)
        rows[k, 0] = ex.status().current_time * 1e-9
        rows[k, 1:] = obs.last_real_values(idx["plant"], plant)
    return rows


@pytest.fixture(scope="module")
def libcosim_rows(fmus):
    return run_libcosim(fmus)


def our_run(system, out):
    run_system(system, out, figures=False)
    return read_columns(out / "results.csv", ["time", "plant.theta", "plant.omega", "plant.u"])


def test_libcosim_matches_our_jacobi_with_the_same_signal_fmus(fmus, libcosim_rows, tmp_path):
    system = system_from_dict({
        "stop_time": STOP, "step": H, "algorithm": "jacobi",
        "instances": {"plant": {"fmu": str(fmus["plant"])}, "controller": {"fmu": str(fmus["controller"])},
                      "ref": {"fmu": str(fmus["ref"]), "parameters": {"amplitude": 0.05}},
                      "load": {"fmu": str(fmus["load"]), "parameters": {"amplitude": 10.0}}},
        "connections": [list(c) for c in PAPER_LINKS]})
    ours = our_run(system, tmp_path / "ours")
    lc = libcosim_rows
    # libcosim row k is the state after step k, i.e. our row k + 1
    assert np.allclose(lc[:, 0], ours["time"][1:], rtol=0, atol=1e-12)
    err = np.abs(lc[:, 1] - ours["plant.theta"][1:])
    assert err.max() <= TOL, f"max |theta_libcosim - theta_ours| = {err.max():.3g} rad"
    # the plant's input in each step: the first step too (u computed at t = 0)
    assert np.abs(lc[:, 3] - ours["plant.u"][:-1]).max() <= 1e-6
    assert lc[0, 3] != 0.0
    # and the run tracks: this is the paper scenario, not a trivial trajectory
    ref = 0.05 * np.sin(2 * np.pi * lc[:, 0])
    assert np.sqrt(np.mean((lc[lc[:, 0] >= 2, 1] - ref[lc[:, 0] >= 2]) ** 2)) < 5e-3


def test_libcosim_matches_our_jacobi_with_builtin_sources(fmus, libcosim_rows, tmp_path):
    """The paper system (built-in sine sources) in our Jacobi mode against libcosim with the
    signal FMUs: the source FMUs reproduce the built-in sources, in the loop."""
    system = load_builtin_system("paper")
    system.algorithm = "jacobi"
    system.instances["plant"].fmu = str(fmus["plant"])
    system.instances["controller"].fmu = str(fmus["controller"])
    ours = our_run(system, tmp_path / "ours")
    err = np.abs(libcosim_rows[:, 1] - ours["plant.theta"][1:])
    assert err.max() <= TOL, f"max |theta_libcosim - theta_ours| = {err.max():.3g} rad"


def test_initialization_mode_outputs_are_the_start_values(fmus, driver):
    """What libcosim relies on: outputs read in Initialization Mode are at the start time."""
    d = driver(fmus["ref"])
    d.fmu.setupExperiment(startTime=0.25)
    d.fmu.enterInitializationMode()
    d.set({"amplitude": 2.0, "frequency": 1.0})
    y, dy, d2y = d.get(["y", "dy", "d2y"])
    assert y == pytest.approx(2.0, abs=1e-15) and abs(dy) < 1e-14
    assert d2y == pytest.approx(-2.0 * (2 * math.pi) ** 2, rel=1e-15)
    d.fmu.exitInitializationMode()
    assert d.get(["y"])[0] == y


# ------------------------------------------------------------------ signal FMUs
SIGNALS = [
    ("SineSignal", {"kind": "sine", "amplitude": 0.05, "frequency": 1.3, "phase": 0.4, "offset": -0.2},
     {"amplitude": 0.05, "frequency": 1.3, "phase": 0.4, "offset": -0.2}),
    ("StepSignal", {"kind": "step", "time": 0.3, "before": 1.0, "after": -2.0},
     {"step_time": 0.3, "before": 1.0, "after": -2.0}),
    ("RampSignal", {"kind": "ramp", "start": 0.2, "slope": 3.0, "offset": 1.0, "stop": 0.7},
     {"start": 0.2, "slope": 3.0, "offset": 1.0, "stop": 0.7}),
    ("RampSignal", {"kind": "ramp", "start": 0.2, "slope": -3.0, "offset": 1.0},
     {"start": 0.2, "slope": -3.0, "offset": 1.0}),
    ("ConstantSignal", {"kind": "constant", "value": 4.5}, {"value": 4.5}),
    ("TableSignal", {"kind": "table", "interpolation": "linear"}, {"hold": 0.0}),
    ("TableSignal", {"kind": "table", "interpolation": "hold"}, {"hold": 1.0}),
]
TABLE = [(0.1, 1.0), (0.25, 3.0), (0.4, -1.0), (0.8, 0.5)]


@pytest.mark.parametrize("model,spec,params", SIGNALS, ids=[f"{s[0]}-{i}" for i, s in enumerate(SIGNALS)])
def test_signal_fmu_equals_builtin_source(model, spec, params, fmu_path, driver, tmp_path):
    """At every communication point (start time after initialisation, t + h after
    doStep(t, h)) y, dy, d2y equal cosim/signals.py's value and derivatives at t."""
    if model == "TableSignal":
        csv = tmp_path / "table.csv"
        csv.write_text("time,value\n" + "".join(f"{t!r},{v!r}\n" for t, v in TABLE))
        spec = {**spec, "file": str(csv)}
    signal = make_signal(spec)
    d = driver(fmu_path(model))
    start, h, n = 0.0, 1e-3, 1000
    d.fmu.setupExperiment(startTime=start)
    d.fmu.enterInitializationMode()
    d.set(params)
    if model == "TableSignal":
        from fmu_sources.servo.signal_shapes import format_table
        d.fmu.setString([d.vr["table"]], [format_table(*zip(*TABLE))])
    d.fmu.exitInitializationMode()
    got = np.empty((n + 1, 3))
    got[0] = d.get(["y", "dy", "d2y"])
    for k in range(n):
        d.step(start + k * h, h)
        got[k + 1] = d.get(["y", "dy", "d2y"])
    t = start + np.arange(n + 1) * h
    for order in range(3):
        want = np.asarray(signal.value(t, order))
        np.testing.assert_allclose(got[:, order], want, rtol=1e-13, atol=1e-13,
                                   err_msg=f"{model} order {order}")


def test_signal_shapes_equal_cosim_signals_on_dense_grid():
    """The plain functions the FMUs use against the master's vectorised sources."""
    from fmu_sources.servo import signal_shapes as sh
    t = np.linspace(-1.0, 3.0, 4001)
    s = make_signal({"kind": "sine", "amplitude": 3.0, "frequency": 2.5, "phase": -1.0, "offset": 0.5})
    for o in range(3):
        mine = np.array([sh.sine(x, 3.0, 2.5, -1.0, 0.5, o) for x in t])
        np.testing.assert_allclose(mine, s.value(t, o), rtol=1e-14, atol=1e-13)
    r = make_signal({"kind": "ramp", "start": 0.5, "slope": 2.0, "offset": 1.0})
    for o in range(3):
        mine = np.array([sh.ramp(x, 0.5, 2.0, 1.0, sh.NO_STOP, o) for x in t])
        np.testing.assert_array_equal(mine, r.value(t, o))
