"""Sensor FMU: encoder quantisation of theta, white noise on omega, one-sample delay.

Thin FMI wrapper around :mod:`fmu_sources.servo.sensor_model`; inserted between the
plant and the controller (``plant.theta -> sensor.theta_in``, ``sensor.theta ->
controller.theta``, the same for omega) in the robustness scenarios.
"""
from fmu_sources.servo import sensor_model
from fmu_sources.servo.fmi_slave import Port, ServoSlave
from fmu_sources.servo.parameters import Parameter


class Sensor(ServoSlave):
    """Sampled sensor: samples its inputs at t, outputs the measurement of t (or of t - h)."""

    PARAMETERS = (
        Parameter("counts_per_rev", "1", 0.0, "encoder resolution: theta is rounded to a multiple of "
                  "2 pi / counts_per_rev (0 = no quantisation; integer)", low=0.0, high=2.0 ** 40, integer=True),
        Parameter("noise_std", "rad/s", 0.0, "standard deviation of the white Gaussian noise added to omega "
                  "(0 = none)", low=0.0),
        Parameter("seed", "1", 1.0, "seed of the noise (integer; the same seed gives the same noise)",
                  low=0.0, high=2.0 ** 53, integer=True),
        Parameter("delay_samples", "1", 0.0, "measurement delay in samples: 0 or 1 (outputs at t are the "
                  "measurement of t - h)", low=0.0, high=1.0, integer=True),
    )
    INPUTS = (
        Port("theta_in", "rad", "true shaft angle (from the plant)"),
        Port("omega_in", "rad/s", "true shaft angular velocity (from the plant)"),
    )
    OUTPUTS = (
        # Initialization Mode: the measurement of the first sample (no earlier one to delay)
        Port("theta", "rad", "measured shaft angle (quantised, delayed)", depends_on=("theta_in",),
             initial_depends_on=("theta_in", "counts_per_rev")),
        Port("omega", "rad/s", "measured shaft angular velocity (noisy, delayed)", depends_on=("omega_in",),
             initial_depends_on=("omega_in", "noise_std", "seed"), initial_constant=("omega_in",)),
    )
    EQUATIONS = (
        "theta_m(t_k) = q round(theta_in(t_k) / q), q = 2 pi / counts_per_rev (counts_per_rev = 0: theta_in)",
        "omega_m(t_k) = omega_in(t_k) + noise_std n_k, n_k standard normal, a pure function of (seed, k)",
        "outputs at t_k: (theta_m, omega_m)(t_k) if delay_samples = 0, else (theta_m, omega_m)(t_{k-1})",
    )
    DESCRIPTION = (
        "Position and velocity sensor of a servo loop: encoder quantisation of the angle (counts_per_rev), "
        "white Gaussian noise on the velocity (noise_std, deterministic for a given seed: sample k of the "
        "noise is a hash of (seed, k), so the generator state is the sample counter, saved with the FMU "
        "state) and an optional one-sample measurement delay. Sampled: the inputs are sampled at the start "
        "of each step; with delay_samples = 0 the outputs follow the inputs directly."
    )

    def _settings(self):
        return (float(self.counts_per_rev), float(self.noise_std), int(self.seed))

    def initialize_state(self):
        self.state = sensor_model.initial_state()

    def update_outputs(self):
        self.out_values = list(sensor_model.output(self.state, *self.in_values, *self._settings(),
                                                   int(self.delay_samples)))

    def advance(self, t, h):
        self.state = sensor_model.advance(self.state, self.theta_in, self.omega_in, *self._settings())
