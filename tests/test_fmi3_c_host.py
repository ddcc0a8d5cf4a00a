"""The FMI 3.0 FMUs in a host that is not Python: tests/c_host/fmi3_host.c (compiled here with
the system C compiler) loads FMI 3.0 and FMI 2.0 FMUs with dlopen, prints the status of
every call and goes on whatever it is.

What must hold in any host (cosim/shim/fmi3_shim.c, fmi3_bridge.c):

* a function the FMU does not support (fmi3GetFloat32, fmi3EnterEventMode,
  fmi3GetDirectionalDerivative) and a setter with an invalid value (an unknown value
  reference, the independent time, a fixed parameter after initialisation) return fmi3Error
  with one log message, and the instance goes on computing what it computes without them;
* an exception in a setter, in initialisation or in doStep reaches the log callback with its
  type, message and file:line, and the call returns fmi3Error (not fmi3Fatal); the instance
  stays usable;
* FMI 2.0 and FMI 3.0 FMUs (the same model in both versions) live in one process and are freed
  and unloaded in either order, each giving the values it gives alone (and both the same);
* the Python runtime is found as for FMI 2.0: with no environment at all (env -i), and on a
  machine without the build's Python (compiled-in paths missing) through SERVO_FMU_LIBPYTHON,
  or refused with a message naming the variable to set.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from test_c_host_runtime import _same_length_missing, libpython

HERE = Path(__file__).parent
ERROR = 3

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux") or os.uname().machine != "x86_64",
                                reason="the C host loads binaries/x86_64-linux")

RAISER = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Raiser(Fmi2Slave):
    """y = k / (13 - x): a setter, an initialisation and a step that raise."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k, self.x, self.y = 1.0, 0.0, 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    setter=self.set_k))
        self.register_variable(Real("x", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))

    def set_k(self, value):
        if value < 0:
            raise ValueError(f"k = {value} must be >= 0")
        self.k = value

    def exit_initialization_mode(self):
        if self.k == 7.0:
            raise RuntimeError("k = 7 is refused at initialisation")

    def do_step(self, current_time, step_size):
        self.y = self.k / (13.0 - self.x)
        return True
'''


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("c_host") / "fmi3_host"
    subprocess.run([cc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(HERE / "c_host" / "fmi3_host.c"), "-ldl"],
                   check=True)
    return exe


class Unzipped:
    def __init__(self, fmu: Path, dest: Path):
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(dest)
        for so in (dest / "binaries").rglob("*.so"):
            so.chmod(0o755)
        md = read_model_description(str(fmu))
        self.version = 3 if md.fmiVersion.startswith("3") else 2
        self.file, self.dir, self.mid, self.token = fmu, dest, md.coSimulation.modelIdentifier, md.guid
        self.vr = {v.name: v.valueReference for v in md.modelVariables}

    def load(self, key):
        return [f"load{self.version}", key, str(self.dir), self.mid, self.token]

    @property
    def front(self) -> Path:
        folder = "x86_64-linux" if self.version == 3 else "linux64"
        return self.dir / "binaries" / folder / f"{self.mid}.so"


@pytest.fixture(scope="module")
def fmus(fmu_path, fmu3_path, tmp_path_factory):
    root = tmp_path_factory.mktemp("unzipped3")
    out = {}
    for model in ("DCMotor", "AFSMC"):
        out[model, 2] = Unzipped(fmu_path(model), root / f"{model}2")
        out[model, 3] = Unzipped(fmu3_path(model), root / f"{model}3")
    return out


@pytest.fixture(scope="module")
def raiser(tmp_path_factory):
    """An FMI 3.0 FMU of a plain pythonfmu slave whose setter, initialisation and step raise,
    made as the build makes ours (pythonfmu's archive, then cosim/fmi3.py's conversion)."""
    from pythonfmu import FmuBuilder

    from cosim.build import _rewrite_archive, compile_fmi3_binaries
    tmp = tmp_path_factory.mktemp("raiser")
    script = tmp / "Raiser.py"
    script.write_text(RAISER)
    try:
        raw = FmuBuilder.build_FMU(script, dest=tmp / "raw", needsExecutionTool=False)
    finally:
        sys.modules.pop("Raiser", None)
        while str(tmp) in sys.path:
            sys.path.remove(str(tmp))
    dest = tmp / "Raiser_fmi3.fmu"
    _rewrite_archive(Path(raw), dest, "Raiser", None, {"source_digest": "0" * 64}, compile_fmi3_binaries(tmp))
    return Unzipped(dest, tmp / "unzipped")


def run(exe, *commands, env=None):
    return subprocess.run([str(exe), *commands], capture_output=True, text=True, timeout=120,
                          env={"PATH": "/usr/bin:/bin"} if env is None else env)


def statuses(proc) -> list:
    return [(line.split()[1], line.split()[2], line.split()[3]) for line in proc.stdout.splitlines()
            if line.startswith("status ")]


def values(proc) -> dict:
    out = {}
    for line in proc.stdout.splitlines():
        if line.startswith("value "):
            _, name, vr, v = line.split()
            out[(name, int(vr))] = float(v)
    return out


def plant_run(m, name, steps=20):     # DCMotor: u = 1 V from t = 0, then read theta
    return ["inst", m.key, name, "init", name, "0", "exit", name, "set", name, str(m.vr["u"]), "1.0",
            "step", name, str(steps), "get", name, str(m.vr["theta"])]


def test_unsupported_functions_and_invalid_setters_are_errors_and_the_host_goes_on(host, fmus):
    m2, m3 = fmus["DCMotor", 2], fmus["DCMotor", 3]
    m2.key, m3.key = "m2", "m3"
    alone = run(host, *m2.load("m2"), *plant_run(m2, "p"), "free", "p")
    assert alone.returncode == 0, alone.stderr
    theta = str(m3.vr["theta"])
    proc = run(host, *m3.load("m3"), "inst", "m3", "p", "get32", "p", theta, "event", "p",
               "dirder", "p", theta, str(m3.vr["u"]), "init", "p", "0",
               "set", "p", "999", "1.0", "set", "p", str(m3.vr["time"]), "1.0", "set", "p", theta, "1.0",
               "exit", "p", "set", "p", str(m3.vr["R"]), "2.0",
               "set", "p", str(m3.vr["u"]), "1.0", "step", "p", "20", "get", "p", theta, "free", "p", "unload", "m3")
    assert proc.returncode == 0, proc.stderr
    got = [(call, st) for _, call, st in statuses(proc)]
    assert got == [("instantiate", "ok"), ("getFloat32", "3"), ("enterEventMode", "3"),
                   ("getDirectionalDerivative", "3"), ("enterInitializationMode", "0"),
                   ("setReal", "3"), ("setReal", "3"), ("setReal", "3"), ("exitInitializationMode", "0"),
                   ("setReal", "3"), ("setReal", "0"), ("doStep", "0"), ("getReal", "0"), ("terminate", "0")]
    log = [line for line in proc.stderr.splitlines() if line.startswith("[p:3:")]
    expected = ["fmi3GetFloat32: value reference", "fmi3EnterEventMode: not supported",
                "fmi3GetDirectionalDerivative: not supported", "fmi3SetFloat64: value reference 999 is not a variable",
                "fmi3SetFloat64: time is the independent variable", "fmi3SetFloat64: theta (value reference",
                "DCMotor: parameter R is fixed"]
    assert len(log) == len(expected), proc.stderr
    for line, text in zip(log, expected):
        assert text in line, (text, line)
    # after all that, the instance computes what the FMI 2.0 FMU computes alone
    assert values(proc) == {("p", int(theta)): values(alone)[("p", m2.vr["theta"])]}


def test_exceptions_reach_the_log_as_errors_and_the_instance_goes_on(host, raiser):
    r = raiser
    k, x, y = (str(r.vr[n]) for n in ("k", "x", "y"))
    proc = run(host, *r.load("r"), "inst", "r", "a", "init", "a", "0", "set", "a", k, "-1", "set", "a", k, "7",
               "exit", "a", "inst", "r", "b", "init", "b", "0", "set", "b", k, "2", "exit", "b",
               "set", "b", x, "13", "step", "b", "1", "set", "b", x, "3", "step", "b", "1", "get", "b", y,
               "free", "a", "free", "b", "unload", "r")
    assert proc.returncode == 0, proc.stderr
    assert [(n, c, s) for n, c, s in statuses(proc) if c in ("setReal", "exitInitializationMode", "doStep")] == [
        ("a", "setReal", "3"), ("a", "setReal", "0"), ("a", "exitInitializationMode", "3"),
        ("b", "setReal", "0"), ("b", "exitInitializationMode", "0"), ("b", "setReal", "0"), ("b", "doStep", "3"),
        ("b", "setReal", "0"), ("b", "doStep", "0")]
    log = proc.stderr
    assert "[a:3:logStatusError] fmi3SetFloat64: ValueError: k = -1.0 must be >= 0 (Raiser.py:" in log
    assert "[a:3:logStatusError] fmi3ExitInitializationMode: RuntimeError: k = 7 is refused at initialisation" in log
    assert "[b:3:logStatusError] fmi3DoStep: ZeroDivisionError: float division by zero (Raiser.py:" in log
    assert "[a:4" not in log and "[b:4" not in log         # never fatal
    assert values(proc) == {("b", r.vr["y"]): 0.2}


@pytest.mark.parametrize("first", [2, 3])
@pytest.mark.parametrize("gone", [2, 3])
def test_fmi2_and_fmi3_in_one_process_unloaded_in_either_order(host, fmus, first, gone):
    """The same model in both versions, loaded and instantiated in either order (the first
    one's binary starts the interpreter), stepped, one freed and unloaded, the other stepping
    on: each gives what it gives alone, and both the same."""
    m = {2: fmus["DCMotor", 2], 3: fmus["DCMotor", 3]}
    m[2].key, m[3].key = "m2", "m3"
    theta = {v: str(m[v].vr["theta"]) for v in (2, 3)}
    alone = run(host, *m[2].load("m2"), *plant_run(m[2], "p2", 20), "free", "p2", "unload", "m2")
    assert alone.returncode == 0, alone.stderr
    expected = values(alone)[("p2", int(theta[2]))]
    other = 5 - gone
    loads = m[first].load(m[first].key) + m[5 - first].load(m[5 - first].key)
    begin = []
    for v in (first, 5 - first):        # the first loaded starts the interpreter
        p = f"p{v}"
        begin += ["inst", m[v].key, p, "init", p, "0", "exit", p, "set", p, str(m[v].vr["u"]), "1.0", "step", p, "10"]
    rest = ["free", f"p{gone}", "unload", m[gone].key, "step", f"p{other}", "10", "get", f"p{other}", theta[other],
            "free", f"p{other}", "unload", m[other].key]
    proc = run(host, *loads, *begin, *rest)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
    assert all(s in ("ok", "0") for _, _, s in statuses(proc)), proc.stdout + proc.stderr
    assert values(proc) == {(f"p{other}", int(theta[other])): expected}


def test_fmi3_fmu_needs_no_environment(host, fmus):
    """env -i: the front loads the build's libpython and points it at the build's home and
    site-packages (numpy for AFSMC), as the FMI 2.0 shim does; AFSMC in FMI 3.0 gives the
    FMI 2.0 FMU's value."""
    out = {}
    for v in (2, 3):
        a = fmus["AFSMC", v]
        a.key = f"a{v}"
        proc = run(host, *a.load(a.key), "inst", a.key, "c", "init", "c", "0", "exit", "c",
                   "set", "c", str(a.vr["theta_ref"]), "0.1", "step", "c", "20", "get", "c", str(a.vr["u"]),
                   "free", "c", env={})
        assert proc.returncode == 0 and all(s in ("ok", "0") for _, _, s in statuses(proc)), proc.stderr
        out[v] = list(values(proc).values())
    assert out[3] == out[2] and len(out[3]) == 1


@pytest.fixture(scope="module")
def moved(fmus, tmp_path_factory):
    """A copy of the FMI 3.0 DCMotor whose front has every compiled-in path of the build's
    Python replaced by one that does not exist (a machine without that Python)."""
    u = fmus["DCMotor", 3]
    dest = tmp_path_factory.mktemp("moved3") / "DCMotor3"
    shutil.copytree(u.dir, dest)
    copy = Unzipped.__new__(Unzipped)
    copy.__dict__.update(u.__dict__, dir=dest)
    data = copy.front.read_bytes()
    for prefix in sorted({sys.base_prefix, sys.prefix}, key=len, reverse=True):
        assert prefix.encode() in data, f"{prefix} is not compiled into the FMI 3.0 front"
        data = data.replace(prefix.encode(), _same_length_missing(prefix))
    copy.front.write_bytes(data)
    return copy


def test_without_the_build_python_the_loaded_libpython_is_used(host, fmus, moved):
    m, ref = moved, fmus["DCMotor", 3]
    m.key = ref.key = "m"
    theta = ("p", m.vr["theta"])
    home = run(host, *ref.load("m"), *plant_run(ref, "p"), "free", "p")
    proc = run(host, *m.load("m"), *plant_run(m, "p"), "free", "p", env={"SERVO_FMU_LIBPYTHON": libpython()})
    assert proc.returncode == 0 and home.returncode == 0, proc.stderr + home.stderr
    assert values(proc) == {theta: values(home)[theta]}


@pytest.mark.parametrize("env, expected", [
    ({"SERVO_FMU_LIBPYTHON": "/nonexistent/libpython3.so"}, "SERVO_FMU_LIBPYTHON"),
    ({"PYTHONHOME": "/nonexistent-home"}, "PYTHONHOME=/nonexistent-home (set in the environment)"),
])
def test_a_wrong_variable_is_named_and_the_host_keeps_control(host, moved, env, expected):
    m = moved
    proc = run(host, *m.load("m"), "inst", "m", "p", env=env)
    assert proc.returncode == 0, proc.stderr
    assert statuses(proc) == [("p", "instantiate", "NULL")]
    assert expected in proc.stderr and "Fatal Python error" not in proc.stderr


def test_python_host_sees_the_same_errors(raiser):
    """Through fmpy (a Python host): the raising setter is fmi3Error with its message and
    the instance goes on."""
    from fmpy.fmi1 import FMICallException

    from fmi3_driver import Fmu3Driver
    d = Fmu3Driver(raiser.file)
    try:
        d.fmu.setupExperiment(startTime=0.0)
        d.fmu.enterInitializationMode()
        with pytest.raises(FMICallException, match="status 3"):
            d.set({"k": -2.0})
        assert d.messages[-1][0] == "ERROR" and "ValueError: k = -2.0 must be >= 0" in d.messages[-1][1]
        d.set({"k": 3.0})
        d.fmu.exitInitializationMode()
        d.set({"x": 10.0})
        d.step(0.0, 0.5)
        assert d.get(["y"]) == [1.0]
    finally:
        d.close()
