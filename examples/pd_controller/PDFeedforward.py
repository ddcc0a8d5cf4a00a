"""A user's own position controller for the servo: PD with model feedforward and a voltage limit.

Written as any pythonfmu slave (no servo-cosim code needed) and built with
``cosim build examples/pd_controller/PDFeedforward.py``. The control law is a plain
function, :func:`pd_feedforward`, that knows nothing of FMI; the class registers the
controller interface and calls it in ``do_step``.

Control law, sampled at the communication step (u computed from the inputs at t_k and held
over [t_k, t_k + h))::

    e     = theta_ref - theta                   [rad]
    de    = omega_ref - omega                   [rad/s]
    u_ff  = k_ff (alpha_ref + a omega_ref) / b  [V]   (inverse of domega/dt = -a omega + b u)
    u     = sat(u_ff + K_p e + K_d de, u_max)   [V]   (u_max = 0: no limit)
    s     = de + (K_p / K_d) e                  [rad/s] (reported for comparison with SMC)

Default gains: closed loop of the reduced model b / (s (s + a)) with both poles at
-omega_n = -60 rad/s: b K_p = omega_n^2 and a + b K_d = 2 omega_n, with the plant defaults'
a = 2.01 1/s and b = 2 rad/(V s^2). It estimates nothing: f_hat, T_friction_hat and
T_load_hat are 0.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

OMEGA_N = 60.0          # [rad/s] closed-loop poles of the reduced model (double pole)
A_NOMINAL = 2.01        # [1/s]
B_NOMINAL = 2.0         # [rad/(V s^2)]


def pd_feedforward(theta_ref, omega_ref, alpha_ref, theta, omega, K_p, K_d, a, b, k_ff, u_max):
    """(u [V], s [rad/s]) of the PD law with feedforward, saturated at u_max (0: none)."""
    e = theta_ref - theta
    de = omega_ref - omega
    u = k_ff * (alpha_ref + a * omega_ref) / b + K_p * e + K_d * de
    if u_max > 0.0:
        u = min(max(u, -u_max), u_max)
    return u, de + (K_p / K_d) * e


class PDFeedforward(Fmi2Slave):
    """PD position controller with model feedforward and a voltage limit u_max (a user's example)."""

    UNITS = {"theta_ref": "rad", "omega_ref": "rad/s", "alpha_ref": "rad/s2", "theta": "rad", "omega": "rad/s",
             "u": "V", "s": "rad/s", "f_hat": "rad/s2", "T_friction_hat": "N.m", "T_load_hat": "N.m",
             "K_p": "V/rad", "K_d": "V.s/rad", "a": "1/s", "b": "rad/(V.s2)", "k_ff": "1", "u_max": "V"}
    PARAMETERS = {"K_p": OMEGA_N ** 2 / B_NOMINAL, "K_d": (2 * OMEGA_N - A_NOMINAL) / B_NOMINAL,
                  "a": A_NOMINAL, "b": B_NOMINAL, "k_ff": 1.0, "u_max": 0.0}
    INPUTS = ("theta_ref", "omega_ref", "alpha_ref", "theta", "omega")
    OUTPUTS = ("u", "s", "f_hat", "T_friction_hat", "T_load_hat")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "PD position controller with model feedforward and a voltage limit (servo-cosim example)"
        for name, value in self.PARAMETERS.items():
            setattr(self, name, value)
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        for name in self.INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        for name in self.OUTPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))

    def exit_initialization_mode(self):
        if self.b == 0.0 or self.K_d == 0.0 or self.u_max < 0.0:
            raise ValueError(f"PDFeedforward: need b != 0, K_d != 0 and u_max >= 0 (b = {self.b}, "
                             f"K_d = {self.K_d}, u_max = {self.u_max})")

    def do_step(self, current_time, step_size):
        self.u, self.s = pd_feedforward(self.theta_ref, self.omega_ref, self.alpha_ref, self.theta, self.omega,
                                        self.K_p, self.K_d, self.a, self.b, self.k_ff, self.u_max)
        return True
