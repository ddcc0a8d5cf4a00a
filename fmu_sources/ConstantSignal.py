"""ConstantSignal FMU: y = value, dy = d2y = 0.

State-free signal source (see :mod:`fmu_sources.servo.signal_fmu`); the same as the
master's ``kind = "constant"`` source (cosim/signals.py).
"""
from fmu_sources.servo.parameters import Parameter
from fmu_sources.servo.signal_fmu import SignalSlave
from fmu_sources.servo.signal_shapes import constant


class ConstantSignal(SignalSlave):
    """Constant source."""

    PARAMETERS = (Parameter("value", "1", 0.0, "the constant, in the unit of the fed input"),)
    EQUATIONS = ("y = value", "dy = d2y = 0")
    DESCRIPTION = "Constant signal source: y = value, dy = d2y = 0 (no state)."

    def shape(self, t, order):
        return constant(t, self.value, order)
