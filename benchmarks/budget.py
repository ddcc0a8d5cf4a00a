"""Where a co-simulation step's time goes: the per-step budget of the paper scenario.

Measured in one process, all runs interleaved, median over ``repeats`` (10 s at 1 ms,
10000 steps, each run on fresh instances):

* ``fmi``: the loop wall time of the FMI backend, recording on (``metrics.json`` wall_time_s),
  its steps in the compiled loop (cosim/compiled_loop.py) where it applies, as a run does;
* ``fmi_python_loop``: the same with the Python loop (``COSIM_COMPILED_LOOP=0``);
* ``direct``: the same with the direct backend (the same slave classes in-process);
* ``direct_norec``: the direct backend without a recorder;
* ``slave_replay``: exactly the calls the master makes into the slaves (``set_real`` of the
  inputs, ``get_real`` of the outputs before the step where the master reads there: an
  instance with a feedthrough output that is not recorded as fed, ``do_step``, ``get_real``
  after it), in the master's order, with the inputs the direct run recorded, from a bare
  Python loop: no master, no FMI;
* ``physics_replay``: the models' arithmetic alone on the same inputs: per step and
  instance, inputs assigned, ``update_outputs()`` (the recomputation a set of the inputs
  triggers) and ``advance(t, h)``: what the slaves compute, without their checks and
  bookkeeping;
* ``skeleton``: the replay loop itself with the model calls replaced by no-ops.

Times are CPU time of this process (``time.process_time``; the loop's own clock is switched
to it for these runs), not wall time: on a machine shared with other jobs, CPU time does
not count the time the process waits for a core, so the parts stay comparable between
runs; the wall-clock targets are measured separately (run_benchmarks.bench_backends).

The budget (us per macro step) then attributes, summing to the FMI loop by construction:

    physics   = physics_replay - skeleton
    slave     = slave_replay - physics_replay        (pythonfmu Fmi2Slave + ServoSlave layer)
    master    = direct_norec - slave_replay + skeleton
    recording = direct - direct_norec
    fmi       = fmi_python_loop - direct             (the FMI calls against the direct backend's
                                                      Python slave calls: the calls, the C shim and
                                                      the FMUs' C per-step path, which skips the
                                                      slave layer; negative: what that path saves)
    compiled_loop = fmi - fmi_python_loop            (the compiled loop in place of the Python one;
                                                      negative: what it saves)

(a measurement without ``fmi_python_loop``, from sources before the compiled loop: fmi = fmi -
direct and no compiled_loop part).

The replays produce the same trajectory as the run (the same arithmetic on the same
inputs); ``physics_per_model`` times each instance's arithmetic alone.
"""
from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path


def _paper(stop=None):
    try:
        from cosim.system_files import load_builtin_system
    except ImportError:        # sources before cosim/system_files.py (a "before" measurement)
        from cosim.system import load_builtin_system
    s = load_builtin_system("paper")
    if stop is not None:
        s.stop_time = float(stop)
    return s


def _fresh(system, backend="direct"):
    """A CoSimulation on fresh instances of ``backend``, the models and the instances."""
    from cosim.direct import DirectInstance, check_direct
    from cosim.fmu_loader import FmuInstance
    from cosim.loop import CoSimulation
    from cosim.master import load_models
    models = load_models(system)
    if backend == "direct":
        names = check_direct(system)
        try:          # the classes bundled in the FMUs, compiled as the FMI backend runs them
            insts = {n: DirectInstance(n, m, names[n], compiled=True) for n, m in models.items()}
        except TypeError:     # sources before compiled modules (a "before" measurement)
            insts = {n: DirectInstance(n, m, names[n]) for n, m in models.items()}
    else:
        insts = {n: FmuInstance(n, m) for n, m in models.items()}
    return CoSimulation(system, models, insts), models, insts


def _fresh_direct(system):
    return _fresh(system, "direct")


def _close(insts):
    for inst in insts.values():
        inst.close()


class _CpuClock:
    """Stands in for the ``time`` module of cosim.loop: its loop clock becomes CPU time."""
    perf_counter = staticmethod(time.process_time)


def run_loop(backend: str, record: bool, out: Path, stop=None, compiled: bool = True) -> float:
    """Loop CPU time [s] of one paper run: the master's loop (``wall_time_s``, measured
    in CPU time), with results.csv recorded into ``out`` if ``record``; nothing else
    (no metrics, no figures). ``compiled`` False: the Python loop (COSIM_COMPILED_LOOP=0)."""
    import os
    import cosim.loop as loop_module
    from cosim.recorder import CsvRecorder
    sim, _, insts = _fresh(_paper(stop), backend)
    recorder = None
    saved = loop_module._time
    loop_module._time = _CpuClock
    saved_env = os.environ.get("COSIM_COMPILED_LOOP")
    os.environ["COSIM_COMPILED_LOOP"] = "1" if compiled else "0"
    try:
        if record:
            Path(out).mkdir(parents=True, exist_ok=True)
            recorder = sim.recorder = CsvRecorder(Path(out) / "results.csv", sim.columns)
        sim.run()
        if recorder is not None:
            start = time.process_time()
            recorder.close()                         # the last block: part of recording
            sim.wall_time_s += time.process_time() - start
        return sim.wall_time_s
    finally:
        loop_module._time = saved
        if saved_env is None:
            os.environ.pop("COSIM_COMPILED_LOOP", None)
        else:
            os.environ["COSIM_COMPILED_LOOP"] = saved_env
        if recorder is not None:
            recorder.close()
        _close(insts)


def _recorded_inputs(results: Path, system, models, order):
    """Per instance in ``order``: the input lists of steps 0..N-1 as recorded."""
    import numpy as np
    from cosim.recorder import read_columns
    n = system.n_steps
    out = {}
    for name in order:
        cols = [f"{name}.{v}" for v in models[name].inputs]
        data = read_columns(results, cols)
        arr = np.column_stack([data[c] for c in cols]) if cols else np.zeros((n + 1, 0))
        out[name] = arr[:n].tolist()
    return out


def _assign(slave, values):
    """Set a slave's inputs directly (``in_values`` if it has one, else each attribute)."""
    if hasattr(slave, "in_values"):
        slave.in_values = values
    else:
        for port, v in zip(slave.INPUTS, values):
            setattr(slave, port.name, v)


def _noop(*args):
    return None


def replay(kind: str, inputs: dict, only: str | None = None, stop=None) -> float:
    """CPU time [s] of one replay (``slave``, ``physics`` or ``skeleton``) on fresh slaves."""
    system = _paper(stop)
    sim, models, insts = _fresh_direct(system)
    try:
        sim.initialise()
        h, t0, n = system.step, system.start_time, system.n_steps
        ts = [t0 + k * h for k in range(n)]
        plan = []
        for name in sim.order:
            if only is not None and name != only:
                continue
            fmu = insts[name]
            # read before doStep exactly where the master reads (cosim.loop: not for an
            # instance recorded as fed; sources before that rule read every feedthrough one)
            ft = getattr(sim.insts[name], "read_before_step",
                         any(models[name].feedthrough[o] for o in models[name].outputs))
            plan.append((fmu.slave, list(fmu.in_vr), list(fmu.out_vr), ft, inputs[name]))
        if kind == "slave":
            start = time.process_time()
            for k in range(n):
                t = ts[k]
                for slave, ivr, ovr, ft, ins in plan:
                    slave.set_real(ivr, ins[k])
                    if ft:
                        slave.get_real(ovr)
                    slave.do_step(t, h)
                    slave.get_real(ovr)
            return time.process_time() - start
        if kind == "physics":
            plan = [(s, s.update_outputs, s.advance, ins) for s, _, _, _, ins in plan]
        else:
            plan = [(s, _noop, _noop, ins) for s, _, _, _, ins in plan]
        assign = _assign if kind == "physics" else _noop
        start = time.process_time()
        for k in range(n):
            t = ts[k]
            for slave, update, advance, ins in plan:
                assign(slave, ins[k])
                update()
                advance(t, h)
        return time.process_time() - start
    finally:
        _close(insts)


def bench_budget(repeats: int = 5, stop: float = 10.0) -> dict:
    """The interleaved measurements and the budget (see the module docstring)."""
    system = _paper(stop)
    n = system.n_steps
    tmp = Path(tempfile.mkdtemp(prefix="perf_budget_"))
    try:
        run_loop("direct", True, tmp / "ref", stop)           # warm-up and the recorded inputs
        run_loop("fmi", True, tmp / "warm", stop)
        sim, models, insts = _fresh_direct(system)
        order = sim.order
        _close(insts)
        inputs = _recorded_inputs(tmp / "ref" / "results.csv", system, models, order)
        runs = {k: [] for k in ("fmi", "fmi_python_loop", "direct", "direct_norec", "slave_replay",
                                "physics_replay", "skeleton")}
        per_model = {name: [] for name in order}
        for _ in range(repeats):
            runs["fmi"].append(run_loop("fmi", True, tmp / "fmi", stop))
            runs["fmi_python_loop"].append(run_loop("fmi", True, tmp / "fmi_py", stop, compiled=False))
            runs["direct"].append(run_loop("direct", True, tmp / "direct", stop))
            runs["direct_norec"].append(run_loop("direct", False, tmp / "norec", stop))
            runs["slave_replay"].append(replay("slave", inputs, stop=stop))
            runs["physics_replay"].append(replay("physics", inputs, stop=stop))
            runs["skeleton"].append(replay("skeleton", inputs, stop=stop))
            for name in order:
                per_model[name].append(replay("physics", inputs, only=name, stop=stop)
                                       - replay("skeleton", inputs, only=name, stop=stop))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return summarize(runs, per_model, n, repeats, order)


def summarize(runs: dict, per_model: dict, n: int, repeats: int, order) -> dict:
    """The budget (see the module docstring) from the CPU times [s] of every run of each part."""
    med = {k: statistics.median(v) / n * 1e6 for k, v in runs.items()}
    budget = {"physics": med["physics_replay"] - med["skeleton"],
              "slave": med["slave_replay"] - med["physics_replay"],
              "master": med["direct_norec"] - med["slave_replay"] + med["skeleton"],
              "recording": med["direct"] - med["direct_norec"],
              "fmi": med["fmi"] - med["direct"]}
    if "fmi_python_loop" in med:
        budget["fmi"] = med["fmi_python_loop"] - med["direct"]
        budget["compiled_loop"] = med["fmi"] - med["fmi_python_loop"]
    return {"steps": n, "repeats": repeats, "runs_s": runs, "median_us_per_step": med,
            "budget_us_per_step": budget, "loop_us_per_step": med["fmi"],
            "outside_physics_over_physics": (med["fmi"] - budget["physics"]) / budget["physics"],
            "physics_per_model_us": {k: statistics.median(v) / n * 1e6 for k, v in per_model.items()},
            "physics_per_model_runs_s": per_model, "order": order}


BUDGET_ROWS = (("physics", "physics: the models' arithmetic (update_outputs + advance)"),
               ("slave", "slave layer: pythonfmu Fmi2Slave + ServoSlave (get/set, checks, dirty flag)"),
               ("fmi", "FMI layer: the calls (from C) and the C shim, against the direct backend's slave calls "
                       "(negative: what the FMUs' C per-step path saves)"),
               ("master", "master: cosim.loop (inputs, wiring, bound checks) and the backend calls"),
               ("recording", "recording: results.csv rows and their formatting"))
#: the row of the compiled loop (a budget measured before it has none)
COMPILED_ROW = ("compiled_loop", "compiled loop (cosim/compiled_loop.py) in place of the Python loop's steps: "
                "negative, what it saves")


def rows_of(budget: dict) -> list:
    """The (key, text) rows of ``budget`` (a budget_us_per_step or budget_instructions_per_step)."""
    return list(BUDGET_ROWS) + ([COMPILED_ROW] if COMPILED_ROW[0] in budget else [])


def budget_markdown(after: dict, before: dict | None = None, before_label: str = "before") -> list:
    """Lines of the budget table (us per macro step), with a before column if given."""
    b = after["budget_us_per_step"]
    head = "| part | " + (f"{before_label} [us/step] | " if before else "") + "after [us/step] |"
    sep = "| --- | " + ("--- | " if before else "") + "--- |"
    L = [head, sep]
    for key, text in rows_of(b):
        value = before["budget_us_per_step"].get(key) if before else None
        bb = ("" if not before else "| " if value is None else f"{value:.1f} | ")
        L.append(f"| {text} | {bb}{b[key]:.1f} |")
    bb = f"**{before['loop_us_per_step']:.1f}** | " if before else ""
    L.append(f"| **loop, FMI backend, recording on (sum)** | {bb}**{after['loop_us_per_step']:.1f}** |")
    bb = f"{before['outside_physics_over_physics']:.2f} | " if before else ""
    L.append(f"| outside the arithmetic / arithmetic | {bb}{after['outside_physics_over_physics']:.2f} |")
    return L


# ------------------------------------------------------------------ instruction counts
PARTS = ("fmi", "fmi_python_loop", "direct", "direct_norec", "slave_replay", "physics_replay", "skeleton")
_CHILD = r"""
import json, sys
sys.path.insert(0, {bench!r})
import budget
part, stop = {part!r}, {stop!r}
if part in ("fmi", "fmi_python_loop", "direct", "direct_norec"):
    budget.run_loop("fmi" if part.startswith("fmi") else "direct", part != "direct_norec", {out!r}, stop,
                    compiled=part != "fmi_python_loop")
else:
    budget.replay(part.split("_")[0], json.load(open({inputs!r})), stop=stop)
"""


def bench_budget_instructions(short: float = 0.2, long: float = 1.2) -> dict:
    """The budget in instructions per step, counted by ``valgrind --tool=callgrind``:
    each part is run for ``short`` and ``long`` seconds of simulated time in a fresh
    process, and the difference is divided by the extra steps (start-up, imports and
    FMU loading cancel). Deterministic, so independent of the machine's load; the FMU
    cache must be warm (a build inside a counted run would be counted). The main thread's
    instructions (:func:`_callgrind_main_thread`)."""
    import json
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        return {"skipped": "valgrind not found"}
    tmp = Path(tempfile.mkdtemp(prefix="perf_cg_"))
    try:
        run_loop("direct", True, tmp / "ref")
        run_loop("fmi", True, tmp / "warm", 0.1)
        system = _paper()
        sim, models, insts = _fresh_direct(system)
        order = sim.order
        _close(insts)
        inputs = _recorded_inputs(tmp / "ref" / "results.csv", system, models, order)
        (tmp / "inputs.json").write_text(json.dumps(inputs))
        counts = {}
        for part in PARTS:
            got = []
            for stop in (short, long):
                code = _CHILD.format(bench=str(Path(__file__).resolve().parent), part=part, stop=stop,
                                     out=str(tmp / "out"), inputs=str(tmp / "inputs.json"))
                out = _callgrind_main_thread(code, tmp / f"cg.{part}.{stop}")
                if isinstance(out, str):
                    return {"error": f"{part}: {out}"}
                got.append(_inclusive_counts(out).get("TOTALS", 0))
            counts[part] = (got[1] - got[0]) / round((long - short) / system.step)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    by_function = bench_fmi_run_by_function(short, long)
    budget = {"physics": counts["physics_replay"] - counts["skeleton"],
              "slave": counts["slave_replay"] - counts["physics_replay"],
              "master": counts["direct_norec"] - counts["slave_replay"] + counts["skeleton"],
              "recording": counts["direct"] - counts["direct_norec"],
              "fmi": counts["fmi_python_loop"] - counts["direct"],
              "compiled_loop": counts["fmi"] - counts["fmi_python_loop"]}
    return {"instructions_per_step": counts, "budget_instructions_per_step": budget,
            "loop_instructions_per_step": counts["fmi"],
            "outside_physics_over_physics": (counts["fmi"] - budget["physics"]) / budget["physics"],
            "fmi_run_by_function": by_function, "short_s": short, "long_s": long}


#: the parts of the FMI run's own instructions, by the functions callgrind attributes them to
#: (inclusive counts; name patterns match the symbols whatever the FMU's module prefix)
FUNCTION_PARTS = (
    ("arithmetic", r"__pyx_f_\w*_(fast_outputs|fast_advance)$",
     "the models' arithmetic (the compiled fast_outputs and fast_advance of the plant and the AFSMC)"),
    ("fmi_calls", r"(fmi2SetReal|fmi2GetReal|fmi2DoStep)$",
     "the FMI calls: the FMUs' C shim and its per-step path (cosim/shim/fast_path.h), without the arithmetic"),
    ("compiled_loop", r"Loop_run$",
     "the compiled loop (cosim/fmi_calls.c Loop.run: inputs, wiring, bound checks, rows), without the calls"),
    ("formatting", r"format_rows$", "formatting results.csv rows (cosim/row_format.c)"),
)


def _callgrind_main_thread(code: str, out: Path) -> Path | str:
    """Run ``python -c code`` under callgrind with one output file per thread; the main
    thread's file, or the error text. Only the main thread counts: OpenBLAS's idle worker
    threads spin for as long as the (slowed-down) run lasts, which is not work of the step.
    PYTHONHASHSEED=0, so that two runs of one code take the same paths."""
    import os
    import subprocess
    import sys
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    cp = subprocess.run(["valgrind", "--tool=callgrind", "--separate-threads=yes", f"--callgrind-out-file={out}",
                         sys.executable, "-c", code], capture_output=True, text=True, env=env)
    main = Path(f"{out}-01")
    if cp.returncode != 0 or not main.is_file():
        return cp.stderr[-1500:] or "callgrind wrote no file for the main thread"
    return main


def _inclusive_counts(path: Path) -> dict:
    """Inclusive instruction count per function name of a callgrind output file."""
    import re
    import subprocess
    out = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(path)],
                         capture_output=True, text=True, check=True).stdout
    counts = {}
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+) \(\s*[\d.]+%\)\s+(?:[^:\s]*:)?(\S+)", line)
        if m:
            name = "TOTALS" if "PROGRAM TOTALS" in line else m.group(2)
            counts[name] = counts.get(name, 0) + int(m.group(1).replace(",", ""))
    return counts


def bench_fmi_run_by_function(short: float = 0.2, long: float = 1.2) -> dict:
    """The FMI run's own instructions per step, by function (``valgrind --tool=callgrind``
    of the ``fmi`` part for ``short`` and ``long`` s, inclusive counts per function, the
    difference over the extra steps): the arithmetic as the run executes it (called from C
    by the FMUs' per-step path, which the replays of :func:`bench_budget_instructions`, made
    from Python, cannot show), the FMI calls around it, the compiled loop around those, the
    rows' formatting, and the rest of the run (Python between blocks: commits, progress,
    the measures' tap); the parts sum to the total."""
    import re
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        return {"skipped": "valgrind or callgrind_annotate not found"}
    tmp = Path(tempfile.mkdtemp(prefix="perf_cgf_"))
    try:
        run_loop("fmi", True, tmp / "warm", 0.1)
        per = {}
        for stop in (short, long):
            code = _CHILD.format(bench=str(Path(__file__).resolve().parent), part="fmi", stop=stop,
                                 out=str(tmp / "out"), inputs="")
            out = _callgrind_main_thread(code, tmp / f"cg.{stop}")
            if isinstance(out, str):
                return {"error": out}
            counts = _inclusive_counts(out)
            group = {key: sum(v for name, v in counts.items() if re.search(pattern, name))
                     for key, pattern, _ in FUNCTION_PARTS}
            group["total"] = counts.get("TOTALS", 0)      # the PROGRAM TOTALS line
            per[stop] = group
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    steps = round((long - short) / _paper().step)
    d = {k: (per[long][k] - per[short][k]) / steps for k in per[long]}
    if d["arithmetic"] <= 0:
        return {"skipped": "no compiled per-step functions (fast_outputs, fast_advance) ran in this tree"}
    parts = {"arithmetic": d["arithmetic"],
             "fmi_calls": d["fmi_calls"] - d["arithmetic"],
             "compiled_loop": d["compiled_loop"] - d["fmi_calls"],
             "formatting": d["formatting"]}
    parts["rest"] = d["total"] - d["compiled_loop"] - d["formatting"]
    return {"parts_per_step": parts, "total_per_step": d["total"],
            "outside_arithmetic_over_arithmetic": (d["total"] - d["arithmetic"]) / d["arithmetic"],
            "short_s": short, "long_s": long}
