"""SSP 1.0: ``cosim export-ssp`` writes a valid archive that libcosim and our master both run.

* the archive validates against the SSP 1.0 schemas (fmpy's copy, through fmpy.ssp.ssd);
* libcosim (``CosimExecution.from_ssp_file``) runs it, with the parameter values and the
  step from the file, and its trajectory equals ``cosim run --system FILE.ssp`` (Jacobi, the
  coupling of libcosim's fixed-step algorithm) to round-off, and equals the run of the
  original TOML system;
* the import restores the system (instances, parameters, sources, metrics), signal sources
  included: as built-in sources (default) or as the signal FMUs themselves, same results;
* the import refuses unsafe archives (absolute paths, '..', links).
"""
from __future__ import annotations

import json
import os
import stat
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from cli_helpers import cli_in_process, copy_fmus
from cosim.errors import ConfigError
from cosim.master import run_system
from cosim.recorder import read_columns
from cosim.ssp import NS, extract_ssp, import_ssp
from cosim.system_files import load_builtin_system, load_system

ROOT = Path(__file__).resolve().parents[1]
STOP = 3.0


def cosim(*args, cwd, fmu_dir, cache):
    """The command in this process (cli_in_process): the archives it writes and the runs it
    makes are what these tests check."""
    return cli_in_process(*args, cwd=cwd, fmu_dir=fmu_dir, COSIM_SSP_CACHE=cache)


@pytest.fixture(scope="module")
def env(tmp_path_factory, fmu_path):
    d = copy_fmus(tmp_path_factory.mktemp("ssp_fmus"), fmu_path,
                  ("DCMotor", "AFSMC", "SineSignal", "StepSignal", "RampSignal", "ConstantSignal", "TableSignal"))
    cache = tmp_path_factory.mktemp("ssp_cache")
    os.environ["COSIM_SSP_CACHE"] = str(cache)   # for the in-process imports
    return {"fmu_dir": d, "cache": cache}


@pytest.fixture(scope="module")
def paper_ssp(env, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp") / "paper.ssp"
    p = cosim("export-ssp", str(out), "--stop-time", str(STOP), "--algorithm", "jacobi",
              "--set", "plant.sigma0=300", cwd=out.parent, **env)
    assert p.returncode == 0, p.stderr
    assert "written" in p.stdout
    return out


def test_archive_is_valid_ssp_with_fmus_parameters_and_experiment(paper_ssp):
    ssd = read_ssd(str(paper_ssp), validate=True)     # raises on a schema violation
    names = {e.name for e in ssd.system.elements}
    assert {"plant", "controller", "source1_sine", "source2_sine"} <= names
    with zipfile.ZipFile(paper_ssp) as zf:
        files = set(zf.namelist())
        from lxml import etree
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
    assert {"resources/DCMotor.fmu", "resources/AFSMC.fmu", "resources/SineSignal.fmu"} <= files
    for comp in root.iter(f"{{{NS['ssd']}}}Component"):
        assert comp.get("source") in files
    de = root.find(f"{{{NS['ssd']}}}DefaultExperiment")
    assert float(de.get("startTime")) == 0.0 and float(de.get("stopTime")) == STOP
    fs = de.find(f".//{{{NS['osp']}}}FixedStepAlgorithm")
    assert float(fs.get("baseStepSize")) == 1e-3
    params = {(next(p.iterancestors(f"{{{NS['ssd']}}}Component")).get("name"), p.get("name")):
              float(p[0].get("value")) for p in root.iter(f"{{{NS['ssv']}}}Parameter")}
    assert params[("plant", "sigma0")] == 300.0
    assert params[("source1_sine", "amplitude")] == 0.05 and params[("source2_sine", "amplitude")] == 10.0
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in root.iter(f"{{{NS['ssd']}}}Connection")}
    assert ("source1_sine", "dy", "controller", "omega_ref") in conns
    assert ("source2_sine", "y", "plant", "T_load") in conns


def run_libcosim_ssp(path, n):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(path))
    plant = ex.slave_index_from_instance_name("plant")
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    theta = np.empty(n)
    for k in range(n):
        assert ex.step(1)
        theta[k] = obs.last_real_values(plant, [vr["theta"]])[0]
    assert ex.status().current_time == int(round(n * 1e6))   # the step came from the file
    return theta


def test_libcosim_runs_the_archive_like_our_master(paper_ssp, env, tmp_path):
    n = int(round(STOP / 1e-3))
    lc = run_libcosim_ssp(paper_ssp, n)
    p = cosim("run", "--system", str(paper_ssp), "--out", str(tmp_path / "run"), "--no-figures",
              cwd=tmp_path, **env)
    assert p.returncode == 0, p.stderr
    ours = read_columns(tmp_path / "run" / "results.csv", ["time", "plant.theta"])
    err = np.abs(lc - ours["plant.theta"][1:]).max()
    assert err <= 1e-9, f"libcosim vs cosim run --system .ssp: {err:.3g} rad"
    # the same as the original system (TOML, built-in sources, sigma0 = 300, Jacobi)
    system = load_builtin_system("paper")
    system.stop_time, system.algorithm = STOP, "jacobi"
    system.instances["plant"].parameters["sigma0"] = 300.0
    run_system(system, tmp_path / "toml", fmu_dir=env["fmu_dir"], figures=False)
    toml = read_columns(tmp_path / "toml" / "results.csv", ["plant.theta"])
    assert np.abs(toml["plant.theta"] - ours["plant.theta"]).max() <= 1e-12
    # sigma0 = 300 reached libcosim: the default sigma0 = 260 gives another trajectory
    system.instances["plant"].parameters.clear()
    run_system(system, tmp_path / "default", fmu_dir=env["fmu_dir"], figures=False)
    default = read_columns(tmp_path / "default" / "results.csv", ["plant.theta"])
    assert np.abs(default["plant.theta"][1:] - lc).max() > 1e3 * max(err, 1e-15)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["algorithm"] == "jacobi"


def test_import_restores_the_system_and_signal_fmus_give_the_same_run(paper_ssp, env, tmp_path):
    system = load_system(paper_ssp)           # the .ssp branch of load_system
    original = load_builtin_system("paper")
    assert set(system.instances) == {"plant", "controller"}
    assert system.instances["plant"].parameters == {"sigma0": 300.0}
    assert [s.spec for s in system.sources] == [s.spec for s in original.sources]
    assert [s.targets for s in system.sources] == [s.targets for s in original.sources]
    assert {(c.source, c.target) for c in system.connections} == {(c.source, c.target) for c in original.connections}
    assert system.metrics == original.metrics and [f.file for f in system.figures] == [f.file for f in original.figures]
    assert (system.stop_time, system.step, system.algorithm) == (STOP, 1e-3, "jacobi")
    for name in system.instances:
        assert system.fmu_path(name).is_file()      # kept in the cache, valid for the run
    with_fmus = import_ssp(paper_ssp, signal_fmus=True)
    assert {"source1_sine", "source2_sine"} <= set(with_fmus.instances)
    a = run_system(system, tmp_path / "a", figures=False).run_dir
    b = run_system(with_fmus, tmp_path / "b", figures=False).run_dir
    ca = read_columns(a / "results.csv", ["plant.theta", "controller.omega_ref"])
    cb = read_columns(b / "results.csv", ["plant.theta", "controller.omega_ref"])
    assert np.abs(ca["plant.theta"] - cb["plant.theta"]).max() <= 1e-12
    assert np.abs(ca["controller.omega_ref"] - cb["controller.omega_ref"]).max() <= 1e-13


def test_every_source_kind_round_trips_and_libcosim_loads_it(env, tmp_path):
    table = tmp_path / "load.csv"
    table.write_text("time,value\n0,0\n0.5,2\n1,-1\n")
    text = (ROOT / "cosim" / "systems" / "paper.toml").read_text()
    head, _, _ = text.partition("# reference theta_ref")
    system_toml = head + """
[[sources]]
kind = "ramp"
start = 0.1
slope = 0.02
stop = 0.6
targets = { "controller.theta_ref" = 0, "controller.omega_ref" = 1 }
[[sources]]
kind = "constant"
value = 0.0
targets = { "controller.alpha_ref" = 0 }
[[sources]]
kind = "table"
file = "load.csv"
interpolation = "hold"
targets = { "plant.T_load" = 0 }
"""
    (tmp_path / "sys.toml").write_text(system_toml.replace('step = 1e-3', 'step = 1e-3\n').replace(
        "stop_time = 10.0", "stop_time = 1.0"))
    out = tmp_path / "kinds.ssp"
    p = cosim("export-ssp", str(out), "--system", str(tmp_path / "sys.toml"), "--controller", "pid",
              "--no-figures", cwd=tmp_path, **env)
    assert p.returncode == 0, p.stderr
    read_ssd(str(out), validate=True)
    back = import_ssp(out)
    orig = load_system(tmp_path / "sys.toml")
    for s, o in zip(back.sources, orig.sources):
        a, b = s.make(back.base_dir), o.make(orig.base_dir)
        t = np.linspace(0, 1.2, 241)
        for order in range(3):
            np.testing.assert_array_equal(a.value(t, order), b.value(t, order))
    assert [s.targets for s in back.sources] == [s.targets for s in orig.sources]
    assert Path(back.instances["controller"].fmu).name == "PID.fmu"
    lc = run_libcosim_ssp(out, 1000)           # String parameter (table) included
    p = cosim("run", "--system", str(out), "--algorithm", "jacobi", "--no-figures", "--out", str(tmp_path / "r"),
              cwd=tmp_path, **env)
    assert p.returncode == 0, p.stderr
    ours = read_columns(tmp_path / "r" / "results.csv", ["plant.theta"])
    assert np.abs(lc - ours["plant.theta"][1:]).max() <= 1e-9


def _zip(path, entries):
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", "<x/>")
        for name, mode in entries:
            info = zipfile.ZipInfo(name)
            if mode is not None:
                info.external_attr = mode << 16
            zf.writestr(info, "target")
    return path


@pytest.mark.parametrize("name,mode,message", [
    ("/etc/evil", None, "absolute path"),
    ("resources/../../evil", None, "'..'"),
    ("resources/link", stat.S_IFLNK | 0o777, "link"),
])
def test_unsafe_archives_are_refused(tmp_path, name, mode, message):
    bad = _zip(tmp_path / "bad.ssp", [(name, mode)])
    with pytest.raises(ConfigError, match=message):
        extract_ssp(bad, tmp_path / "cache")
    assert not any((tmp_path / "cache").glob("*/SystemStructure.ssd"))
    assert not (tmp_path / "evil").exists()


def test_not_a_zip_and_help(tmp_path, env):
    bad = tmp_path / "x.ssp"
    bad.write_text("no zip")
    p = cosim("run", "--system", str(bad), cwd=tmp_path, **env)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "not an SSP archive" in p.stderr
    p = cosim("export-ssp", "--help", cwd=tmp_path, **env)
    assert p.returncode == 0 and "usage: cosim export-ssp" in p.stdout and "--controller" in p.stdout
    p = cosim("export-ssp", str(tmp_path / "x.zip"), cwd=tmp_path, **env)
    assert p.returncode == 2 and "must end in .ssp" in p.stderr
