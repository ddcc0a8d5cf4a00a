"""cosim sweep: designs, value syntax, case ids and study files (no FMU runs)."""

import numpy as np
import pytest

from cosim.errors import ConfigError
from cosim.sweep.design import (Axis, Design, Distribution, RandomParam, apply_params, case_id,
                                check_param_name, load_study, parse_values, study_from_dict)
from cosim.system_files import load_builtin_system


def test_value_lists_and_ranges():
    assert parse_values("200,260,320", "g") == ([200.0, 260.0, 320.0], False)
    assert parse_values("7", "g") == ([7.0], False)
    assert parse_values([1, 2.5], "g") == ([1.0, 2.5], False)
    vals, log = parse_values("0:1:5", "g")
    assert vals == [0.0, 0.25, 0.5, 0.75, 1.0] and not log
    vals, log = parse_values("1e-5:1e-3:log5", "g")
    assert log and vals[0] == 1e-5 and vals[-1] == 1e-3 and len(vals) == 5
    assert np.allclose(np.diff(np.log10(vals)), 0.5)
    assert parse_values("3:3:1", "g") == ([3.0], False)


@pytest.mark.parametrize("spec,msg", [
    ("", "empty list"), ([], "empty list"), ("1:2:0", "is empty"), ("1:2:-3", "is empty"),
    ("1:2:1", "N = 1 but a != b"), ("0:1:log3", "needs a > 0"), ("1:2", "must be 'a:b:N'"),
    ("1:2:x", "must be an integer"), ("1,,2", "empty item"), ("a,b", "is not a number"),
    ("1,1", "given twice"), ("1:inf:3", "not finite"),
])
def test_bad_values_are_refused(spec, msg):
    with pytest.raises(ConfigError, match=msg):
        parse_values(spec, "--grid plant.sigma0")


@pytest.mark.parametrize("text,msg", [
    ("uniform:2", "malformed distribution"), ("gauss:0:1", "unknown distribution"),
    ("uniform:3:2", "LO < HI"), ("normal:0:0", "must be > 0"), ("loguniform:0:1", "LO > 0"),
    ("uniform:a:2", "is not a number"), (3, "expected"),
])
def test_bad_distributions_are_refused(text, msg):
    with pytest.raises(ConfigError, match=msg):
        Distribution.parse(text, "--random plant.F_c")


def test_distributions_sample_in_range_and_deterministically():
    rng = np.random.default_rng(1)
    u = Distribution.parse("uniform:2:3", "r").sample(rng, 1000)
    lu = Distribution.parse("loguniform:1e-3:1e-1", "r").sample(rng, 1000)
    n = Distribution.parse("normal:5:0.5", "r").sample(rng, 4000)
    assert u.min() >= 2 and u.max() <= 3 and lu.min() >= 1e-3 and lu.max() <= 1e-1
    assert abs(np.median(np.log10(lu)) + 2) < 0.1 and abs(n.mean() - 5) < 0.05 and abs(n.std() - 0.5) < 0.05


def test_grid_times_random_times_controllers_and_stable_ids():
    d = Design(grid=[Axis("plant.sigma0", [200.0, 260.0]), Axis("source.2.amplitude", [0.0, 10.0, 20.0])],
               random=[RandomParam("plant.F_c", Distribution.parse("uniform:2:3", "r"))],
               samples=4, seed=1, controllers=["afsmc", "smc"])
    cases = d.cases()
    assert len(cases) == 2 * 2 * 3 * 4
    assert len({c.case_id for c in cases}) == len(cases)
    # common random numbers: every grid point and controller sees the same samples
    fc = {c.sample: c.params["plant.F_c"] for c in cases if c.controller == "afsmc" and c.params["plant.sigma0"] == 200.0}
    assert all(c.params["plant.F_c"] == fc[c.sample] for c in cases)
    again = Design(grid=list(reversed(d.grid)), random=d.random, samples=4, seed=1,
                   controllers=["smc", "afsmc"]).cases()
    assert {c.case_id: c.params for c in again} == {c.case_id: c.params for c in cases}
    assert case_id({"a.b": 1.0, "c.d": 2.0}, None) == case_id({"c.d": 2.0, "a.b": 1.0}, None)
    assert case_id({"a.b": 1.0}, "afsmc") != case_id({"a.b": 1.0}, "smc")
    other_seed = Design(grid=d.grid, random=d.random, samples=4, seed=2, controllers=d.controllers).cases()
    assert {c.case_id for c in other_seed}.isdisjoint({c.case_id for c in cases})


@pytest.mark.parametrize("kwargs,msg", [
    (dict(random=[RandomParam("plant.F_c", Distribution.parse("uniform:2:3", "r"))]), "needs --samples"),
    (dict(grid=[Axis("plant.R", [1.0])], samples=3), "no --random"),
    (dict(), "nothing to vary"),
    (dict(grid=[Axis("plant.R", [1.0]), Axis("plant.R", [2.0])]), "varied twice"),
])
def test_bad_designs(kwargs, msg):
    with pytest.raises(ConfigError, match=msg):
        Design(**kwargs).cases()


def test_source_parameters_are_checked_and_applied():
    system = load_builtin_system("paper")
    check_param_name(system, "source.2.amplitude")
    check_param_name(system, "plant.sigma0")
    with pytest.raises(ConfigError, match="no source number 3"):
        check_param_name(system, "source.3.amplitude")
    with pytest.raises(ConfigError, match="did you mean 'amplitude'"):
        check_param_name(system, "source.2.amplitud")
    with pytest.raises(ConfigError, match="signal parameters are 'source.N.field'"):
        check_param_name(system, "source.amplitude")
    with pytest.raises(ConfigError, match="unknown instance 'plnt'"):
        check_param_name(system, "plnt.sigma0")
    new = apply_params(system, {"source.2.amplitude": 20.0, "plant.F_c": 3.0})
    assert new.sources[1].spec["amplitude"] == 20.0 and new.instances["plant"].parameters["F_c"] == 3.0
    assert system.sources[1].spec["amplitude"] == 10.0 and "F_c" not in system.instances["plant"].parameters
    new.validate()


def test_shipped_studies_parse():
    rob = load_study("robustness")
    assert rob.system == "paper" and rob.controllers == ["afsmc", "smc"]
    assert [a.name for a in rob.grid] == ["plant.F_c", "source.2.amplitude"]
    assert all(len(a.values) >= 3 for a in rob.grid)
    mc = load_study("montecarlo")
    assert mc.samples >= 10 and mc.seed == 1 and mc.controllers == ["afsmc", "smc"]
    assert {r.name for r in mc.random} >= {"plant.sigma0", "plant.sigma1", "plant.sigma2", "plant.F_c", "plant.F_s"}
    cases = Design(mc.grid, mc.random, mc.samples, mc.seed, mc.controllers).cases()
    assert len(cases) == 2 * mc.samples
    system = load_builtin_system("paper")
    for n in [a.name for a in rob.grid] + [r.name for r in mc.random]:
        check_param_name(system, n)


def test_study_file_schema_errors():
    with pytest.raises(ConfigError, match="unknown key 'grids'.*did you mean 'grid'"):
        study_from_dict({"grids": {}})
    with pytest.raises(ConfigError, match="grid plant.R: empty list"):
        study_from_dict({"grid": {"plant.R": []}})
    with pytest.raises(ConfigError, match="malformed distribution"):
        study_from_dict({"random": {"plant.R": "uniform:1"}})
    st = study_from_dict({"sets": ["plant.R=0.6"], "controller": "pid", "grid": {"plant.F_c": "1:3:3"}})
    assert st.sets == {"plant.R": 0.6} and st.controllers == ["pid"] and st.grid[0].values == [1.0, 2.0, 3.0]
    with pytest.raises(ConfigError, match="no such shipped study"):
        load_study("robustnes")
