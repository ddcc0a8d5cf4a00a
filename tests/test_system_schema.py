"""The published schema of the system file (cosim/system.schema.json, docs/system_file.md) is
generated from its one declaration, accepts every system the project ships and refuses what the
reader refuses."""
import copy
import json
from pathlib import Path

import jsonschema
import pytest

from cosim import system_schema
from cosim.errors import ConfigError
from cosim.system import system_from_dict
from cosim.system_files import _base_data, _merge, _read_data

ROOT = Path(__file__).parents[1]
VALIDATOR = jsonschema.Draft202012Validator(json.loads(system_schema.SCHEMA_FILE.read_text()))


def test_the_published_files_are_generated_from_the_declaration():
    jsonschema.Draft202012Validator.check_schema(system_schema.SCHEMA)
    assert system_schema.main(["--check"]) == 0
    assert json.loads(system_schema.SCHEMA_FILE.read_text()) == system_schema.SCHEMA
    doc = system_schema.DOC_FILE.read_text()
    for key in ("window_start", "unconnected", "targets", "interpolation", "`sine` | `amplitude`, `frequency`"):
        assert key in doc


def shipped() -> list:
    out = [("paper", _read_data(ROOT / "cosim" / "systems" / "paper.toml"))]
    for f in sorted((ROOT / "cosim" / "scenarios").glob("*.toml")):
        data = _read_data(f)
        meta = data.pop("scenario")
        out.append((f.stem, _merge(_base_data(meta.get("base", "paper"), f.stem, f.parent), data)))
    return out


@pytest.mark.parametrize("name,data", shipped(), ids=[n for n, _ in shipped()])
def test_every_shipped_system_is_valid_under_the_schema(name, data):
    assert [e.message for e in VALIDATOR.iter_errors(data)] == []


def _paper():
    return _read_data(ROOT / "cosim" / "systems" / "paper.toml")


def _set(path, value):
    def mutate(d):
        node = d
        for p in path[:-1]:
            node = node[p]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return mutate


MUTATIONS = {
    "unknown top key": _set(["stopp_time"], 1.0),
    "no stop_time": _set(["stop_time"], KeyError),
    "step a string": _set(["step"], "1e-3"),
    "targets as a list": _set(["sources", 0, "targets"], ["controller.theta_ref"]),
    "target order 3": _set(["sources", 0, "targets", "controller.theta_ref"], 3),
    "sine without amplitude": _set(["sources", 1, "amplitude"], KeyError),
    "unknown source kind": _set(["sources", 1, "kind"], "square"),
    "unknown source field": _set(["sources", 1, "amplitud"], 1.0),
    "no window_start": _set(["metrics", "window_start"], KeyError),
    "instance name a path": lambda d: d["instances"].update({"../x": {"fmu": "DCMotor"}}),
    "instance without fmu": _set(["instances", "plant", "fmu"], KeyError),
    "figure file a path": _set(["figures", 0, "file"], "../fig.png"),
    "figure file not png": _set(["figures", 0, "file"], "fig.svg"),
    "series with column and expr": _set(["figures", 0, "series", 0, "expr"], "plant.theta"),
    "algorithm unknown": _set(["algorithm"], "newton"),
    "limit not positive": _set(["limits"], {"plant.theta": -1.0}),
    "long name": _set(["name"], "x" * 201),
    "unconnected not a list": _set(["unconnected"], "controller.theta"),
}


@pytest.mark.parametrize("what", MUTATIONS)
def test_the_schema_and_the_reader_refuse_the_same_damage(what):
    data = copy.deepcopy(_paper())
    MUTATIONS[what](data)
    assert list(VALIDATOR.iter_errors(data)), f"the schema accepts: {what}"
    with pytest.raises(ConfigError) as e:
        system_from_dict(data)
    assert "\n" not in str(e.value)
