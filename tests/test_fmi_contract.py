"""The FMI 2.0 call contract of every FMU of ours, seen through fmpy (not our master).

What the standard lets a master rely on and what a careless master must be told:
a fixed parameter cannot change after initialisation, the communication step size is a
finite number > 0, each fmi2DoStep starts where the previous one ended (at the start time
given to fmi2SetupExperiment first, at the time of a restored FMU state after
fmi2SetFMUstate). A refused call returns fmi2Error with a log message that says why.
"""
import pytest
from fmpy.fmi1 import FMICallException

from cosim.build import discover_models

MODELS = sorted(discover_models())


def first_parameter(d):
    return next(v.name for v in d.md.modelVariables if v.causality == "parameter")


def error_of(call):
    with pytest.raises(FMICallException) as exc:
        call()
    assert exc.value.status == 3          # fmi2Error
    return exc.value


@pytest.mark.parametrize("model", MODELS)
def test_fixed_parameter_is_refused_after_initialisation(model, driver, fmu_path):
    d = driver(fmu_path(model))
    d.initialize()
    name = first_parameter(d)
    before = d.get([name])[0]
    error_of(lambda: d.set({name: before + 1.0}))
    assert d.get([name]) == [before]
    assert any(status == "ERROR" and f"parameter {name} is fixed" in msg for status, msg in d.messages)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan"), float("inf")])
def test_step_size_must_be_finite_and_positive(model, h, driver, fmu_path):
    d = driver(fmu_path(model))
    d.initialize()
    error_of(lambda: d.step(0.0, h))
    assert any("communicationStepSize" in msg and "> 0" in msg for _, msg in d.messages)


@pytest.mark.parametrize("model", MODELS)
def test_steps_are_contiguous_from_the_start_time(model, driver, fmu_path):
    d = driver(fmu_path(model))
    d.initialize(start_time=5.0)
    for k in range(3):                     # t_k = 5 + k h: accepted
        d.step(5.0 + k * 1e-3, 1e-3)
    error_of(lambda: d.step(5.5, 1e-3))    # a gap
    assert any("the FMU is at t = 5.003" in msg for _, msg in d.messages)


def test_step_from_a_restored_state(driver, fmu_path):
    """After fmi2SetFMUstate the next step starts at the time of that state."""
    d = driver(fmu_path("DCMotor"))
    d.initialize(inputs={"u": 2.0})
    d.step(0.0, 1e-3)
    state = d.fmu.getFMUstate()
    for k in range(1, 4):
        d.step(k * 1e-3, 1e-3)
    later = d.get(["theta"])
    d.fmu.setFMUstate(state)
    for k in range(1, 4):                  # the same steps again, from t = 1 ms
        d.step(k * 1e-3, 1e-3)
    assert d.get(["theta"]) == later
    d.fmu.freeFMUstate(state)
