"""Running the ``cosim`` command as a user does (a subprocess), shared by the CLI tests.

``run_cli(*args, cwd, fmu_dir)`` runs ``python -m cosim ARGS`` in ``cwd`` with the built-in
FMUs taken from ``fmu_dir`` (``COSIM_FMU_DIR``) and matplotlib's Agg backend; with
``private_tmp`` the process gets its own TMPDIR (``cwd/tmp``) so that a test can check
that nothing is left behind. Extra keyword arguments are further environment variables.
``copy_fmus(dest, fmu_path, models)`` fills such an FMU folder from the session's builds.
``cli_in_process(*args, cwd, fmu_dir)`` runs the same command through ``cosim.cli.main`` in
the test's process, for tests whose point is what the command does rather than the process.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

COSIM = [sys.executable, "-m", "cosim"]


def cli_env(fmu_dir, cwd=None, private_tmp: bool = False, **extra) -> dict:
    env = {**os.environ, "COSIM_FMU_DIR": str(fmu_dir), "MPLBACKEND": "Agg"}
    if private_tmp:
        tmp = Path(cwd) / "tmp"
        tmp.mkdir(exist_ok=True)
        env["TMPDIR"] = str(tmp)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def run_cli(*args, cwd, fmu_dir, private_tmp: bool = False, timeout: float = 600, **extra):
    return subprocess.run([*COSIM, *args], capture_output=True, text=True, cwd=cwd,
                          env=cli_env(fmu_dir, cwd, private_tmp, **extra), timeout=timeout)


def cli_in_process(*args, cwd, fmu_dir, private_tmp: bool = False, **extra) -> subprocess.CompletedProcess:
    """``cosim ARGS`` through :func:`cosim.cli.main` in this process, in ``cwd`` with run_cli's
    variables (COSIM_FMU_DIR, MPLBACKEND=Agg and ``extra``), stdout and stderr captured: the
    exit code and output run_cli's process gives, without an interpreter's start-up and
    imports (about 0.45 s of CPU a command). With ``private_tmp`` the command's temporary
    folder is ``cwd/tmp`` (TMPDIR and ``tempfile.tempdir``), as run_cli's. For tests of what a
    command computes and writes; the command as a process (signals, start-up, imports, a real
    stderr, warnings shown once per process, a hang ended by a timeout) stays run_cli's."""
    import contextlib
    import io
    import tempfile

    from cosim.cli import main
    env = {"COSIM_FMU_DIR": str(fmu_dir), "MPLBACKEND": "Agg", **{k: str(v) for k, v in extra.items()}}
    if private_tmp:
        tmp = Path(cwd) / "tmp"
        tmp.mkdir(exist_ok=True)
        env["TMPDIR"] = str(tmp)
    saved, old_cwd, old_tempdir = {k: os.environ.get(k) for k in env}, os.getcwd(), tempfile.tempdir
    out, err = io.StringIO(), io.StringIO()
    os.environ.update(env)
    os.chdir(cwd)
    if private_tmp:
        tempfile.tempdir = env["TMPDIR"]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as e:               # argparse's refusals exit 2, as the command does
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        os.chdir(old_cwd)
        tempfile.tempdir = old_tempdir
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return subprocess.CompletedProcess(["cosim", *args], code, out.getvalue(), err.getvalue())


def copy_fmus(dest: Path, fmu_path, models) -> Path:
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for m in models:
        (dest / f"{m}.fmu").write_bytes(fmu_path(m).read_bytes())
    return dest


def interactive_sigint() -> None:
    """``preexec_fn`` for a child that a test will interrupt: SIGINT at its default, as in a
    terminal. A shell that starts a job in the background (``cmd &``, as a CI runner may) has
    SIGINT ignored, children inherit that, and Python then leaves it ignored."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_held(args, ready, cwd, env, reset=None, attempts: int = 5) -> subprocess.Popen:
    """``cosim ARGS`` started and stopped (SIGSTOP) as soon as ``ready()`` is true, so that a
    test can look at a run in the middle of its loop however fast the loop is; ``release``
    lets it go on. A run that ended before it could be stopped is started again, after
    ``reset()`` (called before every start, if given: what the earlier run left); after
    ``attempts`` such runs the test fails."""
    import signal
    import time
    for _ in range(attempts):
        if reset is not None:
            reset()
        proc = subprocess.Popen([*COSIM, *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None and not ready():
            time.sleep(0.002)
        proc.send_signal(signal.SIGSTOP)
        if proc.poll() is None:
            return proc
        proc.communicate(timeout=300)
    raise AssertionError(f"cosim {' '.join(args)} ended before it could be stopped, {attempts} times")


def release(proc: subprocess.Popen) -> None:
    """Let a run stopped by :func:`start_held` go on."""
    import signal
    if proc.poll() is None:
        proc.send_signal(signal.SIGCONT)
