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

Import (:func:`import_ssp`, reached by ``cosim run --system X.ssp``, ``cosim.run(system=
"X.ssp")`` and ``cosim.system_files.load_system``) reads the archive as untrusted input. Every
refusal is a :class:`~cosim.errors.ConfigError` of one line that names the archive, the thing
(component, connector, parameter, annotation key) and what is allowed; the import checks:

  * the archive: a regular file (a FIFO or a device is refused before it is read) of at most
    :data:`MAX_ARCHIVE_BYTES`, hashed in chunks; its entries as every archive's
    (:func:`cosim.fmu_loader.check_archive`: no absolute path, ``..``, link or special file,
    entry count and uncompressed size capped), extracted by
    :func:`~cosim.fmu_loader.safe_extract` (a broken compressed stream names its entry);
  * ``SystemStructure.ssd``: at most :data:`MAX_XML_BYTES`, well-formed XML without a DOCTYPE
    (no entities, no network), valid against the SSP 1.0 schemas shipped with fmpy (the first
    violation is quoted); its elements are FMU components only (no sub-system, no signal
    dictionary; implementation ``any`` or ``CoSimulation``);
  * components: each name follows the name rule (:func:`cosim.boundary.check_name`) and
    appears once; ``source`` is a relative path to a file inside the archive; connectors
    are declared once;
  * parameters: inline (``ssd:ParameterValues``) or in an ``.ssv`` file that ``source`` names
    inside the archive, each set well-formed and valid against the SSV schema; no
    ``prefix``, ``ssd:ParameterMapping`` or ``sourceBase`` other than SSD; each value a
    finite Real, a 32-bit Integer, a Boolean or a String; a parameter given once per
    component (inline or across bindings);
  * connections: between components of the SSD, on connectors they declare (where they
    declare any), without transformations; an input fed twice is refused as in any system;
  * the experiment: ``DefaultExperiment/@startTime``, ``@stopTime`` and
    ``osp:FixedStepAlgorithm/@baseStepSize`` finite numbers;
  * our annotation (at most one): JSON without duplicate keys, NaN or runaway nesting,
    checked against :data:`ANNOTATION_SCHEMA` (declared as data: every type checked before
    it is used, unknown keys refused); its sources name components of the SSD, once each;
    a source's parameters are fields of its kind (they override the annotation's), a table
    source needs its String parameter ``table`` (parsed; the CSV the master reads is written
    inside the extraction folder through :func:`cosim.boundary.child`), its outputs are
    ``y``, ``dy``, ``d2y``; instance names follow the name rule and are distinct; ``order``
    lists every instance once.

The system is then built by :func:`cosim.system.system_from_dict`, as from any file. Signal
components listed in the annotation become built-in sources again (``signal_fmus=False``,
the default: results have the same columns as the original run) or stay FMU instances
(``signal_fmus=True``). An SSD without our annotation is imported generically, with the
``jacobi`` algorithm (the coupling of libcosim's fixed-step algorithm) and every component an
FMU instance, and one :class:`~cosim.errors.CosimWarning` says so.

Extraction cache: an archive is extracted into ``ssp_cache_dir()/<sha256>``
(``$COSIM_SSP_CACHE``, else ``~/.cache/servo-cosim/ssp``) through a temporary folder
``.<digest>-<pid>-*`` renamed into place, and reused while it exists (the FMU paths of the
System point into it). Every process that uses an extraction holds a shared lock on its
``.cosim-in-use`` file for its life, and each use sets the folder's mtime. The extraction of
an archive whose import is refused is removed unless another process uses it; after each
extraction the cache is pruned to ``$COSIM_SSP_CACHE_MAX_BYTES`` (default
:data:`CACHE_MAX_BYTES`, 2 GiB), least recently used first, never a folder in use; the
temporary folders of processes that no longer run (a killed extraction) are removed by the
next import.

Coupling: libcosim and Ecos step every component from the values after the previous step
(our ``jacobi``); OMSimulator's fixed-step master (``oms-ma``) feeds an output that depends
directly on an input within the step, in the order of the dependency graph (our
``gauss-seidel``); our master uses the algorithm stored in the annotation.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import shutil
import stat
import tempfile
import time
import zipfile
from pathlib import Path, PurePosixPath
from typing import Any, Mapping

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: extractions in use cannot be told apart
    fcntl = None

from .boundary import (MAX_SYSTEM_FILE_BYTES, NAME_RULE, check_name, check_regular_file, child, is_name, quote,
                       read_bytes, unique_keys)
from .errors import ConfigError, suggest, warn
from .fmu_loader import MAX_UNCOMPRESSED_BYTES, check_archive, safe_extract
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
        component(sname, resource(Path(signal_fmus[model]), info.model_identifier), info,
                  _source_parameters(s.spec, system.base_dir),
                  sname)
        for tgt, order in s.targets.items():
            links.append(((sname, ORDER_OUTPUT[int(order)]), endpoint(tgt)))
        spec = dict(s.spec)
        if spec.get("kind") == "table":     # the points travel as the parameter 'table'
            for key in ("file", "times", "values"):
                spec.pop(key, None)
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
    extra = {k: d[k] for k in ("name", "algorithm", "order", "metrics", "figures", "step", "unconnected") if k in d}
    if "limits" in d:       # JSON has no infinity: an unbounded output (inf) travels as null
        extra["limits"] = {k: (None if v == math.inf else v) for k, v in d["limits"].items()}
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


#: the SSP 1.0 schema files (fmpy's copy) -> parsed schema, read once per process
_SCHEMAS: dict = {}


def _schema(name: str):
    if name not in _SCHEMAS:
        import fmpy.ssp.ssd
        from lxml import etree
        _SCHEMAS[name] = etree.XMLSchema(file=str(Path(fmpy.ssp.ssd.__file__).parent / "schema" / name))
    return _SCHEMAS[name]


def _short_tags(text: str) -> str:
    """``{namespace}Name`` in a schema message as ``prefix:Name``."""
    for prefix, uri in NS.items():
        text = text.replace(f"{{{uri}}}", f"{prefix}:")
    return " ".join(text.split())


def schema_error(element, schema: str) -> str | None:
    """The first error of ``element`` (an lxml element, validated as a document) against the
    SSP 1.0 schema file ``schema`` (``line N: message``), or None when it is valid."""
    xsd = _schema(schema)
    if xsd.validate(element):
        return None
    errors = list(xsd.error_log)
    first = errors[0] if errors else None
    if first is None:
        return "invalid"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"line {first.line}: {_short_tags(first.message)}{more}"


def validate_ssd(root, where: str = SSD_NAME) -> None:
    """Validate an SSD tree (lxml element) against the SSP 1.0 schemas shipped with fmpy;
    ConfigError naming ``where`` and the first violation."""
    error = schema_error(root, "SystemStructureDescription.xsd")
    if error is not None:
        raise ConfigError(f"{where} does not follow the SSP 1.0 schema: {error}")


# ---------------------------------------------------------------------------- import
#: largest SystemStructure.ssd or .ssv file read from an archive
MAX_XML_BYTES = MAX_SYSTEM_FILE_BYTES
#: largest archive file that is opened (its compressed size)
MAX_ARCHIVE_BYTES = MAX_UNCOMPRESSED_BYTES
#: total size of the extraction cache beyond which the least recently used extractions
#: are removed (``$COSIM_SSP_CACHE_MAX_BYTES`` overrides it)
CACHE_MAX_BYTES = 2 << 30
CACHE_MAX_ENV = "COSIM_SSP_CACHE_MAX_BYTES"
#: file in each extraction that every process using it holds a shared lock on
IN_USE = ".cosim-in-use"
#: a temporary folder of a process that died this long ago, in the naming of earlier
#: versions (no process id in it), is removed
OLD_TEMP_AGE_S = 24 * 3600
SSV_TYPE = "application/x-ssp-parameter-set"
_DIGEST = re.compile(r"[0-9a-f]{64}\Z")
_TEMP = re.compile(r"\.[0-9a-f]{12}-(?P<pid>[0-9]+)-")
_OLD_TEMP = re.compile(r"\.[0-9a-f]{12}_[a-z0-9_]{8}\Z")
#: xs:double and xs:int as this import reads them (no inf, nan, '1_0' or blanks inside)
_DOUBLE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
_INT = re.compile(r"[+-]?[0-9]{1,10}\Z")
_URI_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*:")
#: extraction folder -> descriptor holding its shared lock, for the life of this process
_HELD: dict[str, int] = {}
#: extraction folders of archives this process imported: never removed while it runs
_IMPORTED: set[str] = set()


def ssp_cache_dir() -> Path:
    """The extraction cache: ``$COSIM_SSP_CACHE``, else ``$XDG_CACHE_HOME/servo-cosim/ssp``
    (``~/.cache/servo-cosim/ssp``)."""
    env = os.environ.get("COSIM_SSP_CACHE")
    if env:
        return Path(env)
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "servo-cosim" / "ssp"


def cache_max_bytes() -> int:
    """The cache's size bound: ``$COSIM_SSP_CACHE_MAX_BYTES`` (bytes) or CACHE_MAX_BYTES."""
    text = os.environ.get(CACHE_MAX_ENV)
    if text is None or not text.strip():
        return CACHE_MAX_BYTES
    if not re.fullmatch(r"[0-9]{1,19}", text.strip()):
        raise ConfigError(f"{CACHE_MAX_ENV}={quote(text)}: must be a whole number of bytes >= 0 "
                          f"(default {CACHE_MAX_BYTES})")
    return int(text.strip())


def _archive_digest(path: Path) -> str:
    """sha256 of the regular file ``path`` of at most MAX_ARCHIVE_BYTES, read in chunks (a
    FIFO or a device is refused before it is read)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise ConfigError(f"cannot read SSP file {path}: {e.strerror or e}") from None
    h = hashlib.sha256()
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            check_regular_file(path, "SSP file")          # names what it is
            raise ConfigError(f"SSP file {path}: a regular file is needed")
        if st.st_size > MAX_ARCHIVE_BYTES:
            raise ConfigError(f"SSP file {path}: {st.st_size} bytes exceed the limit of {MAX_ARCHIVE_BYTES} bytes")
        read = 0
        with os.fdopen(os.dup(fd), "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                read += len(chunk)
                if read > MAX_ARCHIVE_BYTES:
                    raise ConfigError(f"SSP file {path}: more than {MAX_ARCHIVE_BYTES} bytes")
                h.update(chunk)
    except OSError as e:
        raise ConfigError(f"cannot read SSP file {path}: {e.strerror or e}") from None
    finally:
        os.close(fd)
    return h.hexdigest()


def _open_lock(folder: Path) -> int | None:
    try:
        return os.open(folder / IN_USE, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
                       | getattr(os, "O_NOFOLLOW", 0), 0o644)
    except OSError:
        return None


def _is_lock_of(fd: int, folder: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(folder / IN_USE, follow_symlinks=False)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _use(folder: Path) -> bool:
    """Hold a shared lock on the complete extraction ``folder`` for the life of this process
    and mark it used now (its mtime); False if it is missing or incomplete."""
    key = str(folder)
    held = _HELD.get(key)
    if held is not None and _is_lock_of(held, folder) and (folder / SSD_NAME).is_file():
        _touch(folder)
        return True
    if not (folder / SSD_NAME).is_file():
        return False
    fd = _open_lock(folder)
    if fd is None:
        return False
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_SH)      # waits while another process removes it
        ok = _is_lock_of(fd, folder) and (folder / SSD_NAME).is_file()
    except OSError:
        ok = False
    if not ok:
        os.close(fd)
        return False
    if held is not None:
        os.close(held)
    _HELD[key] = fd
    _touch(folder)
    return True


def _touch(folder: Path) -> None:
    with contextlib.suppress(OSError):
        os.utime(folder)


def _release(folder: Path) -> None:
    fd = _HELD.pop(str(folder), None)
    if fd is not None:
        os.close(fd)


def _try_remove(folder: Path, cache: Path) -> bool:
    """Remove the extraction ``folder`` unless a process (this one included) holds it; it is
    first renamed to a temporary name, so that no process sees it half removed."""
    if fcntl is None:           # no way to know who uses it
        return False
    fd = _open_lock(folder)
    if fd is None:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
        if not _is_lock_of(fd, folder):
            return False
        trash = Path(tempfile.mkdtemp(prefix=f".{folder.name[:12]}-{os.getpid()}-", dir=cache))
        try:
            os.replace(folder, trash)
        except OSError:
            shutil.rmtree(trash, ignore_errors=True)
            return False
        shutil.rmtree(trash, ignore_errors=True)
        return True
    finally:
        os.close(fd)


def _folder_bytes(folder: str) -> int:
    total = 0
    for base, _dirs, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(base, name)).st_size
    return total


def remove_stale_extractions(cache: str | Path) -> list[Path]:
    """Remove the temporary folders ``.<digest>-<pid>-*`` of extractions whose process no
    longer runs (killed while extracting), and those of earlier versions (``.<digest>_*``,
    no process id) older than OLD_TEMP_AGE_S. Returns what was removed."""
    from .output import pid_alive
    cache = Path(cache)
    done = []
    try:
        entries = list(os.scandir(cache))
    except OSError:
        return done
    now = time.time()
    for e in entries:
        m = _TEMP.match(e.name)
        try:
            if m:
                pid = int(m.group("pid"))
                if pid == os.getpid() or pid_alive(pid):
                    continue
            elif not (_OLD_TEMP.match(e.name) and now - e.stat(follow_symlinks=False).st_mtime > OLD_TEMP_AGE_S):
                continue
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            done.append(Path(e.path))
        except OSError:
            continue
    return done


def prune_cache(cache: str | Path, keep: Path | None = None, max_bytes: int | None = None) -> list[Path]:
    """Remove the least recently used extractions (oldest mtime first) until the cache holds
    at most ``max_bytes`` (:func:`cache_max_bytes`); never ``keep`` nor one that a process
    uses. Returns what was removed."""
    cache = Path(cache)
    limit = cache_max_bytes() if max_bytes is None else max_bytes
    folders = []
    try:
        entries = list(os.scandir(cache))
    except OSError:
        return []
    for e in entries:
        if _DIGEST.match(e.name) and e.is_dir(follow_symlinks=False):
            with contextlib.suppress(OSError):
                folders.append((e.stat(follow_symlinks=False).st_mtime, e.name, _folder_bytes(e.path)))
    total = sum(size for _, _, size in folders)
    removed = []
    for _, name, size in sorted(folders):
        if total <= limit:
            break
        folder = cache / name
        if keep is not None and folder == Path(keep):
            continue
        if _try_remove(folder, cache):
            total -= size
            removed.append(folder)
    return removed


def extract_ssp(path: str | Path, cache: Path | None = None) -> Path:
    """Extract ``path`` safely into ``cache/<sha256>`` (reused if present); return that folder.

    The archive must be a regular file of at most MAX_ARCHIVE_BYTES; the folder is held (a
    shared lock) for the life of this process. Before, leftovers of killed extractions are
    removed; after, the cache is pruned to :func:`cache_max_bytes` (module docstring)."""
    path = Path(path)
    limit = cache_max_bytes()
    digest = _archive_digest(path)
    cache = Path(cache) if cache else ssp_cache_dir()
    dest = cache / digest
    remove_stale_extractions(cache)
    if not _use(dest):
        try:
            members = check_archive(path, "SSP archive")      # names, links, entry count, size cap
        except (NotImplementedError, zipfile.LargeZipFile, EOFError) as e:     # 'zip file version 24.7'
            raise ConfigError(f"{path.name}: broken SSP archive: {e}") from None
        names = {i.filename for i, _ in members}
        if SSD_NAME not in names:
            raise ConfigError(f"{path.name}: no {SSD_NAME} in the archive")
        if IN_USE in names:
            raise ConfigError(f"{path.name}: archive entry {IN_USE!r} is reserved for the extraction cache")
        try:
            cache.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"cannot create the SSP cache folder {cache}: {e.strerror or e}") from None
        if dest.exists():           # incomplete (someone removed files): replace it if unused
            _try_remove(dest, cache)
        for _ in range(3):
            try:
                tmp = Path(tempfile.mkdtemp(prefix=f".{digest[:12]}-{os.getpid()}-", dir=cache))
            except OSError as e:
                raise ConfigError(f"cannot write into the SSP cache folder {cache}: {e.strerror or e}") from None
            fd = None
            try:
                safe_extract(path, tmp, "SSP archive")
                fd = _open_lock(tmp)
                if fd is not None and fcntl is not None:
                    fcntl.flock(fd, fcntl.LOCK_SH)          # the lock moves with the folder
                os.replace(tmp, dest)
            except BaseException as e:
                shutil.rmtree(tmp, ignore_errors=True)
                if fd is not None:
                    os.close(fd)
                if not isinstance(e, OSError):
                    raise
                # else: extracted concurrently by another process: use theirs
            else:
                if fd is not None:
                    _release(dest)
                    _HELD[str(dest)] = fd
            if _use(dest):
                break
        else:
            raise ConfigError(f"{path.name}: cannot use the SSP cache folder {dest}")
    prune_cache(cache, keep=dest, max_bytes=limit)
    return dest


def discard_extraction(folder: Path) -> bool:
    """Remove the extraction ``folder`` of an archive whose import was refused, unless this
    process imported it before or another process uses it. True if removed."""
    folder = Path(folder)
    if str(folder) in _IMPORTED:
        return False
    _release(folder)
    return _try_remove(folder, folder.parent)


# ------------------------------------------------------------------ the annotation's schema
# The JSON of our annotation, declared as data: a type is one of the tuples below; an
# object's keys are all declared (unknown keys refused), its required keys listed.
TEXT = ("text",)                 # any string
NAME = ("name",)                 # a string following cosim.boundary's name rule
REF = ("ref",)                   # "instance.variable": a string with a '.' after its first character
NUMBER = ("number",)             # a finite number (not a boolean)
POSITIVE = ("positive",)         # a finite number > 0
ORDER = ("enum", (0, 1, 2))      # a derivative order


def _object(required: tuple = (), **keys) -> tuple:
    return ("object", keys, required)


def _list(item) -> tuple:
    return ("list", item)


def _table(key, value) -> tuple:
    return ("table", key, value)


def _enum(*values) -> tuple:
    return ("enum", values)


def _or_null(t) -> tuple:
    return ("or_null", t)


#: the fields of each signal kind in a source's ``spec`` (the kind's FMU parameters override them)
SPEC_SCHEMA = {
    "sine": _object(("kind",), kind=_enum("sine"), amplitude=NUMBER, frequency=NUMBER, phase=NUMBER,
                    offset=NUMBER),
    "step": _object(("kind",), kind=_enum("step"), time=NUMBER, before=NUMBER, after=NUMBER),
    "ramp": _object(("kind",), kind=_enum("ramp"), start=NUMBER, slope=NUMBER, offset=NUMBER,
                    stop=_or_null(NUMBER)),
    "constant": _object(("kind",), kind=_enum("constant"), value=NUMBER),
    # times/values: an inline table, as archives of earlier versions carried it (the
    # parameter 'table' is what runs)
    "table": _object(("kind",), kind=_enum("table"), interpolation=_enum("linear", "hold"),
                     times=_list(NUMBER), values=_list(NUMBER)),
}
ANNOTATION_SCHEMA = _object(
    (),
    name=TEXT,
    step=POSITIVE,
    algorithm=_enum("gauss-seidel", "jacobi"),
    order=_list(NAME),
    instances=_table(NAME, NAME),
    sources=_list(_object(("component", "spec", "targets"), component=NAME, spec=("spec",),
                          targets=_table(REF, ORDER))),
    metrics=_object((), window_start=NUMBER, window_end=_or_null(NUMBER),
                    tracking=_object(("actual", "reference"), actual=REF, reference=REF),
                    control=REF,
                    estimates=_table(TEXT, _object(("estimate", "truth"), estimate=REF, truth=REF))),
    figures=_list(_object(("file", "series"), file=TEXT, title=TEXT, ylabel=TEXT,
                          series=_list(_object((), label=TEXT, title=TEXT, column=REF, expr=TEXT)))),
    unconnected=_list(REF),
    limits=_table(TEXT, _or_null(POSITIVE)),
)


def _describe(t) -> str:
    kind = t[0]
    if kind == "object":
        return "an object"
    if kind == "list":
        return f"a list, each item {_describe(t[1])}"
    if kind == "table":
        return f"an object of {_describe(t[1])} -> {_describe(t[2])}"
    if kind == "enum":
        return "one of " + ", ".join(json.dumps(v) for v in t[1])
    if kind == "or_null":
        return f"{_describe(t[1])} or null"
    return {"text": "a string", "name": f"a name ({NAME_RULE})", "ref": "a string 'instance.variable'",
            "number": "a finite number", "positive": "a finite number > 0",
            "spec": f"an object with 'kind' ({', '.join(SIGNAL_MODELS)}) and its fields"}[kind]


def check_schema(t, value, where: str, path: str = "") -> None:
    """ConfigError ``<where>'s <path> must be <type>, got <value>`` unless ``value`` (found at
    ``path`` in the data that ``where`` names) has type ``t``."""
    kind = t[0]
    at = f"{where}'s {path}" if path else where

    def bad(what: str | None = None) -> ConfigError:
        return ConfigError(f"{at} must be {what or _describe(t)}, got {quote(value, 60)}")

    if kind == "text":
        if not isinstance(value, str):
            raise bad()
    elif kind == "name":
        if not is_name(value):
            raise bad()
    elif kind == "ref":
        if not isinstance(value, str) or "." not in value[1:-1]:
            raise bad()
    elif kind in ("number", "positive"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise bad()
        if kind == "positive" and not value > 0:
            raise bad()
    elif kind == "enum":
        if isinstance(value, bool) or value not in t[1] or type(value) is float:
            raise bad()
    elif kind == "or_null":
        if value is not None:
            check_schema(t[1], value, where, path)
    elif kind == "list":
        if not isinstance(value, list):
            raise bad()
        for i, item in enumerate(value):
            check_schema(t[1], item, where, f"{path}[{i}]")
    elif kind == "table":
        if not isinstance(value, dict):
            raise bad()
        for k, v in value.items():
            check_schema(t[1], k, where, f"{path} key {quote(k, 40)}".lstrip())
            check_schema(t[2], v, where, f"{path}[{quote(k, 40)}]")
    elif kind == "object":
        if not isinstance(value, dict):
            raise bad()
        keys, required = t[1], t[2]
        for k in value:
            if k not in keys:
                raise ConfigError(f"{at}: unknown key {quote(k, 40)}{suggest(str(k), list(keys))}")
        for k in required:
            if k not in value:
                raise ConfigError(f"{at}: {k!r} is required (keys: {', '.join(keys)})")
        for k, v in value.items():
            check_schema(keys[k], v, where, f"{path}.{k}" if path else k)
    elif kind == "spec":
        if not isinstance(value, dict):
            raise bad()
        sk = value.get("kind")
        if not isinstance(sk, str) or sk not in SPEC_SCHEMA:
            raise ConfigError(f"{where}'s {path}.kind must be one of {', '.join(SIGNAL_MODELS)} (a kind with a "
                              f"signal FMU), got {quote(sk, 40)}")
        check_schema(SPEC_SCHEMA[sk], value, where, path)
    else:  # pragma: no cover - a schema typo
        raise AssertionError(t)


def _json_constant(name):
    raise ConfigError(f"{name} is not a finite number")


def parse_annotation(text, archive: str) -> dict:
    """The JSON text of our annotation, checked against ANNOTATION_SCHEMA (ConfigError)."""
    where = f"{archive}: the {SERVO_ANNOTATION} annotation"
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"{where}: servo:System holds no JSON (an object of the system's keys)")
    try:
        data = json.loads(text, object_pairs_hook=unique_keys, parse_constant=_json_constant)
    except ConfigError as e:
        raise ConfigError(f"{where}: invalid JSON: {e}") from None
    except RecursionError:
        raise ConfigError(f"{where}: invalid JSON: nested too deeply") from None
    except ValueError as e:     # json.JSONDecodeError, an integer of too many digits
        raise ConfigError(f"{where}: invalid JSON: {' '.join(str(e).split())}") from None
    try:
        check_schema(ANNOTATION_SCHEMA, data, where)
    except RecursionError:      # quoting a value nested near the interpreter's limit
        raise ConfigError(f"{where}: a value is nested too deeply") from None
    return data


# ------------------------------------------------------------------ reading the SSD
def _tag(prefix: str, el) -> bool:
    return isinstance(el.tag, str) and el.tag.startswith(f"{{{NS[prefix]}}}")


def _local(el) -> str:
    from lxml import etree
    return etree.QName(el).localname if isinstance(el.tag, str) else str(el.tag)


def _read_xml(file: Path, what: str, archive: str):
    """The root element of the XML file ``file`` (a member of the archive, named ``what``):
    bounded, no DTD, no entities, no network (ConfigError)."""
    from lxml import etree
    data = read_bytes(file, f"{archive}: {what}", MAX_XML_BYTES)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False)
    try:
        root = etree.fromstring(data, parser)
    except (etree.XMLSyntaxError, ValueError) as e:
        raise ConfigError(f"{archive}: {what} is not well-formed XML: {' '.join(str(e).split())}") from None
    if root.getroottree().docinfo.doctype:
        raise ConfigError(f"{archive}: {what} has a DOCTYPE; SSP files have none")
    return root


def _member(folder: Path, ref, what: str, archive: str) -> Path:
    """The file of the archive that the relative URI ``ref`` names (ConfigError unless it is
    a regular file inside the extraction ``folder``)."""
    if not isinstance(ref, str) or not ref.strip():
        raise ConfigError(f"{archive}: {what} is missing; a path inside the archive is needed "
                          "(such as resources/model.fmu)")
    if (_URI_SCHEME.match(ref) or ref.startswith(("/", "\\")) or "\\" in ref or "\0" in ref
            or ".." in PurePosixPath(ref).parts):
        raise ConfigError(f"{archive}: {what} {quote(ref)}: must be a relative path inside the archive "
                          "(no scheme, no leading '/', no '..', no '\\')")
    root = folder.resolve()
    target = folder.joinpath(*PurePosixPath(ref).parts)
    if os.path.commonpath([root, target.resolve()]) != str(root):
        raise ConfigError(f"{archive}: {what} {quote(ref)}: resolves outside the archive")
    if not target.is_file() or target.name == IN_USE:
        raise ConfigError(f"{archive}: {what} {quote(ref)} is not a file in the archive")
    return target


def _double(text, what: str, archive: str) -> float:
    if text is None:
        raise ConfigError(f"{archive}: {what} is missing; a finite number (such as 0.001) is needed")
    v = text.strip() if isinstance(text, str) else None
    if v is None or not _DOUBLE.match(v) or not math.isfinite(float(v)):
        raise ConfigError(f"{archive}: {what} {quote(text)}: must be a finite number (such as 0.001)")
    return float(v)


def _parameter_value(param, what: str, archive: str) -> Any:
    """The value of an ssv:Parameter: Real (finite), Integer (32 bits), Boolean or String."""
    values = [el for el in param if isinstance(el.tag, str)]
    if len(values) != 1 or not _tag("ssv", values[0]):
        raise ConfigError(f"{archive}: {what} must hold one ssv:Real, ssv:Integer, ssv:Boolean or "
                          "ssv:String element")
    el = values[0]
    t, v = _local(el), el.get("value")
    if t not in ("Real", "Integer", "Boolean", "String"):
        raise ConfigError(f"{archive}: {what} is of type ssv:{t}; supported types: Real, Integer, Boolean, String")
    if v is None:
        raise ConfigError(f"{archive}: {what}: ssv:{t} needs a value attribute")
    if t == "Real":
        return _double(v, f"{what} value", archive)
    if t == "Integer":
        if not _INT.match(v.strip()) or not -2 ** 31 <= int(v) < 2 ** 31:
            raise ConfigError(f"{archive}: {what} value {quote(v)}: must be a whole number of 32 bits")
        return int(v)
    if t == "Boolean":
        if v.strip() not in ("true", "false", "1", "0"):
            raise ConfigError(f"{archive}: {what} value {quote(v)}: must be true, false, 1 or 0")
        return v.strip() in ("true", "1")
    return v


def _parameter_set(ps, origin: str, cname: str, params: dict, given: dict, archive: str) -> None:
    """Add the values of the ssv:ParameterSet ``ps`` (``origin``: where it is) to ``params``,
    refusing a parameter already given (``given``: parameter -> its origin)."""
    error = schema_error(ps, "SystemStructureParameterValues.xsd")
    if error is not None:
        raise ConfigError(f"{archive}: component {cname!r}: {origin} does not follow the SSP 1.0 parameter "
                          f"values schema: {error}")
    for p in ps.findall(f"{_q('ssv', 'Parameters')}/{_q('ssv', 'Parameter')}"):
        pname = p.get("name")
        what = f"component {cname!r}: parameter {quote(pname, 60)}"
        if not pname or not pname.strip():
            raise ConfigError(f"{archive}: component {cname!r}: a parameter without a name ({origin})")
        value = _parameter_value(p, what, archive)
        if pname in params:
            where = f"in {origin}" if given[pname] == origin else f"({given[pname]} and {origin})"
            raise ConfigError(f"{archive}: {what} is given twice {where}; give each parameter once")
        params[pname], given[pname] = value, origin


def _components(sysel, folder: Path, archive: str) -> dict:
    """component name -> {"fmu", "parameters", "connectors" (name -> kind, or None when the
    component declares none)}, every name, reference and value checked."""
    out: dict = {}
    elements = sysel.find(_q("ssd", "Elements"))
    for el in (elements if elements is not None else ()):
        if not isinstance(el.tag, str):
            continue            # a comment
        if el.tag != _q("ssd", "Component"):
            raise ConfigError(f"{archive}: element {quote(el.get('name'), 60)} is an ssd:{_local(el)}; only "
                              "ssd:Component elements (FMUs) are supported")
        cname = check_name(el.get("name"), f"{archive}: component")
        if cname in out:
            raise ConfigError(f"{archive}: component {cname!r} appears twice in the SSD; component names "
                              "must be distinct")
        if el.get("type", FMU_TYPE) != FMU_TYPE:
            raise ConfigError(f"{archive}: component {cname!r} is of type {quote(el.get('type'), 60)}; only FMUs "
                              f"({FMU_TYPE}) are supported")
        if el.get("implementation", "any") not in ("any", "CoSimulation"):
            raise ConfigError(f"{archive}: component {cname!r}: implementation {quote(el.get('implementation'))} "
                              "is not supported (any or CoSimulation)")
        fmu = _member(folder, el.get("source"), f"component {cname!r}: source", archive)
        connectors = None
        cel = el.find(_q("ssd", "Connectors"))
        if cel is not None:
            connectors = {}
            for c in cel.findall(_q("ssd", "Connector")):
                name = c.get("name")
                if not name:
                    raise ConfigError(f"{archive}: component {cname!r}: a connector without a name")
                if name in connectors:
                    raise ConfigError(f"{archive}: component {cname!r}: connector {quote(name, 60)} is declared "
                                      "twice")
                connectors[name] = c.get("kind")
        params: dict = {}
        given: dict = {}
        for k, pb in enumerate(el.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"),
                               start=1):
            _binding(pb, k, cname, folder, params, given, archive)
        out[cname] = {"fmu": str(fmu), "parameters": params, "connectors": connectors}
    return out


def _binding(pb, k: int, cname: str, folder: Path, params: dict, given: dict, archive: str) -> None:
    what = f"component {cname!r}: parameter binding #{k}"
    if pb.get("type", SSV_TYPE) != SSV_TYPE:
        raise ConfigError(f"{archive}: {what} is of type {quote(pb.get('type'), 60)}; only {SSV_TYPE} is supported")
    if pb.get("sourceBase", "SSD") != "SSD":
        raise ConfigError(f"{archive}: {what}: sourceBase {quote(pb.get('sourceBase'))} is not supported (SSD)")
    if pb.get("prefix"):
        raise ConfigError(f"{archive}: {what}: a prefix ({quote(pb.get('prefix'), 40)}) is not supported")
    if pb.find(_q("ssd", "ParameterMapping")) is not None:
        raise ConfigError(f"{archive}: {what}: an ssd:ParameterMapping is not supported")
    source = pb.get("source")
    values = pb.find(_q("ssd", "ParameterValues"))
    if source:
        if values is not None:
            raise ConfigError(f"{archive}: {what} has both a source and inline ssd:ParameterValues; give one")
        file = _member(folder, source, f"{what}: source", archive)
        ps = _read_xml(file, f"parameter file {quote(source, 60)} of component {cname!r}", archive)
        if ps.tag != _q("ssv", "ParameterSet"):
            raise ConfigError(f"{archive}: {what}: {quote(source, 60)} is no ssv:ParameterSet file "
                              f"(its root is {quote(ps.tag, 60)})")
        _parameter_set(ps, f"file {quote(source, 60)}", cname, params, given, archive)
    elif values is not None:
        sets = [el for el in values if isinstance(el.tag, str)]
        if len(sets) != 1 or sets[0].tag != _q("ssv", "ParameterSet"):
            raise ConfigError(f"{archive}: {what}: ssd:ParameterValues must hold one ssv:ParameterSet")
        _parameter_set(sets[0], f"binding #{k}", cname, params, given, archive)


def _connections(sysel, components: Mapping[str, Any], archive: str) -> list[tuple[str, str, str, str]]:
    out = []
    cel = sysel.find(_q("ssd", "Connections"))
    for c in (cel.findall(_q("ssd", "Connection")) if cel is not None else ()):
        ends = (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        what = f"connection {quote(f'{ends[0]}.{ends[1]}', 60)} -> {quote(f'{ends[2]}.{ends[3]}', 60)}"
        for el, conn in (ends[:2], ends[2:]):
            if el is None:
                raise ConfigError(f"{archive}: {what} uses a connector of the system itself; only connections "
                                  "between components are supported")
            if el not in components:
                raise ConfigError(f"{archive}: {what}: unknown component {quote(el, 60)}"
                                  f"{suggest(str(el), list(components))}")
            declared = components[el]["connectors"]
            if not conn or (declared is not None and conn not in declared):
                raise ConfigError(f"{archive}: {what}: component {el!r} has no connector {quote(conn, 60)}"
                                  f"{suggest(str(conn), list(declared or ()))}")
        for t in c:
            if _tag("ssc", t) and _local(t).endswith("Transformation"):
                raise ConfigError(f"{archive}: {what} has an ssc:{_local(t)}; only direct connections are "
                                  "supported")
        out.append(ends)
    return out


def _experiment(root, extra: Mapping | None, archive: str) -> tuple[float, float, float]:
    start, stop, step = 0.0, None, (extra or {}).get("step")
    de = root.find(_q("ssd", "DefaultExperiment"))
    if de is not None:
        if de.get("startTime") is not None:
            start = _double(de.get("startTime"), "DefaultExperiment/@startTime", archive)
        if de.get("stopTime") is not None:
            stop = _double(de.get("stopTime"), "DefaultExperiment/@stopTime", archive)
        fs = de.find(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}/{_q('osp', 'Algorithm')}/"
                     f"{_q('osp', 'FixedStepAlgorithm')}")
        if fs is not None:
            step = _double(fs.get("baseStepSize"), "osp:FixedStepAlgorithm/@baseStepSize", archive)
    if stop is None or step is None:
        raise ConfigError(f"{archive}: the SSD needs DefaultExperiment/@stopTime and a step size "
                          "(osp:FixedStepAlgorithm/@baseStepSize)")
    return start, stop, step


def _our_annotation(root, sysel, archive: str) -> dict | None:
    """The checked data of our annotation, None when the SSD has none."""
    path = f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"
    ours = [a for a in root.findall(path) + sysel.findall(path)    # top level: archives of earlier versions
            if a.get("type") == SERVO_ANNOTATION]
    if not ours:
        return None
    if len(ours) > 1:
        raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation appears {len(ours)} times; give it once")
    systems = ours[0].findall(_q("servo", "System"))
    if len(systems) != 1:
        raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation must hold one servo:System element "
                          "(the system's JSON)")
    return parse_annotation(systems[0].text, archive)


def _source(info: Mapping, k: int, components: dict, connections: list, folder: Path, archive: str) -> dict:
    """The built-in source of the signal component ``info['component']`` (the k-th source of
    the annotation): its kind's fields from the component's parameters (they override the
    annotation's), its targets from the connections of its outputs y, dy, d2y."""
    comp = info["component"]
    spec = dict(info["spec"])
    kind = spec["kind"]
    what = f"component {comp!r} (source #{k}, a {kind} source)"
    params = components[comp]["parameters"]
    if kind == "table":
        allowed = {"table": "the points 't0 y0; t1 y1; ...'", "hold": "0 (linear) or 1 (zero-order hold)"}
        for pname in params:
            if pname not in allowed:
                raise ConfigError(f"{archive}: {what}: unknown parameter {quote(pname, 60)}"
                                  f"{suggest(str(pname), list(allowed))}")
        table = params.get("table")
        if not isinstance(table, str):
            raise ConfigError(f"{archive}: {what}: the String parameter 'table' ({allowed['table']}) is "
                              f"{'missing' if table is None else 'not a String'}")
        from fmu_sources.servo.signal_shapes import parse_table
        try:
            times, values = parse_table(table)
        except ValueError as e:
            raise ConfigError(f"{archive}: {what}: parameter 'table': {e}") from None
        if "hold" in params:
            hold = params["hold"]
            if isinstance(hold, bool) or hold not in (0, 1):
                raise ConfigError(f"{archive}: {what}: parameter 'hold' must be {allowed['hold']}, got {quote(hold)}")
            spec["interpolation"] = "hold" if hold == 1 else "linear"
        spec.pop("times", None)
        spec.pop("values", None)
        csv = child(folder, f"table_{comp}", f"{archive}: table file of component", ".csv")
        from .output import atomic_target
        try:
            with atomic_target(csv) as tmp:
                tmp.write_text("time,value\n" + "".join(f"{t!r},{v!r}\n" for t, v in zip(times, values)))
        except OSError as e:
            raise ConfigError(f"{archive}: {what}: cannot write its table file {csv}: {e.strerror or e}") from None
        spec["file"] = str(csv)
    else:
        fields = SIGNAL_MODELS[kind][1]
        field_of = {pname: field for field, pname in fields.items()}
        for pname, value in params.items():
            if pname not in field_of:
                raise ConfigError(f"{archive}: {what}: unknown parameter {quote(pname, 60)}"
                                  f"{suggest(str(pname), list(field_of))}")
            if isinstance(value, (bool, str)):
                raise ConfigError(f"{archive}: {what}: parameter {pname!r} must be a Real, got {quote(value)}")
            spec[field_of[pname]] = value
    targets = {}
    for se, sc, ee, ec in connections:
        if ee == comp:
            raise ConfigError(f"{archive}: connection {se}.{sc} -> {ee}.{ec}: the signal component {comp!r} has "
                              "no inputs")
        if se == comp:
            if sc not in OUTPUT_ORDER:
                raise ConfigError(f"{archive}: connection {se}.{sc} -> {ee}.{ec}: a signal component's outputs "
                                  f"are {', '.join(OUTPUT_ORDER)}")
            targets[f"{ee}.{ec}"] = OUTPUT_ORDER[sc]
    return {**spec, "targets": targets}


def _instance_names(mapping, components: Mapping[str, Any], signals: set, archive: str) -> dict:
    """The annotation's component -> instance names, checked: keys are components of the SSD
    that are not signal sources, and every instance name is distinct (else ConfigError)."""
    mapping = mapping or {}
    for k in mapping:
        if k not in components or k in signals:
            raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation's instances name component {k!r}, "
                              f"which is not {'an FMU instance' if k in signals else 'a component of the SSD'}"
                              f"{suggest(k, [c for c in components if c not in signals])}")
    names = [mapping.get(n, n) for n in components]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation gives two components the instance "
                          f"name {clash[0]!r}")
    return dict(mapping)


def _system_data(folder: Path, archive: str, signal_fmus: bool) -> tuple[dict, bool]:
    """The data (``cosim.system`` schema) of the extracted archive in ``folder``, and whether
    it is imported generically (no annotation of ours)."""
    root = _read_xml(folder / SSD_NAME, SSD_NAME, archive)
    validate_ssd(root, f"{archive}: {SSD_NAME}")
    sysel = root.find(_q("ssd", "System"))
    if sysel is None:
        raise ConfigError(f"{archive}: {SSD_NAME} has no ssd:System")
    extra = _our_annotation(root, sysel, archive)
    generic = extra is None
    start, stop, step = _experiment(root, extra, archive)
    components = _components(sysel, folder, archive)
    connections = _connections(sysel, components, archive)
    extra = extra or {}

    signals: dict = {}
    for k, info in enumerate(extra.get("sources", []), start=1):
        comp = info["component"]
        if comp not in components:
            raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation's source #{k} names component "
                              f"{comp!r}, which is not in the SSD{suggest(comp, list(components))}")
        if comp in signals:
            raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation lists component {comp!r} as a "
                              "source twice")
        signals[comp] = k
    sources = []
    if not signal_fmus:
        for info in extra.get("sources", []):
            sources.append(_source(info, signals[info["component"]], components, connections, folder, archive))
        connections = [c for c in connections if c[0] not in signals]
    instances = {n: {"fmu": c["fmu"], "parameters": c["parameters"]} for n, c in components.items()
                 if signal_fmus or n not in signals}
    renamed = _instance_names(extra.get("instances"), instances, set(signals), archive)
    if renamed:      # component name -> the instance name it was exported from
        instances = {renamed.get(n, n): v for n, v in instances.items()}
        connections = [(renamed.get(a, a), b, renamed.get(c, c), e) for a, b, c, e in connections]
        for source in sources:
            source["targets"] = {_renamed(t, renamed): o for t, o in source["targets"].items()}
    d = {"start_time": start, "stop_time": stop, "step": step,
         "algorithm": extra.get("algorithm", "jacobi"), "instances": instances,
         "connections": [{"from": f"{a}.{b}", "to": f"{c}.{e}"} for a, b, c, e in connections],
         "sources": sources}
    for k in ("name", "metrics", "figures", "unconnected"):
        if k in extra:
            d[k] = extra[k]
    if "limits" in extra:
        d["limits"] = {k: (math.inf if v is None else v) for k, v in extra["limits"].items()}
    order = extra.get("order")
    if order is not None:
        if sorted(order) == sorted(instances):
            d["order"] = order
        elif not signal_fmus:    # with the signal FMUs as instances the stored order does not apply
            raise ConfigError(f"{archive}: the {SERVO_ANNOTATION} annotation's order must list every instance "
                              f"once ({', '.join(instances)}), got {quote(order)}")
    return d, generic


def _renamed(ref: str, names: Mapping[str, str]) -> str:
    """``component.variable`` with the component's instance name."""
    element, variable = ref.split(".", 1)
    return f"{names.get(element, element)}.{variable}"


def import_ssp(path: str | Path, signal_fmus: bool = False, cache: Path | None = None):
    """Load an SSP file as a :class:`~cosim.system.System` (see the module docstring); a
    refused archive is a ConfigError of one line, and its extraction is removed."""
    path = Path(path)
    folder = extract_ssp(path, cache)
    try:
        d, generic = _system_data(folder, path.name, signal_fmus)
        try:
            system = system_from_dict(d, base_dir=folder)
        except ConfigError as e:
            raise ConfigError(f"{path.name}: {e}") from None
    except ConfigError:
        discard_extraction(folder)
        raise
    _IMPORTED.add(str(folder))
    if generic:
        warn(f"{path.name}: no {SERVO_ANNOTATION} annotation (the archive was not written by cosim export-ssp): "
             "imported generically, with jacobi coupling and every component an FMU instance")
    return system
