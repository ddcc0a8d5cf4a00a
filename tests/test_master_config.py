"""Configuration errors: one clear line each; loading TOML/JSON; overrides."""

import json

import pytest

from cosim.errors import ConfigError
from cosim.master import load_models, run_system
from cosim.system import override, system_from_dict
from cosim.system_files import load_system
from fixtures.build_test_fmus import build_fmus


@pytest.fixture(scope="module")
def fmus():
    return build_fmus()


def base(fmus, **kw):
    d = {"stop_time": 1.0, "step": 0.1,
         "instances": {"i": {"fmu": str(fmus["integrator"])}, "g": {"fmu": str(fmus["gain"])}},
         "connections": [["i.y", "g.u"]],
         "sources": [{"kind": "constant", "value": 1.0, "targets": {"i.u": 0}}]}
    d.update(kw)
    return d


def config_error(fn):
    with pytest.raises(ConfigError) as ei:
        fn()
    msg = str(ei.value)
    assert "\n" not in msg and msg
    return msg


def test_unknown_connection_variable_nearest_match(fmus):
    s = system_from_dict(base(fmus, connections=[["i.yy", "g.u"]]))
    msg = config_error(lambda: load_models(s))
    assert "'yy'" in msg and "did you mean 'y'" in msg and "valid: y" in msg


def test_unknown_instance_nearest_match(fmus):
    msg = config_error(lambda: system_from_dict(base(fmus, connections=[["ii.y", "g.u"]])))
    assert "unknown instance 'ii'" in msg and "did you mean 'i'" in msg


def test_output_to_non_input(fmus):
    s = system_from_dict(base(fmus, connections=[["i.y", "g.y"]]))
    msg = config_error(lambda: load_models(s))
    assert "output, not input" in msg


def test_input_fed_twice_by_connections(fmus):
    msg = config_error(lambda: system_from_dict(base(fmus, connections=[["i.y", "g.u"], ["g.y", "g.u"]])))
    assert "g.u is fed twice" in msg


def test_input_fed_by_connection_and_source(fmus):
    msg = config_error(lambda: system_from_dict(base(fmus, connections=[["g.y", "i.u"]])))
    assert "i.u is fed twice" in msg and "source #1" in msg


def test_type_mismatch_only_real(fmus):
    d = base(fmus)
    d["instances"]["f"] = {"fmu": str(fmus["faulty"])}
    d["connections"] = [["f.count", "g.u"]]
    msg = config_error(lambda: load_models(system_from_dict(d)))
    assert "Integer" in msg and "only Real" in msg


@pytest.mark.parametrize("kw,needle", [
    ({"step": 0.0}, "step must be > 0"),
    ({"step": -0.1}, "step must be > 0"),
    ({"stop_time": 0.0}, "must be greater than start_time"),
    ({"start_time": 2.0}, "must be greater than start_time"),
    ({"stop_time": 1.05}, "not an integer multiple"),
    ({"algorithm": "jacoby"}, "did you mean 'jacobi'"),
    ({"step": "0.1"}, "step must be a number"),
    ({"order": ["i"]}, "order must list every instance"),
    ({"stopp_time": 1}, "did you mean 'stop_time'"),
])
def test_experiment_errors(fmus, kw, needle):
    assert needle in config_error(lambda: system_from_dict(base(fmus, **kw)))


def test_unknown_parameter_in_file_and_in_set(fmus, tmp_path):
    s = system_from_dict(base(fmus))
    s2 = override(s, ["g.kk=3"])
    msg = config_error(lambda: run_system(s2, tmp_path / "run"))
    assert "no parameter 'kk'" in msg and "valid: k" in msg and "did you mean 'k'" in msg
    assert not (tmp_path / "run").exists()
    msg = config_error(lambda: override(s, ["g.kk=3"], models=load_models(s)))
    assert "no parameter 'kk'" in msg and "did you mean 'k'" in msg
    d = base(fmus)
    d["instances"]["g"]["parameters"] = {"gain": 1.0}
    assert "no parameter 'gain'" in config_error(lambda: load_models(system_from_dict(d)))


def test_override_errors_and_effect(fmus, tmp_path):
    s = system_from_dict(base(fmus))
    assert "unknown instance 'gg'" in config_error(lambda: override(s, ["gg.k=1"]))
    assert "not a number" in config_error(lambda: override(s, ["g.k=abc"]))
    assert "expected 'instance.parameter=value'" in config_error(lambda: override(s, ["g.k"]))
    s2 = override(s, ["g.k=5"])
    assert s2.instances["g"].parameters == {"k": 5.0} and s.instances["g"].parameters == {}
    run_system(s2, tmp_path)
    last = (tmp_path / "results.csv").read_text().splitlines()[-1].split(",")
    assert float(last[4]) == pytest.approx(5.0)            # g.y = 5 * i.y(1.0) = 5


def test_toml_and_json_same_schema(fmus, tmp_path):
    toml = f'''
stop_time = 1.0
step = 0.1
connections = [ {{ from = "i.y", to = "g.u" }} ]
[instances.i]
fmu = "{fmus["integrator"]}"
[instances.g]
fmu = "{fmus["gain"]}"
parameters = {{ k = 2.0 }}
[[sources]]
kind = "sine"
amplitude = 2.0
frequency = 1.0
targets = {{ "i.u" = 1 }}
'''
    (tmp_path / "s.toml").write_text(toml)
    s = load_system(tmp_path / "s.toml")
    (tmp_path / "s.json").write_text(s.to_json())
    s2 = load_system(tmp_path / "s.json")
    assert s2.to_dict() == s.to_dict()
    assert s.sources[0].targets == {"i.u": 1}
    r = run_system(s, tmp_path / "run")
    sj = json.loads((tmp_path / "run" / "system.json").read_text())
    assert sj["instances"]["g"]["parameters"] == {"k": 2.0} and r.status == "ok"


def test_malformed_toml_one_line(tmp_path):
    (tmp_path / "bad.toml").write_text("stop_time = = 1\n")
    assert "invalid TOML" in config_error(lambda: load_system(tmp_path / "bad.toml"))


def test_builtin_models_use_resolver(fmus, tmp_path):
    calls = []

    def resolver(names, fmu_dir):
        calls.append((names, fmu_dir))
        return {"Integ": fmus["integrator"], "Gain": fmus["gain"]}

    d = base(fmus)
    d["instances"] = {"i": {"fmu": "Integ"}, "g": {"fmu": "Gain"}}
    r = run_system(system_from_dict(d), tmp_path, resolver=resolver, fmu_dir="somewhere")
    assert calls == [(["Integ", "Gain"], "somewhere")] and r.status == "ok"
    d["instances"]["g"] = {"fmu": "Nope"}
    assert "could not be resolved" in config_error(
        lambda: run_system(system_from_dict(d), tmp_path / "x", resolver=resolver))
