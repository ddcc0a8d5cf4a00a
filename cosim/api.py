"""The Python API: what the ``cosim`` command does, as functions that return arrays and records.

Everything here is also reachable as ``cosim.<name>`` (``import cosim`` itself loads none of
it until a name is used). The command line (:mod:`cosim.cli`) parses its options and calls
these functions; a refusal is the same :class:`ConfigError` line, in each one's words: the
command line names its options (``--set 'plant.R=0'``, ``pass --overwrite``), the API its
keyword arguments (``params={'plant.R': 0.0}``, ``pass overwrite=True``).

Runs are in memory by default: nothing is written where you work (the co-simulation passes
through a private temporary folder, removed when the call returns). Give ``out`` to keep a
run folder as ``cosim run --out`` writes it; the same rules apply: an existing run folder is
refused unless ``overwrite=True``, which replaces it whole (no file of the earlier run stays),
and a folder holding anything that is not cosim output is never replaced.

The first call of a process may build the FMUs it needs (tens of seconds once, then they are
reused from the FMU folder). A build says what it does through :mod:`logging`, never on
stdout or stderr: logger ``cosim.build`` gives one INFO record when it starts
(``building 2 FMUs (DCMotor, AFSMC) into ...``), one per stage of each FMU (compiling its
modules, packaging, validating; with the fields ``stage``, ``fmu`` and ``position`` =
(index, total)) and one when each FMU is built. ``logging.basicConfig(level=logging.INFO)``
shows them; ``cosim run`` draws them as a progress line on a terminal.

Every function checks its arguments first, before anything is read, built, written or run
(:mod:`cosim.arguments`): a wrong type or value is a ConfigError whose one line starts with
the keyword's name (``stop_time: must be a finite number > 0, got 1e+400``), never a raw
TypeError from deep inside. The contract:

* a number (``stop_time``, ``step``, ``window_start``, a value of ``params`` or ``grid``)
  is any real number type -- ``int``, ``float``, ``numbers.Real``, a numpy integer or
  floating scalar (``np.float64(0.05)``) -- but not a bool; it must be finite and is used
  as a float; ``stop_time`` and ``step`` must be > 0;
* a flag (``overwrite``, ``figures``, ``resume``...) is ``True`` or ``False``;
* a name (``controller``, ``algorithm``, ``suite``...) is a non-empty str; a path
  (``out``, ``fmu_dir``, ``plant``, a folder or file) a non-empty str or ``os.PathLike``;
* a count (``workers``, ``samples``) an integer >= 1 (``seed`` >= 0), not a float;
* a callback (``progress`` of :func:`run` and :func:`compare_controllers`) a callable or
  None;
* a controller label (a key of the ``controllers`` dict, or a controller's name or FMU
  stem), which names its run folder, follows the one name rule
  (:func:`cosim.boundary.check_name`: an ASCII letter first, then letters, digits, ``_``,
  ``-`` or spaces), so that no label can write outside the output folder.

Arguments shared by :func:`run`, :func:`compare_controllers`, :func:`prepare` and :func:`export_ssp`:

* ``system``: ``None`` (the paper's system), the name of a built-in system
  (:func:`list_systems`), a system file (TOML, JSON, SSP or a scenario file) or a
  :class:`~cosim.system.System`;
* ``scenario``: a named scenario (:func:`list_scenarios`) or a scenario file, instead of
  ``system``; its controller parameters are set on whichever controller runs;
* ``controller``: ``"afsmc"``, ``"smc"``, ``"pid"`` or the path of an FMU with the
  controller interface; ``plant``: the path of a plant FMU (instead of DCMotor);
* ``params``: parameters as ``{"instance.name": value}``, a value a number or a bool
  (``cosim run --set``; also ``"source.N.field"``, a numeric field of the N-th signal
  source); the names are checked against the FMUs' modelDescriptions (:func:`parameters`
  lists them);
* ``stop_time``, ``step`` [s], ``algorithm`` (``"gauss-seidel"`` or ``"jacobi"``),
  ``backend`` (``"fmi"`` or ``"direct"``), ``fmu_dir`` (where built-in FMUs are built
  and cached; default ``$COSIM_FMU_DIR`` or ``~/.cache/servo-cosim/fmus``).

Errors: :class:`ConfigError` (input refused before anything ran; one line, the message
``cosim`` prints after ``cosim: error:``, naming keyword arguments where it names
options), :class:`SimulationError` (a run failed; its ``result`` holds the rows up to the
failure), :class:`BuildError` (an FMU could not be built); all are :class:`CosimError`.
Warnings (an input nothing feeds, a measure a swapped-in FMU cannot give, a sweep's measure
window that starts after ``stop_time``, a scenario parameter a benchmarked controller does
not have) are :class:`CosimWarning`, issued with :func:`warnings.warn` in the words of the
keyword arguments: ``warnings.catch_warnings(record=True)`` records them, a filter silences
them.

In a Jupyter notebook every result shows itself as a cell's value (:mod:`cosim.notebook`): the
measures as a table with their units, and its key figure inline (a run's tracking error, a
comparison's overlay of every controller's; a sweep's or a benchmark's figure from its folder).
"""
from __future__ import annotations

import contextlib
import copy
import csv
import functools
import json
import numbers
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from . import arguments as arg
from .boundary import check_name, check_regular_file, child, shown_path
from .errors import (BuildError, ConfigError, CosimError, CosimWarning, SimulationError,  # noqa: F401
                     UserScriptError, warn)
from .system import ALGORITHMS, System, system_from_dict

__all__ = ["BenchResult", "BuildError", "Comparison", "ConfigError", "CosimError", "NewFolder", "RunResult",
           "SimulationError", "SweepResult", "benchmark", "build_fmus", "compare_controllers", "export_ssp",
           "list_scenarios",
           "list_systems", "load", "parameter_sweep", "parameters", "prepare", "run"]

#: built-in controllers by the names the command line takes
CONTROLLERS = {"afsmc": "AFSMC", "smc": "SMC", "pid": "PID"}
#: metrics.json keys that describe the run rather than measure it
RUN_INFO_KEYS = ("status", "message", "wall_time_s", "steps", "steps_done", "step", "start_time", "stop_time",
                 "algorithm", "order", "fmus", "controller", "backend", "skipped", "measures_note", "unfed_inputs")
#: text columns of summary.csv, runs.csv and scorecard.csv (every other column is a number)
TEXT_COLUMNS = ("case_id", "case", "controller", "status", "message", "worker", "family", "seed_set", "base")

ProgressFn = Callable[[int, int, float], None]
#: the backends a run takes (cosim.direct.BACKENDS, not imported here: it loads the FMI layer)
BACKENDS = ("fmi", "direct")
#: the formats of a run's results file (cosim.recorder.RESULTS_FILES): results.csv, results.npz
RESULTS_FORMATS = ("csv", "npz")


# ---------------------------------------------------------------------- the API's words
#: whose words a refusal is in (cosim.arguments.VOICE): the command line sets "cli" for its
#: whole command; any other caller of a public function gets "api" (the keyword arguments)
_VOICE = arg.VOICE


def _public(controller: str = "controller"):
    """Decorator of a public function: a ConfigError leaving it is in the API's words
    (:func:`cosim.arguments.api_words`; ``controller``: the keyword ``--controller`` is in
    this function), unless the command line called it (it keeps its options' names). A
    function called inside another keeps the outer caller's words."""
    def decorate(fn):
        @functools.wraps(fn)
        def call(*args, **kwargs):
            voice = _VOICE.get() or "api"
            token = _VOICE.set(voice)
            try:
                return fn(*args, **kwargs)
            except ConfigError as e:
                if voice == "api" and e.args:
                    e.args = (arg.api_words(str(e), controller),)
                raise
            finally:
                _VOICE.reset(token)
        return call
    return decorate


def _words(text: str, controller: str = "controller") -> str:
    """``text`` in the words of the caller of the public function running now."""
    return arg.api_words(text, controller) if _VOICE.get() == "api" else text


class _WordsStream:
    """A text stream that writes the lines ``cosim: ...`` (the note of an interrupted sweep
    or benchmark) in the API's words, everything else (a progress line) as given."""

    def __init__(self, stream, controller: str):
        self._stream, self._controller = stream, controller

    def write(self, s):
        if isinstance(s, str) and s.startswith("cosim: "):
            s = arg.api_words(s, self._controller)
        return self._stream.write(s)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def _stderr_words(controller: str) -> Iterator[None]:
    """While the block runs, the lines an engine prints on stderr (``cosim: sweep
    interrupted; ... rerun with --resume ...``) are in the words of the caller (see
    :func:`_public`); its warnings are CosimWarnings in those words already."""
    if _VOICE.get() != "api":
        yield
        return
    kept = sys.stderr
    sys.stderr = _WordsStream(kept, controller)
    try:
        yield
    finally:
        if isinstance(sys.stderr, _WordsStream):
            sys.stderr = kept


# ---------------------------------------------------------------------- the arguments
def _system_arg(system):
    if system is None or isinstance(system, System):
        return system
    return arg.path(system, "system", what="a System, a built-in system name or a system file")


def _out_arg(out):
    """``out`` checked: None, a path or a :class:`NewFolder`."""
    return out if isinstance(out, NewFolder) else arg.path(out, "out", what="a folder or a NewFolder")


def _experiment_args(system=None, scenario=None, controller=None, plant=None, params=None, stop_time=None,
                     step=None, algorithm=None, fmu_dir=None) -> dict:
    """The arguments shared by run, compare_controllers, prepare and export_ssp, checked
    (ConfigError naming the keyword) and normalised (numbers as float)."""
    return {"system": _system_arg(system),
            "scenario": arg.path(scenario, "scenario", what="a scenario name (list_scenarios()) or a scenario file"),
            "controller": arg.path(controller, "controller",
                                   what="'afsmc', 'smc', 'pid' or the path of a controller FMU"),
            "plant": arg.path(plant, "plant", what="the path of a plant FMU"),
            "params": arg.params(params),
            "stop_time": arg.positive(stop_time, "stop_time"), "step": arg.positive(step, "step"),
            "algorithm": arg.choice(algorithm, "algorithm", ALGORITHMS),
            "fmu_dir": arg.path(fmu_dir, "fmu_dir", what="a folder")}


def _controller_items(controllers, name: str = "controllers", mapping: bool = True) -> list:
    """``controllers`` checked: a comma-separated text, a path, a list or tuple of names or
    paths, or (``mapping``) a dict label -> name or path; returned as given, a list for
    other iterables."""
    what = "controller names or .fmu paths: a list, a comma-separated text" + (
        " or a dict label -> controller" if mapping else "")
    if isinstance(controllers, (str, os.PathLike)):
        return arg.path(controllers, name, what=what)
    if isinstance(controllers, Mapping):
        if not mapping:
            raise ConfigError(f"{name}: must be {what}, got {arg.shown(controllers)}")
        for k, v in controllers.items():
            check_name(k, f"{name}: label")
            arg.path(v, f"{name}[{k!r}]", what="'afsmc', 'smc', 'pid' or the path of a controller FMU")
        return controllers
    if isinstance(controllers, (bytes, bytearray)) or not isinstance(controllers, Iterable):
        raise ConfigError(f"{name}: must be {what}, got {arg.shown(controllers)}")
    items = list(controllers)
    for c in items:
        arg.path(c, name, what="'afsmc', 'smc', 'pid' or the path of a controller FMU, each")
    return items


def _check_labels(items: Iterable, name: str = "controllers") -> None:
    """Every controller's label (its name or FMU stem) follows the name rule."""
    for c in items:
        for part in str(c).split(","):
            if part.strip():
                check_name(controller_label(part.strip()), f"{name}: label")


# ---------------------------------------------------------------------- folders
@dataclass(frozen=True)
class NewFolder:
    """``out=NewFolder(parent, stem)``: a new folder ``parent/stem`` of a unique name
    (``stem-2``, ``stem-3``... when it exists), created atomically when the run starts and
    removed again if the input is refused (what ``cosim run`` does without ``--out``)."""
    parent: str | Path
    stem: str

    def __post_init__(self):
        arg.path(self.parent, "NewFolder: parent", optional=False, what="a folder")
        arg.text(self.stem, "NewFolder: stem", optional=False, wanted="a folder name")
        if self.stem in (".", "..") or any(c in self.stem for c in ("/", "\\", os.sep, "\0")):
            raise ConfigError(f"NewFolder: stem must be a folder name (no path), got {arg.shown(self.stem)}")


def _output_folder(out, overwrite: bool, inputs=(), option: str = "--out"):
    from .output import OutputFolder
    if isinstance(out, NewFolder):
        return OutputFolder(None, out.parent, out.stem, False, option=option, inputs=inputs)
    return OutputFolder(out, "runs", "run", overwrite, option=option, inputs=inputs)


@contextlib.contextmanager
def _noting_folder(path: Path) -> Iterator[None]:
    """Exceptions leaving the block carry ``cosim_folder``: where the output so far is."""
    try:
        yield
    except BaseException as e:      # noqa: B902 - re-raised
        with contextlib.suppress(AttributeError, TypeError):
            e.cosim_folder = path
        raise


# ---------------------------------------------------------------------- reading results
def _read_table(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return (rows[0] if rows else []), rows[1:]


def _number(text: str) -> float:
    try:
        return float(text) if text != "" else float("nan")
    except ValueError:
        return float("nan")


def records_array(header: Sequence[str], rows: Sequence[Sequence[str]]) -> np.ndarray:
    """A CSV table as a numpy structured array with the header's names as fields: the
    columns of TEXT_COLUMNS and any column that is not all numbers are text (str), the
    others float64 (an empty cell is NaN)."""
    kinds = {}
    for j, name in enumerate(header):
        values = [r[j] for r in rows if j < len(r)]
        numeric = name not in TEXT_COLUMNS
        if numeric:
            for v in values:
                if v == "":
                    continue
                try:
                    float(v)
                except ValueError:
                    numeric = False
                    break
        width = max([len(v) for v in values] + [1])
        kinds[name] = "f8" if numeric else f"U{width}"
    arr = np.empty(len(rows), dtype=[(n, kinds[n]) for n in header])
    for j, name in enumerate(header):
        col = [r[j] if j < len(r) else "" for r in rows]
        arr[name] = [_number(v) for v in col] if kinds[name] == "f8" else col
    return arr


def _records(arr: np.ndarray) -> list[dict]:
    """Rows of a structured array as dicts (NaN -> None, numpy scalars -> Python values)."""
    out = []
    for row in arr:
        d = {}
        for name in arr.dtype.names:
            v = row[name].item()
            d[name] = None if isinstance(v, float) and v != v else v
        out.append(d)
    return out


def read_results(path: str | Path) -> np.ndarray:
    """A results.csv as a structured array: one float64 field per column, named exactly
    as the column (``"time"``, ``"plant.theta"``, ...), one element per row; the values
    are the file's to the last bit (it holds ``%.17g``). A path ending in ``.npz``: a
    results.npz (cosim.results_npz, checked as untrusted), the same array."""
    if str(path).lower().endswith(".npz"):
        from .results_npz import read_all
        return read_all(path)
    path = check_regular_file(path, "results file")      # a FIFO in a folder to load: refused
    with open(path, encoding="utf-8", errors="strict") as f:
        try:
            header = f.readline(1 << 20).rstrip("\n").split(",")
        except UnicodeDecodeError:
            raise ConfigError(f"{shown_path(path)}: not a results.csv (its header is not UTF-8 text)") from None
    if len(set(header)) != len(header) or not all(header):
        raise ConfigError(f"{shown_path(path)}: not a results.csv (its header has an empty or repeated column name)")
    dtype = np.dtype([(c, "f8") for c in header])
    # no rows: an empty array, not loadtxt's UserWarning (silencing it with catch_warnings
    # would reset Python's once-per-call-site record of the user's warnings)
    try:
        from .recorder import has_rows
        if not has_rows(path):
            data = np.empty((0, len(header)))
        else:
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except (ValueError, UnicodeDecodeError) as e:
        raise ConfigError(f"{shown_path(path)}: not a results.csv of {len(header)} numeric columns: "
                          f"{' '.join(str(e).split())[:200]}") from None
    if data.size and data.shape[1] != len(header):
        raise ConfigError(f"{shown_path(path)}: not a results.csv: {data.shape[1]} values a row, "
                          f"{len(header)} column names")
    out = np.empty(len(data), dtype=dtype)
    for j, c in enumerate(header):
        out[c] = data[:, j] if len(data) else []
    return out


def write_results(trajectories: np.ndarray, path: str | Path) -> Path:
    """Write a structured array of :func:`read_results` as results.csv, byte for byte as
    the master's recorder writes it (header, then ``%.17g`` values), through a temporary
    name renamed into place."""
    from .output import atomic_target
    names = trajectories.dtype.names
    row = ",".join(["%.17g"] * len(names)) + "\n"
    block = 10_000
    with atomic_target(path) as tmp, open(tmp, "w", newline="") as f:
        f.write(",".join(names) + "\n")
        for a in range(0, len(trajectories), block):
            part = trajectories[a:a + block]
            flat = np.column_stack([part[n] for n in names]).ravel().tolist() if len(part) else []
            f.write((row * len(part)) % tuple(flat))
    return Path(path)


# ---------------------------------------------------------------------- results
@dataclass
class RunResult:
    """One co-simulation run: what ``cosim run`` writes into its run folder, in memory.

    * ``trajectories``: numpy structured array, one float64 field per results.csv column,
      named exactly as the column (``res.trajectories["plant.theta"]``, or ``res["plant.theta"]``),
      one element per communication point t_k (row k: inputs as set for [t_k, t_k + h),
      outputs as read at t_k);
    * ``metrics``: the metrics.json record (measures, ``status``, ``steps``, the FMUs...);
      ``measures``: its measures alone (``rms_tracking_error``, ... as the system defines them);
    * ``system``: the :class:`~cosim.system.System` as run (system.json: FMU paths resolved);
    * ``folder``: the run folder, or None for a run kept in memory.
    """
    trajectories: np.ndarray
    metrics: dict
    system: System
    folder: Path | None = None
    _system_json = ""          # system.json as the master wrote it (set by from_folder), written back by save

    @classmethod
    def from_folder(cls, folder: str | Path, keep_folder: bool = True) -> "RunResult":
        """The run folder ``folder`` (a path) as a RunResult; ``keep_folder`` (a bool): whether
        the result refers to the folder."""
        folder = Path(arg.path(folder, "folder", optional=False, what="a run folder")).absolute()
        arg.flag(keep_folder, "keep_folder")
        from .recorder import results_file
        results = results_file(folder)
        for name in (results.name, "metrics.json", "system.json"):
            if not (folder / name).is_file():
                raise ConfigError(f"{folder}: not a run folder (no {name})")
        try:
            metrics = json.loads((folder / "metrics.json").read_text())
            system_text = (folder / "system.json").read_text()
            system = system_from_dict(json.loads(system_text), base_dir=folder)
        except ValueError as e:
            raise ConfigError(f"{folder}: cannot read the run: {' '.join(str(e).split())}") from None
        result = cls(read_results(results), metrics, system, folder if keep_folder else None)
        result._system_json = system_text
        return result

    # -------------------------------------------------------------- the record
    @property
    def status(self) -> str:
        """``"ok"`` or ``"failed"``."""
        return self.metrics.get("status", "")

    @property
    def message(self) -> str:
        """Why the run failed ("" if it did not)."""
        return self.metrics.get("message", "")

    @property
    def steps(self) -> int:
        """Communication steps done (of a failed run: before the failing one)."""
        return int(self.metrics.get("steps_done", self.metrics.get("steps", 0)))

    @property
    def wall_time_s(self) -> float:
        """Wall time of the co-simulation loop alone [s]."""
        return float(self.metrics.get("wall_time_s", 0.0))

    @property
    def measures(self) -> dict:
        """The measures of metrics.json (None where undefined, ``measures_note`` says why)."""
        return {k: v for k, v in self.metrics.items() if k not in RUN_INFO_KEYS}

    @property
    def columns(self) -> list[str]:
        """The results.csv column names, in file order."""
        return list(self.trajectories.dtype.names)

    def __getitem__(self, column: str) -> np.ndarray:
        if not isinstance(column, str) or column not in self.trajectories.dtype.names:
            from .errors import suggest
            raise KeyError(f"no column {arg.shown(column)}"
                           + (suggest(column, self.columns) if isinstance(column, str) else ""))
        return self.trajectories[column]

    # -------------------------------------------------------------- writing
    @contextlib.contextmanager
    def _csv(self) -> Iterator[Path]:
        """The run's results file (results.csv or results.npz), written for a run in memory."""
        from .recorder import results_file
        if self.folder is not None and results_file(self.folder).is_file():
            yield results_file(self.folder)
            return
        with _temp_folder("plot") as tmp:
            yield write_results(self.trajectories, Path(tmp) / "results.csv")

    @_public()
    def plot(self, folder: str | Path | None = None, *, overwrite: bool = False) -> list[Path]:
        """Draw the system's figures (the paper's figures 2-6 for its system) as PNG files
        into ``folder`` (a path, or None) and return their paths. Without ``folder``, into
        the run folder (a run kept in memory needs one). A folder that holds files is
        refused unless ``overwrite`` (a bool); then the figure files of the same names are
        replaced, nothing else."""
        folder = arg.path(folder, "folder", what="a folder")
        overwrite = arg.flag(overwrite, "overwrite")
        from .plots import make_figures, run_subtitle, with_measure_window
        target = _figure_folder(folder, overwrite, self.folder, "run")
        models = {n: f.get("model_name", "") for n, f in (self.metrics.get("fmus") or {}).items()
                  if isinstance(f, dict)}
        with self._csv() as csv_path:
            return make_figures(with_measure_window(self.system.figures, self.system.metrics), csv_path, target,
                                subtitle=run_subtitle(self.system.name, models))

    @_public()
    def save(self, folder: str | Path, *, overwrite: bool = False, figures: bool = True) -> Path:
        """Write this run as a run folder (results.csv, metrics.json, system.json and, if
        ``figures``, the figures), as ``cosim run --out folder`` writes it: an existing run
        folder is refused unless ``overwrite``, which replaces it whole. ``folder``: a path
        or a :class:`NewFolder`; ``overwrite``, ``figures``: bools. Returns the folder,
        which this result then refers to."""
        if not isinstance(folder, NewFolder):
            folder = arg.path(folder, "folder", optional=False, what="a folder or a NewFolder")
        overwrite, figures = arg.flag(overwrite, "overwrite"), arg.flag(figures, "figures")
        from .output import atomic_write_text
        with _output_folder(folder, overwrite, option="folder") as out:
            write_results(self.trajectories, out.work / "results.csv")
            atomic_write_text(out.work / "metrics.json", json.dumps(self.metrics, indent=2) + "\n")
            atomic_write_text(out.work / "system.json", self._system_json or self.system.to_json())
            if figures:
                kept, self.folder = self.folder, out.work
                try:
                    self.plot(out.work, overwrite=True)
                finally:
                    self.folder = kept
        self.folder = out.path
        return out.path

    def __repr__(self) -> str:
        where = f", folder={str(self.folder)!r}" if self.folder else ""
        return (f"RunResult(status={self.status!r}, steps={self.steps}, columns={len(self.columns)}, "
                f"measures={self.measures!r}{where})")

    def _repr_html_(self) -> str:
        """The run as Jupyter shows it: HTML of its table and key figure (:func:`cosim.notebook.run_html`)."""
        from .notebook import run_html
        return run_html(self)


def _compare_measures():
    from .compare import MEASURES
    return MEASURES


def _figure_folder(folder, overwrite: bool, own: Path | None, kind: str) -> Path:
    """The folder that ``plot(folder, overwrite=...)`` of a ``kind`` ("run") draws into."""
    from .output import check_writable_folder
    if folder is None:
        if own is None:
            raise ConfigError(f"folder: this {kind} was kept in memory; give the folder to draw into, "
                              "plot(folder)")
        return own
    target = Path(folder).absolute()
    if target.is_dir() and any(target.iterdir()) and not overwrite and target != own:
        raise ConfigError(f"folder {str(folder)!r}: the folder is not empty; pass overwrite=True to replace "
                          "its figures, or choose another folder")
    check_writable_folder("folder", target)
    return target


@dataclass
class Comparison:
    """Controllers run on the same system (``cosim compare``): ``results`` maps each
    controller's label to its :class:`RunResult`; ``table`` is comparison.csv as a
    structured array (``controller`` and one float64 field per measure, NaN where
    undefined), ``rows`` the same as dicts."""
    results: dict
    system: System
    folder: Path | None = None

    @property
    def table(self) -> np.ndarray:
        """comparison.csv as a structured array: ``controller``, then one float64 field per measure."""
        measures = _compare_measures()
        width = max([len(k) for k in self.results] + [1])
        arr = np.empty(len(self.results), dtype=[("controller", f"U{width}")] + [(m, "f8") for m in measures])
        for i, (label, r) in enumerate(self.results.items()):
            arr[i]["controller"] = label
            for m in measures:
                v = r.metrics.get(m)
                arr[i][m] = float("nan") if v is None else float(v)
        return arr

    @property
    def rows(self) -> list[dict]:
        """The table as dicts (None where a measure is undefined)."""
        return _records(self.table)

    @_public()
    def plot(self, folder: str | Path | None = None, *, overwrite: bool = False) -> list[Path]:
        """The overlay figures of ``cosim compare`` (tracking error and control input of
        every controller) into ``folder`` (a path; default: the comparison's folder); a
        folder that holds files is refused unless ``overwrite`` (a bool; the figures are
        replaced)."""
        folder = arg.path(folder, "folder", what="a folder")
        overwrite = arg.flag(overwrite, "overwrite")
        from .compare import overlay_figures
        target = _figure_folder(folder, overwrite, self.folder, "comparison")
        with contextlib.ExitStack() as stack:
            csvs = {label: stack.enter_context(r._csv()) for label, r in self.results.items()}
            # the units of the axes come from the FMUs a run's metrics.json names
            with _temp_folder("plot") as tmp:
                runs = {}
                for label, path in csvs.items():
                    d = Path(tmp) / f"run{len(runs)}"
                    d.mkdir()
                    os.symlink(path, d / path.name)         # results.csv or results.npz
                    (d / "metrics.json").write_text(json.dumps(self.results[label].metrics))
                    runs[label] = d / path.name
                return overlay_figures(runs, self.system, target)

    def __repr__(self) -> str:
        where = f", folder={str(self.folder)!r}" if self.folder else ""
        runs = ", ".join(f"{label!r}: {r.status!r}" for label, r in self.results.items())
        return f"Comparison(controllers={{{runs}}}, system={getattr(self.system, 'name', None)!r}{where})"

    def _repr_html_(self) -> str:
        """The comparison as Jupyter shows it: HTML of its table and overlay figure
        (:func:`cosim.notebook.comparison_html`)."""
        from .notebook import comparison_html
        return comparison_html(self)


def _description(path: Path) -> dict:
    """A study folder's description file (sweep.json, bench.json) as a dict; ``{}`` where it is
    missing or not JSON (the tables are the results; the description only labels them)."""
    try:
        return json.loads(path.read_text()) if path.is_file() else {}
    except ValueError:
        return {}


@dataclass
class SweepResult:
    """A parameter study (``cosim sweep``): ``summary`` is summary.csv as a structured
    array (``case_id``, ``controller`` if several ran, one float64 field per varied
    parameter named as given, the measures, ``status``, ``message``, ``wall_time_s``,
    ``loop_time_s``, ``worker``, ``attempts``), ``rows`` the same as dicts; ``folder`` the
    study's folder (None if kept in memory); ``description`` is sweep.json."""
    summary: np.ndarray
    description: dict
    folder: Path | None = None
    figures: list = field(default_factory=list)

    @classmethod
    def from_folder(cls, folder: str | Path, keep_folder: bool = True) -> "SweepResult":
        """The sweep folder ``folder`` (a path) as a SweepResult."""
        folder = Path(arg.path(folder, "folder", optional=False, what="a sweep folder")).absolute()
        arg.flag(keep_folder, "keep_folder")
        if not (folder / "summary.csv").is_file():
            raise ConfigError(f"{folder}: not a sweep folder (no summary.csv)")
        header, rows = _read_table(folder / "summary.csv")
        desc = _description(folder / "sweep.json")
        figures = sorted(folder.glob("*.png")) if keep_folder else []
        return cls(records_array(header, rows), desc, folder if keep_folder else None, figures)

    @property
    def rows(self) -> list[dict]:
        """summary.csv as dicts (None where a value is missing)."""
        return _records(self.summary)

    @property
    def failed(self) -> int:
        """Cases whose status is not ok."""
        return int(np.sum(self.summary["status"] != "ok")) if len(self.summary) else 0

    def __repr__(self) -> str:
        where = f", folder={str(self.folder)!r}" if self.folder else ""
        return f"SweepResult(cases={len(self.summary)}, failed={self.failed}, figures={len(self.figures)}{where})"

    def _repr_html_(self) -> str:
        """The sweep as Jupyter shows it: HTML of its table and a figure
        (:func:`cosim.notebook.sweep_html`)."""
        from .notebook import sweep_html
        return sweep_html(self)


@dataclass
class BenchResult:
    """A controller benchmark (``cosim bench``): ``scorecard`` is scorecard.csv as a
    structured array (one element per case and controller: the measures over both
    windows and the ratios to the baselines), ``runs`` is runs.csv, ``description``
    bench.json (suite, seeds, windows, controllers); ``folder`` None if kept in memory."""
    scorecard: np.ndarray
    runs: np.ndarray
    description: dict
    folder: Path | None = None
    figures: list = field(default_factory=list)

    @classmethod
    def from_folder(cls, folder: str | Path, keep_folder: bool = True) -> "BenchResult":
        """The benchmark folder ``folder`` (a path) as a BenchResult."""
        folder = Path(arg.path(folder, "folder", optional=False, what="a benchmark folder")).absolute()
        arg.flag(keep_folder, "keep_folder")
        for name in ("scorecard.csv", "runs.csv"):
            if not (folder / name).is_file():
                raise ConfigError(f"{folder}: not a benchmark folder (no {name})")
        desc = _description(folder / "bench.json")
        figures = sorted(folder.glob("*.png")) if keep_folder else []
        return cls(records_array(*_read_table(folder / "scorecard.csv")), records_array(*_read_table(folder / "runs.csv")),
                   desc, folder if keep_folder else None, figures)

    @property
    def rows(self) -> list[dict]:
        """The scorecard as dicts."""
        return _records(self.scorecard)

    @property
    def windows(self) -> dict:
        """The measure windows used: name -> [start, end] [s]."""
        return dict(self.description.get("windows", {}))

    def __repr__(self) -> str:
        where = f", folder={str(self.folder)!r}" if self.folder else ""
        controllers = sorted({str(c) for c in self.scorecard["controller"]}) \
            if "controller" in (self.scorecard.dtype.names or ()) else []
        return (f"BenchResult(controllers={controllers!r}, scorecard_rows={len(self.scorecard)}, "
                f"runs={len(self.runs)}, figures={len(self.figures)}{where})")

    def _repr_html_(self) -> str:
        """The benchmark as Jupyter shows it: HTML of its tables and a figure
        (:func:`cosim.notebook.bench_html`)."""
        from .notebook import bench_html
        return bench_html(self)


@_public()
def load(folder: str | Path):
    """The result of a folder written by ``cosim run``, ``compare``, ``sweep`` or ``bench``
    (or by this API with ``out``): a :class:`RunResult`, :class:`Comparison`,
    :class:`SweepResult` or :class:`BenchResult`. ``folder``: a path (str or os.PathLike).
    ConfigError if it holds none; a comparison's controller labels (comparison.csv) must
    follow the name rule, each one's run folder lies inside ``folder``."""
    folder = Path(arg.path(folder, "folder", optional=False, what="a folder")).absolute()
    try:
        return _load(folder)
    except ConfigError:
        raise
    except (OSError, ValueError, KeyError, IndexError, TypeError) as e:    # a damaged or foreign file in it
        detail = " ".join(str(e).split())
        raise ConfigError(f"folder {shown_path(folder)!r}: cannot be read as cosim output: {type(e).__name__}: "
                          f"{detail[:200]}") from None


def _load(folder: Path):
    from .output import output_kinds
    if not folder.is_dir():
        raise ConfigError(f"folder {str(folder)!r}: no such folder")
    kinds = output_kinds(folder)
    if "benchmark" in kinds:
        return BenchResult.from_folder(folder)
    if "sweep" in kinds:
        return SweepResult.from_folder(folder)
    if "comparison" in kinds:
        header, rows = _read_table(folder / "comparison.csv") if (folder / "comparison.csv").is_file() else ([], [])
        labels = [r[0] for r in rows if r]
        results = {lab: RunResult.from_folder(child(folder, lab, f"{folder / 'comparison.csv'}: controller"))
                   for lab in labels}
        system = next(iter(results.values())).system if results else None
        return Comparison(results, system, folder)
    if "run" in kinds:
        return RunResult.from_folder(folder)
    raise ConfigError(f"folder {str(folder)!r}: the folder holds no cosim output (results.csv, comparison.csv, "
                      "summary.csv or scorecard.csv)")


# ---------------------------------------------------------------------- what runs
def list_scenarios() -> dict[str, str]:
    """The named scenarios: name -> one-line description (``cosim run --list-scenarios``)."""
    from .scenarios import list_scenarios as _list
    return _list()


def list_systems() -> list[str]:
    """The names of the systems shipped in the package (``"paper"``)."""
    from .system_files import builtin_systems_folder
    return sorted(p.stem for p in builtin_systems_folder().glob("*.toml"))


def _controller_fmu(value: str) -> str:
    """The system's ``fmu`` for a controller name or .fmu path (ConfigError otherwise)."""
    if not isinstance(value, (str, os.PathLike)):
        raise ConfigError(f"--controller {value!r}: expected one of {', '.join(CONTROLLERS)} or a file ending in .fmu")
    value = str(value)
    key = value.lower()
    if key in CONTROLLERS:
        return CONTROLLERS[key]
    path = Path(value)
    if path.suffix.lower() != ".fmu":
        raise ConfigError(f"--controller {value!r}: expected one of {', '.join(CONTROLLERS)} or a file ending in .fmu")
    return _fmu_file("--controller", value)


def controller_label(value: str) -> str:
    """The label of a controller in tables and folders: its name, or the FMU's file stem."""
    value = str(value)
    return value.lower() if value.lower() in CONTROLLERS else Path(value).stem


def _fmu_file(option: str, value) -> str:
    """The absolute path of an existing regular file ``value`` (a folder, a FIFO or a device
    is named as such; never opened here)."""
    path = Path(value)
    if not path.exists():
        raise ConfigError(f"{option} {str(value)!r}: FMU file not found")
    try:
        check_regular_file(path, "FMU file")
    except ConfigError as e:
        raise ConfigError(f"{option} {str(value)!r}: {e}") from None
    return str(path.resolve())


def _is_path(value) -> bool:
    text = str(value)
    return isinstance(value, os.PathLike) or text.lower().endswith((".toml", ".json", ".ssp")) or "/" in text \
        or "\\" in text or Path(text).is_file()


def _scenario_of(system, scenario) -> tuple:
    """(scenario, system): the Scenario given (a name or a scenario file) or the one ``system``
    is a file of, else None; and the System of a ``system`` file, read here once (its file
    parsed once), else None."""
    from .system_files import load_scenario_file, read_system_file
    if scenario is not None:
        if system is not None:
            raise ConfigError("--scenario and --system exclude each other")
        if not isinstance(scenario, (str, os.PathLike)) or not str(scenario).strip():
            raise ConfigError(f"--scenario {scenario!r}: give a scenario name (list_scenarios()) or a scenario file")
        if _is_path(scenario):
            return load_scenario_file(scenario), None
        from .scenarios import load_scenario
        return load_scenario(str(scenario)), None
    if isinstance(system, (str, os.PathLike)) and _is_path(system):
        return read_system_file(system)
    return None, None


def _base_system(system, scen) -> System:
    from .system_files import load_builtin_system, load_system
    if scen is not None:
        return scen.apply_controller_parameters(scen.system)
    if system is None:
        return load_builtin_system("paper")
    if isinstance(system, System):
        return copy.deepcopy(system).validate()
    if not isinstance(system, (str, os.PathLike)) or not str(system).strip():
        raise ConfigError(f"--system {system!r}: give a System, a system file or a built-in system name "
                          f"({', '.join(list_systems())})")
    if _is_path(system):
        return load_system(system)
    name = str(system)
    if name in list_systems():
        return load_builtin_system(name)
    hint = f"; {name!r} is a scenario (--scenario {name}, scenario={name!r})" if name in list_scenarios() else ""
    from .errors import suggest
    raise ConfigError(f"--system {name!r}: no such file and no built-in system{suggest(name, list_systems())}{hint}")


@dataclass
class _Setup:
    """A system assembled from the arguments, not yet checked against the FMUs."""
    system: System
    scenario: Any
    sets: list
    inputs: list


def _sets(params) -> list[str]:
    """``params`` ({name: value} or "name=value" texts) as ``--set`` texts."""
    if params is None:
        return []
    if isinstance(params, str):
        raise ConfigError(f"params {params!r}: expected a dict such as {{'controller.eta': 2e-4}}")
    if isinstance(params, Mapping):
        out = []
        for k, v in params.items():
            if isinstance(v, bool):
                text = "true" if v else "false"
            elif isinstance(v, numbers.Real):
                text = repr(float(v))
            elif isinstance(v, str):
                text = v
            else:
                raise ConfigError(f"--set {k!s}={v!r}: the value must be a number or a boolean")
            out.append(f"{k}={text}")
        return out
    return [str(s) for s in params]


def _assemble(system=None, *, scenario=None, controller=None, plant=None, params=None, stop_time=None,
              step=None, algorithm=None, fmu_dir=None) -> _Setup:
    scen, loaded = _scenario_of(system, scenario)
    base = loaded if loaded is not None else _base_system(system, scen)
    if stop_time is not None:
        base.stop_time = stop_time
    if step is not None:
        base.step = step
    if algorithm:
        base.algorithm = algorithm
    if plant:
        if "plant" not in base.instances:
            raise ConfigError(f"--plant: the system has no instance named 'plant' (instances: "
                              f"{', '.join(base.instances)})")
        base.instances["plant"].fmu = _fmu_file("--plant", plant)
        base.swapped = set(base.swapped) | {"plant"}
    if controller:
        if "controller" not in base.instances:
            raise ConfigError("--controller: the system has no instance named 'controller'")
        from .compare import with_controller
        base = with_controller(base, _controller_fmu(controller))
        if scen is not None:
            base = scen.apply_controller_parameters(base)
    inputs = [Path(p) for p in (system, scenario) if isinstance(p, (str, os.PathLike)) and _is_path(p)]
    inputs += [Path(fmu_dir)] if fmu_dir is not None else []
    return _Setup(base, scen, _sets(params), inputs + base.input_files())


def _temp_folder(name: str):
    """A temporary folder of this process for the block (cosim.output.temp_folder): the next
    command removes it if this process is killed."""
    from .output import temp_folder
    return temp_folder(name)


def _check(system: System, sets: list, fmu_dir) -> System:
    """``--set`` applied and every name checked against the FMUs' modelDescriptions (the
    built-in FMUs built if needed); one warning line about an algebraic loop."""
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
    if loop:
        warn(_words(loop))
    return system


def _fmu_dir(fmu_dir):
    from .output import check_fmu_dir
    return check_fmu_dir(fmu_dir)


@_public()
def prepare(system=None, *, scenario=None, controller=None, plant=None, params=None, stop_time=None,
            step=None, algorithm=None, fmu_dir=None) -> System:
    """The :class:`~cosim.system.System` that :func:`run` with the same arguments runs,
    every name checked against the FMUs (built if needed); ConfigError otherwise. The
    arguments are those of :func:`run` (see the module's contract)."""
    kw = _experiment_args(system, scenario, controller, plant, params, stop_time, step, algorithm, fmu_dir)
    fmu_dir = _fmu_dir(kw.pop("fmu_dir"))
    setup = _assemble(kw.pop("system"), **kw, fmu_dir=fmu_dir)
    return _check(setup.system, setup.sets, fmu_dir)


@_public()
def parameters(model, *, fmu_dir=None) -> dict[str, dict]:
    """The parameters of a model, read from its FMU's modelDescription: name -> ``{"start",
    "unit", "min", "max", "description"}`` (None where not declared). ``model`` (a str or
    os.PathLike) is a controller name (``"afsmc"``), a built-in model name (``"DCMotor"``)
    or an .fmu path; ``fmu_dir``: a folder or None."""
    from .fmu_loader import ModelInfo
    model = arg.path(model, "model", optional=False, what="a model name, a controller name or an .fmu path")
    fmu_dir = arg.path(fmu_dir, "fmu_dir", what="a folder")
    text = str(model)
    if text.lower().endswith(".fmu") or "/" in text or isinstance(model, os.PathLike):
        _fmu_file("model", text)
        path = Path(text).resolve()
    else:
        from .build import discover_models, ensure_fmus
        name = CONTROLLERS.get(text.lower(), text)
        known = discover_models()
        if name not in known:
            from .errors import suggest
            raise ConfigError(f"model {text!r}: no built-in model of that name"
                              f"{suggest(name, list(known) + list(CONTROLLERS))}")
        path = Path(ensure_fmus([name], _fmu_dir(fmu_dir))[name])
    info = ModelInfo.read(path)
    out = {}
    for v in info.description.modelVariables:
        if v.causality != "parameter":
            continue
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        start = v.start
        if isinstance(start, str):
            with contextlib.suppress(ValueError):
                start = {"true": True, "false": False}.get(start.lower(), None) if v.type == "Boolean" \
                    else float(start)
        var = info.variables.get(v.name)
        out[v.name] = {"start": start, "unit": unit, "min": var.min if var else None,
                       "max": var.max if var else None, "description": v.description or ""}
    return out


# ---------------------------------------------------------------------- running
def _run_prepared(setup: _Setup, fmu_dir, out, overwrite: bool, figures: bool, progress, backend: str,
                  folder_ready: Callable[[Path], None] | None = None, read_back: bool = True,
                  figure_workers=None, results: str = "csv") -> RunResult:
    """The run of :func:`run`; with ``out`` and ``read_back=False`` the result's
    ``trajectories`` are None (results.csv not read back: the command line prints the
    measures only). ``figure_workers``: a :class:`cosim.figure_worker.FigureWorkers` the
    caller started earlier (and ends), else they are started here."""
    from .master import run_system
    if out is None:
        system = _check(setup.system, setup.sets, fmu_dir)
        with _temp_folder("run") as tmp:
            work = Path(tmp) / "run"
            try:
                # kept in memory: recorded as results.npz whatever ``results`` says (nobody sees the
                # file; the same values as results.csv, read back at a fraction of the cost)
                run_system(system, work, fmu_dir=fmu_dir, progress=progress, figures=False, backend=backend,
                           results="npz")
            except (SimulationError, KeyboardInterrupt) as e:     # the rows before it are kept in memory
                if (work / "metrics.json").is_file():
                    e.result = RunResult.from_folder(work, keep_folder=False)
                raise
            return RunResult.from_folder(work, keep_folder=False)
    with _output_folder(out, overwrite, setup.inputs) as folder, _figure_workers(figures and setup.system.figures,
                                                                                 figure_workers) as workers:
        system = _check(setup.system, setup.sets, fmu_dir)
        if folder_ready is not None:
            folder_ready(folder.path)
        with _noting_folder(folder.path):
            run_system(system, folder.work, fmu_dir=fmu_dir, progress=progress, figures=figures, backend=backend,
                       figure_workers=workers, results=results)
    if not read_back:
        return RunResult(None, json.loads((folder.path / "metrics.json").read_text()), system, folder.path)
    return RunResult.from_folder(folder.path)


@contextlib.contextmanager
def _figure_workers(wanted, started=None) -> Iterator[Any]:
    """Figure workers started now, so that they are ready when the run ends (None if
    ``wanted`` is false or none is started; see cosim.figure_worker); always ended.
    ``started``: workers the caller started (and ends), used instead."""
    if started is not None:
        yield started if wanted and started.procs else None
        return
    if not wanted:
        yield None
        return
    from .figure_worker import FigureWorkers
    workers = FigureWorkers()
    try:
        yield workers if workers.procs else None
    finally:
        workers.close()


@_public()
def run(system=None, *, scenario=None, controller=None, plant=None, params=None, stop_time=None, step=None,
        algorithm=None, backend: str = "fmi", fmu_dir=None, out=None, overwrite: bool = False,
        figures: bool = True, progress: ProgressFn | None = None, fmi: int = 2,
        results: str = "csv") -> RunResult:
    """Run one co-simulation and return its :class:`RunResult` (``cosim run``).

    In memory unless ``out`` (a folder path, or :class:`NewFolder`) is given: then the run
    folder is written as ``cosim run --out`` writes it (with the figures unless
    ``figures=False``; an existing run folder only with ``overwrite=True``, replaced
    whole). ``progress(k, N, t_k)`` (a callable, or None) is called about 100 times. A run
    that fails raises :class:`SimulationError` whose ``result`` holds the rows before the
    failure (and, with ``out``, the folder keeps them); so does the ``KeyboardInterrupt``
    of a Ctrl-C.

    Arguments (checked before anything runs; ConfigError naming the keyword): ``system``
    None, a System, a name or a path; ``scenario``, ``controller``, ``plant``,
    ``fmu_dir`` None or a non-empty str or os.PathLike; ``params`` None or a dict
    name -> number or bool; ``stop_time``, ``step`` None or a number > 0 (numpy scalars
    too); ``algorithm`` None, ``"gauss-seidel"`` or ``"jacobi"``; ``backend`` ``"fmi"`` or
    ``"direct"``; ``overwrite``, ``figures`` bools; ``fmi`` 2 (default) or 3: the built-in
    FMUs in that FMI version (docs/fmi3.md; a system may also name ``<model>_fmi3``);
    ``results`` ``"csv"`` (default: results.csv) or ``"npz"``: the rows as results.npz,
    float64 columns named as results.csv's (``numpy.load``; :func:`load` reads either),
    cheaper to write and read for long runs, packed when the run ends."""
    kw = _experiment_args(system, scenario, controller, plant, params, stop_time, step, algorithm, fmu_dir)
    return _run(kw.pop("system"), **kw, backend=arg.choice(backend, "backend", BACKENDS, optional=False),
                out=_out_arg(out), overwrite=arg.flag(overwrite, "overwrite"), figures=arg.flag(figures, "figures"),
                progress=arg.callback(progress, "progress"), fmi=_fmi_arg(fmi),
                results=arg.choice(results, "results", RESULTS_FORMATS, optional=False))


def _fmi_arg(fmi) -> int:
    if isinstance(fmi, bool) or fmi not in (2, 3):
        raise ConfigError(f"fmi={fmi!r}: the FMI version of the built-in FMUs is 2 (the default) or 3")
    return int(fmi)


def _in_version(system: System, fmi: int) -> System:
    """``system`` with its built-in FMUs in FMI version ``fmi`` (cosim.fmi3.system_in_version:
    3 names ``AFSMC`` ``AFSMC_fmi3``); the ``--fmi`` of run, compare, sweep and bench. With
    ``--backend direct`` too: the master reads the FMI 3.0 modelDescriptions and runs the
    models' classes, which are the same for both versions (cosim.direct), so the rows are
    those of FMI 2.0."""
    if fmi == 2:
        return system
    from .fmi3 import system_in_version
    return system_in_version(system, fmi)


def _run(system=None, *, scenario=None, controller=None, plant=None, params=None, stop_time=None, step=None,
         algorithm=None, backend: str = "fmi", fmu_dir=None, out=None, overwrite: bool = False,
         figures: bool = True, progress: ProgressFn | None = None, read_back: bool = True,
         figure_workers=None, fmi: int = 2, results: str = "csv") -> RunResult:
    """:func:`run`; ``read_back=False`` (``cosim run``, which prints the measures only): with
    ``out``, results.csv is not read back and the result's ``trajectories`` are None.
    ``figure_workers``: see :func:`_run_prepared`."""
    fmu_dir = _fmu_dir(fmu_dir)
    setup = _assemble(system, scenario=scenario, controller=controller, plant=plant, params=params,
                      stop_time=stop_time, step=step, algorithm=algorithm, fmu_dir=fmu_dir)
    setup.system = _in_version(setup.system, fmi)
    return _run_prepared(setup, fmu_dir, out, overwrite, figures, progress, backend, read_back=read_back,
                         figure_workers=figure_workers, results=results)


def _controller_map(controllers) -> dict[str, str]:
    """label -> controller (name or .fmu path) from a list, a comma-separated text or a dict."""
    if isinstance(controllers, Mapping):
        items = [(str(k), v) for k, v in controllers.items()]
    else:
        if isinstance(controllers, (str, os.PathLike)):
            controllers = [c for c in str(controllers).split(",")]
        items = [(controller_label(str(c).strip()), str(c).strip()) for c in controllers if str(c).strip()]
    if not items:
        raise ConfigError("--controllers: empty list")
    out: dict[str, str] = {}
    for label, c in items:
        check_name(label, "--controllers: label")     # it names the controller's run folder
        if label in out:
            raise ConfigError(f"--controllers: {label!r} is given twice")
        out[label] = c
    return out


@_public("controllers")
def compare_controllers(controllers=("afsmc", "smc", "pid"), system=None, *, scenario=None, plant=None, params=None,
            stop_time=None, step=None, algorithm=None, backend: str = "fmi", fmu_dir=None, out=None,
            overwrite: bool = False, figures: bool = True,
            progress: Callable[[str], Any] | None = None, fmi: int = 2) -> Comparison:
    """Run the same system with each controller (``cosim compare``) and return the
    :class:`Comparison`. ``controllers``: names or .fmu paths (a list, a comma-separated
    text, or a dict label -> controller); a label (a dict key, or the name or FMU stem)
    names the controller's run folder and must follow the name rule (``"../X"`` is
    refused). Each controller gets the scenario's controller parameters and ``params``.
    With ``out``, the folder holds one run folder per controller, comparison.csv,
    comparison.md and the overlay figures (rules of :func:`run`). ``progress(label)`` (a
    callable, or None) may return a progress callback for that run (with an optional
    ``done()``). ``fmi``: 2 (default) or 3, the built-in controllers and models of every run
    in that FMI version, as in :func:`run`. The other arguments are those of :func:`run`,
    checked the same way."""
    kw = _experiment_args(system, scenario, None, plant, params, stop_time, step, algorithm, fmu_dir)
    controllers = _controller_items(controllers)
    backend = arg.choice(backend, "backend", BACKENDS, optional=False)
    fmi = _fmi_arg(fmi)
    out, overwrite, figures = _out_arg(out), arg.flag(overwrite, "overwrite"), arg.flag(figures, "figures")
    progress = arg.callback(progress, "progress")
    labels = _controller_map(controllers)
    kw.pop("controller")
    fmu_dir = _fmu_dir(kw.pop("fmu_dir"))
    base = _assemble(kw.pop("system"), **kw, fmu_dir=fmu_dir)
    if "controller" not in base.system.instances:
        raise ConfigError("--controller: the system has no instance named 'controller'")
    base.system = _in_version(base.system, fmi)
    fmus = {label: _controller_fmu(c) for label, c in labels.items()}
    inputs = base.inputs + [Path(f) for f in fmus.values() if f.lower().endswith(".fmu")]

    def setups() -> dict[str, System]:
        from .compare import with_controller
        out_s = {}
        for label, fmu in fmus.items():
            s = with_controller(base.system, fmu)
            if base.scenario is not None:
                s = base.scenario.apply_controller_parameters(s)
            out_s[label] = _check(_in_version(s, fmi), base.sets, fmu_dir)
        return out_s

    def run_all(work: Path, keep: bool, draw: bool) -> dict:
        from .compare import overlay_figures, write_table
        from .master import run_system
        systems = setups()
        done = {}
        for label, s in systems.items():
            folder = child(work, label, "--controllers: label")      # inside work, whatever the label
            cb = progress(label) if progress is not None else None
            try:
                run_system(s, folder, fmu_dir=fmu_dir, progress=cb, figures=draw, backend=backend)
            finally:
                if cb is not None and hasattr(cb, "done"):
                    cb.done()
            done[label] = folder
        results = {label: RunResult.from_folder(d, keep_folder=keep) for label, d in done.items()}
        write_table({k: r.metrics for k, r in results.items()}, work)
        if draw:
            overlay_figures({k: d / "results.csv" for k, d in done.items()}, base.system, work)
        return results

    if out is None:
        with _temp_folder("compare") as tmp:
            results = run_all(Path(tmp), keep=False, draw=False)
        return Comparison(results, base.system, None)
    with _output_folder(out, overwrite, inputs) as folder:
        with _noting_folder(folder.path):
            run_all(folder.work, keep=True, draw=figures)
    return load(folder.path)


@_public()
def export_ssp(file, system=None, *, scenario=None, controller=None, plant=None, params=None, stop_time=None,
               step=None, algorithm=None, fmu_dir=None, overwrite: bool = False, fmi: int = 2) -> Path:
    """Write the system that :func:`run` with the same arguments runs as an SSP 1.0 archive
    (``cosim export-ssp``): SystemStructure.ssd, the FMUs under resources/, the signal
    sources as signal FMUs. ``file``: a path ending in .ssp in a folder that can be written
    (checked before anything is built); an existing ``file`` is refused unless
    ``overwrite`` (a bool). ``fmi`` 2 (default) or 3: every built-in FMU in the archive, the
    signal sources' too, in that FMI version (``<model>_fmi3.fmu``). The other arguments are
    those of :func:`run`, checked the same way. Returns its absolute path."""
    from .build import ensure_fmus
    from .master import load_models, resolve_fmus, usable_system
    from .output import check_output_file
    from .ssp import export_ssp as _export, signal_models
    file = arg.path(file, "file", optional=False, what="the path of the archive to write (.ssp)")
    kw = _experiment_args(system, scenario, controller, plant, params, stop_time, step, algorithm, fmu_dir)
    overwrite = arg.flag(overwrite, "overwrite")
    fmi = _fmi_arg(fmi)
    if not str(file).lower().endswith(".ssp"):
        raise ConfigError(f"export-ssp {str(file)!r}: must end in .ssp")
    target = check_output_file("export-ssp", file)
    if target.exists() and not overwrite:
        raise ConfigError(f"export-ssp {str(file)!r}: the file exists; pass --overwrite to replace it, or choose "
                          "another name")
    _check_can_write(target, file)
    fmu_dir = _fmu_dir(kw.pop("fmu_dir"))
    setup = _assemble(kw.pop("system"), **kw, fmu_dir=fmu_dir)
    system = _check(_in_version(setup.system, fmi), setup.sets, fmu_dir)
    # what cosim run would run: without the measures a swapped-in FMU cannot feed, and with
    # the same warnings (an input nothing feeds travels into the archive as it is)
    system = usable_system(system, load_models(system, fmu_dir=fmu_dir))[0]
    paths = resolve_fmus(system, fmu_dir=fmu_dir)
    signals = ensure_fmus(signal_models(system), fmu_dir, fmi=fmi)
    try:
        return Path(_export(system, paths, signals, target))
    except OSError as e:
        raise ConfigError(f"export-ssp {str(file)!r}: cannot write the archive: {e.strerror or e}") from None


def _check_can_write(target: Path, given) -> None:
    """A file can be created beside ``target`` (a folder such as /proc that the permission
    bits call writable may still refuse it): ConfigError before anything is built."""
    try:
        with tempfile.NamedTemporaryFile(dir=target.parent, prefix=f".{target.name}.probe-"):
            pass
    except OSError as e:
        raise ConfigError(f"export-ssp {str(given)!r}: cannot write into the folder {target.parent}: "
                          f"{e.strerror or e}") from None


def _paths_arg(value, name: str, what: str) -> list:
    """One path (a str or os.PathLike) or an iterable of them, as a list; ConfigError naming ``name``."""
    if isinstance(value, (str, os.PathLike)):
        return [arg.path(value, name, optional=False, what=what)]
    if isinstance(value, (bytes, bytearray, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(f"{name}: must be {what} or a list of them, got {arg.shown(value)}")
    return [arg.path(v, name, optional=False, what=f"{what}, each") for v in value]


@_public()
def build_fmus(models: Iterable[str] | None = None, *, out=None, files: Iterable = (), fmi: int = 2) -> dict[str, Path]:
    """Build and validate FMUs; name or script -> FMU path.

    ``models`` holds built-in model names (default: all of ``fmu_sources/``) and/or paths of
    your own pythonfmu slave scripts (``"path/to/Model.py"``), which get the same
    post-processing as ours (cosim/build_user.py, docs/user_fmus.md); ``files`` are the
    modules such a script needs beside it. ``out``: the folder (default: where runs take
    their FMUs from, ``$COSIM_FMU_DIR`` or ``~/.cache/servo-cosim/fmus``, for a script the
    current folder). ``models`` and ``files``: one str or os.PathLike, or a list of them;
    ``out``: a path or None. ConfigError for an argument of another type, an unknown model,
    a script that is not a pythonfmu slave or an unusable folder, BuildError if a build
    fails. ``fmi``: 2 (FMI 2.0, the default: ``Model.fmu``) or 3 (FMI 3.0: ``Model_fmi3.fmu``,
    docs/fmi3.md); call once for each version to have both."""
    from .build import build_fmu, default_fmu_dir, discover_models
    fmi = _fmi_arg(fmi)
    from .build_user import build_user_fmu, looks_like_script
    from .output import check_writable_folder
    if models is not None:
        models = _paths_arg(models, "models", "a model name or the path of a pythonfmu script")
    files = _paths_arg(files, "files", "the path of a file the script needs")
    out = arg.path(out, "out", what="a folder")
    known = discover_models()
    names = [str(m) for m in models] if models is not None else list(known)
    scripts = [m for m in names if m not in known and looks_like_script(m)]
    unknown = [m for m in names if m not in known and m not in scripts]
    if unknown:
        raise ConfigError(f"unknown model(s) {', '.join(unknown)}; known: {', '.join(known)} "
                          "(or give the path of your own pythonfmu script, Model.py)")
    files = [Path(f) for f in files]
    if files and not scripts:
        raise ConfigError("files go with a script of your own (build_fmus(['path/to/Model.py'], files=[...]))")
    built = {}
    builtin = [m for m in names if m in known]
    if builtin:
        folder = check_writable_folder("--out", out if out is not None else default_fmu_dir())
        built.update({m: build_fmu(m, folder, known[m], fmi=fmi) for m in builtin})
    if scripts:
        folder = check_writable_folder("--out", out if out is not None else Path.cwd())
        built.update({m: build_user_fmu(Path(m), folder, files, fmi=fmi) for m in scripts})
    return built


# ---------------------------------------------------------------------- studies
def _values_text(values) -> str:
    if isinstance(values, str):
        return values
    if isinstance(values, numbers.Real):
        return repr(float(values))
    return ",".join(repr(float(v)) if isinstance(v, numbers.Real) and not isinstance(v, bool) else str(v)
                    for v in values)


def _assignments(mapping, option: str, convert=str) -> list[str]:
    if mapping is None:
        return []
    if isinstance(mapping, str) or not isinstance(mapping, Mapping):
        raise ConfigError(f"{option} {mapping!r}: expected a dict of parameter name -> values")
    return [f"{k}={convert(v)}" for k, v in mapping.items()]


@contextlib.contextmanager
def _system_file(system, tmp: Path) -> Iterator[str | None]:
    """A study's base system as a file: a System or a built-in system name is written as JSON."""
    if system is None or (isinstance(system, (str, os.PathLike)) and _is_path(system)):
        yield None if system is None else str(system)
        return
    s = _base_system(system, None)
    path = tmp / "system.json"
    path.write_text(s.to_json())
    yield str(path)


def _grid_arg(grid) -> Mapping | None:
    """``grid`` checked: None or a dict name -> values (a text, a number, or numbers)."""
    if grid is None:
        return None
    wanted = ("a dict of 'instance.parameter' -> values (a list of numbers or a text 'a,b,c', 'a:b:N' or "
              "'a:b:logN')")
    if not isinstance(grid, Mapping):
        raise ConfigError(f"grid: must be {wanted}, got {arg.shown(grid)}")
    out = {}
    for k, v in grid.items():
        arg.text(k, "grid: a name", optional=False, wanted="a name 'instance.parameter'")
        if isinstance(v, str):
            out[k] = v
        elif arg.is_number(v):
            out[k] = arg.number(v, f"grid[{k!r}]")
        elif isinstance(v, (bytes, bytearray, Mapping)) or not isinstance(v, Iterable):
            raise ConfigError(f"grid[{k!r}]: must be a list of numbers or a text 'a,b,c', 'a:b:N' or 'a:b:logN', "
                              f"got {arg.shown(v)}")
        else:
            out[k] = [arg.number(x, f"grid[{k!r}]") for x in v]
    return out


def _random_arg(random) -> Mapping | None:
    """``random`` checked: None or a dict name -> distribution text."""
    if random is None:
        return None
    if not isinstance(random, Mapping):
        raise ConfigError("random: must be a dict of 'instance.parameter' -> distribution ('uniform:LO:HI', "
                          f"'normal:MEAN:STD' or 'loguniform:LO:HI'), got {arg.shown(random)}")
    for k, v in random.items():
        arg.text(k, "random: a name", optional=False, wanted="a name 'instance.parameter'")
        arg.text(v, f"random[{k!r}]", optional=False,
                 wanted="a distribution 'uniform:LO:HI', 'normal:MEAN:STD' or 'loguniform:LO:HI'")
    return random


def _engine_args(workers, dask, fmu_dir, out, kind: str) -> dict:
    """The execution and output arguments of parameter_sweep and benchmark, checked."""
    if isinstance(out, NewFolder):
        raise ConfigError(f"out: NewFolder is for run and compare_controllers; give the {kind}'s folder as a path")
    return {"workers": arg.count(workers, "workers"),
            "dask": arg.text(dask, "dask", wanted="'local' or a scheduler address such as 'tcp://host:8786'"),
            "fmu_dir": arg.path(fmu_dir, "fmu_dir", what="a folder"),
            "out": arg.path(out, "out", what="a folder")}


@_public("controllers")
def parameter_sweep(grid: Mapping | None = None, *, random: Mapping | None = None, samples: int | None = None,
          seed: int | None = None, study=None, system=None, scenario=None, plant=None, controllers=None,
          params=None, stop_time=None, step=None, algorithm=None, window_start=None, workers: int | None = None,
          dask: str | None = None, fmu_dir=None, out=None, resume: bool = False, retry_failed: bool = False,
          keep_runs: bool = False, figures: bool = True, progress: bool = False, fmi: int = 2,
          results: str = "csv") -> SweepResult:
    """Run a parameter study (``cosim sweep``) and return its :class:`SweepResult`.

    ``grid``: name -> values (a list of numbers, or a text ``"a,b,c"``, ``"a:b:N"``,
    ``"a:b:logN"``); ``random``: name -> distribution (``"uniform:LO:HI"``,
    ``"normal:MEAN:STD"``, ``"loguniform:LO:HI"``) with ``samples`` and ``seed``;
    ``study``: a shipped study name or a study file; ``controllers``: one more design
    dimension (list or comma-separated text; each label, a name or FMU stem, follows the
    name rule). Names are ``instance.parameter`` or ``source.N.field``. Runs on
    ``workers`` local processes (default: the cores) or the Dask cluster at ``dask``
    (``"local"`` for one on this machine). In memory unless ``out`` (then summary.csv,
    sweep.json and figures there; ``resume`` continues it).

    Arguments (checked before anything runs; ConfigError naming the keyword): ``samples``
    and ``workers`` None or an integer >= 1, ``seed`` None or an integer >= 0;
    ``window_start`` None or a number; ``study``, ``out``, ``fmu_dir`` None or a path;
    ``dask`` None or a non-empty str; ``resume``, ``retry_failed``, ``keep_runs``,
    ``figures``, ``progress`` bools; ``fmi`` 2 (default) or 3: the built-in FMUs of every case
    in that FMI version (sweep.json records it; ``resume`` with another is refused);
    ``results`` ``"csv"`` or ``"npz"``: the format of the runs ``keep_runs`` keeps (as in
    :func:`run`); the others as in :func:`run`."""
    from .sweep.runner import SweepOptions, run_sweep
    fmi = _fmi_arg(fmi)
    results = arg.choice(results, "results", RESULTS_FORMATS, optional=False)
    kw = _experiment_args(system, scenario, None, plant, params, stop_time, step, algorithm, None)
    grid, random = _grid_arg(grid), _random_arg(random)
    samples, seed = arg.count(samples, "samples"), arg.count(seed, "seed", minimum=0)
    study = arg.path(study, "study", what="a shipped study name or a study file")
    window_start = arg.optional_number(window_start, "window_start")
    engine = _engine_args(workers, dask, fmu_dir, out, "sweep")
    out = engine["out"]
    resume, retry_failed = arg.flag(resume, "resume"), arg.flag(retry_failed, "retry_failed")
    keep_runs, figures = arg.flag(keep_runs, "keep_runs"), arg.flag(figures, "figures")
    progress = arg.flag(progress, "progress")
    if controllers is not None:
        controllers = _controller_items(controllers, mapping=False)
        if not isinstance(controllers, (str, os.PathLike)):
            controllers = ",".join(str(c) for c in controllers)
        _check_labels([controllers])
    system, scenario, plant, params = kw["system"], kw["scenario"], kw["plant"], kw["params"]
    stop_time, step, algorithm, fmu_dir = kw["stop_time"], kw["step"], kw["algorithm"], engine["fmu_dir"]
    workers, dask = engine["workers"], engine["dask"]
    with _temp_folder("sweep") as tmp, _system_file(system, Path(tmp)) as sysfile:
        opts = SweepOptions(study=None if study is None else str(study), system=sysfile,
                            scenario=None if scenario is None else str(scenario),
                            plant=None if plant is None else str(plant), controller=controllers,
                            sets=_sets(params), stop_time=stop_time, step=step, algorithm=algorithm,
                            window_start=window_start, fmu_dir=fmu_dir,
                            grid=_assignments(grid, "grid", _values_text),
                            random=_assignments(random, "random"), samples=samples, seed=seed, workers=workers,
                            dask=dask, out=str(out) if out is not None else str(Path(tmp) / "sweep"),
                            resume=resume, retry_failed=retry_failed, keep_runs=keep_runs and out is not None,
                            no_figures=not figures or out is None, no_progress=not progress, fmi=fmi,
                            results=results)
        if out is None and resume:
            raise ConfigError("--resume needs --out DIR: the folder of the sweep to continue")
        with _stderr_words("controllers"):
            outcome = run_sweep(opts)
        if outcome.interrupted:
            raise KeyboardInterrupt
        return SweepResult.from_folder(outcome.out, keep_folder=out is not None)


def _seeds_arg(seeds) -> str:
    """``seeds`` checked: a non-empty text, an integer >= 0 or a list of them; as a text."""
    wanted = "'train', 'test', an integer >= 0, a text such as '7,8' or '10-14', or a list of integers"
    if isinstance(seeds, str):
        return arg.text(seeds, "seeds", optional=False, wanted=wanted)
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        return str(arg.count(seeds, "seeds", minimum=0, optional=False))
    if isinstance(seeds, (list, tuple)):
        return ",".join(str(arg.count(s, "seeds", minimum=0, optional=False)) for s in seeds)
    raise ConfigError(f"seeds: must be {wanted}, got {arg.shown(seeds)}")


def _baselines_arg(baselines) -> str:
    """``baselines`` checked: a comma-separated text or a list or tuple of names; as a text."""
    if isinstance(baselines, str):
        return arg.text(baselines, "baselines", optional=False, wanted="controller names ('smc,pid' or 'none')")
    if isinstance(baselines, (list, tuple)):
        names = [arg.text(b, "baselines", optional=False, wanted="a controller name, each") for b in baselines]
        return ",".join(names) if names else "none"
    raise ConfigError(f"baselines: must be a list of controller names (() for none) or a comma-separated text, "
                      f"got {arg.shown(baselines)}")


@_public("controllers")
def benchmark(controllers, *, suite: str = "standard", seeds="train", stop_time: float | None = None,
          baselines=("smc", "pid"), workers: int | None = None, dask: str | None = None, fmu_dir=None, out=None,
          resume: bool = False, figures: bool = True, progress: bool = False, fmi: int = 2) -> BenchResult:
    """Score controllers on a scenario suite (``cosim bench``) and return the
    :class:`BenchResult`. ``controllers``: names or .fmu paths with the controller
    interface (one, or a list; each label, a name or FMU stem, follows the name rule);
    ``suite``: ``standard``, ``robustness`` or ``tiny``; ``seeds``: ``"train"``,
    ``"test"``, or integers (``[7, 8]``, ``"10-14"``); ``stop_time`` [s] (a number > 0,
    default 30) sets the windows (:func:`cosim.bench.plan.windows_for`); ``baselines``:
    the controllers the ratios refer to (``()`` for none). In memory unless ``out``.
    ``workers``, ``dask``, ``fmu_dir``, ``out``, ``resume``, ``figures``, ``progress`` as
    in :func:`parameter_sweep`; ``fmi`` 2 (default) or 3: the built-in controllers and models
    of every run in that FMI version (bench.json records it); every argument is checked
    before anything runs."""
    from .bench.plan import DEFAULT_STOP_TIME
    fmi = _fmi_arg(fmi)
    from .bench.runner import BenchOptions, run_bench
    controllers = _controller_items(controllers, mapping=False)
    if isinstance(controllers, (str, os.PathLike)):
        controllers = [str(controllers)]
    _check_labels(controllers)
    suite = arg.text(suite, "suite", optional=False, wanted="a suite name ('standard', 'robustness' or 'tiny')")
    seeds, baselines = _seeds_arg(seeds), _baselines_arg(baselines)
    stop_time = arg.positive(stop_time, "stop_time")
    engine = _engine_args(workers, dask, fmu_dir, out, "benchmark")
    workers, dask, fmu_dir, out = engine["workers"], engine["dask"], engine["fmu_dir"], engine["out"]
    resume, figures, progress = arg.flag(resume, "resume"), arg.flag(figures, "figures"), arg.flag(progress, "progress")
    with _temp_folder("bench") as tmp:
        opts = BenchOptions(controller=[str(c) for c in controllers], suite=str(suite), seeds=str(seeds),
                            stop_time=DEFAULT_STOP_TIME if stop_time is None else stop_time,
                            baselines=str(baselines), workers=workers, dask=dask,
                            out=str(out) if out is not None else str(Path(tmp) / "bench"), resume=resume,
                            fmu_dir=fmu_dir, no_figures=not figures or out is None, no_progress=not progress,
                            fmi=fmi)
        if out is None and resume:
            raise ConfigError("--resume needs --out DIR: the folder of the benchmark to continue")
        with _stderr_words("controllers"):
            outcome = run_bench(opts)
        if outcome.interrupted:
            raise KeyboardInterrupt
        return BenchResult.from_folder(outcome.out, keep_folder=out is not None)
