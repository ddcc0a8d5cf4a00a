"""Building the FMI 3.0 FMUs: ``build_fmu(fmi=3)``, ``build_fmus.py --fmi``, ``ensure_fmus(fmi=3)``.

The FMI 3.0 FMU is as reproducible as the FMI 2.0 one (byte-identical rebuilds), bundles the
shared package under a name of its own (an FMI 2.0 FMU of the model in the same process
never shares its modules), records its own source digest (the FMI 3.0 binary's sources
included), and sits beside the FMI 2.0 FMU in one folder.
"""
import hashlib
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.build import (build_fmu, built_digest, discover_models, ensure_fmus, fmu_filename, parse_fmi_versions,
                         source_digest)
from cosim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_fmi3_build_is_reproducible(tmp_path, fmu3_path):
    assert sha256(fmu3_path("SineSignal")) == sha256(build_fmu("SineSignal", tmp_path, fmi=3))


def test_fmi3_fmu_bundles_its_own_package_and_digest(fmu_path, fmu3_path):
    def bundled(p):
        with zipfile.ZipFile(p) as zf:
            return {n.split("/")[1] for n in zf.namelist() if n.startswith("resources/servo_")}
    two, three = bundled(fmu_path("DCMotor")), bundled(fmu3_path("DCMotor"))
    assert len(two) == len(three) == 1 and two != three and three.pop().startswith("servo_dcmotor_")
    script = discover_models()["DCMotor"]
    assert built_digest(fmu3_path("DCMotor")) == source_digest(script, 3) != source_digest(script)
    with zipfile.ZipFile(fmu3_path("DCMotor")) as zf:
        config = json.loads(zf.read("resources/fmi3.json"))
        info = json.loads(zf.read("resources/build_info.json"))
    assert config["class"] == "DCMotor" and config["script"] == "DCMotor.py"
    assert config["module_name"] != "DCMotor" and info["fmi_version"] == "3.0"


def test_fmu_filenames_and_versions():
    assert fmu_filename("AFSMC") == "AFSMC.fmu" and fmu_filename("AFSMC", 3) == "AFSMC_fmi3.fmu"
    assert parse_fmi_versions("3") == (3,) and parse_fmi_versions("2,3") == (2, 3)
    assert parse_fmi_versions("3 2 3") == (3, 2) and parse_fmi_versions("2.0") == (2,)
    for bad in ("4", "", "2;3", "fmi3"):
        with pytest.raises(ConfigError) as e:
            parse_fmi_versions(bad)
        assert "\n" not in str(e.value) and "2" in str(e.value)
    with pytest.raises(ConfigError):
        build_fmu("DCMotor", ROOT / "nowhere", fmi=4)


def test_build_script_builds_both_versions_side_by_side(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "StepSignal", "--fmi", "2,3", "--out",
                           str(out)], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["StepSignal.fmu", "StepSignal_fmi3.fmu"]
    assert proc.stdout.count("built and validated") == 2
    bad = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "StepSignal", "--fmi", "4", "--out",
                          str(out)], capture_output=True, text=True, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--fmi 4" in bad.stderr


def test_ensure_fmus_builds_the_fmi3_fmu_once(tmp_path):
    first = ensure_fmus(["ConstantSignal"], tmp_path, fmi=3)
    assert first == {"ConstantSignal": tmp_path / "ConstantSignal_fmi3.fmu"}
    stamp = first["ConstantSignal"].stat().st_mtime_ns
    assert ensure_fmus(["ConstantSignal"], tmp_path, fmi=3) == first
    assert first["ConstantSignal"].stat().st_mtime_ns == stamp        # not built again
    assert not (tmp_path / "ConstantSignal.fmu").exists()            # nor the FMI 2.0 one


BROKEN = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


def law(x):
    return 1.0 / x


class Broken(Fmi2Slave):
    """y = 1 / x"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x, self.y = 1.0, 0.0
        self.register_variable(Real("x", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        self.y = law(self.x)
        return True
'''


def test_a_user_script_builds_as_fmi3_too(tmp_path):
    """cosim build Model.py --fmi 2,3: the example controller in both versions, valid, the
    same bits from fmpy.simulate_fmu; a user's exception reaches the FMI 3.0 log as the line
    naming the user's file and line (cosim/build_user.py's wrappers), with fmi3Error."""
    import fmpy
    from fmpy.fmi1 import FMICallException
    from fmpy.validation import validate_fmu

    from cosim.build_user import main
    from fmi3_driver import Fmu3Driver
    out = tmp_path / "out"
    assert main([str(ROOT / "examples" / "pd_controller" / "PDFeedforward.py"), "--fmi", "2,3", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["PDFeedforward.fmu", "PDFeedforward_fmi3.fmu"]
    assert validate_fmu(str(out / "PDFeedforward_fmi3.fmu")) == []
    runs = [fmpy.simulate_fmu(str(out / name), start_time=0.5, stop_time=0.6, step_size=1e-3,
                              start_values={"theta_ref": 0.1, "theta": 0.02})
            for name in ("PDFeedforward.fmu", "PDFeedforward_fmi3.fmu")]
    assert runs[0].dtype.names == runs[1].dtype.names and runs[0].tobytes() == runs[1].tobytes()
    assert abs(runs[1]["u"]).max() > 0

    (tmp_path / "Broken.py").write_text(BROKEN)
    assert main([str(tmp_path / "Broken.py"), "--fmi", "3", "--out", str(out)]) == 0
    d = Fmu3Driver(out / "Broken_fmi3.fmu")
    try:
        d.initialize(start_time=0.0)
        d.set({"x": 0.0})
        with pytest.raises(FMICallException, match="status 3"):
            d.step(0.0, 0.1)
        errors = [m for s, m in d.messages if s == "ERROR"]
        assert len(errors) == 1 and "Broken.do_step at t = 0 s: ZeroDivisionError" in errors[0]
        assert "(Broken.py:6 in law)" in errors[0]
    finally:
        d.close()


def test_cosim_build_takes_fmi(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "cosim", "build", "RampSignal", "--fmi", "3", "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert [p.name for p in out.iterdir()] == ["RampSignal_fmi3.fmu"]
    bad = subprocess.run([sys.executable, "-m", "cosim", "build", "RampSignal", "--fmi", "2,4", "--out", str(out)],
                         capture_output=True, text=True, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--fmi 2,4" in bad.stderr


def test_api_build_fmus_takes_fmi(tmp_path):
    import cosim
    built = cosim.build_fmus(["SineSignal"], out=tmp_path, fmi=3)
    assert built == {"SineSignal": tmp_path / "SineSignal_fmi3.fmu"} and built["SineSignal"].is_file()
    with pytest.raises(ConfigError, match="fmi="):
        cosim.build_fmus(["SineSignal"], out=tmp_path, fmi="3")
