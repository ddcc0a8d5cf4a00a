"""The scorecard's identifiability mark: how much of a case's load is a function of the orbit."""
from __future__ import annotations

import math

import pytest

from cosim.bench.identifiability import R2_LIMIT, identifiable, load_state_r2
from cosim.bench.suite import base_system, case_system, suite_cases
from cosim.system import Source


def _system(load_spec, ref_spec=None):
    system = case_system(suite_cases("tiny", [0])[0], None, base_system(suite_cases("tiny", [0])[0]))
    ref_spec = ref_spec or {"kind": "sine", "amplitude": 0.05, "frequency": 1.0}
    system.sources = [Source(ref_spec, {"controller.theta_ref": 0, "controller.omega_ref": 1,
                                        "controller.alpha_ref": 2}),
                      Source(load_spec, {"plant.T_load": 0})]
    return system


def test_a_load_in_phase_with_the_reference_is_a_function_of_the_orbit():
    """The paper: 10 sin(2 pi t) = 200 theta_ref exactly; a cosine is a multiple of omega_ref."""
    assert load_state_r2(_system({"kind": "sine", "amplitude": 10.0, "frequency": 1.0}), 2.0, 10.0) == \
        pytest.approx(1.0, abs=1e-9)
    cos = {"kind": "sine", "amplitude": 3.0, "frequency": 1.0, "phase": math.pi / 2}
    assert load_state_r2(_system(cos), 2.0, 10.0) == pytest.approx(1.0, abs=1e-9)
    assert identifiable(1.0) is False


def test_loads_that_are_no_function_of_the_orbit_are_identifiable():
    off_frequency = {"kind": "sine", "amplitude": 10.0, "frequency": 1.37}
    r2 = load_state_r2(_system(off_frequency), 2.0, 30.0)
    assert r2 < 0.02 and identifiable(r2) is True
    constant = {"kind": "constant", "value": -4.0}
    assert load_state_r2(_system(constant), 2.0, 10.0) < 1e-6
    half = {"kind": "multisine", "amplitudes": [6.0, 6.0], "frequencies": [1.0, 2.3], "phases": [0.0, 0.4]}
    assert 0.3 < load_state_r2(_system(half), 2.0, 30.0) < R2_LIMIT


def test_unknown_without_the_sources():
    s = _system({"kind": "constant", "value": 0.0})
    assert math.isnan(load_state_r2(s, 2.0, 10.0))          # a zero load: no share to speak of
    s.sources = s.sources[:1]
    assert math.isnan(load_state_r2(s, 2.0, 10.0)) and identifiable(math.nan) is None
