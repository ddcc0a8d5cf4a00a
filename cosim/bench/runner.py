"""``cosim bench``: run controllers through a scenario suite and write a scorecard
(``run_bench(BenchOptions(...))``; the options are parsed in cosim.cli, ``cosim.benchmark``
of the Python API fills them too).

Usage::

    cosim bench --controllers afsmc smc pid my_controller.fmu --suite standard --seeds test
    cosim bench --controllers afsmc --suite robustness --workers 2 --out runs/bench-rob
    cosim bench --controllers afsmc --suite standard --seeds train --out runs/b --resume

Every case of the suite (:mod:`cosim.bench.suite`) is run once per controller for
``--stop-time`` seconds (default 30) through the sweep engine (local worker processes or
a Dask cluster); the baselines smc and pid are run too unless ``--baselines`` says
otherwise. Measures over the paper window and the converged window
(:mod:`cosim.bench.plan`); scorecard columns in :mod:`cosim.bench.scorecard`.

Output folder (``--out``, default a new folder ``runs/bench-<suite>-<time>[-n]``, created
atomically so two benchmarks started at once never share one): ``runs.csv`` (one row
per finished run, appended and flushed as runs end: ``--resume`` skips them),
``bench.json`` (suite, seeds, windows, controllers, FMU digests, every case's sources),
``scorecard.csv``, ``scorecard.md``, ``ratios.png``, ``cases_paper.png``,
``cases_converged.png``; every file but runs.csv is written under a temporary name and
renamed into place (cosim.output). A folder that already holds a runs.csv is refused
unless ``--resume`` (and a resume whose settings differ from bench.json's ``settings`` is
refused with what differs); a folder holding other output (a run, a comparison, a sweep)
or files that are not a benchmark is refused (``cosim.output.check_study_folder``).

Exit codes: 0 the suite ran (failed runs are data, listed in scorecard.md); 2 input
refused before any run (one line: unknown suite, bad seeds, a controller file that is
missing, not an FMU or without the controller interface); 130 interrupted (finished
runs are kept: rerun with ``--resume``).
"""
from __future__ import annotations

import contextlib
import datetime
import json
import re
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..arguments import caller_words
from ..errors import ConfigError, suggest, warn
from ..output import (atomic_write_text, check_fmu_dir, check_study_folder, check_writable_folder, claimed, new_folder,
                      remove_stale)
from .plan import BASELINES, DEFAULT_STOP_TIME, BenchPlan
from .scorecard import MEASURES, WINDOWS, build_rows, make_figures, measure_columns, write_csv, write_markdown
from .suite import suite_names

RUN_COLUMNS = ["case_id", "case", "controller", "status", "message", "wall_time_s", "loop_time_s", "worker",
               *measure_columns()]


@dataclass
class BenchOptions:
    """What a benchmark runs and where (the options of ``cosim bench``, parsed in cosim.cli;
    the Python API's ``cosim.benchmark`` fills the same fields). ``controller`` is a list of
    items, each a name, an .fmu path or a comma-separated list of them; ``baselines`` a
    comma-separated text (``none`` for none)."""
    controller: list = field(default_factory=list)
    suite: str = "standard"
    seeds: str = "train"
    stop_time: float = DEFAULT_STOP_TIME
    baselines: str = ",".join(BASELINES)
    workers: int | None = None
    dask: str | None = None
    connect_timeout: float = 5.0
    out: Any = None
    resume: bool = False
    fmu_dir: Any = None
    no_figures: bool = False
    no_progress: bool = False
    fmi: int = 2

    @classmethod
    def from_namespace(cls, ns) -> "BenchOptions":
        """The fields of an ``argparse`` namespace (other attributes ignored)."""
        return cls(**{f.name: getattr(ns, f.name) for f in fields(cls) if hasattr(ns, f.name)})


@dataclass
class BenchOutcome:
    """What a finished (or interrupted) benchmark left: its folder and scorecard rows."""
    out: Path
    rows: list = field(default_factory=list)
    failed: int = 0
    figures: list = field(default_factory=list)
    interrupted: bool = False


def _hms(s: float) -> str:
    s = int(round(max(0.0, s)))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


def _engine():
    """The sweep engine's pieces bench runs on: (Summary, run_local, run_dask, dask_client)."""
    from ..sweep.runner import Summary
    from ..sweep.execute import dask_client, run_dask, run_local
    return Summary, run_local, run_dask, dask_client


class BenchProgress:
    """One status line on stderr: bar, runs done/total, failed, elapsed, time left; rewritten
    in place on a terminal, a line every 5 s at most in a log."""

    def __init__(self, total: int, enabled: bool = True, width: int = 24):
        self.total, self.enabled, self.width = total, enabled, width
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self._last = 0.0
        self.render(force=True)

    def update(self, ok: bool, label: str = "") -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        self.label = label
        self.render(force=self.done == self.total)

    def line(self) -> str:
        el = time.perf_counter() - self.start
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * self.width))
        left = f"~{_hms(el / self.done * (self.total - self.done))} left" if self.done else "time left: ?"
        return (f"bench [{bar:<{self.width}}] {self.done}/{self.total} runs, {self.failed} failed, "
                f"{_hms(el)} elapsed, {left}")

    def render(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            print("\r" + self.line() + "\033[K", end="", file=sys.stderr, flush=True)
        elif force or now - self._last >= 5.0:
            print(self.line(), file=sys.stderr, flush=True)
            self._last = now

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr, flush=True)


def _baselines(text: str) -> list[str]:
    if text.strip().lower() in ("", "none"):
        return []
    items = [b.strip().lower() for b in text.split(",") if b.strip()]
    for b in items:
        if b not in ("afsmc", "smc", "pid"):
            raise ConfigError(f"--baselines {text!r}: {b!r} is not a built-in controller (afsmc, smc, pid) or 'none'")
    return list(dict.fromkeys(items))


def _write_json(path: Path, data) -> None:
    """Indented JSON with lists of numbers kept on one line (the cases' sources stay readable)."""
    text = json.dumps(data, indent=2, default=str)
    # a real newline after '[' only occurs in the layout (never inside a JSON string)
    text = re.sub(r"\[\n\s*([-+0-9.eE,\s]+?)\n\s*\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text)
    atomic_write_text(path, text + "\n")


def _print_summary(plan, rows, echo) -> None:
    from .scorecard import summary
    stats = summary(rows, list(plan.controllers), plan.baselines)
    for win in WINDOWS:
        echo(f"{win} window [{plan.windows[win][0]:g}, {plan.windows[win][1]:g}] s, median (worst):")
        for lab, s in stats.items():
            parts = [f"rms {s[f'{win}_rms_tracking_error'][0]:.3g} ({s[f'{win}_rms_tracking_error'][1]:.3g}) rad",
                     f"TV {s[f'{win}_control_tv_per_s'][0]:.3g} ({s[f'{win}_control_tv_per_s'][1]:.3g}) V/s"]
            for b in plan.baselines:
                if b != lab:
                    r = s[f"{win}_rms_vs_{b}"]
                    parts.append(f"rms/{b} {r[0]:.3g} ({r[1]:.3g})")
            fails = f", {s['failed']} failed" if s["failed"] else ""
            echo(f"  {lab:10s} {s['ok']}/{s['runs']} ok{fails}: " + ", ".join(parts))


def run_bench(args: BenchOptions, echo=None) -> BenchOutcome:
    """Run the benchmark described by ``args`` (BenchOptions); ConfigError for refused input.

    ``echo(line)`` gets the lines ``cosim bench`` prints on stdout (None: silent); the
    progress line (unless ``no_progress``) goes to stderr; the scenario parameters a
    controller does not have are each a CosimWarning, issued before the first line is echoed. An interrupted benchmark returns
    with ``interrupted`` set (its finished runs kept in runs.csv)."""
    echo = echo or (lambda line: None)
    Summary, run_local, run_dask, dask_client = _engine()
    from ..sweep.runner import check_engine_options
    workers = check_engine_options(args.workers, args.connect_timeout)
    if args.resume and args.out is None:     # it started a new benchmark in a new folder
        raise ConfigError("--resume needs --out DIR: the folder of the benchmark to continue")
    if args.suite not in suite_names():
        raise ConfigError(f"--suite {args.suite!r}: unknown suite{suggest(args.suite, suite_names())}")
    if args.out is not None and str(args.out).strip() == "":
        raise ConfigError("--out '': an empty path; give a folder (default: a new folder in runs/)")
    out = Path(args.out).absolute() if args.out is not None else None
    if out is not None and out.exists() and not out.is_dir():
        raise ConfigError(f"--out {args.out!r}: exists and is not a folder")
    args.fmu_dir = check_fmu_dir(args.fmu_dir)
    from ..sweep.runner import check_fmi
    plan = BenchPlan(args.controller, args.suite, args.seeds, args.stop_time, _baselines(args.baselines),
                     fmu_dir=args.fmu_dir, fmi=check_fmi(args.fmi))
    stem = f"bench-{plan.suite}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    # a default folder is new: nothing to check; it is created once the input is accepted
    runs_csv = out / "runs.csv" if out is not None else None
    bench_json = out / "bench.json" if out is not None else None
    from ..sweep.runner import check_resume
    if out is not None:
        check_study_folder(out, "benchmark")    # not into a run, a comparison or a sweep
    check_resume(runs_csv, bench_json, plan.digest(), args.resume, "benchmark",
                 "another benchmark (suite, seeds, stop time, controllers or FMUs differ)", plan.settings(),
                 plan.fmi)
    client = cluster = None
    if args.dask:
        client, cluster = dask_client(args.dask, min(workers, max(1, len(plan.runs))), args.connect_timeout)
    claim = contextlib.ExitStack()
    try:
        if out is None:     # a new folder of a unique name, created atomically
            out = new_folder(Path("runs").absolute(), stem)
            runs_csv, bench_json = out / "runs.csv", out / "bench.json"
        else:
            check_writable_folder("--out", out)
            claim.enter_context(claimed(out))    # one command at a time writes into --out
            check_study_folder(out, "benchmark")
            check_resume(runs_csv, bench_json, plan.digest(), args.resume, "benchmark",
                         "another benchmark (suite, seeds, stop time, controllers or FMUs differ)",
                         plan.settings(), plan.fmi)   # again, claimed
            remove_stale(out)          # temporary files of a killed earlier run of this command
        store = Summary(runs_csv, RUN_COLUMNS, args.resume)
        _write_json(bench_json, plan.describe())
        runnable = [r for r in plan.runs if r.system is not None]
        todo = {r.run_id for r in runnable if r.run_id not in store.rows}
        skipped = len(plan.runs) - len(runnable)
        engine = f"Dask {args.dask}" if args.dask else f"{min(workers, max(1, len(todo)))} local worker processes"
        for note in dict.fromkeys(plan.notes):     # input accepted: a CosimWarning each, in the caller's words
            warn(caller_words(f"{note} (run without them; the runs' message in scorecard.csv says so)",
                              "controllers"))
        echo(f"bench {plan.suite}: {len(plan.cases)} cases x {len(plan.controllers)} controllers "
              f"({', '.join(plan.controllers)}), {len(runnable) - len(todo)} runs already in runs.csv, "
              f"{len(todo)} to run on {engine}" + (f", {skipped} skipped" if skipped else "") + f"; output {out}")
        progress = BenchProgress(len(todo), enabled=not args.no_progress)
        by_id = {r.run_id: r for r in plan.runs}

        def on_result(res: dict) -> None:
            run = by_id[res["case_id"]]
            row = {"case_id": run.run_id, "case": run.case.name, "controller": run.controller,
                   "status": res["status"], "message": res.get("message", ""),
                   "wall_time_s": res.get("wall_time_s"), "loop_time_s": res.get("loop_time_s"),
                   "worker": res.get("worker", "")}
            for win, measures in (res.get("windows") or {}).items():
                for m in MEASURES:
                    row[f"{win}_{m}"] = measures.get(m)
            store.append(row)
            progress.update(res["status"] == "ok")

        try:
            tasks = plan.tasks(todo)
            if tasks:
                blob = plan.blob()
                if client is not None:
                    run_dask(client, blob, tasks, on_result)
                else:
                    run_local(blob, tasks, min(workers, len(tasks)), on_result)
        except KeyboardInterrupt:
            progress.close()
            store.close()
            print(f"cosim: bench interrupted; {len(store.rows)} finished runs are in {runs_csv}; "
                  f"rerun with --resume to run the other ones", file=sys.stderr)
            return BenchOutcome(out, interrupted=True)
        progress.close()
        store.finish([r.run_id for r in plan.runs])
        rows = build_rows(plan, store.rows)
        write_csv(rows, plan.baselines, out / "scorecard.csv")
        figures = [] if args.no_figures else make_figures(plan, rows, out)
        write_markdown(plan, rows, out / "scorecard.md", figures)
        _print_summary(plan, rows, echo)
        failed = sum(r["status"] not in ("ok", "skipped") for r in rows)
        echo(f"written: {out / 'scorecard.csv'}, {out / 'scorecard.md'}"
             + (f", {len(figures)} figures" if figures else "") + (f" ({failed} runs failed)" if failed else ""))
        return BenchOutcome(out, rows, failed, figures)
    finally:
        claim.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
