"""Long-run check (on demand, ~5 min): the paper scenario for 10 s and for 1000 s at 1 ms.

    python benchmarks/long_run.py [--stop-times 10 1000] [--scenario NAME] [--out benchmarks/results]

Each run is a fresh subprocess (so peak memory is that run's alone) that drives the
master's own loop (cosim.loop.CoSimulation over cosim.fmu_loader.FmuInstance, results
streamed to results.csv as ``cosim run`` does) and, about 100 times during the run,
reads the AFSMC's adaptive weights through the FMU state (fmi2GetFMUstate +
fmi2SerializeFMUstate: the JSON of the slave's state, whose ``law`` holds theta_F and
theta_L). It reports:

* peak resident memory: VmHWM from /proc/self/status (and ru_maxrss) just after the
  loop, before any analysis, plus VmRSS at 10 % and at the end of the loop (flat memory:
  the 1000 s run's peak should equal the 10 s run's within a few MB);
* the tracking error rms over t in [2, 10) s and over the last 10 s, and per 10 s window;
* the largest |weight| and the weight-vector norms over time (bounded: no drift).

Writes ``long_run.json`` and ``long_run.md`` into --out.
"""
from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _status_kb(key: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return float(line.split()[1])
    return float("nan")


def child(stop_time: float, out: Path, scenario: str | None) -> dict:
    """Run one co-simulation in this process; return the measurements."""
    sys.path.insert(0, str(ROOT))
    import numpy as np
    from cosim.fmu_loader import FmuInstance
    from cosim.loop import CoSimulation
    from cosim.master import load_models
    from cosim.recorder import CsvRecorder, read_columns
    from cosim.system_files import load_builtin_system

    if scenario:
        from cosim.scenarios import load_scenario
        sc = load_scenario(scenario)
        system = sc.apply_controller_parameters(sc.system)
    else:
        system = load_builtin_system("paper")
    system.stop_time = float(stop_time)
    system.validate()
    models = load_models(system)
    out.mkdir(parents=True, exist_ok=True)
    instances = {n: FmuInstance(n, m) for n, m in models.items()}
    sim = CoSimulation(system, models, instances)
    rec = CsvRecorder(out / "results.csv", sim.columns)
    sim.recorder = rec
    ctrl = instances["controller"]
    weights = []   # (t, |theta_F|_2, |theta_L|_2, max |theta_i|)
    rss = {}

    def progress(k, n, t):
        slave = ctrl.slave
        st = slave.getFMUstate()
        blob = slave.serializeFMUstate(st)
        slave.freeFMUstate(st)
        law = json.loads(bytes(blob).decode())["state"]["law"]
        tf, tl = np.asarray(law["theta_F"]), np.asarray(law["theta_L"])
        weights.append((t, float(np.linalg.norm(tf)), float(np.linalg.norm(tl)),
                        float(max(np.abs(tf).max(initial=0), np.abs(tl).max(initial=0)))))
        if k >= n // 10 and "rss_10pct_kb" not in rss:
            rss["rss_10pct_kb"] = _status_kb("VmRSS")

    t0 = time.perf_counter()
    try:
        sim.run(progress)
    finally:
        rec.close()
        for inst in instances.values():
            inst.close()
    wall = time.perf_counter() - t0
    result = {"stop_time": stop_time, "steps": sim.N, "wall_time_s": wall,
              "vm_hwm_kb": _status_kb("VmHWM"), "vm_rss_end_kb": _status_kb("VmRSS"),
              "ru_maxrss_kb": float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss), **rss,
              "results_csv_bytes": (out / "results.csv").stat().st_size}
    cols = read_columns(out / "results.csv", ["time", "plant.theta", "controller.theta_ref",
                                              "controller.T_friction_hat", "controller.T_load_hat"])
    t = cols["time"]
    e = cols["plant.theta"] - cols["controller.theta_ref"]

    def rms(lo, hi):
        m = (t >= lo - 1e-9) & (t < hi - 1e-9)
        return float(np.sqrt(np.mean(e[m] ** 2)))

    result["rms_first_2_10"] = rms(2.0, 10.0)
    result["rms_last_10"] = rms(stop_time - 10.0, stop_time + 1.0)
    result["max_abs_error_last_10"] = float(np.abs(e[t >= stop_time - 10.0 - 1e-9]).max())
    windows = [(lo, min(lo + 10.0, stop_time)) for lo in np.arange(0.0, stop_time, 10.0)]
    result["rms_per_10s"] = [rms(max(lo, 2.0), hi + (1.0 if hi >= stop_time else 0.0)) for lo, hi in windows]
    for name in ("controller.T_friction_hat", "controller.T_load_hat"):
        v = cols[name]
        result[f"max_abs_{name.split('.')[1]}_first_10"] = float(np.abs(v[t < 10.0]).max())
        result[f"max_abs_{name.split('.')[1]}_last_10"] = float(np.abs(v[t >= stop_time - 10.0 - 1e-9]).max())
    w = np.asarray(weights)
    result["weights"] = {"t": w[:, 0].tolist(), "norm_theta_F": w[:, 1].tolist(), "norm_theta_L": w[:, 2].tolist(),
                         "max_abs": w[:, 3].tolist()}
    early = w[w[:, 0] <= 10.0 + 1e-9]
    result["weight_norm_F_at_10s"] = float(early[-1, 1])
    result["weight_norm_L_at_10s"] = float(early[-1, 2])
    result["weight_norm_F_end"] = float(w[-1, 1])
    result["weight_norm_L_end"] = float(w[-1, 2])
    result["weight_max_abs_overall"] = float(w[:, 3].max())
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop-times", type=float, nargs="+", default=[10.0, 1000.0])
    ap.add_argument("--scenario", help="a named scenario instead of the paper one")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--child", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(args.child, args.child_out, args.scenario)), flush=True)
        return 0
    runs = []
    with tempfile.TemporaryDirectory(prefix="long_run_") as tmp:
        for stop in args.stop_times:
            cmd = [sys.executable, __file__, "--child", repr(stop), "--child-out", str(Path(tmp) / f"run{stop:g}")]
            if args.scenario:
                cmd += ["--scenario", args.scenario]
            print(f"running {stop:g} s ...", file=sys.stderr, flush=True)
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                print(p.stderr, file=sys.stderr)
                return 1
            runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
            r = runs[-1]
            print(f"  wall {r['wall_time_s']:.1f} s, VmHWM {r['vm_hwm_kb'] / 1024:.1f} MB, "
                  f"rms [2,10) {r['rms_first_2_10']:.3g}, last 10 s {r['rms_last_10']:.3g}", file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"scenario": args.scenario or "paper", "step": 1e-3, "python": sys.version.split()[0],
               "runs": runs}
    (args.out / "long_run.json").write_text(json.dumps(summary, indent=1) + "\n")
    lines = ["# Long runs (generated by benchmarks/long_run.py; do not edit)", "",
             f"Scenario: {summary['scenario']}, step 1 ms, AFSMC. Each run in its own process; memory "
             "read from /proc/self/status right after the co-simulation loop.", "",
             "| stop time [s] | steps | loop wall [s] | VmHWM [MB] | VmRSS at 10 % [MB] | VmRSS end [MB] | "
             "rms e [2,10) s [rad] | rms e last 10 s [rad] | max abs e last 10 s [rad] | "
             "norm theta_F at 10 s / end | norm theta_L at 10 s / end | max abs weight |",
             "| --- |" + " --- |" * 11]
    for r in runs:
        lines.append(
            f"| {r['stop_time']:g} | {r['steps']} | {r['wall_time_s']:.1f} | {r['vm_hwm_kb'] / 1024:.1f} | "
            f"{r.get('rss_10pct_kb', math.nan) / 1024:.1f} | {r['vm_rss_end_kb'] / 1024:.1f} | "
            f"{r['rms_first_2_10']:.4g} | {r['rms_last_10']:.4g} | {r['max_abs_error_last_10']:.4g} | "
            f"{r['weight_norm_F_at_10s']:.4g} / {r['weight_norm_F_end']:.4g} | "
            f"{r['weight_norm_L_at_10s']:.4g} / {r['weight_norm_L_end']:.4g} | {r['weight_max_abs_overall']:.4g} |")
    long = runs[-1]
    per = long["rms_per_10s"]
    lines += ["", f"Tracking rms per 10 s window of the {long['stop_time']:g} s run: min {min(per):.4g}, "
              f"max {max(per):.4g}, first {per[0]:.4g}, last {per[-1]:.4g} rad."]
    (args.out / "long_run.md").write_text("\n".join(lines) + "\n")
    print((args.out / "long_run.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
