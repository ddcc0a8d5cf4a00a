"""The ``cosim`` command line: build the FMUs, run a co-simulation, compare controllers,
sweep parameters, benchmark controllers, export SSP.

Every option of every subcommand is parsed here (and only here); each command then calls
the Python API (:mod:`cosim.api`, the engines :mod:`cosim.sweep.runner` and
:mod:`cosim.bench.runner`) and prints what it returns. Abbreviated options are not
accepted (``--controller`` is never taken for ``--controllers``).

Exit codes: 0 success; 1 a run failed (results up to the failure are kept); 2 input
refused before anything ran (one line on stderr); 130 interrupted by Ctrl-C.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import logging
import os
import sys
import time
from pathlib import Path

from .boundary import quote
from .errors import BuildError, ConfigError, CosimWarning, SimulationError

CONTROLLERS = {"afsmc": "AFSMC", "smc": "SMC", "pid": "PID"}
SUMMARY_KEYS = ("rms_tracking_error", "max_tracking_error", "control_tv_per_s",
                "friction_nrmse", "load_nrmse", "lumped_nrmse")
QUIET_SECONDS = 3.0  # runs shorter than this print no progress


def version() -> str:
    """The installed distribution's version (pyproject.toml), or "unknown" when running
    from a source tree that was never installed (``cosim.__version__``)."""
    from . import __version__
    return __version__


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


def _fmi_version(text: str) -> int:
    """``--fmi`` of a run: one FMI version (2 or 3)."""
    if text.strip() in ("2", "2.0"):
        return 2
    if text.strip() in ("3", "3.0"):
        return 3
    raise argparse.ArgumentTypeError(f"{text!r}: one FMI version, 2 or 3")


def _fmi_option(p) -> None:
    """``--fmi`` of run, compare, sweep and bench: one FMI version of the built-in FMUs."""
    p.add_argument("--fmi", type=_fmi_version, default=2, metavar="2|3",
                   help="FMI version of the built-in FMUs (default 2; 3: <model>_fmi3.fmu, built if missing)")


def _backend_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=("fmi", "direct"), default="fmi",
                   help="fmi (default): run the FMUs through fmpy; direct: run the built-in models' Python "
                        "classes in-process without the FMI layer (debugging, baseline)")


class Parser(argparse.ArgumentParser):
    """argparse with its refusal in one line (no usage block): what is wrong, and where
    to read what is allowed; no abbreviated options (``allow_abbrev=False``: a prefix of
    an option is an unknown option, never another one). Subcommand parsers are of this
    class too."""

    def __init__(self, *args, **kwargs):
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _controllers_option(p, tail: str, old_spelling: bool = True) -> None:
    """``--controllers`` of compare, sweep and bench: one name, one list syntax (commas, spaces
    or both: ``--controllers afsmc,pid`` = ``--controllers afsmc pid``). Sweep and bench took
    ``--controller`` before: still read, with a line saying it goes in the next release."""
    p.add_argument("--controllers", nargs="+", metavar="CTRL",
                   help=f"controllers, comma- or space-separated: afsmc, smc, pid or .fmu files; {tail}")
    if old_spelling:
        p.add_argument("--controller", dest="controllers_old", nargs="+", metavar="CTRL", help=argparse.SUPPRESS)


def _controllers(args, command: str) -> list[str] | None:
    """The controllers of ``--controllers`` (or its old spelling) as a list, None if not given."""
    given, old = args.controllers, getattr(args, "controllers_old", None)
    if old is not None:
        if given is not None:
            raise ConfigError("--controller and --controllers: give the controllers once, with --controllers")
        print(f"cosim: warning: cosim {command} --controller is the old spelling of --controllers; it is read "
              "for this release and goes in the next", file=sys.stderr)
        given = old
    if given is None:
        return None
    items = [c.strip() for word in given for c in word.split(",")]
    if not all(items):
        raise ConfigError(f"--controllers {quote(' '.join(given))}: an empty item in the list")
    return items


def _sweep_options(p: argparse.ArgumentParser) -> None:
    from .sweep.design import builtin_studies
    g = p.add_argument_group("what to run")
    g.add_argument("--study", metavar="NAME|FILE",
                   help=f"study file (TOML) or shipped study ({', '.join(builtin_studies()) or 'none'})")
    g.add_argument("--system", metavar="FILE", help="base system (TOML, JSON, SSP or a scenario file); default: the "
                                                  "study's, else the paper scenario")
    g.add_argument("--scenario", metavar="NAME",
                   help="a named robustness scenario as the base system (list: cosim run --list-scenarios); its "
                        "controller parameters are set on every controller the sweep runs")
    g.add_argument("--plant", metavar="FILE.fmu", help="plant FMU to use instead of DCMotor")
    _controllers_option(g, "several = one more design dimension (column 'controller'); default: the system's "
                           "controller")
    g.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                   help="fixed value for every case, e.g. plant.sigma1=2.5 or source.2.frequency=2 (repeatable)")
    g.add_argument("--stop-time", type=float, metavar="S", help="stop time [s]")
    g.add_argument("--step", type=float, metavar="S", help="communication step [s]")
    g.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), help="coupling algorithm")
    g.add_argument("--window-start", type=float, metavar="S", help="start of the measures' window [s]")
    g.add_argument("--fmu-dir", metavar="DIR", help="where built-in FMUs are built and cached")
    _fmi_option(g)
    d = p.add_argument_group("design (names: INSTANCE.PARAMETER or source.N.FIELD, N = 1-based index in [[sources]])")
    d.add_argument("--grid", action="append", default=[], metavar="NAME=VALUES",
                   help="grid axis: 'a,b,c', 'a:b:N' (N linearly spaced, ends included) or 'a:b:logN' "
                        "(log-spaced); several --grid make a full grid (repeatable)")
    d.add_argument("--random", action="append", default=[], metavar="NAME=DIST",
                   help="Monte Carlo parameter: uniform:LO:HI, normal:MEAN:STD or loguniform:LO:HI (repeatable); "
                        "combined with the grid as a product")
    d.add_argument("--samples", type=int, metavar="N", help="number of Monte Carlo samples")
    d.add_argument("--seed", type=int, metavar="N", help="random seed (default: the study's, else 0)")
    e = p.add_argument_group("execution")
    e.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"worker processes (default: the number of cores, {os.cpu_count()})")
    e.add_argument("--dask", metavar="ADDRESS",
                   help="run on a Dask distributed cluster (tcp://host:8786), or 'local' for a LocalCluster with "
                        "--workers processes; needs the 'dask' extra")
    e.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                   help="timeout to reach the Dask scheduler (default 5 s)")
    o = p.add_argument_group("output")
    o.add_argument("--out", metavar="DIR", help="output folder (default: a new folder runs/sweep-<study>-<time>[-n])")
    o.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: skip the cases already in its summary.csv")
    o.add_argument("--retry-failed", action="store_true", help="with --resume: run failed cases again")
    o.add_argument("--keep-runs", action="store_true",
                   help="keep every case's run folder (results.csv, metrics.json, system.json) in DIR/runs/<case_id>")
    o.add_argument("--results", choices=("csv", "npz"), default="csv",
                   help="with --keep-runs: each kept run's rows as results.csv (default) or results.npz")
    o.add_argument("--no-figures", action="store_true", help="skip the sweep figures")
    o.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    o.add_argument("--dry-run", action="store_true", help="check everything, list the cases, run nothing")


def _bench_options(p: argparse.ArgumentParser) -> None:
    from .bench.plan import BASELINES, CONVERGED_LENGTH, DEFAULT_STOP_TIME, PAPER_WINDOW
    _controllers_option(p, "with the controller interface; required")
    from .bench.suite import suite_names
    p.add_argument("--suite", default="standard", metavar="NAME", help=f"{' | '.join(suite_names())} (default standard)")
    p.add_argument("--seeds", default="train", metavar="SEEDS",
                   help="train (default), test, or integers and ranges: 7,8 or 10-14 (ignored by robustness)")
    p.add_argument("--stop-time", type=float, default=DEFAULT_STOP_TIME, metavar="S",
                   help=f"length T of every run [s] (default {DEFAULT_STOP_TIME:g}); the windows follow it: paper "
                        f"[{PAPER_WINDOW[0]:g}, min(T, {PAPER_WINDOW[1]:g})] s, converged the last "
                        f"{CONVERGED_LENGTH:g} s (see the description)")
    p.add_argument("--baselines", default=",".join(BASELINES), metavar="LIST",
                   help="comma-separated baselines the ratios refer to, run if not listed in --controllers "
                        "(default smc,pid; 'none' for none)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"worker processes (default: the number of cores, {os.cpu_count()})")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on a Dask cluster (tcp://host:8786) or 'local'; needs the 'dask' extra")
    p.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                   help="timeout to reach the Dask scheduler (default 5 s)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: a new folder runs/bench-<suite>-<time>[-n]); "
                                                "a folder holding other output (a run, a sweep) is refused")
    p.add_argument("--resume", action="store_true", help="continue in --out: skip the runs already in runs.csv")
    p.add_argument("--fmu-dir", metavar="DIR", help="where built-in FMUs are built and cached")
    _fmi_option(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")


def _bench_texts() -> tuple[str, str]:
    from .bench.plan import CONVERGED_LENGTH, PAPER_WINDOW
    from .bench.suite import TEST_SEEDS, TRAIN_SEEDS, suite_names
    a, b = PAPER_WINDOW
    c = CONVERGED_LENGTH
    description = ("Run every controller through every case of a scenario suite and write a scorecard: per "
                   "case rms, max, control TV and estimate nrmse over two windows, ratios to the baselines smc "
                   "and pid, per controller median and worst. The windows depend on the run length T "
                   f"(--stop-time): paper = [{a:g}, {b:g}] s and converged = the last {c:g} s, [T - {c:g}, T], "
                   f"when T >= {5 * c:g} s (the default T = 30 s); for a shorter run paper = [{a:g}, T] "
                   f"(T > {a:g} s; [T/5, T] if T <= {a:g} s) and converged = the last T/5. bench.json and "
                   "scorecard.md record the windows used.")
    epilog = (f"suites: {', '.join(suite_names())}. Seeds: train = {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} (develop "
              f"on these), test = {TEST_SEEDS[0]}-{TEST_SEEDS[-1]} (report on these), or integers/ranges "
              "such as 7,8 or 10-14. A controller FMU needs Real inputs theta_ref, omega_ref, alpha_ref, "
              "theta, omega and the output u (T_friction_hat, T_load_hat for the estimate measures).")
    return description, epilog


_SWEEP_DESCRIPTION = ("Run a parameter study: every case is a full co-simulation with the measures of "
                      "docs/design.md section 5, on local worker processes (default) or a Dask cluster. Writes "
                      "summary.csv (one row per case), sweep.json and figures.")


class _VersionAction(argparse.Action):
    """``--version``: the version looked up when asked for, not at every start."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stdout.write(f"{parser.prog} {version()}\n")     # on stdout, as argparse's own action
        parser.exit()


#: the subcommands that need neither the sweep nor the bench package; the parsers of those two
#: (which import their designs and suites) are built only for them, the top-level help or an
#: unknown command
_OWN_COMMANDS = ("build", "run", "compare", "export-ssp")


class _BuildLines(logging.Handler):
    """The build's records on a terminal: a record of a stage (compiling, packaging,
    validating one FMU) rewrites one progress line in place, ``cosim: [####------] 1 of 2
    FMUs, 23 s: validating AFSMC.fmu``; every other record is a line of its own."""

    WIDTH = 20
    #: how far into one FMU's build each stage starts (compiling takes most of a first build)
    STAGE_START = {"compile": 0.0, "package": 0.6, "validate": 0.85}

    def __init__(self, stream):
        super().__init__(logging.INFO)
        self.stream = stream
        self.start = time.perf_counter()
        self.bar = False
        self._cosim = True

    def emit(self, record):
        try:
            message = record.getMessage()
            stage, position = getattr(record, "stage", None), getattr(record, "position", None)
            if stage in self.STAGE_START and position:
                index, total = position
                starts = sorted(self.STAGE_START.values()) + [1.0]
                start = self.STAGE_START[stage]
                length = starts[starts.index(start) + 1] - start
                done = (index + start + length * min(1.0, max(0.0, getattr(record, "part", 0.0)))) / total
                filled = int(round(self.WIDTH * done))
                line = (f"cosim: [{'#' * filled}{'-' * (self.WIDTH - filled)}] {index} of {total} FMUs built, "
                        f"{time.perf_counter() - self.start:.0f} s: {message}")
                self.stream.write("\r\x1b[K" + line)
                self.bar = True
            else:
                self.stream.write(("\r\x1b[K" if self.bar else "") + f"cosim: {message}\n")
                self.bar = False
            self.stream.flush()
        except Exception:        # a broken terminal must not stop a build
            self.handleError(record)


def _show_build_progress() -> None:
    """On a terminal, the build's lines (logger ``cosim.build``: a first run builds the FMUs for
    tens of seconds) on stderr, its stages as one progress line (:class:`_BuildLines`);
    nothing extra when stderr is not a terminal."""
    log = logging.getLogger("cosim.build")
    if not sys.stderr.isatty() or any(getattr(h, "_cosim", False) for h in log.handlers):
        return
    log.addHandler(_BuildLines(sys.stderr))
    log.setLevel(logging.INFO)


def _unknown_options(parser: argparse.ArgumentParser, command: str, extra: list) -> None:
    """Exit 2 with one line naming the arguments ``command`` does not take, the nearest option
    it has and the subcommand's own --help."""
    import difflib
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    options = [o for o in sub._option_string_actions if o.startswith("--")]
    hints = []
    for word in extra:
        if word.startswith("-"):
            name = word.split("=", 1)[0]
            close = difflib.get_close_matches(name, options, n=1, cutoff=0.75)
            if close:
                hints.append(f"{name}: did you mean {close[0]}?")
    hint = "; ".join(hints) + "; " if hints else ""
    shown = " ".join(extra)
    shown = shown if len(shown) <= 200 else shown[:200] + "..."
    sub.exit(2, f"cosim {command}: error: unrecognized arguments: {' '.join(shown.split())} ({hint}see cosim "
                f"{command} --help)\n")


def _command_of(argv) -> str | None:
    """The subcommand ``argv`` starts with, or None (options first: ``cosim -h``, ``--version``)."""
    return argv[0] if argv and not argv[0].startswith("-") else None


def _parser(all_commands: bool = True) -> argparse.ArgumentParser:
    parser = Parser(prog="cosim", description=(
        "Co-simulation of a DC servo motor (LuGre friction) with an adaptive fuzzy sliding-mode "
        "controller, as FMI 2.0 co-simulation FMUs."))
    parser.add_argument("--version", action=_VersionAction, help="print the version of servo-cosim and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    from .build import FILE_HELP, FMI_HELP, MODELS_HELP
    b = sub.add_parser("build", help="build and validate the FMUs, or your own pythonfmu script (Model.py)",
                       description="Build every FMU in fmu_sources/ (or those named), post-process and validate them; "
                                   "or build your own pythonfmu slave script (path/to/Model.py) the same way "
                                   "(docs/user_fmus.md).")
    b.add_argument("models", nargs="*", help=MODELS_HELP)
    b.add_argument("--out", "-o", default=None,
                   help="output folder (default: where 'cosim run' takes its FMUs from: $COSIM_FMU_DIR or "
                        "~/.cache/servo-cosim/fmus; a run with --fmu-dir DIR uses a folder built elsewhere; for "
                        "a script of your own: the current folder)")
    b.add_argument("--file", action="append", default=[], metavar="FILE", help=FILE_HELP)
    b.add_argument("--fmi", default="2", metavar="VERSIONS", help=FMI_HELP)

    r = sub.add_parser("run", help="run a co-simulation (default: the paper scenario with AFSMC)",
                       description="Run a co-simulation and write results.csv, metrics.json, system.json and figures.")
    _experiment_options(r)
    _backend_option(r)
    r.add_argument("--list-scenarios", action="store_true",
                   help="list the named scenarios (for --scenario) with a one-line description, and exit")
    r.add_argument("--controller", metavar="afsmc|smc|pid|FILE.fmu", help="controller (default: afsmc)")
    _fmi_option(r)
    r.add_argument("--out", metavar="DIR",
                   help="run folder (default: a new folder runs/<controller>-<time>[-n]); an existing run is "
                        "only replaced with --overwrite")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run folder given by --out if it holds an earlier run")
    r.add_argument("--results", choices=("csv", "npz"), default="csv",
                   help="format of the rows: csv (default: results.csv) or npz (results.npz: float64 columns named "
                        "as results.csv's, for numpy.load and cosim.load; cheaper for long runs, written at the end)")

    c = sub.add_parser("compare", help="run AFSMC, SMC and PID on the same scenario and tabulate the measures",
                       description="Run each controller on the same scenario; write comparison.csv/.md and overlay figures.")
    _experiment_options(c)
    _backend_option(c)
    _controllers_option(c, "default afsmc,smc,pid", old_spelling=False)
    _fmi_option(c)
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
                           "libcosim and OMSimulator read it. Run it with 'cosim run --system FILE.ssp', in libcosim "
                           "(CosimExecution.from_ssp_file), Ecos (ecos simulate --path FILE.ssp --parameterSet "
                           "parameters) or OMSimulator (OMSimulator --stopTime=T FILE.ssp)."))
    e.add_argument("file", metavar="FILE.ssp", help="archive to write (written whole: a temporary name renamed); "
                                                    "an existing file only with --overwrite")
    _experiment_options(e)
    e.add_argument("--controller", metavar="afsmc|smc|pid|FILE.fmu", help="controller (default: afsmc)")
    e.add_argument("--overwrite", action="store_true", help="replace FILE.ssp if it exists")
    _fmi_option(e)

    if all_commands:
        s = sub.add_parser("sweep", help="parameter study (grid, ranges, Monte Carlo) over many co-simulations",
                           description=_SWEEP_DESCRIPTION)
        _sweep_options(s)
        description, epilog = _bench_texts()
        bp = sub.add_parser("bench", help="score controllers on a scenario suite (scorecard.csv/.md, figures)",
                            description=description, epilog=epilog)
        _bench_options(bp)
    return parser


def _api_args(args) -> dict:
    """The Python API's arguments for the experiment options of run, compare and export-ssp."""
    return {"system": args.system, "scenario": args.scenario, "plant": args.plant, "params": list(args.sets),
            "stop_time": args.stop_time, "step": args.step, "algorithm": args.algorithm, "fmu_dir": args.fmu_dir}


class Progress:
    """Progress on stderr for runs longer than QUIET_SECONDS; silent otherwise.

    On a terminal the line is rewritten in place; otherwise a line is printed at every
    quarter of the run, so logs stay readable. Time counts from the loop's first step (the
    call with ``k = 0``): building the FMUs before it is neither part of the estimate of the
    time left nor a reason to report a short loop.
    """

    def __init__(self, label=""):
        self.label = label
        self.start = time.perf_counter()
        self.shown = False
        self.tty = sys.stderr.isatty()
        self.next_quarter = 1

    def __call__(self, k, n, t):
        if k == 0:
            release_warnings()             # the run starts: what was held is now worth reading
            self.start = time.perf_counter()
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < QUIET_SECONDS:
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
    from .build_user import main as build_main
    if args.out is not None and str(args.out).strip() == "":
        raise ConfigError("--out '': an empty path; give a folder")
    return build_main([*args.models, *(["--out", str(args.out)] if args.out is not None else []),
                       *(a for f in args.file for a in ("--file", f)), "--fmi", str(args.fmi)])


def _cmd_list_scenarios() -> int:
    from .scenarios import list_scenarios
    scenarios = list_scenarios()
    width = max(len(n) for n in scenarios)
    for name, description in scenarios.items():
        print(f"{name:{width}s}  {description}")
    return 0


def _stamp() -> str:
    return f"{datetime.datetime.now():%Y%m%d-%H%M%S}"


def _cmd_run(args) -> int:
    if args.list_scenarios:
        return _cmd_list_scenarios()
    # the figure worker is started first (by main, before the command line is parsed): its
    # import of matplotlib is what the figures wait for at the end of a short run, and it
    # overlaps with everything from there on, on a core this process leaves idle
    early = _EARLY_WORKERS.pop() if _EARLY_WORKERS else None
    with contextlib.nullcontext() if args.no_figures else (early or _figure_workers()) as workers:
        from .api import NewFolder, _run

        from .api import _controller_fmu, controller_label
        if args.controller is not None:
            _controller_fmu(args.controller)       # refused here in its own words, not as a folder name
        label = controller_label(args.controller or "afsmc")
        progress = Progress()
        try:
            # the measures are printed, the rows are not: results.csv is not read back
            result = _run(**_api_args(args), controller=args.controller, backend=args.backend,
                          out=args.out if args.out is not None else NewFolder("runs", f"{label}-{_stamp()}"),
                          overwrite=args.overwrite, figures=not args.no_figures, progress=progress,
                          read_back=False, figure_workers=workers, fmi=args.fmi, results=args.results)
        finally:
            progress.done()
    print(f"run folder: {_shown(result.folder)}")
    m = result.metrics
    # the experiment as run, whatever the files left to defaults or took from a base system
    experiment = (f" (t = {m['start_time']:g} to {m['stop_time']:g} s, step {m['step']:g} s, {m['algorithm']})"
                  if all(k in m for k in ("start_time", "stop_time", "step", "algorithm")) else "")
    print(f"steps: {result.steps}{experiment}, co-simulation loop {result.wall_time_s:.2f} s")
    print(_summary(result.metrics))
    return 0


def _figure_workers():
    from .figure_worker import FigureWorkers
    # forked from this process where that is safe: numpy and the readers imported once, here
    return FigureWorkers(fork=True)


#: figure workers started by :func:`main` for a ``cosim run`` that will draw figures
_EARLY_WORKERS: list = []


def _draws_figures(argv) -> bool:
    """Whether ``argv`` is a ``cosim run`` that will draw figures, read before the parser is
    built (a third of this process's start-up): ``run`` without ``--no-figures``, help or
    ``--list-scenarios``. A command line that the parser then refuses only costs the worker
    it started (closed by :func:`main`)."""
    return _command_of(argv) == "run" and not any(
        a in ("--no-figures", "-h", "--help", "--list-scenarios") for a in argv[1:])


def _shown(path: Path) -> Path:
    """``path`` relative to the working folder when it lies below it."""
    try:
        return path.relative_to(Path.cwd())
    except (ValueError, OSError):
        return path


def _cmd_compare(args) -> int:
    from .api import NewFolder, compare_controllers

    labels = _controllers(args, "compare") or ["afsmc", "smc", "pid"]
    args.controllers = ",".join(labels)
    from .api import controller_label
    seen = set()
    for c in labels:
        if controller_label(c) in seen:
            raise ConfigError(f"--controllers {args.controllers!r}: {controller_label(c)!r} is given twice")
        seen.add(controller_label(c))
    result = compare_controllers(labels, **_api_args(args), backend=args.backend,
                     out=args.out if args.out is not None else NewFolder("runs", f"compare-{_stamp()}"),
                     overwrite=args.overwrite, figures=not args.no_figures,
                     progress=lambda label: Progress(f"{label}: "), fmi=args.fmi)
    out = _shown(result.folder)
    print((result.folder / "comparison.md").read_text(), end="")
    _print_notes(result.results)
    print(f"written: {out / 'comparison.csv'}, {out / 'comparison.md'}")
    return 0


def _print_notes(results: dict) -> None:
    """The runs' measures_note lines (why a measure is n/a), each once."""
    for note in dict.fromkeys(r.metrics.get("measures_note") for r in results.values()):
        if note:
            print(note)


def _cmd_export_ssp(args) -> int:
    from .api import export_ssp, prepare

    out = export_ssp(args.file, **_api_args(args), controller=args.controller, overwrite=args.overwrite, fmi=args.fmi)
    system = prepare(**_api_args(args), controller=args.controller)
    print(f"written: {_shown(out)} ({len(system.instances)} FMU instances, {len(system.sources)} signal sources)")
    return 0


def _echo(line: str) -> None:
    """A line of a sweep or a benchmark on stdout; the first one says it starts: the warnings
    held until then are printed first (:func:`release_warnings`)."""
    release_warnings()
    print(line, flush=True)


def _cmd_sweep(args) -> int:
    from .sweep.runner import SweepOptions, run_sweep
    controllers = _controllers(args, "sweep")
    args.controller = ",".join(controllers) if controllers else None
    outcome = run_sweep(SweepOptions.from_namespace(args), echo=_echo)
    return 130 if outcome.interrupted else 0


def _cmd_bench(args) -> int:
    from .bench.runner import BenchOptions, run_bench
    args.controller = _controllers(args, "bench")
    if not args.controller:
        raise ConfigError("--controllers is required: the controllers to score (afsmc, smc, pid or .fmu files)")
    outcome = run_bench(BenchOptions.from_namespace(args), echo=_echo)
    return 130 if outcome.interrupted else 0


#: options whose empty value has its own message (an empty --out or export-ssp FILE)
_OWN_EMPTY_CHECK = {"out", "file", "fmu_dir", "command"}


def _refuse_empty(args) -> None:
    """``--system ''`` (an unset shell variable) was taken as not given: the default ran
    instead. Every option given an empty or blank text is refused."""
    for key, value in vars(args).items():
        if isinstance(value, str) and not value.strip() and key not in _OWN_EMPTY_CHECK:
            raise ConfigError(f"--{key.replace('_', '-')} {value!r}: an empty value; give one or leave the "
                              "option out")


def _where(exc: BaseException) -> str:
    """Where the output so far is, for the one-line failure message (the run folder the
    API noted on the exception, if it exists)."""
    folder = getattr(exc, "cosim_folder", None)
    return f" (output so far in {_shown(Path(folder))})" if folder is not None and Path(folder).is_dir() else ""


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
    if _draws_figures(argv):
        _EARLY_WORKERS.append(_figure_workers())
    try:
        return _main(argv)
    finally:
        while _EARLY_WORKERS:                 # not taken by the command: ended here
            _EARLY_WORKERS.pop().close()


def entry() -> None:
    """The ``cosim`` command (console script and ``python -m cosim``): :func:`main`, then the
    process exits without the interpreter's last garbage collections over everything the
    command allocated (a collection now finalises what is garbage; the live objects are
    left to the end of the process: 20 of 40 ms of a ``cosim run``'s exit)."""
    code = main()
    import gc
    gc.collect()
    gc.freeze()
    sys.exit(code)


_PYTHON_SHOWWARNING = None
#: CosimWarnings held until the run starts (None: printed as they come), and the process
#: that holds them (a forked sweep worker prints its own at once)
_HELD: list | None = None
_HOLDER = 0


def _print_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` of the command: a CosimWarning as one line ``cosim: warning: ...``,
    held until the run starts (:func:`release_warnings`): a command refused before it runs
    prints its one error line and no warning of a run that never started."""
    if issubclass(category, CosimWarning):
        text = f"cosim: warning: {' '.join(str(message).split())}"
        if _HELD is not None and os.getpid() == _HOLDER:
            _HELD.append(text)
        else:
            print(text, file=sys.stderr)
    else:
        _PYTHON_SHOWWARNING(message, category, filename, lineno, file, line)


def release_warnings(drop: bool = False) -> None:
    """Print the held warnings (or drop them: the command was refused) and print later ones
    as they come."""
    global _HELD
    held, _HELD = _HELD, None
    if held and not drop and os.getpid() == _HOLDER:
        for text in held:
            print(text, file=sys.stderr)


def _main(argv: list) -> int:
    import warnings
    global _PYTHON_SHOWWARNING, _HELD, _HOLDER
    _HELD, _HOLDER = [], os.getpid()
    if warnings.showwarning is not _print_warning:
        _PYTHON_SHOWWARNING = warnings.showwarning
        warnings.showwarning = _print_warning
    warnings.simplefilter("default", CosimWarning)     # each message once (compare runs several)
    _show_build_progress()
    parser = _parser(all_commands=_command_of(argv) not in _OWN_COMMANDS)
    args, extra = parser.parse_known_args(argv)
    if extra:
        _unknown_options(parser, args.command, extra)
    _handle_termination()
    handlers = {"build": _cmd_build, "run": _cmd_run, "compare": _cmd_compare, "export-ssp": _cmd_export_ssp,
                "sweep": _cmd_sweep, "bench": _cmd_bench}
    from .arguments import command_line_words
    try:
        try:
            _refuse_empty(args)
            with command_line_words():          # refusals name the options, not the API's keywords
                return handlers[args.command](args)
        except ConfigError:
            release_warnings(drop=True)         # the refusal is the one line
            raise
        finally:
            release_warnings()
    except ConfigError as exc:
        print(f"cosim: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"cosim: run failed: {exc}{_where(exc)}", file=sys.stderr)
        return 1
    except BuildError as exc:
        print(f"cosim: build failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f"cosim: interrupted; results up to the last complete row are kept{_where(exc)}", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (`cosim ... | head`): stop quietly, as a shell tool
        # does, and keep the interpreter's final flush from failing on the closed pipe
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cosim: error: {where}{exc.strerror or exc}{_where(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:      # a bug: still one line (COSIM_TRACEBACK=1 shows where)
        if os.environ.get("COSIM_TRACEBACK"):
            raise
        text = " ".join(str(exc).split())
        print(f"cosim: internal error: {type(exc).__name__}: {text}{_where(exc)} (COSIM_TRACEBACK=1 shows the "
              "traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
