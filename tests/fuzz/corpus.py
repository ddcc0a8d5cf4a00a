"""The corpus of valid inputs the fuzzer damages, made at run time from the project's own files.

``build_corpus(dest, fmu_dir)`` writes into ``dest`` and returns a :class:`Corpus`, whose
``seeds[fmt]`` lists the valid inputs of each format:

* ``toml``: the shipped system ``cosim/systems/paper.toml``, every scenario of
  ``cosim/scenarios/*.toml`` (``load_steps`` with its ``load_steps.csv``) and a system whose
  load torque is a table (``table_system.toml`` reading ``table.csv``);
* ``json``: JSON renderings (``System.to_json``) of the paper system, of the sensor
  scenario's system (five connections) and of the load-steps system (a table source);
* ``ssp``: archives exported with ``cosim.export_ssp`` from the paper system and the
  load-steps scenario (a TableSignal component), and the paper archive with its parameter
  sets moved into SSV files (``resources/<component>.ssv``, bound by ``source``);
* ``csv``: the table of ``table_system.toml`` and ``load_steps.csv`` of its scenario.

Every seed is a set of files (relative name -> bytes) written into a case's input folder,
the name of the file given to ``--system`` and the name of the file the mutators damage.
"""
from __future__ import annotations

import copy
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "cosim"
#: the FMUs a case may need (the paper system, the other controllers, the sensor scenarios,
#: the signal FMUs of an export)
FMU_MODELS = ("DCMotor", "AFSMC", "SMC", "PID", "Sensor", "SineSignal", "StepSignal", "RampSignal",
              "ConstantSignal", "TableSignal")
#: a short run: every case that runs takes about a second
STOP_TIME = 0.05

NS_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
NS_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


@dataclass
class Seed:
    """One valid input: ``files`` (name -> bytes), ``system`` (given as --system), ``target``
    (the file the mutators damage)."""
    name: str
    fmt: str
    files: dict
    system: str
    target: str

    @property
    def data(self) -> bytes:
        return self.files[self.target]


@dataclass
class Corpus:
    folder: Path
    seeds: dict = field(default_factory=dict)        # fmt -> [Seed]
    paper_data: dict = field(default_factory=dict)   # paper.toml as data (the base of scenarios)

    def add(self, seed: Seed) -> None:
        self.seeds.setdefault(seed.fmt, []).append(seed)

    def seed(self, name: str) -> Seed:
        for seeds in self.seeds.values():
            for s in seeds:
                if s.name == name:
                    return s
        raise KeyError(name)


def _toml(text: str) -> dict:
    import tomllib
    return tomllib.loads(text)


def table_system_text() -> str:
    """paper.toml with the load torque read from ``table.csv`` (zero-order hold)."""
    text = (PACKAGE / "systems" / "paper.toml").read_text()
    old = '''[[sources]]
kind = "sine"
amplitude = 10.0          # [N.m]
frequency = 1.0           # [Hz]
targets = { "plant.T_load" = 0 }'''
    assert old in text, "paper.toml changed: update fuzz.corpus.table_system_text"
    return text.replace(old, '''[[sources]]
kind = "table"
file = "table.csv"
interpolation = "hold"
targets = { "plant.T_load" = 0 }''')


def _json_of(system, table_names=()) -> bytes:
    d = system.to_dict()
    for s in d.get("sources", []):          # a table file relative to the JSON file, as a user writes it
        if s.get("kind") == "table" and "file" in s:
            s["file"] = Path(s["file"]).name
    return (json.dumps(d, indent=2) + "\n").encode()


def ssv_variant(ssp: bytes) -> bytes:
    """The archive ``ssp`` with every inline parameter set moved into ``resources/<component>.ssv``
    (``ssd:ParameterBinding source=...``), as tools that write SSV files do."""
    import io
    from lxml import etree
    zin = zipfile.ZipFile(io.BytesIO(ssp))
    root = etree.fromstring(zin.read("SystemStructure.ssd"))
    ssv_files = {}
    for comp in root.iter(f"{{{NS_SSD}}}Component"):
        for pb in comp.iter(f"{{{NS_SSD}}}ParameterBinding"):
            pv = pb.find(f"{{{NS_SSD}}}ParameterValues")
            if pv is None:
                continue
            ps = pv.find(f"{{{NS_SSV}}}ParameterSet")
            name = f"resources/{comp.get('name')}.ssv"
            ssv_files[name] = etree.tostring(ps, xml_declaration=True, encoding="UTF-8")
            pb.remove(pv)
            pb.set("source", name)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
            zout.writestr(info.filename, data)
        for name, data in ssv_files.items():
            zout.writestr(name, data)
    return out.getvalue()


def build_corpus(dest: Path, fmu_dir: Path) -> Corpus:
    """Write the corpus into ``dest`` (the SSP archives exported with the FMUs of ``fmu_dir``)."""
    import warnings

    import cosim
    from cosim.system_files import load_builtin_system, load_scenario_file, load_system

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    corpus = Corpus(dest)
    paper_text = (PACKAGE / "systems" / "paper.toml").read_bytes()
    corpus.paper_data = _toml(paper_text.decode())
    csv = (PACKAGE / "scenarios" / "load_steps.csv").read_bytes()

    corpus.add(Seed("paper.toml", "toml", {"paper.toml": paper_text}, "paper.toml", "paper.toml"))
    table_system = table_system_text().encode()
    corpus.add(Seed("table_system.toml", "toml", {"table_system.toml": table_system, "table.csv": csv},
                    "table_system.toml", "table_system.toml"))
    for path in sorted((PACKAGE / "scenarios").glob("*.toml")):
        files = {path.name: path.read_bytes()}
        if b"load_steps.csv" in files[path.name]:
            files["load_steps.csv"] = csv
        corpus.add(Seed(f"scenarios/{path.name}", "toml", files, path.name, path.name))

    corpus.add(Seed("paper.json", "json", {"paper.json": _json_of(load_builtin_system("paper"))},
                    "paper.json", "paper.json"))
    sensor = load_scenario_file(PACKAGE / "scenarios" / "sensor_all.toml").system
    corpus.add(Seed("sensor_all.json", "json", {"sensor_all.json": _json_of(sensor)}, "sensor_all.json",
                    "sensor_all.json"))
    steps = load_scenario_file(PACKAGE / "scenarios" / "load_steps.toml").system
    corpus.add(Seed("load_steps.json", "json", {"load_steps.json": _json_of(steps), "load_steps.csv": csv},
                    "load_steps.json", "load_steps.json"))

    old_cache = os.environ.get("COSIM_SSP_CACHE")
    os.environ["COSIM_SSP_CACHE"] = str(dest / "ssp-cache")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paper_ssp = cosim.export_ssp(dest / "paper.ssp", fmu_dir=fmu_dir, stop_time=STOP_TIME, overwrite=True)
            steps_ssp = cosim.export_ssp(dest / "load_steps.ssp", scenario="load_steps", fmu_dir=fmu_dir,
                                         stop_time=STOP_TIME, overwrite=True)
        ssv = dest / "paper_ssv.ssp"
        ssv.write_bytes(ssv_variant(paper_ssp.read_bytes()))
        load_system(ssv)            # the SSV variant imports as the original does
    finally:
        if old_cache is None:
            os.environ.pop("COSIM_SSP_CACHE", None)
        else:
            os.environ["COSIM_SSP_CACHE"] = old_cache
    for p in (paper_ssp, steps_ssp, ssv):
        corpus.add(Seed(p.name, "ssp", {p.name: p.read_bytes()}, p.name, p.name))

    corpus.add(Seed("table.csv", "csv", {"table_system.toml": table_system, "table.csv": csv},
                    "table_system.toml", "table.csv"))
    corpus.add(Seed("load_steps.csv", "csv", {"load_steps.toml": (PACKAGE / "scenarios" / "load_steps.toml")
                    .read_bytes(), "load_steps.csv": csv}, "load_steps.toml", "load_steps.csv"))
    for seeds in corpus.seeds.values():
        for s in seeds:
            for name, data in s.files.items():
                (dest / "files" / s.name.replace("/", "_")).mkdir(parents=True, exist_ok=True)
                (dest / "files" / s.name.replace("/", "_") / name).write_bytes(data)
    return corpus


def copy_fmus(src: Path, dest: Path, models=FMU_MODELS, link: bool = False) -> Path:
    """``dest`` filled with the FMUs of ``src`` (copied; hard links with ``link``)."""
    import shutil
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for m in models:
        s, d = Path(src) / f"{m}.fmu", dest / f"{m}.fmu"
        if link:
            try:
                os.link(s, d)
                continue
            except OSError:
                pass
        shutil.copyfile(s, d)
    return dest


def paper_connections(corpus: Corpus) -> list:
    return copy.deepcopy(corpus.paper_data.get("connections", []))
