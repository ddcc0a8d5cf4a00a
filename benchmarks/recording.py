"""What recording a run costs, results.csv against results.npz (issue 33, item 3).

    python benchmarks/recording.py [--repeats 7] [--runs 8] [--long-stop 200] [--out benchmarks/results]

1. **Per row, in-process**: the rows of a paper run (10 s, 10 001 rows of 17 columns, read from
   a results.csv this script writes first) replayed through each recorder into a fresh folder,
   the recorders interleaved, ``--repeats`` times: CPU time of this process per row
   (``time.process_time``, recording and closing: for results.npz its packing at the end) for
   ``CsvRecorder`` formatting its rows itself (what a run does on a machine without an idle
   core), ``CsvRecorder`` handing them to its writer process (this process's CPU time, and the
   writer's own), and ``NpzRecorder``; then what reading the file back costs (the measures,
   ``compute_metrics``, as a sweep case does; the whole file, as ``cosim.load`` does).
2. **The run**: ``cosim run --no-figures`` of the paper scenario with ``--results csv`` (the
   writer process as the machine's load decides, and ``COSIM_RESULTS_WRITER=0``) and
   ``--results npz``, interleaved, ``--runs`` times each: the loop's wall time
   (metrics.json ``wall_time_s``) and the process's CPU time (with its children: the writer).
3. **Memory** (``--long-stop S``, 0 to skip): the peak resident memory of ``cosim run
   --no-figures --results npz`` for ``S`` s against 10 s.

The load average is recorded before every measurement; wall times on a loaded machine include
waiting for a core, CPU times do not. Writes ``recording.json`` and ``recording.md`` into ``--out``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _load() -> float:
    return os.getloadavg()[0]


def _replay(kind: str, rows: list, columns: list, folder: Path) -> tuple[float, float]:
    """(CPU s of this process, CPU s of the writer process) to record ``rows`` with ``kind``."""
    from cosim.recorder import CsvRecorder
    from cosim.results_npz import NpzRecorder
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    env_key = "COSIM_RESULTS_WRITER"
    saved = os.environ.get(env_key)
    os.environ[env_key] = "1" if kind == "csv_writer" else "0"
    try:
        t0 = time.process_time()
        if kind == "npz":
            rec = NpzRecorder(folder / "results.npz", columns, 500)
        else:
            rec = CsvRecorder(folder / "results.csv", columns, 500, expected_rows=len(rows))
        w = len(columns)
        buf = rec.buf
        for row in rows:
            o = rec.next_row()
            buf[o:o + w] = row
            rec.commit()
        rec.close()
        return time.process_time() - t0, rec.writer_cpu_s
    finally:
        if saved is None:
            os.environ.pop(env_key, None)
        else:
            os.environ[env_key] = saved


def per_row(repeats: int, work: Path) -> dict:
    import numpy as np
    import cosim
    from cosim.api import prepare, read_results
    from cosim.metrics import compute_metrics
    run = cosim.run(stop_time=10.0, out=work / "paper", figures=False)
    data = read_results(run.folder / "results.csv")
    columns = list(data.dtype.names)
    rows = np.column_stack([data[c] for c in columns]).tolist()
    kinds = ("csv", "csv_writer", "npz")
    cpu = {k: [] for k in kinds}
    writer = {k: [] for k in kinds}
    loads = []
    for _ in range(repeats):
        for k in kinds:
            loads.append(_load())
            c, wc = _replay(k, rows, columns, work / k)
            cpu[k].append(c)
            writer[k].append(wc)
    same = read_results(work / "npz" / "results.npz")
    identical = all(np.array_equal(same[c].view(np.uint64), data[c].view(np.uint64)) for c in columns)
    spec = prepare().metrics
    reads = {"csv": {"measures": [], "whole": []}, "npz": {"measures": [], "whole": []}}
    for _ in range(repeats):
        for fmt in ("csv", "npz"):
            path = work / fmt / f"results.{fmt}"
            t0 = time.process_time()
            compute_metrics(spec, path)
            t1 = time.process_time()
            read_results(path)
            t2 = time.process_time()
            reads[fmt]["measures"].append(t1 - t0)
            reads[fmt]["whole"].append(t2 - t1)
    n = len(rows)
    return {"rows": n, "columns": len(columns), "repeats": repeats, "identical_values": identical,
            "bytes": {"csv": (work / "csv" / "results.csv").stat().st_size,
                      "npz": (work / "npz" / "results.npz").stat().st_size},
            "cpu_s": cpu, "writer_cpu_s": writer, "load": loads,
            "us_per_row": {k: 1e6 * statistics.median(v) / n for k, v in cpu.items()},
            "us_per_row_best": {k: 1e6 * min(v) / n for k, v in cpu.items()},
            "writer_us_per_row": 1e6 * statistics.median(writer["csv_writer"]) / n,
            "read_back_s": {fmt: {part: statistics.median(v) for part, v in r.items()} for fmt, r in reads.items()}}


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cosim(args: list, env: dict, cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s with its children) of one ``cosim`` command."""
    cpu0, t0 = _child_cpu(), time.perf_counter()
    cp = subprocess.run([sys.executable, "-m", "cosim", *args], env=env, cwd=str(cwd), capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - cpu0
    if cp.returncode != 0:
        raise RuntimeError(f"cosim {' '.join(args)} failed: {cp.stderr[-2000:]}")
    return wall, cpu


def runs(n: int, work: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    variants = {"csv": ([], {}), "csv_no_writer": ([], {"COSIM_RESULTS_WRITER": "0"}), "npz": (["--results", "npz"], {})}
    out = {v: {"loop_s": [], "cpu_s": []} for v in variants}
    loads = []
    _cosim(["run", "--no-figures", "--stop-time", "0.1", "--out", str(work / "warm")], env, work)
    for k in range(n):
        for v, (extra, more) in variants.items():
            folder = work / f"run-{v}-{k}"
            loads.append(_load())
            _, cpu = _cosim(["run", "--no-figures", *extra, "--out", str(folder)], {**env, **more}, work)
            out[v]["loop_s"].append(json.loads((folder / "metrics.json").read_text())["wall_time_s"])
            out[v]["cpu_s"].append(cpu)
            shutil.rmtree(folder)
    return {"runs": n, "load": loads,
            **{v: {**r, "loop_median_s": statistics.median(r["loop_s"]), "cpu_median_s": statistics.median(r["cpu_s"])}
               for v, r in out.items()}}


def memory(long_stop: float, work: Path) -> dict:
    """Peak RSS of a run in a fresh process (its own child of a fresh python, so ru_maxrss is its own)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    code = ("import resource, subprocess, sys\n"
            "subprocess.run([sys.executable, '-m', 'cosim', *sys.argv[1:]], check=True, capture_output=True)\n"
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n")
    out = {}
    for stop in (10.0, float(long_stop)):
        folder = work / f"mem-{stop:g}"
        t0 = time.perf_counter()
        cp = subprocess.run([sys.executable, "-c", code, "run", "--no-figures", "--results", "npz", "--stop-time",
                             repr(stop), "--out", str(folder)], env=env, cwd=str(work), capture_output=True, text=True,
                            check=True)
        out[f"{stop:g}"] = {"peak_rss_mb": int(cp.stdout.split()[-1]) / 1024.0, "wall_s": time.perf_counter() - t0,
                            "npz_bytes": (folder / "results.npz").stat().st_size}
        shutil.rmtree(folder)
    out["ratio"] = out[f"{float(long_stop):g}"]["peak_rss_mb"] / out["10"]["peak_rss_mb"]
    return out


def markdown(d: dict) -> str:
    m = d["machine"]
    p = d["per_row"]
    L = ["# Recording: results.csv against results.npz", "",
         f"Generated by `benchmarks/recording.py` on {m['date']} ({m['cpus']} CPUs, Python {m['python']}); load "
         f"average {m['load_start']:.1f} at the start, {m['load_end']:.1f} at the end; do not edit.", "",
         f"## Per row, in-process ({p['rows']} rows of {p['columns']} columns: a 10 s paper run; median of "
         f"{p['repeats']} interleaved replays, CPU time)", "",
         "| recorder | this process [us/row] | best [us/row] | writer process [us/row] | file [bytes] |",
         "| --- | --- | --- | --- | --- |",
         f"| `results.csv`, rows formatted by the loop's process (no idle core) | {p['us_per_row']['csv']:.2f} | "
         f"{p['us_per_row_best']['csv']:.2f} | | {p['bytes']['csv']} |",
         f"| `results.csv`, rows handed to the writer process (an idle core) | {p['us_per_row']['csv_writer']:.2f} | "
         f"{p['us_per_row_best']['csv_writer']:.2f} | {p['writer_us_per_row']:.2f} | {p['bytes']['csv']} |",
         f"| `results.npz` (`--results npz`; packed at the end, included) | {p['us_per_row']['npz']:.2f} | "
         f"{p['us_per_row_best']['npz']:.2f} | | {p['bytes']['npz']} |", "",
         f"The values read back from both files are {'identical to the bit' if p['identical_values'] else 'DIFFERENT'}."
         f" Load average during these replays: {min(p['load']):.1f} to {max(p['load']):.1f}.", "",
         "Reading the file back (median CPU time):", "",
         "| | `results.csv` [s] | `results.npz` [s] |", "| --- | --- | --- |",
         f"| the measures (`compute_metrics`, what a sweep case does) | {p['read_back_s']['csv']['measures']:.4f} | "
         f"{p['read_back_s']['npz']['measures']:.4f} |",
         f"| the whole file (`cosim.load`) | {p['read_back_s']['csv']['whole']:.4f} | "
         f"{p['read_back_s']['npz']['whole']:.4f} |", ""]
    r = d.get("runs")
    if r:
        L += [f"## The run (`cosim run --no-figures`, paper scenario, 10 000 steps; median of {r['runs']} interleaved "
              "runs)", "",
              "| results | loop wall [s] | us per step | process CPU with children [s] |", "| --- | --- | --- | --- |"]
        for v, label in (("csv", "`results.csv` (writer as the load decides)"),
                         ("csv_no_writer", "`results.csv`, `COSIM_RESULTS_WRITER=0`"),
                         ("npz", "`results.npz`")):
            L.append(f"| {label} | {r[v]['loop_median_s']:.3f} | {1e6 * r[v]['loop_median_s'] / 10000:.1f} | "
                     f"{r[v]['cpu_median_s']:.2f} |")
        L += ["", f"Load average before these runs: {min(r['load']):.1f} to {max(r['load']):.1f} "
              f"(median {statistics.median(r['load']):.1f}) on {m['cpus']} CPUs.", ""]
    mem = d.get("memory")
    if mem:
        long_key = [k for k in mem if k not in ("10", "ratio")][0]
        L += ["## Memory", "",
              f"Peak resident memory of `cosim run --no-figures --results npz`: {mem['10']['peak_rss_mb']:.1f} MB for "
              f"10 s, {mem[long_key]['peak_rss_mb']:.1f} MB for {long_key} s ({mem[long_key]['npz_bytes']} bytes of "
              f"results.npz): ratio {mem['ratio']:.3f}.", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--runs", type=int, default=8, help="runs of cosim run per variant (0: skip)")
    ap.add_argument("--long-stop", type=float, default=200.0, help="stop time of the memory run (0: skip)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_recording_"))
    d = {"machine": {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
                     "python": platform.python_version(), "load_start": _load()}}
    try:
        d["per_row"] = per_row(a.repeats, work)
        if a.runs:
            d["runs"] = runs(a.runs, work)
        if a.long_stop:
            d["memory"] = memory(a.long_stop, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    d["machine"]["load_end"] = _load()
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "recording.json").write_text(json.dumps(d, indent=2) + "\n")
    (a.out / "recording.md").write_text(markdown(d))
    print((a.out / "recording.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
