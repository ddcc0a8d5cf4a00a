"""The FMUs in a host that is not Python (tests/c_host/fmi_multi.c, compiled here): several
FMUs alive at once, freed and unloaded in any order, and a machine without the build's
Python.

What must hold in any host (cosim/shim/fmi2_shim.c):

* freeing and dlclose()-ing one FMU never finalises the interpreter that another live
  instance runs in: the other steps on and gives exactly the values it gives alone
  (pythonfmu alone made the first FMU library own the interpreter; unloading it crashed
  every other instance, exit 139);
* without the build's Python (its paths compiled into the shim do not exist), the shim
  uses $PYTHONHOME/$PYTHONPATH where set, else the home of the libpython it loaded; where
  nothing usable is found, fmi2Instantiate returns NULL with one message saying what is
  missing and which variable to set, and the host keeps control (exit status of the host,
  not a signal or the interpreter's exit(1)).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

HERE = Path(__file__).parent
NULL_INSTANCE = 5   # fmi_multi's exit status when fmi2Instantiate returned NULL


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("c_host") / "fmi_multi"
    subprocess.run([cc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "fmi_multi.c"), "-ldl"],
                   check=True)
    return exe


class Unzipped:
    """An FMU extracted to a folder, with what the host's command line needs."""

    def __init__(self, fmu: Path, dest: Path):
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(dest)
        for so in (dest / "binaries" / "linux64").iterdir():
            so.chmod(0o755)
        md = read_model_description(str(fmu))
        self.dir, self.mid, self.guid = dest, md.coSimulation.modelIdentifier, md.guid
        self.vr = {v.name: v.valueReference for v in md.modelVariables}

    def load(self, key):
        return ["load", key, str(self.dir), self.mid, self.guid]

    @property
    def shim(self) -> Path:
        return self.dir / "binaries" / "linux64" / f"{self.mid}.so"


@pytest.fixture(scope="module")
def fmus(fmu_path, tmp_path_factory):
    root = tmp_path_factory.mktemp("unzipped")
    return {m: Unzipped(fmu_path(m), root / m) for m in ("DCMotor", "AFSMC")}


def host(exe, *commands, env=None):
    return subprocess.run([str(exe), *commands], capture_output=True, text=True, timeout=120,
                          env={} if env is None else env)


def values(proc) -> dict:
    out = {}
    for line in proc.stdout.splitlines():
        name, vr, v = line.split()
        out[(name, int(vr))] = float(v)
    return out


def plant_run(m, name):     # DCMotor: u = 1 V for 20 steps, then read theta
    return ["inst", "m", name, "set", name, str(m.vr["u"]), "1.0", "step", name, "20",
            "get", name, str(m.vr["theta"])]


def controller_run(a, name):    # AFSMC: theta_ref = 0.1 rad, theta = 0, 20 steps, then read u
    return ["inst", "a", name, "set", name, str(a.vr["theta_ref"]), "0.1", "step", name, "20",
            "get", name, str(a.vr["u"])]


@pytest.fixture(scope="module")
def alone(multi, fmus):
    """Values each FMU gives in a host that loads only that FMU."""
    m, a = fmus["DCMotor"], fmus["AFSMC"]
    p = host(multi, *m.load("m"), *plant_run(m, "p"), "free", "p", "unload", "m")
    c = host(multi, *a.load("a"), *controller_run(a, "c"), "free", "c", "unload", "a")
    assert p.returncode == 0 and c.returncode == 0, p.stderr + c.stderr
    return {**values(p), **values(c)}


@pytest.mark.parametrize("first", ["DCMotor", "AFSMC"])
@pytest.mark.parametrize("gone", ["DCMotor", "AFSMC"])
def test_unloading_one_fmu_leaves_the_other_running(multi, fmus, alone, first, gone):
    """Load both (in either order), step both, free and unload one, then the other steps
    on (10 more steps after the other was unloaded) and is freed and unloaded too."""
    m, a = fmus["DCMotor"], fmus["AFSMC"]
    loads = m.load("m") + a.load("a") if first == "DCMotor" else a.load("a") + m.load("m")
    begin = ["inst", "m", "p", "inst", "a", "c", "set", "p", str(m.vr["u"]), "1.0",
             "set", "c", str(a.vr["theta_ref"]), "0.1", "step", "p", "10", "step", "c", "10"]
    if gone == "DCMotor":
        rest = ["free", "p", "unload", "m", "step", "c", "10", "get", "c", str(a.vr["u"]), "free", "c", "unload", "a"]
        key = ("c", a.vr["u"])
    else:
        rest = ["free", "c", "unload", "a", "step", "p", "10", "get", "p", str(m.vr["theta"]), "free", "p", "unload", "m"]
        key = ("p", m.vr["theta"])
    proc = host(multi, *loads, *begin, *rest)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
    assert values(proc) == {key: alone[key]}


def test_the_same_fmu_twice_and_loaded_again(multi, fmus, alone):
    """Two handles and two instances of one FMU: freeing one instance and closing one
    handle leaves the other running; after the last handle is closed the FMU loads again
    and gives the same values as the first time."""
    m = fmus["DCMotor"]
    theta = str(m.vr["theta"])
    proc = host(multi, *m.load("m1"), *m.load("m2"),
                "inst", "m1", "p1", "inst", "m2", "p2", "set", "p1", str(m.vr["u"]), "1.0",
                "set", "p2", str(m.vr["u"]), "1.0", "step", "p1", "10", "step", "p2", "5",
                "free", "p1", "unload", "m1", "step", "p2", "15", "get", "p2", theta, "free", "p2", "unload", "m2",
                *m.load("m"), *plant_run(m, "p3"), "free", "p3", "unload", "m")
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
    got = values(proc)
    assert got[("p2", int(theta))] == alone[("p", int(theta))]
    assert got[("p3", int(theta))] == alone[("p", int(theta))]


def test_exit_with_instances_alive_and_libraries_loaded(multi, fmus, alone):
    """A host that exits without freeing or unloading anything: pythonfmu's binary used to
    free its interpreter holder twice at exit (glibc abort, status 134, now and then);
    the shim empties it first. Repeated, because the abort was intermittent."""
    m, a = fmus["DCMotor"], fmus["AFSMC"]
    for _ in range(3):
        proc = host(multi, *a.load("a"), *m.load("m"), *controller_run(a, "c"), *plant_run(m, "p"))
        assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
        assert values(proc) == {k: alone[k] for k in (("c", a.vr["u"]), ("p", m.vr["theta"]))}


# ------------------------------------------------------------ without the build's Python
def _same_length_missing(path: str) -> bytes:
    """A path of the same length as ``path`` that does not exist."""
    stem = "/nonexistent-build-python"
    missing = (stem + "-" * len(path))[: len(path)] if len(path) >= len(stem) else "/" + "q" * (len(path) - 1)
    assert not os.path.exists(missing)
    return missing.encode()


@pytest.fixture(scope="module")
def moved(fmus, tmp_path_factory):
    """Copies of the FMUs whose shim has every compiled-in path of the build's Python
    (home, libpython, site-packages) replaced by a path that does not exist: what the
    FMUs see on a machine without that Python."""
    root = tmp_path_factory.mktemp("moved")
    out = {}
    prefixes = sorted({sys.base_prefix, sys.prefix}, key=len, reverse=True)
    for name, u in fmus.items():
        dest = root / name
        shutil.copytree(u.dir, dest)
        copy = Unzipped.__new__(Unzipped)
        copy.__dict__.update(u.__dict__, dir=dest)
        data = copy.shim.read_bytes()
        for prefix in prefixes:
            assert prefix.encode() in data, f"{prefix} is not compiled into the shim"
            data = data.replace(prefix.encode(), _same_length_missing(prefix))
        copy.shim.write_bytes(data)
        out[name] = copy
    return out


def libpython() -> str:
    return os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))


def test_home_of_the_loaded_libpython_is_used(multi, moved, alone):
    """Compiled-in home missing: the shim finds the standard library above the libpython
    it loaded, and the plant (standard library only) gives the same values as at home."""
    m = moved["DCMotor"]
    proc = host(multi, *m.load("m"), *plant_run(m, "p"), "free", "p",
                env={"SERVO_FMU_LIBPYTHON": libpython()})
    assert proc.returncode == 0, proc.stderr
    assert values(proc) == {("p", m.vr["theta"]): alone[("p", m.vr["theta"])]}


def test_missing_numpy_is_an_instantiate_error_naming_pythonpath(multi, moved, alone):
    """Compiled-in site-packages missing: AFSMC cannot import numpy; fmi2Instantiate returns
    NULL with a message that names the module and PYTHONPATH. With PYTHONPATH set by the
    host, the same copy runs and gives the values it gives at home."""
    a = moved["AFSMC"]
    env = {"SERVO_FMU_LIBPYTHON": libpython()}
    base_site = sysconfig.get_paths(vars={"base": sys.base_prefix, "platbase": sys.base_prefix})["purelib"]
    if not (Path(base_site) / "numpy").exists():    # else the base Python's own site-packages has it
        proc = host(multi, *a.load("a"), *controller_run(a, "c"), env=env)
        assert proc.returncode == NULL_INSTANCE, proc.stderr
        assert "numpy" in proc.stderr and "set PYTHONPATH" in proc.stderr
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    proc = host(multi, *a.load("a"), *controller_run(a, "c"), "free", "c", env=env)
    assert proc.returncode == 0, proc.stderr
    assert values(proc) == {("c", a.vr["u"]): alone[("c", a.vr["u"])]}


def test_no_standard_library_anywhere_names_pythonhome(multi, moved, tmp_path):
    """A libpython with no standard library above it and none at the build's home: NULL
    and a message naming PYTHONHOME, instead of the interpreter's fatal error."""
    lone = tmp_path / "lib" / Path(libpython()).name
    lone.parent.mkdir()
    shutil.copy2(libpython(), lone)
    m = moved["DCMotor"]
    proc = host(multi, *m.load("m"), "inst", "m", "p", env={"SERVO_FMU_LIBPYTHON": str(lone)})
    assert proc.returncode == NULL_INSTANCE, proc.stderr
    assert "no standard library" in proc.stderr and "Set PYTHONHOME" in proc.stderr
    assert "Fatal Python error" not in proc.stderr


@pytest.mark.parametrize("env, expected", [
    ({"SERVO_FMU_LIBPYTHON": "/nonexistent/libpython3.so"}, "SERVO_FMU_LIBPYTHON"),
    ({"PYTHONHOME": "/nonexistent-home"}, "PYTHONHOME=/nonexistent-home (set in the environment)"),
])
def test_a_wrong_variable_of_the_host_is_named(multi, fmus, env, expected):
    m = fmus["DCMotor"]
    proc = host(multi, *m.load("m"), "inst", "m", "p", env=env)
    assert proc.returncode == NULL_INSTANCE, proc.stderr
    assert expected in proc.stderr
    assert "Fatal Python error" not in proc.stderr


def _can_unshare() -> bool:
    if sys.base_prefix in ("/", "/usr"):    # a tmpfs there would hide the C library and the shell too
        return False
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_unshare(), reason="needs root, unshare -m (private mount namespace) and a Python outside /usr")
@pytest.mark.parametrize("model", ["DCMotor", "AFSMC"])
def test_build_python_hidden_by_a_mount_namespace(multi, fmus, alone, model):
    """The build's Python (its prefix and the environment's prefix) covered by empty tmpfs
    mounts in a private mount namespace: the untouched FMU either runs on another
    libpython of the machine, with that library's home, and gives the same values, or
    refuses to instantiate with a message naming the variable to set (SERVO_FMU_LIBPYTHON,
    or PYTHONPATH for numpy); it never takes the host down."""
    u = fmus[model]
    plant = model == "DCMotor"
    name = "p" if plant else "c"      # the instance names of the `alone` runs
    run = plant_run(u, name) if plant else controller_run(u, name)
    key = (name, u.vr["theta" if plant else "u"])
    cmd = " ".join([str(multi), *u.load("m" if plant else "a"), *run, "free", name])
    mounts = " && ".join(f"mount -t tmpfs none {p}" for p in dict.fromkeys([sys.base_prefix, sys.prefix]))
    proc = subprocess.run(["unshare", "-m", "sh", "-c", f"{mounts} && env -i {cmd}"],
                          capture_output=True, text=True, timeout=120)
    if proc.returncode == 0:
        assert values(proc) == {key: alone[key]}
    else:
        assert proc.returncode == NULL_INSTANCE, proc.stderr
        assert "set SERVO_FMU_LIBPYTHON" in proc.stderr or "Set SERVO_FMU_LIBPYTHON" in proc.stderr \
            or "set PYTHONPATH" in proc.stderr, proc.stderr
        assert "Fatal Python error" not in proc.stderr
