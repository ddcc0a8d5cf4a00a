"""The message of a step that would need more than MAX_SUBSTEPS internal steps
(plant_model.substep_limit_error), in-process and word for word: which rate it names for
each parameter set, and the diverged-state message. tests/test_bounded_runs.py checks that
the steppers raise it (that takes 1e5 internal steps per case)."""
from __future__ import annotations

import math

from fmu_sources.servo.plant_model import (MAX_SUBSTEPS, PlantParams, SubstepLimitError, make_stepper,
                                          substep_limit_error)

TAIL = "; the plant is too stiff for this parameter set (use physically meaningful values or a shorter communication step)"


def message(p, omega, h=1e-3, max_substep=1.0, exact=False):
    err = substep_limit_error(p, omega, h, max_substep, exact)
    assert type(err) is SubstepLimitError
    return str(err)


def head(h, rate):
    return f"a communication step of {h} s needs more than {MAX_SUBSTEPS} internal steps: the fastest local rate, {rate} 1/s, comes from "


def test_the_fastest_rate_is_named_with_its_parameters():
    p = PlantParams()
    assert MAX_SUBSTEPS == 100_000
    # R/L = 5000 1/s beats the bristle rate 260/2.3 (1 + 2.5) |omega| = 1187 1/s at omega = 3
    assert message(p, 3.0) == head("0.001", "5e+03") + \
        "the electrical pole R/L with L = 0.0001 H (integrator 1 integrates it exactly)" + TAIL
    # at omega = -20 the bristle rate, 7913 1/s, is the fastest
    assert message(p, -20.0, h=0.02) == head("0.02", "7.91e+03") + (
        "the bristle dynamics, rate sigma0 |omega| / min(F_c, F_s) (1 + sigma1/J) at omega = -20 rad/s with "
        "sigma0 = 260 N.m/rad, sigma1 = 2.5 N.m.s/rad, F_c = 2.5 N.m, F_s = 2.3 N.m, J = 1 kg.m2") + TAIL
    # current integrated exactly: no electrical pole; at rest the presliding oscillation sqrt(260) = 16.1 1/s
    assert message(p, 0.0, exact=True) == head("0.001", "16.1") + \
        "the presliding oscillation sqrt(sigma0/J) with sigma0 = 260 N.m/rad, J = 1 kg.m2" + TAIL
    # the reduced model (L = 0) the same; with a soft contact the damping (0.01 + 2.5 + 2.5 + 1/0.5)/2 = 3.5 wins
    soft = PlantParams(L=0.0, sigma0=1.0, J=2.0)
    assert message(soft, 0.0) == head("0.001", "3.5") + \
        "the damping (beta + sigma1 + sigma2 + K_m K_b/R)/J with J = 2 kg.m2" + TAIL
    # the explicit current: no back-emf term in the damping (0.01 + 5) / 0.5 = 10 > R/L = 0.5/0.1 = 5
    slow = PlantParams(L=0.1, sigma0=1.0, J=0.5)
    assert message(slow, 0.0) == head("0.001", "10") + "the damping (beta + sigma1 + sigma2)/J with J = 0.5 kg.m2" + TAIL
    # the bristle gain uses min(F_c, F_s): F_c smaller here, 260 / 1 * 3.5 * 10 = 9100
    assert message(PlantParams(F_c=1.0), 10.0).startswith(head("0.001", "9.1e+03") + "the bristle dynamics")


def test_max_substep_is_named_when_it_binds_first():
    p = PlantParams()
    # 0.5 / 5000 = 1e-4 s >= max_substep = 1e-5 s: the step count comes from max_substep
    assert message(p, 3.0, max_substep=1e-5) == head("0.001", "1e+05") + "max_substep = 1e-05 s" + TAIL
    assert message(p, 3.0, max_substep=1e-4) == head("0.001", "1e+04") + "max_substep = 0.0001 s" + TAIL
    assert "electrical pole" in message(p, 3.0, max_substep=1.01e-4)
    # no rate at all (no damping, no contact stiffness, reduced model): max_substep
    still = PlantParams(L=0.0, K_m=0.0, beta=0.0, sigma0=0.0, sigma1=0.0, sigma2=0.0)
    assert message(still, 0.0, max_substep=0.5) == head("0.001", "2") + "max_substep = 0.5 s" + TAIL
    # a rate that is NaN counts as the fastest, and is not > 0: max_substep
    assert message(PlantParams(beta=math.nan), 0.0, max_substep=0.25).endswith("max_substep = 0.25 s" + TAIL)
    # an infinite rate is the fastest and is named
    assert message(PlantParams(L=1e-320), 0.0) == head("0.001", "inf") + \
        "the electrical pole R/L with L = 1e-320 H (integrator 1 integrates it exactly)" + TAIL


def test_a_diverged_state_names_every_parameter():
    p = PlantParams(K_m=1e308)
    for omega in (math.nan, math.inf, -math.inf):
        assert message(p, omega, h=0.5) == (
            f"the state diverged inside a communication step of 0.5 s (omega = {omega!r} rad/s): the parameter "
            "set is not physically meaningful (R = 0.5, L = 0.0001, K_m = 1e+308, K_b = 1, J = 1, beta = 0.01, "
            "sigma0 = 260, sigma1 = 2.5, sigma2 = 2.5, F_c = 2.5, F_s = 2.3, v_s = 0.01)")


def test_rates_with_other_units_of_the_parameters():
    # the back-emf term K_m K_b / R = 1 * 2 / 0.5 = 4: damping (0.01 + 5 + 4) / 2 = 4.5
    p = PlantParams(L=0.0, sigma0=1.0, J=2.0, K_b=2.0)
    assert message(p, 0.0) == head("0.001", "4.5") + \
        "the damping (beta + sigma1 + sigma2 + K_m K_b/R)/J with J = 2 kg.m2" + TAIL
    # sqrt(sigma0 / J) = sqrt(1600 / 4) = 20
    assert message(PlantParams(sigma0=1600.0, J=4.0), 0.0, exact=True) == head("0.001", "20") + \
        "the presliding oscillation sqrt(sigma0/J) with sigma0 = 1.6e+03 N.m/rad, J = 4 kg.m2" + TAIL
    # a rate below 1 1/s is still a rate: (0.5 + 0 + 0) / 1 = 0.5 is named, not max_substep
    slow = PlantParams(L=0.0, K_m=0.0, beta=0.5, sigma0=0.0, sigma1=0.0, sigma2=0.0)
    assert message(slow, 0.0, max_substep=10.0) == head("0.001", "0.5") + \
        "the damping (beta + sigma1 + sigma2 + K_m K_b/R)/J with J = 1 kg.m2" + TAIL


def test_the_stepper_counts_its_internal_steps_against_the_cap():
    """max_substep d with h = (MAX_SUBSTEPS - 0.5) d: MAX_SUBSTEPS internal steps, allowed, twice
    (each call counts afresh); h = (MAX_SUBSTEPS + 0.5) d: refused at once, in the words of
    substep_limit_error; a state that is already infinite: the diverged-state message."""
    d = 1e-7
    step = make_stepper(PlantParams(), d, 0)
    x = (0.0, 0.0, 0.0, 0.0)
    for _ in range(2):
        assert step(x, 0.0, 0.0, (MAX_SUBSTEPS - 0.5) * d) == x
    try:
        step(x, 0.0, 0.0, (MAX_SUBSTEPS + 0.5) * d)
    except SubstepLimitError as exc:
        assert str(exc) == head("0.01", "1e+07") + "max_substep = 1e-07 s" + TAIL
    else:
        raise AssertionError("a step of more than MAX_SUBSTEPS internal steps ran")
    for omega in (math.inf, -math.inf, math.nan):
        try:
            make_stepper(PlantParams(), 1e-4, 0)((0.0, omega, 0.0, 0.0), 0.0, 0.0, 1e-3)
        except SubstepLimitError as exc:
            assert str(exc).startswith("the state diverged inside a communication step of 0.001 s with the inputs "
                                       f"u = 0 V, T_load = 0 N.m (omega = {omega!r} rad/s)")
        else:
            raise AssertionError("an infinite state was stepped")


def test_the_cap_names_the_rate_of_the_integrator_in_use():
    """beta = 1e9: 2e6 internal steps per ms. With the exponential integrator (1) the current
    is exact, so the damping includes the back-emf loop; with RK4 (0) it does not."""
    for integrator, text in ((1, " + K_m K_b/R"), (0, "")):
        try:
            make_stepper(PlantParams(beta=1e9), 1.0, integrator)((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 1e-3)
        except SubstepLimitError as exc:
            assert str(exc) == head("0.001", "1e+09") + f"the damping (beta + sigma1 + sigma2{text})/J with J = 1 kg.m2" + TAIL
        else:
            raise AssertionError("ran")


def test_the_cap_counts_steps_taken_plus_steps_still_needed():
    """u = 1.3e8 V accelerates the shaft to ~1.4e5 rad/s within 1.2 ms: the bristle rate, and
    with it the estimate of the steps still needed, grows while the step runs. The cap is on
    the steps taken plus those still needed (at the first estimate only a few are needed), so
    this step is refused; 1.15e8 V (fewer in total) runs."""
    x = (0.0, 0.0, 0.0, 0.0)
    assert math.isfinite(make_stepper(PlantParams(), 1.0, 0)(x, 1.15e8, 0.0, 1.2e-3)[1])
    try:
        make_stepper(PlantParams(), 1.0, 0)(x, 1.3e8, 0.0, 1.2e-3)
    except SubstepLimitError as exc:
        assert str(exc).startswith(f"a communication step of 0.0012 s needs more than {MAX_SUBSTEPS} internal steps")
        assert "comes from the bristle dynamics" in str(exc)
    else:
        raise AssertionError("a step of more than MAX_SUBSTEPS internal steps in total ran")


def test_the_diverged_state_names_the_inputs_of_the_step():
    """A non-finite state: the message names the held inputs (when given) and blames the parameter
    set or the inputs; without inputs, the parameter set alone."""
    values = ("R = 0.5, L = 0.0001, K_m = 1, K_b = 1, J = 1, beta = 0.01, sigma0 = 260, sigma1 = 2.5, "
              "sigma2 = 2.5, F_c = 2.5, F_s = 2.3, v_s = 0.01")
    with_inputs = substep_limit_error(PlantParams(), math.inf, 1e-3, 1e-4, False, inputs=(1.5, -2e30))
    assert str(with_inputs) == (
        "the state diverged inside a communication step of 0.001 s with the inputs u = 1.5 V, "
        "T_load = -2e+30 N.m (omega = inf rad/s): the parameter set or the inputs are not physically "
        f"meaningful ({values})")
    alone = substep_limit_error(PlantParams(), -math.inf, 0.02, 1e-4, True)
    assert str(alone) == ("the state diverged inside a communication step of 0.02 s (omega = -inf rad/s): the "
                          f"parameter set is not physically meaningful ({values})")
