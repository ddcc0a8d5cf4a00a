"""Scenarios that set a controller's parameters (``controller_parameters``: ``u_max``, ``a``,
``b``) apply them where the controller has them and run without the others, said in one
warning line and under ``skipped.parameters`` in metrics.json (``cosim run --scenario
actuator_limit`` with a controller without ``u_max`` exited 2 before). A ``--set`` of a name the
controller lacks stays an error. The README lists the parameters scenarios and studies set,
generated from the scenario and study files.
"""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np

from cosim.recorder import read_columns
from cosim.scenarios import controller_parameters_set, list_scenarios, load_scenario
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("scenario_params_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def test_a_scenario_parameter_the_controller_lacks_is_not_applied_and_said_once(tmp_path, fmu_dir):
    fake = str(build_fmus()["fakectrl"])          # a PD with kp, kd, lam: no u_max
    out = tmp_path / "run"
    p = run_cli("run", "--scenario", "actuator_limit", "--controller", fake, "--stop-time", "2.1",
                "--out", str(out), "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip().splitlines() == [
        "cosim: warning: scenario parameters not applied, the FMU has no such parameter: controller.u_max "
        "(listed under 'skipped' in metrics.json)"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["skipped"] == {"parameters": ["controller.u_max"]}
    assert "u_max" not in json.loads((out / "system.json").read_text())["instances"]["controller"]["parameters"]
    # an explicit --set of the name it lacks stays an error
    p = run_cli("run", "--scenario", "actuator_limit", "--controller", fake, "--set", "controller.u_max=3",
                "--stop-time", "2.1", "--out", str(tmp_path / "r2"), "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2
    assert p.stderr.startswith("cosim: error:") and "has no parameter 'u_max'" in p.stderr


def test_a_controller_that_has_the_parameter_gets_it_without_a_warning(tmp_path, fmu_dir):
    out = tmp_path / "run"
    p = run_cli("run", "--scenario", "actuator_limit", "--stop-time", "2.1", "--out", str(out), "--no-figures",
                cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert "warning" not in p.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert "skipped" not in metrics
    u = read_columns(out / "results.csv", ["controller.u"])["controller.u"]
    assert np.max(np.abs(u)) == pytest.approx(5.0)          # the voltage limit acts


def test_the_readme_lists_the_parameters_scenarios_and_studies_set():
    found = controller_parameters_set()
    expected: dict[str, set] = {}
    for name in list_scenarios():
        for p in load_scenario(name).controller_parameters:
            expected.setdefault(p, set()).add(f"scenario {name}")
    assert {k: set(v) for k, v in found.items() if all(w.startswith("scenario") for w in v)} == expected
    assert {"u_max", "a", "b"} <= set(found)
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "docs" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    readme = (ROOT / "docs" / "usage.md").read_text()
    assert mod.section(readme, "scenario-parameters") == mod.scenario_parameters_section().rstrip()
    for name in found:
        assert f"| `{name}` |" in readme
