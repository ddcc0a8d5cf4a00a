"""The co-simulation master: run a System and write its run folder.

Public API (the CLI calls these):

* ``resolve_fmus(system, resolver=None, fmu_dir=None) -> dict[instance, Path]``
  Path-type instances are used as given (relative to the system file). Built-in model
  names are resolved with ``resolver(names, fmu_dir) -> dict[name, Path]``; the default
  resolver is ``cosim.build.ensure_fmus`` (imported only when needed).
* ``load_models(system, resolver=None, fmu_dir=None) -> dict[instance, ModelInfo]``
  resolves, reads every modelDescription and checks the system against them
  (``ConfigError`` with one line on any problem). Use it for a "check" command or to
  validate ``--set`` names early (``cosim.system.override(system, sets, models)``).
* ``run_system(system, out_dir, *, resolver=None, fmu_dir=None, progress=None,
  figures=True, block_rows=500, backend="fmi", results="csv") -> RunResult``
  ``results="npz"`` records the rows as results.npz (cosim.results_npz: float64 columns,
  packed when the run ends) instead of results.csv; everything below says results.csv
  for either. ``backend="direct"`` runs the built-in models' classes in-process without the FMI
  layer (cosim.direct; ConfigError before anything runs for any other FMU).
  Writes into ``out_dir`` (created): ``system.json`` (the system, FMU paths resolved),
  ``results.csv`` (streamed, see cosim.loop), ``metrics.json`` and, if ``figures``, the
  figures PNG. ``progress(k, N, t_k)`` is called about 100 times per run.
  ``figure_workers`` (a started :class:`cosim.figure_worker.FigureWorkers`, or None: drawn
  in this process) draws the figures in other processes, handed over as soon as
  results.csv is complete, while the measures are computed here; the same files.

Files: every file but results.csv is written under a temporary name and renamed into
place (cosim.output), so none is ever seen truncated. results.csv streams (a long run
can be watched, an interrupted one keeps its complete rows); it is never shared by two
runs because ``cosim run``/``compare`` write into a new folder of a unique name, refuse
an existing run folder, and with ``--overwrite`` write into a fresh hidden folder that
replaces the old one when the command ends (cosim.output.OutputFolder). ``run_system``
itself writes into ``out_dir`` as given (made absolute first: nothing depends on the
working folder, which fmpy changes while it loads a library).

Before anything is written, every FMU is loaded and instantiated (``open_instances``):
a damaged binary or an FMU that refuses fmi2Instantiate is a ``ConfigError`` naming
the instance and the reason.

Failure: a ``SimulationError`` (FMI call failed, non-finite output) or a
``KeyboardInterrupt`` ends the run; results.csv keeps every complete row before the
failing step, metrics.json gets ``"status": "failed"`` and ``"message"``, every FMU is
terminated/freed and its temp dir removed, the figures (if ``figures``) are drawn from the
rows kept after a SimulationError (subtitle ``run failed at t = ... s; ...``; a figure that
cannot be drawn is left out), then the exception is re-raised (the CLI
should print the message and exit 1, or 130 for KeyboardInterrupt). A SimulationError
before every instance left initialisation mode (a value refused by an FMU at
initialisation) leaves no run folder (no files of the run, if ``out_dir`` existed).
``ConfigError`` is raised before anything is simulated (the run folder is then not created).

metrics.json keys: the measures of the metrics spec (cosim.metrics) at top level, and
``status``, ``message`` (failed only), ``wall_time_s`` (the stepping loop alone),
``steps``, ``step``, ``start_time``, ``stop_time``, ``algorithm``, ``order``,
``fmus`` ({instance: {fmu, path, sha256, model_name}}), ``controller`` (path of the
FMU of the instance named "controller", if any), when a measure is undefined (null),
``measures_note``: one line saying why (cosim.metrics.measures_note), and, when a
swapped-in FMU lacks columns that measures or figures need, ``skipped`` ({columns,
measures, figures, series}; see cosim.degrade; one warning line on stderr says the same).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from .degrade import usable, warning
from .boundary import check_regular_file
from .errors import ConfigError, SimulationError, warn
from .fmu_loader import FmuInstance, ModelInfo, check_system, unfed_inputs, unfed_warning
from .loop import CoSimulation, ProgressFn, derive_order
from .metrics import RecordedMeasures, compute_metrics, json_safe, measures_note
from .output import atomic_write_text
from .recorder import RESULTS_FILES, recorder_for
from .system import System

Resolver = Callable[[list[str], Any], Mapping[str, Path]]


@dataclass
class RunResult:
    run_dir: Path
    status: str                       # "ok" | "failed"
    steps: int
    wall_time_s: float
    metrics: dict[str, Any] = field(default_factory=dict)
    message: str = ""


def _default_resolver(names: list[str], fmu_dir: Any) -> Mapping[str, Path]:
    from .build import ensure_fmus   # written by the build module; imported lazily
    return ensure_fmus(names, fmu_dir)


def resolve_fmus(system: System, resolver: Resolver | None = None, fmu_dir: Any = None) -> dict[str, Path]:
    paths: dict[str, Path] = {}
    builtin = []
    for name in system.instances:
        p = system.fmu_path(name)
        if p is None:
            builtin.append(system.instances[name].fmu)
        else:
            if not p.exists():
                raise ConfigError(f"instance '{name}': FMU file not found: {p}")
            try:
                check_regular_file(p, "FMU file")          # a folder, a FIFO, a device
            except ConfigError as e:
                raise ConfigError(f"instance '{name}': {e}") from None
            paths[name] = p
    if builtin:
        wanted = list(dict.fromkeys(builtin))
        resolved = (resolver or _default_resolver)(wanted, fmu_dir)
        for name, spec in system.instances.items():
            if name in paths:
                continue
            if spec.fmu not in resolved:
                raise ConfigError(f"instance '{name}': built-in model '{spec.fmu}' could not be resolved"
                                  f" (resolver returned: {', '.join(resolved) or 'nothing'})")
            paths[name] = Path(resolved[spec.fmu]).resolve()
    return {n: paths[n] for n in system.instances}


def load_models(system: System, resolver: Resolver | None = None, fmu_dir: Any = None) -> dict[str, ModelInfo]:
    system.validate()
    paths = resolve_fmus(system, resolver, fmu_dir)
    models = {name: ModelInfo.read(p) for name, p in paths.items()}
    check_system(usable(system, models)[0], models)
    return models


def usable_system(system: System, models: Mapping[str, ModelInfo]) -> tuple[System, dict, list]:
    """(the system as it runs with ``models`` (cosim.degrade.usable), what that dropped, the
    inputs nothing feeds (cosim.fmu_loader.unfed_inputs)); what was dropped and the unfed
    inputs are each said in one CosimWarning."""
    system, skipped = usable(system, models)
    if skipped:
        warn(warning(skipped))
    unfed = unfed_inputs(system, models)
    if unfed:
        warn(unfed_warning(unfed))
    return system, skipped, unfed


def _run_info(system: System, models: Mapping[str, ModelInfo]) -> dict[str, Any]:
    info: dict[str, Any] = {
        "steps": system.n_steps, "step": system.step, "start_time": system.start_time,
        "stop_time": system.stop_time, "algorithm": system.algorithm,
        "order": derive_order(system, models),
        "fmus": {n: {"fmu": system.instances[n].fmu, "path": str(m.path), "sha256": m.sha256,
                     "model_name": m.model_name} for n, m in models.items()},
    }
    if "controller" in models:
        info["controller"] = str(models["controller"].path)
    return info


def _write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(json_safe(data), indent=2) + "\n")


def open_instances(system: System, models: Mapping[str, ModelInfo], backend: str = "fmi",
                   direct_models: Mapping[str, Any] | None = None) -> dict:
    """One instance per FMU, loaded and instantiated (fmi2Instantiate) before anything is
    written: a damaged binary or an FMU that refuses to be instantiated (a GUID that does
    not match its modelDescription) is a ConfigError with the FMU's own reason."""
    from .direct import DirectInstance
    instances: dict = {}
    try:
        for name, m in models.items():
            if backend == "direct":
                instances[name] = DirectInstance(name, m, (direct_models or {})[name])
            else:
                instances[name] = inst = FmuInstance(name, m)
                inst.create()
    except SimulationError as e:
        for inst in instances.values():
            inst.close()
        raise ConfigError(str(e)) from None
    except BaseException:
        for inst in instances.values():
            inst.close()
        raise
    return instances


def _remove_run_files(out: Path, created: bool) -> None:
    if created:
        shutil.rmtree(out, ignore_errors=True)
        return
    for name in ("system.json", *RESULTS_FILES.values(), "metrics.json"):
        (out / name).unlink(missing_ok=True)


def _subtitle(system: System, models: Mapping[str, ModelInfo]) -> str:
    from .plots import run_subtitle
    return run_subtitle(system.name, {n: m.model_name for n, m in models.items()})


def _partial_figures(system: System, models: Mapping[str, ModelInfo], out: Path, t_fail: float,
                     figure_workers: Any = None, results: Path | None = None) -> None:
    """The figures of a run that failed at ``t_fail``, drawn from the rows results.csv kept
    (their subtitle says so); never raises: the run's own error is what the caller reports."""
    from .plots import make_figures, with_measure_window
    subtitle = f"run failed at t = {t_fail:.6g} s; {_subtitle(system, models)}"
    drawn = with_measure_window(system.figures, system.metrics)
    results = out / RESULTS_FILES["csv"] if results is None else results
    try:
        if figure_workers is not None:
            figure_workers.submit(drawn, results, out, subtitle=subtitle)
            figure_workers.wait()
        else:
            make_figures(drawn, results, out, subtitle=subtitle)
    except Exception:      # a figure never hides why the run failed
        import logging
        logging.getLogger("cosim").debug("the figures of the failed run could not be drawn", exc_info=True)


def run_system(system: System, out_dir: str | Path, *, resolver: Resolver | None = None,
               fmu_dir: Any = None, progress: ProgressFn | None = None, figures: bool = True,
               block_rows: int = 500, backend: str = "fmi", figure_workers: Any = None,
               results: str = "csv") -> RunResult:
    from .direct import BACKENDS, check_direct
    if backend not in BACKENDS:
        raise ConfigError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if results not in RESULTS_FILES:
        raise ConfigError(f"results {results!r}: expected one of {', '.join(RESULTS_FILES)}")
    models = load_models(system, resolver, fmu_dir)
    system, skipped, unfed = usable_system(system, models)
    direct_models = check_direct(system) if backend == "direct" else {}
    out = Path(out_dir).absolute()     # never depend on the working folder (fmpy changes it)
    created = not out.exists()
    info = _run_info(system, models)
    info["backend"] = backend
    if skipped:
        info["skipped"] = skipped
    if unfed:          # the warning's record: input -> the start value it was held at
        info["unfed_inputs"] = {ref: start for ref, start in unfed}
    metrics_path = out / "metrics.json"
    results_path = out / RESULTS_FILES[results]
    instances = open_instances(system, models, backend, direct_models)
    recorder = None
    tap = None
    sim = None
    failure: BaseException | None = None
    message = ""
    ran = False            # the loop ended normally (a results.csv that cannot be completed fails it)
    try:
        out.mkdir(parents=True, exist_ok=True)
        run_sys = System(**{**system.__dict__})
        run_sys.instances = {n: type(s)(str(models[n].path), dict(s.parameters)) for n, s in system.instances.items()}
        atomic_write_text(out / "system.json", run_sys.to_json())
        metrics_path.unlink(missing_ok=True)
        sim = CoSimulation(system, models, instances, block_rows=block_rows)
        recorder = recorder_for(results_path, sim.columns, block_rows, expected_rows=sim.N + 1)
        if system.metrics is not None:
            try:             # the measures accumulated as the rows are written: not read back
                recorder.tap = tap = RecordedMeasures(system.metrics, sim.columns)
            except KeyError:
                pass         # a column the measures need is not recorded: compute_metrics says so
        sim.recorder = recorder
        sim.run(progress)
        ran = True
    except SimulationError as e:
        if sim is not None and sim.interrupted:
            # the interrupt (a second Ctrl-C, or the alarm of a step still running after
            # the first, see cosim.loop) landed inside an FMU's own Python code, which
            # turned it into an FMI error of that step: it is still the user's interrupt
            t = system.time(sim.k)
            failure, message = KeyboardInterrupt(), f"interrupted at t={t!r} s"
        else:
            failure, message = e, str(e)
    except KeyboardInterrupt as e:
        t = system.time(sim.k) if sim is not None else system.start_time
        failure, message = e, f"interrupted at t={t!r} s"
    except OSError as e:
        if recorder is None:
            raise                        # the run folder itself cannot be written
        failure, message = e, str(e)     # results.csv could not be written: the rows before stay
    finally:
        if recorder is not None:
            try:
                recorder.close()
            except Exception as e:            # the rows could not all be written: the run failed
                if failure is None and ran:
                    failure, message = e, str(e)
        for inst in instances.values():
            inst.close()

    steps = sim.k if sim is not None else 0
    wall = sim.wall_time_s if sim is not None else 0.0
    if failure is not None and isinstance(failure, SimulationError) and not (sim is not None and sim.initialised):
        # refused at initialisation (a value only the FMU can check): nothing ran, no run folder
        _remove_run_files(out, created)
        raise failure
    if failure is not None:
        data = {"status": "failed", "message": message, "wall_time_s": wall, "steps_done": steps, **info}
        _write_json(metrics_path, data)
        if isinstance(failure, SimulationError) and steps > 0 and figures and system.figures:
            _partial_figures(system, models, out, failure.time if failure.time is not None else system.time(steps),
                             figure_workers, results_path)
        raise failure
    drawing = None
    if figures and system.figures:
        from .plots import with_measure_window
        subtitle = _subtitle(system, models)
        drawn = with_measure_window(system.figures, system.metrics)
        if figure_workers is not None:
            # handed over now: the workers draw while the measures are computed here
            figure_workers.submit(drawn, results_path, out, subtitle=subtitle)
            drawing = figure_workers
    measures = tap.result() if tap is not None else compute_metrics(system.metrics, results_path)
    for key in skipped.get("measures", ()):     # lumped_nrmse of the estimates that remain is not it
        measures.pop(key, None)
    data = {**measures, "status": "ok", "wall_time_s": wall, **info}
    note = measures_note(system.metrics, system.stop_time, measures)
    if note:
        data["measures_note"] = note
    _write_json(metrics_path, data)
    if drawing is not None:
        drawing.wait()
    elif figures and system.figures:
        from .plots import make_figures
        make_figures(drawn, results_path, out, subtitle=subtitle)
    return RunResult(run_dir=out, status="ok", steps=steps, wall_time_s=wall, metrics=json_safe(data))
