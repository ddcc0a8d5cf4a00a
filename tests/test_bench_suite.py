"""The benchmark suite generator: deterministic per seed, different across seeds, physically
sized signals, valid systems, one-line errors for bad names and seeds."""

import numpy as np
import pytest

from cosim.bench.suite import (LOADS, MAX_REF_ACCEL, REFERENCES, TEST_SEEDS, TRAIN_SEEDS, case_system,
                               parse_seeds, suite_cases, suite_names)
from cosim.errors import ConfigError
from cosim.scenarios import list_scenarios
from cosim.signals import make_signal

T = np.linspace(0.0, 30.0, 6001)


def _signal(spec):
    return make_signal({k: v for k, v in spec.items() if k != "targets"})


def test_suites_and_their_size():
    assert set(suite_names()) >= {"standard", "robustness", "tiny"}
    std = suite_cases("standard", [7, 8])
    assert len(std) == 2 * len(LOADS) * len(REFERENCES)
    assert len({c.name for c in std}) == len(std)
    assert {(c.load_family, c.ref_family) for c in std} == {(l, r) for l in LOADS for r in REFERENCES}
    rob = suite_cases("robustness", "train")
    assert [c.base for c in rob] == [n for n in list_scenarios() if n != "paper"] and len(rob) == 12
    assert len(suite_cases("tiny", "test")) == 2


def test_deterministic_per_seed_and_different_across_seeds():
    a, b = suite_cases("standard", [3]), suite_cases("standard", [3])
    assert a == b
    other = suite_cases("standard", [4])
    for x, y in zip(a, other):
        assert x.family == y.family and x.sources != y.sources
    # a case does not depend on which other seeds are asked for
    assert suite_cases("standard", [2, 3])[len(a):] == a


def test_train_and_test_seeds_are_disjoint():
    assert parse_seeds("train") == list(TRAIN_SEEDS) and parse_seeds("test") == list(TEST_SEEDS)
    assert not set(TRAIN_SEEDS) & set(TEST_SEEDS)
    assert parse_seeds("7,8") == [7, 8] and parse_seeds("10-12,train") == [10, 11, 12, 0, 1, 2, 3, 4]


@pytest.mark.parametrize("text", ["", "x", "-1", "3,3", "5-2", "1,,2", "1.5", str(2 ** 40), "0-99999"])
def test_bad_seeds_are_one_line_errors(text):
    with pytest.raises(ConfigError) as ei:
        parse_seeds(text)
    assert "--seeds" in str(ei.value) and "\n" not in str(ei.value)


def test_unknown_suite_names_the_suites():
    with pytest.raises(ConfigError, match="unknown suite 'standrd'.*standard"):
        suite_cases("standrd", [0])


def test_signals_are_sized_like_the_paper_and_references_start_at_rest_position():
    for c in suite_cases("standard", list(TRAIN_SEEDS)):
        ref, load = _signal(c.sources[0]), _signal(c.sources[1])
        assert set(c.sources[0]["targets"]) == {"controller.theta_ref", "controller.omega_ref", "controller.alpha_ref"}
        assert c.sources[1]["targets"] == {"plant.T_load": 0}
        assert abs(ref.value(0.0)) < 1e-9, c.name
        assert 0.01 <= np.max(np.abs(ref.value(T))) <= 0.1 + 1e-6, c.name
        assert np.max(np.abs(ref.value(T, 2))) <= MAX_REF_ACCEL * 1.001, c.name
        peak = np.max(np.abs(load.value(T)))
        assert 2.0 <= peak <= 13.0, (c.name, peak)


def test_load_families_have_their_shape():
    for c in suite_cases("standard", [0, 1]):
        load = _signal(c.sources[1])
        y = load.value(T)
        dy = np.diff(y)
        if c.load_family == "steps":
            assert np.count_nonzero(np.abs(dy) > 1e-12) >= 5 and np.all(load.value(T, 1) == 0)
        elif c.load_family == "offset":
            assert np.all(y == y[0]) and 3.0 <= abs(y[0]) <= 10.0
        elif c.load_family == "ramps":
            assert np.count_nonzero(np.abs(dy) > 1e-9) > 0.9 * dy.size     # moving almost everywhere
        elif c.load_family == "sine":
            f_load = c.sources[1]["frequency"]
            spec = c.sources[0]
            f_ref = spec.get("frequencies") or ([spec["frequency"]] if "frequency" in spec else [])
            assert all(abs(f_load - f) >= 0.15 * f - 1e-12 for f in f_ref)
        elif c.load_family == "noise":
            spec = c.sources[1]
            assert len(spec["frequencies"]) >= 8
            assert 0.1 <= min(spec["frequencies"]) and max(spec["frequencies"]) <= 3.0


def test_case_systems_validate_and_keep_the_scenario_controller_parameters():
    for c in suite_cases("tiny", [0]):
        s = case_system(c, "SMC")
        assert s.instances["controller"].fmu == "SMC"
        assert [x.spec["kind"] for x in s.sources] == [c.sources[0]["kind"], c.sources[1]["kind"]]
    act = next(c for c in suite_cases("robustness", [0]) if c.name == "actuator_limit")
    s = case_system(act, "PID")
    assert s.instances["controller"].fmu == "PID" and s.instances["controller"].parameters == {"u_max": 5.0}


def test_windows_of_the_scorecard():
    from cosim.bench.plan import windows_for
    assert windows_for(30.0) == {"paper": (2.0, 10.0), "converged": (28.0, 30.0)}
    assert windows_for(12.0) == {"paper": (2.0, 10.0), "converged": (10.0, 12.0)}
    assert windows_for(5.0) == {"paper": (2.0, 5.0), "converged": (4.0, 5.0)}
    assert windows_for(1.0) == {"paper": (0.2, 1.0), "converged": (0.8, 1.0)}


def test_case_sets_override_parameters():
    from cosim.bench.suite import Case
    base = suite_cases("tiny", [0])[0]
    case = Case(base.name, base.family, base.seed, base.sources, {"plant.F_c": 3.0, "controller.K_d": 12.0})
    s = case_system(case, "AFSMC")
    assert s.instances["plant"].parameters["F_c"] == 3.0 and s.instances["controller"].parameters["K_d"] == 12.0
    assert "F_c" not in case_system(base, "AFSMC").instances["plant"].parameters
