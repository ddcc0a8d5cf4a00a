"""The compiled twins of the models' modules (cosim/build.py, fmu_sources/servo/compiled.py).

Each FMU ships, beside the pure-Python modules, extension modules compiled by Cython from
the very same ``.py`` files. Here the twins are imported in-process from the built FMUs
(their own packages, with the compiled modules they ship) and run against the pure
modules of ``fmu_sources/servo`` (the tested reference) on random parameters, states and
inputs: every float must be equal to the bit. And an FMU whose compiled module cannot be
loaded runs its pure modules, with one log line and the same results.
"""
from __future__ import annotations

import importlib
import json
import math
import os
import random
import shutil
import struct
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

from cosim.build import COMPILED_MODULES, MODEL_COMPILED_MODULES, compile_toolchain
from cosim.direct import bundled_package
from fmu_sources.servo import afsmc_fast as pure_afsmc
from fmu_sources.servo import control_laws as pure_laws
from fmu_sources.servo import controller_parameters as pure_params
from fmu_sources.servo import plant_model as pure_plant
from fmu_sources.servo import sensor_model as pure_sensor
from fmu_sources.servo import signal_shapes as pure_shapes
from fmu_sources.servo.compiled import FOLDER, MANIFEST

pytestmark = pytest.mark.skipif(compile_toolchain() is None, reason="no Cython or no C compiler: FMUs are pure")
EXT = sysconfig.get_config_var("EXT_SUFFIX")


def bits(value):
    """``value`` with every float replaced by its bit pattern (so -0.0 != 0.0, NaN == NaN)."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, dict):
        return {k: bits(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(bits(v) for v in value)
    return value


@pytest.fixture(scope="module")
def twin(fmu_path):
    """``twin("DCMotor", "plant_model")``: that module as the built FMU bundles it."""
    def get(model: str, module: str):
        package, _ = bundled_package(fmu_path(model))
        mod = importlib.import_module(f"{package}.{module}")
        return mod
    return get


@pytest.mark.parametrize("model", ["DCMotor", "AFSMC", "PID", "SMC", "Sensor", "SineSignal"])
def test_each_fmu_ships_and_loads_the_compiled_modules_it_runs(fmu_path, twin, model):
    fmu = fmu_path(model)
    with zipfile.ZipFile(fmu) as zf:
        info = json.loads(zf.read("resources/build_info.json"))
        manifest = json.loads(zf.read(f"resources/{info['package']}/{FOLDER}/{MANIFEST}"))
        names = set(zf.namelist())
    expected = {"DCMotor": ["fmi_slave", "plant_model"], "Sensor": ["fmi_slave", "sensor_model"],
                "SineSignal": ["fmi_slave", "signal_shapes"]}
    expected.update({m: sorted(v) for m, v in MODEL_COMPILED_MODULES.items()})
    assert sorted(info["compiled_modules"]) == sorted(manifest["modules"]) == expected[model]
    assert manifest["ext_suffix"] == EXT
    for module in manifest["modules"]:
        assert f"resources/{info['package']}/{FOLDER}/{module}{EXT}" in names
        assert f"resources/{info['package']}/{module}.py" in names          # the pure fallback
        assert twin(model, module).__file__.endswith(EXT)                  # loaded compiled
    assert set(expected[model]) <= set(COMPILED_MODULES)


# ------------------------------------------------------------------ plant
def random_plant(rnd: random.Random, module):
    return module.PlantParams(
        R=rnd.uniform(0.1, 5.0), L=rnd.choice([0.0, rnd.uniform(1e-5, 1e-2)]), K_m=rnd.uniform(0.2, 3.0),
        K_b=rnd.uniform(0.0, 3.0), J=rnd.uniform(0.05, 5.0), beta=rnd.uniform(0.0, 0.5),
        sigma0=rnd.uniform(10.0, 2000.0), sigma1=rnd.uniform(0.0, 10.0), sigma2=rnd.uniform(0.0, 10.0),
        F_c=rnd.uniform(0.5, 5.0), F_s=rnd.uniform(0.5, 6.0), v_s=rnd.uniform(1e-3, 0.2))


@pytest.mark.parametrize("seed", range(6))
def test_compiled_plant_stepper_is_bit_identical(twin, seed):
    fast = twin("DCMotor", "plant_model")
    rnd = random.Random(seed)
    for integrator in (pure_plant.RK4, pure_plant.EXPONENTIAL):
        values = random_plant(rnd, pure_plant).__dict__
        p_pure, p_fast = pure_plant.PlantParams(**values), fast.PlantParams(**values)
        max_substep = rnd.choice([2.5e-4, 1e-3, 1e-4])
        a = pure_plant.make_stepper(p_pure, max_substep, integrator)
        b = fast.make_stepper(p_fast, max_substep, integrator)
        x = y = (rnd.uniform(-1, 1), rnd.uniform(-2, 2), 0.0 if p_pure.L == 0.0 else rnd.uniform(-1, 1),
                 rnd.uniform(-1, 1) * p_pure.F_c / p_pure.sigma0)
        for k in range(150):
            u, T, h = rnd.uniform(-20, 20), rnd.uniform(-5, 5), rnd.choice([1e-3, 5e-4, 2e-3])
            if k % 37 == 0:
                u = T = 0.0                    # rests and sticking
            x, y = a(x, u, T, h), b(y, u, T, h)
            assert bits(x) == bits(y), (seed, integrator, k, x, y)
            assert bits(pure_plant.outputs(x, u, p_pure)) == bits(fast.outputs(y, u, p_fast))
        assert x[1] != 0.0                     # it moved


def test_compiled_plant_reports_the_same_substep_limit_error(twin):
    fast = twin("DCMotor", "plant_model")
    values = dict(pure_plant.PlantParams().__dict__, sigma0=1e9, F_c=1e-3, F_s=1e-3)
    errors = []
    for module in (pure_plant, fast):
        step = module.make_stepper(module.PlantParams(**values), 2.5e-4, 1)
        with pytest.raises(ValueError) as exc:
            step((0.0, 50.0, 0.0, 0.0), 0.0, 0.0, 10.0)
        errors.append((type(exc.value).__name__, str(exc.value)))
    assert errors[0] == errors[1] and errors[0][0] == "SubstepLimitError"


# ------------------------------------------------------------------ controllers
def closed_loop(model: str, laws, params, kernel_module, values: dict, rnd: random.Random, steps: int):
    """One controller (compiled or pure) on a plant-like input sequence; every sample and state."""
    if model == "PID":
        cfg = params.pid_config(values)
        state, evaluate, advance = laws.pid_initial_state(), laws.pid_evaluate, laws.pid_advance
        call = lambda st, *a: evaluate(cfg, st, *a)                                 # noqa: E731
        step = lambda st, smp, h: advance(cfg, st, smp, h)                          # noqa: E731
    else:
        cfg = params.afsmc_config(values, adaptive=model == "AFSMC")
        state = laws.afsmc_initial_state(cfg)
        if model == "AFSMC":
            kernel = kernel_module.AfsmcKernel(cfg)
            call, step = kernel.evaluate, kernel.advance
        else:
            call = lambda st, *a: laws.afsmc_evaluate(cfg, st, *a)                  # noqa: E731
            step = lambda st, smp, h: laws.afsmc_advance(cfg, st, smp, h)           # noqa: E731
    trace = []
    theta = omega = 0.0
    h = 1e-3
    for k in range(steps):
        t = k * h
        args = (0.05 * math.sin(2 * math.pi * t), 0.1 * math.pi * math.cos(2 * math.pi * t),
                -0.2 * math.pi ** 2 * math.sin(2 * math.pi * t), theta, omega)
        sample = call(state, *args)
        state = step(state, sample, h)
        trace.append(bits((sample, state)))
        omega = 0.9 * omega + 0.1 * (args[1] + rnd.gauss(0.0, 0.05)) if rnd.random() > 0.05 else 0.0
        theta = theta + h * omega if rnd.random() > 0.1 else theta
    return trace


@pytest.mark.parametrize("model,seed", [("AFSMC", s) for s in range(6)] + [("SMC", 0), ("PID", 0), ("PID", 1)])
def test_compiled_controllers_are_bit_identical(twin, model, seed):
    from test_afsmc_fast import random_values
    laws = twin(model, "control_laws")
    params = twin(model, "controller_parameters")
    kernel = twin(model, "afsmc_fast") if model == "AFSMC" else None
    rnd = random.Random(seed)
    if model == "PID":
        values = pure_params.defaults_of(pure_params.PID_PARAMETERS)
        values.update(u_max=rnd.choice([0.0, 5.0]))
    else:
        values = random_values(rnd) if seed else pure_params.defaults_of(pure_params.AFSMC_PARAMETERS)
        if seed and "estimator" in values:      # both friction parts: identified (default) and the paper's rules
            values["estimator"] = float(seed % 2)
    a = closed_loop(model, pure_laws, pure_params, pure_afsmc, values, random.Random(seed), 300)
    b = closed_loop(model, laws, params, kernel, values, random.Random(seed), 300)
    for k, (x, y) in enumerate(zip(a, b)):
        assert x == y, (model, seed, k)


@pytest.mark.parametrize("seed", range(4))
def test_compiled_identified_kernel_is_bit_identical(twin, seed):
    """The default law's stateful kernel (afsmc_identified, an extension type when compiled)
    against its pure source: every output, state and held sample, over random configurations."""
    from fmu_sources.servo import afsmc_identified as pure_identified
    from test_afsmc_identified import random_values
    compiled = twin("AFSMC", "afsmc_identified")
    params = twin("AFSMC", "controller_parameters")
    laws = twin("AFSMC", "control_laws")
    values = random_values(random.Random(seed))
    cfg = pure_params.afsmc_config(values)
    cfg_c = params.afsmc_config(values)
    kernels = [pure_identified.IdentifiedKernel(cfg), compiled.IdentifiedKernel(cfg_c)]
    kernels[0].load(pure_laws.afsmc_initial_state(cfg))
    kernels[1].load(laws.afsmc_initial_state(cfg_c))
    rnd = random.Random(seed)
    theta = omega = 0.0
    for k in range(600):
        t = k * 1e-3
        args = (0.05 * math.sin(2 * math.pi * t), 0.1 * math.pi * math.cos(2 * math.pi * t),
                -0.2 * math.pi ** 2 * math.sin(2 * math.pi * t), theta, omega)
        outs = [bits(kern.evaluate(*args)) for kern in kernels]
        assert outs[0] == outs[1], k
        for kern in kernels:
            kern.advance(1e-3 if k < 400 else 2e-3)
        assert bits(kernels[0].dump()) == bits(kernels[1].dump()), k
        assert bits(kernels[0].dump_sample()) == bits(kernels[1].dump_sample()), k
        omega = 0.9 * omega + 0.1 * (args[1] + rnd.gauss(0.0, 0.02))
        theta = theta + 1e-3 * omega


# ------------------------------------------------------------------ sensor and signals
def test_compiled_sensor_and_signal_shapes_are_bit_identical(twin):
    sensor = twin("Sensor", "sensor_model")
    shapes = twin("SineSignal", "signal_shapes")
    rnd = random.Random(3)
    settings = (2048.0, 1e-4, 7, 2)
    sa, sb = pure_sensor.initial_state(), sensor.initial_state()
    for k in range(300):
        theta, omega = rnd.uniform(-3, 3), rnd.uniform(-5, 5)
        assert bits(pure_sensor.output(sa, theta, omega, *settings)) == bits(sensor.output(sb, theta, omega, *settings))
        sa = pure_sensor.advance(sa, theta, omega, *settings[:3])
        sb = sensor.advance(sb, theta, omega, *settings[:3])
        assert bits(sa) == bits(sb)
    for k in range(300):
        t = rnd.uniform(-1, 20)
        for order in (0, 1, 2):
            assert bits(pure_shapes.sine(t, 2.0, 1.3, 0.4, -0.1, order)) == bits(shapes.sine(t, 2.0, 1.3, 0.4, -0.1, order))
            assert bits(pure_shapes.ramp(t, 1.0, -0.5, 0.2, 7.0, order)) == bits(shapes.ramp(t, 1.0, -0.5, 0.2, 7.0, order))
            assert bits(pure_shapes.step(t, 3.0, 1.0, -2.0, order)) == bits(shapes.step(t, 3.0, 1.0, -2.0, order))
            assert bits(pure_shapes.table(t, [0.0, 2.0, 5.0], [1.0, -1.0, 4.0], order=order)) == \
                bits(shapes.table(t, [0.0, 2.0, 5.0], [1.0, -1.0, 4.0], order=order))


# ------------------------------------------------------------------ the paper run
@pytest.mark.parametrize("controller", ["AFSMC", "SMC", "PID"])
def test_paper_run_compiled_fmus_equal_the_pure_classes_byte_for_byte(tmp_path, controller):
    """The paper scenario through the FMUs (compiled) and through the pure classes of
    fmu_sources in-process (the direct backend): identical results.csv."""
    from cosim.master import run_system
    from cosim.system_files import load_builtin_system
    files = []
    for backend in ("fmi", "direct"):
        system = load_builtin_system("paper")
        spec = system.instances["controller"]
        system.instances["controller"] = type(spec)(controller, {})
        r = run_system(system, tmp_path / backend, figures=False, backend=backend)
        assert r.status == "ok" and r.steps == 10000
        files.append((tmp_path / backend / "results.csv").read_bytes())
    assert files[0] == files[1]


# ------------------------------------------------------------------ fallback
def _fake_package(tmp_path: Path, name: str, manifest: dict, so_bytes: bytes | None) -> Path:
    """A copy of fmu_sources/servo named ``name`` with a _compiled folder for plant_model."""
    src = Path(pure_plant.__file__).parent
    pkg = tmp_path / name
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__", "_compiled"))
    folder = pkg / FOLDER
    folder.mkdir()
    (folder / MANIFEST).write_text(json.dumps(manifest))
    if so_bytes is not None:
        (folder / f"plant_model{manifest['ext_suffix']}").write_bytes(so_bytes)
    return pkg


@pytest.mark.parametrize("case,expected", [
    ("garbage", "compiled module plant_model cannot be loaded (ImportError"),
    ("missing", "compiled module plant_model is missing"),
    ("other_python", "the compiled modules were built for '.cpython-39-x86_64-linux-gnu.so'"),
])
def test_unusable_compiled_module_falls_back_to_the_pure_one_with_one_message(tmp_path, case, expected):
    name = f"servo_fallback_{case}_{os.getpid()}"
    ext = ".cpython-39-x86_64-linux-gnu.so" if case == "other_python" else EXT
    _fake_package(tmp_path, name, {"ext_suffix": ext, "modules": ["plant_model"]},
                  None if case == "missing" else b"\x7fELF not really a shared object")
    sys.path.insert(0, str(tmp_path))
    try:
        module = importlib.import_module(f"{name}.plant_model")
        compiled = importlib.import_module(f"{name}.compiled")
        message = compiled.fallback_message(name)
        assert module.__file__.endswith("plant_model.py")
        p = module.PlantParams()
        assert module.advance((0.0, 1.0, 0.0, 0.0), 3.0, 0.5, 1e-3, p, 2.5e-4) == \
            pure_plant.advance((0.0, 1.0, 0.0, 0.0), 3.0, 0.5, 1e-3, pure_plant.PlantParams(), 2.5e-4)
        assert message.startswith(f"{name}: {expected}") and message.endswith(
            "running the pure-Python modules instead (same results, slower)")
        assert "\n" not in message
    finally:
        sys.path.remove(str(tmp_path))
        for key in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
            del sys.modules[key]


_DRIVER = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {tests!r})
    from conftest import FmuDriver
    d = FmuDriver({fmu!r}, logging_on=True)
    d.initialize(inputs={{"u": 3.0, "T_load": 0.5}})
    for k in range(200):
        d.step(k * 1e-3, 1e-3)
    print("JSON" + json.dumps({{"theta": d.get(["theta", "omega"]), "messages": d.messages}}))
    d.close()
""")


def test_fmu_whose_compiled_module_cannot_load_runs_pure_with_one_log_line(fmu_path, tmp_path):
    """An FMU with a broken compiled module (here: garbage bytes), in any FMI master (fmpy,
    in a fresh process): the same outputs as the intact FMU, one warning in its log."""
    intact = fmu_path("DCMotor")
    broken = tmp_path / "DCMotor.fmu"
    with zipfile.ZipFile(intact) as zin, zipfile.ZipFile(broken, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename.endswith(f"{FOLDER}/plant_model{EXT}"):
                data = b"not a shared object"
            zout.writestr(item, data)
    results = []
    for fmu in (intact, broken):
        code = _DRIVER.format(tests=str(Path(__file__).parent), fmu=str(fmu))
        cp = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert cp.returncode == 0, cp.stderr[-2000:]
        results.append(json.loads([ln for ln in cp.stdout.splitlines() if ln.startswith("JSON")][-1][4:]))
    assert results[0]["theta"] == results[1]["theta"] and results[0]["theta"][1] != 0.0
    assert not any("pure-Python" in m for _, m in results[0]["messages"])
    fallback = [(s, m) for s, m in results[1]["messages"] if "pure-Python" in m]
    assert len(fallback) == 1 and fallback[0][0] == "WARNING"
    assert "compiled module plant_model cannot be loaded" in fallback[0][1]


# ------------------------------------------------------------------ no toolchain
def _staged_copy(tmp_path: Path) -> Path:
    pkg = tmp_path / "servo_nothing_compiled"
    shutil.copytree(Path(pure_plant.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return pkg


def test_without_cython_or_compiler_the_build_is_pure_with_a_warning(tmp_path, monkeypatch):
    from cosim import build
    pkg = _staged_copy(tmp_path)
    monkeypatch.setattr(build, "compile_toolchain", lambda: None)
    with pytest.warns(RuntimeWarning, match="Cython, a C compiler or Python's headers .* are missing: building "
                                            "pure-Python FMUs"):
        assert build.compile_modules(pkg, ["plant_model"]) == []
    assert not (pkg / FOLDER).exists()


def test_a_failing_compiler_gives_a_pure_build_with_a_warning(tmp_path, monkeypatch):
    from cosim import build
    pkg = _staged_copy(tmp_path)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(build, "compile_toolchain", lambda: "cython / no-such-cc")
    with pytest.warns(RuntimeWarning, match="compiling the modules of servo_nothing_compiled failed, building a "
                                            "pure-Python FMU"):
        assert build.compile_modules(pkg, ["signal_shapes"]) == []
    assert not (pkg / FOLDER).exists()


def test_a_compiler_that_is_not_there_stops_the_shim_with_one_line(tmp_path, monkeypatch):
    """The shim needs a compiler: $CC naming no program is a BuildError saying so (it was an
    OSError, reported by the CLI as 'cannot write <the compiler's path>')."""
    from cosim import build
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(build.BuildError) as e:
        build.compile_shim(tmp_path / "shim.so")
    assert str(e.value).startswith(f"the C compiler '{tmp_path / 'no-such-cc'}' cannot be run (No such file or "
                                   "directory); it is needed to build the FMI shim")
    assert "\n" not in str(e.value)
