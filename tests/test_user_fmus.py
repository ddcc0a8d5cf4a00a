"""A user's own FMUs: ``cosim build path/to/Model.py`` and the examples in ``examples/``.

* the two examples (a PD controller with feedforward, a two-inertia plant with its physics
  in a module beside it) build with ``cosim build`` as a user types it, pass
  ``fmpy.validation``, carry what our FMUs carry (shim, needsExecutionTool="false", units,
  dependencies, InitialUnknowns, a unique module name), run in ``cosim run`` against the
  built-in other half, in ``cosim compare`` and ``cosim bench --suite tiny``, in the plain C
  host (no Python in the process) and in libcosim;
* two scripts of the same file name, each with a helper module of the same name, run side by
  side in one process and each keeps its own code (plain pythonfmu builds would not);
* a build is byte-for-byte reproducible;
* bad scripts are refused in one line (exit 2) naming the file.

Builds, and a run whose stderr must hold no warning, are the command as a process (run_cli);
the other runs, compare and bench, whose files are checked, run in this process
(cli_in_process).
"""
from __future__ import annotations

import json
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.recorder import read_columns
from cli_helpers import cli_in_process, copy_fmus, run_cli

ROOT = Path(__file__).resolve().parent.parent
PD = ROOT / "examples" / "pd_controller" / "PDFeedforward.py"
PLANT = ROOT / "examples" / "two_inertia_plant" / "TwoInertiaDrive.py"
PHYSICS = PLANT.with_name("two_inertia.py")
STOP = "2.05"


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("user_fmus_builtin"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID"))


@pytest.fixture(scope="module")
def examples(tmp_path_factory, fmu_dir):
    """The two example FMUs, built once with ``cosim build`` from the folder a user is in."""
    out = tmp_path_factory.mktemp("examples_built")
    p = run_cli("build", str(PD), cwd=out, fmu_dir=fmu_dir)          # default: the current folder
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"built and validated {out / 'PDFeedforward.fmu'}"
    p = run_cli("build", str(PLANT), "--file", str(PHYSICS), "--out", str(out / "plants"), cwd=out, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return {"controller": out / "PDFeedforward.fmu", "plant": out / "plants" / "TwoInertiaDrive.fmu"}


def test_examples_pass_validation_and_carry_our_post_processing(examples):
    from fmpy.validation import validate_fmu
    for fmu in examples.values():
        assert validate_fmu(str(fmu)) == []
        md = read_model_description(str(fmu))
        model = md.coSimulation.modelIdentifier
        assert md.coSimulation.needsExecutionTool is False
        assert md.generationDateAndTime is None and "CPython" in md.description
        with zipfile.ZipFile(fmu) as zf:
            names = set(zf.namelist())
            module = zf.read("resources/slavemodule.txt").decode().strip()
            info = json.loads(zf.read("resources/build_info.json"))
        assert f"binaries/linux64/{model}_pythonfmu.so" in names          # our shim wraps pythonfmu's binary
        assert module.startswith(f"cosim_user_{model.lower()}_") and info["package"] == module
        assert md.initialUnknowns and {u.variable.name for u in md.initialUnknowns} == \
            {v.name for v in md.modelVariables if v.causality == "output"}
        units = {v.name: v.unit for v in md.modelVariables}
        assert units["theta"] == "rad" and units["omega"] == "rad/s"
        assert {u.name for u in md.unitDefinitions} >= {"rad", "rad/s"}
    plant = read_model_description(str(examples["plant"]))
    assert all(o.dependencies == [] for o in plant.outputs)              # DEPENDENCIES: state outputs
    ctrl = read_model_description(str(examples["controller"]))
    inputs = [v for v in ctrl.modelVariables if v.causality == "input"]
    assert all(o.dependencies == inputs for o in ctrl.outputs)          # not declared: every input


def test_a_build_is_reproducible(examples, tmp_path, fmu_dir):
    p = run_cli("build", str(PD), "--out", str(tmp_path), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "PDFeedforward.fmu").read_bytes() == examples["controller"].read_bytes()


def _check_run(out, rms_bound):
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    header = (out / "results.csv").open().readline().strip().split(",")
    cols = read_columns(out / "results.csv", header)
    np.testing.assert_array_equal(cols["controller.u"], cols["plant.u"])
    np.testing.assert_array_equal(cols["plant.theta"], cols["controller.theta"])
    assert metrics["rms_tracking_error"] < rms_bound, metrics
    return metrics, cols


def test_user_controller_runs_against_our_plant_and_a_scenario_sets_its_u_max(examples, tmp_path, fmu_dir):
    # PD without integral action: error of order |f| / (b K_p) = 12.6 / 3600 rad; measured 2.3e-3 rms
    p = run_cli("run", "--controller", str(examples["controller"]), "--scenario", "actuator_limit", "--stop-time",
                STOP, "--out", str(tmp_path / "b"), "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert "warning" not in p.stderr
    _, cols = _check_run(tmp_path / "b", 1e-2)
    assert np.max(np.abs(cols["controller.u"])) == pytest.approx(5.0)    # the scenario's u_max = 5 V applied


def test_user_plant_runs_under_our_controller(examples, tmp_path, fmu_dir):
    p = cli_in_process("run", "--plant", str(examples["plant"]), "--stop-time", STOP, "--out", str(tmp_path / "a"),
                       "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    metrics, _ = _check_run(tmp_path / "a", 1e-3)           # AFSMC on the flexible drive: measured 2.3e-4
    assert metrics["friction_nrmse"] is not None             # the plant reports T_friction


def test_user_controller_in_compare_and_bench(examples, tmp_path, fmu_dir):
    ctrl = str(examples["controller"])
    p = cli_in_process("compare", "--controllers", f"pid,{ctrl}", "--stop-time", STOP,
                       "--out", str(tmp_path / "c"), "--no-figures", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    table = (tmp_path / "c" / "comparison.md").read_text()
    assert "| PDFeedforward |" in table and "| pid |" in table           # beside PID
    _check_run(tmp_path / "c" / "PDFeedforward", 1e-2)
    p = cli_in_process("bench", "--controller", ctrl, "--suite", "tiny", "--stop-time", "2.5", "--baselines",
                       "none", "--out", str(tmp_path / "b"), "--workers", "1", "--no-figures", cwd=tmp_path,
                       fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    rows = (tmp_path / "b" / "scorecard.csv").read_text()
    assert rows.count("PDFeedforward,ok") == 2, rows


def _script(folder: Path, gain: float) -> Path:
    """A script PD.py with class PD (the same names in every folder) and a helper module helper.py."""
    folder.mkdir(parents=True)
    (folder / "helper.py").write_text(f"GAIN = {gain!r}\n\n\ndef law(x):\n    return GAIN * x\n")
    (folder / "PD.py").write_text(
        "from pythonfmu import Fmi2Causality, Fmi2Slave, Real\n\nimport helper\n\n\n"
        "class PD(Fmi2Slave):\n"
        "    def __init__(self, **kwargs):\n"
        "        super().__init__(**kwargs)\n"
        "        self.x = 0.0\n        self.y = 0.0\n"
        "        self.register_variable(Real('x', causality=Fmi2Causality.input))\n"
        "        self.register_variable(Real('y', causality=Fmi2Causality.output))\n\n"
        "    def do_step(self, t, h):\n        self.y = helper.law(self.x)\n        return True\n")
    return folder / "PD.py"


def test_scripts_and_modules_of_the_same_name_keep_their_own_code_in_one_process(tmp_path, fmu_dir, driver):
    built = {}
    for gain in (2.0, 3.0):
        script = _script(tmp_path / f"src{int(gain)}", gain)
        out = tmp_path / f"out{int(gain)}"
        p = run_cli("build", str(script), "--file", str(script.with_name("helper.py")), "--out", str(out),
                    cwd=tmp_path, fmu_dir=fmu_dir)
        assert p.returncode == 0, p.stderr
        built[gain] = out / "PD.fmu"           # the same class, script and module names in both
    drivers = {gain: driver(fmu) for gain, fmu in built.items()}        # both loaded in this process
    for gain, d in drivers.items():
        d.initialize(inputs={"x": 1.5})
        d.step(0.0, 0.1)
    for gain, d in drivers.items():
        assert d.get(["y"]) == [gain * 1.5]


BAD = {
    "missing": (None, "no such file"),
    "Notes.txt": ("class A: pass\n", "not a Python script"),
    "Broken.py": ("class A(:\n", "not valid Python"),
    "NoClass.py": ("X = 1\n", "defines no class"),
    "NotSlave.py": ("class A:\n    pass\n", "no class deriving from pythonfmu.Fmi2Slave"),
    "BadImport.py": ("import not_a_module_anywhere\n\nclass A: pass\n", "importing it failed: ModuleNotFoundError"),
    "Abstract.py": ("from pythonfmu import Fmi2Slave\n\n\nclass Abstract(Fmi2Slave):\n    pass\n",
                    "the pythonfmu slave class is abstract: Abstract (it must define do_step)"),
    "Raises.py": ("from pythonfmu import Fmi2Slave\n\n\nclass Raises(Fmi2Slave):\n    def __init__(self, **kw):\n"
                  "        super().__init__(**kw)\n        raise RuntimeError('no\\nway')\n\n"
                  "    def do_step(self, t, h):\n        return True\n",
                  "instantiating Raises failed: RuntimeError: no way (Raises.py:7 in __init__)"),
    "BadUnits.py": ("from pythonfmu import Fmi2Slave, Fmi2Causality, Real\n\n\nclass BadUnits(Fmi2Slave):\n"
                    "    UNITS = {'nope': 'rad'}\n\n    def __init__(self, **kw):\n        super().__init__(**kw)\n"
                    "        self.y = 0.0\n        self.register_variable(Real('y', causality=Fmi2Causality.output))\n\n"
                    "    def do_step(self, t, h):\n        return True\n", "BadUnits.UNITS names 'nope', which is not a variable"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_scripts_are_refused_in_one_line_naming_the_file(name, tmp_path, fmu_dir):
    text, expected = BAD[name]
    path = tmp_path / (name if text is not None else "Missing.py")
    if text is not None:
        path.write_text(text)
    p = run_cli("build", str(path), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"cosim: error: {path}: "), p.stderr
    assert expected in lines[0]
    assert not list(tmp_path.glob("*.fmu"))


def test_build_options_are_checked(tmp_path, fmu_dir):
    p = run_cli("build", str(PD), "--file", str(tmp_path / "nothere.py"), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.strip() == f"cosim: error: --file {tmp_path / 'nothere.py'}: no such file"
    p = run_cli("build", "DCMotor", "--file", str(PHYSICS), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.startswith("cosim: error: --file goes with a script of your own")
    p = run_cli("build", "NoSuchModel", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.startswith("cosim: error: unknown model(s) NoSuchModel; known: ")
    assert not list(tmp_path.glob("*.fmu"))


def test_user_fmus_in_the_c_host_and_libcosim(examples, tmp_path, fmu_path, monkeypatch):
    """The C host (no Python in the process, no variable set): the plant's trajectory equals our
    master's, the controller steps; libcosim runs both examples with our signal FMUs."""
    import test_c_host as c
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    import subprocess
    exe = tmp_path / "fmi_host"
    subprocess.run([cc, "-O2", "-Wall", "-o", str(exe), str(c.HERE / "c_host" / "fmi_host.c"), "-ldl", "-lm"],
                   check=True)
    monkeypatch.setattr(c, "N", 500)
    proc, csv = c.run_host(exe, examples["plant"], tmp_path / "p", c.python_env())
    assert proc.returncode == 0, proc.stderr
    rows = np.genfromtxt(csv, delimiter=",", names=True)
    assert len(rows) == c.N + 1 and np.abs(rows["theta"]).max() > 1e-3
    from cosim.master import run_system
    from cosim.system import system_from_dict
    system = system_from_dict({
        "stop_time": c.N * c.H, "step": c.H, "instances": {"plant": {"fmu": str(examples["plant"])}},
        "sources": [{"kind": "sine", "amplitude": 2.0, "frequency": 0.5, "targets": {"plant.u": 0}},
                    {"kind": "sine", "amplitude": 1.0, "frequency": 1.0, "targets": {"plant.T_load": 0}}]})
    run_system(system, tmp_path / "ours", figures=False)
    ours = read_columns(tmp_path / "ours" / "results.csv", ["time", "plant.theta", "plant.omega"])
    for name in ("theta", "omega"):
        assert np.abs(rows[name] - ours[f"plant.{name}"]).max() <= 1e-12 * max(1.0, np.abs(ours[f"plant.{name}"]).max())
    (tmp_path / "c").mkdir()
    c.run_controller_as_plant(exe, examples["controller"], tmp_path / "c", c.python_env())
    pytest.importorskip("libcosimpy")
    import test_libcosim as lc
    fmus = {"plant": examples["plant"], "controller": examples["controller"],
            "ref": fmu_path("SineSignal"), "load": fmu_path("SineSignal")}
    got = lc.run_libcosim(fmus, stop=1.0)
    assert np.all(np.isfinite(got))
    ref = 0.05 * np.sin(2 * np.pi * got[:, 0])
    assert np.sqrt(np.mean((got[got[:, 0] >= 0.5, 1] - ref[got[:, 0] >= 0.5]) ** 2)) < 5e-3


def _update_readme():
    import importlib.util
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "docs" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("example", ["pd_controller", "two_inertia_plant"])
def test_the_numbers_an_example_readme_gives_are_what_its_runs_give(example, examples, tmp_path, fmu_dir):
    """Each example README's measured sentence is written by docs/update_readme.py from
    measured.json; the runs it names, made here with the example built as a user builds it,
    give those numbers."""
    mod = _update_readme()
    record = json.loads((ROOT / "examples" / example / "measured.json").read_text())
    readme = (ROOT / "examples" / example / "README.md").read_text()
    assert mod.section(readme, "measured") == mod.measured_section(example, record).rstrip()
    fmus = {"PDFeedforward.fmu": examples["controller"], "TwoInertiaDrive.fmu": examples["plant"]}
    for key in ("ours", "builtin"):
        args = [str(fmus.get(a, a)) for a in record[key]["command"].split()[2:]]
        assert args == [str(fmus.get(a, a)) for a in mod.EXAMPLE_RUNS[example][1 if key == "ours" else 2]]
        p = cli_in_process("run", *args, "--no-figures", "--out", str(tmp_path / key), cwd=tmp_path, fmu_dir=fmu_dir)
        assert p.returncode == 0, p.stderr
        metrics = json.loads((tmp_path / key / "metrics.json").read_text())
        for measure in ("rms_tracking_error", "max_tracking_error"):
            assert metrics[measure] == pytest.approx(record[key][measure], rel=1e-6), (key, measure)
