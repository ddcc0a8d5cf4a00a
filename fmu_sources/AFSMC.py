"""AFSMC FMU: the paper's adaptive fuzzy sliding-mode position controller (docs/design.md section 3).

Thin FMI wrapper around :mod:`fmu_sources.servo.control_laws` (``afsmc_evaluate`` /
``afsmc_advance``, run through their exact specialisations: the stateful
:class:`~fmu_sources.servo.afsmc_identified.IdentifiedKernel` for the default law, else
:class:`~fmu_sources.servo.afsmc_fast.AfsmcKernel`); parameters and ports from
:mod:`fmu_sources.servo.controller_parameters`. Either way the FMU state (``state``) is the
reference's state and held sample.
"""
from fmu_sources.servo import afsmc_identified
from fmu_sources.servo.afsmc_fast import AfsmcKernel
from fmu_sources.servo.afsmc_identified import IdentifiedKernel, applies
from fmu_sources.servo.control_laws import afsmc_initial_state
from fmu_sources.servo.controller_parameters import (AFSMC_PARAMETERS, CONTROLLER_INPUTS,
                                                     afsmc_config, controller_outputs,
                                                     relation_problems)
from fmu_sources.servo.fmi_slave import InvalidValue, ServoSlave

OUTPUT_NAMES = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")


class AFSMC(ServoSlave):
    """Adaptive fuzzy sliding-mode controller, sampled: u computed at t and held over [t, t+h)."""

    PARAMETERS = AFSMC_PARAMETERS
    INPUTS = CONTROLLER_INPUTS
    OUTPUTS = controller_outputs(estimates=True)
    EQUATIONS = (
        "e = theta - theta_ref, de = omega - omega_ref, s = de + lambda e, alpha_r = alpha_ref - lambda de",
        "u = sat_u_max((a omega + f_hat + alpha_r - K_d s - w sw(s)) / b), sw = sat(s/phi) (default phi = 4/3 w h), "
        "sgn for phi = 0",
        "f_hat = f_F + f_L, f_L = theta_L^T xi_L(q)  (normalised Gaussian memberships, eq. 1-4; xi_L(theta) with "
        "load_input = 0)",
        "estimator = 1: f_F = c_c zeta + c_s |omega| zeta + c_v omega (LuGre with zeta = sigma0 z / g), coefficients "
        "with k_theta theta (a load in phase with the position) by one least squares on the residual "
        "y = G(b u - a omega - domega/dt) in two bands (3 high-pass stages of tau_id; one of tau_low), each weighted "
        "by its residual variance over T_noise, memory T_id, LuGre's signs projected, only while |s| < s_gate",
        "estimator = 0: f_F = theta_F^T xi_F(omega, zeta), theta_F(t+h) = theta_F - (h friction_rate/eta) s xi_F,odd "
        "(the paper's law)",
        "zeta: bristle state, dzeta/dtheta = (1 - sgn(dtheta) zeta)/z_c, driven by the measured displacement",
        "q: load observer, tau_obs dq1/dt + q1 = b u - a omega - f_F - domega/dt, tau_obs dq/dt + q = q1 "
        "(obs_order = 2; q = q1 for 1), poles exact per sample",
        "theta_L(t+h) = theta_L - (h load_rate/eta) s xi_L; theta_L(0) = the q centres (identity map)",
        "T_friction_hat = f_F / d,  T_load_hat = f_L / d  (c = d = 1/J)",
    )
    DESCRIPTION = (
        "Adaptive fuzzy sliding-mode position controller of a DC motor (paper eq. 12-21, 28 as corrected in "
        "docs/design.md): sliding surface s = de + lambda e, equivalent control from the reduced model (a, b), "
        "compensation f_hat of the lumped term c T_load + d T_friction, reaching term K_d s + w sgn(s). The "
        "compensation is split into a friction part and a load part, each reported in N.m. Friction part "
        "(estimator = 1, default): the LuGre law written with an internal bristle state zeta in [-1, 1] driven by "
        "the measured shaft displacement, f_F = c_c zeta + c_s |omega| zeta + c_v omega, its coefficients "
        "identified online from the residual of the reduced model by least squares in two bands (the friction's "
        "reversals above about 10 Hz, where a load of a few Hz has no content; the viscous term against the "
        "reference velocity), with projection and an adaptation gate on |s|, so that the split converges and "
        "stays converged; estimator = 0 gives the fuzzy friction rules of (omega, zeta) adapted by the paper's "
        "law dtheta/dt = -(1/eta_F) s xi alone. Load part: a fuzzy system of q, the output of an observer (two "
        "first-order stages) of the reduced model's residual after the friction part, whose consequents start "
        "at the identity map, so that it follows a load of any shape in time (load_input = 0 selects load rules "
        "on theta, exact only where the load is a function of position); measured in docs/controller_design.md. "
        "Sampled-data: inputs sampled at t, u held over [t, t+h), every filter's pole exact for the step. The "
        "reaching term's sgn(s) is realised as sat(s/phi) with phi = 2e-3 rad/s = 4/3 w h: outside the layer it "
        "is sgn(s); inside, where the sampled sgn could only flip u every sample, it takes s to a quarter every "
        "sample (phi = 0 gives the paper's sgn). Options (off by default): sigma-modification and projection "
        "theta_max of the fuzzy rules, voltage limit u_max with adaptation anti-windup (the gradient step is "
        "dropped while u is saturated and the step would push further into saturation)."
    )

    def check_parameter_relations(self):
        values = self.parameter_values()
        problems = relation_problems(values)
        rules = int(values["n_omega"]) * int(values["n_zeta"])
        if rules > 225:
            problems.append(f"n_omega * n_zeta = {rules} friction rules exceeds 225")
        return problems

    fast = None      # the IdentifiedKernel, which then holds the state itself

    @property
    def state(self):
        if self.fast is None:
            return self._state
        return {"law": self.fast.dump(), "held": self.fast.dump_sample() if self._held else {}}

    @state.setter
    def state(self, value):
        self._state = value
        if self.fast is not None:
            self.fast.load(value["law"])
            self.fast.load_sample(value["held"])
            self._held = bool(value["held"])

    def initialize_state(self):
        self.config = afsmc_config(self.parameter_values())
        self.fast = IdentifiedKernel(self.config) if applies(self.config) else None
        # afsmc_evaluate/afsmc_advance, exactly, faster, where the stateful kernel does not apply
        self.kernel = AfsmcKernel(self.config) if self.fast is None else None
        self._held = False
        self.state = {"law": afsmc_initial_state(self.config), "held": {}}

    def update_outputs(self):
        try:
            if self.fast is not None:
                self.out_values = list(self.fast.evaluate(*self.in_values))
                self._held = True
                return
            sample = self.kernel.evaluate(self._state["law"], *self.in_values)
        except FloatingPointError as exc:
            raise InvalidValue(f"AFSMC: {exc} at t = {self.time:.9g} s") from exc
        self._state["held"] = sample
        self.out_values = [sample[name] for name in OUTPUT_NAMES]

    def advance(self, t, h):
        if self.fast is not None:
            self.fast.advance(h)
            return
        self._state["law"] = self.kernel.advance(self._state["law"], self._state["held"], h)

    def fast_path_model(self):
        # afsmc_identified.fast_outputs/fast_advance: the kernel holds the whole state
        return None if self.fast is None else (afsmc_identified, self.fast, [])

    def fast_path_restore(self, state, sampled):
        if sampled:
            self._held = True
