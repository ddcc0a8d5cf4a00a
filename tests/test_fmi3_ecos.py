"""FMI 3.0 FMUs in an importer that is not ours: Ecos (ecospy 0.7.2, PyPI; its C++ ``ecos``
command, through fmi4c, in a process without Python and with an empty environment).

The paper system with the plant and the controller as FMI 3.0 FMUs (``DCMotor_fmi3``,
``AFSMC_fmi3``; the signal sources stay FMI 2.0 signal FMUs), exported as SSP, runs in Ecos
and gives, in every column the two share, the CSV Ecos writes for the FMI 2.0 archive, value
for value; the FMI 3.0 CSV has each FMU's ``time`` besides (FMI 3.0's independent variable),
equal to the time of the row. (test_ecos.py compares Ecos's FMI 2.0 run with
ours.) Ecos prints ``Function "fmi3GetVersion" is not provided by this FMU.`` once per FMI
3.0 FMU although the binary exports it (docs/importers.md): not a failure.

Where ecospy is installed (CI installs it, .ci/run; there a skip is a failure).
"""
from __future__ import annotations

import csv
import subprocess

import pytest

from cli_helpers import run_cli
from test_ecos import ECOS

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.ci_must_run("ecos"),
              pytest.mark.skipif(ECOS is None, reason="ecospy (with Debian's libtbb12) is not installed")]


def _ecos(ssp, work):
    work.mkdir()
    proc = subprocess.run([str(ECOS), "simulate", "--path", str(ssp), "--stepSize", "0.001", "--stopTime", "1",
                           "--parameterSet", "parameters", "-l", "warn"],
                          cwd=work, env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return list(csv.DictReader((work / f"{ssp.stem}.csv").open(), skipinitialspace=True)), proc.stdout


def test_ecos_runs_the_fmi3_fmus_as_their_fmi2_twins(tmp_path, fmu_path, fmu3_path):
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for model in ("DCMotor", "AFSMC", "SineSignal"):
        (fmus / f"{model}.fmu").write_bytes(fmu_path(model).read_bytes())
    for model in ("DCMotor", "AFSMC"):
        (fmus / f"{model}_fmi3.fmu").write_bytes(fmu3_path(model).read_bytes())
    text = (ROOT / "cosim" / "systems" / "paper.toml").read_text()
    text3 = text.replace('fmu = "AFSMC"', 'fmu = "AFSMC_fmi3"').replace('fmu = "DCMotor"', 'fmu = "DCMotor_fmi3"')
    assert text3.count("_fmi3") == 2
    (tmp_path / "fmi2.toml").write_text(text)
    (tmp_path / "fmi3.toml").write_text(text3)
    rows = {}
    for name in ("fmi2", "fmi3"):
        p = run_cli("export-ssp", "--system", f"{name}.toml", "--stop-time", "1", "--set", "plant.sigma0=300",
                    f"{name}.ssp", cwd=tmp_path, fmu_dir=fmus)
        assert p.returncode == 0, p.stderr
        rows[name], out = _ecos(tmp_path / f"{name}.ssp", tmp_path / f"ecos_{name}")
    assert "Loading FMI version 3" in out
    two, three = rows["fmi2"], rows["fmi3"]
    assert len(two) == len(three) == 1000
    assert set(two[0]) < set(three[0])
    assert set(three[0]) - set(two[0]) == {"plant::time[REAL]", "controller::time[REAL]"}
    for a, b in zip(two, three):
        assert all(b[k] == v for k, v in a.items()), a["time"]
        assert float(b["plant::time[REAL]"]) == float(b["controller::time[REAL]"]) == pytest.approx(
            float(b["time"]), abs=1e-9)
    assert float(three[-1]["plant::sigma0[REAL]"]) == 300.0
    assert max(abs(float(r["plant::theta[REAL]"])) for r in three) > 0.04      # it tracked the reference
