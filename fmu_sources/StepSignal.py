"""StepSignal FMU: y = before for t < step_time, after for t >= step_time (derivatives 0).

State-free signal source (see :mod:`fmu_sources.servo.signal_fmu`); the same formula as the
master's ``kind = "step"`` source (cosim/signals.py, whose field ``time`` is ``step_time``
here: ``time`` is a reserved attribute of the FMU class).
"""
from fmu_sources.servo.parameters import Parameter
from fmu_sources.servo.signal_fmu import SignalSlave
from fmu_sources.servo.signal_shapes import step


class StepSignal(SignalSlave):
    """Step source."""

    PARAMETERS = (
        Parameter("step_time", "s", 0.0, "time of the step"),
        Parameter("before", "1", 0.0, "value for t < step_time, in the unit of the fed input"),
        Parameter("after", "1", 1.0, "value for t >= step_time, in the unit of the fed input"),
    )
    EQUATIONS = ("y = before (t < step_time), after (t >= step_time)", "dy = d2y = 0 (no Dirac term at the edge)")
    DESCRIPTION = (
        "Step signal source: y = before for t < step_time and after for t >= step_time, dy = d2y = 0, computed "
        "from time at each communication point (no state): at the start time after initialisation, at t + h "
        "after doStep(t, h)."
    )

    def shape(self, t, order):
        return step(t, self.step_time, self.before, self.after, order)
