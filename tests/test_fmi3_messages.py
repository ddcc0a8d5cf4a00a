"""The FMUs' messages name the functions of the FMI version they run in: a fixed parameter
set after initialisation is refused with "fmi3Reset and initialise again" in the FMI 3.0
FMU (the FMI 3.0 bridge tells the slave its version, cosim/shim/fmi3_bridge.c), also on
the new slave object fmi3Reset makes, and with "fmi2Reset" in the FMI 2.0 FMU."""
from __future__ import annotations

import pytest
from fmpy.fmi1 import FMICallException

from fmi3_driver import Fmu3Driver


@pytest.mark.parametrize("model, parameter", [("DCMotor", "R"), ("AFSMC", "b")])
def test_a_fixed_parameter_refused_in_fmi3_names_fmi3reset(model, parameter, fmu3_path):
    d = Fmu3Driver(fmu3_path(model), logging_on=True)
    try:
        for _ in range(2):           # the second time on the slave object fmi3Reset made
            d.initialize()
            with pytest.raises(FMICallException):
                d.set({parameter: 2.0})
            errors = [m for s, m in d.messages if s == "ERROR"]
            assert len(errors) == 1 and f"{model}: parameter {parameter} is fixed" in errors[0], d.messages
            assert "fmi3Reset and initialise again to change it" in errors[0]
            assert not [m for _, m in d.messages if "fmi2" in m], d.messages
            d.messages.clear()
            d.fmu.terminate()
            d.fmu.reset()
    finally:
        d.close()


def test_the_fmi2_fmu_still_names_fmi2reset(fmu_path, driver):
    d = driver(fmu_path("DCMotor"))
    d.initialize()
    with pytest.raises(FMICallException):
        d.set({"R": 2.0})
    assert any("fmi2Reset and initialise again" in m for s, m in d.messages if s == "ERROR"), d.messages
