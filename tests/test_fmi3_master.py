"""The master runs FMI 3.0 FMUs (cosim/fmu_loader.py, cosim/fmi_calls.py): a built-in model's
FMI 3.0 FMU is named ``<model>_fmi3`` in a system (``fmu = "AFSMC_fmi3"``), so a system may mix
FMI 2.0 and FMI 3.0 instances.

* the paper scenario with both FMUs in FMI 3.0, and with an FMI 3.0 controller on an FMI 2.0
  plant, writes the results.csv of the FMI 2.0 run, byte for byte, with the per-step calls
  from C and through ctypes;
* ModelInfo reads an FMI 3.0 FMU as its FMI 2.0 twin (types by their FMI 2.0 names, the same
  inputs, outputs, parameters, bounds, exclusive bounds and feedthrough);
* a failure names the FMI 3.0 function and carries the FMU's log line.
"""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from cosim.build import ensure_fmus
from cosim.errors import ConfigError, SimulationError
from cosim.fmu_loader import ModelInfo
from cosim.master import run_system
from cosim.system import system_from_dict

ROOT = Path(__file__).resolve().parents[1]
PAPER = tomllib.loads((ROOT / "cosim" / "systems" / "paper.toml").read_text())


@pytest.fixture
def resolver(fmu_path, fmu3_path):
    def resolve(names, fmu_dir):
        return {n: fmu3_path(n[:-5]) if n.endswith("_fmi3") else fmu_path(n) for n in names}
    return resolve


def paper(plant="DCMotor", controller="AFSMC", stop_time=2.0, parameters=None):
    d = copy.deepcopy(PAPER)
    d["stop_time"] = stop_time
    d["instances"]["plant"]["fmu"] = plant
    d["instances"]["controller"]["fmu"] = controller
    for inst, values in (parameters or {}).items():
        d["instances"][inst]["parameters"] = values
    return system_from_dict(d)


@pytest.mark.parametrize("calls", ["c", "ctypes"])
def test_fmi3_and_mixed_systems_write_the_fmi2_results(calls, resolver, tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_FMI_CALLS", calls)
    runs = {}
    for label, plant, controller in (("fmi2", "DCMotor", "AFSMC"), ("fmi3", "DCMotor_fmi3", "AFSMC_fmi3"),
                                     ("mixed", "DCMotor", "AFSMC_fmi3")):
        result = run_system(paper(plant, controller), tmp_path / label, resolver=resolver, figures=False)
        assert result.status == "ok" and result.steps == 2000, result.message
        runs[label] = (tmp_path / label / "results.csv").read_bytes()
    assert runs["fmi3"] == runs["fmi2"] and runs["mixed"] == runs["fmi2"]
    assert len(runs["fmi2"].splitlines()) == 2002


def test_model_info_of_an_fmi3_fmu_is_that_of_its_fmi2_twin(fmu_path, fmu3_path):
    for model in ("DCMotor", "AFSMC", "TableSignal"):
        two, three = ModelInfo.read(fmu_path(model)), ModelInfo.read(fmu3_path(model))
        assert three.fmi_version == "3.0" and three.model_identifier == f"{model}_fmi3"
        assert (three.inputs, three.outputs, three.parameter_names, three.feedthrough) == \
            (two.inputs, two.outputs, two.parameter_names, two.feedthrough)
        variables3 = {k: v for k, v in three.variables.items() if v.causality != "independent"}
        assert variables3 == two.variables
        assert three.variables["time"].causality == "independent"
    assert ModelInfo.read(fmu3_path("DCMotor")).variables["R"].min_exclusive      # R > 0, from the annotation


def test_a_failure_names_the_fmi3_function_and_the_fmu_log(resolver, tmp_path):
    # b = 0 is within the declared range (any finite b) but refused by the FMU itself
    with pytest.raises(SimulationError) as e:
        run_system(paper("DCMotor", "AFSMC_fmi3", parameters={"controller": {"b": 0.0}}), tmp_path / "bad",
                   resolver=resolver, figures=False)
    message = str(e.value)
    assert "instance 'controller' (AFSMC): fmi3ExitInitializationMode returned status 'error'" in message
    assert "AFSMC: parameter b = 0" in message and e.value.function == "fmi3ExitInitializationMode"


def test_fmi3_names_resolve_to_the_fmi3_fmus(tmp_path):
    fmus = ensure_fmus(["ConstantSignal_fmi3", "ConstantSignal"], tmp_path)
    assert {k: v.name for k, v in fmus.items()} == {"ConstantSignal_fmi3": "ConstantSignal_fmi3.fmu",
                                                    "ConstantSignal": "ConstantSignal.fmu"}
    for bad in ("Nothing_fmi3", "ConstantSignal_fmi2"):
        with pytest.raises(ConfigError, match="unknown built-in model") as e:
            ensure_fmus([bad], tmp_path)
        assert "_fmi3" in str(e.value) and "\n" not in str(e.value)


def test_fmi3_stop_time_reaches_the_fmu(resolver, tmp_path):
    """The master gives the FMU the run's stop time (fmi3EnterInitializationMode): a run of
    many steps ends at its stop time without refusal; the FMU refuses a step beyond it."""
    result = run_system(paper("DCMotor_fmi3", "AFSMC_fmi3", stop_time=3.7), tmp_path / "long", resolver=resolver,
                        figures=False)
    assert result.status == "ok" and result.steps == 3700, result.message
    with pytest.raises(SimulationError, match="fmi3DoStep.*stopTime"):
        from cosim.fmu_loader import FmuInstance
        inst = FmuInstance("p", ModelInfo.read(resolver(["DCMotor_fmi3"], None)["DCMotor_fmi3"]))
        try:
            inst.instantiate(0.0, 0.001)
            inst.enter_initialization()
            inst.exit_initialization()
            inst.do_step(0.0, 0.001)
            inst.do_step(0.001, 0.001)
        finally:
            inst.close()


@pytest.fixture(scope="module")
def both_versions(tmp_path_factory, fmu_path, fmu3_path):
    """An FMU folder holding the FMI 2.0 and FMI 3.0 FMUs of the paper's models and PID."""
    dest = tmp_path_factory.mktemp("fmus_2_3")
    for model in ("DCMotor", "AFSMC", "PID"):
        (dest / f"{model}.fmu").write_bytes(fmu_path(model).read_bytes())
        (dest / f"{model}_fmi3.fmu").write_bytes(fmu3_path(model).read_bytes())
    return dest


def test_cosim_run_fmi3_writes_the_fmi2_results(both_versions, tmp_path):
    from cli_helpers import run_cli
    for fmi in ("2", "3"):
        p = run_cli("run", "--fmi", fmi, "--stop-time", "1.5", "--out", f"r{fmi}", "--no-figures", cwd=tmp_path,
                    fmu_dir=both_versions)
        assert p.returncode == 0, p.stderr
    assert (tmp_path / "r3" / "results.csv").read_bytes() == (tmp_path / "r2" / "results.csv").read_bytes()
    metrics = (tmp_path / "r3" / "metrics.json").read_text()
    assert "AFSMC_fmi3" in metrics and "DCMotor_fmi3" in metrics
    bad = run_cli("run", "--fmi", "2,3", "--no-figures", cwd=tmp_path, fmu_dir=both_versions)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--fmi" in bad.stderr


@pytest.mark.parametrize("scenario, controller", [("friction_double", "pid"), ("load_steps", "afsmc")])
def test_api_run_fmi3_on_a_robustness_scenario(scenario, controller, both_versions):
    import cosim
    runs = {fmi: cosim.run(scenario=scenario, controller=controller, stop_time=3.0, fmi=fmi, fmu_dir=both_versions)
            for fmi in (2, 3)}
    assert all(r.status == "ok" for r in runs.values())
    a, b = runs[2].trajectories, runs[3].trajectories
    assert a.dtype == b.dtype and len(a) == 3001 and a.tobytes() == b.tobytes()
    assert {Path(s.fmu).name for s in runs[3].system.instances.values()} == {f"{controller.upper()}_fmi3.fmu",
                                                                           "DCMotor_fmi3.fmu"}
    with pytest.raises(ConfigError, match="fmi=4"):
        cosim.run(fmi=4, fmu_dir=both_versions)


def test_a_mixed_system_exported_as_ssp_runs_from_it(both_versions, tmp_path):
    from cli_helpers import run_cli
    text = (ROOT / "cosim" / "systems" / "paper.toml").read_text().replace('fmu = "AFSMC"', 'fmu = "AFSMC_fmi3"')
    assert 'fmu = "AFSMC_fmi3"' in text
    (tmp_path / "mixed.toml").write_text(text)
    p = run_cli("export-ssp", "--system", "mixed.toml", "mixed.ssp", cwd=tmp_path, fmu_dir=both_versions)
    assert p.returncode == 0, p.stderr
    import zipfile
    with zipfile.ZipFile(tmp_path / "mixed.ssp") as zf:
        assert {"resources/AFSMC_fmi3.fmu", "resources/DCMotor.fmu"} <= set(zf.namelist())
    for system, out in (("mixed.toml", "a"), ("mixed.ssp", "b")):
        p = run_cli("run", "--system", system, "--stop-time", "1", "--no-figures", "--out", out, cwd=tmp_path,
                    fmu_dir=both_versions)
        assert p.returncode == 0, p.stderr
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()


def test_export_ssp_fmi3_holds_only_fmi3_fmus_and_runs_as_the_fmi2_archive(both_versions, tmp_path):
    """cosim export-ssp --fmi 3: every FMU in the archive, the signal sources' too, is the FMI 3.0
    one, and the archive runs to the rows of the FMI 2.0 archive."""
    import zipfile
    from cli_helpers import run_cli
    for fmi in ("2", "3"):
        p = run_cli("export-ssp", "--fmi", fmi, f"paper{fmi}.ssp", cwd=tmp_path, fmu_dir=both_versions)
        assert p.returncode == 0, p.stderr
    with zipfile.ZipFile(tmp_path / "paper3.ssp") as zf:
        fmus = [n for n in zf.namelist() if n.endswith(".fmu")]
    assert fmus and all(n.endswith("_fmi3.fmu") for n in fmus), fmus
    assert {"resources/AFSMC_fmi3.fmu", "resources/DCMotor_fmi3.fmu"} <= set(fmus)
    for fmi in ("2", "3"):
        p = run_cli("run", "--system", f"paper{fmi}.ssp", "--stop-time", "1", "--no-figures", "--out", f"r{fmi}",
                    cwd=tmp_path, fmu_dir=both_versions)
        assert p.returncode == 0, p.stderr
    assert (tmp_path / "r3" / "results.csv").read_bytes() == (tmp_path / "r2" / "results.csv").read_bytes()
    bad = run_cli("export-ssp", "--fmi", "4", "x.ssp", cwd=tmp_path, fmu_dir=both_versions)
    assert bad.returncode == 2 and "--fmi" in bad.stderr and not (tmp_path / "x.ssp").exists()
