"""SMC FMU: classical sliding-mode position controller, the AFSMC law with f_hat = 0.

Thin FMI wrapper around :mod:`fmu_sources.servo.control_laws`; see docs/design.md section 3.
"""
from fmu_sources.servo.control_laws import afsmc_advance, afsmc_evaluate, afsmc_initial_state
from fmu_sources.servo.controller_parameters import (CONTROLLER_INPUTS, F_BOUND_MEASURED, SMC_MARGIN,
                                                     SMC_PARAMETERS, afsmc_config, controller_outputs,
                                                     relation_problems)
from fmu_sources.servo.fmi_slave import InvalidValue, ServoSlave

OUTPUT_NAMES = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")


class SMC(ServoSlave):
    """Classical sliding-mode controller, sampled: u computed at t and held over [t, t+h)."""

    PARAMETERS = SMC_PARAMETERS
    INPUTS = CONTROLLER_INPUTS
    OUTPUTS = controller_outputs(estimates=False)
    EQUATIONS = (
        "e = theta - theta_ref, de = omega - omega_ref, s = de + lambda e, alpha_r = alpha_ref - lambda de",
        "u = sat_u_max((a omega + alpha_r - K_d s - w sw(s)) / b), sw = sgn (phi = 0) or sat(s/phi)",
    )
    DESCRIPTION = (
        "Classical sliding-mode position controller of a DC motor: the AFSMC law (docs/design.md section 3) "
        "without fuzzy compensation (f_hat = 0), u = (a omega + alpha_r - K_d s - w sgn(s)) / b. The switching "
        f"gain w must dominate |f| = |c T_load + d T_friction|; its default is at least {SMC_MARGIN:g} times the "
        f"bound {F_BOUND_MEASURED:g} rad/s2 measured on the paper scenario. A sampled sgn chatters at the "
        "sample rate, so the control's total variation grows with w. Options: boundary layer phi (0 = off), "
        "voltage limit u_max (0 = off). The estimate outputs are always 0."
    )

    def check_parameter_relations(self):
        return relation_problems(self.parameter_values())

    def initialize_state(self):
        self.config = afsmc_config(self.parameter_values(), adaptive=False)
        self.state = {"law": afsmc_initial_state(self.config), "held": {}}

    def update_outputs(self):
        try:
            sample = afsmc_evaluate(self.config, self.state["law"], *self.in_values)
        except FloatingPointError as exc:
            raise InvalidValue(f"SMC: {exc} at t = {self.time:.9g} s") from exc
        self.state["held"] = sample
        self.out_values = [sample[name] for name in OUTPUT_NAMES]

    def advance(self, t, h):
        self.state["law"] = afsmc_advance(self.config, self.state["law"], self.state["held"], h)
