"""The exported SSP as OpenModelica's OMSimulator reads it.

OMSimulator (v3.0.0) takes an SSD only if every model, system and component name is an
identifier ``^[a-zA-Z][a-zA-Z0-9_]*$``, creates a co-simulation system only from its own
``org.openmodelica`` annotation (the first ``ssc:Annotation`` of the system, with
``oms:SimulationInformation/oms:FixedStepMaster``), refuses any root child but ``System``,
``Enumerations``, ``Units`` and ``DefaultExperiment`` (no top-level ``ssd:Annotations``) and any
component child but ``Connectors``, ``ElementGeometry`` and ``ParameterBindings``
(``src/OMSimulatorLib/Model.cpp``, ``System.cpp``, ``ComponentFMUCS.cpp``).

In CI: the archive of a system whose name and instance names are not identifiers has that
structure, is valid SSP 1.0, and round-trips through ``cosim run --system`` (instance names,
metrics, trajectory) and libcosim; an archive of the earlier layout (our annotation at the
top level) still imports.

Where an OMSimulator binary is found (``$OMSIMULATOR``, else ``OMSimulator`` on ``PATH``;
CI has none, it is skipped there): OMSimulator runs the archive of ``cosim export-ssp``
(default, ``--controller smc``, and with ``--set``) with exit 0, no error line and no
algebraic loop, and its trajectory equals ``cosim run --algorithm gauss-seidel`` to 1e-9 rad
(its fixed-step master feeds an output that depends directly on an input within the step).
Its CSV has two rows per communication point, the second with the controller's new ``u``.
"""
from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd
from lxml import etree

from cli_helpers import copy_fmus, run_cli
from cosim.recorder import read_columns
from cosim.ssp import NS, SSD_NAME, identifier, import_ssp

ROOT = Path(__file__).resolve().parents[1]
IDENT = re.compile(r"^[a-zA-Z][a-zA-Z0-9_]*$")
MODELS = ("DCMotor", "AFSMC", "SMC", "SineSignal")


def q(prefix, name):
    return f"{{{NS[prefix]}}}{name}"


def ssd_root(path):
    with zipfile.ZipFile(path) as zf:
        return etree.fromstring(zf.read(SSD_NAME))


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("oms_fmus"), fmu_path, MODELS)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    c = tmp_path_factory.mktemp("oms_ssp_cache")
    os.environ["COSIM_SSP_CACHE"] = str(c)   # for the in-process imports
    return c


def cosim(*args, cwd, fmu_dir, cache):
    p = run_cli(*args, cwd=cwd, fmu_dir=fmu_dir, COSIM_SSP_CACHE=cache)
    assert p.returncode == 0, p.stderr
    return p


def test_identifier_keeps_identifiers_and_makes_others_distinct():
    assert identifier("plant") == "plant"
    assert identifier("paper scenario: DC motor, LuGre") == "paper_scenario_DC_motor_LuGre"
    assert identifier("2nd stage") == "x2nd_stage" and identifier("") == "x" and identifier("_") == "x"
    assert identifier("moteur électrique") == "moteur_lectrique"
    assert identifier("a b", {"a_b", "a_b_2"}) == "a_b_3"
    for name in ("plant", "a-b", "ü", "9", " x ", "a__b"):
        assert IDENT.match(identifier(name))


@pytest.fixture(scope="module")
def renamed(tmp_path_factory, fmu_dir, cache):
    """A system whose name and plant instance ('motor 1') are not identifiers, exported."""
    work = tmp_path_factory.mktemp("renamed")
    text = (ROOT / "cosim" / "systems" / "paper.toml").read_text()
    text = text.replace("[instances.plant]", '[instances."motor 1"]').replace('"plant.', '"motor 1.')
    assert "plant." not in text.replace("# ", "")
    (work / "sys.toml").write_text(text)
    common = ["--system", "sys.toml", "--stop-time", "0.5", "--set", "motor 1.sigma0=300"]
    cosim("export-ssp", "sys.ssp", *common, cwd=work, fmu_dir=fmu_dir, cache=cache)
    cosim("run", *common, "--out", "toml", "--no-figures", cwd=work, fmu_dir=fmu_dir, cache=cache)
    return work


def test_archive_has_the_names_and_annotations_omsimulator_reads(renamed):
    path = renamed / "sys.ssp"
    read_ssd(str(path), validate=True)               # SSP 1.0 schema
    root = ssd_root(path)
    title = "paper scenario: DC motor position control, LuGre friction, sine load"
    assert root.get("name") == identifier(title) and root.get("description") == title
    assert [etree.QName(c).localname for c in root] == ["System", "DefaultExperiment"]
    system = root.find(q("ssd", "System"))
    assert IDENT.match(system.get("name"))
    comps = system.findall(f"{q('ssd', 'Elements')}/{q('ssd', 'Component')}")
    names = [c.get("name") for c in comps]
    assert all(IDENT.match(n) for n in names) and len(set(names)) == len(names)
    assert names[:2] == ["motor_1", "controller"]
    assert comps[0].get("description") == "motor 1" and comps[1].get("description") is None
    for c in comps:
        assert {etree.QName(ch).localname for ch in c} <= {"Connectors", "ElementGeometry", "ParameterBindings"}
    ends = {c.get(k) for c in system.iter(q("ssd", "Connection")) for k in ("startElement", "endElement")}
    assert ends == set(names)
    anns = system.findall(f"{q('ssd', 'Annotations')}/{q('ssc', 'Annotation')}")
    assert [a.get("type") for a in anns] == ["org.openmodelica", "org.servo-cosim"]
    info = anns[0].find(f"{q('oms', 'Annotations')}/{q('oms', 'SimulationInformation')}")
    master = info.find(q("oms", "FixedStepMaster"))
    assert master.get("description") == "oms-ma" and float(master.get("stepSize")) == 1e-3
    ours = json.loads(anns[1].find(q("servo", "System")).text)
    assert ours["instances"]["motor_1"] == "motor 1" and ours["name"] == title
    # libcosim's step, unchanged
    fs = root.find(f"{q('ssd', 'DefaultExperiment')}//{q('osp', 'FixedStepAlgorithm')}")
    assert float(fs.get("baseStepSize")) == 1e-3


def test_renamed_archive_round_trips_and_runs_in_libcosim(renamed, fmu_dir, cache):
    system = import_ssp(renamed / "sys.ssp")
    assert set(system.instances) == {"motor 1", "controller"}
    assert system.instances["motor 1"].parameters == {"sigma0": 300.0}
    assert system.metrics.tracking[0] == "motor 1.theta" and system.algorithm == "gauss-seidel"
    assert {t for s in system.sources for t in s.targets} >= {"motor 1.T_load", "controller.theta_ref"}
    cosim("run", "--system", "sys.ssp", "--out", "back", "--no-figures", cwd=renamed, fmu_dir=fmu_dir, cache=cache)
    cols = ["time", "motor 1.theta", "controller.u"]
    a, b = (read_columns(renamed / d / "results.csv", cols) for d in ("toml", "back"))
    for c in cols:
        assert np.array_equal(a[c], b[c]), c
    ma, mb = (json.loads((renamed / d / "metrics.json").read_text()) for d in ("toml", "back"))
    assert ma["rms_tracking_error"] == mb["rms_tracking_error"] and mb["algorithm"] == "gauss-seidel"

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(renamed / "sys.ssp"))
    plant = ex.slave_index_from_instance_name("motor_1")
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    for _ in range(500):
        assert ex.step(1)
    assert obs.last_real_values(plant, [vr["sigma0"]])[0] == 300.0
    assert abs(obs.last_real_values(plant, [vr["theta"]])[0]) > 0.0


def test_archive_of_the_earlier_layout_still_imports(renamed, tmp_path):
    """Archives written before: our annotation at the top level, no org.openmodelica one."""
    root = ssd_root(renamed / "sys.ssp")
    system = root.find(q("ssd", "System"))
    anns = system.find(q("ssd", "Annotations"))
    ours = anns.findall(q("ssc", "Annotation"))[1]
    system.remove(anns)
    etree.SubElement(root, q("ssd", "Annotations")).append(ours)
    old = tmp_path / "old.ssp"
    with zipfile.ZipFile(renamed / "sys.ssp") as zin, zipfile.ZipFile(old, "w") as zout:
        for item in zin.infolist():
            data = etree.tostring(root) if item.filename == SSD_NAME else zin.read(item)
            zout.writestr(item, data)
    a, b = import_ssp(renamed / "sys.ssp"), import_ssp(old)
    assert a.to_dict()["instances"].keys() == b.to_dict()["instances"].keys() == {"motor 1", "controller"}
    assert (a.algorithm, a.metrics, len(a.sources)) == (b.algorithm, b.metrics, len(b.sources))


# ------------------------------------------------------------------ OMSimulator itself
def _omsimulator():
    exe = os.environ.get("OMSIMULATOR") or shutil.which("OMSimulator")
    if not exe or not Path(exe).is_file():
        return None
    try:
        probe = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    except OSError:
        return None
    return exe if probe.returncode == 0 else None


OMS = _omsimulator()


def read_oms_csv(path: Path, names):
    """Columns ``names`` (``instance.variable``) of OMSimulator's CSV result, with time."""
    with path.open() as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    data = np.array([[float(x) for x in r] for r in rows[1:] if r])
    out = {"time": data[:, header.index("time")]}
    for n in names:
        match = [i for i, h in enumerate(header) if h == n or h.endswith("." + n)]
        assert len(match) == 1, (n, header)
        out[n] = data[:, match[0]]
    return out


def run_omsimulator(ssp: Path, stop: float, work: Path):
    work.mkdir()
    # OMSimulator's command line sets the stop time itself (default 1 s), not from the SSD
    cmd = [OMS, f"--stopTime={stop!r}", "--resultFile=result.csv", f"--tempDir={work / 'tmp'}", str(ssp)]
    proc = subprocess.run(cmd, cwd=work, env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                          timeout=600)
    return proc, proc.stdout + proc.stderr


@pytest.mark.skipif(OMS is None, reason="no OMSimulator binary ($OMSIMULATOR or OMSimulator on PATH)")
@pytest.mark.parametrize("options", [[], ["--controller", "smc"], ["--set", "plant.sigma0=300", "--set",
                                                                   "controller.K_d=12"]],
                         ids=["default", "smc", "set"])
def test_omsimulator_runs_the_archive_like_our_gauss_seidel(options, fmu_dir, cache, tmp_path):
    stop = 1.0
    common = ["--stop-time", str(stop), *options]
    cosim("export-ssp", "paper.ssp", *common, cwd=tmp_path, fmu_dir=fmu_dir, cache=cache)
    cosim("run", *common, "--algorithm", "gauss-seidel", "--out", "ours", "--no-figures", cwd=tmp_path,
          fmu_dir=fmu_dir, cache=cache)
    proc, log = run_omsimulator(tmp_path / "paper.ssp", stop, tmp_path / "oms")
    assert proc.returncode == 0, log
    assert not [line for line in log.splitlines() if line.startswith("error")], log
    assert "Alg. loop" not in log and "algebraic loop" not in log.lower(), log
    names = ["plant.theta", "plant.omega", "controller.u"]
    oms = read_oms_csv(tmp_path / "oms" / "result.csv", names)
    ours = read_columns(tmp_path / "ours" / "results.csv", ["time", *names])
    assert oms["time"][-1] == pytest.approx(stop) and len(oms["time"]) >= round(stop / 1e-3)
    k = np.rint(oms["time"] / 1e-3).astype(int)
    assert np.abs(ours["time"][k] - oms["time"]).max() <= 1e-12
    err = np.abs(oms["plant.theta"] - ours["plant.theta"][k]).max()
    assert err <= 1e-9, f"OMSimulator vs cosim run --algorithm gauss-seidel: {err:.3g} rad"
    assert np.abs(oms["plant.omega"] - ours["plant.omega"][k]).max() <= 1e-8
    # two rows per communication point: after the step (u still the value held over it), then
    # with the inputs of t passed on; the last one is our row of t (its CSV has 12 digits)
    last = np.r_[oms["time"][1:] != oms["time"][:-1], True]
    u = oms["controller.u"]
    assert np.abs(u[last] - ours["controller.u"][k[last]]).max() <= 1e-10 * max(1.0, np.abs(u).max())
    held = ~last & (k > 0) & (k < k[-1])       # (at the stop time both rows have the final u)
    assert np.abs(u[held] - ours["controller.u"][k[held] - 1]).max() <= 1e-10 * max(1.0, np.abs(u).max())
    assert np.abs(oms["plant.theta"]).max() > 0.04        # it tracked the reference
    if options and options[0] == "--set":                 # the values reached OMSimulator: the default differs
        cosim("run", "--stop-time", str(stop), "--algorithm", "gauss-seidel", "--out", "default", "--no-figures",
              cwd=tmp_path, fmu_dir=fmu_dir, cache=cache)
        default = read_columns(tmp_path / "default" / "results.csv", ["plant.theta"])
        assert np.abs(default["plant.theta"][k] - oms["plant.theta"]).max() > 1e3 * max(err, 1e-12)
