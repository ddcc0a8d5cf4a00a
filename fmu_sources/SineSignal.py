"""SineSignal FMU: y = offset + amplitude sin(2 pi frequency t + phase), with exact dy, d2y.

State-free signal source (see :mod:`fmu_sources.servo.signal_fmu`); the same formula as the
master's ``kind = "sine"`` source (cosim/signals.py).
"""
from fmu_sources.servo.parameters import Parameter
from fmu_sources.servo.signal_fmu import SignalSlave
from fmu_sources.servo.signal_shapes import sine


class SineSignal(SignalSlave):
    """Sinusoidal source with exact first and second derivatives."""

    PARAMETERS = (
        Parameter("amplitude", "1", 1.0, "amplitude A, in the unit of the fed input (e.g. rad, N.m)"),
        Parameter("frequency", "Hz", 1.0, "frequency f", low=0.0),
        Parameter("phase", "rad", 0.0, "phase at t = 0"),
        Parameter("offset", "1", 0.0, "offset, in the unit of the fed input"),
    )
    EQUATIONS = (
        "y = offset + A sin(2 pi f t + phase)",
        "dy = A (2 pi f) cos(2 pi f t + phase)",
        "d2y = -A (2 pi f)^2 sin(2 pi f t + phase)",
    )
    DESCRIPTION = (
        "Sine signal source y = offset + amplitude sin(2 pi frequency t + phase) with its exact first (dy) and "
        "second (d2y) time derivatives, computed from time at each communication point (no state): at the start "
        "time after initialisation, at t + h after doStep(t, h)."
    )

    def shape(self, t, order):
        return sine(t, self.amplitude, self.frequency, self.phase, self.offset, order)
