"""What a user waits for: whole-process times of ``cosim run`` and ``cosim bench``, before and after.

    python benchmarks/process_times.py --before-python PY --before-src DIR --before-fmu-dir DIR
                                       [--after-python PY --after-src DIR --after-fmu-dir DIR]
                                       [--repeats 5] [--bench] [--skip-identical] [--out benchmarks/results]

Each side ("before": the sources in ``--before-src`` run by ``--before-python`` with FMUs
built by those sources into ``--before-fmu-dir``; "after": this tree, ``sys.executable``
and ``$COSIM_FMU_DIR``, or the ``--after-*`` ones, e.g. a ``git archive`` of a commit
when the working tree holds other work) runs as a fresh ``python -m cosim`` process, the
FMUs already built (a warm-up run of each side builds them if needed) and the sources'
bytecode cached (``PYTHONDONTWRITEBYTECODE`` unset, as after an installation):

1. ``cosim run`` (the paper scenario, AFSMC, figures on) and ``cosim run --no-figures``,
   interleaved (before, after, before, after...), ``--repeats`` times each: median wall
   time of the process and median CPU time (user + system, of the process and its
   children: the figure worker, its forked helper and the results writer); the
   co-simulation loop's own wall time (metrics.json ``wall_time_s``) with figures and
   without (do the figure workers slow the loop?); before each run the machine's load:
   the 1-minute load average and the tasks that want a CPU besides this one
   (``cosim.processes.idle_cpus``: what decides whether a figure worker and a results
   writer are started);
2. unless ``--skip-identical``: the paper run of every controller (``--controller
   afsmc|smc|pid --no-figures``) on both sides: are the ``results.csv`` files identical,
   byte for byte?
3. with ``--bench``: ``cosim bench --controller afsmc --suite standard --seeds test
   --workers 2 --no-figures --no-progress`` once per side (long: 75 cases x 3
   controllers x 30 s).

Other jobs may load the machine: the numbers are relative (both sides in one run,
interleaved), and the load is recorded. Writes ``process_times.json`` and
``process_times.md`` into ``--out``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd: list, env: dict, cwd: Path) -> tuple:
    """(wall [s], CPU [s] of the process and its children) of one command; fails loudly."""
    cpu0, t0 = _child_cpu(), time.perf_counter()
    cp = subprocess.run(cmd, env=env, cwd=str(cwd), capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - cpu0
    if cp.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({cp.returncode}): {cp.stderr[-2000:]}")
    return wall, cpu


class Side:
    def __init__(self, name: str, python: str, src: Path, fmu_dir: Path):
        self.name, self.python, self.src, self.fmu_dir = name, python, Path(src), Path(fmu_dir)
        # bytecode of the sources cached as an installation has it (PYTHONDONTWRITEBYTECODE off)
        self.env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        self.env.update(COSIM_FMU_DIR=str(fmu_dir), PYTHONPATH=str(src))

    def cosim(self, *args) -> list:
        return [self.python, "-m", "cosim", *args]


def load_now() -> dict:
    """The machine's load as a run starts: the 1-minute load average and the CPUs that
    ``cosim.processes.idle_cpus`` finds idle (usable CPUs minus the tasks that want one)."""
    from cosim.processes import idle_cpus
    return {"loadavg_1min": os.getloadavg()[0], "idle_cpus": idle_cpus()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before-python", required=True)
    ap.add_argument("--before-src", type=Path, required=True)
    ap.add_argument("--before-fmu-dir", type=Path, required=True)
    ap.add_argument("--after-python", default=sys.executable)
    ap.add_argument("--after-src", type=Path, default=ROOT, help="default: this tree")
    ap.add_argument("--after-fmu-dir", type=Path, help="default: $COSIM_FMU_DIR or the user's FMU cache")
    ap.add_argument("--skip-identical", action="store_true",
                    help="do not compare the results.csv of every controller (item 2)")
    ap.add_argument("--estimator-case", action="store_true",
                    help="also compare the before side's AFSMC with the after side's --set controller.estimator=0 "
                         "(a before commit older than issue 19)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--bench", action="store_true", help="also time cosim bench --suite standard --seeds test")
    ap.add_argument("--bench-only", action="store_true",
                    help="only time cosim bench (item 3), added to the process_times.json already in --out")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)
    from cosim.build import default_fmu_dir
    sides = [Side("before", a.before_python, a.before_src, a.before_fmu_dir),
             Side("after", a.after_python, a.after_src, a.after_fmu_dir or default_fmu_dir())]
    commit = _commit(a.before_src)
    work = Path(tempfile.mkdtemp(prefix="perf_process_"))
    if a.bench_only:
        d = json.loads((a.out / "process_times.json").read_text())
        d["cosim_bench"] = _bench(sides, work)
        d["cosim_bench"].update(load_average=list(os.getloadavg()), before_commit=commit)
        return _write(d, a.out)
    d = {"machine": {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
                     "python": platform.python_version(), "load_average_start": list(os.getloadavg())},
         "before_commit": commit, "repeats": a.repeats,
         "after_commit": _commit(a.after_src) if a.after_src.resolve() != ROOT else ""}
    for s in sides:                                   # warm-up: builds the FMUs if needed
        timed(s.cosim("run", "--no-figures", "--stop-time", "0.1", "--out", str(work / f"warm-{s.name}")),
              s.env, work)
    # (name, options, environment): the figures as the machine's load decides (a worker when a CPU
    # is idle at the start, else drawn in-process after the loop), the worker forced (what a quiet
    # machine decides), no figures
    variants = (("figures", [], {}), ("figures_worker", [], {"COSIM_FIGURE_WORKERS": "1"}),
                ("no_figures", ["--no-figures"], {}))
    runs = {s.name: {v: [] for v, _, _ in variants} for s in sides}
    loops = {s.name: {v: [] for v, _, _ in variants} for s in sides}
    loads = []
    for k in range(a.repeats):
        for variant, extra, env in variants:
            for s in sides:
                out = work / f"{s.name}-{variant}-{k}"
                loads.append(load_now())
                runs[s.name][variant].append(timed(s.cosim("run", *extra, "--out", str(out)), {**s.env, **env},
                                                   work))
                loops[s.name][variant].append(json.loads((out / "metrics.json").read_text())["wall_time_s"])
    d["cosim_run"] = {
        s.name: {v: {"wall_s": statistics.median(w for w, _ in r), "cpu_s": statistics.median(c for _, c in r),
                     "runs": r} for v, r in runs[s.name].items()} for s in sides}
    d["loop_wall_s"] = {s.name: {"median": statistics.median(sum(loops[s.name].values(), [])),
                                 **{v: {"median": statistics.median(r), "runs": r} for v, r in loops[s.name].items()}}
                        for s in sides}
    d["load"] = {"runs": loads, "loadavg_1min_median": statistics.median(x["loadavg_1min"] for x in loads),
                 "share_with_an_idle_cpu": sum(x["idle_cpus"] >= 1.0 for x in loads) / len(loads)}
    if a.skip_identical:
        _keep_bench(d, a.out)
        d["machine"]["load_average_end"] = list(os.getloadavg())
        return _write(d, a.out)
    same = {}
    cases = {"afsmc": ([], []), "smc": ([], []), "pid": ([], [])}
    if a.estimator_case:
        # the after side's AFSMC with estimator = 0 too: the paper's friction rules, the law of commits
        # before issue 19 (the default since then identifies the friction part instead)
        cases["afsmc (after: --set controller.estimator=0)"] = ([], ["--set", "controller.estimator=0"])
    for controller, (before_extra, after_extra) in cases.items():
        files = []
        for s in sides:
            out = work / f"{s.name}-{controller.split()[0]}-{len(same)}"
            extra = after_extra if s.name == "after" else before_extra
            timed(s.cosim("run", "--controller", controller.split()[0], *extra, "--no-figures", "--out", str(out)),
                  s.env, work)
            files.append((out / "results.csv").read_bytes())
        same[controller] = {"identical": files[0] == files[1], "bytes": [len(f) for f in files]}
        if files[0] != files[1]:
            a_lines, b_lines = files[0].splitlines(), files[1].splitlines()
            same[controller]["rows_differing"] = sum(x != y for x, y in zip(a_lines, b_lines))
    d["results_identical"] = same
    if a.bench:
        d["cosim_bench"] = _bench(sides, work)
        d["cosim_bench"]["before_commit"] = commit
    else:                         # the last measured bench (minutes long) is kept, with its date
        _keep_bench(d, a.out)
    d["machine"]["load_average_end"] = list(os.getloadavg())
    return _write(d, a.out)


def _keep_bench(d: dict, out: Path) -> None:
    """The last measured ``cosim bench`` (minutes long) of ``out/process_times.json``, kept with
    its date and the before commit it was measured against."""
    old = out / "process_times.json"
    if old.exists():
        prev_d = json.loads(old.read_text())
        prev = prev_d.get("cosim_bench")
        if prev is not None:
            prev.setdefault("before_commit", prev_d.get("before_commit", ""))
            d["cosim_bench"] = prev


def _commit(src: Path) -> str:
    """The commit of the sources in ``src``: a checkout's HEAD, or the first line of a file
    ``.commit`` in a folder extracted from ``git archive`` (written by who extracted it); ''
    if neither."""
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=str(src), capture_output=True,
                          text=True).stdout.strip() if (Path(src) / ".git").exists() else \
        (Path(src) / ".commit").read_text().strip() if (Path(src) / ".commit").exists() else ""


def _bench(sides, work: Path) -> dict:
    """Item 3: one ``cosim bench`` per side (before first), wall and CPU time."""
    bench = {}
    for s in sides:
        out = work / f"bench-{s.name}"
        wall, cpu = timed(s.cosim("bench", "--controllers", "afsmc", "--suite", "standard", "--seeds", "test",
                                  "--workers", "2", "--no-figures", "--no-progress", "--out", str(out)),
                          s.env, work)
        bench[s.name] = {"wall_s": wall, "cpu_s": cpu}
    bench["date"] = time.strftime("%Y-%m-%d %H:%M")
    return bench


def _write(d: dict, out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    (out / "process_times.json").write_text(json.dumps(d, indent=2) + "\n")
    (out / "process_times.md").write_text(markdown(d))
    print((out / "process_times.md").read_text())
    return 0


def _label(commit: str) -> str:
    """A commit as the report names it: a hash shortened, a description (a .commit file) whole."""
    return f"commit `{commit[:7]}`" if " " not in commit.strip() else commit.strip()


def markdown(d: dict) -> str:
    r = d["cosim_run"]
    b, a = r["before"], r["after"]
    L = ["# Whole-process times of `cosim`, before and after", "",
         f"Generated by `benchmarks/process_times.py` on {d['machine']['date']} ({d['machine']['cpus']} CPUs, "
         f"Python {d['machine']['python']}, load average {d['machine']['load_average_start'][0]:.1f} at the start, "
         f"{d['machine']['load_average_end'][0]:.1f} at the end: other jobs were running). Before: commit "
         f"`{d['before_commit'][:7]}`, its FMUs built by its own sources; "
         + (f"after: {_label(d['after_commit'])}; " if d.get("after_commit") else "")
         + "both sides in one run, interleaved, "
         f"median of {d['repeats']}; FMUs already built.", "",
         "| command | before wall [s] | after wall [s] | after / before | before CPU [s] | after CPU [s] |",
         "| --- | --- | --- | --- | --- | --- |"]
    for v, label in (("figures", "`cosim run` (paper, AFSMC, figures on)"),
                     ("figures_worker", "the same, `COSIM_FIGURE_WORKERS=1` (a figure worker whatever the load)"),
                     ("no_figures", "`cosim run --no-figures`")):
        if v not in a:
            continue
        L.append(f"| {label} | {b[v]['wall_s']:.2f} | {a[v]['wall_s']:.2f} | {a[v]['wall_s'] / b[v]['wall_s']:.2f} | "
                 f"{b[v]['cpu_s']:.2f} | {a[v]['cpu_s']:.2f} |")
    cb = d.get("cosim_bench")
    bench_apart = cb is not None and cb.get("before_commit", d["before_commit"])[:7] != d["before_commit"][:7]
    if cb is not None and not bench_apart:
        L.append(f"| `cosim bench --controller afsmc --suite standard --seeds test --workers 2` | "
                 f"{cb['before']['wall_s']:.1f} | {cb['after']['wall_s']:.1f} | "
                 f"{cb['after']['wall_s'] / cb['before']['wall_s']:.2f} | {cb['before']['cpu_s']:.1f} | "
                 f"{cb['after']['cpu_s']:.1f} |")
    lw = d.get("loop_wall_s", {})
    if "figures" in lw.get("after", {}):
        L += ["", "The co-simulation loop of these runs (metrics.json `wall_time_s`, FMI backend, results.csv "
              f"recorded; median of the {len(lw['after']['figures']['runs'])} runs of each side and variant), with "
              "figures (the figure worker, if started, warming up beside it) and without:", "",
              "| side | loop with figures [s] | with / without | loop, a worker forced [s] | with / without | "
              "loop with `--no-figures` [s] |", "| --- | --- | --- | --- | --- | --- |"]
        for side in ("before", "after"):
            f, n = lw[side]["figures"]["median"], lw[side]["no_figures"]["median"]
            fw = lw[side].get("figures_worker", {}).get("median")
            forced = f"| {fw:.3f} | {fw / n:.2f} " if fw is not None else "| | "
            L.append(f"| {side} | {f:.3f} | {f / n:.2f} {forced}| {n:.3f} |")
        ld = d.get("load")
        if ld:
            L += ["", f"Load before the runs: 1-minute load average {ld['loadavg_1min_median']:.1f} (median; between "
                  f"{min(x['loadavg_1min'] for x in ld['runs']):.1f} and {max(x['loadavg_1min'] for x in ld['runs']):.1f})"
                  f" on {d['machine']['cpus']} CPUs; an idle CPU (`cosim.processes.idle_cpus() >= 1`, what starts a "
                  f"figure worker and a results writer) before {ld['share_with_an_idle_cpu']:.0%} of the runs."]
    elif "loop_wall_s" in d:
        lb, la = d["loop_wall_s"]["before"]["median"], d["loop_wall_s"]["after"]["median"]
        L += ["", f"The co-simulation loop of these runs (metrics.json `wall_time_s`, FMI backend, results.csv "
              f"recorded; median of all {len(d['loop_wall_s']['after']['runs'])} runs of each side): before "
              f"{lb:.3f} s, after {la:.3f} s, after / before = {la / lb:.2f}."]
    if "results_identical" in d:
        L += ["", "Paper run of every controller (`--no-figures`): `results.csv` of after against before:", ""]
        for c, s in d["results_identical"].items():
            L.append(f"- {c}: " + ("identical bytes" if s["identical"] else
                                   f"DIFFERENT ({s.get('rows_differing', '?')} rows differ)"))
    if cb is not None:
        when = f" on {cb['date']}" if cb.get("date") else ""
        if bench_apart:
            L += ["", f"`cosim bench --controller afsmc --suite standard --seeds test --workers 2`, measured{when} "
                  f"against commit `{cb['before_commit'][:7]}` (not rerun with these runs): "
                  f"{cb['before']['wall_s']:.1f} s before, {cb['after']['wall_s']:.1f} s after "
                  f"({cb['after']['wall_s'] / cb['before']['wall_s']:.2f})."]
        L += ["", f"`cosim bench` ran once per side{when}, one after the other (before first; a run of several "
              "minutes on two workers, so the load may differ between the two); its CPU column is the parent "
              "process's alone (the cases run in worker processes)."]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
