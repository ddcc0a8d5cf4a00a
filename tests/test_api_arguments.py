"""The Python API checks every argument before anything runs (cosim/arguments.py): a bad
argument is a ``cosim.ConfigError`` of one line that names the keyword argument, never a raw
TypeError, OverflowError, AttributeError, ValueError or FileNotFoundError from deep inside,
and never a command-line option (``--set``, ``--overwrite``); numpy scalars are numbers;
a controller label cannot name a folder outside the output folder.

Found by a fuzzer of the API (220 bad calls, 25 raw exceptions): ``stop_time=10**400``,
``plant=5``, ``cosim.load(None)``, ``workers="2"``, ``export_ssp("/proc/x.ssp")``,
``progress=5`` (failed in the middle of the run), ``controller=""`` and ``figures="no"``
(accepted), ``stop_time=np.int64(1)`` (refused), ``compare_controllers({"../X": "afsmc"},
out="c2")`` (wrote ``./X``)."""
from __future__ import annotations

import os

import numpy as np
import pytest

import cosim
from cli_helpers import copy_fmus
from cosim import arguments as arg
from cosim.api import Comparison, RunResult


def _result() -> RunResult:
    """A RunResult in memory, without a run (the methods' checks come before its data)."""
    from cosim.system_files import load_builtin_system
    return RunResult(np.zeros(1, dtype=[("time", "f8")]), {"status": "ok"}, load_builtin_system("paper"))


def _comparison() -> Comparison:
    return Comparison({}, _result().system)


def _call(name: str):
    """The callable a case names: ``cosim.<name>``, or ``RunResult.plot`` etc. on an instance."""
    if name.startswith("RunResult."):
        return getattr(_result(), name.split(".", 1)[1])
    if name.startswith("Comparison."):
        return getattr(_comparison(), name.split(".", 1)[1])
    if name in ("SweepResult.from_folder", "BenchResult.from_folder"):
        cls, method = name.split(".")
        return getattr(getattr(cosim, cls), method)
    return getattr(cosim, name)


T = {"stop_time": 0.01}         # short, should a check be missing and a run start
G = {"grid": {"plant.R": [1.0]}, **T}
B = {"suite": "tiny", "baselines": (), "stop_time": 0.05}
BIG = 10 ** 400                 # an int no float holds

#: (function, positional args, keyword args, words the message holds)
CASES = [
    # ---- run: numbers
    ("run", (), {"stop_time": BIG}, ["stop_time: must be a finite number > 0, got 1e+400"]),
    ("run", (), {"stop_time": float("nan")}, ["stop_time: must be a finite number > 0, got nan"]),
    ("run", (), {"stop_time": True}, ["stop_time: must be a finite number > 0, got True"]),
    ("run", (), {"stop_time": "1"}, ["stop_time:", "got '1'"]),
    ("run", (), {"stop_time": -1.0}, ["stop_time: must be a finite number > 0"]),
    ("run", (), {"step": 0, **T}, ["step: must be a finite number > 0, got 0"]),
    ("run", (), {"step": np.float64("inf"), **T}, ["step: must be a finite number > 0"]),
    ("run", (), {"step": [1e-3], **T}, ["step:", "got [0.001]"]),
    # ---- run: params
    ("run", (), {"params": {"plant.R": BIG}, **T}, ["params['plant.R']: must be a finite number or a boolean",
                                                      "1e+400"]),
    ("run", (), {"params": {"plant.R": float("inf")}, **T}, ["params['plant.R']: must be a finite number"]),
    ("run", (), {"params": {"plant.R": "1.0"}, **T}, ["params['plant.R']:", "got '1.0'"]),
    ("run", (), {"params": {"plant.R": None}, **T}, ["params['plant.R']:", "got None"]),
    ("run", (), {"params": {5: 1.0}, **T}, ["params: a key must be a name", "got 5"]),
    ("run", (), {"params": "plant.R=1", **T}, ["params: must be a dict"]),
    ("run", (), {"params": 5, **T}, ["params: must be a dict", "got 5"]),
    ("run", (), {"params": {"motor.R": 1.0}, **T}, ["params={'motor.R': 1.0}: unknown instance 'motor'"]),
    ("run", (), {"params": {"plant": 1.0}, **T}, ["params key 'plant'"]),
    # ---- run: names and paths
    ("run", (), {"plant": 5, **T}, ["plant: must be the path of a plant FMU", "got 5"]),
    ("run", (), {"plant": "", **T}, ["plant: must not be empty"]),
    ("run", (), {"plant": "missing.fmu", **T}, ["plant='missing.fmu': FMU file not found"]),
    ("run", (), {"controller": "", **T}, ["controller: must not be empty", "'afsmc'"]),
    ("run", (), {"controller": " ", **T}, ["controller: must not be empty"]),
    ("run", (), {"controller": 5, **T}, ["controller: must be", "got 5"]),
    ("run", (), {"controller": "lqr", **T}, ["controller='lqr': expected one of afsmc, smc, pid"]),
    ("run", (), {"controller": "missing.fmu", **T}, ["controller='missing.fmu': FMU file not found"]),
    ("run", (), {"algorithm": "", **T}, ["algorithm: must be 'gauss-seidel' or 'jacobi', got ''"]),
    ("run", (), {"algorithm": "rk4", **T}, ["algorithm: must be 'gauss-seidel' or 'jacobi', got 'rk4'"]),
    ("run", (), {"backend": "gpu", **T}, ["backend: must be 'fmi' or 'direct', got 'gpu'"]),
    ("run", (), {"backend": None, **T}, ["backend: must be 'fmi' or 'direct', got None"]),
    ("run", (), {"system": 5, **T}, ["system: must be a System, a built-in system name or a system file"]),
    ("run", (), {"system": "", **T}, ["system: must not be empty"]),
    ("run", (), {"system": "nosuch", **T}, ["system='nosuch': no such file and no built-in system"]),
    ("run", (), {"system": "friction_double", **T}, ["system='friction_double'", "(scenario='friction_double')"]),
    ("run", (), {"scenario": 5, **T}, ["scenario: must be a scenario name"]),
    ("run", (), {"scenario": "", **T}, ["scenario: must not be empty"]),
    ("run", (), {"scenario": "friction_double", "system": "paper", **T}, ["scenario and system exclude each other"]),
    ("run", (), {"fmu_dir": 5, **T}, ["fmu_dir: must be a folder", "got 5"]),
    ("run", (), {"fmu_dir": "", **T}, ["fmu_dir: must not be empty"]),
    ("run", (), {"out": 5, **T}, ["out: must be a folder", "got 5"]),
    ("run", (), {"out": "", **T}, ["out: must not be empty"]),
    ("run", (), {"out": b"r", **T}, ["out: must be a folder", "got b'r'"]),
    # ---- run: flags and the callback
    ("run", (), {"overwrite": "yes", **T}, ["overwrite: must be True or False, got 'yes'"]),
    ("run", (), {"overwrite": 1, **T}, ["overwrite: must be True or False, got 1"]),
    ("run", (), {"figures": "no", **T}, ["figures: must be True or False, got 'no'"]),
    ("run", (), {"figures": None, **T}, ["figures: must be True or False, got None"]),
    ("run", (), {"progress": 5, **T}, ["progress: must be a callable (a function) or None, got 5"]),
    ("run", (), {"progress": True, **T}, ["progress: must be a callable"]),
    # ---- compare_controllers
    ("compare_controllers", (None,), T, ["controllers: must be controller names or .fmu paths", "got None"]),
    ("compare_controllers", (5,), T, ["controllers: must be", "got 5"]),
    ("compare_controllers", ([""],), T, ["controllers: must not be empty"]),
    ("compare_controllers", ([5],), T, ["controllers: must be", "got 5"]),
    ("compare_controllers", ("",), T, ["controllers: must not be empty"]),
    ("compare_controllers", ("afsmc,afsmc",), T, ["controllers: 'afsmc' is given twice"]),
    ("compare_controllers", ({"../X": "afsmc"},), {"out": "c2", **T}, ["controllers: label '../X': a name is"]),
    ("compare_controllers", ({"a/b": "afsmc"},), T, ["controllers: label 'a/b'"]),
    ("compare_controllers", ({"..": "afsmc"},), T, ["controllers: label '..'"]),
    ("compare_controllers", ({"": "afsmc"},), T, ["controllers: label ''"]),
    ("compare_controllers", ({5: "afsmc"},), T, ["controllers: label 5"]),
    ("compare_controllers", ({"a": 5},), T, ["controllers['a']: must be", "got 5"]),
    ("compare_controllers", ({"a": "lqr"},), T, ["controllers='lqr': expected one of afsmc, smc, pid"]),
    ("compare_controllers", (["afsmc"],), {"progress": 5, **T}, ["progress: must be a callable"]),
    ("compare_controllers", (["afsmc"],), {"figures": "no", **T}, ["figures: must be True or False"]),
    ("compare_controllers", (["afsmc"],), {"stop_time": BIG}, ["stop_time: must be a finite number > 0"]),
    ("compare_controllers", (["afsmc"],), {"params": {"motor.R": 1.0}, **T}, ["params={'motor.R': 1.0}"]),
    ("compare_controllers", (["afsmc"],), {"backend": "", **T}, ["backend: must be 'fmi' or 'direct'"]),
    ("compare_controllers", (["afsmc"],), {"algorithm": "", **T}, ["algorithm: must be"]),
    ("compare_controllers", (["afsmc"],), {"out": 5, **T}, ["out: must be a folder"]),
    ("compare_controllers", (["afsmc"],), {"plant": 5, **T}, ["plant: must be"]),
    # ---- parameter_sweep
    ("parameter_sweep", (), {"workers": "2", **G}, ["workers: must be an integer >= 1, got '2'"]),
    ("parameter_sweep", (), {"workers": 1.5, **G}, ["workers: must be an integer >= 1, got 1.5"]),
    ("parameter_sweep", (), {"workers": 0, **G}, ["workers: must be an integer >= 1, got 0"]),
    ("parameter_sweep", (), {"workers": True, **G}, ["workers: must be an integer >= 1, got True"]),
    ("parameter_sweep", (), {"workers": 5000, **G}, ["workers=5000 is out of range"]),
    ("parameter_sweep", (), {"samples": 1.5, "random": {"plant.R": "uniform:1:2"}, **T},
     ["samples: must be an integer >= 1, got 1.5"]),
    ("parameter_sweep", (), {"seed": -1, **G}, ["seed: must be an integer >= 0, got -1"]),
    ("parameter_sweep", (), {"seed": "1", **G}, ["seed: must be an integer >= 0"]),
    ("parameter_sweep", (5,), T, ["grid: must be a dict", "got 5"]),
    ("parameter_sweep", ({"plant.R": BIG},), T, ["grid['plant.R']: must be a finite number, got 1e+400"]),
    ("parameter_sweep", ({"plant.R": [1.0, BIG]},), T, ["grid['plant.R']: must be a finite number, got 1e+400"]),
    ("parameter_sweep", ({"plant.R": [1.0, None]},), T, ["grid['plant.R']: must be a finite number, got None"]),
    ("parameter_sweep", ({"plant.R": None},), T, ["grid['plant.R']: must be a list of numbers", "got None"]),
    ("parameter_sweep", ({5: [1.0]},), T, ["grid: a name: must be a name", "got 5"]),
    ("parameter_sweep", (), {"random": {"plant.R": 5}, "samples": 2, **T},
     ["random['plant.R']: must be a distribution"]),
    ("parameter_sweep", (), {"random": "plant.R", "samples": 2, **T}, ["random: must be a dict"]),
    ("parameter_sweep", (), {"random": {"plant.R": "uniform:1:2"}, **T}, ["random needs samples"]),
    ("parameter_sweep", (), {"window_start": "x", **G}, ["window_start: must be a finite number, got 'x'"]),
    ("parameter_sweep", (), {"window_start": BIG, **G}, ["window_start: must be a finite number, got 1e+400"]),
    ("parameter_sweep", (), {"resume": True, **G}, ["resume=True needs out"]),
    ("parameter_sweep", (), {"resume": "yes", **G}, ["resume: must be True or False"]),
    ("parameter_sweep", (), {"retry_failed": 1, **G}, ["retry_failed: must be True or False, got 1"]),
    ("parameter_sweep", (), {"retry_failed": True, "out": "s", **G}, ["retry_failed=True needs resume=True"]),
    ("parameter_sweep", (), {"keep_runs": None, **G}, ["keep_runs: must be True or False"]),
    ("parameter_sweep", (), {"figures": "no", **G}, ["figures: must be True or False"]),
    ("parameter_sweep", (), {"progress": "no", **G}, ["progress: must be True or False"]),
    ("parameter_sweep", (), {"dask": "", **G}, ["dask: must be 'local' or a scheduler address"]),
    ("parameter_sweep", (), {"dask": 5, **G}, ["dask: must be", "got 5"]),
    ("parameter_sweep", (), {"controllers": 5, **G}, ["controllers: must be", "got 5"]),
    ("parameter_sweep", (), {"controllers": {"a": "afsmc"}, **G}, ["controllers: must be", "a list"]),
    ("parameter_sweep", (), {"controllers": ["x.y.fmu"], **G}, ["controllers: label 'x.y'"]),
    ("parameter_sweep", (), {"study": 5, **G}, ["study: must be a shipped study name or a study file"]),
    ("parameter_sweep", (), {"stop_time": BIG, "grid": {"plant.R": [1.0]}}, ["stop_time: must be a finite number > 0"]),
    ("parameter_sweep", (), {"step": "x", **G}, ["step: must be a finite number > 0"]),
    ("parameter_sweep", (), {"params": {"plant.R": BIG}, **G}, ["params['plant.R']: must be a finite number"]),
    ("parameter_sweep", (), {"plant": 5, **G}, ["plant: must be"]),
    ("parameter_sweep", (), {"out": 5, **G}, ["out: must be a folder"]),
    ("parameter_sweep", (), {"fmu_dir": 5, **G}, ["fmu_dir: must be a folder"]),
    # ---- benchmark
    ("benchmark", (None,), B, ["controllers: must be", "got None"]),
    ("benchmark", ([5],), B, ["controllers: must be", "got 5"]),
    ("benchmark", ([],), B, ["controllers: give at least one controller"]),
    ("benchmark", (["x.y.fmu"],), B, ["controllers: label 'x.y'"]),
    ("benchmark", (["afsmc"],), {**B, "suite": ""}, ["suite: must be a suite name"]),
    ("benchmark", (["afsmc"],), {**B, "suite": 5}, ["suite: must be a suite name", "got 5"]),
    ("benchmark", (["afsmc"],), {**B, "suite": "nope"}, ["suite='nope': unknown suite"]),
    ("benchmark", (["afsmc"],), {**B, "seeds": "x"}, ["seeds='x': 'x' is not train, test"]),
    ("benchmark", (["afsmc"],), {**B, "seeds": 1.5}, ["seeds: must be 'train', 'test'", "got 1.5"]),
    ("benchmark", (["afsmc"],), {**B, "seeds": -1}, ["seeds: must be an integer >= 0, got -1"]),
    ("benchmark", (["afsmc"],), {**B, "seeds": [7, True]}, ["seeds: must be an integer >= 0, got True"]),
    ("benchmark", (["afsmc"],), {**B, "seeds": None}, ["seeds: must be", "got None"]),
    ("benchmark", (["afsmc"],), {**B, "stop_time": 0}, ["stop_time: must be a finite number > 0, got 0"]),
    ("benchmark", (["afsmc"],), {**B, "stop_time": BIG}, ["stop_time: must be a finite number > 0, got 1e+400"]),
    ("benchmark", (["afsmc"],), {**B, "stop_time": 1e7}, ["stop_time must be > 0 and < 1e6 s"]),
    ("benchmark", (["afsmc"],), {**B, "baselines": 5}, ["baselines: must be a list of controller names", "got 5"]),
    ("benchmark", (["afsmc"],), {**B, "baselines": ["pid", 5]}, ["baselines: must be a controller name", "got 5"]),
    ("benchmark", (["afsmc"],), {**B, "baselines": ["lqr"]}, ["baselines='lqr'"]),
    ("benchmark", (["afsmc"],), {**B, "workers": "2"}, ["workers: must be an integer >= 1, got '2'"]),
    ("benchmark", (["afsmc"],), {**B, "resume": True}, ["resume=True needs out"]),
    ("benchmark", (["afsmc"],), {**B, "figures": "no"}, ["figures: must be True or False"]),
    ("benchmark", (["afsmc"],), {**B, "progress": None}, ["progress: must be True or False"]),
    ("benchmark", (["afsmc"],), {**B, "out": 5}, ["out: must be a folder"]),
    # ---- load and the results' methods
    ("load", (None,), {}, ["folder: must be a folder", "got None"]),
    ("load", (5,), {}, ["folder: must be a folder", "got 5"]),
    ("load", ("",), {}, ["folder: must not be empty"]),
    ("load", ("nosuch",), {}, ["folder '", "nosuch': no such folder"]),
    ("RunResult.plot", (5,), {}, ["folder: must be a folder", "got 5"]),
    ("RunResult.plot", (), {"overwrite": "yes"}, ["overwrite: must be True or False"]),
    ("RunResult.plot", (), {}, ["folder: this run was kept in memory"]),
    ("RunResult.save", (5,), {}, ["folder: must be a folder", "got 5"]),
    ("RunResult.save", (None,), {}, ["folder: must be a folder", "got None"]),
    ("RunResult.save", ("r",), {"figures": "no"}, ["figures: must be True or False"]),
    ("RunResult.save", ("r",), {"overwrite": 1}, ["overwrite: must be True or False"]),
    ("Comparison.plot", (5,), {}, ["folder: must be a folder", "got 5"]),
    ("Comparison.plot", (), {"overwrite": None}, ["overwrite: must be True or False"]),
    ("RunResult.from_folder", (None,), {}, ["folder: must be a run folder", "got None"]),
    ("SweepResult.from_folder", (5,), {}, ["folder: must be a sweep folder", "got 5"]),
    ("BenchResult.from_folder", (5,), {}, ["folder: must be a benchmark folder", "got 5"]),
    ("NewFolder", (5, "x"), {}, ["NewFolder: parent: must be a folder", "got 5"]),
    ("NewFolder", ("runs", "../x"), {}, ["NewFolder: stem must be a folder name", "'../x'"]),
    ("NewFolder", ("runs", ""), {}, ["NewFolder: stem: must be a folder name"]),
    # ---- prepare, parameters, export_ssp, build_fmus
    ("prepare", (), {"stop_time": BIG}, ["stop_time: must be a finite number > 0, got 1e+400"]),
    ("prepare", (), {"controller": ""}, ["controller: must not be empty"]),
    ("prepare", (), {"plant": 5}, ["plant: must be"]),
    ("prepare", (), {"params": {"motor.R": 1.0}}, ["params={'motor.R': 1.0}: unknown instance 'motor'"]),
    ("prepare", (), {"algorithm": "x"}, ["algorithm: must be 'gauss-seidel' or 'jacobi'"]),
    ("parameters", (None,), {}, ["model: must be a model name", "got None"]),
    ("parameters", (5,), {}, ["model: must be a model name", "got 5"]),
    ("parameters", ("",), {}, ["model: must not be empty"]),
    ("parameters", ("lqr",), {}, ["model 'lqr': no built-in model of that name"]),
    ("parameters", ("missing.fmu",), {}, ["model 'missing.fmu': FMU file not found"]),
    ("parameters", ("afsmc",), {"fmu_dir": 5}, ["fmu_dir: must be a folder", "got 5"]),
    ("export_ssp", ("/proc/x.ssp",), T, ["file='/proc/x.ssp'"]),
    ("export_ssp", (5,), T, ["file: must be the path of the archive", "got 5"]),
    ("export_ssp", (None,), T, ["file: must be the path of the archive", "got None"]),
    ("export_ssp", ("",), T, ["file: must not be empty"]),
    ("export_ssp", ("x.txt",), T, ["file='x.txt': must end in .ssp"]),
    ("export_ssp", ("x.ssp",), {"overwrite": "yes", **T}, ["overwrite: must be True or False"]),
    ("export_ssp", ("x.ssp",), {"stop_time": BIG}, ["stop_time: must be a finite number > 0"]),
    ("export_ssp", ("x.ssp",), {"controller": "", **T}, ["controller: must not be empty"]),
    ("build_fmus", (5,), {}, ["models: must be a model name or the path of a pythonfmu script", "got 5"]),
    ("build_fmus", ([5],), {}, ["models: must be", "got 5"]),
    ("build_fmus", ([""],), {}, ["models: must not be empty"]),
    ("build_fmus", (["NoSuchModel"],), {"out": 5}, ["out: must be a folder", "got 5"]),
    ("build_fmus", (["NoSuchModel"],), {"files": 5}, ["files: must be the path of a file", "got 5"]),
    ("build_fmus", (["NoSuchModel"],), {"files": [None]}, ["files: must be", "got None"]),
]


def _id(case) -> str:
    name, args, kwargs, _ = case
    shown = [arg.shown(a) for a in args] + [f"{k}={arg.shown(v)}" for k, v in kwargs.items() if k != "stop_time"
                                            or v != 0.01]
    return f"{name}({', '.join(shown)})"[:90]


@pytest.mark.parametrize("name, args, kwargs, words", CASES, ids=[_id(c) for c in CASES])
def test_a_bad_argument_is_a_config_error_naming_the_keyword(tmp_path, monkeypatch, name, args, kwargs, words):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COSIM_FMU_DIR", str(tmp_path / "fmus"))     # never used: refused before it is
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    with pytest.raises(cosim.ConfigError) as info:
        _call(name)(*args, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    for w in words:
        assert w in message, (w, message)
    assert "--" not in message, message        # a keyword argument, never a command-line option
    # nothing written (the FMU folder may be made, empty, when a name is checked against the system)
    assert set(os.listdir(tmp_path)) <= {"tmp", "fmus"} and os.listdir(tmp) == [], message
    assert not (tmp_path / "fmus").exists() or os.listdir(tmp_path / "fmus") == [], message


def test_every_public_function_is_covered():
    called = {c[0].split(".")[0] for c in CASES}
    public = {n for n in cosim.__all__ if callable(getattr(cosim, n)) and not isinstance(getattr(cosim, n), type)}
    assert public - {"list_systems", "list_scenarios"} <= called, public - called
    assert {"RunResult", "Comparison", "SweepResult", "BenchResult", "NewFolder"} <= called
    assert cosim.list_systems() and cosim.list_scenarios()          # they take no argument


# ---------------------------------------------------------------------- numbers of any real type
@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("api_arguments_fmus"), fmu_path, ("DCMotor", "AFSMC"))


def test_numpy_scalars_are_numbers(fmu_dir):
    res = cosim.run(stop_time=np.float64(0.05), step=np.float64(1e-3), params={"plant.sigma0": np.float32(300)},
                    fmu_dir=fmu_dir)
    assert res.status == "ok" and res.folder is None and res.steps == 50
    assert res.system.stop_time == 0.05 and type(res.system.stop_time) is float
    assert res.system.step == 1e-3 and type(res.system.step) is float
    system = cosim.prepare(stop_time=np.int64(1), step=np.float32(0.5), fmu_dir=fmu_dir)
    assert (system.stop_time, system.step) == (1.0, 0.5) and type(system.stop_time) is float


@pytest.mark.parametrize("value", [np.int64(2), np.int32(2), np.uint8(2), np.float64(2.0), np.float32(2.0), 2, 2.0,
                                   __import__("fractions").Fraction(2)])
def test_any_real_number_type_is_a_number(value):
    assert arg.positive(value, "stop_time") == 2.0 and type(arg.positive(value, "stop_time")) is float
    assert arg.params({"plant.R": value}) == {"plant.R": 2.0}


@pytest.mark.parametrize("value", [True, np.bool_(True), "2", None, [2], complex(2), 10 ** 400, float("nan")])
def test_what_is_not_a_number(value):
    with pytest.raises(cosim.ConfigError, match="^stop_time: must be a finite number > 0, got "):
        arg.positive(value, "stop_time", optional=False)


def test_counts_and_flags():
    assert arg.count(np.int64(3), "workers") == 3 and arg.count(None, "workers") is None
    assert arg.count(0, "seed", minimum=0) == 0
    for bad in (1.0, np.float64(1), True, "1", 0):
        with pytest.raises(cosim.ConfigError, match="^workers: must be an integer >= 1"):
            arg.count(bad, "workers")
    assert arg.flag(np.bool_(False), "figures") is False
    for bad in ("no", 0, None, "False"):
        with pytest.raises(cosim.ConfigError, match="^figures: must be True or False"):
            arg.flag(bad, "figures")


# ---------------------------------------------------------------------- labels never leave the folder
def test_a_label_that_is_a_path_is_refused_and_nothing_is_written(tmp_path, monkeypatch):
    """``compare_controllers({"../X": "afsmc"}, out="c2")`` wrote the run folder ./X, outside c2."""
    work = tmp_path / "work"
    tmp = tmp_path / "tmp"
    work.mkdir()
    tmp.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setenv("COSIM_FMU_DIR", str(tmp_path / "fmus"))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    for label in ("../X", "..", ".", "/tmp/X", "c2/../../X", "X/../..", "a\\b", " X", "X\n"):
        with pytest.raises(cosim.ConfigError, match="^controllers: label "):
            cosim.compare_controllers({label: "afsmc"}, out="c2", stop_time=0.01)
    # a label taken from an FMU's file stem: '...fmu' has the stem '..'
    (work / "...fmu").write_bytes(b"")
    with pytest.raises(cosim.ConfigError, match=r"^controllers: label '\.\.'"):
        cosim.compare_controllers(["afsmc", "...fmu"], out="c2", stop_time=0.01)
    (work / "...fmu").unlink()
    assert os.listdir(work) == [] and os.listdir(tmp) == [] and sorted(os.listdir(tmp_path)) == ["tmp", "work"]


def test_a_comparison_folder_whose_table_names_a_path_is_refused(tmp_path):
    """load() reads each controller's run folder by its label in comparison.csv: '../x' is
    refused instead of read from outside the folder."""
    folder = tmp_path / "c"
    folder.mkdir()
    (folder / "comparison.csv").write_text("controller,rms_tracking_error\n../x,1.0\n")
    with pytest.raises(cosim.ConfigError, match=r"comparison.csv: controller '\.\./x': a name is"):
        cosim.load(folder)


# ---------------------------------------------------------------------- the API's words
def test_an_existing_archive_names_overwrite_true(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.ssp").write_bytes(b"")
    with pytest.raises(cosim.ConfigError) as info:
        cosim.export_ssp("x.ssp", stop_time=0.01)
    assert str(info.value) == ("file='x.ssp': the file exists; pass overwrite=True to replace it, or choose another "
                               "name")


def test_an_earlier_run_folder_names_overwrite_true(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "metrics.json").write_text("{}")
    with pytest.raises(cosim.ConfigError) as info:
        cosim.run(out="r", stop_time=0.01)
    assert str(info.value).startswith("out='r': the folder holds an earlier run (metrics.json); pass overwrite=True")
    with pytest.raises(cosim.ConfigError) as info:
        _result().save("r")
    assert str(info.value).startswith("folder 'r': the folder holds an earlier run (metrics.json); pass "
                                      "overwrite=True")


@pytest.mark.parametrize("cli, api", [
    ("--set 'motor.R=1.0': unknown instance 'motor'", "params={'motor.R': 1.0}: unknown instance 'motor'"),
    ("--set 'plant.on=true': x", "params={'plant.on': True}: x"),
    ("--set plant.R is given twice", "params: plant.R is given twice"),
    ("--out 'r': the folder holds an earlier run (metrics.json); pass --overwrite to replace it",
     "out='r': the folder holds an earlier run (metrics.json); pass overwrite=True to replace it"),
    ("--out 'r': another cosim command (process 7) is writing into this folder; not even --overwrite replaces it",
     "out='r': another cosim command (process 7) is writing into this folder; not even overwrite=True replaces it"),
    ("--resume needs --out DIR: the folder of the sweep to continue",
     "resume=True needs out: the folder of the sweep to continue"),
    ("--retry-failed needs --resume", "retry_failed=True needs resume=True"),
    ("cosim: warning: the cases will have no measures (give --window-start)",
     "cosim: warning: the cases will have no measures (give window_start=)"),
    ("--window-start 3 s is out of range", "window_start=3 s is out of range"),
    ("--workers 0 is out of range: --workers must be >= 1", "workers=0 is out of range: workers must be >= 1"),
    ("--controller 'lqr': expected one of afsmc", "controller='lqr': expected one of afsmc"),
    ("--scenario and --system exclude each other", "scenario and system exclude each other"),
    ("--system 'x': no built-in system; 'x' is a scenario (--scenario x, scenario='x')",
     "system='x': no built-in system; 'x' is a scenario (scenario='x')"),
    ("cut it, or use --algorithm jacobi", "cut it, or use algorithm='jacobi'"),
    ("summary.csv exists: pass --resume to continue that sweep, or choose another --out",
     "summary.csv exists: pass resume=True to continue that sweep, or choose another out folder"),
    ("export-ssp 'x.ssp': the file exists", "file='x.ssp': the file exists"),
    ("--fmu-dir '': an empty path", "fmu_dir='': an empty path"),
    ("no option here", "no option here"),
])
def test_api_words(cli, api):
    assert arg.api_words(cli) == api


def test_the_controllers_keyword_of_a_study():
    assert arg.api_words("--controller: empty list", "controllers") == "controllers: empty list"


def test_the_command_line_keeps_its_options_words(tmp_path, monkeypatch, capsys):
    """The command line calls the same functions: its refusals name its options."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.ssp").write_bytes(b"")
    from cosim.arguments import command_line_words
    with command_line_words(), pytest.raises(cosim.ConfigError,
                                             match=r"^export-ssp 'x.ssp': the file exists; pass --overwrite"):
        cosim.export_ssp("x.ssp", stop_time=0.01)
    from cosim.cli import main
    assert main(["export-ssp", "x.ssp", "--stop-time", "0.01"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    with pytest.raises(cosim.ConfigError, match=r"^file='x.ssp': the file exists; pass overwrite=True"):
        cosim.export_ssp("x.ssp", stop_time=0.01)


def test_a_warning_of_a_sweep_names_the_keyword(fmu_dir, tmp_path, monkeypatch, capsys):
    """The sweep warns that its cases have no measures (the window starts after stop_time):
    the API's warning (a CosimWarning, nothing printed) says ``window_start=``, not ``--window-start``."""
    import warnings
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sw = cosim.parameter_sweep({"plant.F_c": [1.5]}, stop_time=0.05, workers=np.int64(1), fmu_dir=fmu_dir)
    assert len(sw.summary) == 1 and sw.failed == 0
    assert capsys.readouterr().err == ""
    texts = [str(w.message) for w in caught if issubclass(w.category, cosim.CosimWarning)]
    assert len(texts) == 1 and "(give window_start=)" in texts[0] and "--" not in texts[0], texts


def test_the_apis_choices_are_the_masters():
    from cosim import api, direct, system
    assert api.ALGORITHMS is system.ALGORITHMS and api.BACKENDS == direct.BACKENDS
