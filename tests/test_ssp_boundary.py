"""The SSP import is a validating reader of untrusted archives (cosim.ssp's module docstring).

One valid archive is exported per module (the paper system, a table load source with
zero-order hold, ``plant.sigma0 = 300``); each test mutates its SSD, our annotation or a
parameter file with lxml/zipfile and imports it in-process: a refusal is one ConfigError line
that names the archive and the component, connector, parameter or annotation key, and its
extraction is removed. Also: nothing is written outside the extraction folder (a component
name that climbs out of it), a broken deflate stream in the archive or in an inner FMU, a
FIFO or /dev/zero as the archive, the warning of an archive without our annotation, and the
extraction cache (bounded size, least recently used first, never a folder in use, leftovers
of killed extractions removed).
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
import signal
import struct
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import pytest
from lxml import etree

from cli_helpers import copy_fmus, run_cli
from cosim import ssp
from cosim.errors import ConfigError, CosimWarning
from cosim.fmu_loader import safe_extract
from cosim.ssp import IN_USE, NS, SSD_NAME, extract_ssp, import_ssp

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("DCMotor", "AFSMC", "SineSignal", "TableSignal")


def q(prefix, name):
    return f"{{{NS[prefix]}}}{name}"


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("boundary_fmus"), fmu_path, MODELS)


@pytest.fixture(scope="module")
def system_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("boundary_system")
    text = (ROOT / "cosim" / "systems" / "paper.toml").read_text()
    head, _, rest = text.partition("# load torque")
    _, _, tail = rest.partition("[metrics]")
    (d / "load.csv").write_text("time,value\n0,0\n0.1,2\n0.3,-1\n")
    (d / "sys.toml").write_text(head.replace("stop_time = 10.0", "stop_time = 0.2") + """
[[sources]]
kind = "table"
file = "load.csv"
interpolation = "hold"
targets = { "plant.T_load" = 0 }

[metrics]""" + tail.replace("window_start = 2.0", "window_start = 0.1"))
    return d / "sys.toml"


@pytest.fixture(scope="module")
def base(system_file, fmu_dir):
    """The valid archive every test mutates."""
    import cosim
    out = system_file.parent / "base.ssp"
    cosim.export_ssp(out, str(system_file), fmu_dir=fmu_dir, params={"plant.sigma0": 300.0})
    return out


@pytest.fixture
def cache(tmp_path):
    return tmp_path / "cache"


# ------------------------------------------------------------------ helpers
def mutate(src, dest, *, ssd=None, text=None, ann=None, add=None, replace=None, drop=()):
    """Copy the archive ``src`` to ``dest``: ``ssd(root)`` edits the SSD tree, ``text(str)``
    its text, ``ann(data)`` our annotation's JSON data (returns the new data); ``add`` and
    ``replace`` give entries (name -> bytes), ``drop`` removes entries. Stored, not deflated:
    fast."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = (replace or {}).get(item.filename)
            if data is None:
                data = zin.read(item)
            if item.filename == SSD_NAME and (ssd or ann or text):
                root = etree.fromstring(data)
                if ann is not None:
                    el = root.find(f".//{q('servo', 'System')}")
                    el.text = json.dumps(ann(json.loads(el.text)))
                if ssd is not None:
                    ssd(root)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
                if text is not None:
                    data = text(data.decode()).encode()
            zout.writestr(item.filename, data)
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return dest


def refused(path, cache, *words, signal_fmus=False):
    """Import ``path``: a ConfigError of one line that starts with the archive's name and
    holds every one of ``words``; returns the message."""
    with pytest.raises(ConfigError) as e:
        import_ssp(path, signal_fmus=signal_fmus, cache=cache)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{Path(path).name}: "), msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


def extractions(cache):
    return sorted(p.name for p in Path(cache).glob("*") if re.fullmatch(r"[0-9a-f]{64}", p.name))


def component(root, name):
    for c in root.iter(q("ssd", "Component")):
        if c.get("name") == name:
            return c
    raise KeyError(name)


def rename_component(old, new):
    def edit(root):
        component(root, old).set("name", new)
        for c in root.iter(q("ssd", "Connection")):
            for k in ("startElement", "endElement"):
                if c.get(k) == old:
                    c.set(k, new)
    return edit


def setter(*path_value):
    """``ann`` editing: set the key path (list) to the value."""
    *path, value = path_value

    def edit(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        o[path[-1]] = value
        return d
    return edit


def connection(root, start, connector):
    for c in root.iter(q("ssd", "Connection")):
        if (c.get("startElement"), c.get("startConnector")) == (start, connector):
            return c
    raise KeyError((start, connector))


def real_param(root, comp, name):
    for p in component(root, comp).iter(q("ssv", "Parameter")):
        if p.get("name") == name:
            return p
    raise KeyError(name)


SSV = (f'<ssv:ParameterSet xmlns:ssv="{NS["ssv"]}" version="1.0" name="plant"><ssv:Parameters>'
       '<ssv:Parameter name="{name}"><ssv:Real value="{value}"/></ssv:Parameter>'
       '</ssv:Parameters></ssv:ParameterSet>')


def bind_file(comp, source, keep_inline=False):
    """The component's parameters come from the file ``source`` (a ParameterBinding source)."""
    def edit(root):
        c = component(root, comp)
        bindings = c.find(q("ssd", "ParameterBindings"))
        if not keep_inline:
            for pb in list(bindings):
                bindings.remove(pb)
        etree.SubElement(bindings, q("ssd", "ParameterBinding"), source=source)
    return edit


# ------------------------------------------------------------------ valid archives
def test_exported_archive_imports_without_warning_and_keeps_its_extraction(base, cache):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        system = import_ssp(base, cache=cache)
    assert set(system.instances) == {"plant", "controller"}
    assert system.instances["plant"].parameters == {"sigma0": 300.0}
    assert [s.spec["kind"] for s in system.sources] == ["sine", "table"]
    assert system.sources[1].spec["interpolation"] == "hold"
    table = Path(system.sources[1].spec["file"])
    assert table.parent == cache / extractions(cache)[0] and table.name == "table_source2_table.csv"
    assert table.read_text() == "time,value\n0.0,0.0\n0.1,2.0\n0.3,-1.0\n"
    assert len(extractions(cache)) == 1


def test_imported_system_gives_byte_identical_results(base, system_file, fmu_dir, cache, tmp_path):
    from cosim.master import run_system
    from cosim.system_files import load_system
    original = load_system(system_file)
    original.instances["plant"].parameters["sigma0"] = 300.0
    a = run_system(original, tmp_path / "toml", fmu_dir=fmu_dir, figures=False).run_dir
    b = run_system(import_ssp(base, cache=cache), tmp_path / "ssp", fmu_dir=fmu_dir, figures=False).run_dir
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()


def test_parameter_file_is_read(base, cache, tmp_path):
    ok = mutate(base, tmp_path / "ssv.ssp", ssd=bind_file("plant", "resources/plant.ssv"),
                add={"resources/plant.ssv": SSV.format(name="sigma0", value="250.0")})
    assert import_ssp(ok, cache=cache).instances["plant"].parameters == {"sigma0": 250.0}


# ------------------------------------------------------------------ path escape (security)
def test_component_name_climbing_out_writes_nothing_outside(base, cache, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    evil = "x/../../../outside/NAME"       # table_x/.. is the extraction folder, ../.. is tmp_path
    path = mutate(base, tmp_path / "evil.ssp", ssd=rename_component("source2_table", evil),
                  ann=lambda d: {**d, "sources": [s if s["component"] != "source2_table" else {**s, "component": evil}
                                                  for s in d["sources"]]},
                  add={"table_x/": b""})
    refused(path, cache, repr(evil), "1-64 characters: an ASCII letter first")
    assert list(outside.iterdir()) == []
    assert not list(tmp_path.rglob("NAME*")) and extractions(cache) == []


def test_component_name_of_the_ssd_follows_the_name_rule(base, cache, tmp_path):
    path = mutate(base, tmp_path / "n.ssp", ssd=rename_component("plant", "pl/ant"),
                  ann=lambda d: {k: v for k, v in d.items() if k not in ("metrics", "figures", "instances")})
    refused(path, cache, "component 'pl/ant'", "a name is")


# ------------------------------------------------------------------ our annotation
def _json_text(text):
    def edit(root):
        root.find(f".//{q('servo', 'System')}").text = text
    return edit


def _first_source(**changes):
    def edit(d):
        s = dict(d["sources"][0])
        for k, v in changes.items():
            if v is None:
                s.pop(k, None)
            else:
                s[k] = v
        d["sources"][0] = s
        return d
    return edit


ANNOTATION_CASES = {
    "truncated": (dict(ssd=_json_text('{"algorithm": "jacobi", "sources": [')), ["invalid JSON"]),
    "list": (dict(ann=lambda d: [d]), ["annotation must be an object", "got [{"]),
    "null": (dict(ann=lambda d: None), ["annotation must be an object", "got None"]),
    "empty": (dict(ssd=_json_text("")), ["holds no JSON"]),
    "nan": (dict(ssd=_json_text('{"step": NaN}')), ["NaN is not a finite number"]),
    "duplicate key": (dict(ssd=_json_text('{"step": 0.001, "step": 0.002}')), ["'step' appears twice"]),
    "deep": (dict(ssd=_json_text("[" * 100_000)), ["nested too deeply"]),
    "source null": (dict(ann=setter("sources", 0, None)), ["sources[0] must be an object"]),
    "no component": (dict(ann=_first_source(component=None)), ["sources[0]", "'component' is required"]),
    "unknown kind": (dict(ann=setter("sources", 0, "spec", "kind", "sawtooth")),
                     ["sources[0].spec.kind must be one of sine, step, ramp, constant, table", "'sawtooth'"]),
    "multisine kind": (dict(ann=setter("sources", 0, "spec", "kind", "multisine")), ["spec.kind", "'multisine'"]),
    "spec field": (dict(ann=setter("sources", 0, "spec", "amplitude", "big")),
                   ["sources[0].spec.amplitude must be a finite number", "'big'"]),
    "spec unknown field": (dict(ann=setter("sources", 0, "spec", "colour", 1)), ["sources[0].spec", "'colour'"]),
    "component not in ssd": (dict(ann=_first_source(component="nosuch")),
                             ["source #1 names component 'nosuch', which is not in the SSD"]),
    "component twice": (dict(ann=lambda d: {**d, "sources": [d["sources"][0], d["sources"][0], d["sources"][1]]}),
                        ["component 'source1_sine' as a source twice"]),
    "component name": (dict(ann=_first_source(component="../x")), ["sources[0].component must be a name", "'../x'"]),
    "order 5": (dict(ann=setter("order", 5)), ["order must be a list", "got 5"]),
    "order names": (dict(ann=setter("order", ["plant", "nosuch"])), ["order must list every instance once",
                                                                     "plant, controller"]),
    "figure column": (dict(ann=setter("figures", 0, "series", 0, "column", -1)),
                      ["figures[0].series[0].column must be a string 'instance.variable'", "got -1"]),
    "figure title": (dict(ann=setter("figures", 0, "title", ["x"])), ["figures[0].title must be a string"]),
    "targets list": (dict(ann=_first_source(targets=["controller.theta_ref"])),
                     ["sources[0].targets must be an object of a string 'instance.variable' -> one of 0, 1, 2"]),
    "targets order": (dict(ann=setter("sources", 0, "targets", "controller.theta_ref", 5)),
                      ["sources[0].targets['controller.theta_ref'] must be one of 0, 1, 2", "got 5"]),
    "targets bool": (dict(ann=setter("sources", 0, "targets", "controller.theta_ref", True)), ["got True"]),
    "unknown key": (dict(ann=setter("colour", "red")), ["unknown key 'colour'"]),
    "algorithm": (dict(ann=setter("algorithm", "newton")), ["algorithm must be one of", "'newton'"]),
    "step": (dict(ann=setter("step", -1)), ["step must be a finite number > 0"]),
    "metrics": (dict(ann=setter("metrics", "tracking", {"actual": "plant.theta"})),
                ["metrics.tracking: 'reference' is required"]),
    "instances": (dict(ann=setter("instances", "plant", "../plant")), ["instances['plant'] must be a name"]),
    "instances key": (dict(ann=setter("instances", "nosuch", "motor")),
                      ["instances name component 'nosuch', which is not a component of the SSD"]),
    "instances clash": (dict(ann=setter("instances", "plant", "controller")),
                        ["two components the instance name 'controller'"]),
    "twice": (dict(ssd=lambda root: root.find(q("ssd", "System")).find(q("ssd", "Annotations")).append(
        etree.fromstring(etree.tostring(root.find(f".//{q('servo', 'System')}").getparent())))),
        ["annotation appears 2 times"]),
}


@pytest.mark.parametrize("case", list(ANNOTATION_CASES))
def test_annotation_is_checked_against_its_schema(base, cache, tmp_path, case):
    kwargs, words = ANNOTATION_CASES[case]
    refused(mutate(base, tmp_path / "a.ssp", **kwargs), cache, "org.servo-cosim annotation", *words)
    assert extractions(cache) == []          # the refused archive's extraction is removed


# ------------------------------------------------------------------ the SSD
def _set_attr(el_of_root, attr, value):
    def edit(root):
        el = el_of_root(root)
        if value is None:
            del el.attrib[attr]
        else:
            el.set(attr, value)
    return edit


def _fixed_step(root):
    return root.find(f".//{q('osp', 'FixedStepAlgorithm')}")


def _experiment(root):
    return root.find(q("ssd", "DefaultExperiment"))


def _real_of(comp, name):
    return lambda root: real_param(root, comp, name)[0]


def _duplicate_first_parameter(root):
    plist = component(root, "plant").find(f".//{q('ssv', 'Parameters')}")
    plist.append(etree.fromstring(etree.tostring(plist[0])))


def _transformation(root):
    etree.SubElement(connection(root, "plant", "theta"), q("ssc", "LinearTransformation"), factor="2")


def _duplicate_component(root):
    """A first 'plant' with R = 5 before the real one."""
    elements = root.find(f".//{q('ssd', 'Elements')}")
    first = etree.fromstring(etree.tostring(component(root, "plant")))
    pe = first.find(f".//{q('ssv', 'Parameter')}")
    pe.set("name", "R")
    pe[0].set("value", "5.0")
    elements.insert(0, first)


def _second_feed(root):
    conns = root.find(f".//{q('ssd', 'Connections')}")
    etree.SubElement(conns, q("ssd", "Connection"), startElement="plant", startConnector="i_a",
                     endElement="controller", endConnector="theta")


def _subsystem(root):
    elements = root.find(f".//{q('ssd', 'Elements')}")
    etree.SubElement(elements, q("ssd", "System"), name="inner")


SSD_CASES = {
    "duplicate component": (_duplicate_component, ["component 'plant' appears twice"]),
    "unknown start component": (_set_attr(lambda r: connection(r, "plant", "theta"), "startElement", "plnt"),
                                ["connection 'plnt.theta' -> 'controller.theta'", "unknown component 'plnt'",
                                 "did you mean 'plant'"]),
    "unknown end component": (_set_attr(lambda r: connection(r, "plant", "theta"), "endElement", "ctrl"),
                              ["unknown component 'ctrl'"]),
    "unknown connector": (_set_attr(lambda r: connection(r, "plant", "theta"), "startConnector", "thet"),
                          ["component 'plant' has no connector 'thet'", "did you mean 'theta'"]),
    "unknown end connector": (_set_attr(lambda r: connection(r, "plant", "theta"), "endConnector", "x"),
                              ["component 'controller' has no connector 'x'"]),
    "system connector": (_set_attr(lambda r: connection(r, "plant", "theta"), "startElement", None),
                         ["connector of the system itself"]),
    "transformation": (_transformation, ["ssc:LinearTransformation", "only direct connections"]),
    "input fed twice": (_second_feed, ["input controller.theta is fed twice"]),
    "signal outputs": (_set_attr(lambda r: connection(r, "source1_sine", "dy"), "startConnector", "d3y"),
                       ["component 'source1_sine' has no connector 'd3y'"]),
    "table missing": (_set_attr(lambda r: real_param(r, "source2_table", "table"), "name", "tabel"),
                      ["component 'source2_table' (source #2, a table source): unknown parameter 'tabel'",
                       "did you mean 'table'"]),
    "table dropped": (lambda r: real_param(r, "source2_table", "table").getparent().remove(
        real_param(r, "source2_table", "table")), ["String parameter 'table'", "is missing"]),
    "table junk": (_set_attr(_real_of("source2_table", "table"), "value", "0 1; 0.5 x"),
                   ["parameter 'table': table point #2", "numbers expected"]),
    "table wrong type": (lambda r: real_param(r, "source2_table", "table").__setitem__(
        0, etree.Element(q("ssv", "Real"), value="1.0")), ["String parameter 'table'", "is not a String"]),
    "hold": (_set_attr(_real_of("source2_table", "hold"), "value", "0.5"), ["parameter 'hold' must be 0"]),
    "signal parameter": (_set_attr(lambda r: real_param(r, "source1_sine", "phase"), "name", "phaze"),
                         ["component 'source1_sine' (source #1, a sine source): unknown parameter 'phaze'"]),
    "real abc": (_set_attr(_real_of("plant", "sigma0"), "value", "abc"),
                 ["component 'plant'", "'abc' is not a valid value", "xs:double"]),
    "real missing value": (_set_attr(_real_of("plant", "sigma0"), "value", None),
                           ["component 'plant'", "attribute 'value' is required"]),
    "real inf": (_set_attr(_real_of("plant", "sigma0"), "value", "INF"),
                 ["component 'plant': parameter 'sigma0' value 'INF': must be a finite number"]),
    "enumeration": (lambda r: real_param(r, "plant", "sigma0").__setitem__(
        0, etree.Element(q("ssv", "Enumeration"), value="a")), ["ssv:Enumeration", "Real, Integer, Boolean, String"]),
    "parameter twice": (_duplicate_first_parameter, ["parameter 'sigma0' is given twice in binding #1"]),
    "base step empty": (_set_attr(_fixed_step, "baseStepSize", ""),
                        ["osp:FixedStepAlgorithm/@baseStepSize ''", "finite number"]),
    "base step missing": (_set_attr(_fixed_step, "baseStepSize", None), ["osp:FixedStepAlgorithm/@baseStepSize is missing"]),
    "stop time": (_set_attr(_experiment, "stopTime", "x"), ["stopTime", "'x' is not a valid value"]),
    "stop time inf": (_set_attr(_experiment, "stopTime", "INF"), ["DefaultExperiment/@stopTime 'INF'"]),
    "component type": (_set_attr(lambda r: component(r, "plant"), "type", "application/x-ssp-package"),
                       ["component 'plant' is of type", "only FMUs"]),
    "component source": (_set_attr(lambda r: component(r, "plant"), "source", "resources/none.fmu"),
                         ["component 'plant': source 'resources/none.fmu' is not a file in the archive"]),
    "component source outside": (_set_attr(lambda r: component(r, "plant"), "source", "../../etc/passwd"),
                                 ["component 'plant': source '../../etc/passwd': must be a relative path"]),
    "component source uri": (_set_attr(lambda r: component(r, "plant"), "source", "file:///etc/passwd"),
                             ["must be a relative path inside the archive"]),
    "subsystem": (_subsystem, ["element 'inner' is an ssd:System", "only ssd:Component"]),
}


@pytest.mark.parametrize("case", list(SSD_CASES))
def test_ssd_is_checked(base, cache, tmp_path, case):
    edit, words = SSD_CASES[case]
    refused(mutate(base, tmp_path / "s.ssp", ssd=edit), cache, *words)
    assert extractions(cache) == []


def test_ssd_that_is_not_xml_or_has_a_doctype(base, cache, tmp_path):
    refused(mutate(base, tmp_path / "x.ssp", replace={SSD_NAME: b"<ssd:System"}), cache, "SystemStructure.ssd is not "
            "well-formed XML")
    bomb = b'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa">]><x>&a;</x>'
    refused(mutate(base, tmp_path / "d.ssp", replace={SSD_NAME: bomb}), cache, "has a DOCTYPE")


# ------------------------------------------------------------------ parameter files
SSV_CASES = {
    "missing": ("resources/none.ssv", None, ["parameter binding #1: source 'resources/none.ssv' is not a file"]),
    "not xml": ("resources/p.ssv", b"R = 5", ["parameter file 'resources/p.ssv' of component 'plant' is not "
                                              "well-formed XML"]),
    "not a parameter set": ("resources/p.ssv", b"<x/>", ["is no ssv:ParameterSet file"]),
    "schema": ("resources/p.ssv", SSV.format(name="sigma0", value="abc").encode(),
               ["file 'resources/p.ssv' does not follow the SSP 1.0 parameter values schema", "'abc'"]),
    "outside": ("../../p.ssv", None, ["source '../../p.ssv': must be a relative path inside the archive"]),
    "absolute": ("/etc/passwd", None, ["source '/etc/passwd': must be a relative path"]),
    "uri": ("file:///etc/passwd", None, ["source 'file:///etc/passwd': must be a relative path"]),
}


@pytest.mark.parametrize("case", list(SSV_CASES))
def test_parameter_files_are_checked(base, cache, tmp_path, case):
    source, data, words = SSV_CASES[case]
    add = {source: data} if data is not None else {}
    refused(mutate(base, tmp_path / "p.ssp", ssd=bind_file("plant", source), add=add), cache,
            "component 'plant'", *words)


def test_parameter_given_inline_and_in_a_file_is_refused(base, cache, tmp_path):
    path = mutate(base, tmp_path / "twice.ssp", ssd=bind_file("plant", "resources/p.ssv", keep_inline=True),
                  add={"resources/p.ssv": SSV.format(name="sigma0", value="250.0")})
    refused(path, cache, "component 'plant': parameter 'sigma0' is given twice (binding #1 and file "
            "'resources/p.ssv')")


# ------------------------------------------------------------------ broken archives and special files
def corrupt_deflate(zip_bytes: bytes, name: str) -> bytes:
    """``zip_bytes`` with the deflate stream of entry ``name`` broken (its first block of the
    reserved type 3), its CRC and sizes unchanged."""
    with zipfile.ZipFile(io.BytesIO(zip_bytes)) as z:
        info = z.getinfo(name)
    assert info.compress_type == zipfile.ZIP_DEFLATED
    data = bytearray(zip_bytes)
    n, m = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
    data[info.header_offset + 30 + n + m] = 0xFF
    return bytes(data)


def test_broken_deflate_stream_in_the_archive(base, cache, tmp_path):
    src = tmp_path / "deflated.ssp"
    with zipfile.ZipFile(base) as zin, zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            zout.writestr(item.filename, zin.read(item))
    bad = tmp_path / "broken.ssp"
    bad.write_bytes(corrupt_deflate(src.read_bytes(), SSD_NAME))
    refused(bad, cache, "broken SSP archive (entry 'SystemStructure.ssd')", "invalid block type")
    assert not any(Path(cache).iterdir())       # the temporary folder is gone too


def test_zip_of_an_unknown_version_is_refused(base, cache, tmp_path):
    data = bytearray(base.read_bytes())
    central = data.index(b"PK\x01\x02")
    data[central + 6:central + 8] = struct.pack("<H", 247)     # version needed to extract: 24.7
    bad = tmp_path / "version.ssp"
    bad.write_bytes(bytes(data))
    refused(bad, cache, "broken SSP archive: zip file version 24.7")


def test_broken_deflate_stream_in_an_fmu(fmu_path, tmp_path):
    bad = tmp_path / "DCMotor.fmu"
    bad.write_bytes(corrupt_deflate(fmu_path("DCMotor").read_bytes(), "documentation/index.html"))
    (tmp_path / "x").mkdir()
    with pytest.raises(ConfigError, match=r"^DCMotor.fmu: broken FMU archive \(entry 'documentation/index.html'\): "
                                          r".*invalid block type"):
        safe_extract(bad, tmp_path / "x")


def test_broken_inner_fmu_through_the_cli(base, fmu_dir, fmu_path, tmp_path):
    fmu = corrupt_deflate(fmu_path("DCMotor").read_bytes(), "documentation/index.html")
    path = mutate(base, tmp_path / "inner.ssp", replace={"resources/DCMotor.fmu": fmu})
    p = run_cli("run", "--system", str(path), "--no-figures", "--out", str(tmp_path / "run"), cwd=tmp_path,
                fmu_dir=fmu_dir, COSIM_SSP_CACHE=tmp_path / "cache", timeout=300)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert p.stderr.startswith("cosim: error: ") and "broken FMU archive (entry 'documentation/index.html')" \
        in p.stderr, p.stderr


@pytest.fixture
def alarm():
    """Fail, rather than hang, if a read blocks (a FIFO)."""
    def expired(*_):
        raise TimeoutError("blocked reading")
    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_fifo_and_device_are_refused_before_reading(tmp_path, cache, alarm):
    fifo = tmp_path / "pipe.ssp"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"SSP file .*pipe.ssp is a named pipe \(FIFO\); a regular file is needed"):
        import_ssp(fifo, cache=cache)
    zero = tmp_path / "zero.ssp"
    zero.symlink_to("/dev/zero")
    with pytest.raises(ConfigError, match=r"zero.ssp is a device; a regular file is needed"):
        import_ssp(zero, cache=cache)


def test_archive_larger_than_the_limit_is_refused(base, cache, monkeypatch):
    monkeypatch.setattr(ssp, "MAX_ARCHIVE_BYTES", 1000)
    with pytest.raises(ConfigError, match=r"base.ssp: \d+ bytes exceed the limit of 1000 bytes"):
        import_ssp(base, cache=cache)
    assert not Path(cache).exists() or extractions(cache) == []


# ------------------------------------------------------------------ without our annotation
def _generic(root):
    """No org.servo-cosim annotation and no table component (a String parameter, which no
    FMU instance of a system takes)."""
    for a in root.iter(q("ssc", "Annotation")):
        if a.get("type") == "org.servo-cosim":
            a.getparent().remove(a)
    c = component(root, "source2_table")
    c.getparent().remove(c)
    conn = connection(root, "source2_table", "y")
    conn.getparent().remove(conn)


def test_archive_without_our_annotation_warns_once(base, cache, tmp_path):
    path = mutate(base, tmp_path / "generic.ssp", ssd=_generic)
    with pytest.warns(CosimWarning) as record:
        system = import_ssp(path, cache=cache)
    assert len(record) == 1
    msg = str(record[0].message)
    assert msg.startswith("generic.ssp: no org.servo-cosim annotation") and "jacobi" in msg
    assert system.algorithm == "jacobi" and "source1_sine" in system.instances and not system.sources


# ------------------------------------------------------------------ the extraction cache
def _fake_extraction(cache: Path, label: str, size: int, mtime: float) -> Path:
    d = cache / hashlib.sha256(label.encode()).hexdigest()
    d.mkdir(parents=True)
    (d / SSD_NAME).write_bytes(b"x" * size)
    os.utime(d, (mtime, mtime))
    return d


def _hold(folder: Path):
    """A process that uses ``folder`` (a shared lock on its in-use file), as an import does."""
    p = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a'); "
                          "fcntl.flock(f, fcntl.LOCK_SH); print('held', flush=True); time.sleep(120)",
                          str(folder / IN_USE)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_refused_extraction_in_use_by_another_process_is_kept(base, cache, tmp_path):
    bad = mutate(base, tmp_path / "bad.ssp", ann=setter("order", 5))
    folder = extract_ssp(bad, cache)
    holder = _hold(folder)
    try:
        refused(bad, cache, "order")
        assert (folder / SSD_NAME).is_file()
    finally:
        holder.kill()
        holder.wait()
    refused(bad, cache, "order")
    assert extractions(cache) == []


def test_cache_is_pruned_least_recently_used_first_never_a_folder_in_use(base, cache, monkeypatch):
    import_ssp(base, cache=cache)
    (current,) = extractions(cache)
    size = ssp._folder_bytes(str(cache / current))
    now = time.time()
    a = _fake_extraction(cache, "a", 1000, now - 400)       # the oldest, in use by another process
    b = _fake_extraction(cache, "b", 1000, now - 300)
    c = _fake_extraction(cache, "c", 1000, now - 200)
    d = _fake_extraction(cache, "d", 1000, now - 100)
    os.utime(cache / current, (now - 1000, now - 1000))     # least recently used, but used now
    holder = _hold(a)
    try:
        monkeypatch.setenv("COSIM_SSP_CACHE_MAX_BYTES", str(size + 2500))
        import_ssp(base, cache=cache)
    finally:
        holder.kill()
        holder.wait()
    assert a.is_dir() and not b.exists() and not c.exists() and d.is_dir()
    assert (cache / current).stat().st_mtime >= now - 1         # touched by its use
    monkeypatch.setenv("COSIM_SSP_CACHE_MAX_BYTES", "0")
    import_ssp(base, cache=cache)
    assert extractions(cache) == [current]                    # never the one being used
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]


def test_cache_bound_must_be_a_number(base, cache, monkeypatch):
    monkeypatch.setenv("COSIM_SSP_CACHE_MAX_BYTES", "2G")
    with pytest.raises(ConfigError, match=r"^COSIM_SSP_CACHE_MAX_BYTES='2G': must be a whole number of bytes"):
        import_ssp(base, cache=cache)


def test_leftovers_of_killed_extractions_are_removed(base, cache):
    cache.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        killed = cache / f".{'a' * 12}-{dead.pid}-x1y2z3"
        running = cache / f".{'b' * 12}-{alive.pid}-x1y2z3"
        old = cache / f".{'c' * 12}_ab12cd34"            # the naming of earlier versions
        recent = cache / f".{'d' * 12}_ab12cd34"
        for folder in (killed, running, old, recent):
            (folder / "resources").mkdir(parents=True)
            (folder / "resources" / "x.fmu").write_bytes(b"x" * 100)
        os.utime(old, (time.time() - 3 * 86400,) * 2)
        import_ssp(base, cache=cache)
        assert not killed.exists() and running.is_dir() and not old.exists() and recent.is_dir()
    finally:
        alive.kill()
        alive.wait()
