"""``cosim sweep``: a parameter study, each case a full co-simulation with the measures
of docs/design.md section 5, on local worker processes or a Dask cluster
(``run_sweep(SweepOptions(...))``; the options are parsed in cosim.cli, and
``cosim.parameter_sweep`` of the Python API fills them too).

Usage (see ``cosim sweep --help``)::

    cosim sweep --grid plant.sigma0=200,260,320 --grid source.2.amplitude=0:20:5
    cosim sweep --grid controller.eta=1e-5:1e-3:log5 --controllers afsmc
    cosim sweep --random plant.F_c=uniform:2:3 --samples 100 --seed 1 --controllers afsmc,smc
    cosim sweep --study robustness --dask tcp://scheduler:8786
    cosim sweep --study robustness --out runs/rob --resume
    cosim sweep --scenario actuator_limit --controllers afsmc,pid --grid plant.J=0.8,1,1.2

A scenario (``--scenario NAME``, or a scenario file as ``--system`` or as a study's
``system``) is the base system, and its controller parameters are set on every
controller the sweep runs: each case runs what ``cosim run`` with the same base,
controller and ``--set`` runs.

Names and value syntax: see ``cosim.sweep.design`` (``inst.param``, ``source.N.field``;
``a,b,c``, ``a:b:N``, ``a:b:logN``; ``uniform:LO:HI``, ``normal:MEAN:STD``,
``loguniform:LO:HI``). Study files (``--study NAME`` = ``cosim/studies/NAME.toml``, or a
path) hold the same things as TOML::

    name = "robustness"            # free text
    system = "paper"               # built-in system name or a system file (relative to the study)
    plant = "my.fmu"               # optional plant FMU
    controllers = ["afsmc", "smc"] # or controller = "afsmc"; names or .fmu paths
    stop_time = 10.0               # optional overrides of the system's experiment
    step = 1e-3
    algorithm = "gauss-seidel"
    window_start = 2.0             # metrics window start [s]
    samples = 100                  # Monte Carlo samples (needs [random])
    seed = 1
    [sets]                         # fixed values, as --set
    "plant.sigma1" = 2.5
    [grid]                         # axes of the full grid
    "plant.F_c" = [1.5, 2.5, 4.0]  # or "1.5:4:6", "1e-5:1e-3:log5", "1,2,3"
    [random]
    "plant.sigma0" = "uniform:200:320"

Command-line options override the study (a ``--grid``/``--random`` of a name the study
also varies replaces it).

Output folder (``--out``, default ``runs/sweep-<study>-<time>``):
``summary.csv`` -- one row per case: ``case_id``, ``controller`` (if controllers are
given), one column per varied parameter named as given, the six measures, ``status``
(ok / failed), ``message``, ``wall_time_s`` (the whole case on its worker: start-up of the
instances, loop, measures), ``loop_time_s`` (the stepping loop alone, as metrics.json's
wall_time_s), ``worker`` (host:pid) and ``attempts``. Rows are appended and flushed as
cases finish (completion order); when the sweep ends the file is rewritten in design
order. ``sweep.json`` -- the study (systems, FMU digests, cases, and ``settings``: what a
``--resume`` must match, named in its refusal when it differs). Figures: measure
against the parameter (one varied parameter), heat maps (two-parameter grid),
histograms (any random parameter), drawn by a process started with the sweep, which
imports matplotlib while the cases run (``cosim.sweep.figure_process``; in this process
where that would not save time). ``runs/<case_id>/`` with ``--keep-runs``. A folder that holds
other output (a run, a comparison, a benchmark) or files that are not a sweep is refused
(``cosim.output.check_study_folder``).

Exit codes: 0 the sweep ran (failed cases are data, recorded with their message; the
count is printed); 2 input refused before any case ran (one line); 130 interrupted
(finished cases are in summary.csv: rerun with ``--resume``).
"""
from __future__ import annotations

import contextlib
import csv
import datetime
import hashlib
import io
import json
import math
import os
import sys
import time
import zlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import ConfigError, warn
from ..output import (atomic_target, atomic_write_bytes, atomic_write_text, check_fmu_dir, check_writable_folder,
                      check_study_folder, claimed, new_folder, remove_stale)
from .design import (Axis, Design, Distribution, RandomParam, Study, apply_params, check_param_name, load_study,
                     parse_assignment, parse_set_value, parse_values)
from .execute import MEASURES
from .plots import make_figures

CONTROLLERS = {"afsmc": "AFSMC", "smc": "SMC", "pid": "PID"}
ENV_CRASH = "COSIM_SWEEP_TEST_CRASH"                 # "index:marker" (tests only)
ENV_INTERRUPT = "COSIM_SWEEP_TEST_INTERRUPT_AFTER"   # "K" (tests only)


# ---------------------------------------------------------------------- options
@dataclass
class SweepOptions:
    """What a sweep runs and where (the options of ``cosim sweep``, parsed in cosim.cli;
    the Python API's ``cosim.parameter_sweep`` fills the same fields). ``sets``, ``grid`` and
    ``random`` hold ``NAME=VALUE`` texts as on the command line; ``controller`` is a
    comma-separated list."""
    study: str | None = None
    system: str | None = None
    scenario: str | None = None
    plant: str | None = None
    controller: str | None = None
    sets: list = field(default_factory=list)
    stop_time: float | None = None
    step: float | None = None
    algorithm: str | None = None
    window_start: float | None = None
    fmu_dir: Any = None
    grid: list = field(default_factory=list)
    random: list = field(default_factory=list)
    samples: int | None = None
    seed: int | None = None
    workers: int | None = None
    dask: str | None = None
    connect_timeout: float = 5.0
    out: Any = None
    resume: bool = False
    retry_failed: bool = False
    keep_runs: bool = False
    results: str = "csv"
    no_figures: bool = False
    no_progress: bool = False
    dry_run: bool = False
    fmi: int = 2

    @classmethod
    def from_namespace(cls, ns) -> "SweepOptions":
        """The fields of an ``argparse`` namespace (other attributes ignored)."""
        return cls(**{f.name: getattr(ns, f.name) for f in fields(cls) if hasattr(ns, f.name)})


@dataclass
class SweepOutcome:
    """What a finished (or interrupted) sweep left: its folder and rows (summary.csv)."""
    out: Path
    rows: list = field(default_factory=list)
    failed: int = 0
    figures: list = field(default_factory=list)
    interrupted: bool = False
    cases: list = field(default_factory=list)


# ---------------------------------------------------------------------- set-up
def _controller_fmu(value: str, base_dir: Path | None = None) -> tuple[str, str]:
    """(label, fmu) for a controller name or .fmu path."""
    key = value.strip().lower()
    if key in CONTROLLERS:
        return key, CONTROLLERS[key]
    path = Path(value.strip()).expanduser()
    if path.suffix.lower() != ".fmu":
        raise ConfigError(f"controller {value!r}: expected one of {', '.join(CONTROLLERS)} or a file ending in .fmu")
    if not path.is_absolute() and base_dir is not None and not path.is_file():
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"controller {value!r}: FMU file not found")
    return path.stem, str(path.resolve())


def _scenario(args, study: Study):
    """The scenario the base system comes from (--scenario, a scenario file as --system or
    as the study's system), or None. Its controller parameters are set on each controller
    after it is chosen, as ``cosim run`` does."""
    from ..system_files import is_scenario_file, load_scenario_file
    if getattr(args, "scenario", None):
        if args.system:
            raise ConfigError("--scenario and --system exclude each other")
        from ..scenarios import load_scenario
        return load_scenario(args.scenario)
    path = _system_path(args, study)
    if path is not None and is_scenario_file(path):
        return load_scenario_file(path)
    return None


def _system_path(args, study: Study) -> Path | None:
    """The base system file (--system, else the study's system file), or None."""
    if args.system:
        return Path(args.system)
    s = study.system
    if s and (s.endswith((".toml", ".json", ".ssp")) or "/" in s):
        p = Path(s)
        return p if p.is_absolute() or study.base_dir is None else study.base_dir / p
    return None


def _base_system(args, study: Study, scenario=None):
    from ..system_files import load_builtin_system, load_system
    path = _system_path(args, study)
    if scenario is not None:
        system = scenario.apply_controller_parameters(scenario.system)
    elif path is not None:
        system = load_system(path)
    elif study.system:
        system = load_builtin_system(study.system)
    else:
        system = load_builtin_system("paper")
    for key in ("stop_time", "step", "algorithm"):
        v = getattr(args, key) if getattr(args, key) is not None else getattr(study, key)
        if v is not None:
            setattr(system, key, v)
    ws = args.window_start if args.window_start is not None else study.window_start
    if ws is not None:
        if system.metrics is None:
            raise ConfigError("--window-start: the system defines no metrics")
        if not float(ws) < system.stop_time:
            raise ConfigError(f"--window-start {float(ws):g} s is out of range; allowed range: window start < "
                              f"stop_time = {system.stop_time:g} s (the measures' window would be empty)")
        system.metrics.window_start = float(ws)
    plant = args.plant or study.plant
    if plant:
        if "plant" not in system.instances:
            raise ConfigError(f"--plant: the system has no instance named 'plant' (instances: {', '.join(system.instances)})")
        p = Path(plant)
        if not p.is_absolute() and not args.plant and study.base_dir is not None:
            p = study.base_dir / p
        if not p.is_file():
            raise ConfigError(f"--plant {plant!r}: FMU file not found")
        system.instances["plant"].fmu = str(p.resolve())
        system.swapped = set(system.swapped) | {"plant"}
    return system.validate()


def _design(args, study: Study) -> Design:
    grid = {a.name: a for a in study.grid}
    for g in args.grid:
        name, spec = parse_assignment(g, "--grid")
        vals, log = parse_values(spec, f"--grid {name}")
        grid[name] = Axis(name, vals, log)
    rnd = {r.name: r for r in study.random}
    for r in args.random:
        name, spec = parse_assignment(r, "--random")
        rnd[name] = RandomParam(name, Distribution.parse(spec, f"--random {name}"))
    for n in list(grid):
        if n in rnd:
            raise ConfigError(f"parameter {n!r} is both a grid axis and random")
    samples = args.samples if args.samples is not None else (study.samples if rnd else None)
    seed = args.seed if args.seed is not None else (study.seed if study.seed is not None else 0)
    return Design(list(grid.values()), list(rnd.values()), samples, seed)


class Plan:
    """Everything checked and resolved before any case runs."""

    def __init__(self, args):
        from ..compare import with_controller
        from ..degrade import usable
        from ..fmi3 import system_in_version
        from ..fmu_loader import check_system
        from ..master import load_models

        self.study = load_study(args.study) if args.study else Study()
        self.name = self.study.name or (Path(args.study).stem if args.study else "custom")
        self.scenario = _scenario(args, self.study)
        self.fmi = check_fmi(args.fmi)
        base = system_in_version(_base_system(args, self.study, self.scenario), self.fmi)
        self.design = _design(args, self.study)
        ctrl_spec = args.controller.split(",") if args.controller else self.study.controllers
        controllers: dict[str, str] = {}
        if ctrl_spec is not None:
            items = [c.strip() for c in ctrl_spec if c.strip()]
            if not items:
                raise ConfigError("--controller: empty list")
            if "controller" not in base.instances:
                raise ConfigError("--controller: the system has no instance named 'controller'")
            bd = self.study.base_dir if not args.controller else None
            for c in items:
                label, fmu = _controller_fmu(c, bd)
                if label in controllers:
                    raise ConfigError(f"--controller: {label!r} is given twice")
                controllers[label] = fmu
            self.design.controllers = list(controllers)
        sets: dict[str, Any] = dict(self.study.sets)
        given: dict[str, str] = {}
        for s in args.sets:      # a --set overrides the study's sets; given twice it is ambiguous
            name, value = parse_assignment(s, "--set")
            if name in given:
                raise ConfigError(f"--set {name} is given twice ({given[name]!r} and {s!r}); give each parameter once")
            given[name] = s
            sets[name] = parse_set_value(value, f"--set {s}")
        self.cases = self.design.cases()
        self.variants = {}
        self.models = {}
        self.skipped: dict[str, dict] = {}      # label -> what cosim.degrade.usable dropped
        for label in (list(controllers) or [""]):
            system = base
            if label:    # another controller: the scenario's controller parameters set on it again
                system = with_controller(base, controllers[label])
                if self.scenario is not None:
                    system = self.scenario.apply_controller_parameters(system)
                system = system_in_version(system, self.fmi)
            models = load_models(system, fmu_dir=args.fmu_dir)
            for n in list(sets) + self.design.names:
                check_param_name(system, n, models)
                if n in sets and n in self.design.names:
                    raise ConfigError(f"parameter {n!r} is both fixed (--set/sets) and varied")
            system = apply_params(system, sets)
            # what a swapped-in FMU cannot feed is dropped, as cosim run does (cosim.degrade)
            system, self.skipped[label] = usable(system, models)
            self.variants[label] = system
            self.models[label] = models
        for case in self.cases:           # values: types, source fields, everything the master checks
            label = case.controller or ""
            s = apply_params(self.variants[label], case.params)
            try:
                s.validate()
                check_system(s, self.models[label])
            except ConfigError as e:
                desc = ", ".join(f"{k}={v!r}" for k, v in case.params.items())
                raise ConfigError(f"case {desc}: {e}") from None
        self.sets = sets
        self.stop_time = base.stop_time
        self.columns = (["case_id"] + (["controller"] if controllers else []) + self.design.names
                        + list(MEASURES) + ["status", "message", "wall_time_s", "loop_time_s", "worker", "attempts"])

    def blob(self, keep_runs: bool, results: str = "csv") -> dict:
        files: dict[str, bytes] = {}
        variants = {}
        for label, system in self.variants.items():
            fmus = {}
            for inst, m in self.models[label].items():
                if m.sha256 not in files:
                    files[m.sha256] = Path(m.path).read_bytes()
                fmus[inst] = [m.sha256, Path(m.path).name]
            variants[label] = {"system": system.to_dict(), "fmus": fmus,
                               "skipped": self.skipped.get(label) or {}}
        crash = os.environ.get(ENV_CRASH)
        hook = None
        if crash:
            idx, marker = crash.split(":", 1)
            hook = [int(idx), marker]
        return {"key": self.digest(), "files": files, "variants": variants, "keep_runs": keep_runs,
                "results": results, "test_crash": hook}

    def settings(self) -> dict:
        """What every case shares, per controller label: the system (FMU paths replaced by
        their sha256, without figures and name). Its digest is the study's identity for
        ``--resume``; sweep.json records it so that a refused resume says what differs."""
        data = {}
        for label, system in self.variants.items():
            d = system.to_dict()
            for inst, m in self.models[label].items():
                d["instances"][inst]["fmu"] = m.sha256
            d.pop("figures", None)
            d.pop("name", None)
            data[label] = d
        return data

    def digest(self) -> str:
        """Digest of what every case shares: systems (FMU paths replaced by their sha256)."""
        return hashlib.sha256(json.dumps(self.settings(), sort_keys=True).encode()).hexdigest()

    def describe(self) -> dict:
        return {
            "study": self.name, "digest": self.digest(), "fmi": self.fmi, "settings": self.settings(),
            "columns": self.columns,
            "grid": [{"name": a.name, "values": a.values, "log": a.log} for a in self.design.grid],
            "random": [{"name": r.name, "distribution": r.dist.text} for r in self.design.random],
            "samples": self.design.samples, "seed": self.design.seed,
            "controllers": {k: self.variants[k].instances["controller"].fmu for k in self.variants if k},
            "sets": self.sets,
            "skipped": {k: v for k, v in self.skipped.items() if v},
            "systems": {k: v.to_dict() for k, v in self.variants.items()},
            "fmus": {k: {i: {"path": str(m.path), "sha256": m.sha256} for i, m in ms.items()}
                     for k, ms in self.models.items()},
            "cases": [{"index": c.index, "case_id": c.case_id, "controller": c.controller, "params": c.params}
                      for c in self.cases],
        }


# ---------------------------------------------------------------------- summary.csv
def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as ``{"a.b.c": value}`` (lists and other values are leaves; an empty
    dict has no entries)."""
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: data}


def settings_differences(old: Any, new: Any, limit: int = 4) -> str:
    """What differs between two settings records (nested dicts), old -> new, in one line:
    ``"stop_time: 10.0 -> 2.0; plant.R: not set -> 0.6"``, at most ``limit`` items and how
    many more."""
    a, b = _flat(old), _flat(new)
    diffs = []
    for key in list(dict.fromkeys([*a, *b])):
        if a.get(key, "<none>") != b.get(key, "<none>"):
            was = json.dumps(a[key]) if key in a else "not set"
            now = json.dumps(b[key]) if key in b else "not set"
            diffs.append(f"{key}: {was} -> {now}")
    text = "; ".join(diffs[:limit])
    if len(diffs) > limit:
        text += f"; and {len(diffs) - limit} more"
    return text


def check_fmi(fmi: Any) -> int:
    """The ``--fmi`` of a sweep or a benchmark: 2 or 3, else ConfigError (one line)."""
    if isinstance(fmi, bool) or fmi not in (2, 3):
        raise ConfigError(f"--fmi {fmi!r}: the FMI version of the built-in FMUs is 2 (the default) or 3")
    return int(fmi)


def check_resume(table: Path | None, meta: Path | None, digest: str, resume: bool, kind: str,
                 other: str, settings: Any = None, fmi: int | None = None) -> None:
    """Refuse, with one line, to write into a folder that holds a run table (``summary.csv``,
    ``runs.csv``) unless ``resume``; and to resume from one whose description ``meta``
    (``sweep.json``, ``bench.json``) records another ``digest`` or another FMI version
    ``fmi`` (its ``fmi``; a record without one is of FMI 2.0, written before ``--fmi``). The
    refusal says what differs: the FMI version, then ``settings`` (this study's) against the
    ``settings`` recorded in ``meta``, new value and old; ``other`` says what may differ when
    ``meta`` records no settings."""
    if table is not None and table.exists() and not resume:
        raise ConfigError(f"{table} exists: pass --resume to continue that {kind}, or choose another --out")
    if resume and meta is not None and meta.is_file():
        try:
            old = json.loads(meta.read_text())
        except ValueError:
            old = {}
        if not isinstance(old, dict):
            old = {}
        version = ""
        if fmi is not None and old.get("fmi", 2) != fmi:
            version = f"fmi: {json.dumps(old.get('fmi', 2))} -> {fmi}"
        if old.get("digest") != digest or version:
            diff = ""
            if settings is not None and isinstance(old.get("settings"), dict):
                diff = settings_differences(old["settings"], json.loads(json.dumps(settings, default=str)),
                                            limit=3 if version else 4)
            diff = "; ".join(d for d in (version, diff) if d)
            what = f"{other.split(' (')[0]}; what differs (recorded -> now): {diff}" if diff else other
            raise ConfigError(f"--resume: {meta.parent} holds {what}; use another --out")


class Summary:
    """summary.csv, appended and flushed row by row (so --resume finds every finished case
    after a crash; a row cut by a hard kill is dropped on resume), rewritten whole through
    a temporary name when the sweep ends."""

    def __init__(self, path: Path, columns: list[str], resume: bool):
        self.path = path
        self.columns = columns
        self.rows: dict[str, dict] = {}
        if resume and path.is_file():
            raw = path.read_bytes()
            try:
                text = raw.decode()
            except UnicodeDecodeError:
                text = ""
            reader = csv.reader(io.StringIO(text))
            header = next(reader, None)
            if header != columns:      # checked before anything is changed: a foreign file stays as it is
                raise ConfigError(f"{path}: its columns ({', '.join(header or [])}) are not this study's "
                                  f"({', '.join(columns)}); use another --out")
            if not raw.endswith(b"\n"):                   # a row cut by a hard kill: drop it
                raw = raw[: raw.rfind(b"\n") + 1]
                atomic_write_bytes(path, raw)
                reader = csv.reader(io.StringIO(raw.decode()))
                next(reader, None)
            for r in reader:
                if len(r) == len(columns):
                    self.rows[r[0]] = dict(zip(columns, r))
            self._f = open(path, "a", newline="")
        else:
            self._f = open(path, "w", newline="")
            self._f.write(",".join(columns) + "\n")
            self._f.flush()
        self._w = csv.writer(self._f, lineterminator="\n")

    def drop(self, case_ids) -> None:
        for c in case_ids:
            self.rows.pop(c, None)
        self._rewrite(list(self.rows.values()))

    def append(self, row: dict) -> None:
        values = [_fmt(row.get(c)) for c in self.columns]
        self._w.writerow(values)
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows[row["case_id"]] = dict(zip(self.columns, values))

    def _rewrite(self, rows: list[dict]) -> None:
        self._f.close()
        with atomic_target(self.path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(self.columns)
            for r in rows:
                w.writerow([r.get(c, "") for c in self.columns])
        self._f = open(self.path, "a", newline="")
        self._w = csv.writer(self._f, lineterminator="\n")

    def finish(self, order: list[str]) -> None:
        pos = {cid: i for i, cid in enumerate(order)}
        rows = sorted(self.rows.values(), key=lambda r: pos.get(r["case_id"], len(pos)))
        self._rewrite(rows)
        self._f.close()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


# ---------------------------------------------------------------------- progress
def _hms(s: float) -> str:
    s = int(round(max(0.0, s)))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


class SweepProgress:
    """One status line on stderr: bar, cases done/total, failed, elapsed, time left."""

    def __init__(self, total: int, enabled: bool = True, width: int = 24):
        self.total, self.enabled, self.width = total, enabled, width
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self._last = 0.0
        self.render(force=True)

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        self.render(force=self.done == self.total)

    def line(self) -> str:
        el = time.perf_counter() - self.start
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * self.width))
        left = f"~{_hms(el / self.done * (self.total - self.done))} left" if self.done else "time left: ?"
        return (f"sweep [{bar:<{self.width}}] {self.done}/{self.total} done, {self.failed} failed, "
                f"{_hms(el)} elapsed, {left}")

    def render(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            print("\r" + self.line(), end="", file=sys.stderr, flush=True)
        elif force or now - self._last >= 5.0:     # a log file: a line every 5 s at most
            print(self.line(), file=sys.stderr, flush=True)
            self._last = now

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- figures: cosim.sweep.plots
def _num(r: dict, key: str) -> float:
    try:
        return float(r.get(key, ""))
    except ValueError:
        return math.nan


# ---------------------------------------------------------------------- command
def _statistics(plan: Plan, rows: list[dict]) -> str:
    import numpy as np
    lines = []
    for label in plan.design.controllers or [None]:
        sel = [r for r in rows if label is None or r.get("controller") == label]
        ok = [r for r in sel if r.get("status") == "ok"]
        head = f"{label or 'cases'}: {len(ok)}/{len(sel)} ok"
        parts = []
        for m in ("rms_tracking_error", "max_tracking_error", "control_tv_per_s"):
            v = np.array([_num(r, m) for r in ok])
            v = v[np.isfinite(v)]
            if v.size:
                parts.append(f"{m} median {np.median(v):.3g} max {v.max():.3g}")
        lines.append(head + ("; " + "; ".join(parts) if parts else ""))
    return "\n".join(lines)


MAX_WORKERS = 1024            # worker processes of one sweep or benchmark
MAX_CONNECT_TIMEOUT = 3600.0  # [s] to reach a Dask scheduler


def check_engine_options(workers: int | None, connect_timeout: float | None) -> int:
    """The number of workers (default: the cores) after checking --workers and
    --connect-timeout against their ranges; ConfigError (one line) otherwise."""
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if not 1 <= workers <= MAX_WORKERS:
        raise ConfigError(f"--workers {workers} is out of range: --workers must be >= 1 and <= {MAX_WORKERS} "
                          f"(allowed range: 1 <= workers <= {MAX_WORKERS})")
    if connect_timeout is not None and not 0 < connect_timeout <= MAX_CONNECT_TIMEOUT:
        raise ConfigError(f"--connect-timeout {connect_timeout!r} is out of range (allowed range: 0 < "
                          f"connect-timeout <= {MAX_CONNECT_TIMEOUT:g} s)")
    return workers


def _warn(plan: Plan) -> None:
    """The warnings of an accepted plan, each a CosimWarning (cosim.errors.warn) in the
    caller's words; ``cosim sweep`` prints each as one line ``cosim: warning: ...``. Issued
    here, in the process that plans the sweep (the cases' workers issue none), so that
    Python code can record them (``warnings.catch_warnings``)."""
    from ..arguments import caller_words
    from ..degrade import warning
    m = next(iter(plan.variants.values())).metrics
    if m is not None and not m.window_start < plan.stop_time:
        warn(caller_words(f"the measures' window starts at t = {m.window_start:g} s, not before stop_time = "
                          f"{plan.stop_time:g} s: the cases will have no measures (give --window-start)",
                          "controllers"))
    # a sweep draws no run figures: only the measures matter
    for text in dict.fromkeys(warning({k: sk[k] for k in ("columns", "measures", "parameters") if k in sk},
                                      "sweep.json")
                              for sk in plan.skipped.values() if sk):
        warn(caller_words(text, "controllers"))


def run_sweep(args: SweepOptions, echo=None) -> SweepOutcome:
    """Run the sweep described by ``args`` (SweepOptions); ConfigError for refused input.

    ``echo(line)`` gets the lines ``cosim sweep`` prints on stdout (None: silent); the
    progress line (unless ``no_progress``) goes to stderr; warnings are CosimWarnings
    (:func:`_warn`), issued before the first line is echoed. Returns the outcome; an
    interrupted sweep returns with ``interrupted`` set (its finished cases kept)."""
    echo = echo or (lambda line: None)
    workers = check_engine_options(args.workers, args.connect_timeout)
    if args.resume and args.out is None:     # it started a new sweep in a new folder
        raise ConfigError("--resume needs --out DIR: the folder of the sweep to continue")
    if args.retry_failed and not args.resume:
        raise ConfigError("--retry-failed needs --resume")
    args.fmu_dir = check_fmu_dir(args.fmu_dir)
    drawer = None
    try:
        if not args.dry_run:
            # started now, they get ready while the sweep is planned: the fork server of the
            # local workers (if they are not forked from here) and the figures' process
            if not args.dask:
                from .execute import prestart
                prestart()
            if not args.no_figures:
                from .figure_process import FigureProcess
                drawer = FigureProcess.start()
        return _run_sweep(args, echo, workers, drawer)
    finally:
        if drawer is not None:
            drawer.close()


def _run_sweep(args: SweepOptions, echo, workers: int, drawer) -> SweepOutcome:
    """:func:`run_sweep` after its first checks; ``drawer``: a started FigureProcess or None
    (figures drawn here)."""
    plan = Plan(args)
    if args.out is not None and str(args.out).strip() == "":
        raise ConfigError("--out '': an empty path; give a folder (default: a new folder in runs/)")
    out = Path(args.out).absolute() if args.out is not None else None
    if out is not None and out.exists() and not out.is_dir():
        raise ConfigError(f"--out {args.out!r}: exists and is not a folder")
    if args.dry_run:
        _warn(plan)
        echo(f"{len(plan.cases)} cases ({', '.join(plan.columns[1:1 + len(plan.design.names) + bool(plan.design.controllers)])})")
        for c in plan.cases:
            echo(f"  {c.case_id} " + (f"{c.controller} " if c.controller else "")
                 + " ".join(f"{k}={v!r}" for k, v in c.params.items()))
        return SweepOutcome(out, cases=plan.cases)
    if out is not None:
        check_study_folder(out, "sweep")    # not into a run, a comparison or a benchmark
    stem = f"sweep-{plan.name}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    # a default folder is new: nothing to check; it is created once the input is accepted
    summary_path = out / "summary.csv" if out is not None else None
    sweep_json = out / "sweep.json" if out is not None else None
    check_resume(summary_path, sweep_json, plan.digest(), args.resume, "sweep",
                 "another study (its systems or FMUs differ from this one's)", plan.settings(), plan.fmi)
    client = cluster = None
    if args.dask:
        from .execute import dask_client
        client, cluster = dask_client(args.dask, min(workers, len(plan.cases)), args.connect_timeout)
    claim = contextlib.ExitStack()
    try:
        if out is None:     # a new folder of a unique name, created atomically
            out = new_folder(Path("runs").absolute(), stem)
            summary_path, sweep_json = out / "summary.csv", out / "sweep.json"
        else:
            check_writable_folder("--out", out)
            claim.enter_context(claimed(out))    # one command at a time writes into --out
            check_study_folder(out, "sweep")    # not into a run, a comparison or a benchmark
            check_resume(summary_path, sweep_json, plan.digest(), args.resume, "sweep",
                         "another study (its systems or FMUs differ from this one's)",
                         plan.settings(), plan.fmi)   # again, claimed
            remove_stale(out)          # temporary files of a killed earlier run of this command
        summary = Summary(summary_path, plan.columns, args.resume)
        if args.retry_failed:
            summary.drop([cid for cid, r in summary.rows.items() if r.get("status") != "ok"])
        atomic_write_text(sweep_json, json.dumps(plan.describe(), indent=2) + "\n")
        _warn(plan)
        todo = [c for c in plan.cases if c.case_id not in summary.rows]
        skipped = len(plan.cases) - len(todo)
        engine = f"Dask {args.dask}" if args.dask else f"{min(workers, max(1, len(todo)))} local worker processes"
        echo(f"sweep {plan.name}: {len(plan.cases)} cases, {skipped} already in summary.csv, "
             f"{len(todo)} to run on {engine}; output {out}")
        by_id = {c.case_id: c for c in plan.cases}
        progress = SweepProgress(len(todo), enabled=not args.no_progress)
        interrupt_after = int(os.environ.get(ENV_INTERRUPT, "0") or 0)

        def _rows() -> list[dict]:
            """summary.csv's rows in design order (as rewritten when the sweep ends)."""
            return [summary.rows[c.case_id] for c in plan.cases if c.case_id in summary.rows]

        state = {"n": 0}

        def on_result(res: dict) -> None:
            case = by_id[res["case_id"]]
            row = {"case_id": case.case_id, "controller": case.controller, **case.params,
                   **{m: res["measures"].get(m) for m in MEASURES},
                   "status": res["status"], "message": res.get("message", ""),
                   "wall_time_s": res.get("wall_time_s"), "loop_time_s": res.get("loop_time_s"),
                   "worker": res.get("worker", ""), "attempts": res.get("attempts", 1)}
            summary.append(row)
            files = res.get("files")
            if files:
                d = out / "runs" / case.case_id
                d.mkdir(parents=True, exist_ok=True)
                for name, data in files.items():
                    atomic_write_bytes(d / name, zlib.decompress(data))
            progress.update(res["status"] == "ok")
            state["n"] += 1
            if drawer is not None and not args.no_figures and state["n"] == len(todo):
                drawer.submit(plan, _rows(), out)    # the last case: drawn while the workers end
            if interrupt_after and state["n"] >= interrupt_after:
                raise KeyboardInterrupt   # test hook: the user pressed Ctrl-C here

        try:
            if todo:
                tasks = [c.task() for c in todo]
                blob = plan.blob(args.keep_runs, args.results)
                if client is not None:
                    from .execute import run_dask
                    run_dask(client, blob, tasks, on_result)
                else:
                    from .execute import run_local
                    run_local(blob, tasks, min(workers, len(tasks)), on_result)
        except KeyboardInterrupt:
            progress.close()
            summary.close()
            print(f"cosim: sweep interrupted; {len(summary.rows)} finished cases are in {summary_path}; "
                  f"rerun with --resume to run the other ones", file=sys.stderr)
            return SweepOutcome(out, list(summary.rows.values()), interrupted=True, cases=plan.cases)
        progress.close()
        summary.finish([c.case_id for c in plan.cases])
        rows = _rows()
        failed = sum(1 for r in rows if r.get("status") != "ok")
        if args.no_figures:
            figures = []
        elif drawer is not None:      # drawn by the process that imported matplotlib meanwhile
            figures = drawer.draw(plan, rows, out)
        else:
            figures = make_figures(plan, rows, out)
        echo(_statistics(plan, rows))
        echo(f"{len(rows)} cases in {summary_path} ({failed} failed)")
        if figures:
            echo("figures: " + ", ".join(str(p) for p in figures))
        return SweepOutcome(out, rows, failed, figures, cases=plan.cases)
    finally:
        claim.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

