"""DCMotor FMU: armature-controlled DC motor with LuGre friction and a load torque.

Thin FMI wrapper around :mod:`fmu_sources.servo.plant_model`; see docs/design.md section 2.
"""
import math

from pythonfmu.default_experiment import DefaultExperiment

from fmu_sources.servo import plant_model
from fmu_sources.servo.fmi_slave import InvalidValue, Port, ServoSlave
from fmu_sources.servo.plant_model import (INITIAL_STATE_PARAMETERS, INTEGRATOR_PARAMETERS,
                                           PLANT_PARAMETERS, PlantParams, make_stepper,
                                           parameter_relations)


class DCMotor(ServoSlave):
    """DC servo motor, LuGre friction, external load torque (continuous, RK4 inside doStep)."""

    PARAMETERS = PLANT_PARAMETERS + INITIAL_STATE_PARAMETERS + INTEGRATOR_PARAMETERS
    INPUTS = (
        Port("u", "V", "armature voltage"),
        Port("T_load", "N.m", "external load torque (opposes positive motion when positive)"),
    )
    # Initialization Mode: the state is (theta0, omega0, i_a0 or the algebraic current, z0)
    OUTPUTS = (
        Port("theta", "rad", "shaft angle", depends_on=(),
             initial_depends_on=("theta0",), initial_constant=("theta0",)),
        Port("omega", "rad/s", "shaft angular velocity", depends_on=(),
             initial_depends_on=("omega0",), initial_constant=("omega0",)),
        Port("i_a", "A", "armature current (algebraic in u when L = 0)", depends_on=("u",),
             initial_depends_on=("u", "R", "L", "K_b", "omega0", "i_a0")),
        Port("T_friction", "N.m", "LuGre friction torque consistent with the state", depends_on=(),
             initial_depends_on=("omega0", "z0", "sigma0", "sigma1", "sigma2", "F_c", "F_s", "v_s")),
    )
    DESCRIPTION = (
        "Armature-controlled DC motor with LuGre dynamic friction and an external load torque: "
        "L di_a/dt = u - R i_a - K_b omega; J domega/dt = K_m i_a - beta omega - T_load - T_friction; "
        "dtheta/dt = omega; dz/dt = omega - sigma0 |omega| z / g(omega), g = F_c + (F_s - F_c) exp(-(omega/v_s)^2); "
        "T_friction = sigma0 z + sigma1 dz/dt + sigma2 omega. L = 0 selects the reduced model. "
        "Integrated inside doStep with internal steps of at most max_substep: exponential RK4 (ETDRK4, the "
        "electrical pole exact; integrator = 1, default) or classical RK4 (integrator = 0)."
    )
    DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    def check_parameter_relations(self):
        return parameter_relations(PlantParams.from_mapping(self.parameter_values()))

    def initialize_state(self):
        values = self.parameter_values()
        self.params = PlantParams.from_mapping(values)
        self._step = make_stepper(self.params, values["max_substep"], int(values["integrator"]))
        self.inputs_feed_outputs = self.params.L == 0.0   # i_a is algebraic in u only when L = 0
        ia0 = values["i_a0"] if self.params.L > 0.0 else 0.0
        self.state = {"x": (values["theta0"], values["omega0"], ia0, values["z0"])}

    def update_outputs(self):
        self.out_values = list(self._step.outputs(self.state["x"], self.in_values[0]))

    def advance(self, t, h):
        u, T_load = self.in_values
        x = self._step(self.state["x"], u, T_load, h)
        isfinite = math.isfinite
        if not (isfinite(x[0]) and isfinite(x[1]) and isfinite(x[2]) and isfinite(x[3])):
            raise InvalidValue(f"DCMotor: state became non-finite during the step from t = {t:.9g} s "
                               f"(theta, omega, i_a, z = {x})")
        self.state["x"] = x
        self.update_outputs()

    def fast_path_model(self):
        # plant_model.fast_outputs/fast_advance: the stepper's arithmetic on the state (theta, omega, i_a, z)
        return plant_model, self._step, list(self.state["x"])

    def fast_path_restore(self, state, sampled):
        self.state["x"] = tuple(state)
