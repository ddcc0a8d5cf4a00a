"""What ``cosim bench`` runs: controllers checked against the shared interface, every
(case, controller) system resolved and checked before anything runs.

Controller interface (the built-in AFSMC, SMC and PID have it; a foreign FMU must too):
Real inputs ``theta_ref, omega_ref, alpha_ref, theta, omega`` and the Real output ``u``.
The outputs ``T_friction_hat`` and ``T_load_hat`` (and ``s``, ``f_hat``) are part of the
interface too; a controller without both estimate outputs still runs, its estimate
measures are left empty (n/a). A robustness scenario that sets controller parameters
(``u_max``, ``a``, ``b``) applies those the controller has; the others are not applied
(a controller without ``u_max`` runs without a voltage limit), said in one warning line
per controller and case and in the run's ``message`` in scorecard.csv.

Windows of the measures (times in s, T = stop time): ``paper`` = [2, 10] (the paper's
window after its transient; [2, T] if T < 10; [T/5, T] if T <= 2) and ``converged`` =
the last 2 s, [T - 2, T] (the last T/5 if T < 10).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .suite import Case, base_system, case_system, parse_seeds, suite_cases

BUILTIN = {"afsmc": "AFSMC", "smc": "SMC", "pid": "PID"}
BASELINES = ("smc", "pid")
REQUIRED_INPUTS = ("theta_ref", "omega_ref", "alpha_ref", "theta", "omega")
REQUIRED_OUTPUTS = ("u",)
ESTIMATE_OUTPUTS = {"friction": "T_friction_hat", "load": "T_load_hat"}
PAPER_WINDOW = (2.0, 10.0)
CONVERGED_LENGTH = 2.0
DEFAULT_STOP_TIME = 30.0


def windows_for(stop_time: float) -> dict[str, tuple[float, float]]:
    """The two measure windows for a run of ``stop_time`` seconds (see the module doc)."""
    T = float(stop_time)
    a, b = PAPER_WINDOW
    paper = (a, min(b, T)) if T > a else (T / 5.0, T)
    conv = CONVERGED_LENGTH if T >= 5 * CONVERGED_LENGTH else T / 5.0
    return {"paper": paper, "converged": (T - conv, T)}


def controller_label(value: str) -> str:
    key = value.strip().lower()
    return key if key in BUILTIN else Path(value.strip()).stem


def check_controller(value: str, fmu_dir: Any = None, fmi: int = 2):
    """(label, fmu for the system, ModelInfo) of ``--controller`` item ``value`` (a built-in
    controller in FMI version ``fmi``: 3 is ``<model>_fmi3``); ConfigError (one line) for a
    missing file, a file that is not an FMU or an FMU without the controller interface."""
    from ..build import ensure_fmus
    from ..fmi3 import SUFFIX
    from ..fmu_loader import ModelInfo
    key = value.strip().lower()
    if key in BUILTIN:
        fmu = BUILTIN[key] + (SUFFIX if fmi == 3 else "")
        path = Path(ensure_fmus([fmu], fmu_dir)[fmu])
    else:
        path = Path(value.strip()).expanduser()
        if not path.is_file():
            raise ConfigError(f"--controller {value!r}: file not found (expected {', '.join(BUILTIN)} or an .fmu file)")
        path = path.resolve()
        fmu = str(path)
    try:
        info = ModelInfo.read(path)
    except ConfigError as e:
        raise ConfigError(f"--controller {value!r}: {e}") from None
    missing = [f"input {n}" for n in REQUIRED_INPUTS if n not in info.inputs]
    missing += [f"output {n}" for n in REQUIRED_OUTPUTS if n not in info.outputs]
    if missing:
        raise ConfigError(f"--controller {value!r}: not a controller FMU of this interface: no Real "
                          f"{', '.join(missing)} (needs inputs {', '.join(REQUIRED_INPUTS)}; output u)")
    return controller_label(value), fmu, info


@dataclass
class Run:
    """One (case, controller) run."""
    run_id: str
    case: Case
    controller: str
    system: Any = None             # cosim.system.System, None if skipped
    models: dict = field(default_factory=dict)
    skipped: str = ""              # why this controller cannot run this case
    note: str = ""                 # what of the case was not applied to this controller


class BenchPlan:
    """Everything resolved and checked before any case runs."""

    def __init__(self, controllers: list[str], suite: str, seeds: str, stop_time: float,
                 baselines: list[str] | None = None, fmu_dir: Any = None, fmi: int = 2):
        from ..fmi3 import system_in_version
        from ..fmu_loader import ModelInfo, check_system
        from ..master import resolve_fmus
        controllers = [c.strip() for item in controllers for c in str(item).split(",") if c.strip()]
        if not controllers:
            raise ConfigError("--controller: give at least one controller (afsmc, smc, pid or an .fmu file)")
        if not (stop_time > 0 and stop_time < 1e6):
            raise ConfigError(f"--stop-time must be > 0 and < 1e6 s, got {stop_time!r}")
        self.suite = suite
        self.fmi = fmi            # FMI version of the built-in FMUs (2 or 3)
        self.seed_text = seeds
        self.seeds = parse_seeds(seeds)
        self.cases = suite_cases(suite, self.seeds)
        self.case_seeds = list(dict.fromkeys(c.seed for c in self.cases if c.seed is not None))
        self.stop_time = float(stop_time)
        self.windows = windows_for(self.stop_time)
        baselines = list(BASELINES) if baselines is None else baselines
        items = list(controllers) + [b for b in baselines if b not in [c.strip().lower() for c in controllers]]
        self.controllers: dict[str, str] = {}
        infos = {}
        for c in items:
            label, fmu, info = check_controller(c, fmu_dir, fmi)
            if label in self.controllers:
                raise ConfigError(f"--controller: {label!r} is given twice")
            self.controllers[label] = fmu
            infos[label] = info
        self.baselines = [b for b in baselines if b in self.controllers]
        # the estimate measures need both estimate outputs (lumped = their sum); otherwise n/a
        self.estimates = {lab: all(out in info.outputs for out in ESTIMATE_OUTPUTS.values())
                          for lab, info in infos.items()}
        model_cache: dict[Path, Any] = {}
        path_cache: dict[tuple, dict] = {}
        self.runs: list[Run] = []
        self.notes: list[str] = []     # scenario parameters not applied (one line each)
        for case in self.cases:
            base = base_system(case)
            for label, fmu in self.controllers.items():
                run_id = f"{case.name}--{label}"
                run = Run(run_id, case, label)
                self.runs.append(run)
                missing = [p for p in base[1] if p not in infos[label].parameter_names]
                if missing:      # run without them (a controller without u_max: no voltage limit)
                    run.note = (f"scenario {case.base} parameters not applied, controller {label} has no "
                                f"{', '.join(missing)}")
                    self.notes.append(run.note)
                system = case_system(case, fmu, (base[0], {k: v for k, v in base[1].items() if k not in missing}))
                system = system_in_version(system, fmi)      # the plant (and any other built-in FMU)
                system.stop_time = self.stop_time
                system.figures = []
                if system.metrics is not None and not self.estimates[label]:
                    system.metrics.estimates = {}
                try:
                    system.validate()
                    key = tuple((n, s.fmu) for n, s in system.instances.items())
                    if key not in path_cache:
                        path_cache[key] = resolve_fmus(system, fmu_dir=fmu_dir)
                    models = {}
                    for n, p in path_cache[key].items():
                        if p not in model_cache:
                            model_cache[p] = ModelInfo.read(p)
                        models[n] = model_cache[p]
                    check_system(system, models)
                except ConfigError as e:
                    raise ConfigError(f"case {case.name} with controller {label}: {e}") from None
                run.system, run.models = system, models
        # how much of each case's load is a function of the orbit (scorecard: "split not identifiable")
        from .identifiability import load_state_r2
        first = {}
        for run in self.runs:
            if run.system is not None:
                first.setdefault(run.case.name, run.system)
        start, end = self.windows["paper"][0], self.stop_time
        self.split_r2 = {c.name: (load_state_r2(first[c.name], start, end) if c.name in first else float("nan"))
                         for c in self.cases}

    def blob(self) -> dict:
        """The sweep engine's payload: one variant per runnable (case, controller)."""
        files: dict[str, bytes] = {}
        variants = {}
        for run in self.runs:
            if run.system is None:
                continue
            fmus = {}
            for inst, m in run.models.items():
                if m.sha256 not in files:
                    files[m.sha256] = Path(m.path).read_bytes()
                fmus[inst] = [m.sha256, Path(m.path).name]
            variants[run.run_id] = {"system": run.system.to_dict(), "fmus": fmus}
        return {"key": self.digest(), "files": files, "variants": variants, "keep_runs": False, "test_crash": None}

    def tasks(self, run_ids: set[str]) -> list[dict]:
        windows = {k: list(v) for k, v in self.windows.items()}
        return [{"case_id": r.run_id, "index": i, "controller": r.run_id, "params": {}, "windows": windows}
                for i, r in enumerate(self.runs) if r.run_id in run_ids and r.system is not None]

    def digest(self) -> str:
        """Digest of everything the results depend on (systems with FMU sha256, windows)."""
        if getattr(self, "_digest", None) is None:
            data = {"windows": self.windows, "runs": {}}
            for run in self.runs:
                if run.system is None:
                    data["runs"][run.run_id] = run.skipped
                    continue
                d = run.system.to_dict()
                for inst, m in run.models.items():
                    d["instances"][inst]["fmu"] = m.sha256
                d.pop("name", None)
                data["runs"][run.run_id] = d
            self._digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
        return self._digest

    def settings(self) -> dict:
        """The settings a benchmark is recognised by in bench.json (suite, seeds, stop time,
        windows, baselines, each controller's FMU digest), compared item by item when a
        ``--resume`` is refused so that the message says what differs."""
        sha = {lab: next((r.models["controller"].sha256 for r in self.runs if r.controller == lab and r.models),
                         None) for lab in self.controllers}
        return {"suite": self.suite, "seeds": self.case_seeds, "stop_time": self.stop_time,
                "windows": {k: list(v) for k, v in self.windows.items()}, "baselines": self.baselines,
                "controllers": {lab: {"fmu": fmu, "sha256": sha[lab]} for lab, fmu in self.controllers.items()}}

    def seed_label(self) -> str:
        """The seeds the cases use, e.g. 'test (100-104)' or '7, 8'."""
        from .suite import TEST_SEEDS, TRAIN_SEEDS
        seeds = self.case_seeds
        for name, ref in (("train", TRAIN_SEEDS), ("test", TEST_SEEDS)):
            if seeds == list(ref):
                return f"{name} ({ref[0]}-{ref[-1]})"
        if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
            return f"{seeds[0]}-{seeds[-1]}"
        return ", ".join(map(str, seeds))

    def seed_set(self, seed) -> str:
        from .suite import TEST_SEEDS, TRAIN_SEEDS
        if seed is None:
            return ""
        return "train" if seed in TRAIN_SEEDS else "test" if seed in TEST_SEEDS else "other"

    def describe(self) -> dict:
        return {"suite": self.suite, "fmi": self.fmi, "seeds": self.case_seeds, "seed_text": self.seed_text,
                "stop_time": self.stop_time,
                "windows": self.windows, "digest": self.digest(), "settings": self.settings(),
                "controllers": self.controllers,
                "baselines": self.baselines,
                "fmus": {lab: {"sha256": next((r.models["controller"].sha256 for r in self.runs
                                                if r.controller == lab and r.models), None)}
                         for lab in self.controllers},
                "cases": [{"name": c.name, "family": c.family, "seed": c.seed, "base": c.base,
                           "sources": list(c.sources), "sets": c.sets} for c in self.cases]}
