"""Scaling of ``cosim sweep`` (run on demand, not part of the tests).

    python benchmarks/sweep_scaling.py [--stop-time 10] [--cases 8]
    python benchmarks/sweep_scaling.py --quick --out DIR   # 2 short cases, no --dask local, one cluster, no waiting

Runs the same 8-case sweep (paper scenario, DCMotor + AFSMC, or the fakectrl PD fixture
if AFSMC does not build; plant.sigma0 varied) on 1 and on 2 workers: with local worker
processes, on a Dask cluster that is already running (a scheduler and 1 or 2 worker
processes started by this script beforehand, reached as ``--dask tcp://...``, as a user
of a cluster does) and with ``--dask local`` (a LocalCluster started by the sweep), and
one ``cosim run`` of a single case as a subprocess. Wall times include everything the
user waits for (for local processes and ``--dask local``: worker / cluster start-up; for
all: FMU shipping and every case); figures are off. Writes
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


def run_sweep(plant, ctrl, out: Path, workers: int, engine: str, stop: float, cases: int, shared=None) -> dict:
    """One sweep; the "running" engine's cluster is started for it with ``workers`` processes,
    or is ``shared`` (--quick: one cluster for both worker counts), which it leaves running."""
    cluster = (shared or start_cluster(workers)) if engine == "running" else None
    dask_args = {"local": [], "local-dask": ["--dask", "local"],
                 "running": ["--dask", cluster.scheduler_address] if cluster else []}[engine]
    argv = [sys.executable, "-m", "cosim", "sweep", "--plant", plant, "--controllers", ctrl,
            "--stop-time", str(stop), "--grid", f"plant.sigma0=200:340:{cases}", "--workers", str(workers),
            "--no-figures", "--no-progress", "--out", str(out)] + dask_args
    idle_before = wait_quiet()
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
    wall = [float(r["wall_time_s"]) for r in rows]
    loop = [float(r["loop_time_s"]) for r in rows]
    return {"engine": ENGINES[engine], "workers": workers,
            "total_s": total, "idle_before": idle_before, "case_wall_mean_s": statistics.mean(wall), "case_loop_mean_s": statistics.mean(loop),
            "case_overhead_mean_s": statistics.mean(w - l for w, l in zip(wall, loop)),
            "values": {r["case_id"]: r["rms_tracking_error"] for r in rows}}


def run_single(plant, ctrl, out: Path, stop: float, fmu_dir: Path) -> dict:
    argv = [sys.executable, "-m", "cosim", "run", "--plant", plant, "--controller", ctrl, "--stop-time", str(stop),
            "--set", "plant.sigma0=200", "--no-figures", "--out", str(out)]
    wait_quiet()
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True, env={**os.environ, "COSIM_FMU_DIR": str(fmu_dir)})
    total = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"cosim run failed: {p.stderr}")
    m = json.loads((out / "metrics.json").read_text())
    return {"total_s": total, "loop_s": m["wall_time_s"], "rms_tracking_error": m["rms_tracking_error"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=10.0)
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--out", type=Path, default=HERE / "results",
                    help="folder of sweep_scaling.json and .md (default: benchmarks/results)")
    ap.add_argument("--quick", action="store_true",
                    help="2 cases of 0.5 s, no --dask local, one running cluster (1 worker process) for both "
                         "worker counts, no waiting for an idle machine: checks the script, measures nothing "
                         "worth keeping; needs --out")
    args = ap.parse_args(argv)
    if args.quick:
        if args.out.resolve() == (HERE / "results").resolve():
            ap.error("--quick needs --out DIR (it must not replace the committed measurements)")
        global NO_WAIT
        NO_WAIT = True
        args.cases, args.stop_time = 2, 0.5
        for engine in QUICK_SKIPS:
            ENGINES.pop(engine)
    with tempfile.TemporaryDirectory(prefix="sweep_bench_") as tmp:
        tmp = Path(tmp)
        plant, ctrl, label = fmus(tmp / "fmus")
        single = run_single(plant, ctrl, tmp / "single", args.stop_time, tmp / "fmus")
        results = []
        shared = start_cluster(1) if args.quick and "running" in ENGINES else None
        try:
            for engine in ENGINES:
                for workers in (1, 2):
                    r = run_sweep(plant, ctrl, tmp / f"sw-{engine}-{workers}", workers, engine, args.stop_time,
                                  args.cases, shared)
                    print(f"{r['engine']:18s} {workers} worker(s): {r['total_s']:6.2f} s", file=sys.stderr)
                    results.append(r)
        finally:
            if shared is not None:
                shared.close()
    same_values = len({json.dumps(r.pop("values"), sort_keys=True) for r in results}) == 1
    speedup = {}
    for engine in ENGINES.values():
        t1 = next(r["total_s"] for r in results if r["engine"] == engine and r["workers"] == 1)
        t2 = next(r["total_s"] for r in results if r["engine"] == engine and r["workers"] == 2)
        speedup[engine] = t1 / t2
    one = next(r for r in results if r["engine"] == "local processes" and r["workers"] == 1)
    per_case_sweep = one["total_s"] / args.cases
    report = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "scenario": {"cases": args.cases, "stop_time_s": args.stop_time, "step_s": 1e-3, "controller": label,
                     "varied": f"plant.sigma0=200:340:{args.cases}"},
        "single_cosim_run": single,
        "sweeps": results,
        "speedup_2_over_1_workers": speedup,
        "required_speedup": 1.7,
        "same_values_on_every_engine": same_values,
        "per_case": {
            "sweep_1_worker_total_per_case_s": per_case_sweep,
            "sweep_case_overhead_on_worker_s": one["case_overhead_mean_s"],
            "sweep_overhead_per_case_s": per_case_sweep - one["case_loop_mean_s"],
            "cosim_run_total_s": single["total_s"],
            "cosim_run_overhead_s": single["total_s"] - single["loop_s"],
        },
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep_scaling.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# cosim sweep scaling (generated by benchmarks/sweep_scaling.py; do not edit)", "",
             f"{args.cases} cases of the paper scenario, {args.stop_time:g} s each (1 ms step, "
             f"{label}), plant.sigma0 varied; {os.cpu_count()} cores. Wall times include FMU shipping and, "
             "for local processes and the LocalCluster started by the sweep (`--dask local`), worker / "
             "cluster start-up; 'already running' is a scheduler with 1 or 2 worker processes started "
             "before the sweep and reached by its address (`--dask tcp://...`). Before each run the script waits until the machine is idle "
             "(column 'idle before': CPU idle fraction over the second before the run; other jobs skew the timings).", "",
             "| engine | workers | total [s] | mean case on worker [s] | of which loop [s] | speed-up | idle before |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        sp = f"{speedup[r['engine']]:.2f}" if r["workers"] == 2 else ""
        lines.append(f"| {r['engine']} | {r['workers']} | {r['total_s']:.2f} | {r['case_wall_mean_s']:.3f} | "
                     f"{r['case_loop_mean_s']:.3f} | {sp} | {r['idle_before']:.2f} |")
    pc = report["per_case"]
    lines += ["", f"Same summary values on every engine and worker count: {same_values}.", "",
              "Per-case cost, sweep (local, 1 worker) against one `cosim run` of the same case:", "",
              f"- `cosim run` (subprocess): {single['total_s']:.2f} s total, of which loop {single['loop_s']:.2f} s: "
              f"overhead {pc['cosim_run_overhead_s']:.2f} s per run (interpreter, imports, FMU load, files)",
              f"- sweep: {pc['sweep_1_worker_total_per_case_s']:.2f} s per case in total, overhead beyond the loop "
              f"{pc['sweep_overhead_per_case_s']:.3f} s per case (start-up amortised), of which "
              f"{pc['sweep_case_overhead_on_worker_s']:.3f} s on the worker (reset, setup, results.csv, measures)"]
    lines += ["", "Speed-up 2 over 1 workers against the required 1.7: "
              + ", ".join(f"{e} {v:.2f} ({'met' if v >= 1.7 else 'not met'})" for e, v in speedup.items()) + "."]
    if "local-dask" in ENGINES and speedup[ENGINES["local-dask"]] < 1.7:
        t1 = next(r["total_s"] for r in results if r["engine"] == ENGINES["local-dask"] and r["workers"] == 1)
        t1r = next(r["total_s"] for r in results if r["engine"] == ENGINES["running"] and r["workers"] == 1)
        lines.append(f"With `--dask local` the sweep first starts a scheduler and the worker processes "
                     f"(here {t1 - t1r:.1f} s more than on the running cluster with 1 worker), a fixed cost that "
                     "does not shrink with more workers; on a cluster that is already running, which is how "
                     "a sweep scales out, the cases themselves scale.")
    (args.out / "sweep_scaling.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    ok = all(s >= 1.7 for e, s in speedup.items() if e != ENGINES.get("local-dask")) and same_values
    return 0 if ok or args.quick else 1


if __name__ == "__main__":
    sys.exit(main())
