"""Output folders: ``--overwrite`` replaces only what cosim wrote, one writer per folder at a
time, and the temporary folders of killed runs are removed by the next one (cosim.output).

* The record: a folder a command wrote keeps ``.cosim-manifest.json``; ``--overwrite``
  refuses a folder holding anything it does not list (a user's NOTE.txt, an analysis/
  folder, a file inside a controller's subfolder), the files intact, in one line naming the
  first foreign entry. Before, ``--overwrite`` deleted them (exit 0). A folder of an earlier
  version (no record) is judged by the known layout of a run, a comparison, a sweep, a
  benchmark.
* The claim: two ``cosim run --overwrite`` into one folder both exited 0, one run's output
  gone; now the second is refused (exit 2, one line) while the first writes. A lock of a
  killed process is taken over.
* Temporary folders: a SIGKILLed run left ``$TMPDIR/cosim_plant_*`` and
  ``cosim_controller_*`` (the extracted FMUs) for good; now they carry the process id and
  its start time, and the next process removes those of processes that are gone.

Most tests call cosim.output in-process; three run the ``cosim`` command.
"""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import COSIM, cli_env, copy_fmus, release, run_cli, start_held
from cosim import output
from cosim.errors import ConfigError
from cosim.output import MANIFEST, OutputFolder, claimed, foreign_entries, read_record

RUN_FILES = {"results.csv": "time,x\n0,1\n", "metrics.json": '{"status": "ok"}\n'}


def _dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def _system_json(figures=("fig2_friction.png",)):
    return json.dumps({"name": "t", "figures": [{"file": f} for f in figures]}) + "\n"


def _fill(folder: Path, files: dict) -> Path:
    """Write ``files`` (relative path -> text) under ``folder``."""
    for rel, text in files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return folder


def _run_files(prefix="", figures=("fig2_friction.png",)):
    files = {prefix + k: v for k, v in RUN_FILES.items()}
    files[prefix + "system.json"] = _system_json(figures)
    files.update({prefix + f: "png" for f in figures})
    return files


def _written(path: Path, files: dict, overwrite=False) -> Path:
    """``files`` written through OutputFolder, as a command writes them."""
    with OutputFolder(path, path.parent, "run", overwrite) as out:
        _fill(out.work, files)
    return path


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def _one_line(e) -> str:
    msg = str(e.value)
    assert "\n" not in msg, msg
    return msg


COMPARISON = {"comparison.csv": "controller\nafsmc\n", "comparison.md": "| controller |\n",
              "compare_tracking_error.png": "png", **_run_files("afsmc/"), **_run_files("pid/")}


# ---------------------------------------------------------------------- the record
def test_a_folder_keeps_the_record_of_what_cosim_wrote(tmp_path):
    run = _written(tmp_path / "run", COMPARISON)
    assert read_record(run) == set(COMPARISON) | {"afsmc/", "pid/"}
    assert foreign_entries(run) == []
    assert sorted(os.listdir(tmp_path)) == ["run"]              # no lock file, no work folder left


@pytest.mark.parametrize("mine, first", [
    ({"NOTE.txt": "my notes", "analysis/fit.py": "import numpy"}, "NOTE.txt"),
    ({"analysis/fit.py": "import numpy"}, "analysis/"),
    ({"afsmc/NOTE.txt": "inside a controller's folder"}, "afsmc/NOTE.txt"),
    ({"analysis/": None}, "analysis/"),
], ids=["note-and-folder", "folder", "in-a-subfolder", "empty-folder"])
def test_overwrite_refuses_a_folder_holding_a_users_files(tmp_path, mine, first):
    run = _written(tmp_path / "run", COMPARISON)
    for rel, text in mine.items():
        if text is None:
            (run / rel).mkdir()
        else:
            _fill(run, {rel: text})
    before = _tree(run)
    with pytest.raises(ConfigError) as e:
        OutputFolder(run, tmp_path, "run", overwrite=True)
    msg = _one_line(e)
    assert f"holds {first}" in msg and f"move {first} out of it, or choose another folder" in msg, msg
    assert _tree(run) == before                                  # nothing deleted, nothing added
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_overwrite_replaces_a_folder_cosim_wrote_whole(tmp_path):
    run = _written(tmp_path / "run", COMPARISON)
    _written(run, _run_files("afsmc/"), overwrite=True)
    assert sorted(os.listdir(run)) == [MANIFEST, "afsmc"]       # no stale file of the earlier output
    assert read_record(run) == set(_run_files("afsmc/")) | {"afsmc/"}
    assert sorted(os.listdir(tmp_path)) == ["run"]
    mask = os.umask(0o022)
    os.umask(mask)
    assert run.stat().st_mode & 0o777 == 0o777 & ~mask           # not mkdtemp's 0700


def test_a_figure_drawn_later_joins_the_record(tmp_path):
    """RunResult.plot() after the run draws into the finished folder: its figures are cosim's."""
    class Fig:
        def savefig(self, path, **kw):
            Path(path).write_bytes(b"png")

    run = _written(tmp_path / "run", COMPARISON)
    output.save_figure(Fig(), run / "fig9_later.png")
    output.save_figure(Fig(), run / "afsmc" / "fig8_later.png")
    assert {"fig9_later.png", "afsmc/fig8_later.png"} <= read_record(run)
    assert foreign_entries(run) == []


LEGACY = {
    "run": {**_run_files(figures=("fig2_friction.png", "speed.png")), "fig4_position.png": "png"},
    "comparison": COMPARISON,
    "sweep": {"summary.csv": "case_id\n", "sweep.json": "{}\n", "sweep_plant.J.png": "png",
              "heatmap_rms.png": "png", **_run_files("runs/c0001/", figures=())},
    "benchmark": {"runs.csv": "case_id\n", "bench.json": "{}\n", "scorecard.csv": "case\n", "scorecard.md": "#\n",
                  "ratios.png": "png", "cases_paper.png": "png"},
}
FOREIGN = {"run": "notes.png", "comparison": "afsmc/fit.ipynb", "sweep": "runs/c0001/mine.txt",
           "benchmark": "NOTE.txt"}


@pytest.mark.parametrize("kind", sorted(LEGACY))
def test_a_folder_without_a_record_is_judged_by_the_known_layout(tmp_path, kind):
    """Folders written by earlier versions (or by a killed command) have no record."""
    dead = _dead_pid()
    files = {**LEGACY[kind], ".cosim-writing": f"{dead}\n", f".results.csv.{dead}-ab12.tmp": "part"}
    run = _fill(tmp_path / "run", files)
    assert foreign_entries(run) == []
    foreign = _fill(tmp_path / "other", {**files, FOREIGN[kind]: "mine"})
    with pytest.raises(ConfigError, match=f"holds {FOREIGN[kind]}, which cosim did not write"):
        OutputFolder(foreign, tmp_path, "run", overwrite=True)
    assert (foreign / FOREIGN[kind]).read_text() == "mine"
    _written(run, RUN_FILES, overwrite=True)                     # replaced
    assert sorted(os.listdir(run)) == sorted([MANIFEST, *RUN_FILES])


def test_a_study_records_what_it_adds_and_keeps_a_users_file_foreign(tmp_path):
    """A sweep or a benchmark writes into its folder in place (claimed, --resume)."""
    sweep = _fill(tmp_path / "sw", {"summary.csv": "case_id\n", "NOTE.txt": "mine"})
    with claimed(sweep):
        _fill(sweep, {"sweep.json": "{}\n", **_run_files("runs/c1/", figures=())})
    assert read_record(sweep) == {"summary.csv", "sweep.json", "runs/", "runs/c1/", *_run_files("runs/c1/", ())}
    assert foreign_entries(sweep) == ["NOTE.txt"]
    with claimed(sweep):                                         # --resume: more cases
        assert not (sweep / MANIFEST).exists()                   # a killed resume: judged by the layout
        _fill(sweep, _run_files("runs/c2/", figures=()))
    assert "runs/c2/results.csv" in read_record(sweep) and foreign_entries(sweep) == ["NOTE.txt"]
    empty = tmp_path / "new"
    empty.mkdir()
    with claimed(empty):                                         # refused before writing: no record
        pass
    assert os.listdir(empty) == [] and sorted(os.listdir(tmp_path)) == ["new", "sw"]


# ---------------------------------------------------------------------- the claim
@pytest.mark.parametrize("overwrite", [False, True])
def test_a_second_writer_of_the_same_folder_is_refused(tmp_path, overwrite):
    run = _written(tmp_path / "run", RUN_FILES)
    with OutputFolder(run, tmp_path, "run", overwrite=True) as first:
        _fill(first.work, {"results.csv": "time\n"})
        with pytest.raises(ConfigError) as e:
            OutputFolder(run, tmp_path, "run", overwrite=overwrite)
        assert f"another cosim command (process {os.getpid()}) is writing into this folder" in _one_line(e)
        with pytest.raises(ConfigError, match="another cosim command"):
            with claimed(run):                                   # nor a sweep
                pass
    assert (run / "results.csv").read_text() == "time\n"
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_the_claim_of_a_killed_command_is_taken_over(tmp_path):
    dead = _dead_pid()
    run = _written(tmp_path / "run", RUN_FILES)
    (tmp_path / ".run.cosim-lock").write_text(f"{dead}\n")       # nobody holds its lock
    _written(run, RUN_FILES, overwrite=True)
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_an_earlier_versions_claim_counts_while_its_process_runs(tmp_path):
    """.cosim-writing with a process id (no lock): refused while that process runs and
    started before the claim was written; taken over when it is gone or the id is reused."""
    live = os.getppid()
    run = _fill(tmp_path / "run", {**RUN_FILES, ".cosim-writing": f"{live}\n"})
    with pytest.raises(ConfigError, match=f"another cosim command \\(process {live}\\)"):
        OutputFolder(run, tmp_path, "run", overwrite=True)
    assert (run / ".cosim-writing").exists()
    os.utime(run / ".cosim-writing", (946684800, 946684800))    # written in 2000: the id is reused
    _written(run, RUN_FILES, overwrite=True)
    (run / ".cosim-writing").write_text(f"{_dead_pid()}\n")
    _written(run, RUN_FILES, overwrite=True)
    assert sorted(os.listdir(run)) == sorted([MANIFEST, *RUN_FILES])


# ---------------------------------------------------------------------- temporary folders
def test_temporary_folders_of_dead_processes_are_removed_and_no_others(tmp_path):
    root = tmp_path / "tmp"
    root.mkdir()
    dead, live = _dead_pid(), os.getppid()
    start = output.process_start_ticks(live)
    assert start
    gone = [f"cosim_plant_{dead}-{start}_deadbeef", f"cosim_my_plant_1-2_{dead}-7_0badf00d",
            f"cosim_controller_{live}-{start + 1}_89abcdef"]            # a reused id: another start
    kept = [f"cosim_controller_{live}-{start}_0123abcd",                 # a live process's
            f"cosim_plant_{dead}_k1l2m3n4", "cosim_plant_abc", f"cosim_plant_{dead}-5_XYZ"]   # other names
    for name in gone + kept:
        (root / name / "binaries").mkdir(parents=True)
        (root / name / "binaries" / "x.so").write_bytes(b"\0" * 100)
    (root / f"cosim_plant_{dead}-9_aaaaaaaa").write_text("a file")        # not a folder
    os.symlink(root / kept[0], root / f"cosim_plant_{dead}-9_bbbbbbbb")   # not followed
    kept += [f"cosim_plant_{dead}-9_aaaaaaaa", f"cosim_plant_{dead}-9_bbbbbbbb"]
    if os.getuid() == 0:
        other = root / f"cosim_plant_{dead}-9_cccccccc"
        other.mkdir()
        os.chown(other, 12345, 12345)                                   # another user's
        kept.append(other.name)
    mine = Path(output.process_temp_dir("plant", root))                   # removes the dead ones first
    assert mine.name.startswith(f"cosim_plant_{os.getpid()}-{output.process_start_ticks(os.getpid())}_")
    assert sorted(os.listdir(root)) == sorted(kept + [mine.name])
    assert output.remove_dead_temp(root) == []                           # ours is alive
    os.rmdir(mine)


# ---------------------------------------------------------------------- the command
@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("folders_fmus"), fmu_path, ("DCMotor", "AFSMC"))


QUICK = ("--stop-time", "0.05", "--no-figures")


def test_cli_overwrite_refuses_a_users_files_and_two_overwrites_at_once(fmu_dir, tmp_path):
    env = cli_env(fmu_dir, tmp_path, private_tmp=True)
    assert run_cli("run", *QUICK, "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir).returncode == 0
    (tmp_path / "run" / "NOTE.txt").write_text("mine")
    p = run_cli("run", *QUICK, "--out", "run", "--overwrite", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "holds NOTE.txt" in p.stderr, p.stderr
    assert (tmp_path / "run" / "NOTE.txt").read_text() == "mine"
    (tmp_path / "run" / "NOTE.txt").unlink()
    # the first is stopped in its loop (however fast the loop) while the second tries
    first = start_held(["run", "--stop-time", "60", "--no-figures", "--out", "run", "--overwrite"],
                       lambda: bool(list(tmp_path.glob(".run.new-*/results.csv"))), tmp_path, env)
    try:
        second = run_cli("run", *QUICK, "--out", "run", "--overwrite", cwd=tmp_path, fmu_dir=fmu_dir)
        release(first)
        out, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            release(first)
            first.kill()
    assert first.returncode == 0, err
    assert second.returncode == 2 and second.stderr.count("\n") == 1, second.stderr
    assert f"another cosim command (process {first.pid}) is writing" in second.stderr
    rows = np.loadtxt(tmp_path / "run" / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    assert len(rows) == 60001 and json.loads((tmp_path / "run" / "metrics.json").read_text())["status"] == "ok"
    assert sorted(os.listdir(tmp_path)) == ["run", "tmp"]


def test_cli_the_temporary_folders_of_a_killed_run_go_with_the_next_run(fmu_dir, tmp_path):
    proc = subprocess.Popen([*COSIM, "run", "--stop-time", "600", "--no-figures"], cwd=tmp_path,
                            env=cli_env(fmu_dir, tmp_path, private_tmp=True),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not list((tmp_path / "runs").glob("*/results.csv")):
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    left = sorted(os.listdir(tmp_path / "tmp"))
    assert {n.split("_")[1] for n in left} == {"plant", "controller"}, left
    assert all(f"_{proc.pid}-" in n for n in left), left
    p = run_cli("run", *QUICK, cwd=tmp_path, fmu_dir=fmu_dir, private_tmp=True)
    assert p.returncode == 0, p.stderr
    assert os.listdir(tmp_path / "tmp") == []


def test_the_apis_temporary_folders_are_process_folders_a_killed_runs_removed(tmp_path, monkeypatch):
    """cosim.run in memory works in a temporary folder of its process (cosim-run-* of
    tempfile stayed after a SIGKILL); a killed process's is removed by the next call."""
    import tempfile
    import cosim
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(output, "_TEMP_CLEANED", set())
    dead = f"cosim_run_{_dead_pid()}-{output.process_start_ticks(os.getpid())}_deadbeef"
    (tmp_path / dead / "run").mkdir(parents=True)
    seen = []
    res = cosim.run(stop_time=0.01, figures=False, progress=lambda *a: seen.extend(os.listdir(tmp_path)))
    assert res.steps == 10 and not (tmp_path / dead).exists()
    assert any(n.startswith(f"cosim_run_{os.getpid()}-") for n in seen)
    assert not [n for n in os.listdir(tmp_path) if n.startswith("cosim_run_")]
