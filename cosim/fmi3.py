"""FMI 3.0 variants of the FMUs, from the same slave classes as the FMI 2.0 ones.

An FMI 3.0 FMU is the FMI 2.0 FMU's archive (built by pythonfmu's builder and the project's
post-processing, :mod:`cosim.build`) turned into FMI 3.0 here:

* :func:`model_description` converts the FMI 2.0 ``modelDescription.xml``, which the slave
  class generated from its declarations (``ServoSlave.to_xml``: units, min/max/nominal,
  causality/variability/initial, descriptions, ModelStructure dependencies, default
  experiment), into FMI 3.0 element by element: the same variables with the same value
  references and attributes (``Real`` -> ``Float64``, ``Integer`` -> ``Int32``; a String's
  start as ``<Start value>``; vendor annotations as ``<Annotation type>``), the dependency
  indices as value references, plus the independent variable ``time`` and an
  ``instantiationToken`` derived from the FMI 2.0 GUID. Nothing is declared twice: a variable
  or a dependency changes in the slave class and both versions follow.
* :func:`convert_entries` replaces pythonfmu's FMI 2.0 binaries by this project's FMI 3.0
  binary, ``cosim/shim/fmi3_shim.c`` (the front: finds and starts Python as the FMI 2.0 shim
  does, ``python_runtime.h``) and ``cosim/shim/fmi3_bridge.c`` (FMI 3.0 Co-Simulation over the
  same pythonfmu slave object), and adds ``resources/fmi3.json``, what the bridge needs to
  find and check the slave.

Names: ``AFSMC.fmu`` (FMI 2.0, modelIdentifier ``AFSMC``) and ``AFSMC_fmi3.fmu`` (FMI 3.0,
modelIdentifier ``AFSMC_fmi3``) sit side by side in one folder and in one process.
"""
from __future__ import annotations

import json
import platform
import sys
import uuid
from pathlib import Path
from typing import Optional
from xml.etree.ElementTree import Element, SubElement, fromstring

from .errors import BuildError

SHIM_DIR = Path(__file__).resolve().parent / "shim"
FRONT_SOURCE = SHIM_DIR / "fmi3_shim.c"
BRIDGE_SOURCE = SHIM_DIR / "fmi3_bridge.c"
#: every file that goes into the FMI 3.0 binaries (hashed into the source digest)
SOURCES = (FRONT_SOURCE, BRIDGE_SOURCE, SHIM_DIR / "fmi3_types.h", SHIM_DIR / "python_runtime.h")
#: file name and modelIdentifier of a model's FMI 3.0 FMU: the model's name and this
SUFFIX = "_fmi3"
CONFIG = "resources/fmi3.json"
TIME_DESCRIPTION = "simulation time (the independent variable)"
_TOKEN_NAMESPACE = uuid.UUID("0c0ae7f2-39a4-4f57-9d0c-5d7a4b3e6f31")

#: FMI 2.0 CoSimulation attribute -> its FMI 3.0 name (None: dropped when "false", refused
#: when "true": the FMI 3.0 binary does not do it)
_CS_ATTRIBUTES = {
    "modelIdentifier": "modelIdentifier",
    "needsExecutionTool": "needsExecutionTool",
    "canHandleVariableCommunicationStepSize": "canHandleVariableCommunicationStepSize",
    "canBeInstantiatedOnlyOncePerProcess": "canBeInstantiatedOnlyOncePerProcess",
    "canGetAndSetFMUstate": "canGetAndSetFMUState",
    "canSerializeFMUstate": "canSerializeFMUState",
    "canInterpolateInputs": None,
    "canRunAsynchronuously": None,
    "providesDirectionalDerivative": None,
    "canNotUseMemoryManagementFunctions": "",      # FMI 3.0 has no memory callbacks: dropped
    "maxOutputDerivativeOrder": None,
}
_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def model_identifier(model: str) -> str:
    return model + SUFFIX


def fmu_name(model: str) -> str:
    return model_identifier(model) + ".fmu"


def platform_folder() -> Optional[str]:
    """The FMI 3.0 binaries folder of this machine (``x86_64-linux``), or None where the
    FMI 3.0 binary is not built (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    machine = {"AMD64": "x86_64", "arm64": "aarch64"}.get(platform.machine(), platform.machine())
    return f"{machine}-linux"


def instantiation_token(guid: str) -> str:
    """The FMI 3.0 FMU's token: derived from the FMI 2.0 GUID (itself derived from the
    interface), so stable across builds and different from the FMI 2.0 FMU's."""
    return "{" + str(uuid.uuid5(_TOKEN_NAMESPACE, "fmi3:" + guid.strip("{}").lower())) + "}"


def _bool_text(value: str) -> str:
    return "true" if value.strip().lower() in ("true", "1") else "false"


def model_description(xml2: bytes, identifier: str) -> tuple:
    """The FMI 3.0 modelDescription (bytes) of an FMU whose FMI 2.0 one is ``xml2``, and what
    the bridge needs: ``{"instantiation_token", "time_value_reference",
    "can_get_and_set_fmu_state", "can_serialize_fmu_state"}``."""
    root2 = fromstring(xml2)
    if root2.get("fmiVersion") != "2.0":
        raise BuildError(f"{identifier}: the model description to convert is FMI {root2.get('fmiVersion')}, not 2.0")
    cs2 = root2.find("CoSimulation")
    if cs2 is None:
        raise BuildError(f"{identifier}: the FMI 2.0 model description has no CoSimulation element")
    guid = root2.get("guid") or ""
    token = instantiation_token(guid)
    attrs = {"fmiVersion": "3.0"}
    for key, value in root2.attrib.items():
        if key == "fmiVersion":
            continue
        if key == "guid":
            attrs["instantiationToken"] = token
        elif key != "numberOfEventIndicators":
            attrs[key] = value
    root = Element("fmiModelDescription", attrs)

    cs = {}
    for key, value in cs2.attrib.items():
        if key not in _CS_ATTRIBUTES:
            raise BuildError(f"{identifier}: CoSimulation attribute {key}={value!r} has no FMI 3.0 counterpart here")
        new = _CS_ATTRIBUTES[key]
        if new is None:
            if value.strip().lower() not in ("false", "0"):
                raise BuildError(f"{identifier}: CoSimulation {key}={value!r}: the FMI 3.0 binary does not provide it")
            continue
        if new:
            cs[new] = value
    cs["modelIdentifier"] = identifier
    cs.setdefault("needsExecutionTool", "false")
    cs.setdefault("canHandleVariableCommunicationStepSize", "false")
    cs.setdefault("canGetAndSetFMUState", "false")
    cs.setdefault("canSerializeFMUState", "false")
    cs.update(hasEventMode="false", providesIntermediateUpdate="false", mightReturnEarlyFromDoStep="false")
    SubElement(root, "CoSimulation", cs)

    variables2 = list(root2.find("ModelVariables") or [])
    vr_of_index = {i: int(sv.get("valueReference")) for i, sv in enumerate(variables2, start=1)}

    units2 = root2.find("UnitDefinitions")
    units = SubElement(root, "UnitDefinitions")
    names = set()
    for unit in list(units2) if units2 is not None else []:
        units.append(unit)
        names.add(unit.get("name"))
    if "s" not in names:        # the unit of time
        SubElement(SubElement(units, "Unit", {"name": "s"}), "BaseUnit", {"s": "1"})
        units[:] = sorted(units, key=lambda u: u.get("name"))

    types2 = root2.find("TypeDefinitions")
    if types2 is not None and len(types2):
        types = SubElement(root, "TypeDefinitions")
        for simple in types2:
            kind = simple[0] if len(simple) else None
            if kind is None or kind.tag not in _TYPES:
                raise BuildError(f"{identifier}: type {simple.get('name')!r} ({getattr(kind, 'tag', None)}) has no "
                                 "FMI 3.0 conversion here")
            SubElement(types, _TYPES[kind.tag] + "Type", {**simple.attrib, **kind.attrib})

    categories2 = root2.find("LogCategories")
    if categories2 is not None:
        categories = SubElement(root, "LogCategories")
        for cat in categories2:
            SubElement(categories, "Category", {k: v.replace("fmi2", "fmi3") for k, v in cat.attrib.items()})

    experiment = root2.find("DefaultExperiment")
    if experiment is not None:
        SubElement(root, "DefaultExperiment", dict(experiment.attrib))

    used = set(vr_of_index.values())
    time_vr = max(used, default=-1) + 1
    model_variables = SubElement(root, "ModelVariables")
    SubElement(model_variables, "Float64", {"name": "time", "valueReference": str(time_vr),
                                             "description": TIME_DESCRIPTION, "causality": "independent",
                                             "variability": "continuous", "unit": "s"})
    for sv in variables2:
        typed = next((c for c in sv if c.tag in _TYPES or c.tag == "Enumeration"), None)
        if typed is None or typed.tag not in _TYPES:
            raise BuildError(f"{identifier}: variable {sv.get('name')!r} ({getattr(typed, 'tag', None)}) has no "
                             "FMI 3.0 conversion here")
        attrs = dict(sv.attrib)
        start = None
        for key, value in typed.attrib.items():
            if key == "start" and typed.tag == "String":
                start = value
            elif key == "start" and typed.tag == "Boolean":
                attrs[key] = _bool_text(value)
            elif key == "derivative":
                attrs[key] = str(vr_of_index[int(value)])
            else:
                attrs[key] = value
        var = SubElement(model_variables, _TYPES[typed.tag], attrs)
        if start is not None:
            SubElement(var, "Start", {"value": start})
        annotations2 = sv.find("Annotations")
        if annotations2 is not None:
            annotations = Element("Annotations")
            for tool in annotations2:
                annotation = SubElement(annotations, "Annotation", {"type": tool.get("name", "")})
                annotation.extend(list(tool))
            var.insert(0, annotations)

    def refs(text: Optional[str]) -> Optional[str]:
        if text is None:
            return None
        return " ".join(str(vr_of_index[int(i)]) for i in text.split())

    structure2 = root2.find("ModelStructure")
    structure = SubElement(root, "ModelStructure")
    for group, tag in (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
                       ("InitialUnknowns", "InitialUnknown")):
        node = structure2.find(group) if structure2 is not None else None
        for unknown in list(node) if node is not None else []:
            attrs = {"valueReference": str(vr_of_index[int(unknown.get("index"))])}
            if unknown.get("dependencies") is not None:
                attrs["dependencies"] = refs(unknown.get("dependencies"))
            if unknown.get("dependenciesKind") is not None:
                attrs["dependenciesKind"] = unknown.get("dependenciesKind")
            SubElement(structure, tag, attrs)

    vendor = root2.find("VendorAnnotations")
    if vendor is not None and len(vendor):
        annotations = SubElement(root, "Annotations")
        for tool in vendor:
            annotation = SubElement(annotations, "Annotation", {"type": tool.get("name", "")})
            annotation.extend(list(tool))

    info = {"instantiation_token": token, "time_value_reference": time_vr,
            "can_get_and_set_fmu_state": cs["canGetAndSetFMUState"] == "true",
            "can_serialize_fmu_state": cs["canSerializeFMUState"] == "true"}
    return pretty(root), info


def pretty(root: Element) -> bytes:
    """The XML document of ``root``, tab-indented as pythonfmu writes it."""
    from xml.dom.minidom import parseString
    from xml.etree.ElementTree import tostring

    for el in root.iter():
        if el.text is not None and not el.text.strip():
            el.text = None
        if el.tail is not None and not el.tail.strip():
            el.tail = None
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="\t", encoding="UTF-8")


#: FMI 2.0 wording of the generated documentation -> FMI 3.0
_DOC_WORDS = (("fmi2Instantiate", "fmi3InstantiateCoSimulation"),
              ("fmi2ExitInitializationMode", "fmi3ExitInitializationMode"),
              ("fmi2DoStep", "fmi3DoStep"), ("fmi2Error", "fmi3Error"),
              ("The win64 binary is pythonfmu's own, without these rules.",
               "This FMI 3.0 FMU has a Linux binary only (binaries/<arch>-linux)."))


def documentation(html: str) -> str:
    """The FMI 2.0 documentation page in FMI 3.0 words."""
    for old, new in _DOC_WORDS:
        html = html.replace(old, new)
    return html


def convert_entries(entries: dict, model: str, digest: str, front: Path, bridge: Path) -> dict:
    """The archive entries of the FMI 3.0 FMU made from those of the FMI 2.0 FMU of ``model``
    (built from sources of digest ``digest``): modelDescription converted, pythonfmu's FMI 2.0
    binaries replaced by the FMI 3.0 front and bridge, ``resources/fmi3.json`` added."""
    folder = platform_folder()
    if folder is None:
        raise BuildError("FMI 3.0 FMUs are built on Linux only (their binary is this project's C wrapper)")
    identifier = model_identifier(model)
    xml, info = model_description(entries["modelDescription.xml"], identifier)
    try:
        module = entries["resources/slavemodule.txt"].decode().strip()
    except KeyError:
        raise BuildError(f"{model}: the FMI 2.0 archive has no resources/slavemodule.txt (not built by pythonfmu)") \
            from None
    if f"resources/{module}.py" not in entries:
        raise BuildError(f"{model}: the model script resources/{module}.py is missing from the archive")
    out = {name: data for name, data in entries.items()
           if not name.startswith("binaries/") and name not in ("modelDescription.xml", "resources/slavemodule.txt")}
    out["modelDescription.xml"] = xml
    out[f"binaries/{folder}/{identifier}.so"] = front.read_bytes()
    out[f"binaries/{folder}/{identifier}_python.so"] = bridge.read_bytes()
    doc = "documentation/index.html"
    if doc in out:
        out[doc] = documentation(out[doc].decode("utf-8")).encode("utf-8")
    config = {"class": model, "script": f"{module}.py",
              # unique to this build: an FMI 2.0 FMU of the same model imports its script as `module`
              "module_name": f"_cosim_fmi3_{module}_{digest[:16]}", **info}
    out[CONFIG] = (json.dumps(config, indent=2, sort_keys=True) + "\n").encode()
    return out


def system_in_version(system, fmi: int):
    """``system`` with every built-in FMU in FMI version ``fmi`` (3: ``AFSMC`` -> ``AFSMC_fmi3``;
    FMU files and names already ``<model>_fmi3`` as they are); ``system`` itself for 2."""
    if fmi == 2:
        return system
    import copy

    from .system import is_fmu_path
    out = copy.deepcopy(system)
    for spec in out.instances.values():
        if not is_fmu_path(spec.fmu) and not spec.fmu.endswith(SUFFIX):
            spec.fmu = spec.fmu + SUFFIX
    return out
