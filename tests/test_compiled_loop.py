"""The compiled fixed-step loop (cosim/compiled_loop.py, ``Loop`` in cosim/fmi_calls.c) against
the Python loop it replaces (cosim/loop.py), which stays the reference:

* results.csv byte for byte and the measures the same, for every controller and both
  algorithms, FMI 2.0 and FMI 3.0;
* a failure (an FMU's status, a non-finite output, an output beyond its bound, before and
  after doStep) gives the same SimulationError, at the same step, with the same rows kept;
* the progress callback sees the same (k, N, t_k); an interrupt from it, or a signal while the
  C loop runs, stops at a step boundary with complete rows;
* the Python loop runs where an instance's calls are not the C extension's (ctypes, a
  subclass with its own per-step method, the direct backend) and under COSIM_COMPILED_LOOP=0.
"""
from __future__ import annotations

import json
import signal

import pytest

import cosim.compiled_loop as compiled_loop
from cosim import fmi_calls
from cosim.errors import SimulationError
from cosim.master import run_system
from cosim.system import system_from_dict
from cli_helpers import copy_fmus
from fixtures.build_test_fmus import build_fmus

STOP = 0.3          # 300 steps of the paper scenario: progress every 3 steps, one recorder block and a part


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory, fmu_path):
    return copy_fmus(tmp_path_factory.mktemp("compiled_loop_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID"))


@pytest.fixture(scope="module")
def fmus():
    return build_fmus()


@pytest.fixture
def used(monkeypatch):
    """The loops that ran, in order: True for the compiled one."""
    seen = []
    original = compiled_loop.compiled_loop

    def spy(sim):
        loop = original(sim)
        seen.append(loop is not None)
        return loop
    monkeypatch.setattr(compiled_loop, "compiled_loop", spy)
    return seen


def both(monkeypatch, tmp_path, make_system, used, **kw):
    """Run the system made by ``make_system()`` with the compiled loop, then with the Python
    loop: {True: (result or the SimulationError, folder), False: ...}."""
    out = {}
    for compiled in (True, False):
        monkeypatch.setenv("COSIM_COMPILED_LOOP", "1" if compiled else "0")
        folder = tmp_path / ("compiled" if compiled else "python")
        try:
            result = run_system(make_system(), folder, figures=False, **kw)
        except SimulationError as e:
            result = e
        out[compiled] = (result, folder)
    assert used == [True, False]
    return out


def same_files(runs, with_measures=True):
    a, b = runs[True][1], runs[False][1]
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()
    ma, mb = (json.loads((f / "metrics.json").read_text()) for f in (a, b))
    for m in (ma, mb):
        m.pop("wall_time_s")
    assert ma == mb
    return ma


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("controller", ["afsmc", "smc", "pid"])
def test_the_same_results_csv_for_every_controller(controller, algorithm, fmu_dir, tmp_path, monkeypatch, used):
    import cosim
    system = cosim.prepare(controller=controller, algorithm=algorithm, stop_time=STOP, fmu_dir=fmu_dir)
    runs = both(monkeypatch, tmp_path, lambda: system, used)
    m = same_files(runs)
    assert m["status"] == "ok" and runs[True][0].steps == runs[False][0].steps == 300
    assert len((runs[True][1] / "results.csv").read_bytes().splitlines()) == 302


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fmi3_fmus_give_the_same_results(algorithm, fmu_path, fmu3_path, tmp_path, monkeypatch, used):
    from test_fmi3_master import paper

    def resolve(names, fmu_dir):
        return {n: fmu3_path(n[:-5]) if n.endswith("_fmi3") else fmu_path(n) for n in names}

    def make():
        s = paper("DCMotor_fmi3", "AFSMC_fmi3", stop_time=STOP)
        s.algorithm = algorithm
        return s
    runs = both(monkeypatch, tmp_path, make, used, resolver=resolve)
    same_files(runs)


def chain(fmus, algorithm, limits=None, fail_mode=None, fail_at=0.5, stop=1.0):
    """A ramp into the gain ``src``, whose y (direct feedthrough, recorded as fed) drives the
    faulty FMU ``flt`` (its y read before doStep: it feeds nobody) and the integrator ``acc``
    (no direct feedthrough), whose y drives the gain ``g2`` (read before doStep, y = u/2 as soon
    as u is set)."""
    d = {"stop_time": stop, "step": 0.1, "algorithm": algorithm,
         "instances": {"src": {"fmu": str(fmus["gain"]), "parameters": {"k": 2.0}},
                       "flt": {"fmu": str(fmus["faulty"]),
                               "parameters": {"fail_at": fail_at if fail_mode is not None else -1.0,
                                              "mode": fail_mode or 0}},
                       "acc": {"fmu": str(fmus["integrator"])},
                       "g2": {"fmu": str(fmus["gain"]), "parameters": {"k": 0.5}}},
         "connections": [["src.y", "flt.u"], ["src.y", "acc.u"], ["acc.y", "g2.u"]],
         "sources": [{"kind": "ramp", "slope": 1.0, "targets": {"src.u": 0}}]}
    if limits:
        d["limits"] = limits
    return system_from_dict(d)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_chain_with_sources_and_integrators(algorithm, fmus, tmp_path, monkeypatch, used):
    runs = both(monkeypatch, tmp_path, lambda: chain(fmus, algorithm), used)
    same_files(runs, with_measures=False)


def test_results_npz_and_small_blocks(fmus, tmp_path, monkeypatch, used):
    """results.npz (NpzRecorder) and blocks of 3 rows (the C loop's blocks end with each)."""
    runs = both(monkeypatch, tmp_path, lambda: chain(fmus, "gauss-seidel", stop=2.0), used, results="npz",
                block_rows=3)
    a, b = (runs[c][1] / "results.npz" for c in (True, False))
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("case", [
    {"fail_mode": 1},                                 # fmi2DoStep returns fmi2Discard at t=0.5
    {"fail_mode": 2, "fail_at": 0.3},                 # a NaN output after the step at t=0.3
    {"limits": {"src.y": 1.0}},                       # beyond its bound, read after doStep
    {"limits": {"flt.y": 0.65}},                      # beyond its bound after doStep
    {"limits": {"g2.y": 0.05}},                       # beyond its bound once its input is set
    {"limits": {"acc.y": 0.2}},                       # an output without direct feedthrough
])
def test_a_failure_is_the_same_error_at_the_same_step(case, algorithm, fmus, tmp_path, monkeypatch, used):
    runs = both(monkeypatch, tmp_path, lambda: chain(fmus, algorithm, **case), used)
    a, b = runs[True][0], runs[False][0]
    assert isinstance(a, SimulationError) and isinstance(b, SimulationError)
    assert str(a) == str(b)
    assert (a.instance, a.function, a.status, a.time, a.log_lines) == (b.instance, b.function, b.status, b.time,
                                                                        b.log_lines)
    m = same_files(runs)
    assert m["status"] == "failed" and 0 < m["steps_done"] < 10


def test_progress_sees_the_same_steps(fmu_dir, tmp_path, monkeypatch, used):
    import cosim
    calls = {}
    for compiled in (True, False):
        monkeypatch.setenv("COSIM_COMPILED_LOOP", "1" if compiled else "0")
        seen = calls[compiled] = []
        system = cosim.prepare(stop_time=0.25, fmu_dir=fmu_dir)       # N = 250: every 2 steps
        run_system(system, tmp_path / str(compiled), figures=False, progress=lambda *a: seen.append(a))
    assert used == [True, False]
    assert calls[True] == calls[False]
    assert [k for k, _, _ in calls[True]] == list(range(0, 250, 2)) + [250]


def test_an_interrupt_from_progress_stops_at_the_same_step(fmus, tmp_path, monkeypatch, used):
    """progress raises KeyboardInterrupt at k = 3 (as the Python loop's test of it does) or asks
    for it as Ctrl-C does (the next step is not done): the same rows and message either way."""
    from cosim.loop import interrupt_running
    for how in ("raise", "ctrl-c"):
        def progress(k, n, t):
            if k == 3:
                if how == "raise":
                    raise KeyboardInterrupt
                interrupt_running()
        for compiled in (True, False):
            monkeypatch.setenv("COSIM_COMPILED_LOOP", "1" if compiled else "0")
            with pytest.raises(KeyboardInterrupt):
                run_system(chain(fmus, "gauss-seidel"), tmp_path / how / str(compiled), figures=False,
                           progress=progress)
        folders = {c: (None, tmp_path / how / str(c)) for c in (True, False)}
        m = same_files(folders)
        assert m["steps_done"] == (3 if how == "raise" else 4)
        assert m["message"] == f"interrupted at t={0.1 * m['steps_done']!r} s"
    assert used == [True, False] * 2


def test_a_signal_while_the_c_loop_runs_stops_it_at_a_step_boundary(fmu_dir, tmp_path, monkeypatch, used):
    """SIGALRM (its handler asks for the interrupt as Ctrl-C does) lands while the compiled loop
    runs: the run stops within steps, every row kept is complete and is the Python loop's row."""
    import cosim
    from cosim.loop import interrupt_running
    monkeypatch.setenv("COSIM_COMPILED_LOOP", "1")
    system = cosim.prepare(stop_time=20.0, fmu_dir=fmu_dir)
    old = signal.signal(signal.SIGALRM, lambda *a: interrupt_running())
    armed = []

    def progress(k, n, t):
        if k == 200 and not armed:
            armed.append(k)
            signal.setitimer(signal.ITIMER_REAL, 0.002)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_system(system, tmp_path / "c", figures=False, progress=progress)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert used == [True]
    m = json.loads((tmp_path / "c" / "metrics.json").read_text())
    k = m["steps_done"]
    assert 200 < k < 20000 and m["message"] == f"interrupted at t={system.time(k)!r} s"
    rows = (tmp_path / "c" / "results.csv").read_bytes().splitlines()
    assert len(rows) == 1 + k
    monkeypatch.setenv("COSIM_COMPILED_LOOP", "0")
    system.stop_time = system.time(k)
    run_system(system, tmp_path / "py", figures=False)
    assert (tmp_path / "py" / "results.csv").read_bytes().splitlines()[:1 + k] == rows


def test_ctypes_calls_anywhere_run_the_python_loop(fmus, tmp_path, monkeypatch, used):
    """One instance's calls through ctypes (as where the extension cannot be built): the
    Python loop runs, with the same bytes."""
    original = fmi_calls.calls_for

    def calls_for(dll, component, in_vrs, out_vrs, fmi=2):
        if len(out_vrs) == 1 and len(in_vrs) == 1 and not hasattr(calls_for, "done"):
            calls_for.done = True                      # the first instance with one input and output
            return fmi_calls.CtypesCalls(dll, component, in_vrs, out_vrs)
        return original(dll, component, in_vrs, out_vrs, fmi)
    monkeypatch.setattr(fmi_calls, "calls_for", calls_for)
    run_system(chain(fmus, "gauss-seidel"), tmp_path / "mixed", figures=False)
    assert used == [False] and calls_for.done
    monkeypatch.setattr(fmi_calls, "calls_for", original)
    run_system(chain(fmus, "gauss-seidel"), tmp_path / "c", figures=False)
    assert used == [False, True]
    assert (tmp_path / "mixed" / "results.csv").read_bytes() == (tmp_path / "c" / "results.csv").read_bytes()


def test_the_python_loop_where_the_compiled_one_does_not_apply(fmus, fmu_dir, tmp_path, monkeypatch, used):
    from cosim.fmu_loader import FmuInstance
    from cosim.loop import CoSimulation
    from cosim.master import load_models, open_instances
    monkeypatch.setenv("COSIM_FMI_CALLS", "ctypes")
    run_system(chain(fmus, "jacobi"), tmp_path / "ctypes", figures=False)
    monkeypatch.delenv("COSIM_FMI_CALLS")
    import cosim
    run_system(cosim.prepare(stop_time=0.01, fmu_dir=fmu_dir), tmp_path / "direct", figures=False,
               backend="direct")
    assert used == [False, False]
    system = chain(fmus, "gauss-seidel")
    models = load_models(system)
    insts = open_instances(system, models)
    try:
        steps = []
        insts["acc"].do_step = lambda t, h: (steps.append(t), FmuInstance.do_step(insts["acc"], t, h))
        CoSimulation(system, models, insts).run()
        assert used[-1] is False and len(steps) == 10     # the instance's own do_step is called
    finally:
        for i in insts.values():
            i.close()


def test_compiled_loop_setting(fmus, tmp_path, monkeypatch, used, capfd):
    monkeypatch.setattr("cosim.processes._WARNED", set())
    monkeypatch.setenv("COSIM_COMPILED_LOOP", "yes")
    run_system(chain(fmus, "gauss-seidel"), tmp_path / "a", figures=False)
    assert used == [True]
    assert "$COSIM_COMPILED_LOOP = 'yes' is not 0 or 1; ignored" in capfd.readouterr().err


def test_the_loop_object_refuses_wiring_that_does_not_fit(fmus):
    ext = fmi_calls.extension()
    if ext is None:
        pytest.skip("the C extension cannot be built here")
    with pytest.raises(TypeError, match="Calls"):
        ext.Loop([object()], [((), (), (), (), (), (), True, False, False, 1, 1)], [0], False, 2, 0, 0.0, 0.1)
    with pytest.raises(ValueError, match="one wiring tuple per Calls"):
        ext.Loop([], [()], [], False, 2, 0, 0.0, 0.1)
