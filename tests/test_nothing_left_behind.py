"""Nothing left behind: after a sweep (ok, failing cases, interrupted) the temporary
directory holds nothing of ours, and a SIGKILLed sweep leaves no worker running.

Each test gives the ``cosim`` process a private TMPDIR (``cwd/tmp``), so emptiness is
checked exactly. Before the fix a 2-case sweep on 2 workers left a ``cosim_plant_*`` and
a ``cosim_controller_*`` folder (about 870 KB each) per worker, and the FMU cache.
"""
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from cli_helpers import COSIM, cli_env, copy_fmus, run_cli


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("left_fmus"), fmu_path, ("DCMotor", "AFSMC"))


@pytest.fixture
def short_tmp():
    """A folder with a short path (pytest's, under pytest-xdist, can be too long for the
    client's multiprocessing folder, whose socket path is limited), removed afterwards."""
    path = Path(tempfile.mkdtemp(prefix="cnlb", dir="/tmp" if os.path.isdir("/tmp") else None))
    yield path
    shutil.rmtree(path, ignore_errors=True)


SWEEP = ["sweep", "--workers", "2", "--no-progress", "--no-figures"]


@pytest.mark.parametrize("grid, failed", [("200,300", 0), ("200,1e9,300", 1)], ids=["ok", "with-a-failing-case"])
def test_sweep_leaves_the_temp_directory_empty(fmu_dir, tmp_path, grid, failed):
    p = run_cli(*SWEEP, "--grid", f"plant.sigma0={grid}", "--stop-time", "0.3", "--window-start", "0.1",
                cwd=tmp_path, fmu_dir=fmu_dir, private_tmp=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert f"({failed} failed)" in p.stdout
    assert sorted(os.listdir(tmp_path / "tmp")) == []


def _descendants(pid):
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout.split()
    children = {}
    for k, parent in zip(out[::2], out[1::2]):
        children.setdefault(int(parent), []).append(int(k))
    found, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            found.append(c)
            todo.append(c)
    return found


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")
def test_sigkilled_sweep_leaves_no_worker_and_no_work_folder(fmu_dir, short_tmp):
    # cases long enough (600 s, several seconds each) to find both workers inside them: the sweep is
    # killed as soon as they are seen
    proc = subprocess.Popen([*COSIM, *SWEEP, "--grid", "plant.sigma0=200,300", "--stop-time", "600"], cwd=short_tmp,
                            env=cli_env(fmu_dir, short_tmp, private_tmp=True),
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    workers = []
    try:
        assert proc.stdout.readline().startswith("sweep ")     # the cases are being submitted
        deadline = time.time() + 60                             # both workers inside their case
        # (forked from the client, or by the fork server: then 3 descendants)
        while time.time() < deadline and proc.poll() is None and len(_descendants(proc.pid)) < 2:
            time.sleep(0.2)
        time.sleep(1.0)
        workers = _descendants(proc.pid)
        assert proc.poll() is None and len(workers) >= 2, (workers, proc.poll())
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.time() + 20
        while time.time() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)]
        assert len(str(short_tmp / "tmp")) <= 72       # so the client's folder is in it, not in /tmp
        # the killed client cannot remove its multiprocessing folder (was pymp-*, now named
        # after it): nothing else is left, and the next sweep removes it
        assert os.listdir(short_tmp / "tmp") == [f"cosim_mp_{proc.pid}"]
        p = run_cli(*SWEEP, "--grid", "plant.sigma0=250", "--stop-time", "0.2", "--window-start", "0.1",
                    cwd=short_tmp, fmu_dir=fmu_dir, private_tmp=True, timeout=300)
        assert p.returncode == 0, p.stderr
        assert os.listdir(short_tmp / "tmp") == []
    finally:
        for w in [proc.pid, *workers]:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def test_dask_sweep_leaves_the_temp_directory_empty(fmu_dir, tmp_path):
    pytest.importorskip("distributed")
    p = run_cli(*SWEEP, "--dask", "local", "--grid", "plant.sigma0=200,300", "--stop-time", "0.3",
                "--window-start", "0.1", cwd=tmp_path, fmu_dir=fmu_dir, private_tmp=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(tmp_path / "tmp")) == []


def test_interrupted_sweep_leaves_the_temp_directory_empty(fmu_dir, tmp_path):
    """Ctrl-C (the sweep's test hook raises it after the first result): the client
    terminates its workers, which remove their work folders."""
    p = run_cli(*SWEEP, "--grid", "plant.sigma0=200,300,400,500", "--stop-time", "1", "--window-start", "0.1",
                cwd=tmp_path, fmu_dir=fmu_dir, private_tmp=True, timeout=300, COSIM_SWEEP_TEST_INTERRUPT_AFTER=1)
    assert p.returncode == 130, p.stderr
    deadline = time.time() + 10          # the terminated workers remove their folders as they go
    while time.time() < deadline and os.listdir(tmp_path / "tmp"):
        time.sleep(0.1)
    assert sorted(os.listdir(tmp_path / "tmp")) == []


def _dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_sigkilled_overwrite_leaves_nothing_after_the_next_run(fmu_dir, tmp_path):
    """`cosim run --overwrite` writes into a hidden sibling .run.new-PID-* folder; SIGKILLed
    it is left beside the run folder. The next command writing there removes it (its
    process is gone); a normal --overwrite leaves nothing beside the run folder."""
    out = tmp_path / "run"
    p = run_cli("run", "--stop-time", "0.05", "--no-figures", "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    proc = subprocess.Popen([*COSIM, "run", "--stop-time", "600", "--no-figures", "--overwrite", "--out", str(out)],
                            cwd=tmp_path, env=cli_env(fmu_dir, tmp_path, private_tmp=True),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not list(tmp_path.glob(".run.new-*/results.csv")):
            time.sleep(0.1)
        assert list(tmp_path.glob(f".run.new-{proc.pid}-*/results.csv")), os.listdir(tmp_path)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert (out / "metrics.json").is_file()          # the earlier run is intact
    p = run_cli("run", "--stop-time", "0.05", "--no-figures", "--overwrite", "--out", str(out), cwd=tmp_path,
                fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(tmp_path)) == ["run", "tmp"]


def test_stale_leftovers_of_dead_processes_are_removed_and_an_earlier_output_restored(tmp_path):
    """What remove_stale does with each leftover kind; a live process's are kept."""
    from cosim.output import remove_stale
    dead, alive = _dead_pid(), os.getppid()
    (tmp_path / f".a.new-{dead}-x1").mkdir()
    (tmp_path / f".a.new-{alive}-x2").mkdir()
    (tmp_path / f".summary.csv.{dead}-abc.tmp").write_text("part")
    (tmp_path / f".summary.csv.{alive}-abd.tmp").write_text("part")
    (tmp_path / ".a.new-nopid").mkdir()                         # not named after a process: kept
    old = tmp_path / f".b.old-{dead}-x3" / "old"                # killed between the two renames
    old.mkdir(parents=True)
    (old / "metrics.json").write_text("{}")
    removed = remove_stale(tmp_path)
    assert len(removed) == 3
    assert sorted(os.listdir(tmp_path)) == sorted([f".a.new-{alive}-x2", f".summary.csv.{alive}-abd.tmp",
                                                   ".a.new-nopid", "b"])
    assert (tmp_path / "b" / "metrics.json").read_text() == "{}"


def test_output_files_have_the_mode_open_gives(fmu_dir, tmp_path):
    """Files went through mkstemp (mode 0600): other users could not read a shared run."""
    p = run_cli(*SWEEP, "--grid", "plant.sigma0=250", "--stop-time", "0.2", "--window-start", "0.1", "--out", "sw",
                cwd=tmp_path, fmu_dir=fmu_dir, private_tmp=True, timeout=300)
    assert p.returncode == 0, p.stderr
    mask = os.umask(0o022)
    os.umask(mask)
    for name in ("summary.csv", "sweep.json"):
        assert (tmp_path / "sw" / name).stat().st_mode & 0o777 == 0o666 & ~mask, name


def test_a_built_fmu_has_the_mode_open_gives_and_a_killed_builds_part_goes(fmu_dir, tmp_path):
    """FMUs were built under mkstemp's 0600 (a shared FMU folder was unreadable to others);
    the partial file of a killed build stayed in the folder for good."""
    out = tmp_path / "fmus"
    out.mkdir()
    part = out / f".DCMotor.{_dead_pid()}-abc123.fmu.tmp"
    part.write_bytes(b"partial")
    p = run_cli("build", "DCMotor", "--out", str(out), cwd=tmp_path, fmu_dir=fmu_dir, private_tmp=True)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(out)) == ["DCMotor.fmu"]
    mask = os.umask(0o022)
    os.umask(mask)
    assert (out / "DCMotor.fmu").stat().st_mode & 0o777 == 0o666 & ~mask
