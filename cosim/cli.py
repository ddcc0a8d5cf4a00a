"""The ``cosim`` command line: build the FMUs, run a co-simulation, compare controllers.

Exit codes: 0 success; 1 a run failed (results up to the failure are kept); 2 input
refused before anything ran (one line on stderr); 130 interrupted by Ctrl-C.
"""
from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

from .build import BuildError
from .errors import ConfigError, SimulationError

CONTROLLERS = {"afsmc": "AFSMC", "smc": "SMC", "pid": "PID"}
SUMMARY_KEYS = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
                "friction_nrmse", "load_nrmse", "lumped_nrmse")
QUIET_SECONDS = 3.0  # runs shorter than this print no progress


def version() -> str:
    """The installed distribution's version (pyproject.toml), or "unknown" when running
    from a source tree that was never installed."""
    from importlib.metadata import PackageNotFoundError, version as dist_version
    try:
        return dist_version("servo-cosim")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: the version looked up when asked for, not at every start."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stdout.write(f"{parser.prog} {version()}\n")     # on stdout, as argparse's own action
        parser.exit()


def _controller_fmu(value: str) -> str:
    key = value.lower()
    if key in CONTROLLERS:
        return CONTROLLERS[key]
    path = Path(value)
    if path.suffix.lower() != ".fmu":
        raise ConfigError(f"--controller {value!r}: expected one of {', '.join(CONTROLLERS)} or a file ending in .fmu")
    if not path.is_file():
        raise ConfigError(f"--controller {value!r}: FMU file not found")
    return str(path.resolve())


def _fmu_file(option: str, value: str) -> str:
    path = Path(value)
    if not path.is_file():
        raise ConfigError(f"{option} {value!r}: FMU file not found")
    return str(path.resolve())


def _experiment_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", metavar="FILE", help="system description (TOML, JSON, SSP or a scenario file); "
                                                  "default: the paper scenario")
    p.add_argument("--scenario", metavar="NAME",
                   help="a named robustness scenario instead of --system (list: cosim run --list-scenarios)")
    p.add_argument("--plant", metavar="FILE.fmu", help="plant FMU to use instead of DCMotor (same interface)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="INSTANCE.NAME=VALUE",
                   help="set a parameter, e.g. plant.sigma0=300, or a numeric field of the N-th signal "
                        "source, e.g. source.2.amplitude=5 (as in cosim sweep; repeatable)")
    p.add_argument("--stop-time", type=float, metavar="SECONDS", help="stop time [s]")
    p.add_argument("--step", type=float, metavar="SECONDS", help="communication step [s]")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), help="coupling algorithm")
    p.add_argument("--fmu-dir", metavar="DIR",
                   help="where built-in FMUs are built and cached (default: $COSIM_FMU_DIR or ~/.cache/servo-cosim/fmus)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _backend_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=("fmi", "direct"), default="fmi",
                   help="fmi (default): run the FMUs through fmpy; direct: run the built-in models' Python "
                        "classes in-process without the FMI layer (debugging, baseline)")


class Parser(argparse.ArgumentParser):
    """argparse with its refusal in one line (no usage block): what is wrong, and where
    to read what is allowed. Subcommand parsers are of this class too."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


#: the subcommands defined here; the others (sweep, bench) come with their packages, which
#: are imported only when one of them, the top-level help or an unknown command is asked for
_OWN_COMMANDS = ("build", "run", "compare", "export-ssp")


def _command_of(argv) -> str | None:
    """The subcommand ``argv`` starts with, or None (options first: ``cosim -h``, ``--version``)."""
    return argv[0] if argv and not argv[0].startswith("-") else None


def _parser(all_commands: bool = True) -> argparse.ArgumentParser:
    parser = Parser(prog="cosim", description=(
        "Co-simulation of a DC servo motor (LuGre friction) with an adaptive fuzzy sliding-mode "
        "controller, as FMI 2.0 co-simulation FMUs."))
    parser.add_argument("--version", action=_VersionAction, help="print the version of servo-cosim and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build", help="build and validate the FMUs (same as python build_fmus.py)",
                       description="Build every FMU in fmu_sources/ (or those named), post-process and validate them.")
    b.add_argument("models", nargs="*", help="models to build (default: all)")
    b.add_argument("--out", "-o", default=None,
                   help="output folder (default: where 'cosim run' takes its FMUs from: $COSIM_FMU_DIR or "
                        "~/.cache/servo-cosim/fmus; a run with --fmu-dir DIR uses a folder built elsewhere)")

    r = sub.add_parser("run", help="run a co-simulation (default: the paper scenario with AFSMC)",
                       description="Run a co-simulation and write results.csv, metrics.json, system.json and figures.")
    _experiment_options(r)
    _backend_option(r)
    r.add_argument("--list-scenarios", action="store_true",
                   help="list the named scenarios (for --scenario) with a one-line description, and exit")
    r.add_argument("--controller", metavar="afsmc|smc|pid|FILE.fmu", help="controller (default: afsmc)")
    r.add_argument("--out", metavar="DIR",
                   help="run folder (default: a new folder runs/<controller>-<time>[-n]); an existing run is "
                        "only replaced with --overwrite")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run folder given by --out if it holds an earlier run")

    c = sub.add_parser("compare", help="run AFSMC, SMC and PID on the same scenario and tabulate the measures",
                       description="Run each controller on the same scenario; write comparison.csv/.md and overlay figures.")
    _experiment_options(c)
    _backend_option(c)
    c.add_argument("--controllers", default="afsmc,smc,pid", metavar="LIST",
                   help="comma-separated controllers (afsmc, smc, pid or .fmu files); default afsmc,smc,pid")
    c.add_argument("--out", metavar="DIR",
                   help="output folder (default: a new folder runs/compare-<time>[-n]); an existing one is "
                        "only replaced with --overwrite")
    c.add_argument("--overwrite", action="store_true",
                   help="replace the folder given by --out if it holds an earlier comparison")

    e = sub.add_parser("export-ssp", help="write the system of a run as an SSP 1.0 archive (FMUs included)",
                       description=(
                           "Write the system that 'cosim run' with the same options would run as an SSP 1.0 "
                           "archive: SystemStructure.ssd with parameter values, the FMUs under resources/, the "
                           "signal sources as signal FMUs, start/stop time in DefaultExperiment and the step as "
                           "libcosim reads it. Run it with 'cosim run --system FILE.ssp' or in libcosim "
                           "(CosimExecution.from_ssp_file)."))
    e.add_argument("file", metavar="FILE.ssp", help="archive to write (written whole: a temporary name renamed)")
    _experiment_options(e)
    e.add_argument("--controller", metavar="afsmc|smc|pid|FILE.fmu", help="controller (default: afsmc)")

    if all_commands:
        from .sweep import add_sweep_parser
        add_sweep_parser(sub)
        from .bench.cli import add_bench_parser
        add_bench_parser(sub)
    return parser


def _scenario(args):
    """The scenario named by --scenario or given as a scenario file to --system, or None."""
    from .system_files import is_scenario_file, load_scenario_file
    if not getattr(args, "scenario", None):
        if args.system and is_scenario_file(args.system):
            return load_scenario_file(args.system)
        return None
    if args.system:
        raise ConfigError("--scenario and --system exclude each other")
    from .scenarios import load_scenario
    return load_scenario(args.scenario)


def _with_scenario_controller(args, system):
    """Apply the scenario's controller parameters (after the controller was chosen)."""
    scen = _scenario(args)
    return scen.apply_controller_parameters(system) if scen is not None else system


def _load_system(args):
    from .system_files import load_builtin_system, load_system

    scen = _scenario(args)
    if scen is not None:
        system = scen.apply_controller_parameters(scen.system)
    else:
        system = load_system(args.system) if args.system else load_builtin_system("paper")
    if args.stop_time is not None:
        system.stop_time = args.stop_time
    if args.step is not None:
        system.step = args.step
    if args.algorithm:
        system.algorithm = args.algorithm
    if args.plant:
        if "plant" not in system.instances:
            raise ConfigError(f"--plant: the system has no instance named 'plant' (instances: {', '.join(system.instances)})")
        system.instances["plant"].fmu = _fmu_file("--plant", args.plant)
        system.swapped = set(system.swapped) | {"plant"}
    return system


def _fmu_dir(args):
    """--fmu-dir (or $COSIM_FMU_DIR) checked: a folder, or one that can be created."""
    from .output import check_fmu_dir
    return check_fmu_dir(args.fmu_dir)


def _prepare(system, sets, fmu_dir):
    """Apply ``--set`` and check everything that can be checked before a run.

    Resolves (and if needed builds) the FMUs and checks every name of the system, the
    ``--set`` parameters included, against their modelDescriptions; ConfigError otherwise.
    Warns (one line on stderr) about an algebraic loop the step order breaks.
    """
    from .loop import algebraic_loop
    from .master import load_models
    from .system import override

    system = override(system, sets)
    try:
        models = load_models(system, fmu_dir=fmu_dir)
    except OSError as e:
        raise ConfigError(f"cannot write {e.filename or 'the FMU folder'}: {e.strerror or e} (the built-in FMUs "
                          "are built in --fmu-dir, $COSIM_FMU_DIR or ~/.cache/servo-cosim/fmus)") from None
    loop = algebraic_loop(system, models)
    if loop and loop not in _WARNED:
        _WARNED.add(loop)
        print(f"cosim: warning: {loop}", file=sys.stderr)
    return system


_WARNED: set = set()     # warnings already printed by this command (compare prepares once per controller)


class Progress:
    """Progress on stderr for runs longer than QUIET_SECONDS; silent otherwise.

    On a terminal the line is rewritten in place; otherwise a line is printed at every
    quarter of the run, so logs stay readable.
    """

    def __init__(self, label=""):
        self.label = label
        self.start = time.perf_counter()
        self.shown = False
        self.tty = sys.stderr.isatty()
        self.next_quarter = 1

    def __call__(self, k, n, t):
        elapsed = time.perf_counter() - self.start
        if elapsed < QUIET_SECONDS or k == 0:
            return
        left = elapsed * (n - k) / k
        text = f"{self.label}t = {t:8.3f} s  {100.0 * k / n:5.1f} %  about {left:4.0f} s left"
        if self.tty:
            print(f"\r{text}", end="", file=sys.stderr, flush=True)
            self.shown = True
        elif 4 * k >= self.next_quarter * n:
            print(text, file=sys.stderr, flush=True)
            self.next_quarter = 4 * k // n + 1

    def done(self):
        if self.shown:
            print(file=sys.stderr)


def _summary(metrics: dict) -> str:
    parts = []
    for key in SUMMARY_KEYS:
        v = metrics.get(key)
        if v is not None:
            parts.append(f"  {key:20s} {v:.4g}")
    if metrics.get("measures_note"):
        parts.append(f"  {metrics['measures_note']}")
    return "\n".join(parts) if parts else "  no measures: the system defines none ([metrics])"


def _cmd_build(args) -> int:
    from .build import main as build_main
    return build_main([*args.models, *(["--out", str(args.out)] if args.out is not None else [])])


def _cmd_list_scenarios() -> int:
    from .scenarios import list_scenarios
    scenarios = list_scenarios()
    width = max(len(n) for n in scenarios)
    for name, description in scenarios.items():
        print(f"{name:{width}s}  {description}")
    return 0


def _stamp() -> str:
    return f"{datetime.datetime.now():%Y%m%d-%H%M%S}"


#: the output folder of the running command, named in the one-line failure message
_CURRENT_OUT: list = []


def _cmd_run(args) -> int:
    from .master import run_system
    from .output import OutputFolder

    if args.list_scenarios:
        return _cmd_list_scenarios()
    args.fmu_dir = _fmu_dir(args)
    system = _load_system(args)
    controller = None
    if args.controller:
        if "controller" not in system.instances:
            raise ConfigError("--controller: the system has no instance named 'controller'")
        controller = _controller_fmu(args.controller)
        from .compare import with_controller
        system = _with_scenario_controller(args, with_controller(system, controller))
    label = (args.controller or "afsmc").lower() if not (args.controller or "").endswith(".fmu") else Path(args.controller).stem
    progress = Progress()
    with OutputFolder(args.out, "runs", f"{label}-{_stamp()}", args.overwrite,
                      inputs=_inputs(args, system)) as folder:
        system = _prepare(system, args.sets, args.fmu_dir)
        _CURRENT_OUT[:] = [folder.path]
        try:
            result = run_system(system, folder.work, fmu_dir=args.fmu_dir, progress=progress,
                                figures=not args.no_figures, backend=args.backend)
        finally:
            progress.done()
    print(f"run folder: {_shown(folder.path)}")
    print(f"steps: {result.steps}, co-simulation loop {result.wall_time_s:.2f} s")
    print(_summary(result.metrics))
    return 0


def _shown(path: Path) -> Path:
    """``path`` relative to the working folder when it lies below it."""
    try:
        return path.relative_to(Path.cwd())
    except (ValueError, OSError):
        return path


def _inputs(args, system) -> list:
    """The files a command reads (its system file, the FMU folder, FMU and table files):
    an --overwrite may not replace a folder that holds one."""
    files = [Path(p) for p in (args.system, args.fmu_dir) if p]
    files += system.input_files()
    return files


def _compare_folder(args, inputs=()):
    from .output import OutputFolder
    return OutputFolder(args.out, "runs", f"compare-{_stamp()}", args.overwrite, inputs=inputs)


def _cmd_compare(args) -> int:
    from .compare import compare_controllers, with_controller

    args.fmu_dir = _fmu_dir(args)
    system = _load_system(args)
    labels = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not labels:
        raise ConfigError("--controllers: empty list")
    controllers = {}
    for c in labels:
        label = c.lower() if c.lower() in CONTROLLERS else Path(c).stem
        if label in controllers:
            raise ConfigError(f"--controllers {args.controllers!r}: {label!r} is given twice")
        controllers[label] = _controller_fmu(c)
    from .system import override
    scen = _scenario(args)
    inputs = _inputs(args, system) + [Path(f) for f in controllers.values() if f.lower().endswith(".fmu")]
    with _compare_folder(args, inputs) as folder:
        for fmu in controllers.values():
            _prepare(_with_scenario_controller(args, with_controller(system, fmu)), args.sets, args.fmu_dir)
        _CURRENT_OUT[:] = [folder.path]
        if scen is not None and scen.controller_parameters:
            results = _compare_scenario(args, scen, override(system, args.sets), controllers, folder.work)
        else:
            results = compare_controllers(override(system, args.sets), controllers, folder.work,
                                          fmu_dir=args.fmu_dir,
                                          progress_factory=lambda label: Progress(f"{label}: "),
                                          figures=not args.no_figures, backend=args.backend)
        table = (folder.work / "comparison.md").read_text()
    out = _shown(folder.path)
    print(table, end="")
    _print_notes(results)
    print(f"written: {out / 'comparison.csv'}, {out / 'comparison.md'}")
    return 0


def _compare_scenario(args, scen, system, controllers, out: Path) -> dict:
    """compare_controllers for a scenario with controller parameters: they are set on
    each controller after it is chosen (compare_controllers would drop them). Returns
    label -> run result."""
    from .compare import overlay_figures, with_controller, write_table
    from .master import run_system
    from .system import override
    results = {}
    for label, fmu in controllers.items():
        progress = Progress(f"{label}: ")
        try:
            sys_l = override(scen.apply_controller_parameters(with_controller(system, fmu)), args.sets)
            results[label] = run_system(sys_l, out / label, fmu_dir=args.fmu_dir, progress=progress,
                                        figures=not args.no_figures, backend=args.backend)
        finally:
            progress.done()
    write_table({k: r.metrics for k, r in results.items()}, out)
    if not args.no_figures:
        overlay_figures({k: r.run_dir / "results.csv" for k, r in results.items()}, system, out)
    return results


def _print_notes(results: dict) -> None:
    """The runs' measures_note lines (why a measure is n/a), each once."""
    for note in dict.fromkeys(r.metrics.get("measures_note") for r in results.values()):
        if note:
            print(note)


def _cmd_export_ssp(args) -> int:
    from .build import ensure_fmus
    from .master import resolve_fmus
    from .output import check_output_file
    from .ssp import export_ssp, signal_models

    if not str(args.file).lower().endswith(".ssp"):
        raise ConfigError(f"export-ssp: {str(args.file)!r} must end in .ssp")
    target = check_output_file("export-ssp", args.file)
    args.fmu_dir = _fmu_dir(args)
    system = _load_system(args)
    if args.controller:
        if "controller" not in system.instances:
            raise ConfigError("--controller: the system has no instance named 'controller'")
        from .compare import with_controller
        system = _with_scenario_controller(args, with_controller(system, _controller_fmu(args.controller)))
    system = _prepare(system, args.sets, args.fmu_dir)
    from .degrade import usable
    from .master import load_models
    # what cosim run would run: without the measures a swapped-in FMU cannot feed
    system = usable(system, load_models(system, fmu_dir=args.fmu_dir))[0]
    paths = resolve_fmus(system, fmu_dir=args.fmu_dir)
    signals = ensure_fmus(signal_models(system), args.fmu_dir)
    out = export_ssp(system, paths, signals, target)
    print(f"written: {_shown(out)} ({len(system.instances)} FMU instances, {len(system.sources)} signal sources)")
    return 0


#: options whose empty value has its own message (an empty --out or export-ssp FILE)
_OWN_EMPTY_CHECK = {"out", "file", "fmu_dir", "command"}


def _refuse_empty(args) -> None:
    """``--system ''`` (an unset shell variable) was taken as not given: the default ran
    instead. Every option given an empty or blank text is refused."""
    for key, value in vars(args).items():
        if isinstance(value, str) and not value.strip() and key not in _OWN_EMPTY_CHECK:
            raise ConfigError(f"--{key.replace('_', '-')} {value!r}: an empty value; give one or leave the "
                              "option out")


def _where() -> str:
    return f" (output so far in {_shown(_CURRENT_OUT[0])})" if _CURRENT_OUT and _CURRENT_OUT[0].is_dir() else ""


def _on_terminate(signum, frame) -> None:
    """SIGTERM/SIGHUP (a CI timeout, a closed terminal) end a command as Ctrl-C does:
    complete rows kept, metrics.json written, workers stopped, exit 130. Inside the
    co-simulation loop the loop's own SIGINT handler defers it to the next step."""
    from .loop import interrupt_running
    if not interrupt_running(frame):
        raise KeyboardInterrupt


def _handle_termination() -> None:
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        return
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None and signal.getsignal(sig) is signal.SIG_DFL:
            signal.signal(sig, _on_terminate)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    own = _command_of(argv) in _OWN_COMMANDS
    args = _parser(all_commands=not own).parse_args(argv)
    _handle_termination()
    handlers = {"build": _cmd_build, "run": _cmd_run, "compare": _cmd_compare, "export-ssp": _cmd_export_ssp}
    if not own:
        from .bench.cli import cmd_bench
        from .sweep import cmd_sweep
        handlers.update(sweep=cmd_sweep, bench=cmd_bench)
    _CURRENT_OUT.clear()
    try:
        _refuse_empty(args)
        return handlers[args.command](args)
    except ConfigError as exc:
        print(f"cosim: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"cosim: run failed: {exc}{_where()}", file=sys.stderr)
        return 1
    except BuildError as exc:
        print(f"cosim: build failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"cosim: interrupted; results up to the last complete row are kept{_where()}", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (`cosim ... | head`): stop quietly, as a shell tool
        # does, and keep the interpreter's final flush from failing on the closed pipe
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cosim: error: {where}{exc.strerror or exc}{_where()}", file=sys.stderr)
        return 1
    except Exception as exc:      # a bug: still one line (COSIM_TRACEBACK=1 shows where)
        import os
        if os.environ.get("COSIM_TRACEBACK"):
            raise
        text = " ".join(str(exc).split())
        print(f"cosim: internal error: {type(exc).__name__}: {text}{_where()} (COSIM_TRACEBACK=1 shows the "
              "traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
