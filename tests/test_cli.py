"""The ``cosim`` command end to end, through a subprocess as a user runs it."""
import json
import time
import zlib
from pathlib import Path

import pytest

from cosim.metrics import measures
from cosim.recorder import read_columns
from cosim.system_files import load_builtin_system
from cli_helpers import copy_fmus, run_cli
from fixtures.build_test_fmus import build_fmus

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


cosim = run_cli


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("cli_fmus"), fmu_path, ("DCMotor",))


@pytest.fixture(scope="module")
def pd_fmu():
    return build_fmus()["fakectrl"]


def assert_valid_png(path):
    data = Path(path).read_bytes()
    assert data[:8] == PNG_MAGIC
    # IHDR chunk with a valid CRC, and a non-trivial image
    length = int.from_bytes(data[8:12], "big")
    assert data[12:16] == b"IHDR" and length == 13
    crc = int.from_bytes(data[16 + length:20 + length], "big")
    assert zlib.crc32(data[12:16 + length]) == crc
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 300 and height > 200 and len(data) > 5000


def test_run_writes_the_documented_run_folder(tmp_path, fmu_dir, pd_fmu):
    out = tmp_path / "run"
    t0 = time.perf_counter()
    p = cosim("run", "--controller", str(pd_fmu), "--stop-time", "3", "--out", str(out),
              cwd=tmp_path, fmu_dir=fmu_dir)
    elapsed = time.perf_counter() - t0
    assert p.returncode == 0, p.stderr
    assert "rms_tracking_error" in p.stdout and p.stderr == ""  # short run: no progress output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["steps"] == 3000
    # the loop alone: measured, and less than the whole process (interpreter start, loading, figures)
    assert 0.0 < metrics["wall_time_s"] < elapsed and metrics["controller"].endswith(".fmu")
    header = (out / "results.csv").open().readline().strip().split(",")
    assert header[0] == "time"
    for col in ("plant.u", "plant.T_load", "plant.theta", "plant.omega", "plant.i_a", "plant.T_friction",
                "controller.theta_ref", "controller.omega_ref", "controller.alpha_ref", "controller.theta",
                "controller.omega", "controller.u", "controller.s", "controller.f_hat",
                "controller.T_friction_hat", "controller.T_load_hat"):
        assert col in header
    cols = read_columns(out / "results.csv", header)
    assert len(cols["time"]) == 3001 and cols["time"][0] == 0.0
    system = load_builtin_system("paper")
    again = measures(system.metrics, cols)
    for key, value in again.items():
        assert metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    for fig in ("fig2_friction.png", "fig3_load.png", "fig4_position.png", "fig5_tracking_error.png",
                "fig6_control.png"):
        assert_valid_png(out / fig)
    assert json.loads((out / "system.json").read_text())["instances"]["controller"]["fmu"] == str(pd_fmu)


@pytest.mark.parametrize("args,expected", [
    (["--set", "plant.sigma00=3"], "has no parameter 'sigma00'"),
    (["--set", "plant.R=abc"], "is not a number"),
    (["--set", "nope.R=1"], "unknown instance 'nope'"),
    # beyond the modelDescription's min/max: refused by the master before anything runs
    (["--set", "plant.R=-1"], "plant.R = -1.0 is out of range; allowed range: R > 0"),
    (["--set", "plant.max_substep=1"], "allowed range: 1e-07 <= max_substep <= 0.01"),
    (["--step", "-0.001"], "step must be > 0"),
    (["--stop-time", "-1"], "must be greater than start_time"),
    (["--plant", "missing.fmu"], "FMU file not found"),
    (["--controller", "missing.fmu"], "FMU file not found"),
    (["--controller", "lqr"], "expected one of afsmc, smc, pid"),
    (["--system", "missing.toml"], "cannot read system file"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, fmu_dir, pd_fmu, args, expected):
    p = cosim("run", "--controller", str(pd_fmu), *args, "--out", str(tmp_path / "r"),
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and expected in p.stderr
    assert not (tmp_path / "r").exists()


def test_unknown_set_lists_valid_names_and_nearest(tmp_path, fmu_dir, pd_fmu):
    p = cosim("run", "--controller", str(pd_fmu), "--set", "plant.sigma_0=300", cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2
    assert "sigma0" in p.stderr and "did you mean 'sigma0'" in p.stderr and "F_c" in p.stderr


def test_file_that_is_not_an_fmu(tmp_path, fmu_dir, pd_fmu):
    bad = tmp_path / "plant.fmu"
    bad.write_text("not a zip")
    p = cosim("run", "--controller", str(pd_fmu), "--plant", str(bad), cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "plant.fmu" in p.stderr


def test_system_file_with_unknown_connection(tmp_path, fmu_dir, pd_fmu):
    text = (Path(__file__).parents[1] / "cosim" / "systems" / "paper.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('to = "controller.omega"', 'to = "controller.omegaa"'))
    p = cosim("run", "--system", str(bad), cwd=tmp_path, fmu_dir=fmu_dir)     # the FMU the file names
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    assert "omegaa" in p.stderr and "did you mean 'omega'" in p.stderr
    # a controller swapped in: a link to a variable it lacks is skipped, said with the hint, and
    # the input it leaves unfed is warned about
    p = cosim("run", "--system", str(bad), "--controller", str(pd_fmu), "--stop-time", "0.01", "--no-figures",
              cwd=tmp_path, fmu_dir=fmu_dir)
    assert p.returncode == 0, p.stderr
    assert "links skipped" in p.stderr and "plant.omega -> controller.omegaa (did you mean 'omega'?)" in p.stderr
    assert "fed by no connection or source: controller.omega (held at" in p.stderr


def test_help_on_every_subcommand(tmp_path, fmu_dir):
    for sub in ("build", "run", "compare"):
        p = cosim(sub, "--help", cwd=tmp_path, fmu_dir=fmu_dir)
        assert p.returncode == 0 and "usage: cosim " + sub in p.stdout


def test_progress_counts_from_the_loop_not_from_the_build(monkeypatch, capsys):
    """A first run builds its FMUs (tens of seconds) before the loop: the time left is
    estimated from the loop alone, and a short loop after a long build prints nothing (it
    said 'about 57 s left' at 25 % of a 0.2 s loop)."""
    from cosim import cli
    clock = [0.0]
    monkeypatch.setattr(cli.time, "perf_counter", lambda: clock[0])
    p = cli.Progress()
    clock[0] = 40.0                     # the build
    p(0, 1000, 0.0)
    clock[0] = 40.05
    p(250, 1000, 2.5)
    assert capsys.readouterr().err == ""
    p = cli.Progress()
    clock[0] = 80.0
    p(0, 1000, 0.0)
    clock[0] = 84.0                     # a loop of 16 s: 4 s for the first quarter
    p(250, 1000, 2.5)
    assert capsys.readouterr().err == "t =    2.500 s   25.0 %  about   12 s left\n"
