"""build_fmus.py: reproducible, self-describing FMUs that pass fmpy's validation."""
import hashlib
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy.validation import validate_fmu

from cosim.build import build_fmu, built_digest, discover_models, source_digest

ROOT = Path(__file__).resolve().parents[1]


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_build_is_reproducible(tmp_path, fmu_path):
    first = fmu_path("DCMotor")
    second = build_fmu("DCMotor", tmp_path)
    assert sha256(first) == sha256(second)


def test_model_description_is_complete(fmu_path):
    path = fmu_path("DCMotor")
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
        names = set(zf.namelist())
    assert "generationDateAndTime" not in root.attrib
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    for sv in root.find("ModelVariables"):
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        assert real.get("unit") in defined, sv.get("name")
    structure = root.find("ModelStructure")
    outputs = [u.get("index") for u in structure.find("Outputs")]
    initial = [u.get("index") for u in structure.find("InitialUnknowns")]
    assert outputs == initial and len(outputs) == 4
    assert "documentation/index.html" in names
    assert "binaries/linux64/DCMotor.so" in names and "binaries/linux64/DCMotor_pythonfmu.so" in names
    # the shared package is bundled under a name unique to the model and the sources
    bundled = {n.split("/")[1] for n in names if n.startswith("resources/servo_")}
    assert len(bundled) == 1 and bundled.pop().startswith("servo_dcmotor_")
    assert built_digest(path) == source_digest(discover_models()["DCMotor"])


def test_guid_is_fixed_across_builds(tmp_path, fmu_path):
    def guid(p):
        with zipfile.ZipFile(p) as zf:
            return ET.fromstring(zf.read("modelDescription.xml")).get("guid")
    assert guid(fmu_path("DCMotor")) == guid(build_fmu("DCMotor", tmp_path))


def test_build_script_cli(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "DCMotor", "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "DCMotor.fmu").is_file()
    bad = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "NoSuchModel", "--out", str(out)],
                         capture_output=True, text=True, cwd=tmp_path)
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "NoSuchModel" in bad.stderr and "DCMotor" in bad.stderr


def test_concurrent_processes_share_one_build(tmp_path):
    """Two processes that need the same missing FMU at once (parallel runs, sweep workers)
    both get a whole, validated file; it is built once and no temporary file is left."""
    code = ("import sys; from cosim.build import ensure_fmus; "
            "print(ensure_fmus(['PID'], sys.argv[1])['PID'])")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    fmu = tmp_path / "PID.fmu"
    assert {o.strip() for o, _ in outs} == {str(fmu)}
    assert validate_fmu(str(fmu)) == []
    assert built_digest(fmu) == source_digest(discover_models()["PID"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["PID.fmu"]


def test_the_shim_cache_gives_what_the_compiler_gives_and_only_for_the_same_inputs(tmp_path, monkeypatch):
    """The shims' binaries are compiled once per inputs (cosim.build._compile_cached): a cached
    binary is byte for byte a fresh compilation's (the compiler is deterministic, which the
    reproducible builds rely on too), a damaged cache entry is compiled again, and a changed
    flag is compiled, never taken from the cache."""
    from cosim import build
    monkeypatch.setenv("COSIM_COMPILE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "_SHIM_BINARIES", {})
    fresh = build.compile_shim(tmp_path / "fresh.so", cache=False).read_bytes()
    assert not (tmp_path / "cache").exists()                    # cache=False keeps nothing
    assert build.compile_shim(tmp_path / "first.so").read_bytes() == fresh
    [entry] = (tmp_path / "cache" / "shims").iterdir()
    assert entry.read_bytes() == fresh
    damaged = bytearray(fresh)
    damaged[100] ^= 0xFF
    entry.write_bytes(bytes(damaged))
    monkeypatch.setattr(build, "_SHIM_BINARIES", {})
    assert build.compile_shim(tmp_path / "again.so").read_bytes() == fresh    # compiled again
    assert entry.read_bytes() == fresh                                        # and the entry repaired

    def no_compiler(cmd, what):
        raise build.BuildError(f"compiled {what}")
    monkeypatch.setattr(build, "_compile_c", no_compiler)
    monkeypatch.setattr(build, "_SHIM_BINARIES", {})
    assert build.compile_shim(tmp_path / "cached.so").read_bytes() == fresh   # from the folder
    flags = build._runtime_flags
    monkeypatch.setattr(build, "_runtime_flags", lambda: [*flags(), "-DSHIM_OTHER=1"])
    with pytest.raises(build.BuildError, match="compiled FMI shim"):
        build.compile_shim(tmp_path / "other.so")


COMPILE_ONE = r"""
import sys
from pathlib import Path
from cosim import build
print(build.compile_modules(Path(sys.argv[1]), ["lugre"], cache=build.compile_cache_dir()), flush=True)
"""


def test_processes_compiling_the_same_module_at_once_compile_it_once(tmp_path):
    """Two builds starting together on an empty compile cache (a sweep's first cases, the
    suite's workers): one compiles, the other waits for its lock and takes the binary."""
    log = tmp_path / "cc.log"
    cc = tmp_path / "cc-logged"
    real = _real_compiler()
    cc.write_text(f"#!/bin/sh\necho run >> {log}\nsleep 1\nexec {real} \"$@\"\n")
    cc.chmod(0o755)
    for name in ("a", "b"):
        shutil.copytree(ROOT / "fmu_sources" / "servo", tmp_path / name / "servo_lockcheck",
                        ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "CC": str(cc), "COSIM_COMPILE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", COMPILE_ONE, str(tmp_path / name / "servo_lockcheck")],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in ("a", "b")]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert [o.strip() for o, _ in outs] == ["['lugre']", "['lugre']"], outs
    assert log.read_text().splitlines() == ["run"]                      # the C compiler ran once
    for name in ("a", "b"):
        assert (tmp_path / name / "servo_lockcheck" / "_compiled").is_dir()


def _real_compiler() -> str:
    from cosim import build
    if build.compile_toolchain() is None:
        pytest.skip("no C compiler or Cython here")
    return build._c_compiler()
