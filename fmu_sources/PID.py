"""PID FMU: PID position controller with derivative filter, anti-windup and model feedforward.

Thin FMI wrapper around :func:`fmu_sources.servo.control_laws.pid_evaluate` /
:func:`~fmu_sources.servo.control_laws.pid_advance`.
"""
from fmu_sources.servo.control_laws import pid_advance, pid_evaluate, pid_initial_state
from fmu_sources.servo.controller_parameters import (CONTROLLER_INPUTS, PID_N, PID_OMEGA_0,
                                                     PID_PARAMETERS, controller_outputs, pid_config,
                                                     relation_problems)
from fmu_sources.servo.fmi_slave import InvalidValue, ServoSlave

OUTPUT_NAMES = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")


class PID(ServoSlave):
    """PID position controller, sampled: u computed at t and held over [t, t+h)."""

    PARAMETERS = PID_PARAMETERS
    INPUTS = CONTROLLER_INPUTS
    OUTPUTS = controller_outputs(estimates=False, s_text="s = de + (K_p/K_der) e, for comparison only")
    EQUATIONS = (
        "e_p = theta_ref - theta, de_p = omega_ref - omega",
        "D = (T_f D_prev + h K_der de_p) / (T_f + h)   (low-pass filtered derivative action)",
        "u = sat_u_max(k_ff (alpha_ref + a omega_ref)/b + K_p e_p + I + D)",
        "I(t+h) = I + h K_i e_p + (h/T_t) (u - u_unsat)   (back-calculation anti-windup)",
    )
    DESCRIPTION = (
        "PID position controller of a DC motor. Proportional and integral action on the position error, "
        "derivative action on the measured velocity error low-pass filtered with time constant T_f, "
        "back-calculation anti-windup (time constant T_t) against the voltage limit u_max (0 = no limit), "
        "and a documented model-based reference feedforward k_ff (alpha_ref + a omega_ref)/b (k_ff = 0 "
        f"turns it off). Default tuning: pole placement of the reduced model b/(s(s+a)), triple closed-loop "
        f"pole at -{PID_OMEGA_0:g} rad/s, derivative filter at {PID_N:g} omega_0, T_t = sqrt(T_i T_d); "
        "margins in docs/controller_design.md. The estimate outputs are always 0."
    )

    def check_parameter_relations(self):
        return relation_problems(self.parameter_values())

    def initialize_state(self):
        self.config = pid_config(self.parameter_values())
        self.state = {"law": pid_initial_state(), "held": {}}

    def update_outputs(self):
        try:
            sample = pid_evaluate(self.config, self.state["law"], *self.in_values)
        except FloatingPointError as exc:
            raise InvalidValue(f"PID: {exc} at t = {self.time:.9g} s") from exc
        self.state["held"] = sample
        self.out_values = [sample[name] for name in OUTPUT_NAMES]

    def advance(self, t, h):
        self.state["law"] = pid_advance(self.config, self.state["law"], self.state["held"], h)
