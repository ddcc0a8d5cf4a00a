"""Co-simulation converges to the monolithic closed loop at the order zero-order hold implies.

The real DCMotor FMU in closed loop with a PD controller FMU (a test fixture), run by
the master with Gauss-Seidel, against the same equations integrated as one ODE with the
controller acting continuously (scipy, tight tolerance). Sample-and-hold of u and of the
load makes the co-simulation error O(h): halving the step halves the error.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.master import run_system
from cosim.recorder import read_columns
from cosim.system_files import load_builtin_system
from fixtures.build_test_fmus import build_fmus
from plant_reference import DEFAULTS, rhs

KP, KD = 400.0, 40.0
STOP = 2.0


def monolithic(t_eval):
    def f(t, x):
        th_ref = 0.05 * math.sin(2 * math.pi * t)
        om_ref = 0.05 * 2 * math.pi * math.cos(2 * math.pi * t)
        al_ref = -0.05 * (2 * math.pi) ** 2 * math.sin(2 * math.pi * t)
        u = al_ref - KP * (x[0] - th_ref) - KD * (x[1] - om_ref)
        return rhs(x, u, 10.0 * math.sin(2 * math.pi * t), DEFAULTS)
    sol = solve_ivp(f, (0.0, STOP), [0.0, 0.0, 0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-12,
                    t_eval=t_eval, max_step=1e-3)
    assert sol.success
    return sol.y[0]


@pytest.fixture(scope="module")
def pd_controller():
    return build_fmus()["fakectrl"]


def test_cosimulation_converges_at_first_order(tmp_path, fmu_path, pd_controller):
    errors = []
    steps = [4e-3, 2e-3, 1e-3]
    for h in steps:
        s = load_builtin_system("paper")
        s.instances["plant"].fmu = str(fmu_path("DCMotor"))
        s.instances["controller"].fmu = str(pd_controller)
        s.stop_time, s.step = STOP, h
        out = tmp_path / f"h{h:g}"
        run_system(s, out, figures=False)
        c = read_columns(out / "results.csv", ["time", "plant.theta"])
        ref = monolithic(c["time"])
        errors.append(np.max(np.abs(c["plant.theta"] - ref)))
    ratios = [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]
    assert all(1.7 < r < 2.3 for r in ratios), (errors, ratios)
    assert errors[-1] < 1e-3
