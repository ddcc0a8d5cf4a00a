"""cosim sweep: refused input is one line and exit code 2 before any case runs; --help."""
import subprocess
import sys

import pytest

from cosim import sweep
from cosim.cli import main as cli_main
from fixtures.build_test_fmus import build_fmus



def sweep_main(argv) -> int:
    """``cosim sweep ARGV`` in this process."""
    return cli_main(["sweep", *argv])

@pytest.fixture(scope="module")
def fmus(fmu_path):
    return {"plant": str(fmu_path("DCMotor")), "ctrl": str(build_fmus()["fakectrl"])}


@pytest.mark.parametrize("args,expected", [
    (["--grid", "plant.sigma00=1,2"], "has no parameter 'sigma00'"),
    (["--grid", "plant.sigma_0=1,2"], "did you mean 'sigma0'"),
    (["--grid", "controller.kq=1,2"], "did you mean 'kp'"),
    (["--grid", "plnt.R=1,2"], "unknown instance 'plnt'"),
    (["--grid", "source.3.amplitude=1,2"], "no source number 3"),
    (["--grid", "source.2.amplitud=1,2"], "did you mean 'amplitude'"),
    (["--grid", "plant.sigma0="], "empty list of values"),
    (["--grid", "plant.sigma0=1:2:0"], "is empty"),
    (["--grid", "plant.sigma0"], "expected NAME=VALUES"),
    (["--random", "plant.F_c=uniform:2"], "malformed distribution"),
    (["--random", "plant.F_c=gaussian:2:3", "--samples", "3"], "unknown distribution"),
    (["--random", "plant.F_c=uniform:2:3"], "needs --samples"),
    (["--grid", "plant.F_c=1,2", "--samples", "3"], "no --random"),
    (["--grid", "plant.F_c=1,2", "--dask", "tcp://127.0.0.1:9", "--connect-timeout", "1"],
     "cannot reach the Dask scheduler"),
    (["--grid", "plant.F_c=1,2", "--set", "plant.F_c=3"], "both fixed"),
    (["--grid", "plant.F_c=1,2", "--controllers", "lqr"], "expected one of afsmc, smc, pid"),
    (["--study", "nosuchstudy"], "no such shipped study"),
    (["--grid", "plant.F_c=1,2", "--workers", "0"], "--workers must be >= 1"),
])
def test_bad_input_one_line_exit_2_nothing_run(tmp_path, fmus, capsys, args, expected):
    out = tmp_path / "out"
    argv = ["--plant", fmus["plant"], "--stop-time", "0.5", "--out", str(out), *args]
    if "--controllers" not in args:
        argv += ["--controllers", fmus["ctrl"]]
    rc = sweep_main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("cosim: error:") and expected in err, err
    assert not out.exists()


def test_help_and_parser_wiring():
    p = subprocess.run([sys.executable, "-m", "cosim", "sweep", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "usage: cosim sweep" in p.stdout
    for opt in ("--grid", "--random", "--samples", "--seed", "--study", "--workers", "--dask", "--resume",
                "--keep-runs", "a:b:logN", "source.N"):
        assert opt in p.stdout, opt
    from cosim.cli import _parser
    args = _parser().parse_args(["sweep", "--grid", "plant.R=1,2", "--workers", "3"])
    opts = sweep.SweepOptions.from_namespace(args)
    assert args.command == "sweep" and opts.grid == ["plant.R=1,2"] and opts.workers == 3


def test_dry_run_lists_cases(tmp_path, fmus, capsys):
    rc = sweep_main(["--plant", fmus["plant"], "--controllers", fmus["ctrl"], "--grid", "plant.F_c=1:3:3",
                     "--grid", "source.2.amplitude=0,10", "--dry-run", "--out", str(tmp_path / "o")])
    assert rc == 0 and capsys.readouterr().out.startswith("6 cases")
    assert not (tmp_path / "o").exists()
