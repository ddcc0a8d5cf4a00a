"""RampSignal FMU: y = offset + slope (clip(t, start, stop) - start), dy = slope on [start, stop).

State-free signal source (see :mod:`fmu_sources.servo.signal_fmu`); the same formula as the
master's ``kind = "ramp"`` source (cosim/signals.py; its ``stop = None`` is ``stop = 1e300``).
"""
from fmu_sources.servo.parameters import Parameter
from fmu_sources.servo.signal_fmu import SignalSlave
from fmu_sources.servo.signal_shapes import NO_STOP, ramp


class RampSignal(SignalSlave):
    """Ramp source (optionally ending at ``stop``)."""

    PARAMETERS = (
        Parameter("start", "s", 0.0, "time the ramp starts"),
        Parameter("slope", "1/s", 1.0, "slope, in the unit of the fed input per second"),
        Parameter("offset", "1", 0.0, "value before start, in the unit of the fed input"),
        Parameter("stop", "s", NO_STOP, "time the ramp stops (value then held); 1e300: never"),
    )
    EQUATIONS = ("y = offset + slope (min(max(t, start), stop) - start)",
                 "dy = slope for start <= t < stop, else 0; d2y = 0")
    DESCRIPTION = (
        "Ramp signal source: y = offset + slope (min(max(t, start), stop) - start), dy = slope on "
        "[start, stop), d2y = 0, computed from time at each communication point (no state): at the start "
        "time after initialisation, at t + h after doStep(t, h)."
    )

    def check_parameter_relations(self):
        if self.stop < self.start:
            return [f"parameter stop = {self.stop:g} s is before start = {self.start:g} s"]
        return []

    def shape(self, t, order):
        return ramp(t, self.start, self.slope, self.offset, self.stop, order)
