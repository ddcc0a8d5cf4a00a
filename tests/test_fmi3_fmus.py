"""The FMI 3.0 variant of every FMU (``cosim build --fmi 3``: <model>_fmi3.fmu, cosim/fmi3.py):
valid, runnable alone, declared as its FMI 2.0 twin, and computing the same bits.

* ``fmpy.validate_fmu`` finds no problem; the modelDescription has the independent ``time``,
  an ``instantiationToken``, needsExecutionTool="false" and the co-simulation capabilities of
  the FMI 2.0 FMU; every variable, unit, bound, start, description and ModelStructure
  dependency is the FMI 2.0 one (by name);
* ``fmpy.simulate_fmu`` runs each alone, from a start time that is not 0 (a signal source's
  first row is its value at that time: setup_experiment is called);
* the FMI 2.0 and the FMI 3.0 FMU of a model, driven with the same inputs (random, one set
  per step) and parameters, give the same outputs bit for bit at every step;
* the ModelStructure dependencies hold by perturbation (the FMI 2.0 probes of
  tests/test_initial_unknowns.py, run through the FMI 3.0 driver).
"""
from __future__ import annotations

import math
import random
import zipfile
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

import test_initial_unknowns
from conftest import FmuDriver
from cosim import fmi3
from cosim.build import discover_models
from fmi3_driver import Fmu3Driver

MODELS = sorted(discover_models())
#: parameters beside the defaults for the bit-for-bit comparison (paths the defaults skip)
TWIN_PARAMETERS = {
    "DCMotor": [{}, {"L": 0.0, "integrator": 0.0}],
    "Sensor": [{"noise_std": 0.05, "counts_per_rev": 4096.0, "delay_samples": 1.0}],
    "AFSMC": [{}, {"estimator": 0.0, "load_input": 0.0, "u_max": 5.0}],
    "SineSignal": [{"frequency": 3.0, "phase": 0.3}],
    "TableSignal": [{"table": "0 1; 0.2 3; 0.3 -1"}, {"table": "0 1; 0.2 3; 0.3 -1", "hold": 1.0}],
    "ConstantSignal": [{"value": 1.5}],
    "StepSignal": [{"step_time": 0.3, "before": -1.0, "after": 2.0}],
}


def _tree(el):
    return el.tag, el.attrib, [_tree(c) for c in el]


def _root(path):
    with zipfile.ZipFile(path) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


@pytest.mark.parametrize("model", MODELS)
def test_fmi3_fmu_is_valid_and_declares_what_fmi2_declares(model, fmu_path, fmu3_path):
    path3 = fmu3_path(model)
    assert path3.name == f"{model}_fmi3.fmu"
    assert validate_fmu(str(path3)) == []
    root2, root3 = _root(fmu_path(model)), _root(path3)
    assert root3.get("fmiVersion") == "3.0"
    assert root3.get("instantiationToken") == fmi3.instantiation_token(root2.get("guid"))
    cs2, cs3 = root2.find("CoSimulation"), root3.find("CoSimulation")
    assert cs3.get("modelIdentifier") == f"{model}_fmi3"
    assert cs3.get("needsExecutionTool") == "false"
    for old, new in (("canGetAndSetFMUstate", "canGetAndSetFMUState"), ("canSerializeFMUstate", "canSerializeFMUState"),
                     ("canHandleVariableCommunicationStepSize", "canHandleVariableCommunicationStepSize")):
        assert cs3.get(new) == cs2.get(old), new
    assert root3.find("DefaultExperiment").attrib == root2.find("DefaultExperiment").attrib

    md2, md3 = read_model_description(str(fmu_path(model))), read_model_description(str(path3))
    independent = [v for v in md3.modelVariables if v.causality == "independent"]
    assert [(v.name, v.type, v.unit) for v in independent] == [("time", "Float64", "s")]
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables if v.causality != "independent"}
    assert list(v3) == list(v2)
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    for name, a in v2.items():
        b = v3[name]
        assert types[a.type] == b.type, name
        for attr in ("valueReference", "causality", "variability", "initial", "description", "unit", "min", "max",
                     "nominal", "start"):
            assert getattr(a, attr) == getattr(b, attr), f"{model}.{name}: {attr}"
        assert (a.declaredType and a.declaredType.name) == (b.declaredType and b.declaredType.name), name
    # exclusive bounds: the vendor annotation carried over (FMI 3.0 Annotation type=)
    for sv2 in root2.find("ModelVariables"):
        tool = sv2.find("Annotations/Tool[@name='servo-cosim']/Range")
        var3 = root3.find(f"ModelVariables/*[@name='{sv2.get('name')}']")
        range3 = var3.find("Annotations/Annotation[@type='servo-cosim']/Range")
        assert (tool is None) == (range3 is None) and (tool is None or tool.attrib == range3.attrib)

    def structure(unknowns):
        return [(u.variable.name, None if u.dependencies is None else [d.name for d in u.dependencies],
                 u.dependenciesKind) for u in unknowns]
    assert structure(md3.outputs) == structure(md2.outputs)
    assert structure(md3.initialUnknowns) == structure(md2.initialUnknowns)
    units2 = {u.get("name"): u for u in root2.find("UnitDefinitions")}
    for unit in root3.find("UnitDefinitions"):
        if unit.get("name") in units2:
            assert _tree(unit) == _tree(units2[unit.get("name")])
    with zipfile.ZipFile(path3) as zf:
        names = zf.namelist()
        html = zf.read("documentation/index.html").decode()
    folder = fmi3.platform_folder()
    assert f"binaries/{folder}/{model}_fmi3.so" in names and f"binaries/{folder}/{model}_fmi3_python.so" in names
    assert not [n for n in names if n.startswith(("binaries/linux64", "binaries/win64"))]
    assert "fmi2" not in html and "fmi3ExitInitializationMode" in html


@pytest.mark.parametrize("model", MODELS)
def test_simulate_fmu_runs_each_alone_from_its_start_time(model, fmu3_path):
    start = {"SineSignal": {"frequency": 1.0, "amplitude": 2.0}}.get(model, {})
    result = fmpy.simulate_fmu(str(fmu3_path(model)), start_time=0.25, stop_time=0.3, step_size=1e-3,
                               output_interval=1e-3, start_values=start)
    assert len(result) == 51 and result["time"][0] == 0.25
    for name in result.dtype.names:
        assert np.all(np.isfinite(result[name])), name
    if model == "SineSignal":       # y(t0) = 2 sin(2 pi 0.25): the start time reached the model
        assert result["y"][0] == pytest.approx(2.0, abs=1e-12)
        assert result["y"][-1] == pytest.approx(2.0 * math.sin(2 * math.pi * 0.3), abs=1e-12)


def _drive(driver, parameters, inputs, h, start_time):
    outputs = [v.name for v in driver.md.modelVariables if v.causality == "output"]
    driver.fmu.setupExperiment(startTime=start_time)
    driver.fmu.enterInitializationMode()
    for name, value in parameters.items():
        if isinstance(value, str):
            driver.fmu.setString([driver.vr[name]], [value])
        else:
            driver.set({name: value})
    rows = [driver.get(outputs)]
    driver.fmu.exitInitializationMode()
    t = start_time
    for values in inputs:
        driver.set(values)
        rows.append(driver.get(outputs))
        driver.step(t, h)
        t += h
        rows.append(driver.get(outputs))
    return outputs, rows


@pytest.mark.parametrize("model", MODELS)
def test_fmi2_and_fmi3_give_the_same_bits(model, fmu_path, fmu3_path):
    md = read_model_description(str(fmu_path(model)))
    input_names = [v.name for v in md.modelVariables if v.causality == "input"]
    rng = random.Random(model)
    scale = {"theta_ref": 0.1, "theta": 0.1, "theta_in": 0.1, "u": 5.0}
    inputs = [{n: rng.uniform(-1.0, 1.0) * scale.get(n, 1.0) for n in input_names} for _ in range(300)]
    for parameters in TWIN_PARAMETERS.get(model, [{}]):
        two, three = FmuDriver(fmu_path(model)), Fmu3Driver(fmu3_path(model))
        try:
            names2, rows2 = _drive(two, parameters, inputs, 1e-3, 0.125)
            names3, rows3 = _drive(three, parameters, inputs, 1e-3, 0.125)
        finally:
            two.close()
            three.close()
        assert names2 == names3
        a, b = np.array(rows2), np.array(rows3)
        assert a.tobytes() == b.tobytes(), (f"{model} {parameters}: FMI 3.0 differs from FMI 2.0 at "
                                            f"{np.argwhere(a != b)[:3].tolist()}")
        assert np.abs(a).max() > 0, "every output is 0 throughout: nothing compared"


@pytest.mark.parametrize("model", MODELS)
def test_fmi3_initial_unknowns_by_perturbation(model, fmu3_path, monkeypatch):
    monkeypatch.setattr(test_initial_unknowns, "FmuDriver", Fmu3Driver)
    test_initial_unknowns.test_initial_unknowns_depend_on_what_the_fmu_computes(model, fmu3_path)


@pytest.mark.parametrize("model", [m for m in MODELS if not m.endswith("Signal")])
def test_fmi3_output_dependencies_by_perturbation(model, fmu3_path, monkeypatch):
    monkeypatch.setattr(test_initial_unknowns, "FmuDriver", Fmu3Driver)
    test_initial_unknowns.test_outputs_at_a_communication_point_depend_on_the_declared_inputs(model, fmu3_path)


@pytest.mark.parametrize("model", ["DCMotor", "AFSMC", "Sensor"])
def test_fmi3_fmu_state_get_set_and_serialize(model, fmu3_path):
    """fmi3GetFMUState / fmi3SetFMUState and the serialised state (the slave's state and the
    FMU's time): the steps after a restore repeat the steps after the save, bit for bit,
    also from a state deserialised into another instance."""
    params = {"Sensor": {"noise_std": 0.1}}.get(model, {})
    d, e = Fmu3Driver(fmu3_path(model)), Fmu3Driver(fmu3_path(model))
    try:
        inputs = [v.name for v in d.md.modelVariables if v.causality == "input"]
        outputs = [v.name for v in d.md.modelVariables if v.causality == "output"]
        rng = random.Random(7)
        seq = [{n: rng.uniform(-0.1, 0.1) for n in inputs} for _ in range(60)]
        for drv in (d, e):
            drv.initialize(parameters=params, start_time=0.5)

        def run(drv, t0, part):
            rows, t = [], t0
            for values in part:
                drv.set(values)
                drv.step(t, 1e-3)
                t += 1e-3
                rows.append(drv.get(outputs + ["time"]))
            return rows
        run(d, 0.5, seq[:20])
        t_save = d.get(["time"])[0]
        state = d.slave.getFMUState()
        blob = d.slave.serializeFMUState(state)
        after = run(d, t_save, seq[20:])
        d.slave.setFMUState(state)
        assert d.get(["time"]) == [t_save]
        assert run(d, t_save, seq[20:]) == after
        other = e.slave.deserializeFMUState(blob)
        e.slave.setFMUState(other)
        assert run(e, t_save, seq[20:]) == after
        d.slave.freeFMUState(state)
        e.slave.freeFMUState(other)
    finally:
        d.close()
        e.close()
