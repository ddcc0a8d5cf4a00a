"""Findings of issue 20, each seen when the project was tried as a new user would, each
with the check that failed before its fix: export-ssp replaced an archive silently; a
sweep or a benchmark mixed its files into a run or another study; the bench help's
windows did not say they follow --stop-time; a refused --resume did not say what
differs; ``cosim build`` wrote ``error:`` instead of ``cosim: error:``; argparse took
``--controller`` for ``--controllers``; and, found on the way, ``cosim compare`` dropped a
``--set controller.X`` when it swapped each controller in."""
from __future__ import annotations

import json
import os
import zipfile

import pytest

from cli_helpers import copy_fmus
from cosim.bench.plan import windows_for
from cosim.cli import _parser, main as cli_main


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    from cosim.ssp import signal_models
    from cosim.system_files import load_builtin_system
    signals = signal_models(load_builtin_system("paper"))
    return copy_fmus(tmp_path_factory.mktemp("finding_fmus"), fmu_path,
                     ("DCMotor", "AFSMC", "PID", "SMC", "Sensor", *signals))


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("cosim: error: ") and err.count("\n") == 1, err
    return err


# ---------------------------------------------------------------------- export-ssp
def test_export_ssp_refuses_an_existing_archive_unless_overwrite(tmp_path, fmu_dir, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "paper.ssp"
    target.write_bytes(b"an archive of mine")
    assert cli_main(["export-ssp", "paper.ssp", "--stop-time", "0.5", "--fmu-dir", str(fmu_dir)]) == 2
    assert one_line_error(capsys) == ("cosim: error: export-ssp 'paper.ssp': the file exists; pass --overwrite to "
                                      "replace it, or choose another name\n")
    assert target.read_bytes() == b"an archive of mine"
    assert cli_main(["export-ssp", "paper.ssp", "--stop-time", "0.5", "--fmu-dir", str(fmu_dir),
                     "--overwrite"]) == 0
    assert "SystemStructure.ssd" in zipfile.ZipFile(target).namelist()
    assert sorted(os.listdir(tmp_path)) == ["paper.ssp"]


# ---------------------------------------------------------------------- sweep/bench --out
def _folder(path, files: dict):
    path.mkdir()
    for name, text in files.items():
        (path / name).write_text(text)
    return path


RUN = {"results.csv": "time\n0\n", "metrics.json": "{}\n", "system.json": "{}\n"}
SWEEP = {"summary.csv": "case_id\n", "sweep.json": "{}\n"}
BENCH = {"runs.csv": "case_id\n", "bench.json": "{}\n", "scorecard.csv": "case\n"}
COMPARISON = {"comparison.csv": "controller\n", "comparison.md": "| controller |\n"}


@pytest.mark.parametrize("files, expected", [
    (RUN, "holds a run (results.csv), not a sweep"),
    (BENCH, "holds a benchmark (runs.csv), not a sweep"),
    (COMPARISON, "holds a comparison (comparison.csv), not a sweep"),
    ({"notes.txt": "mine"}, "is not empty (notes.txt) and holds no sweep"),
], ids=["run", "benchmark", "comparison", "user files"])
def test_sweep_out_refuses_a_folder_of_other_output(tmp_path, fmu_dir, capsys, files, expected):
    out = _folder(tmp_path / "out", files)
    rc = cli_main(["sweep", "--grid", "plant.F_c=2,3", "--stop-time", "0.2", "--fmu-dir", str(fmu_dir),
                   "--no-progress", "--out", str(out)])
    assert rc == 2
    assert expected in one_line_error(capsys)
    assert {p.name: p.read_text() for p in out.iterdir()} == files       # nothing mixed in


@pytest.mark.parametrize("files, expected", [
    (RUN, "holds a run (results.csv), not a benchmark"),
    (SWEEP, "holds a sweep (summary.csv), not a benchmark"),
    ({"notes.txt": "mine"}, "is not empty (notes.txt) and holds no benchmark"),
], ids=["run", "sweep", "user files"])
def test_bench_out_refuses_a_folder_of_other_output(tmp_path, fmu_dir, capsys, files, expected):
    out = _folder(tmp_path / "out", files)
    rc = cli_main(["bench", "--controllers", "pid", "--baselines", "none", "--suite", "tiny", "--stop-time", "0.5",
                   "--fmu-dir", str(fmu_dir), "--no-progress", "--out", str(out)])
    assert rc == 2
    assert expected in one_line_error(capsys)
    assert {p.name: p.read_text() for p in out.iterdir()} == files


# ---------------------------------------------------------------------- bench windows
def test_bench_help_says_how_the_windows_follow_the_stop_time(capsys):
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["bench", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "The windows depend on the run length T (--stop-time): paper = [2, 10] s and converged = the last " \
           "2 s, [T - 2, T], when T >= 10 s (the default T = 30 s); for a shorter run paper = [2, T] (T > 2 s; " \
           "[T/5, T] if T <= 2 s) and converged = the last T/5." in text
    # ... and that is what the benchmark uses
    for T in (30.0, 10.0):
        assert windows_for(T) == {"paper": (2.0, 10.0), "converged": (T - 2.0, T)}
    for T in (9.0, 5.0, 2.5):
        assert windows_for(T) == {"paper": (2.0, T), "converged": (T - T / 5, T)}
    for T in (2.0, 1.0):
        assert windows_for(T) == {"paper": (T / 5, T), "converged": (T - T / 5, T)}


# ---------------------------------------------------------------------- --resume
def test_sweep_resume_refusal_says_which_settings_differ(tmp_path, fmu_dir, capsys):
    out = tmp_path / "sw"
    args = ["sweep", "--grid", "plant.F_c=2", "--window-start", "0.1", "--fmu-dir", str(fmu_dir), "--workers", "1",
            "--no-progress", "--no-figures", "--out", str(out)]
    assert cli_main([*args, "--stop-time", "0.2"]) == 0
    capsys.readouterr()
    assert cli_main([*args, "--stop-time", "0.3", "--set", "plant.R=0.6", "--resume"]) == 2
    err = one_line_error(capsys)
    assert "holds another study; what differs (recorded -> now): stop_time: 0.2 -> 0.3; " \
           "instances.plant.parameters.R: not set -> 0.6; use another --out" in err, err


def test_bench_resume_refusal_says_which_settings_differ(tmp_path, fmu_dir, capsys):
    from cosim.bench.plan import BenchPlan
    recorded = BenchPlan(["pid"], "tiny", "train", 1.0, [], fmu_dir=fmu_dir).settings()
    out = _folder(tmp_path / "b", {"runs.csv": "case_id\n"})
    (out / "bench.json").write_text(json.dumps({"digest": "of another benchmark", "settings": recorded}))
    rc = cli_main(["bench", "--controllers", "pid", "--baselines", "none", "--suite", "tiny", "--stop-time", "0.5",
                   "--fmu-dir", str(fmu_dir), "--no-progress", "--out", str(out), "--resume"])
    assert rc == 2
    err = one_line_error(capsys)
    assert "holds another benchmark; what differs (recorded -> now): stop_time: 1.0 -> 0.5; " \
           "windows.paper: [0.2, 1.0] -> [0.1, 0.5]" in err, err


# ---------------------------------------------------------------------- cosim build
def test_cosim_build_errors_begin_like_every_other_command(tmp_path, capsys):
    assert cli_main(["build", "NoSuchModel", "--out", str(tmp_path / "fmus")]) == 2
    err = one_line_error(capsys)
    assert err.startswith("cosim: error: unknown model(s) NoSuchModel")
    (tmp_path / "afile").write_text("x")
    assert cli_main(["build", "DCMotor", "--out", str(tmp_path / "afile")]) == 2
    assert one_line_error(capsys).startswith("cosim: error: --out")


# ---------------------------------------------------------------------- abbreviations
def test_an_abbreviated_option_is_an_unknown_option(capsys):
    """``cosim compare --controller X.fmu`` was taken for ``--controllers`` and ran X alone."""
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["compare", "--controller", "x.fmu"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments: --controller x.fmu" in err and err.count("\n") == 1
    with pytest.raises(SystemExit):
        _parser().parse_args(["run", "--stop", "1"])
    assert "unrecognized arguments: --stop 1" in capsys.readouterr().err


def test_no_parser_accepts_abbreviations():
    parser = _parser()
    subparsers = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    parsers = [parser, *subparsers[0].choices.values()]
    assert {"run", "compare", "sweep", "bench", "build", "export-ssp"} <= set(subparsers[0].choices)
    assert all(p.allow_abbrev is False for p in parsers)


# ---------------------------------------------------------------------- compare --set controller.*
def test_compare_sets_controller_parameters_on_every_controller(tmp_path, fmu_dir, capsys, monkeypatch):
    """``cosim compare --set controller.X=v`` checked X on every controller, then dropped it
    when it swapped each controller in (system.json had no X). X: a parameter both FMUs
    have, read from their modelDescriptions, set at its default."""
    import cosim
    pa, pp = cosim.parameters("afsmc", fmu_dir=fmu_dir), cosim.parameters("pid", fmu_dir=fmu_dir)
    name = sorted(n for n in set(pa) & set(pp) if isinstance(pa[n]["start"], float)
                  and pa[n]["start"] == pp[n]["start"])[0]
    monkeypatch.chdir(tmp_path)
    assert cli_main(["compare", "--controllers", "afsmc,pid", "--stop-time", "0.1", "--fmu-dir", str(fmu_dir),
                     "--set", f"controller.{name}={pa[name]['start']!r}", "--out", "c", "--no-figures"]) == 0
    for label in ("afsmc", "pid"):
        params = json.loads((tmp_path / "c" / label / "system.json").read_text())["instances"]["controller"]
        assert params["parameters"] == {name: pa[name]["start"]}, label


def test_an_unknown_option_points_at_the_subcommands_help_and_its_nearest_option(capsys):
    from cosim.cli import main
    with pytest.raises(SystemExit) as info:
        main(["compare", "--controller", "pid"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == ("cosim compare: error: unrecognized arguments: --controller pid (--controller: did you mean "
                   "--controllers?; see cosim compare --help)\n")
    with pytest.raises(SystemExit):
        main(["run", "--bogus"])
    assert capsys.readouterr().err == "cosim run: error: unrecognized arguments: --bogus (see cosim run --help)\n"


def test_one_spelling_for_the_controllers_of_compare_sweep_and_bench(capsys):
    """compare took --controllers a,b, sweep --controller a,b, bench --controller a b: now
    --controllers everywhere, commas or spaces; the old spelling is read with one line."""
    from cosim.cli import _controllers, _parser
    for command in (["compare"], ["sweep", "--grid", "plant.J=1"], ["bench"]):
        args = _parser().parse_args(command + ["--controllers", "afsmc,smc", "pid"])
        assert _controllers(args, command[0]) == ["afsmc", "smc", "pid"]
    for command in (["sweep", "--grid", "plant.J=1"], ["bench"]):
        args = _parser().parse_args(command + ["--controller", "afsmc", "pid"])
        assert _controllers(args, command[0]) == ["afsmc", "pid"]
        assert capsys.readouterr().err == (f"cosim: warning: cosim {command[0]} --controller is the old spelling of "
                                           "--controllers; it is read for this release and goes in the next\n")
    args = _parser().parse_args(["bench", "--controller", "pid", "--controllers", "smc"])
    with pytest.raises(Exception, match="give the controllers once"):
        _controllers(args, "bench")
