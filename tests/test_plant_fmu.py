"""The plant FMU as any FMI master sees it: interface, errors, outputs."""
import math

import pytest
from fmpy.fmi1 import FMICallException

from fmu_sources.servo.lugre import steady_state_friction
from fmu_sources.servo.plant_model import PLANT_PARAMETERS


def test_interface(fmu_path):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path("DCMotor")))
    by_name = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == ["u", "T_load"]
    assert [v.name for v in md.modelVariables if v.causality == "output"] == ["theta", "omega", "i_a", "T_friction"]
    units = {"u": "V", "T_load": "N.m", "theta": "rad", "omega": "rad/s", "i_a": "A", "T_friction": "N.m"}
    for name, unit in units.items():
        assert by_name[name].unit == unit
    for p in PLANT_PARAMETERS:
        v = by_name[p.name]
        assert v.causality == "parameter" and v.unit == p.unit and float(v.start) == p.default
        assert v.description
    for name in ("theta0", "omega0", "i_a0", "z0", "max_substep"):
        assert by_name[name].causality == "parameter"
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps == {"theta": [], "omega": [], "i_a": ["u"], "T_friction": []}
    assert md.defaultExperiment.stopTime == "10.0" or float(md.defaultExperiment.stopTime) == 10.0


@pytest.mark.parametrize("name,value,range_text", [
    ("R", 0.0, "R > 0"), ("R", -1.0, "R > 0"), ("J", 0.0, "J > 0"), ("J", -2.0, "J > 0"),
    ("v_s", 0.0, "v_s >= 1e-06"), ("F_c", 0.0, "F_c > 0"), ("F_c", -1.0, "F_c > 0"), ("L", -1e-4, "L >= 0"),
    ("sigma0", float("nan"), "sigma0 > 0"), ("max_substep", 1.0, "1e-07 <= max_substep <= 0.01"),
])
def test_out_of_range_parameter_is_fmi2error(driver, fmu_path, name, value, range_text):
    plant = driver(fmu_path("DCMotor"))
    with pytest.raises(FMICallException) as exc:
        plant.initialize({name: value})
    assert exc.value.status == 3  # fmi2Error
    errors = [m for s, m in plant.messages if s == "ERROR"]
    assert errors and name in errors[0] and range_text in errors[0]
    # and no master can go on stepping it
    with pytest.raises(FMICallException):
        plant.step(0.0, 1e-3)


def test_error_reported_with_logging_off(driver, fmu_path):
    plant = driver(fmu_path("DCMotor"), logging_on=False)
    with pytest.raises(FMICallException) as exc:
        plant.initialize({"J": 0.0})
    assert exc.value.status == 3
    assert any("J" in m for s, m in plant.messages if s == "ERROR")


@pytest.mark.parametrize("name,value", [("u", float("nan")), ("T_load", float("inf")), ("u", -float("inf"))])
def test_non_finite_input_fails_the_step(driver, fmu_path, name, value):
    plant = driver(fmu_path("DCMotor"))
    plant.initialize()
    h = 1e-3
    for k in range(5):
        plant.step(k * h, h)
    plant.set({name: value})
    with pytest.raises(FMICallException) as exc:
        plant.step(5 * h, h)
    assert exc.value.status == 3
    msg = [m for s, m in plant.messages if s == "ERROR"][-1]
    assert f"input {name}" in msg and "t = 0.005 s" in msg


def test_outputs_at_steady_sliding(driver, fmu_path):
    """At constant velocity T_friction = g(v) + sigma2 v and balances the motor torque."""
    plant = driver(fmu_path("DCMotor"))
    plant.initialize(inputs={"u": 3.0, "T_load": 0.5})
    h = 1e-2
    for k in range(800):  # 8 s: many mechanical time constants J / (K_m K_b / R + sigma1 + sigma2)
        plant.step(k * h, h)
    theta, omega, i_a, T_f = plant.get(["theta", "omega", "i_a", "T_friction"])
    assert omega > 0.5
    assert T_f == pytest.approx(steady_state_friction(omega, 2.5, 2.3, 0.01, 2.5), rel=1e-9)
    assert 1.0 * i_a - 0.01 * omega - 0.5 == pytest.approx(T_f, rel=1e-9)
    assert i_a == pytest.approx((3.0 - omega) / 0.5, rel=1e-6)


def test_reduced_model_current_follows_input(driver, fmu_path):
    """L = 0: i_a is algebraic in u, so it follows a new u before the next step."""
    plant = driver(fmu_path("DCMotor"))
    plant.initialize({"L": 0.0}, inputs={"u": 1.0})
    plant.step(0.0, 1e-3)
    omega, = plant.get(["omega"])
    plant.set({"u": 2.0})
    i_a, = plant.get(["i_a"])
    assert i_a == pytest.approx((2.0 - omega) / 0.5, rel=1e-12)


def test_initial_state_parameters(driver, fmu_path):
    plant = driver(fmu_path("DCMotor"))
    plant.initialize({"theta0": 0.3, "omega0": -0.2, "i_a0": 1.0, "z0": 1e-3})
    theta, omega, i_a, T_f = plant.get(["theta", "omega", "i_a", "T_friction"])
    assert (theta, omega, i_a) == (0.3, -0.2, 1.0)
    g = 2.5 + (2.3 - 2.5) * math.exp(-(0.2 / 0.01) ** 2)
    zdot = -0.2 - 260 * 0.2 * 1e-3 / g
    assert T_f == pytest.approx(260 * 1e-3 + 2.5 * zdot + 2.5 * -0.2, rel=1e-12)


def test_two_instances_are_independent(driver, fmu_path):
    a = driver(fmu_path("DCMotor"), instance_name="a")
    b = driver(fmu_path("DCMotor"), instance_name="b")
    a.initialize(inputs={"u": 3.0})
    b.initialize(inputs={"u": -3.0})
    for k in range(100):
        a.step(k * 1e-3, 1e-3)
        b.step(k * 1e-3, 1e-3)
    (ta,), (tb,) = a.get(["theta"]), b.get(["theta"])
    assert ta == pytest.approx(-tb, rel=1e-12) and ta > 0
