"""A user's own plant for the servo: a DC motor driving a load through a flexible shaft.

Written as any pythonfmu slave, with the physics in the module beside it
(``two_inertia.py``), and built with::

    cosim build examples/two_inertia_plant/TwoInertiaDrive.py --file examples/two_inertia_plant/two_inertia.py

It has the plant interface of the paper system: inputs ``u`` [V] and ``T_load`` [N.m],
outputs ``theta`` and ``omega`` (the load side, what the controller positions), ``i_a`` and
``T_friction`` (the load-side friction, for the friction estimate measure). The outputs are
the state at the communication point: none depends directly on an input
(``DEPENDENCIES``), so the master steps the controller first, as with the built-in plant.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

import two_inertia


class TwoInertiaDrive(Fmi2Slave):
    """Two-inertia drive with a flexible shaft and load-side friction (a user's example)."""

    INPUTS = {"u": "V", "T_load": "N.m"}
    OUTPUTS = {"theta": "rad", "omega": "rad/s", "i_a": "A", "T_friction": "N.m"}
    UNITS = {**INPUTS, **OUTPUTS, **{name: unit for name, (_, unit, _) in two_inertia.PARAMETERS.items()}}
    DEPENDENCIES = {name: () for name in OUTPUTS}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "Two-inertia drive with a flexible shaft (servo-cosim example)"
        for name, (default, _, text) in two_inertia.PARAMETERS.items():
            setattr(self, name, default)
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=text))
        for name in self.INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        for name in self.OUTPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.x = [0.0] * 5

    def _parameters(self) -> dict:
        return {name: float(getattr(self, name)) for name in two_inertia.PARAMETERS}

    def _outputs(self):
        p = self._parameters()
        self.theta, self.omega, self.i_a = self.x[2], self.x[3], self.x[4]
        self.T_friction = two_inertia.friction(self.x[3], p)

    def exit_initialization_mode(self):
        p = self._parameters()
        bad = [n for n, v in p.items() if not v > 0 and n not in ("beta_m", "d_s", "sigma2", "F_c")]
        if bad:
            raise ValueError(f"TwoInertiaDrive: parameters must be > 0: {', '.join(bad)}")
        self.x = [0.0] * 5
        self._outputs()

    def do_step(self, current_time, step_size):
        self.x = two_inertia.step(self.x, self.u, self.T_load, step_size, self._parameters())
        self._outputs()
        return True
