"""Nothing left behind: after a sweep (ok, failing cases, interrupted) the temporary
directory holds nothing of ours, and a SIGKILLed sweep leaves no worker running.

Each test gives the ``cosim`` process a private TMPDIR (``cwd/tmp``), so emptiness is
checked exactly. Before the fix a 2-case sweep on 2 workers left a ``cosim_plant_*`` and
a ``cosim_controller_*`` folder (about 870 KB each) per worker, and the FMU cache.
"""
import os
import signal
import subprocess
import time

import pytest

from cli_helpers import COSIM, cli_env, copy_fmus, run_cli


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("left_fmus"), fmu_path, ("DCMotor", "AFSMC"))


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
def test_sigkilled_sweep_leaves_no_worker_and_no_work_folder(fmu_dir, tmp_path):
    proc = subprocess.Popen([*COSIM, *SWEEP, "--grid", "plant.sigma0=200,300", "--stop-time", "60"], cwd=tmp_path,
                            env=cli_env(fmu_dir, tmp_path, private_tmp=True),
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    workers = []
    try:
        assert proc.stdout.readline().startswith("sweep ")     # the cases are being submitted
        deadline = time.time() + 60                             # both workers inside their case
        while time.time() < deadline and proc.poll() is None and len(_descendants(proc.pid)) < 3:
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
        assert [n for n in os.listdir(tmp_path / "tmp") if n.startswith("cosim")] == []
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
