"""Base class of the signal-source FMUs (SineSignal, StepSignal, RampSignal, ConstantSignal,
TableSignal): outputs ``y``, ``dy`` and ``d2y`` computed exactly from time.

Contract (the same as the master's built-in sources, ``cosim/signals.py``):

* state-free: the outputs at communication point t depend on t and the parameters only;
* after ``fmi2ExitInitializationMode`` the outputs are at the start time given to
  ``fmi2SetupExperiment``; after ``fmi2DoStep(t, h)`` they are at ``t + h``;
* no inputs; every output is declared ``dependencies=""`` (time only).

Outputs are dimensionless (unit "1", "1/s", "1/s2"): a source feeds inputs of any unit
(rad, N.m, ...) and its amplitude/offset are given in the unit of the fed input.
"""
from __future__ import annotations

from .fmi_slave import InvalidValue, Port, ServoSlave

SIGNAL_OUTPUTS = (
    Port("y", "1", "signal value at the communication point (unit of the fed input)", depends_on=()),
    Port("dy", "1/s", "exact first time derivative of y (unit of the fed input per second)", depends_on=()),
    Port("d2y", "1/s2", "exact second time derivative of y (unit of the fed input per second squared)",
         depends_on=()),
)


class SignalSlave(ServoSlave):
    """A source FMU: subclasses implement :meth:`shape` (value or derivative at t)."""

    INPUTS = ()
    OUTPUTS = SIGNAL_OUTPUTS

    def shape(self, t: float, order: int) -> float:
        raise NotImplementedError

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def initialize_state(self):
        self.state = {}

    def update_outputs(self):
        self._outputs_at(self.time)

    def advance(self, t, h):
        self._outputs_at(t + h)

    def _outputs_at(self, t):
        try:
            self.out_values = [float(self.shape(t, 0)), float(self.shape(t, 1)), float(self.shape(t, 2))]
        except (ValueError, ArithmeticError) as exc:
            raise InvalidValue(f"{self.modelName}: {exc} at t = {t:.9g} s") from exc
