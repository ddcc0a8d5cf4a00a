"""The plant FMU, run through fmpy, against an independent tight-tolerance reference.

Piecewise-constant voltage and load over 10 s: sliding both ways, velocity reversals,
sticking under a motor torque and under a load below breakaway, and a long rest. At
communication steps of 0.1, 1 and 10 ms the FMU's position stays within 1e-6 rad and
its velocity within 1e-5 rad/s of the reference (issue 2).
"""
import numpy as np
import pytest

from plant_reference import simulate

# (duration [s], u [V], T_load [N.m]); the motor torque at rest is K_m u / R = 2 u.
SEGMENTS = [
    (1.0, 3.0, 0.0),    # accelerate and slide forwards
    (1.0, -3.0, 0.0),   # velocity reversal, slide backwards
    (1.0, 0.8, 0.0),    # 1.6 N.m < F_s: decelerate to rest and stick
    (1.0, 0.0, 1.5),    # load below breakaway: stays stuck (presliding only)
    (1.0, 2.0, -1.0),   # breakaway forwards, motor and load together
    (2.0, 0.0, 0.0),    # long rest
    (1.0, -2.5, 0.5),   # slide backwards
    (1.0, 1.2, 1.0),    # opposing load: reversal, then sticking
    (1.0, -1.5, 0.0),   # slow backwards sliding near the Stribeck region
]
FINE = 1e-4


@pytest.fixture(scope="module")
def reference():
    return simulate(SEGMENTS, FINE)


def run_fmu(driver, path, h, parameters=None):
    plant = driver(path)
    plant.initialize(parameters)
    thetas, omegas = [0.0], [0.0]
    k = 0
    for duration, u, T_load in SEGMENTS:
        plant.set({"u": u, "T_load": T_load})
        for _ in range(int(round(duration / h))):
            plant.step(k * h, h)
            k += 1
            theta, omega = plant.get(["theta", "omega"])
            thetas.append(theta)
            omegas.append(omega)
    return np.asarray(thetas), np.asarray(omegas)


@pytest.mark.parametrize("h", [1e-4, 1e-3, 1e-2])
def test_plant_matches_reference_at_any_step(driver, fmu_path, reference, h):
    t_ref, theta_ref, omega_ref = reference
    stride = int(round(h / FINE))
    theta, omega = run_fmu(driver, fmu_path("DCMotor"), h)
    assert len(theta) == len(t_ref[::stride])
    # The profile really has reversals and rests: the test is not trivially easy.
    assert np.ptp(omega_ref) > 1.0 and np.sum(np.diff(np.sign(omega_ref[np.abs(omega_ref) > 1e-3])) != 0) >= 3
    assert np.max(np.abs(theta - theta_ref[::stride])) <= 1e-6
    assert np.max(np.abs(omega - omega_ref[::stride])) <= 1e-5


def test_reduced_model_matches_reference(driver, fmu_path):
    h = 1e-3
    t_ref, theta_ref, omega_ref = simulate(SEGMENTS, h, P={"L": 0.0})
    theta, omega = run_fmu(driver, fmu_path("DCMotor"), h, parameters={"L": 0.0})
    assert np.max(np.abs(theta - theta_ref)) <= 1e-6
    assert np.max(np.abs(omega - omega_ref)) <= 1e-5


def test_true_stribeck_curve_matches_reference(driver, fmu_path):
    """F_s above F_c (a real Stribeck peak) and stiffer bristles, at a 10 ms step."""
    h = 1e-2
    P = {"F_s": 3.5, "F_c": 2.0, "sigma0": 1000.0, "v_s": 0.05}
    t_ref, theta_ref, omega_ref = simulate(SEGMENTS, h, P=P)
    theta, omega = run_fmu(driver, fmu_path("DCMotor"), h, parameters=P)
    assert np.max(np.abs(theta - theta_ref)) <= 1e-6
    assert np.max(np.abs(omega - omega_ref)) <= 1e-5
