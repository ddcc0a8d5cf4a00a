"""Robustness scenarios (cosim/scenarios/): what the AFSMC must keep in each, the Sensor
FMU they use, the ``--scenario`` / ``--list-scenarios`` options, and a 100 s run with
the adaptive weights read through the FMU state (no drift).

Bounds are about 1.5-2x the values measured with the defaults (docs/results/robustness.md,
benchmarks/robustness_table.py), so that a regression, not noise, trips them.
"""
import json
import math

import numpy as np
import pytest

from cli_helpers import cli_in_process, copy_fmus
from cosim.recorder import read_columns
from cosim.scenarios import list_scenarios, load_scenario
from fmu_sources.servo import sensor_model

#: scenario -> (rms tracking error bound, max tracking error bound) [rad], over t >= 2 s
BOUNDS = {
    "paper": (3e-4, 1.5e-3),             # measured 2.2e-4, 1.2e-3 (README results)
    "actuator_limit": (1.5e-3, 5e-3),
    "friction_double": (8e-4, 4e-3),
    "friction_half": (3e-4, 2e-3),
    "load_frequency": (2e-3, 6e-3),
    "load_steps": (1.5e-3, 6e-3),
    "mismatch_minus30": (2e-4, 1.5e-3),
    "mismatch_plus30": (8e-4, 4e-3),
    "sensor_all": (8e-4, 3e-3),
    "sensor_delay": (7e-4, 3e-3),
    "sensor_noise": (6e-4, 2.5e-3),
    "sensor_quantization": (4e-4, 2.5e-3),
    "stribeck": (2e-5, 4e-5),            # slow reference, 2 N.m load: measured 8.3e-6, 1.8e-5
}


@pytest.fixture(scope="module")
def resolver(fmu_path):
    return lambda names, fmu_dir: {n: fmu_path(n) for n in names}


def test_every_scenario_has_bounds_and_a_description():
    scenarios = list_scenarios()
    assert set(scenarios) == set(BOUNDS)
    for name, description in scenarios.items():
        assert 20 < len(description) < 120 and "\n" not in description, name
        load_scenario(name).system.validate()


@pytest.mark.parametrize("name", sorted(BOUNDS))
def test_afsmc_keeps_tracking_in_scenario(name, resolver, tmp_path):
    from cosim.master import run_system
    sc = load_scenario(name)
    system = sc.apply_controller_parameters(sc.system)
    r = run_system(system, tmp_path, resolver=resolver, figures=False)
    m = r.metrics
    rms, mx = BOUNDS[name]
    assert m["status"] == "ok"
    assert m["rms_tracking_error"] <= rms and m["max_tracking_error"] <= mx, (m["rms_tracking_error"],
                                                                              m["max_tracking_error"])
    assert m["lumped_nrmse"] <= 0.5           # the estimates still mean something
    cols = read_columns(tmp_path / "results.csv", ["time", "controller.u", "controller.T_friction_hat",
                                                   "controller.T_load_hat"])
    assert np.abs(cols["controller.T_friction_hat"]).max() < 30 and np.abs(cols["controller.T_load_hat"]).max() < 40
    if name == "actuator_limit":
        assert np.abs(cols["controller.u"]).max() <= 5.0 + 1e-12
        assert np.mean(np.abs(cols["controller.u"]) >= 5.0 - 1e-9) > 0.01     # the limit really binds


def test_stribeck_scenario_changes_the_friction_and_the_measures(resolver, tmp_path):
    """The stribeck scenario against the same run with the paper's friction (F_s = 2.3 N.m,
    v_s = 0.01 rad/s), PID controller (whose integral action does not learn the curve): the
    friction differs by more than 1 N.m, the measures by more than 10 % (before, the scenario
    changed the friction by 0.01 N.m and the measures not at all, to 3-4 digits). Measured:
    2.9 N.m, rms +18 %, max +11 %, control TV +14 %."""
    import copy
    from cosim.compare import with_controller
    from cosim.master import run_system
    from fmu_sources.servo.plant_model import PlantParams
    sc = load_scenario("stribeck")
    params = sc.system.instances["plant"].parameters
    assert params["F_s"] >= 2 * PlantParams().F_c                       # well above the Coulomb level
    ref = next(s for s in sc.system.sources if "controller.omega_ref" in s.targets).spec
    peak = 2 * math.pi * ref["frequency"] * ref["amplitude"]
    assert peak > params["v_s"]                                          # the reference crosses v_s
    runs = {}
    for label, friction in (("stribeck", {}), ("paper friction", {"F_s": PlantParams().F_s, "v_s": PlantParams().v_s})):
        system = with_controller(sc.system, "PID")
        system = copy.deepcopy(system)
        system.stop_time = 6.0
        system.instances["plant"].parameters.update(friction)
        out = tmp_path / label.replace(" ", "_")
        runs[label] = (run_system(system, out, resolver=resolver, figures=False).metrics,
                       read_columns(out / "results.csv", ["time", "plant.T_friction", "plant.omega"]))
    (m1, c1), (m0, c0) = runs["stribeck"], runs["paper friction"]
    window = c1["time"] >= 2.0
    assert np.mean(np.abs(c1["plant.omega"][window]) < params["v_s"]) > 0.4       # dwells at low speed
    assert np.abs(c1["plant.T_friction"] - c0["plant.T_friction"]).max() > 1.0
    for key, factor in (("rms_tracking_error", 1.1), ("max_tracking_error", 1.05), ("control_tv_per_s", 1.05)):
        assert m1[key] > factor * m0[key], (key, m1[key], m0[key])


# --------------------------------------------------------------------------- sensor
def test_sensor_model_functions():
    q = 2 * math.pi / 65536
    assert sensor_model.quantize(0.3, 0) == 0.3
    assert abs(sensor_model.quantize(0.3, 65536) - 0.3) <= q / 2 and sensor_model.quantize(0.3, 65536) / q % 1 == 0
    x = np.array([sensor_model.gaussian(7, n) for n in range(20000)])
    assert abs(x.mean()) < 0.03 and abs(x.std() - 1) < 0.03
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 0.03                    # white
    assert sensor_model.gaussian(7, 123) == sensor_model.gaussian(7, 123) != sensor_model.gaussian(8, 123)
    s = sensor_model.initial_state()
    assert json.loads(json.dumps(s)) == s


def drive_sensor(driver, path, params, n=200, seed_inputs=0):
    d = driver(path)
    d.initialize(params)
    rng = np.random.default_rng(seed_inputs)
    rows = []
    for k in range(n):
        th, om = rng.normal(size=2)
        d.set({"theta_in": th, "omega_in": om})
        rows.append((th, om, *d.get(["theta", "omega"])))
        d.step(k * 1e-3, 1e-3)
    return d, np.array(rows)


def test_sensor_fmu(driver, fmu_path):
    path = fmu_path("Sensor")
    _, r = drive_sensor(driver, path, {})
    assert np.array_equal(r[:, 0:2], r[:, 2:4])                               # off: exact
    _, r = drive_sensor(driver, path, {"counts_per_rev": 4096})
    q = 2 * math.pi / 4096
    assert np.all(np.abs(r[:, 2] - r[:, 0]) <= q / 2 + 1e-15) and np.allclose(r[:, 2] / q, np.round(r[:, 2] / q))
    _, r = drive_sensor(driver, path, {"delay_samples": 1})
    assert np.array_equal(r[1:, 2:4], r[:-1, 0:2]) and np.array_equal(r[0, 2:4], r[0, 0:2])
    _, a = drive_sensor(driver, path, {"noise_std": 0.1, "seed": 3})
    _, b = drive_sensor(driver, path, {"noise_std": 0.1, "seed": 3})
    _, c = drive_sensor(driver, path, {"noise_std": 0.1, "seed": 4})
    noise = a[:, 3] - a[:, 1]
    assert np.array_equal(a, b) and not np.array_equal(a, c) and 0.07 < noise.std() < 0.13
    assert np.array_equal(a[:, 2], a[:, 0])


def test_sensor_state_save_restore(driver, fmu_path):
    d, _ = drive_sensor(driver, fmu_path("Sensor"), {"noise_std": 0.1, "delay_samples": 1, "counts_per_rev": 1000},
                        n=50)
    state = d.fmu.getFMUstate()
    blob = d.fmu.serializeFMUstate(state)

    def run(k0):
        out = []
        for k in range(k0, k0 + 30):
            d.set({"theta_in": 0.01 * k, "omega_in": -0.02 * k})
            out.append(d.get(["theta", "omega"]))
            d.step(k * 1e-3, 1e-3)
        return np.array(out)

    first = run(50)
    d.fmu.setFMUstate(state)
    assert np.array_equal(run(50), first)
    d.fmu.setFMUstate(d.fmu.deSerializeFMUstate(blob))
    assert np.array_equal(run(50), first)
    d.fmu.freeFMUstate(state)


def test_sensor_parameters_checked(driver, fmu_path):
    from fmpy.fmi1 import FMICallException
    d = driver(fmu_path("Sensor"))
    with pytest.raises(FMICallException):
        d.initialize({"delay_samples": 2})
    assert any("delay_samples" in m for _, m in d.messages)


def test_sensor_seed_must_be_an_integer(driver, fmu_path):
    from fmpy.fmi1 import FMICallException
    d = driver(fmu_path("Sensor"))
    with pytest.raises(FMICallException):
        d.initialize({"seed": 1.5})
    assert any("parameter seed = 1.5 is not an integer" in m for _, m in d.messages)


# --------------------------------------------------------------------------- CLI
def test_cli_list_and_run_scenario(tmp_path, fmu_path):
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC", "PID", "Sensor"))

    def cosim(*args):          # in this process: the options' effects on the run folder are the point
        return cli_in_process(*args, cwd=tmp_path, fmu_dir=fmu_dir)

    p = cosim("run", "--list-scenarios")
    assert p.returncode == 0
    lines = p.stdout.strip().splitlines()
    assert [l.split()[0] for l in lines] == sorted(BOUNDS) and all(len(l.split(None, 1)) == 2 for l in lines)
    p = cosim("run", "--scenario", "sensor_all", "--stop-time", "2.5", "--no-figures", "--out", str(tmp_path / "s"))
    assert p.returncode == 0, p.stderr
    header = (tmp_path / "s" / "results.csv").open().readline().strip().split(",")
    assert "sensor.theta" in header and "sensor.omega_in" in header
    sj = json.loads((tmp_path / "s" / "system.json").read_text())
    assert sj["instances"]["sensor"]["parameters"]["delay_samples"] == 1.0
    p = cosim("run", "--scenario", "actuator_limit", "--controller", "pid", "--stop-time", "2.5", "--no-figures",
              "--out", str(tmp_path / "a"))
    assert p.returncode == 0, p.stderr
    sj = json.loads((tmp_path / "a" / "system.json").read_text())
    assert sj["instances"]["controller"]["parameters"] == {"u_max": 5.0}      # survives the controller swap
    p = cosim("run", "--scenario", "mismatch_plus3O", "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "did you mean 'mismatch_plus30'" in p.stderr
    p = cosim("run", "--scenario", "stribeck", "--system", "x.toml")
    assert p.returncode == 2 and "exclude each other" in p.stderr
    assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------- 100 s
def test_100s_run_no_weight_drift(fmu_path, tmp_path):
    """The paper scenario for 100 s at 1 ms (about 20 s of wall time) through the master's
    loop, reading the AFSMC's coefficients through the FMU state every second: the friction
    coefficients (c_c, c_s, c_v) settle (their norm moves by less than 1 % from 20 s on) and the load rules
    (fixed identity map of the observer) do not move; the friction estimate of the last 10 s
    is within 0.05 of the true friction's rms and not worse than that of seconds 10-20, and
    neither are the lumped estimate and the tracking error."""
    from cosim.fmu_loader import FmuInstance
    from cosim.loop import CoSimulation
    from cosim.master import load_models
    from cosim.recorder import CsvRecorder
    from cosim.system_files import load_builtin_system
    system = load_builtin_system("paper")
    system.stop_time = 100.0
    models = load_models(system, resolver=lambda names, d: {n: fmu_path(n) for n in names})
    instances = {n: FmuInstance(n, m) for n, m in models.items()}
    sim = CoSimulation(system, models, instances)
    sim.recorder = CsvRecorder(tmp_path / "results.csv", sim.columns)
    norms = []

    def progress(k, n, t):
        slave = instances["controller"].slave
        st = slave.getFMUstate()
        law = json.loads(bytes(slave.serializeFMUstate(st)).decode())["state"]["law"]
        slave.freeFMUstate(st)
        friction = law["id_c"][:3]          # c_c, c_s, c_v (id_c[3], k_theta, belongs to the load)
        norms.append((t, np.linalg.norm(friction), np.linalg.norm(law["theta_L"]),
                      max(np.abs(friction).max(), np.abs(law["theta_L"]).max())))

    try:
        sim.run(progress)
    finally:
        sim.recorder.close()
        for inst in instances.values():
            inst.close()
    w = np.array(norms)
    at20 = w[np.argmin(np.abs(w[:, 0] - 20.0))]
    end = w[-1]
    assert np.all(np.isfinite(w)) and w[:, 3].max() < 50
    assert end[2] == at20[2]
    late = w[w[:, 0] >= 20.0, 1]
    assert late.max() - late.min() <= 0.01 * late.max()
    cols = read_columns(tmp_path / "results.csv", ["time", "plant.theta", "controller.theta_ref",
                                                   "plant.T_friction", "controller.T_friction_hat",
                                                   "plant.T_load", "controller.T_load_hat"])
    t, e = cols["time"], cols["plant.theta"] - cols["controller.theta_ref"]
    rms = lambda v, lo, hi: float(np.sqrt(np.mean(v[(t >= lo) & (t < hi)] ** 2)))
    assert rms(e, 90.0, 100.1) <= 1.2 * rms(e, 10.0, 20.0) + 1e-6
    f_err = cols["controller.T_friction_hat"] - cols["plant.T_friction"]
    lumped_err = f_err + cols["controller.T_load_hat"] - cols["plant.T_load"]
    assert rms(f_err, 90.0, 100.1) <= 0.05 * rms(cols["plant.T_friction"], 90.0, 100.1)
    assert rms(f_err, 90.0, 100.1) <= 1.05 * rms(f_err, 10.0, 20.0)
    assert rms(lumped_err, 90.0, 100.1) <= 1.05 * rms(lumped_err, 10.0, 20.0)
    assert np.abs(e[t >= 2.0]).max() < 2.5e-3
