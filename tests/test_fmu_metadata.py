"""What a user of another FMI tool relies on, for every FMU in fmu_sources/ (each built):
DefaultExperiment = the paper scenario (0 to 10 s, 1 ms), a unit (declared in
UnitDefinitions) on every Real and a description on every variable, a description that
says what the FMU needs at run time (Python, numpy), documentation/index.html with the
variables and the run-time requirements, and fmpy's validation passing."""
from __future__ import annotations

import sys
import zipfile
from xml.etree import ElementTree as ET

import pytest
from fmpy.validation import validate_fmu

from cosim.build import discover_models

MODELS = sorted(discover_models())


@pytest.mark.parametrize("model", MODELS)
def test_fmu_metadata(model, fmu_path):
    path = fmu_path(model)
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
        html = zf.read("documentation/index.html").decode()
    de = root.find("DefaultExperiment")
    assert (float(de.get("startTime")), float(de.get("stopTime")), float(de.get("stepSize"))) == (0.0, 10.0, 1e-3)
    description = root.get("description", "")
    assert len(description) > 40
    assert "Python" in description and "numpy" in description
    assert f"{sys.version_info.major}.{sys.version_info.minor}" in description or "(pythonfmu)" in description
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    for sv in root.find("ModelVariables"):
        name = sv.get("name")
        assert sv.get("description"), f"{model}.{name} has no description"
        real = sv.find("Real")
        if real is not None:
            assert real.get("unit") in units, f"{model}.{name}: unit {real.get('unit')!r} not declared"
        assert name in html, f"{model}.{name} is not documented in index.html"
    for u in root.find("UnitDefinitions"):
        if u.get("name") not in ("1", ""):
            assert u.find("BaseUnit") is not None, u.get("name")
    outputs = root.find("ModelStructure/Outputs")
    assert len(outputs) > 0 and len(root.find("ModelStructure/InitialUnknowns")) == len(outputs)
    assert "Run-time requirements" in html and "numpy" in html and "Python" in html
    assert "Default experiment" in html and "stop 10.0 s" in html


@pytest.mark.parametrize("model", MODELS)
def test_importers_see_no_external_tool_dependencies_and_exclusive_bounds(model, fmu_path):
    """PyFMI refuses needsExecutionTool="true" and warns without output dependencies: the
    FMUs declare needsExecutionTool="false", a dependencies list on every output (only
    inputs in it), and every exclusive bound of a parameter as a vendor annotation beside
    its inclusive min/max, so a master can refuse the bound value itself before a run."""
    from fmu_sources.servo.parameters import Parameter  # noqa: F401  (the table the FMUs use)
    from cosim.build import _model_class

    path = fmu_path(model)
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"
    variables = list(root.find("ModelVariables"))
    inputs = {str(i) for i, sv in enumerate(variables, 1) if sv.get("causality") == "input"}
    for unknown in root.find("ModelStructure/Outputs"):
        deps = unknown.get("dependencies")
        assert deps is not None, f"{model}: output #{unknown.get('index')} has no dependencies attribute"
        assert set(deps.split()) <= inputs
    cls = _model_class(model)
    by_name = {sv.get("name"): sv for sv in variables}
    for p in cls.PARAMETERS:
        tool = by_name[p.name].find("Annotations/Tool[@name='servo-cosim']/Range")
        exclusive = (p.low is not None and not p.low_inclusive) or (p.high is not None and not p.high_inclusive)
        if not exclusive:
            assert tool is None, f"{model}.{p.name}: annotation on an inclusive range"
            continue
        assert tool is not None, f"{model}.{p.name} ({p.range_text()}): exclusive bound not annotated"
        assert (tool.get("minExclusive") == "true") == (p.low is not None and not p.low_inclusive)
        assert (tool.get("maxExclusive") == "true") == (p.high is not None and not p.high_inclusive)
