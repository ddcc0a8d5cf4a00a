"""Controller benchmark: a seeded scenario suite (:mod:`cosim.bench.suite`) and the
``cosim bench`` scorecard that runs any controller FMU with the shared controller
interface (inputs theta_ref, omega_ref, alpha_ref, theta, omega; outputs u, s, f_hat,
T_friction_hat, T_load_hat) through it."""
