"""SSP 1.0 export and import of a System (``cosim export-ssp``, ``cosim run --system X.ssp``).

Export (:func:`export_ssp`) writes an ``.ssp`` zip holding ``SystemStructure.ssd`` and every
FMU under ``resources/`` (one file per distinct FMU). Each instance becomes an
``ssd:Component`` with its Real inputs/outputs as connectors and its parameter values
inline (``ssd:ParameterBindings/ssd:ParameterValues/ssv:ParameterSet``). Each built-in
signal source becomes a component running one of the project's signal FMUs
(``SineSignal``, ``StepSignal``, ``RampSignal``, ``ConstantSignal``, ``TableSignal``) whose
outputs ``y``, ``dy``, ``d2y`` are connected to the targets of derivative order 0, 1, 2.
``ssd:DefaultExperiment`` carries start and stop time and, as libcosim reads it, the step
as ``osp:Algorithm/osp:FixedStepAlgorithm/@baseStepSize``.

Every name the SSD gives (the SSD itself, the system, each component) is an identifier
``^[a-zA-Z][a-zA-Z0-9_]*$`` (:func:`identifier`), as OMSimulator requires; where that changes a
name (the system's name ``"paper scenario: ..."``, an instance ``"plant 2"``), the original is
kept in the element's ``description`` attribute. The system's ``ssd:Annotations`` hold, in
this order, OMSimulator's ``org.openmodelica`` annotation
(``oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster``, the step again;
OMSimulator reads only the first annotation there and creates no system without it) and
ours, of type ``org.servo-cosim``, which keeps what SSP has no place for (coupling algorithm,
order, metrics, figures, which components are signal sources, the instance name of each
component) so that the import restores the system. (OMSimulator refuses an SSD with a
top-level ``ssd:Annotations`` block; archives of earlier versions had ours there, and the
import still reads it.)

Import (:func:`import_ssp`) extracts the archive, refusing entries with absolute paths,
``..`` components or links, into a cache folder keyed by the archive's sha256 (the FMU
paths stay valid for as long as the cache exists), validates the SSD against the SSP 1.0
schemas shipped with fmpy, and builds a :class:`~cosim.system.System`. Signal components
listed in the annotation become built-in sources again (``signal_fmus=False``, the
default: results have the same columns as the original run) or stay FMU instances
(``signal_fmus=True``). An SSD without the annotation is imported generically, with the
``jacobi`` algorithm (the coupling of libcosim's fixed-step algorithm).

Coupling: libcosim and Ecos step every component from the values after the previous step
(our ``jacobi``); OMSimulator's fixed-step master (``oms-ma``) feeds an output that depends
directly on an input within the step, in the order of the dependency graph (our
``gauss-seidel``); our master uses the algorithm stored in the annotation.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Mapping

from .errors import ConfigError
from .fmu_loader import check_archive, check_member_name, safe_extract
from .system import system_from_dict

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "servo": "urn:servo-cosim:ssp",
}
SERVO_ANNOTATION = "org.servo-cosim"
OSP_ANNOTATION = "com.opensimulationplatform"
OMS_ANNOTATION = "org.openmodelica"
#: OMSimulator's fixed-step master for weakly coupled (co-simulation) systems
OMS_FIXED_STEP_MASTER = "oms-ma"
#: what OMSimulator accepts as a model, system or component name
IDENTIFIER = re.compile(r"[a-zA-Z][a-zA-Z0-9_]*\Z")
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"

#: built-in source kind -> (signal FMU model, {spec field: FMU parameter})
SIGNAL_MODELS = {
    "sine": ("SineSignal", {"amplitude": "amplitude", "frequency": "frequency", "phase": "phase", "offset": "offset"}),
    "step": ("StepSignal", {"time": "step_time", "before": "before", "after": "after"}),
    "ramp": ("RampSignal", {"start": "start", "slope": "slope", "offset": "offset", "stop": "stop"}),
    "constant": ("ConstantSignal", {"value": "value"}),
    "table": ("TableSignal", {}),
}
ORDER_OUTPUT = {0: "y", 1: "dy", 2: "d2y"}
OUTPUT_ORDER = {v: k for k, v in ORDER_OUTPUT.items()}


def _q(prefix: str, name: str) -> str:
    return f"{{{NS[prefix]}}}{name}"


def _num(v: float) -> str:
    return repr(float(v))


# ---------------------------------------------------------------------------- export
def signal_models(system) -> list[str]:
    """The signal FMU models the export of ``system`` needs; ConfigError for a source kind
    that has no signal FMU (multisine, moves: the master computes them)."""
    for i, s in enumerate(system.sources, start=1):
        if s.spec["kind"] not in SIGNAL_MODELS:
            raise ConfigError(f"export-ssp: source #{i} is a {s.spec['kind']} source, which has no signal FMU "
                              f"(exportable kinds: {', '.join(SIGNAL_MODELS)})")
    return sorted({SIGNAL_MODELS[s.spec["kind"]][0] for s in system.sources})


def _source_parameters(spec: Mapping[str, Any], base_dir) -> dict:
    kind = spec["kind"]
    if kind == "table":
        from fmu_sources.servo.signal_shapes import format_table
        from .signals import make_signal
        sig = make_signal(spec, base_dir)
        return {"hold": 1.0 if sig.interpolation == "hold" else 0.0,
                "table": format_table(sig.times.tolist(), sig.values.tolist())}
    names = SIGNAL_MODELS[kind][1]
    params = {}
    for field, value in spec.items():
        if field == "kind":
            continue
        if field == "stop" and value is None:
            continue
        params[names[field]] = float(value)
    return params


def identifier(name: str, used: set | frozenset = frozenset()) -> str:
    """``name`` as an identifier ``^[a-zA-Z][a-zA-Z0-9_]*$`` not in ``used``.

    An identifier is kept as it is; otherwise every run of other characters becomes one
    ``_`` (``"paper scenario: DC motor"`` -> ``paper_scenario_DC_motor``), a name that does
    not start with a letter gets ``x`` in front (``"2nd"`` -> ``x2nd``), an empty result is
    ``x``, and ``_2``, ``_3``, ... are appended until the name is not in ``used``.
    """
    base = name if IDENTIFIER.match(name) else re.sub(r"[^a-zA-Z0-9]+", "_", name).strip("_")
    if not base[:1].isascii() or not base[:1].isalpha():
        base = "x" + base
    candidate, k = base, 2
    while candidate in used:
        candidate, k = f"{base}_{k}", k + 1
    return candidate


def element_names(system) -> tuple[dict, list]:
    """SSD names: instance -> component name, and the names of the signal components
    (``source<i>_<kind>``), all identifiers and distinct."""
    used: set = set()
    instances = {}
    for name in system.instances:
        instances[name] = identifier(name, used)
        used.add(instances[name])
    sources = []
    for i, s in enumerate(system.sources, start=1):
        sources.append(identifier(f"source{i}_{s.spec['kind']}", used))
        used.add(sources[-1])
    return instances, sources


def export_ssp(system, fmu_paths: Mapping[str, Path], signal_fmus: Mapping[str, Path], out: str | Path) -> Path:
    """Write ``system`` as an SSP 1.0 archive ``out``.

    ``fmu_paths``: instance -> FMU file (``cosim.master.resolve_fmus``); ``signal_fmus``:
    signal model name -> FMU file for the models :func:`signal_models` lists.
    """
    from lxml import etree
    from .fmu_loader import ModelInfo

    system.validate()
    out = Path(out)
    models = {n: ModelInfo.read(p) for n, p in fmu_paths.items()}
    files: dict[str, str] = {}      # sha256 -> resource name
    contents: dict[str, Path] = {}  # resource name -> FMU file

    def resource(path: Path, stem: str) -> str:
        digest = ModelInfo.read(path).sha256
        if digest not in files:
            name = f"resources/{stem}.fmu"
            k = 2
            while name in contents:
                name, k = f"resources/{stem}_{k}.fmu", k + 1
            files[digest] = name
            contents[name] = Path(path)
        return files[digest]

    title = system.name or "system"
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=dict(NS),
                         version="1.0", name=identifier(title))
    if root.get("name") != title:
        root.set("description", title)
    sysel = etree.SubElement(root, _q("ssd", "System"), name="system")
    elements = etree.SubElement(sysel, _q("ssd", "Elements"))
    element_of, source_elements = element_names(system)

    def component(name: str, source: str, info, params: Mapping[str, Any], title: str):
        comp = etree.SubElement(elements, _q("ssd", "Component"), name=name, type=FMU_TYPE, source=source)
        if title != name:
            comp.set("description", title)
        conns = etree.SubElement(comp, _q("ssd", "Connectors"))
        for kind, names in (("input", info.inputs), ("output", info.outputs)):
            for v in names:
                c = etree.SubElement(conns, _q("ssd", "Connector"), name=v, kind=kind)
                etree.SubElement(c, _q("ssc", "Real"))
        if params:
            pb = etree.SubElement(etree.SubElement(comp, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding"))
            pv = etree.SubElement(pb, _q("ssd", "ParameterValues"))
            ps = etree.SubElement(pv, _q("ssv", "ParameterSet"), version="1.0", name="parameters")
            plist = etree.SubElement(ps, _q("ssv", "Parameters"))
            for p, value in params.items():
                pe = etree.SubElement(plist, _q("ssv", "Parameter"), name=p)
                vtype = info.variables[p].type if p in info.variables else "Real"
                if isinstance(value, bool) or vtype == "Boolean":
                    etree.SubElement(pe, _q("ssv", "Boolean"), value="true" if value else "false")
                elif vtype == "Integer":
                    etree.SubElement(pe, _q("ssv", "Integer"), value=str(int(value)))
                elif vtype == "String":
                    etree.SubElement(pe, _q("ssv", "String"), value=str(value))
                else:
                    etree.SubElement(pe, _q("ssv", "Real"), value=_num(value))

    def endpoint(ref: str) -> tuple:
        instance, variable = ref.split(".", 1)
        return element_of[instance], variable

    for name, spec in system.instances.items():
        path = Path(fmu_paths[name])
        component(element_of[name], resource(path, models[name].model_identifier), models[name], spec.parameters,
                  name)
    links = [(endpoint(c.source), endpoint(c.target)) for c in system.connections]
    source_info = []
    for sname, s in zip(source_elements, system.sources):
        model = SIGNAL_MODELS[s.spec["kind"]][0]
        if model not in signal_fmus:
            raise ConfigError(f"export-ssp: no FMU for signal model {model}")
        info = ModelInfo.read(signal_fmus[model])
        component(sname, resource(Path(signal_fmus[model]), model), info, _source_parameters(s.spec, system.base_dir),
                  sname)
        for tgt, order in s.targets.items():
            links.append(((sname, ORDER_OUTPUT[int(order)]), endpoint(tgt)))
        spec = dict(s.spec)
        if spec.get("kind") == "table":
            spec.pop("file", None)
        source_info.append({"component": sname, "spec": spec, "targets": dict(s.targets)})
    cel = etree.SubElement(sysel, _q("ssd", "Connections"))
    for (ae, ac), (be, bc) in links:
        etree.SubElement(cel, _q("ssd", "Connection"), startElement=ae, startConnector=ac, endElement=be,
                         endConnector=bc)

    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_num(system.start_time),
                          stopTime=_num(system.stop_time))
    ann = etree.SubElement(etree.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"), type=OSP_ANNOTATION)
    # libcosim reads every child of osp:Algorithm, attributes included: declare no namespace there
    alg = etree.SubElement(ann, _q("osp", "Algorithm"))
    etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=_num(system.step))

    d = system.to_dict()
    extra = {k: d[k] for k in ("name", "algorithm", "order", "metrics", "figures", "step") if k in d}
    extra["sources"] = source_info
    extra["instances"] = {element: instance for instance, element in element_of.items()}
    annotations = etree.SubElement(sysel, _q("ssd", "Annotations"))
    # OMSimulator reads the first annotation only: its own goes first
    oms = etree.SubElement(etree.SubElement(annotations, _q("ssc", "Annotation"), type=OMS_ANNOTATION),
                           _q("oms", "Annotations"))
    etree.SubElement(etree.SubElement(oms, _q("oms", "SimulationInformation")), _q("oms", "FixedStepMaster"),
                     description=OMS_FIXED_STEP_MASTER, stepSize=_num(system.step))
    ours = etree.SubElement(annotations, _q("ssc", "Annotation"), type=SERVO_ANNOTATION)
    etree.SubElement(ours, _q("servo", "System")).text = json.dumps(extra, sort_keys=True)

    validate_ssd(root)
    ssd = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    from .output import atomic_target
    with atomic_target(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_NAME, ssd)
        for name in sorted(contents):
            zf.write(contents[name], name)
    return out


def validate_ssd(root) -> None:
    """Validate an SSD tree (lxml element) against the SSP 1.0 schemas shipped with fmpy."""
    from fmpy.ssp.ssd import validate_tree
    try:
        validate_tree(root, "SystemStructureDescription.xsd")
    except Exception as e:
        raise ConfigError(" ".join(str(e).split())) from None


# ---------------------------------------------------------------------------- import
def ssp_cache_dir() -> Path:
    env = os.environ.get("COSIM_SSP_CACHE")
    if env:
        return Path(env)
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "servo-cosim" / "ssp"


def extract_ssp(path: str | Path, cache: Path | None = None) -> Path:
    """Extract ``path`` safely into ``cache/<sha256>`` (reused if present); return that folder."""
    path = Path(path)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as e:
        raise ConfigError(f"cannot read SSP file {path}: {e.strerror or e}")
    cache = Path(cache) if cache else ssp_cache_dir()
    dest = cache / digest
    if (dest / SSD_NAME).is_file():
        return dest
    members = check_archive(path, "SSP archive")      # names, links, entry count, size cap
    if SSD_NAME not in {i.filename for i, _ in members}:
        raise ConfigError(f"{path.name}: no {SSD_NAME} in the archive")
    cache.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{digest[:12]}_", dir=cache))
    try:
        safe_extract(path, tmp, "SSP archive")
        try:
            os.replace(tmp, dest)
        except OSError:  # extracted concurrently by another process: use theirs
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest


def _parameter_value(param) -> Any:
    for t in ("Real", "Integer", "Boolean", "String"):
        el = param.find(_q("ssv", t))
        if el is not None:
            v = el.get("value")
            if t == "Real":
                return float(v)
            if t == "Integer":
                return int(v)
            if t == "Boolean":
                return v.strip().lower() in ("true", "1")
            return v
    raise ConfigError(f"parameter {param.get('name')!r}: unsupported type")


def _parameter_set(ps) -> dict:
    return {p.get("name"): _parameter_value(p) for p in ps.findall(f"{_q('ssv', 'Parameters')}/{_q('ssv', 'Parameter')}")}


def _renamed(ref: str, names: Mapping[str, str]) -> str:
    """``component.variable`` with the component's instance name."""
    element, variable = ref.split(".", 1)
    return f"{names.get(element, element)}.{variable}"


def _instance_names(mapping, components: Mapping[str, Any], path: Path) -> dict:
    """The annotation's component -> instance names, checked: a dict of strings whose keys
    are components of the SSD and whose values are distinct (else ConfigError)."""
    if not mapping:
        return {}
    if not isinstance(mapping, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in mapping.items()):
        raise ConfigError(f"{path.name}: the {SERVO_ANNOTATION} annotation's 'instances' must map component names "
                          "to instance names")
    mapping = {k: v for k, v in mapping.items() if k in components}
    names = [mapping.get(n, n) for n in components]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ConfigError(f"{path.name}: the {SERVO_ANNOTATION} annotation gives two components the instance "
                          f"name {clash[0]!r}")
    return mapping


def import_ssp(path: str | Path, signal_fmus: bool = False, cache: Path | None = None):
    """Load an SSP file as a :class:`~cosim.system.System` (see the module docstring)."""
    from lxml import etree

    path = Path(path)
    folder = extract_ssp(path, cache)
    try:
        root = etree.parse(str(folder / SSD_NAME)).getroot()
    except etree.XMLSyntaxError as e:
        raise ConfigError(f"{path.name}: {SSD_NAME} is not well-formed XML: {e}") from None
    validate_ssd(root)
    sysel = root.find(_q("ssd", "System"))
    extra: dict = {}
    path_ = f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"
    for ann in root.findall(path_) + sysel.findall(path_):    # top level: archives of earlier versions
        if ann.get("type") == SERVO_ANNOTATION:
            el = ann.find(_q("servo", "System"))
            extra = json.loads(el.text) if el is not None and el.text else {}
    start, stop, step = 0.0, None, extra.get("step")
    de = root.find(_q("ssd", "DefaultExperiment"))
    if de is not None:
        start = float(de.get("startTime", 0.0))
        stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
        fs = de.find(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}/{_q('osp', 'Algorithm')}/"
                     f"{_q('osp', 'FixedStepAlgorithm')}")
        if fs is not None:
            step = float(fs.get("baseStepSize"))
    if stop is None or step is None:
        raise ConfigError(f"{path.name}: the SSD needs DefaultExperiment/@stopTime and a step size "
                          "(osp:FixedStepAlgorithm/@baseStepSize)")

    instances: dict = {}
    for comp in sysel.findall(f"{_q('ssd', 'Elements')}/{_q('ssd', 'Component')}"):
        name, source = comp.get("name"), comp.get("source")
        if comp.get("type", FMU_TYPE) != FMU_TYPE:
            raise ConfigError(f"{path.name}: component {name!r} is of type {comp.get('type')!r}; only FMUs are supported")
        fmu = check_member_name(zipfile.ZipInfo(source), path)
        params: dict = {}
        for pb in comp.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
            if pb.get("source"):
                ssv = folder.joinpath(*check_member_name(zipfile.ZipInfo(pb.get("source")), path).parts)
                ps = etree.parse(str(ssv)).getroot()
                from fmpy.ssp.ssd import validate_tree
                validate_tree(ps, "SystemStructureParameterValues.xsd")
            else:
                ps = pb.find(f"{_q('ssd', 'ParameterValues')}/{_q('ssv', 'ParameterSet')}")
            if ps is not None:
                params.update(_parameter_set(ps))
        instances[name] = {"fmu": str(folder.joinpath(*fmu.parts)), "parameters": params}
    connections = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
                   for c in sysel.findall(f"{_q('ssd', 'Connections')}/{_q('ssd', 'Connection')}")]

    sources = []
    if not signal_fmus:
        for info in extra.get("sources", []):
            comp = info["component"]
            spec = dict(info["spec"])
            params = instances.pop(comp)["parameters"]
            if spec["kind"] == "table":   # the table travels as the FMU's String parameter
                from fmu_sources.servo.signal_shapes import parse_table
                times, values = parse_table(params["table"])
                csv = folder / f"table_{comp}.csv"
                if not csv.exists():
                    csv.write_text("time,value\n" + "".join(f"{t!r},{v!r}\n" for t, v in zip(times, values)))
                spec["file"] = str(csv)
            else:
                fields = SIGNAL_MODELS[spec["kind"]][1]
                for field, pname in fields.items():
                    if pname in params:
                        spec[field] = params[pname]
            targets = {f"{ee}.{ec}": OUTPUT_ORDER[sc] for se, sc, ee, ec in connections if se == comp}
            connections = [c for c in connections if c[0] != comp]
            sources.append({**spec, "targets": targets})
    renamed = _instance_names(extra.get("instances"), instances, path)
    if renamed:      # component name -> the instance name it was exported from
        instances = {renamed.get(n, n): v for n, v in instances.items()}
        connections = [(renamed.get(a, a), b, renamed.get(c, c), e) for a, b, c, e in connections]
        for source in sources:
            source["targets"] = {_renamed(t, renamed): o for t, o in source["targets"].items()}
    d = {"start_time": start, "stop_time": stop, "step": step,
         "algorithm": extra.get("algorithm", "jacobi"), "instances": instances,
         "connections": [{"from": f"{a}.{b}", "to": f"{c}.{e}"} for a, b, c, e in connections],
         "sources": sources}
    for k in ("name", "metrics", "figures"):
        if k in extra:
            d[k] = extra[k]
    order = extra.get("order")
    if order is not None and sorted(order) == sorted(instances):
        d["order"] = order
    try:
        return system_from_dict(d, base_dir=folder)
    except ConfigError as e:
        raise ConfigError(f"{path.name}: {e}") from None
