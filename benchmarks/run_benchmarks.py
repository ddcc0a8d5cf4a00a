"""Performance benchmarks of issue 6 (run on demand, not part of the tests).

    python benchmarks/run_benchmarks.py [--repeats 5] [--long-stop 1000] [--skip-before] [--skip-memory]
                                        [--before-rev REV] [--skip-callgrind]
    python benchmarks/run_benchmarks.py --render-only   # perf.md again from perf.json
    python benchmarks/run_benchmarks.py --quick --out DIR   # every step, shortened (a smoke test, ~30 s)

Measures, on this machine, and writes benchmarks/results/perf.json and perf.md
(generated; do not edit):

1. the paper scenario (10 s at 1 ms, every step recorded to results.csv) through the
   FMI backend: co-simulation loop wall time (``metrics.json`` ``wall_time_s``) and the
   real-time factor, median of ``--repeats`` runs;
2. the FMI backend over the direct backend (``cosim.direct``, the same classes
   in-process) on the same scenario: interleaved runs in this process;
3. our master over libcosim (libcosimpy) on the same two FMUs with the reference and
   the load from the same signal FMUs (SineSignal) in both, the same step count:
   interleaved runs in this process; our master in Jacobi mode (libcosim's coupling),
   recording on; libcosim with ``simulate_until`` and no observer;
4. plant accuracy against cost: position and velocity error against the tight-tolerance
   Radau reference of tests/plant_reference.py on the profile of
   tests/test_plant_reference.py, and wall time per communication step of the plant's
   stepper alone, for each integrator and internal-step bound, at 0.1, 1 and 10 ms;
5. memory: peak resident memory (VmHWM) of a ``--long-stop`` s paper run against a 10 s
   run, each in a fresh subprocess;
6. where the time goes: cProfile of the FMI-backend paper run (top functions by own
   time) and micro-measurements of one FMI call through fmpy and pythonfmu, of one
   plant step and of one controller step in Python;
7. the per-step budget (benchmarks/budget.py): us per step for physics, slave layer, FMI
   layer, master and recording, summing to the FMI loop, from interleaved CPU-time runs
   and replays; and the same budget in instructions counted by callgrind (deterministic,
   unless --skip-callgrind or valgrind is missing);
8. "before": items 1, 7 and the micro-measurements with the sources of commit
   ``--before-rev`` (default HEAD; ``git archive``) in a subprocess with its own FMU cache,
   unless --skip-before.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(HERE))
RESULTS = HERE / "results"

import budget  # noqa: E402  (benchmarks/budget.py)


def _paper(stop=None):
    from cosim.system_files import load_builtin_system
    s = load_builtin_system("paper")
    if stop is not None:
        s.stop_time = float(stop)
    return s


def run_paper(backend="fmi", stop=None, out=None):
    """One paper run; returns (loop wall time [s], steps). The direct backend runs the
    classes and compiled modules the FMUs bundle (``cosim.direct.COMPILED``; sources
    without compiled modules ignore it), so that FMI / direct compares the same arithmetic."""
    import cosim.direct
    from cosim.master import run_system
    cosim.direct.COMPILED = True
    tmp = Path(out or tempfile.mkdtemp(prefix="perf_run_"))
    try:
        kw = {"backend": backend} if backend != "fmi" else {}
        r = run_system(_paper(stop), tmp, figures=False, **kw)
        return r.wall_time_s, r.steps
    finally:
        if out is None:
            shutil.rmtree(tmp, ignore_errors=True)


def _writer(on: bool | None):
    """results.csv written as a run decides (None: cosim.results_writer.use_writer, a writer
    process for long runs when a CPU is idle), or by the loop itself (False); ignored by a
    tree without a writer."""
    if on is None:
        os.environ.pop("COSIM_RESULTS_WRITER", None)
    else:
        os.environ["COSIM_RESULTS_WRITER"] = "1" if on else "0"


def bench_backends(repeats, include_direct=True, stop=10.0):
    walls = {"fmi": [], "direct": [], "fmi_no_writer": [], "fmi_ctypes": []}
    run_paper("fmi", stop=0.5)  # warm-up: FMU build cache, imports
    steps = 0
    try:
        for _ in range(repeats):
            _writer(None)
            w, steps = run_paper("fmi", stop=stop)
            walls["fmi"].append(w)
            if include_direct:
                walls["direct"].append(run_paper("direct", stop=stop)[0])
                # the per-step FMI calls through ctypes (the fallback of cosim/fmi_calls.py; a
                # tree without it ignores the variable)
                os.environ["COSIM_FMI_CALLS"] = "ctypes"
                try:
                    walls["fmi_ctypes"].append(run_paper("fmi", stop=stop)[0])
                finally:
                    os.environ.pop("COSIM_FMI_CALLS", None)
            _writer(False)
            walls["fmi_no_writer"].append(run_paper("fmi", stop=stop)[0])
    finally:
        os.environ.pop("COSIM_RESULTS_WRITER", None)
    med = {k: statistics.median(v) for k, v in walls.items() if v}
    res = {"runs_s": walls, "median_s": med, "simulated_s": float(stop), "steps": steps,
           "rtf_fmi": stop / med["fmi"], "us_per_step_fmi": med["fmi"] / steps * 1e6}
    if include_direct:
        res["rtf_direct"] = stop / med["direct"]
        res["us_per_step_direct"] = med["direct"] / steps * 1e6
        res["fmi_over_direct"] = med["fmi"] / med["direct"]
        res["fmi_ctypes_over_direct"] = med["fmi_ctypes"] / med["direct"]
    try:
        from cosim.fmi_calls import backend
        res["fmi_calls"] = backend()        # 'c' or 'ctypes': how the fmi runs made their calls
    except ImportError:                     # a tree without cosim/fmi_calls.py
        res["fmi_calls"] = "ctypes"
    return res


# ------------------------------------------------------------------ libcosim
LINKS = [("plant.theta", "controller.theta"), ("plant.omega", "controller.omega"),
         ("controller.u", "plant.u"), ("ref.y", "controller.theta_ref"),
         ("ref.dy", "controller.omega_ref"), ("ref.d2y", "controller.alpha_ref"),
         ("load.y", "plant.T_load")]


def _fmus():
    from cosim.build import ensure_fmus
    f = ensure_fmus(["DCMotor", "AFSMC", "SineSignal"])
    return {"plant": f["DCMotor"], "controller": f["AFSMC"], "ref": f["SineSignal"], "load": f["SineSignal"]}


def run_libcosim(fmus, stop, h=1e-3):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(int(round(h * 1e9)))
    idx = {n: ex.add_local_slave(CosimLocalSlave(fmu_path=str(p), instance_name=n)) for n, p in fmus.items()}
    vr = {n: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for n, i in idx.items()}
    for a, b in LINKS:
        (ai, av), (bi, bv) = a.split("."), b.split(".")
        ex.connect_real_variables(idx[ai], vr[ai][av], idx[bi], vr[bi][bv])
    ex.real_initial_value(idx["ref"], vr["ref"]["amplitude"], 0.05)
    ex.real_initial_value(idx["load"], vr["load"]["amplitude"], 10.0)
    n = int(round(stop / h))
    t0 = time.perf_counter()
    ok = ex.simulate_until(int(round(n * h * 1e9)))
    wall = time.perf_counter() - t0
    assert ok, "libcosim run failed"
    steps = int(round(ex.status().current_time / (h * 1e9)))
    del ex
    return wall, steps


def run_ours_signal_fmus(fmus, stop, h=1e-3):
    from cosim.master import run_system
    from cosim.system import system_from_dict
    system = system_from_dict({
        "stop_time": stop, "step": h, "algorithm": "jacobi",
        "instances": {"plant": {"fmu": str(fmus["plant"])}, "controller": {"fmu": str(fmus["controller"])},
                      "ref": {"fmu": str(fmus["ref"]), "parameters": {"amplitude": 0.05}},
                      "load": {"fmu": str(fmus["load"]), "parameters": {"amplitude": 10.0}}},
        "connections": [list(c) for c in LINKS]})
    tmp = Path(tempfile.mkdtemp(prefix="perf_lc_"))
    try:
        r = run_system(system, tmp, figures=False)
        return r.wall_time_s, r.steps
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_libcosim(repeats, stop=10.0):
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return {"skipped": "libcosimpy not importable"}
    fmus = _fmus()
    run_libcosim(fmus, 0.2)
    run_ours_signal_fmus(fmus, 0.2)
    ours, lc, steps = [], [], {}
    for _ in range(repeats):
        w, steps["ours"] = run_ours_signal_fmus(fmus, stop)
        ours.append(w)
        w, steps["libcosim"] = run_libcosim(fmus, stop)
        lc.append(w)
    mo, ml = statistics.median(ours), statistics.median(lc)
    return {"ours_runs_s": ours, "libcosim_runs_s": lc, "ours_median_s": mo, "libcosim_median_s": ml,
            "steps": steps, "ours_over_libcosim": mo / ml,
            "us_per_step_ours": mo / steps["ours"] * 1e6, "us_per_step_libcosim": ml / steps["libcosim"] * 1e6,
            "fmus": 4, "note": "plant + AFSMC + 2 SineSignal FMUs; ours: Jacobi, results.csv recorded (as a run "
                              "records it); "
                              "libcosim: simulate_until, no observer"}


# ------------------------------------------------------------------ plant accuracy
def bench_plant_accuracy(quick=False):
    """Accuracy and cost of every integrator setting; ``quick``: the first 0.2 s of the
    profile and the default internal-step bound only."""
    import numpy as np
    from plant_reference import simulate
    from test_plant_reference import FINE, SEGMENTS
    from fmu_sources.servo.plant_model import INTEGRATORS, PlantParams, make_stepper
    segments = [(0.2, *SEGMENTS[0][1:])] if quick else SEGMENTS
    t0 = time.perf_counter()
    _, th_ref, om_ref = simulate(segments, FINE)
    ref_s = time.perf_counter() - t0
    p = PlantParams()
    rows = []
    for integrator in sorted(INTEGRATORS):
        for ms in ((2.5e-4,) if quick else (2.5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3)):
            for h in (1e-4, 1e-3, 1e-2):
                step = make_stepper(p, ms, integrator)
                x = (0.0, 0.0, 0.0, 0.0)
                th, om = [0.0], [0.0]
                t0 = time.perf_counter()
                for duration, u, tl in segments:
                    for _ in range(int(round(duration / h))):
                        x = step(x, u, tl, h)
                        th.append(x[0])
                        om.append(x[1])
                wall = time.perf_counter() - t0
                s = int(round(h / FINE))
                rows.append({"integrator": integrator, "max_substep": ms, "h": h,
                             "theta_err": float(np.max(np.abs(np.array(th) - th_ref[::s]))),
                             "omega_err": float(np.max(np.abs(np.array(om) - om_ref[::s]))),
                             "us_per_step": wall / (len(th) - 1) * 1e6})
    return {"reference_s": ref_s, "rows": rows,
            "profile": f"tests/test_plant_reference.py SEGMENTS ({sum(d for d, _, _ in segments):g} s)",
            "integrators": {str(k): v for k, v in INTEGRATORS.items()}}


# ------------------------------------------------------------------ memory
CHILD = r"""
import json, sys, tempfile, shutil, resource
sys.path.insert(0, {root!r})
from cosim.master import run_system
from cosim.system_files import load_builtin_system
s = load_builtin_system("paper"); s.stop_time = {stop!r}
d = tempfile.mkdtemp(prefix="perf_mem_")
r = run_system(s, d, figures=False)
hwm = 0
for line in open("/proc/self/status"):
    if line.startswith("VmHWM:"):
        hwm = int(line.split()[1])
import os
size = os.path.getsize(d + "/results.csv")
shutil.rmtree(d, ignore_errors=True)
print(json.dumps({{"stop": {stop!r}, "wall_time_s": r.wall_time_s, "steps": r.steps, "vmhwm_kib": hwm,
                  "ru_maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "csv_bytes": size}}))
"""


def bench_memory(long_stop, base=10.0):
    """Peak memory of a ``long_stop`` s run against a ``base`` s run (10 s; shorter in --quick)."""
    out = {}
    for stop in (float(base), float(long_stop)):
        t0 = time.perf_counter()
        cp = subprocess.run([sys.executable, "-c", CHILD.format(root=str(ROOT), stop=stop)],
                            capture_output=True, text=True, cwd=str(ROOT))
        if cp.returncode != 0:
            raise RuntimeError(cp.stderr[-2000:])
        res = json.loads(cp.stdout.strip().splitlines()[-1])
        res["process_s"] = time.perf_counter() - t0
        out[f"{stop:g}"] = res
    a, b = out[f"{float(base):g}"], out[f"{float(long_stop):g}"]
    out["ratio_long_over_10s"] = b["vmhwm_kib"] / a["vmhwm_kib"]
    return out


# ------------------------------------------------------------------ profile + micro
def bench_profile(top=18, stop=3.0):
    pr = cProfile.Profile()
    pr.enable()
    run_paper("fmi", stop=stop)
    pr.disable()
    st = pstats.Stats(pr)
    total = st.total_tt
    rows = []
    for (fn, line, name), (cc, nc, tt, ct, _) in sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]:
        short = fn
        for marker in ("/site-packages/", "/work/main/", "/resources/"):
            if marker in fn:
                short = fn.split(marker, 1)[1]
        rows.append({"function": f"{short}:{line}({name})", "calls": nc, "own_s": tt, "cum_s": ct,
                     "own_share": tt / total})
    return {"scenario": f"paper, {stop:g} s, FMI backend, under cProfile", "total_s": total, "rows": rows}


def bench_micro(n=20000):
    """Costs of single operations (us), each the mean over ``n`` calls."""
    from cosim.fmu_loader import FmuInstance, ModelInfo
    from fmu_sources.servo.control_laws import afsmc_advance, afsmc_evaluate, afsmc_initial_state
    from fmu_sources.servo.controller_parameters import AFSMC_PARAMETERS, afsmc_config, defaults_of
    from fmu_sources.servo import plant_model as pm
    res = {}
    p = pm.PlantParams()
    x = (0.01, 0.2, 1.0, 0.001)
    stepper = getattr(pm, "make_stepper", None)
    if stepper is not None:
        st = stepper(p, 2.5e-4, 1)
        res["plant_step_1ms_default_us"] = timeit.timeit(lambda: st(x, 3.0, 1.0, 1e-3), number=n) / n * 1e6
    res["plant_advance_1ms_rk4_25us_substep_us"] = timeit.timeit(
        lambda: pm.advance(x, 3.0, 1.0, 1e-3, p, 2.5e-5), number=min(n, 2000)) / min(n, 2000) * 1e6
    cfg = afsmc_config(defaults_of(AFSMC_PARAMETERS))
    state = afsmc_initial_state(cfg)
    res["afsmc_evaluate_us"] = timeit.timeit(
        lambda: afsmc_evaluate(cfg, state, 0.01, 0.1, 0.2, 0.011, 0.12), number=n) / n * 1e6
    smp = afsmc_evaluate(cfg, state, 0.01, 0.1, 0.2, 0.011, 0.12)
    res["afsmc_advance_us"] = timeit.timeit(lambda: afsmc_advance(cfg, state, smp, 1e-3), number=n) / n * 1e6
    # one FMI call through fmpy + pythonfmu on the plant FMU (after initialisation)
    fmus = _fmus()
    info = ModelInfo.read(fmus["plant"])
    inst = FmuInstance("plant", info)
    try:
        inst.instantiate(0.0, 10.0)
        inst.enter_initialization()
        inst.exit_initialization()
        inst.get_outputs()
        sl = inst.slave
        vr1 = [info.variables["theta"].vr]
        res["fmpy_getReal_1_value_us"] = timeit.timeit(lambda: sl.getReal(vr1), number=n) / n * 1e6
        import ctypes
        arr = (ctypes.c_uint * 1)(*vr1)
        buf = (ctypes.c_double * 1)()
        raw = sl.dll.fmi2GetReal if hasattr(sl, "dll") else None
        if raw is not None:
            comp = sl.component
            res["raw_ctypes_fmi2GetReal_1_value_us"] = timeit.timeit(lambda: raw(comp, arr, 1, buf),
                                                                    number=n) / n * 1e6
        res["master_get_outputs_4_values_us"] = timeit.timeit(inst.get_outputs, number=n) / n * 1e6
        try:                                # the same through ctypes (a tree without cosim/fmi_calls.py: skipped)
            from cosim import fmi_calls
            fast = inst._calls
            inst._use_calls(fmi_calls.CtypesCalls(sl.dll, sl.component, inst.in_vr, inst.out_vr))
            res["master_get_outputs_4_values_ctypes_us"] = timeit.timeit(inst.get_outputs, number=n) / n * 1e6
            inst._use_calls(fast)
        except (ImportError, AttributeError):
            pass
        u = [1.0, 0.5]
        res["master_set_inputs_2_values_us"] = timeit.timeit(lambda: inst.set_inputs(u), number=n) / n * 1e6
        steps = iter(range(10 ** 9))   # a step starts where the previous one ended (the FMU refuses others)
        res["master_do_step_1ms_us"] = timeit.timeit(lambda: inst.do_step(next(steps) * 1e-3, 1e-3),
                                                     number=min(n, 5000)) / min(n, 5000) * 1e6
    finally:
        inst.close()
    res["python_call_overhead_us"] = timeit.timeit(lambda: None, number=n) / n * 1e6
    return res


# ------------------------------------------------------------------ before (HEAD)
BEFORE_CHILD = r"""
import json, sys
sys.path.insert(0, {src!r}); sys.path.insert(1, {bench!r})
import run_benchmarks as rb
out = {{"backends": rb.bench_backends({repeats}), "micro": rb.bench_micro(),
        "budget": rb.budget.bench_budget({repeats})}}
if {callgrind!r}:
    out["budget_instructions"] = rb.budget.bench_budget_instructions()
print("JSON" + json.dumps(out))
"""


INTERLEAVED_CHILD = r"""
import json, sys
sys.path.insert(0, {src!r}); sys.path.insert(1, {bench!r})
import run_benchmarks as rb
print("JSON" + json.dumps({{"backends": rb.bench_backends(1), "budget": rb.budget.bench_budget(1)}}))
"""


def _merge_rounds(rounds: list) -> dict:
    """One side's backends and budget from its interleaved rounds (medians over all runs)."""
    walls = {k: [w for r in rounds for w in r["backends"]["runs_s"].get(k, [])]
             for k in ("fmi", "direct", "fmi_no_writer", "fmi_ctypes")}
    walls = {k: v for k, v in walls.items() if v}
    stop, steps = rounds[0]["backends"]["simulated_s"], rounds[0]["backends"]["steps"]
    med = {k: statistics.median(v) for k, v in walls.items()}
    backends = {"runs_s": walls, "median_s": med, "simulated_s": stop, "steps": steps,
                "rtf_fmi": stop / med["fmi"], "us_per_step_fmi": med["fmi"] / steps * 1e6,
                "rtf_direct": stop / med["direct"], "us_per_step_direct": med["direct"] / steps * 1e6,
                "fmi_over_direct": med["fmi"] / med["direct"]}
    if "fmi_ctypes" in med:
        backends["fmi_ctypes_over_direct"] = med["fmi_ctypes"] / med["direct"]
    b0 = rounds[0]["budget"]
    runs = {k: [v for r in rounds for v in r["budget"]["runs_s"][k]] for k in b0["runs_s"]}
    per = {k: [v for r in rounds for v in r["budget"].get("physics_per_model_runs_s", {}).get(k, [])]
           for k in b0["order"]}
    if not all(per.values()):       # a "before" budget.py that does not report them: per-round medians
        per = {k: [r["budget"]["physics_per_model_us"][k] * b0["steps"] / 1e6 for r in rounds] for k in b0["order"]}
    return {"backends": backends, "budget": budget.summarize(runs, per, b0["steps"], len(rounds), b0["order"])}


def bench_interleaved(repeats, rev):
    """Backends and budget of this tree and of commit ``rev``, in alternating subprocesses
    (after, before, after, before...: ``repeats`` rounds of one run of every part each), so
    that both sides see the same load; each side with its own FMU cache (the before side's
    FMUs built by its own sources)."""
    src = Path(tempfile.mkdtemp(prefix="perf_before_src_"))
    fmu_dir = Path(tempfile.mkdtemp(prefix="perf_before_fmus_"))
    try:
        archive = subprocess.run(["git", "archive", rev], cwd=str(ROOT), capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
        commit = subprocess.run(["git", "rev-parse", rev], cwd=str(ROOT), capture_output=True,
                                text=True).stdout.strip()
        from cosim.build import default_fmu_dir
        sides = {"after": (ROOT, default_fmu_dir()), "before": (src, fmu_dir)}
        rounds = {"after": [], "before": []}
        for _ in range(repeats):
            for name, (tree, fmus) in sides.items():
                env = {**os.environ, "COSIM_FMU_DIR": str(fmus), "PYTHONPATH": str(tree)}
                cp = subprocess.run([sys.executable, "-c", INTERLEAVED_CHILD.format(src=str(tree), bench=str(HERE))],
                                    capture_output=True, text=True, cwd=str(tree), env=env)
                if cp.returncode != 0:
                    return {"error": f"{name}: {cp.stderr[-3000:]}"}
                line = [ln for ln in cp.stdout.splitlines() if ln.startswith("JSON")][-1]
                rounds[name].append(json.loads(line[4:]))
        return {"commit": commit, "rounds": repeats,
                **{name: _merge_rounds(r) for name, r in rounds.items()}}
    finally:
        shutil.rmtree(src, ignore_errors=True)
        shutil.rmtree(fmu_dir, ignore_errors=True)


def bench_before(repeats, rev="HEAD", callgrind=True):
    src = Path(tempfile.mkdtemp(prefix="perf_before_src_"))
    fmu_dir = Path(tempfile.mkdtemp(prefix="perf_before_fmus_"))
    try:
        archive = subprocess.run(["git", "archive", rev], cwd=str(ROOT), capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
        commit = subprocess.run(["git", "rev-parse", rev], cwd=str(ROOT), capture_output=True,
                                text=True).stdout.strip()
        env = {**os.environ, "COSIM_FMU_DIR": str(fmu_dir), "PYTHONPATH": str(src)}
        cp = subprocess.run([sys.executable, "-c", BEFORE_CHILD.format(src=str(src), bench=str(HERE),
                                                                       repeats=repeats, callgrind=callgrind)],
                            capture_output=True, text=True, cwd=str(src), env=env)
        if cp.returncode != 0:
            return {"error": cp.stderr[-3000:]}
        line = [ln for ln in cp.stdout.splitlines() if ln.startswith("JSON")][-1]
        return {"commit": commit, **json.loads(line[4:])}
    finally:
        shutil.rmtree(src, ignore_errors=True)
        shutil.rmtree(fmu_dir, ignore_errors=True)


# ------------------------------------------------------------------ report
TARGETS = {"rtf": 50.0, "fmi_over_direct": 1.3, "ours_over_libcosim": 0.3, "plant_theta_err": 1e-6,
           "memory_ratio": 1.1, "outside_over_physics": 1.0}


def _ok(flag):
    return "met" if flag else "**not met**"


def issue21_section(d):
    """The targets of issue 21 (compiled arithmetic), after against the "before" commit."""
    bef = d.get("before") or {}
    b, bud = d["backends"], d.get("budget") or {}
    lc = d.get("libcosim", {})
    L = ["## Targets of issue 21 (compiled models' arithmetic)", "",
         "After: the FMUs ship compiled twins of their per-step modules (docs/results.md, Performance); "
         "the direct backend runs the same bundled classes and compiled modules in-process, so FMI / direct "
         "and ours / libcosim compare the same arithmetic on both sides.", "",
         "| measure | target | before | after | |", "| --- | --- | --- | --- | --- |"]
    if "backends" in bef:
        bb = bef["backends"]
        ratio = b["median_s"]["fmi"] / bb["median_s"]["fmi"]
        L.append(f"| loop wall time, paper, FMI backend, recording on [s] | after <= before / 2.5 (ratio <= 0.4) | "
                 f"{bb['median_s']['fmi']:.3f} | {b['median_s']['fmi']:.3f} (ratio {ratio:.2f}) | {_ok(ratio <= 0.4)} |")
        if "fmi_no_writer" in b["median_s"] and "fmi_no_writer" in bb["median_s"]:
            r2 = b["median_s"]["fmi_no_writer"] / bb["median_s"]["fmi_no_writer"]
            L.append(f"| the same, results.csv formatted by the loop itself (`COSIM_RESULTS_WRITER=0`: a machine "
                     f"without an idle core) | | {bb['median_s']['fmi_no_writer']:.3f} | "
                     f"{b['median_s']['fmi_no_writer']:.3f} (ratio {r2:.2f}) | {_ok(r2 <= 0.4)} |")
    if bud:
        phys = bud["budget_us_per_step"]["physics"]
        bp = (bef.get("budget") or {}).get("budget_us_per_step", {}).get("physics")
        L.append(f"| physics (models' arithmetic) in the budget [us/step, CPU] | <= 5 | "
                 f"{bp:.1f} | {phys:.1f} | {_ok(phys <= 5.0)} |" if bp is not None else
                 f"| physics (models' arithmetic) in the budget [us/step, CPU] | <= 5 | | {phys:.1f} | {_ok(phys <= 5.0)} |")
    L.append(f"| real-time factor, FMI backend (goal) | >= 50 | "
             f"{bef['backends']['rtf_fmi']:.1f} | {b['rtf_fmi']:.1f} | {_ok(b['rtf_fmi'] >= 50)} |"
             if "backends" in bef else f"| real-time factor (goal) | >= 50 | | {b['rtf_fmi']:.1f} | {_ok(b['rtf_fmi'] >= 50)} |")
    L.append(f"| FMI / direct (both compiled) | <= 1.5 | {bef.get('backends', {}).get('fmi_over_direct', float('nan')):.2f} | "
             f"{b['fmi_over_direct']:.2f} | {_ok(b['fmi_over_direct'] <= 1.5)} |")
    if "ours_over_libcosim" in lc:
        L.append(f"| our master / libcosim (the same compiled FMUs) | <= 0.4 | | {lc['ours_over_libcosim']:.2f} | "
                 f"{_ok(lc['ours_over_libcosim'] <= 0.4)} |")
    L += ["", "Whole-process times of `cosim run`: [below](#targets-of-issue-33-cosim-run-and-recording) "
          "(benchmarks/process_times.py).", ""]
    return L


def issue33_section(d):
    """Items 3 and 4 of issue 33: ``cosim run`` with figures, its loop beside the figure worker,
    and the recording's cost in either format (benchmarks/process_times.py and
    benchmarks/recording.py, read from their JSON records)."""
    out = d.get("_out", RESULTS)
    L = ["## Targets of issue 33: `cosim run` and recording", ""]
    pt_file, rec_file = out / "process_times.json", out / "recording.json"
    pt = json.loads(pt_file.read_text()) if pt_file.exists() else None
    rec = json.loads(rec_file.read_text()) if rec_file.exists() else None
    rows = []
    b = d.get("backends", {})
    if "rtf_fmi" in b:
        rows.append(f"| real-time factor, paper scenario, FMI backend, results.csv recorded (item 1) | >= 100 "
                    f"(<= 10 us/step) | {b['rtf_fmi']:.1f} ({b['us_per_step_fmi']:.1f} us/step) | "
                    f"{_ok(b['rtf_fmi'] >= 100)} |")
    if pt is not None and "figures" in pt.get("loop_wall_s", {}).get("after", {}):
        a = pt["cosim_run"]["after"]
        lw = pt["loop_wall_s"]["after"]
        whole = a["figures"]["wall_s"]
        rows.append(f"| `cosim run` (with figures) whole process [s] | <= 1.0 | {whole:.2f} | {_ok(whole <= 1.0)} |")
        for v, label in (("figures", "as the load decides"), ("figures_worker", "a figure worker forced")):
            if v in lw:
                r = lw[v]["median"] / lw["no_figures"]["median"]
                rows.append(f"| its loop / the loop of `--no-figures` ({label}) | <= 1.10 | {r:.2f} | {_ok(r <= 1.10)} |")
    if rec is not None:
        us = rec["per_row"]["us_per_row"]
        rows.append(f"| recording a row, `results.npz` (`--results npz`) [us, CPU] | | {us['npz']:.2f} | |")
        rows.append(f"| recording a row, `results.csv` formatted by the loop [us, CPU] | | {us['csv']:.2f} | |")
    if rows:
        L += ["| measure | target | measured | |", "| --- | --- | --- | --- |"] + rows + [""]
    if pt is not None:
        import process_times
        L += ["Whole-process times (benchmarks/process_times.py; FMUs built, figures drawn as `cosim run` "
              "draws them):", ""] + process_times.markdown(pt).splitlines()[2:] + [""]
    else:
        L += ["Whole-process times of `cosim run`: benchmarks/process_times.py (not run).", ""]
    if rec is not None:
        import recording
        L += ["Recording, results.csv against results.npz (benchmarks/recording.py):", ""]
        body = recording.markdown(rec).splitlines()[2:]
        L += [("#" + line if line.startswith("## ") else line) for line in body] + [""]
    else:
        L += ["Recording in either format: benchmarks/recording.py (not run).", ""]
    return L


def markdown(d):
    L = ["# Performance (issues 6, 21 and 33)", "",
         f"Generated by `python benchmarks/run_benchmarks.py` (10 to 30 minutes with the callgrind counts) on {d['machine']['date']} "
         f"({d['machine']['cpus']} CPUs, Python {d['machine']['python']}, {d['machine']['platform']}); "
         "do not edit.", ""]
    load = [d["machine"][k][0] for k in ("load_average_start", "load_average_end") if k in d["machine"]]
    if load:
        L += [f"Load average (1 min) of the machine at the start and the end of the run: "
              f"{', '.join(f'{v:.1f}' for v in load)} on {d['machine']['cpus']} CPUs. Wall times, real-time "
              "factors and wall-time ratios measured under such a load include waiting for a core; the budget "
              "below (CPU time, and instructions counted by callgrind) does not.", ""]
    L += issue21_section(d)
    L += issue33_section(d)
    b = d["backends"]
    lc = d.get("libcosim", {})
    acc = d["plant_accuracy"]
    default = [r for r in acc["rows"] if r["integrator"] == 1 and r["max_substep"] == 2.5e-4]
    th_default = max(r["theta_err"] for r in default)
    mem = d.get("memory")
    L += ["## Targets of issue 6", "", "| measure | target | measured | |", "| --- | --- | --- | --- |",
          f"| real-time factor, paper scenario, FMI backend, recording on | >= 50 | {b['rtf_fmi']:.1f} "
          f"({b['us_per_step_fmi']:.0f} us/step) | {_ok(b['rtf_fmi'] >= 50)} |",
          f"| FMI / direct wall time | <= 1.3 | {b['fmi_over_direct']:.2f} | {_ok(b['fmi_over_direct'] <= 1.3)} |"]
    if "ours_over_libcosim" in lc:
        L.append(f"| our master / libcosim | <= 0.3 | {lc['ours_over_libcosim']:.2f} | "
                 f"{_ok(lc['ours_over_libcosim'] <= 0.3)} |")
    bud = d.get("budget")
    if bud:
        r = bud["outside_physics_over_physics"]
        ins = d.get("budget_instructions", {})
        fn = ins.get("fmi_run_by_function", {})
        if "outside_arithmetic_over_arithmetic" in fn:
            ri = fn["outside_arithmetic_over_arithmetic"]
            L.append(f"| loop outside the models' arithmetic / the arithmetic (the FMI run's instructions by "
                     f"function, [below](#budget)) | <= 1 | {ri:.2f} | {_ok(ri <= 1.0)} |")
        elif "outside_physics_over_physics" in ins:
            ri = ins["outside_physics_over_physics"]
            verdict = ("met" if ri <= 1.0 and r <= 1.0 else
                       "met in instructions, **not met** in CPU time" if ri <= 1.0 else "**not met**")
            L.append(f"| loop outside the models' arithmetic / the arithmetic (budget) | <= 1 | "
                     f"{ri:.2f} in instructions, {r:.2f} in CPU time | {verdict} |")
        else:
            L.append(f"| loop outside the models' arithmetic / the arithmetic (budget) | <= 1 | "
                     f"{r:.2f} (CPU time) | {_ok(r <= 1.0)} |")
    L.append(f"| plant position error, defaults, 0.1/1/10 ms, 10 s | <= 1e-6 rad | {th_default:.2e} rad | "
             f"{_ok(th_default <= 1e-6)} |")
    if mem:
        L.append(f"| peak memory {d['long_stop']:g} s / 10 s | <= 1.1 | {mem['ratio_long_over_10s']:.3f} | "
                 f"{_ok(mem['ratio_long_over_10s'] <= 1.1)} |")
    L.append("")
    bef = d.get("before")
    if bef and "backends" in bef:
        bb, bm, m = bef["backends"], bef.get("micro"), d["micro"]
        how = ("in alternating subprocesses with this tree (after, before, after, ...: "
               f"{d['interleaved']['rounds']} rounds), each side with its own FMU cache, so both see the same load"
               if bef.get("interleaved") else
               "in a subprocess with its own FMU cache, after the runs of the working tree (After); wall times of "
               "separate moments, so on a shared machine the budget's CPU times and instruction counts are the "
               "fairer comparison")
        L += ["## Before and after", "", f"Before: the sources of commit {bef['commit'][:10]} (git archive), "
              f"measured by this script {how}. The models may differ between the two commits too "
              "(a redesigned control law), so the controller rows and the budget's physics row may compare "
              "different arithmetic; the other parts compare the same calls.", "",
              "| measure | before | after |", "| --- | --- | --- |",
              f"| paper scenario loop, FMI backend [s] (median) | {bb['median_s']['fmi']:.3f} | {b['median_s']['fmi']:.3f} |",
              f"| real-time factor | {bb['rtf_fmi']:.2f} | {b['rtf_fmi']:.2f} |",
              f"| us per macro step | {bb['us_per_step_fmi']:.1f} | {b['us_per_step_fmi']:.1f} |",
              f"| FMI / direct | {bb.get('fmi_over_direct', float('nan')):.2f} | {b['fmi_over_direct']:.2f} |"]
        if bm:
            L += [f"| plant step of 1 ms, Python [us] | {bm['plant_advance_1ms_rk4_25us_substep_us']:.1f} "
                  f"(RK4, 25 us substeps) | {m.get('plant_step_1ms_default_us', float('nan')):.1f} (defaults) |",
                  f"| afsmc_evaluate [us] | {bm['afsmc_evaluate_us']:.1f} | {m['afsmc_evaluate_us']:.1f} |",
                  f"| afsmc_advance [us] | {bm['afsmc_advance_us']:.1f} | {m['afsmc_advance_us']:.1f} |",
                  f"| master get_outputs (4 values) [us] | {bm['master_get_outputs_4_values_us']:.2f} | "
                  f"{m['master_get_outputs_4_values_us']:.2f} |",
                  f"| master set_inputs (2 values) [us] | {bm['master_set_inputs_2_values_us']:.2f} | "
                  f"{m['master_set_inputs_2_values_us']:.2f} |"]
        L.append("")
    elif bef:
        L += ["## Before", "", "could not be measured: " + bef.get("error", "?")[:500], ""]
    L += budget_section(d)
    L += ["## Paper scenario: FMI and direct backends", "",
          f"{b['simulated_s']:g} s at 1 ms ({b['steps']} steps), results.csv recorded, figures off; {len(b['runs_s']['fmi'])} interleaved runs "
          "each in one process; loop wall time (metrics.json wall_time_s); results.csv written as a run writes it "
          "(cosim.results_writer.use_writer decides: a writer process on an idle core for runs of 1 000 000 "
          "values or more, so for this one the loop's own process, through cosim/row_format.c), and in "
          "`fmi_no_writer` by the loop's own process whatever the run's length; `fmi_ctypes`: the FMI backend with its per-step calls through ctypes "
          "(`COSIM_FMI_CALLS=ctypes`, the fallback where cosim/fmi_calls.c cannot be built).", "",
          "| backend | median [s] | runs [s] | real-time factor | us/step |", "| --- | --- | --- | --- | --- |"]
    for k in [k for k in ("fmi", "direct", "fmi_no_writer", "fmi_ctypes") if k in b["median_s"]]:
        L.append(f"| {k} | {b['median_s'][k]:.3f} | {', '.join(f'{v:.3f}' for v in b['runs_s'][k])} | "
                 f"{b['simulated_s'] / b['median_s'][k]:.1f} | {b['median_s'][k] / b['steps'] * 1e6:.1f} |")
    L += ["", f"FMI / direct = {b['fmi_over_direct']:.3f}: the FMI layer (the calls, made from C by cosim/fmi_calls.c, "
          "and the FMUs' shim, whose per-step calls run the compiled models from C) costs "
          f"{(b['median_s']['fmi'] - b['median_s']['direct']) / b['steps'] * 1e6:.1f} us per macro "
          "step here against the direct backend's Python slave calls (negative: the FMI backend is the faster).", ""]
    if "ours_over_libcosim" in lc:
        L += ["## Our master against libcosim", "", lc["note"] + f"; {len(lc['ours_runs_s'])} interleaved runs.", "",
              "| master | median [s] | runs [s] | steps | us/step |", "| --- | --- | --- | --- | --- |",
              f"| ours (fmpy) | {lc['ours_median_s']:.3f} | {', '.join(f'{v:.3f}' for v in lc['ours_runs_s'])} | "
              f"{lc['steps']['ours']} | {lc['us_per_step_ours']:.1f} |",
              f"| libcosim | {lc['libcosim_median_s']:.3f} | {', '.join(f'{v:.3f}' for v in lc['libcosim_runs_s'])} | "
              f"{lc['steps']['libcosim']} | {lc['us_per_step_libcosim']:.1f} |", "",
              f"ours / libcosim = {lc['ours_over_libcosim']:.3f}.", ""]
    elif lc:
        L += ["## Our master against libcosim", "", f"skipped: {lc.get('skipped')}", ""]
    L += ["## Plant accuracy against cost", "",
          f"Profile: {acc['profile']}; reference: Radau rtol 1e-10 at 0.1 ms ({acc['reference_s']:.1f} s to compute). "
          "Error = max over the communication points; cost = wall time per communication step of the plant's "
          "stepper alone (in-process, no FMI). Integrators: " +
          "; ".join(f"{k} = {v}" for k, v in acc["integrators"].items()) +
          ". Defaults: integrator 1, max_substep 2.5e-4 s.", "",
          "| integrator | max_substep [s] | h [ms] | theta error [rad] | omega error [rad/s] | us per step |",
          "| --- | --- | --- | --- | --- | --- |"]
    for r in acc["rows"]:
        mark = " (default)" if r["integrator"] == 1 and r["max_substep"] == 2.5e-4 else ""
        L.append(f"| {r['integrator']}{mark} | {r['max_substep']:g} | {r['h'] * 1e3:g} | {r['theta_err']:.2e} | "
                 f"{r['omega_err']:.2e} | {r['us_per_step']:.1f} |")
    L.append("")
    if mem:
        L += ["## Memory", "", "Paper scenario, FMI backend, fresh subprocess per run, results.csv streamed; "
              "VmHWM read right after the run.", "",
              "| stop time [s] | steps | loop [s] | VmHWM [MiB] | results.csv [MB] |", "| --- | --- | --- | --- | --- |"]
        for k, v in mem.items():
            if isinstance(v, dict):
                L.append(f"| {v['stop']:g} | {v['steps']} | {v['wall_time_s']:.1f} | {v['vmhwm_kib'] / 1024:.1f} | "
                         f"{v['csv_bytes'] / 1e6:.1f} |")
        L += ["", f"ratio = {mem['ratio_long_over_10s']:.3f}.", ""]
    m = d["micro"]
    L += ["## Where the time goes", "", "Single operations (us, timeit, this process):", "",
          "| operation | us |", "| --- | --- |"]
    for k, v in m.items():
        L.append(f"| {k} | {v:.2f} |")
    pr = d["profile"]
    L += ["", f"cProfile, {pr['scenario']} (total {pr['total_s']:.2f} s under the profiler), top functions by own time:",
          "", "| function | calls | own [s] | cumulative [s] | own share |", "| --- | --- | --- | --- | --- |"]
    for r in pr["rows"]:
        L.append(f"| `{r['function']}` | {r['calls']} | {r['own_s']:.3f} | {r['cum_s']:.3f} | {100 * r['own_share']:.1f} % |")
    L += ["", "## What limits each target", ""]
    L += limits_text(d)
    return "\n".join(L) + "\n"


def budget_section(d):
    """The per-step budget, after (and before if measured), in CPU time and instructions."""
    bud = d.get("budget")
    if not bud:
        return []
    bef = d.get("before") or {}
    label = f"before ({bef['commit'][:7]})" if bef.get("commit") else "before"
    L = ["## Budget", "",
         f"Where a macro step of the paper scenario goes (FMI backend, recording on, {bud['steps']} steps of "
         "1 ms), in us of "
         f"CPU time per step, median of {bud['repeats']} interleaved runs of each part (benchmarks/budget.py: "
         "the parts are differences of the FMI run, the direct run with and without recording, and replays "
         "of the recorded inputs through the slaves' calls and through the models' arithmetic alone; they "
         "sum to the FMI loop by construction). CPU time, not wall time, so that waiting for a core on a "
         "shared machine does not count.", ""]
    L += budget.budget_markdown(bud, bef.get("budget"), label)
    parts = list(bud["budget_us_per_step"].values()) + list((bef.get("budget") or {}).get("budget_us_per_step", {}).values())
    if any(v < 0 for v in parts):
        load = [d["machine"][k][0] for k in ("load_average_start", "load_average_end") if k in d["machine"]]
        L += ["", f"A negative part means the split is not stable at this machine's load (load average "
              f"{', '.join(f'{v:.1f}' for v in load)} on {d['machine']['cpus']} CPUs: other jobs share the cores, and "
              "CPU time itself grows when they do): each part is a difference of two medians of a few runs. The "
              "physics row (replays of the arithmetic alone) and the sums are the robust numbers; the "
              "in-process budget of the same run (perf.json, budget_in_process) and callgrind's instruction "
              "counts (without --skip-callgrind) split the rest more reliably."]
    per = bud.get("physics_per_model_us", {})
    if per:
        L += ["", "The arithmetic per model (each replayed alone): "
              + ", ".join(f"{k} {v:.1f} us" for k, v in per.items()) + "."]
    ins, ins_b = d.get("budget_instructions", {}), bef.get("budget_instructions", {})
    if "budget_instructions_per_step" in ins:
        L += ["", "The same budget in instructions per step (thousands), counted by `valgrind --tool=callgrind` in the main thread "
              f"(difference of {ins['long_s']:g} s and {ins['short_s']:g} s runs; deterministic, "
              "independent of the machine's load):", ""]
        have_b = "budget_instructions_per_step" in ins_b
        L += ["| part | " + (f"{label} | " if have_b else "") + "after |",
              "| --- | " + ("--- | " if have_b else "") + "--- |"]
        for key, text in budget.rows_of(ins["budget_instructions_per_step"]):
            before = ins_b["budget_instructions_per_step"].get(key) if have_b else None
            b = ("-" if before is None else f"{before / 1e3:.0f}") + " | " if have_b else ""
            L.append(f"| {text} | {b}{ins['budget_instructions_per_step'][key] / 1e3:.0f} |")
        b = f"**{ins_b['loop_instructions_per_step'] / 1e3:.0f}** | " if have_b else ""
        L.append(f"| **loop (sum)** | {b}**{ins['loop_instructions_per_step'] / 1e3:.0f}** |")
        b = f"{ins_b['outside_physics_over_physics']:.2f} | " if have_b else ""
        L.append(f"| outside the arithmetic / arithmetic | {b}{ins['outside_physics_over_physics']:.2f} |")
        fmi_k = ins["budget_instructions_per_step"]["fmi"] / 1e3
        L += ["", "The FMI layer is the FMI run minus the direct run, so it is what the FMI backend costs beyond "
              f"the in-process one: {fmi_k:.0f} k instructions per step for seven calls (per instance one "
              "fmi2SetReal, fmi2DoStep and fmi2GetReal, and the plant's fmi2GetReal before its step for its "
              "output with direct feedthrough), about "
              f"{fmi_k / 7:.1f} k per call: the call itself (made from C, cosim/fmi_calls.c, where the "
              "extension could be built; else through ctypes) and the FMUs' C shim, whose per-step path "
              "(cosim/shim/fast_path.h) runs the compiled models on C arrays without the slaves' Python layer; "
              "against the direct backend, which calls those Python methods, it is negative: what that path saves. "
              "The recording row is the formatting in the loop's own process (cosim/row_format.c where it "
              "could be compiled; the budget's runs do not use the results writer)."]
        fn = ins.get("fmi_run_by_function", {})
        if "parts_per_step" in fn:
            import budget as budget_module
            total = fn["total_per_step"]
            L += ["", "The FMI run itself, by function (callgrind's inclusive counts of the main thread, "
                  f"difference of {fn['short_s']:g} s and {fn['long_s']:g} s runs): the arithmetic as the run "
                  "executes it, called from C by the FMUs' per-step path (the replays above call it from "
                  "Python, which costs more than the arithmetic itself), and what surrounds it. Thousands of "
                  "instructions per step:", "", "| part | instructions [k/step] | share |", "| --- | --- | --- |"]
            texts = {k: t for k, _, t in budget_module.FUNCTION_PARTS}
            texts["rest"] = ("the rest of the run: Python between blocks of steps (the recorder's commits, "
                             "progress, the block of source values)")
            for k, v in fn["parts_per_step"].items():
                L.append(f"| {texts.get(k, k)} | {v / 1e3:.1f} | {v / total:.0%} |")
            L.append(f"| **loop (sum)** | **{total / 1e3:.1f}** | |")
            L += ["", f"Outside the arithmetic / the arithmetic: {fn['outside_arithmetic_over_arithmetic']:.2f}."]
        elif fn:
            L += ["", f"The FMI run by function: {fn.get('skipped') or fn.get('error', '')[:300]}"]
    elif ins:
        L += ["", f"Instruction counts: {ins.get('skipped') or ins.get('error', '')[:300]}"]
    return L + [""]


def limits_text(d):
    """What limits each target, from the measurements (a line per target, met or not)."""
    b, m = d["backends"], d["micro"]
    per_step = b["us_per_step_fmi"]
    direct = b["us_per_step_direct"]
    models = (m.get("plant_step_1ms_default_us", float("nan")) + m["afsmc_evaluate_us"] + m["afsmc_advance_us"])
    L = []
    bud = d.get("budget")
    if b["rtf_fmi"] >= 50:
        L.append(f"* Real-time factor {b['rtf_fmi']:.1f}: met.")
    elif bud:
        bb = bud["budget_us_per_step"]
        phys = bb["physics"]
        per = bud.get("physics_per_model_us", {})
        ins = d.get("budget_instructions", {}).get("budget_instructions_per_step")
        ins_text = ""
        if ins:
            total = d["budget_instructions"]["loop_instructions_per_step"]
            ins_text = (f" In instructions (callgrind, independent of the load): {total / 1e3:.0f} k per step, of "
                        f"which the arithmetic {ins['physics'] / 1e3:.0f} k, the FMI layer {ins['fmi'] / 1e3:.0f} k "
                        f"(seven calls per step), recording "
                        f"{ins['recording'] / 1e3:.0f} k (17 values per row formatted with '%.17g'), master "
                        f"{ins['master'] / 1e3:.0f} k, slave layer {ins['slave'] / 1e3:.0f} k.")
        L.append(
            f"* Real-time factor 50 needs <= 20 us per macro step for everything. Measured: {per_step:.1f} us "
            f"wall with the FMI backend ({direct:.1f} us direct), on a machine shared with other jobs (wall "
            f"times then include waiting for a core). The budget (CPU time, {bud['loop_us_per_step']:.1f} us per "
            f"step in that run) shows what stops it: the models' arithmetic, compiled (the FMUs' Cython twins "
            f"of their per-step modules), is {phys:.1f} us "
            f"({', '.join(f'{k} {v:.1f} us' for k, v in per.items())}); everything around it adds "
            f"{bud['loop_us_per_step'] - phys:.1f} us (slave layer "
            f"{bb['slave']:.1f}, FMI layer {bb['fmi']:.1f}, master {bb['master']:.1f}, recording "
            f"{bb['recording']:.1f} us, formatted in this process: the budget's runs do not use the results "
            f"writer).{ins_text}")
    else:
        L.append(f"* Real-time factor {b['rtf_fmi']:.1f}: not met ({per_step:.1f} us per step; "
                 f"direct {direct:.1f} us; models' arithmetic {models:.1f} us).")
    ctypes_text = ""
    if "fmi_ctypes_over_direct" in b:
        ctypes_text = (f" With the same calls through ctypes (COSIM_FMI_CALLS=ctypes, the fallback where the "
                       f"extension cannot be built), interleaved in the same run: {b['fmi_ctypes_over_direct']:.2f}.")
    calls_text = ("the per-step calls (fmi2SetReal, fmi2GetReal, fmi2DoStep) are made from C (cosim/fmi_calls.c: "
                  "the library's function pointers called with prebuilt value-reference arrays; the master's get of "
                  f"the plant's 4 outputs {m['master_get_outputs_4_values_us']:.1f} us, through ctypes "
                  f"{m.get('master_get_outputs_4_values_ctypes_us', float('nan')):.1f} us; one fmpy getReal of one value "
                  f"{m['fmpy_getReal_1_value_us']:.1f} us)")
    if b["fmi_over_direct"] <= 1.3:
        L.append(f"* FMI / direct = {b['fmi_over_direct']:.2f}: met (target 1.5 of issue 21, 1.3 of issue 6). "
                 f"The FMI layer costs {per_step - direct:.1f} us per macro step: {calls_text}.{ctypes_text}")
    else:
        L.append(f"* FMI / direct = {b['fmi_over_direct']:.2f} ({'met' if b['fmi_over_direct'] <= 1.5 else 'not met'} "
                 f"against 1.5, not met against 1.3): the FMI layer costs {per_step - direct:.1f} us per macro step; "
                 f"{calls_text}.{ctypes_text}")
    lc = d.get("libcosim", {})
    if "ours_over_libcosim" in lc:
        L.append(f"* ours / libcosim = {lc['ours_over_libcosim']:.2f} "
                 f"({'met' if lc['ours_over_libcosim'] <= 0.3 else 'not met'}, target 0.3) with four pythonfmu FMUs: both "
                 "masters spend most of the step inside the same FMUs; libcosim's per-step cost "
                 f"({lc['us_per_step_libcosim']:.0f} us in total, against our {lc['us_per_step_ours']:.0f} us) "
                 "includes its own scheduling and a value transfer per connection through the FMI calls.")
    mem = d.get("memory")
    if mem:
        r = mem["ratio_long_over_10s"]
        L.append(f"* peak memory {d['long_stop']:g} s / 10 s = {r:.3f}"
                 + (": met. Rows stream to results.csv in blocks of 500; the measures are accumulated "
                    "block by block afterwards (cosim.metrics.StreamingMeasures), so nothing grows with the "
                    "run length." if r <= 1.1 else
                    ": something still grows with the run length; benchmarks/long_run.py reads the peak "
                    "right after the loop to tell the loop from the analysis."))
    return L


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--long-stop", type=float, default=1000.0)
    ap.add_argument("--skip-before", action="store_true")
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--skip-callgrind", action="store_true", help="no instruction counts (valgrind)")
    ap.add_argument("--before-rev", default="HEAD", help="commit measured as 'before' (default HEAD)")
    ap.add_argument("--interleaved", action="store_true",
                    help="measure the backends and the budget of this tree and of --before-rev in alternating "
                         "subprocesses (the fair comparison on a loaded machine); they replace the in-process ones")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--render-only", action="store_true",
                    help="rewrite perf.md from the measurements in perf.json, measuring nothing")
    ap.add_argument("--quick", action="store_true",
                    help="every step once and shortened (0.2 s runs, one repeat, no 'before', no callgrind, a 1 s "
                         "against a 0.5 s memory run): "
                         "checks the script, measures nothing worth keeping; needs --out")
    a = ap.parse_args(argv)
    if a.quick:
        if a.out == RESULTS:
            ap.error("--quick needs --out DIR (it must not replace the committed measurements)")
        a.repeats, a.long_stop, a.skip_before, a.skip_callgrind = 1, 1.0, True, True
    if a.render_only:
        d = json.loads((a.out / "perf.json").read_text())
        d["_out"] = a.out
        (a.out / "perf.md").write_text(markdown(d))
        print(f"written: {a.out / 'perf.md'}")
        return 0
    d = {"machine": {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
                     "python": platform.python_version(), "platform": platform.platform()},
         "long_stop": a.long_stop}
    stop = 0.2 if a.quick else 10.0
    steps = [("backends", lambda: bench_backends(a.repeats, stop=stop)),
             ("libcosim", lambda: bench_libcosim(a.repeats, stop=stop)),
             ("budget", lambda: budget.bench_budget(a.repeats, stop=stop)),
             ("plant_accuracy", lambda: bench_plant_accuracy(quick=a.quick)),
             ("micro", lambda: bench_micro(500 if a.quick else 20000)),
             ("profile", lambda: bench_profile(stop=0.2 if a.quick else 3.0))]
    if not a.skip_callgrind:
        steps.append(("budget_instructions", budget.bench_budget_instructions))
    if not a.skip_before:
        steps.append(("before", lambda: bench_before(a.repeats, a.before_rev, not a.skip_callgrind)))
    if a.interleaved:
        steps.append(("interleaved", lambda: bench_interleaved(a.repeats, a.before_rev)))
    if not a.skip_memory:
        steps.append(("memory", lambda: bench_memory(a.long_stop, base=0.5 if a.quick else 10.0)))
    d["machine"]["load_average_start"] = list(os.getloadavg())
    for key, fn in steps:
        t0 = time.perf_counter()
        print(f"[perf] {key} ...", flush=True)
        d[key] = fn()
        print(f"[perf] {key} done in {time.perf_counter() - t0:.1f} s", flush=True)
    d["machine"]["load_average_end"] = list(os.getloadavg())
    il = d.get("interleaved") or {}
    if "after" in il:                    # the interleaved measurements are the ones reported
        d["backends_in_process"], d["budget_in_process"] = d["backends"], d.get("budget")
        d["backends"], d["budget"] = il["after"]["backends"], il["after"]["budget"]
        d.setdefault("before", {}).update({"commit": il["commit"], "backends": il["before"]["backends"],
                                           "budget": il["before"]["budget"], "interleaved": True})
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "perf.json").write_text(json.dumps(d, indent=2) + "\n")
    d["_out"] = a.out
    (a.out / "perf.md").write_text(markdown(d))
    print(f"written: {a.out / 'perf.json'}, {a.out / 'perf.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
