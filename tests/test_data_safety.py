"""No run destroys another's data, through the ``cosim`` command (subprocesses, as a user runs it).

Two runs started at once in one folder get two run folders and both succeed; an existing
run folder is refused (exit 2, one line) unless ``--overwrite``, which replaces it whole
(no stale file of the earlier run); ``compare`` does the same; bad output paths (empty,
a file, an unwritable place) for ``--out``, ``--fmu-dir`` and ``export-ssp`` are one line
and exit 2, with nothing written.
"""
import json
import shutil
import subprocess

import numpy as np
import pytest

from cli_helpers import COSIM, cli_env, copy_fmus, release, run_cli, start_held


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("safety_fmus"), fmu_path, ("DCMotor", "AFSMC", "PID"))


def cosim(*args, cwd, fmu_dir, **kw):
    return run_cli(*args, cwd=cwd, fmu_dir=fmu_dir, private_tmp=True, timeout=300, **kw)


def one_error_line(p, code=2):
    assert p.returncode == code, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: "), p.stderr
    return lines[0]


def check_run(folder, rows):
    """A complete run folder: results.csv of ``rows`` rows of one width, metrics ok."""
    lines = (folder / "results.csv").read_text().splitlines()
    width = len(lines[0].split(","))
    assert len(lines) == rows + 1 and all(len(l.split(",")) == width for l in lines)
    data = np.loadtxt(folder / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    assert np.allclose(data[:, 0], np.arange(rows) * 1e-3)        # one time grid, no interleaving
    assert json.loads((folder / "metrics.json").read_text())["status"] == "ok"


def test_two_runs_at_once_in_one_folder_both_succeed(fmu_dir, tmp_path):
    """The default run folder is unique and created atomically (it was named by the
    second, so two runs started together wrote into one results.csv and both failed)."""
    env = cli_env(fmu_dir, tmp_path, private_tmp=True)
    procs = [subprocess.Popen([*COSIM, "run", "--stop-time", "2.5", "--no-figures"], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 2, folders
    named = sorted(o.split("run folder: ")[1].splitlines()[0] for o, _ in outs)
    assert named == sorted(str(f.relative_to(tmp_path)) for f in folders)
    for f in folders:
        check_run(f, 2501)
    assert list((tmp_path / "tmp").iterdir()) == []


def test_existing_run_folder_refused_and_replaced_whole_with_overwrite(fmu_dir, tmp_path):
    out = tmp_path / "run"
    assert cosim("run", "--stop-time", "2.5", "--out", "run", cwd=tmp_path, fmu_dir=fmu_dir).returncode == 0
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs, "the first run writes figures"
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    msg = one_error_line(cosim("run", "--stop-time", "2.2", "--no-figures", "--out", "run",
                               cwd=tmp_path, fmu_dir=fmu_dir))
    assert "'run'" in msg and "--overwrite" in msg
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before          # untouched
    p = cosim("run", "--stop-time", "2.2", "--no-figures", "--out", "run", "--overwrite",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    check_run(out, 2201)
    assert sorted(x.name for x in out.iterdir()) == [".cosim-manifest.json", "metrics.json", "results.csv",
                                                     "system.json"]  # no stale png; the record
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run", "tmp"]      # no hidden work folders left


def test_overwrite_never_replaces_a_folder_that_is_not_a_run(fmu_dir, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    for extra in ((), ("--overwrite",)):
        msg = one_error_line(cosim("run", "--stop-time", "0.2", "--out", "mine", *extra, cwd=tmp_path, fmu_dir=fmu_dir))
        assert "'mine'" in msg and "not empty" in msg
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    (tmp_path / "empty").mkdir()                                               # an empty folder is used
    assert cosim("run", "--stop-time", "0.2", "--no-figures", "--out", "empty", cwd=tmp_path,
                 fmu_dir=fmu_dir).returncode == 0
    assert (tmp_path / "empty" / "results.csv").is_file()


@pytest.mark.parametrize("out, words", [
    ("", ["--out ''", "empty path"]),
    ("notes.txt", ["'notes.txt'", "not a folder"]),
    ("/proc/x", ["'/proc/x'", "cannot create"]),
])
def test_bad_out_is_one_line_and_nothing_written(fmu_dir, tmp_path, out, words):
    (tmp_path / "notes.txt").write_text("keep")
    for command in ("run", "compare"):
        msg = one_error_line(cosim(command, "--stop-time", "0.2", "--out", out, cwd=tmp_path, fmu_dir=fmu_dir))
        assert all(w in msg for w in words), msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "tmp"]
    assert (tmp_path / "notes.txt").read_text() == "keep"


@pytest.mark.parametrize("where, words", [
    ("file", ["--fmu-dir", "not a folder"]),
    ("/proc/x", ["--fmu-dir", "'/proc/x'"]),
    ("", ["--fmu-dir ''", "empty path"]),
])
def test_bad_fmu_dir_is_one_line(fmu_dir, tmp_path, where, words):
    (tmp_path / "file").write_text("x")
    for command in (["run", "--out", "r"], ["export-ssp", "a.ssp"]):
        msg = one_error_line(cosim(*command, "--fmu-dir", where, cwd=tmp_path, fmu_dir=fmu_dir))
        assert all(w in msg for w in words), msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "tmp"]


@pytest.mark.parametrize("target, words", [
    ("/proc/x/a.ssp", ["'/proc/x/a.ssp'"]),
    ("dir.ssp", ["'dir.ssp'", "is a folder"]),
    ("sub/x.txt", ["must end in .ssp"]),
])
def test_bad_export_ssp_target_is_one_line(fmu_dir, tmp_path, target, words):
    (tmp_path / "dir.ssp").mkdir()
    msg = one_error_line(cosim("export-ssp", target, cwd=tmp_path, fmu_dir=fmu_dir))
    assert all(w in msg for w in words), msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.ssp", "tmp"]


def test_export_ssp_writes_whole_archive_without_temp_files(fmu_dir, tmp_path):
    p = cosim("export-ssp", "out/paper.ssp", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert [x.name for x in (tmp_path / "out").iterdir()] == ["paper.ssp"]
    import zipfile
    assert zipfile.ZipFile(tmp_path / "out" / "paper.ssp").testzip() is None


def test_compare_gets_a_new_folder_and_overwrite_leaves_no_stale_controller(fmu_dir, tmp_path):
    args = ("compare", "--stop-time", "2.2", "--no-figures")
    first = cosim(*args, "--controllers", "afsmc,pid", cwd=tmp_path, fmu_dir=fmu_dir)
    second = cosim(*args, "--controllers", "afsmc", cwd=tmp_path, fmu_dir=fmu_dir)
    assert first.returncode == 0 and second.returncode == 0, (first.stderr, second.stderr)
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 2 and all(f.name.startswith("compare-") for f in folders)
    old = next(f for f in folders if (f / "pid").is_dir())
    msg = one_error_line(cosim(*args, "--controllers", "afsmc", "--out", str(old), cwd=tmp_path, fmu_dir=fmu_dir))
    assert "--overwrite" in msg and (old / "pid" / "results.csv").is_file()
    p = cosim(*args, "--controllers", "afsmc", "--out", str(old), "--overwrite", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in old.iterdir()) == [".cosim-manifest.json", "afsmc", "comparison.csv", "comparison.md"]
    assert (old / "comparison.csv").read_text().count("\n") == 2


def test_two_runs_at_once_into_one_new_out_folder_one_is_refused(fmu_dir, tmp_path):
    """The folder given with --out is claimed exclusively: the second run is refused in one
    line instead of writing into the same results.csv, even with --overwrite."""
    env = cli_env(fmu_dir, tmp_path, private_tmp=True)
    # the first run is stopped in its loop (however fast the loop) while the other two look
    first = start_held(["run", "--stop-time", "60", "--no-figures", "--out", "same"],
                       lambda: (tmp_path / "same" / "results.csv").exists()
                       and not (tmp_path / "same" / "metrics.json").exists(), tmp_path, env,
                       reset=lambda: shutil.rmtree(tmp_path / "same", ignore_errors=True))
    try:
        others = [subprocess.Popen([*COSIM, "run", "--stop-time", "2.2", "--no-figures", "--out", "same", *extra],
                                   cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                  for extra in ((), ("--overwrite",))]
        second, third = (subprocess.CompletedProcess(p.args, p.returncode, *o)
                         for p, o in [(p, p.communicate(timeout=300)) for p in others])
        release(first)
        out, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            release(first)
            first.kill()
    assert first.returncode == 0, err
    msg = one_error_line(second)
    assert "'same'" in msg and ("another cosim command" in msg or "--overwrite" in msg)
    assert "another cosim command (process" in one_error_line(third)        # not even --overwrite
    check_run(tmp_path / "same", 60001)
    assert not (tmp_path / "same" / ".cosim-writing").exists()
