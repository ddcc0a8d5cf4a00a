"""The Python API (cosim/api.py) as a user meets it: ``cosim.run`` reproduces ``cosim run``
bit for bit, a run folder of the command line loads back into the same result, the errors
are the documented classes with the command line's one-line messages (in the API's words:
its keyword arguments where the command line names its options), runs stay in memory
unless a folder is given, and a folder follows the command line's rules."""
from __future__ import annotations

import csv
import importlib.metadata
import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import cosim
from cli_helpers import copy_fmus, run_cli
from cosim.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
#: the only metrics.json field that differs between two runs of the same inputs: the measured
#: wall time of the co-simulation loop
WALL_TIME_FIELDS = ("wall_time_s",)
STOP = 2.2          # the paper's measures start at t = 2 s
PARAMS = {"plant.sigma0": 300.0, "source.2.amplitude": 7.5}


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("api_fmus"), fmu_path, ("DCMotor", "AFSMC", "PID"))


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory, fmu_dir):
    """``cosim run`` as a user types it, with the inputs the API gets below."""
    cwd = tmp_path_factory.mktemp("cli")
    p = run_cli("run", "--controller", "pid", "--algorithm", "jacobi", "--stop-time", str(STOP),
                "--set", "plant.sigma0=300", "--set", "source.2.amplitude=7.5", "--out", "r", "--no-figures",
                cwd=cwd, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    return cwd / "r"


@pytest.fixture(scope="module")
def api_run(fmu_dir):
    return cosim.run(controller="pid", algorithm="jacobi", stop_time=STOP, params=PARAMS, fmu_dir=fmu_dir)


def _without_wall_time(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in WALL_TIME_FIELDS}


def test_run_reproduces_cosim_run_bit_for_bit(cli_run, api_run, tmp_path):
    # the trajectories: every value equals the file's, parsed by Python's own float()
    with open(cli_run / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert api_run.columns == rows[0]
    values = np.array([[float(x) for x in r] for r in rows[1:]])
    for j, name in enumerate(rows[0]):
        assert api_run[name].tobytes() == values[:, j].tobytes(), name
    # the measures and the run record, wall time aside
    cli_metrics = json.loads((cli_run / "metrics.json").read_text())
    assert _without_wall_time(api_run.metrics) == _without_wall_time(cli_metrics)
    assert api_run.measures["rms_tracking_error"] == cli_metrics["rms_tracking_error"] is not None
    # written as a run folder, the files are the command line's byte for byte
    folder = api_run.save(tmp_path / "api", figures=False)
    for name in ("results.csv", "system.json"):
        assert (folder / name).read_bytes() == (cli_run / name).read_bytes(), name
    wall = re.compile(r'^  "(%s)": .*\n' % "|".join(WALL_TIME_FIELDS), re.M)
    assert wall.sub("", (folder / "metrics.json").read_text()) == wall.sub("", (cli_run / "metrics.json").read_text())
    assert api_run.system.to_dict() == cosim.load(cli_run).system.to_dict()
    assert api_run.system.instances["controller"].fmu.endswith("PID.fmu")
    assert api_run.system.stop_time == STOP and api_run.system.algorithm == "jacobi"


def test_a_folder_of_the_command_line_loads_into_the_same_result(cli_run, api_run):
    loaded = cosim.load(cli_run)
    assert isinstance(loaded, cosim.RunResult) and loaded.folder == cli_run
    assert loaded.trajectories.dtype == api_run.trajectories.dtype
    assert np.array_equal(loaded.trajectories, api_run.trajectories)
    assert loaded.status == "ok" and loaded.steps == round(STOP / 1e-3)
    assert _without_wall_time(loaded.metrics) == _without_wall_time(api_run.metrics)
    assert loaded["plant.theta"].shape == (loaded.steps + 1,)
    with pytest.raises(KeyError, match="did you mean 'plant.theta'"):
        loaded["plant.thta"]


@pytest.mark.parametrize("cli_args, api_kwargs", [
    (["--set", "plant.R=0"], {"params": {"plant.R": 0}}),
    (["--set", "plant.sigma_0=300"], {"params": {"plant.sigma_0": 300}}),
    (["--controller", "lqr"], {"controller": "lqr"}),
    (["--scenario", "frictoin_double"], {"scenario": "frictoin_double"}),
    (["--plant", "missing.fmu"], {"plant": "missing.fmu"}),
    (["--system", "nofile.toml"], {"system": "nofile.toml"}),
])
def test_refusals_are_config_errors_with_the_command_lines_line(tmp_path, fmu_dir, capsys, monkeypatch,
                                                                cli_args, api_kwargs):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["run", "--stop-time", "0.1", "--fmu-dir", str(fmu_dir), *cli_args]) == 2
    line = capsys.readouterr().err
    assert line.startswith("cosim: error: ") and line.count("\n") == 1
    with pytest.raises(cosim.ConfigError) as info:
        cosim.run(stop_time=0.1, fmu_dir=fmu_dir, **api_kwargs)
    assert isinstance(info.value, cosim.CosimError) and isinstance(info.value, ValueError)
    # the same line, naming the keyword (controller='lqr') where the command line names its option
    from cosim.arguments import api_words
    assert f"cosim: error: {info.value}\n" == api_words(line) and "--" not in str(info.value)
    assert os.listdir(tmp_path) == []          # refused: nothing written


def test_a_run_refused_by_the_fmu_is_a_simulation_error_with_the_cli_message(tmp_path, fmu_dir, capsys,
                                                                               monkeypatch):
    """A value only the FMU refuses (at initialisation): exit 1 on the command line, a
    SimulationError here, with the same line."""
    monkeypatch.chdir(tmp_path)
    assert cli_main(["run", "--stop-time", "0.1", "--fmu-dir", str(fmu_dir), "--set", "controller.b=0"]) == 1
    line = capsys.readouterr().err
    with pytest.raises(cosim.SimulationError) as info:
        cosim.run(stop_time=0.1, fmu_dir=fmu_dir, params={"controller.b": 0})
    assert isinstance(info.value, cosim.CosimError)
    assert line == f"cosim: run failed: {info.value}\n"
    assert info.value.result is None            # refused at initialisation: no row ran


def test_a_run_failing_mid_run_keeps_its_rows(tmp_path, fmu_dir, capsys, monkeypatch):
    """The plant diverges in the second step: the rows before it come back with the error,
    in memory and in the run folder, and the message is the command line's."""
    monkeypatch.chdir(tmp_path)
    assert cli_main(["run", "--stop-time", "0.5", "--fmu-dir", str(fmu_dir), "--set", "source.2.amplitude=1e300",
                     "--out", "cli", "--no-figures"]) == 1
    line = capsys.readouterr().err
    with pytest.raises(cosim.SimulationError) as info:
        cosim.run(stop_time=0.5, fmu_dir=fmu_dir, params={"source.2.amplitude": 1e300})
    assert line == f"cosim: run failed: {info.value} (output so far in cli)\n"
    partial = info.value.result
    assert partial.status == "failed" and partial.message == str(info.value) and partial.steps == 1
    assert np.array_equal(partial.trajectories, cosim.load("cli").trajectories) and len(partial.trajectories) == 1
    with pytest.raises(cosim.SimulationError) as info:
        cosim.run(stop_time=0.5, fmu_dir=fmu_dir, params={"source.2.amplitude": 1e300}, out="api")
    assert info.value.cosim_folder == tmp_path / "api" and cosim.load("api").status == "failed"


def test_in_memory_by_default_and_a_folder_follows_the_cli_rules(tmp_path, fmu_dir, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    res = cosim.run(stop_time=0.2, fmu_dir=fmu_dir)
    assert res.folder is None and res.status == "ok" and len(res.trajectories) == 201
    assert sorted(os.listdir(tmp_path)) == ["tmp"] and os.listdir(tmp) == []   # nothing left anywhere
    with pytest.raises(cosim.ConfigError, match="kept in memory"):
        res.plot()
    # a run folder: refused when it holds a run, replaced whole with overwrite
    first = cosim.run(stop_time=0.2, fmu_dir=fmu_dir, out="r")
    assert first.folder == tmp_path / "r" and len(list((tmp_path / "r").glob("*.png"))) == 5
    with pytest.raises(cosim.ConfigError, match="holds an earlier run.*overwrite"):
        cosim.run(stop_time=0.2, fmu_dir=fmu_dir, out="r", figures=False)
    again = cosim.run(stop_time=0.3, fmu_dir=fmu_dir, out="r", overwrite=True, figures=False)
    assert sorted(os.listdir(tmp_path / "r")) == [".cosim-manifest.json", "metrics.json", "results.csv",
                                                  "system.json"]   # no stale PNG; the record
    assert again.steps == 300 and cosim.load("r").steps == 300
    with pytest.raises(cosim.ConfigError, match="holds an earlier run"):
        res.save("r")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my notes")
    with pytest.raises(cosim.ConfigError, match="holds no cosim output"):
        res.save("mine", overwrite=True)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "my notes"
    assert os.listdir(tmp) == []


def test_names_version_and_type_marker():
    assert cosim.__version__ == importlib.metadata.version("servo-cosim")
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert f'version = "{cosim.__version__}"' in pyproject
    import re
    data = re.search(r'^"cosim" = \[(.*)\]$', pyproject, re.M)       # the package's data files
    assert (ROOT / "cosim" / "py.typed").is_file() and data and '"py.typed"' in data.group(1)
    assert '"*.c"' in data.group(1)                 # cosim/fmi_calls.c, compiled on first use
    import pkgutil
    from importlib import import_module
    api = import_module("cosim.api")
    for mod in pkgutil.walk_packages(cosim.__path__, "cosim."):     # a submodule never hides an API name
        if not mod.name.endswith("__main__"):
            import_module(mod.name)
    for name in cosim.__all__:
        if name != "__version__":
            assert getattr(cosim, name) is getattr(api, name), name
    assert {"run", "compare_controllers", "parameter_sweep", "benchmark", "load", "RunResult", "ConfigError",
            "SimulationError", "BuildError", "CosimError"} <= set(cosim.__all__)
    assert issubclass(cosim.BuildError, cosim.CosimError) and issubclass(cosim.SimulationError, cosim.CosimError)


def test_parameters_come_from_the_model_description(fmu_dir):
    """Generic: every parameter of the FMU, with its start value and unit, none named here."""
    from cosim.fmu_loader import ModelInfo
    for model in ("afsmc", "DCMotor"):
        params = cosim.parameters(model, fmu_dir=fmu_dir)
        fmu = {"afsmc": "AFSMC"}.get(model, model)
        info = ModelInfo.read(fmu_dir / f"{fmu}.fmu")
        assert list(params) == info.parameter_names
        for name, p in params.items():
            assert set(p) == {"start", "unit", "min", "max", "description"}
            assert p["min"] == info.variables[name].min and p["max"] == info.variables[name].max
    with pytest.raises(cosim.ConfigError, match="no built-in model"):
        cosim.parameters("lqr", fmu_dir=fmu_dir)


def test_compare_sweep_and_bench_return_arrays(tmp_path, fmu_dir, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # a parameter both controllers have (read from their FMUs), set at its default: every
    # controller runs with it (the command line dropped a --set controller.* when it swapped
    # the controller in)
    pa, pp = cosim.parameters("afsmc", fmu_dir=fmu_dir), cosim.parameters("pid", fmu_dir=fmu_dir)
    shared = sorted(n for n in set(pa) & set(pp) if isinstance(pa[n]["start"], float)
                    and pa[n]["start"] == pp[n]["start"])
    name = shared[0]
    cmp = cosim.compare_controllers(["afsmc", "pid"], stop_time=STOP, fmu_dir=fmu_dir,
                                    params={f"controller.{name}": pa[name]["start"]})
    assert list(cmp.table["controller"]) == ["afsmc", "pid"] and cmp.folder is None
    for r in cmp.results.values():
        assert r.system.instances["controller"].parameters[name] == pa[name]["start"]
    for label, row in zip(("afsmc", "pid"), cmp.rows):
        assert row["rms_tracking_error"] == cmp.results[label].measures["rms_tracking_error"] > 0
    sw = cosim.parameter_sweep({"plant.F_c": [1.5, 2.5]}, stop_time=0.3, window_start=0.1, workers=1,
                               fmu_dir=fmu_dir)
    assert list(sw.summary["plant.F_c"]) == [1.5, 2.5] and sw.failed == 0 and sw.folder is None
    assert np.all(sw.summary["rms_tracking_error"] > 0)
    assert os.listdir(tmp_path) == []


def test_readme_python_example_runs_as_written(tmp_path, monkeypatch):
    readme = (ROOT / "README.md").read_text()
    code = re.search(r"## Use from Python.*?```python\n(.*?)```", readme, re.S).group(1)
    script = tmp_path / "example.py"
    script.write_text(code)
    monkeypatch.chdir(tmp_path)
    import subprocess
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MPLBACKEND": "Agg"})
    assert p.returncode == 0, p.stderr
    assert "allowed range: R > 0" in p.stdout
    assert len(list((tmp_path / "figures").glob("fig*.png"))) == 5
    assert cosim.load(tmp_path / "my_run").status == "ok"


def test_docs_api_md_is_generated_from_the_docstrings():
    import subprocess
    p = subprocess.run([sys.executable, str(ROOT / "docs" / "api_reference.py"), "--check"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    page = (ROOT / "docs" / "api.md").read_text()
    for name in cosim.__all__:
        if name != "__version__":
            assert f"cosim.{name}" in page, name
    assert "](docs/api.md)" in (ROOT / "README.md").read_text()


def test_result_folders_load_with_a_damaged_or_missing_description(tmp_path):
    """The tables are the results: a sweep or bench folder whose sweep.json / bench.json is
    missing or not JSON still loads (description {}); one without its tables is refused."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "summary.csv").write_text("case_id,plant.F_c,rms_tracking_error,status,message\n0,1.5,2.5e-05,ok,\n")
    (sweep / "sweep.json").write_text("{not json")
    sw = cosim.SweepResult.from_folder(sweep)
    assert sw.description == {} and list(sw.summary["plant.F_c"]) == [1.5] and sw.failed == 0
    (sweep / "sweep.json").write_text('{"cases": 1}')
    assert cosim.SweepResult.from_folder(sweep).description == {"cases": 1}
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "scorecard.csv").write_text("case,controller,status\npaper,afsmc,ok\n")
    with pytest.raises(cosim.ConfigError, match="not a benchmark folder .no runs.csv."):
        cosim.BenchResult.from_folder(bench)
    (bench / "runs.csv").write_text("case_id,case,controller,status\n0,paper,afsmc,ok\n")
    b = cosim.BenchResult.from_folder(bench)
    assert b.description == {} and list(b.scorecard["case"]) == ["paper"]
    with pytest.raises(cosim.ConfigError, match="not a sweep folder"):
        cosim.SweepResult.from_folder(bench)
