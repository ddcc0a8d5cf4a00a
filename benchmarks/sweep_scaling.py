"""Scaling of ``cosim sweep`` (run on demand, not part of the tests).

    python benchmarks/sweep_scaling.py [--case-seconds 1] [--cases 8] [--repeat 3]
    python benchmarks/sweep_scaling.py --stop-time 45      # a fixed stop time instead of the calibration
    python benchmarks/sweep_scaling.py --quick --out DIR   # 2 short cases, no --dask local, one cluster, no waiting

Runs the same 8-case sweep (paper scenario, DCMotor + AFSMC, or the fakectrl PD fixture
if AFSMC does not build; plant.sigma0 varied) on 1 and on 2 workers, each case about
``--case-seconds`` on its worker (the stop time is calibrated first by 4-case sweeps of 10 s and 60 s, as
the loop gets faster; ``--stop-time`` fixes it): with local worker processes, without and
with the sweep's figures, ``--repeat`` times, interleaved (the median counts); once each on
a Dask cluster that is already running (a scheduler and 1 or 2 worker processes started by
this script beforehand, reached as ``--dask tcp://...``, as a user of a cluster does) and
with ``--dask local`` (a LocalCluster started by the sweep), figures off; and one ``cosim
run`` of a single case as a subprocess. A time is the wall time of the whole ``cosim
sweep`` command: everything the user waits for (interpreter start-up, imports, the plan,
worker / cluster start-up, FMU shipping, every case, summary.csv, the figures, exit).

The speed-up is T1 / T2 (medians of 1 and 2 workers); the serial part is what Amdahl's
``T(w) = S + P / w`` fitted to the two gives: S = 2 T2 - T1 (the part 2 workers cannot
share: start-up, plan, the last case's tail, figures, exit); the issue's target is a
speed-up of at least 1.8 for local processes. Before each sweep the script waits (up to
3 minutes) until the machine is idle and records the CPU idle fraction over the second
before it and the 1-minute load average: other jobs skew the timings. Writes
benchmarks/results/sweep_scaling.json and .md (generated; do not edit).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))


def fmus(tmp: Path) -> tuple[str, str, str]:
    from cosim.build import build_fmu, ensure_fmus
    if NO_WAIT:   # --quick: the cached FMUs ($COSIM_FMU_DIR) instead of a fresh build
        cached = ensure_fmus(["DCMotor", "AFSMC"])
        return str(cached["DCMotor"]), str(cached["AFSMC"]), "AFSMC"
    plant = build_fmu("DCMotor", tmp)
    try:
        ctrl, label = build_fmu("AFSMC", tmp), "AFSMC"
    except Exception as e:  # the controller may not build yet
        print(f"AFSMC does not build ({e}); using the fakectrl fixture", file=sys.stderr)
        from fixtures.build_test_fmus import build_fmus
        ctrl, label = build_fmus()["fakectrl"], "fakectrl (PD fixture)"
    return str(plant), str(ctrl), label


def _cpu() -> tuple[int, int]:
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return sum(v), v[3] + v[4]          # total, idle + iowait


#: --quick: do not wait for an idle machine (the timings are not kept)
NO_WAIT = False
#: options of every sweep (--quick: a measures' window inside its short cases)
EXTRA: list = []


def wait_quiet(min_idle: float = 0.85, max_wait: float = 180.0) -> float:
    """Wait (up to max_wait) until the machine is idle (other jobs skew the timings);
    return the idle fraction measured over the last second."""
    if NO_WAIT or not Path("/proc/stat").exists():
        return float("nan")
    t_end = time.time() + max_wait
    while True:
        a = _cpu()
        time.sleep(1.0)
        b = _cpu()
        idle = (b[1] - a[1]) / max(1, b[0] - a[0])
        if idle >= min_idle or time.time() > t_end:
            return idle


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


ENGINES = {"local": "local processes", "running": "Dask cluster, already running",
           "local-dask": "dask LocalCluster (started by the sweep)"}
#: --quick leaves out the engine that costs a cluster start-up per run (tests/test_sweep_run.py covers it)
QUICK_SKIPS = ("local-dask",)


def start_cluster(workers: int):
    """A Dask scheduler and ``workers`` worker processes (one thread each), as a user's cluster."""
    import dask
    import distributed
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        return distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=40)


def run_sweep(plant, ctrl, out: Path, workers: int, engine: str, stop: float, cases: int, shared=None,
              figures: bool = False) -> dict:
    """One sweep, timed as a whole command; the "running" engine's cluster is started for it
    with ``workers`` processes, or is ``shared`` (--quick: one cluster for both worker
    counts), which it leaves running."""
    cluster = (shared or start_cluster(workers)) if engine == "running" else None
    dask_args = {"local": [], "local-dask": ["--dask", "local"],
                 "running": ["--dask", cluster.scheduler_address] if cluster else []}[engine]
    argv = [sys.executable, "-m", "cosim", "sweep", "--plant", plant, "--controllers", ctrl,
            "--stop-time", f"{stop:g}", "--grid", f"plant.sigma0=200:340:{cases}", "--workers", str(workers),
            "--no-progress", "--out", str(out)] + ([] if figures else ["--no-figures"]) + dask_args + EXTRA
    idle_before = wait_quiet()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t0 = time.perf_counter()
    try:
        p = subprocess.run(argv, capture_output=True, text=True)
        total = time.perf_counter() - t0
    finally:
        if cluster is not None and cluster is not shared:
            cluster.close()
    if p.returncode != 0:
        raise SystemExit(f"sweep failed: {p.stderr}")
    rows = read_rows(out / "summary.csv")
    assert len(rows) == cases and all(r["status"] == "ok" for r in rows), rows
    if figures:
        assert list(out.glob("*.png")), "no figure written"
    wall = [float(r["wall_time_s"]) for r in rows]
    loop = [float(r["loop_time_s"]) for r in rows]
    return {"engine": ENGINES[engine], "workers": workers, "figures": figures,
            "total_s": total, "idle_before": idle_before, "load_1min_before": load,
            "case_wall_mean_s": statistics.mean(wall), "case_loop_mean_s": statistics.mean(loop),
            "case_overhead_mean_s": statistics.mean(w - l for w, l in zip(wall, loop)),
            "outside_cases_s": total - sum(wall) / workers,
            "values": {r["case_id"]: r["rms_tracking_error"] for r in rows}}


def calibrate(plant, ctrl, tmp: Path, seconds: float) -> float:
    """The stop time [s] of a case that takes about ``seconds`` on its worker: 4-case sweeps
    of 10 s and of 60 s on 1 worker, the fastest of their cases after the first (which also
    loads the FMUs)
    through a straight line (a case's fixed cost, then its cost per simulated second: a
    single short case, scaled, would count its fixed cost per second and give cases far
    shorter than asked), rounded to 5 s."""
    walls = {}
    for stop in (10.0, 60.0):       # the fastest of cases 2..4: the least disturbed by other work
        run_sweep(plant, ctrl, tmp / f"calibrate_{stop:g}", 1, "local", stop, 4)
        walls[stop] = min(float(r["wall_time_s"]) for r in read_rows(tmp / f"calibrate_{stop:g}" / "summary.csv")[1:])
    per_second = max((walls[60.0] - walls[10.0]) / 50.0, 1e-6)
    fixed = max(walls[10.0] - 10.0 * per_second, 0.0)
    return max(5.0, 5.0 * round(max(seconds - fixed, per_second * 5.0) / per_second / 5.0))


def run_single(plant, ctrl, out: Path, stop: float, fmu_dir: Path) -> dict:
    argv = [sys.executable, "-m", "cosim", "run", "--plant", plant, "--controller", ctrl, "--stop-time", f"{stop:g}",
            "--set", "plant.sigma0=200", "--no-figures", "--out", str(out)]
    wait_quiet()
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True, env={**os.environ, "COSIM_FMU_DIR": str(fmu_dir)})
    total = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"cosim run failed: {p.stderr}")
    m = json.loads((out / "metrics.json").read_text())
    return {"total_s": total, "loop_s": m["wall_time_s"], "rms_tracking_error": m["rms_tracking_error"]}


REQUIRED = 1.8     # issue 33: 2 local workers on 8 cases of about a second


def _key(r: dict) -> str:
    return r["engine"] + (", figures" if r["figures"] else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case-seconds", type=float, default=1.0,
                    help="about how long one case runs on its worker [s] (the stop time is calibrated to it)")
    ap.add_argument("--stop-time", type=float, default=None, help="a fixed stop time [s] instead of the calibration")
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each local sweep (interleaved; the median counts)")
    ap.add_argument("--out", type=Path, default=HERE / "results",
                    help="folder of sweep_scaling.json and .md (default: benchmarks/results)")
    ap.add_argument("--quick", action="store_true",
                    help="2 cases of 0.5 s, once, no --dask local, one running cluster (1 worker process) for both "
                         "worker counts, no waiting for an idle machine: checks the script, measures nothing "
                         "worth keeping; needs --out")
    args = ap.parse_args(argv)
    if args.quick:
        if args.out.resolve() == (HERE / "results").resolve():
            ap.error("--quick needs --out DIR (it must not replace the committed measurements)")
        global NO_WAIT
        NO_WAIT = True
        EXTRA.extend(["--window-start", "0.1"])
        args.cases, args.stop_time, args.repeat = 2, 0.5, 1
        for engine in QUICK_SKIPS:
            ENGINES.pop(engine)
    with tempfile.TemporaryDirectory(prefix="sweep_bench_") as tmp:
        tmp = Path(tmp)
        plant, ctrl, label = fmus(tmp / "fmus")
        stop = args.stop_time if args.stop_time is not None else calibrate(plant, ctrl, tmp, args.case_seconds)
        single = run_single(plant, ctrl, tmp / "single", stop, tmp / "fmus")
        results = []

        def one(engine, workers, figures, shared=None, n=0):
            r = run_sweep(plant, ctrl, tmp / f"sw-{engine}-{workers}-{int(figures)}-{n}", workers, engine, stop,
                          args.cases, shared, figures)
            print(f"{_key(r):40s} {workers} worker(s): {r['total_s']:6.2f} s (idle before {r['idle_before']:.2f}, "
                  f"load {r['load_1min_before']:.2f})", file=sys.stderr)
            results.append(r)

        for n in range(args.repeat):          # interleaved: a change of load hits every configuration
            for figures in (False, True):
                for workers in (1, 2):
                    one("local", workers, figures, n=n)
        shared = start_cluster(1) if args.quick and "running" in ENGINES else None
        try:
            for engine in [e for e in ENGINES if e != "local"]:
                for workers in (1, 2):
                    one(engine, workers, False, shared)
        finally:
            if shared is not None:
                shared.close()
    same_values = len({json.dumps(r.pop("values"), sort_keys=True) for r in results}) == 1
    summary = {}
    for key in dict.fromkeys(_key(r) for r in results):
        t1 = statistics.median(r["total_s"] for r in results if _key(r) == key and r["workers"] == 1)
        t2 = statistics.median(r["total_s"] for r in results if _key(r) == key and r["workers"] == 2)
        c1 = statistics.median(r["case_wall_mean_s"] for r in results if _key(r) == key and r["workers"] == 1)
        c2 = statistics.median(r["case_wall_mean_s"] for r in results if _key(r) == key and r["workers"] == 2)
        o1 = statistics.median(r["outside_cases_s"] for r in results if _key(r) == key and r["workers"] == 1)
        o2 = statistics.median(r["outside_cases_s"] for r in results if _key(r) == key and r["workers"] == 2)
        summary[key] = {"t1_s": t1, "t2_s": t2, "speedup": t1 / t2, "serial_s": 2 * t2 - t1,
                        "parallel_s": 2 * (t1 - t2), "case_2_over_1": c2 / c1,
                        "outside_cases_1_s": o1, "outside_cases_2_s": o2}
    one_worker = [r for r in results if r["engine"] == ENGINES["local"] and r["workers"] == 1 and not r["figures"]]
    per_case_sweep = statistics.median(r["total_s"] for r in one_worker) / args.cases
    case_loop = statistics.median(r["case_loop_mean_s"] for r in one_worker)
    case_overhead = statistics.median(r["case_overhead_mean_s"] for r in one_worker)
    local_key = ENGINES["local"]
    report = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "scenario": {"cases": args.cases, "stop_time_s": stop, "step_s": 1e-3, "controller": label,
                     "varied": f"plant.sigma0=200:340:{args.cases}", "repeat": args.repeat,
                     "calibrated_to_case_s": None if args.stop_time is not None else args.case_seconds},
        "single_cosim_run": single,
        "sweeps": results,
        "speedup_2_over_1_workers": {k: v["speedup"] for k, v in summary.items()},
        "amdahl": summary,
        "required_speedup": REQUIRED,
        "same_values_on_every_engine": same_values,
        "per_case": {
            "sweep_1_worker_total_per_case_s": per_case_sweep,
            "sweep_case_overhead_on_worker_s": case_overhead,
            "sweep_overhead_per_case_s": per_case_sweep - case_loop,
            "cosim_run_total_s": single["total_s"],
            "cosim_run_overhead_s": single["total_s"] - single["loop_s"],
        },
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep_scaling.json").write_text(json.dumps(report, indent=2) + "\n")
    idle = [r["idle_before"] for r in results]
    loads = [r["load_1min_before"] for r in results]
    lines = ["# cosim sweep scaling (generated by benchmarks/sweep_scaling.py; do not edit)", "",
             f"{args.cases} cases of the paper scenario, {stop:g} s each (1 ms step, {label}; a case takes about "
             f"{statistics.median(r['case_wall_mean_s'] for r in one_worker):.2f} s on its worker), plant.sigma0 "
             f"varied; {os.cpu_count()} cores. A time is the wall time of the whole `cosim sweep` command "
             "(interpreter start-up, imports, plan, worker or cluster start-up, FMU shipping, every case, "
             "summary.csv, figures where on, exit); local processes "
             f"{args.repeat} times each, interleaved, median; 'already running' is a scheduler with 1 or 2 worker "
             "processes started before the sweep and reached by its address (`--dask tcp://...`). Serial part: "
             "S = 2 T2 - T1 (Amdahl's T(w) = S + P/w through the two medians). Before each sweep the script waits "
             "until the machine is idle; CPU idle fraction over the second before each sweep "
             f"{min(idle):.2f} to {max(idle):.2f}, 1-minute load average {min(loads):.2f} to {max(loads):.2f}.", "",
             "| engine | T1 [s] | T2 [s] | speed-up | serial part S [s] | outside the cases, 1 / 2 workers [s] "
             "| a case on 2 workers / on 1 |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for key, v in summary.items():
        lines.append(f"| {key} | {v['t1_s']:.2f} | {v['t2_s']:.2f} | {v['speedup']:.2f} | {v['serial_s']:.2f} | "
                     f"{v['outside_cases_1_s']:.2f} / {v['outside_cases_2_s']:.2f} | {v['case_2_over_1']:.2f} |")
    lines += ["", "Every sweep:", "",
              "| engine | workers | total [s] | mean case on worker [s] | of which loop [s] | outside the cases [s] "
              "| idle before | load |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        lines.append(f"| {_key(r)} | {r['workers']} | {r['total_s']:.2f} | {r['case_wall_mean_s']:.3f} | "
                     f"{r['case_loop_mean_s']:.3f} | {r['outside_cases_s']:.2f} | {r['idle_before']:.2f} | "
                     f"{r['load_1min_before']:.2f} |")
    pc = report["per_case"]
    lines += ["", "'Outside the cases': the total less the cases' time on their workers divided by the workers "
              "(start-up, plan, summary, figures, exit, and the wait for the slower worker). 'A case on 2 workers / "
              "on 1': the mean case's time on its worker with 2 workers over that with 1 (above 1 where two busy "
              "cores run slower than one, as on a shared or throttled machine: S then includes it).", "",
              f"Same summary values on every engine and worker count: {same_values}.", "",
              "Per-case cost, sweep (local, 1 worker, no figures) against one `cosim run` of the same case:", "",
              f"- `cosim run` (subprocess): {single['total_s']:.2f} s total, of which loop {single['loop_s']:.2f} s: "
              f"overhead {pc['cosim_run_overhead_s']:.2f} s per run (interpreter, imports, FMU load, files)",
              f"- sweep: {pc['sweep_1_worker_total_per_case_s']:.2f} s per case in total, overhead beyond the loop "
              f"{pc['sweep_overhead_per_case_s']:.3f} s per case (start-up amortised), of which "
              f"{pc['sweep_case_overhead_on_worker_s']:.3f} s on the worker (reset, setup, results, measures)"]
    met = summary[local_key]["speedup"] >= REQUIRED
    lines += ["", f"Speed-up 2 over 1 local workers against the required {REQUIRED:g}: "
              f"{summary[local_key]['speedup']:.2f} ({'met' if met else 'not met'}); with the figures "
              f"{summary[local_key + ', figures']['speedup']:.2f}; "
              + ", ".join(f"{k} {v['speedup']:.2f}" for k, v in summary.items() if not k.startswith(local_key)) + "."]
    if "local-dask" in ENGINES and "running" in ENGINES:
        t1 = summary[ENGINES["local-dask"]]["t1_s"]
        t1r = summary[ENGINES["running"]]["t1_s"]
        lines.append(f"With `--dask local` the sweep first starts a scheduler and the worker processes "
                     f"(here {t1 - t1r:.1f} s more than on the running cluster with 1 worker), a fixed cost that "
                     "does not shrink with more workers; on a cluster that is already running, which is how "
                     "a sweep scales out, the cases themselves scale.")
    (args.out / "sweep_scaling.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    ok = met and same_values
    return 0 if ok or args.quick else 1


if __name__ == "__main__":
    sys.exit(main())
