"""TableSignal FMU: a tabulated signal, linear interpolation or zero-order hold.

State-free signal source (see :mod:`fmu_sources.servo.signal_fmu`); the same formulas as
the master's ``kind = "table"`` source (cosim/signals.py). The points are the String
parameter ``table`` ("t0 y0; t1 y1; ..."): FMI 2.0 has no array variables.
"""
from pythonfmu import Fmi2Causality, Fmi2Variability, String

from fmu_sources.servo.parameters import Parameter
from fmu_sources.servo.signal_fmu import SignalSlave
from fmu_sources.servo.signal_shapes import parse_table, table


class TableSignal(SignalSlave):
    """Tabulated source: the points come from the String parameter ``table``."""

    PARAMETERS = (
        Parameter("hold", "1", 0.0, "interpolation: 0 linear (held outside the table), 1 zero-order hold",
                  low=0.0, high=1.0),
    )
    EQUATIONS = (
        "linear: y = linear interpolation of the points, held outside; dy = slope of the segment, 0 outside",
        "hold: y = y_i for t_i <= t < t_(i+1), y_0 before the table; dy = 0",
        "d2y = 0",
    )
    DESCRIPTION = (
        "Table signal source: points (t_i, y_i) from the String parameter table = \"t0 y0; t1 y1; ...\" "
        "(times strictly increasing); linear interpolation (hold = 0, dy = slope of the segment) or zero-order "
        "hold (hold = 1), computed from time at each communication point (no state)."
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.table = "0 0"
        self.register_variable(String("table", causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.fixed,
                                      description="points 't0 y0; t1 y1; ...', times strictly increasing"))
        self.guid = self._interface_guid()
        self._check_model_description_guid()

    def check_parameter_relations(self):
        problems = []
        if self.hold not in (0.0, 1.0):
            problems.append(f"parameter hold = {self.hold:g} must be 0 (linear) or 1 (zero-order hold)")
        try:
            parse_table(str(self.table))
        except ValueError as exc:
            problems.append(f"parameter table: {exc}")
        return problems

    def initialize_state(self):
        times, values = parse_table(str(self.table))
        self.state = {"times": times, "values": values}

    def shape(self, t, order):
        return table(t, self.state["times"], self.state["values"], self.hold == 1.0, order)
