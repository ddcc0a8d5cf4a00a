"""Hypothesis strategies over the keyword arguments of the Python API, and the check of a call.

``api_call(func)`` draws the keyword arguments of one call of ``cosim.<func>`` (``run``,
``compare_controllers``, ``parameter_sweep``, ``load``, ``export_ssp``): a valid short call
(``BASE``) with one or two of its arguments replaced by hostile values -- wrong types, numpy
scalars and arrays, integers beyond any float (10^400), NaN and infinities, empty and blank
texts, names and paths such as ``'../X'``, NUL characters, 10^5-character texts, non-callable
progress callbacks, broken :class:`~cosim.system.System` objects, fake output folders,
a plant FMU given as the controller. Values that name files of the case's folder are
:class:`Token` objects, resolved when the call is made, so that the drawn arguments print
as their reproduction.

Values that would make a valid but endless call are never drawn: no stop time or step that
makes a long run, no grid or sample count that makes many runs, no worker count beyond 1,
no Dask address (no network), no folder outside the case's (an absolute path a caller gives
is written where asked: not a fuzz finding).

:func:`check_api_call` makes the call in the case's folder (its own HOME, TMPDIR, SSP cache
and FMU folder, the working folder ``work/a/b``) with a timeout: it must return, or raise a
:class:`cosim.CosimError` (a ConfigError of one line); anything else is an internal error.
"""
from __future__ import annotations

import math
import os
import shutil
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

from .corpus import STOP_TIME
from .runner import Outcome, Workspace

FUNCTIONS = ("run", "compare_controllers", "parameter_sweep", "load", "export_ssp")


class Token:
    """A value made from the case's folder when the call is made (printed as its recipe)."""

    def __init__(self, kind: str, arg=None):
        self.kind, self.arg = kind, arg

    def __repr__(self) -> str:
        return f"<{self.kind}{'' if self.arg is None else ' ' + repr(self.arg)}>"

    def resolve(self, d, ws):
        if self.kind == "file":           # a path in the case folder, as str
            return str(d.case / self.arg)
        if self.kind == "path":           # the same as a pathlib.Path
            return d.case / self.arg
        if self.kind == "np_str":
            return np.str_(str(d.case / self.arg))
        if self.kind == "fmu_dir":
            return str(d.fmus)
        if self.kind == "escape":         # a name whose use as a path lands in the watched root
            return "x" + "/.." * 40 + f"{ws.root}/ESCAPED_api_{d.case.name}"
        if self.kind == "escape_dict":
            return {self_resolve(Token("escape"), d, ws): "afsmc"}
        if self.kind == "system":
            return broken_system(self.arg)
        if self.kind == "new_folder":
            from cosim import NewFolder
            return NewFolder(*self.arg)
        raise ValueError(self.kind)


def self_resolve(value, d, ws):
    """``value`` with every Token (also inside dicts, lists, tuples) resolved."""
    if isinstance(value, Token):
        return value.resolve(d, ws)
    if isinstance(value, dict):
        return {self_resolve(k, d, ws): self_resolve(v, d, ws) for k, v in value.items()}
    if isinstance(value, list):
        return [self_resolve(v, d, ws) for v in value]
    if isinstance(value, tuple):
        return tuple(self_resolve(v, d, ws) for v in value)
    return value


def broken_system(kind: str):
    """A System object of the paper with one field broken."""
    import copy
    from cosim.system_files import load_builtin_system
    s = copy.deepcopy(load_builtin_system("paper"))
    s.stop_time = STOP_TIME
    if kind == "nan stop":
        s.stop_time = math.nan
    elif kind == "no instances":
        s.instances = {}
    elif kind == "huge name":
        s.name = 10 ** 400
    elif kind == "instances list":
        s.instances = [1, 2]
    elif kind == "step str":
        s.step = "0.001"
    elif kind == "bad instance name":
        s.instances = {"../x": s.instances["plant"], **s.instances}
    elif kind == "connections none":
        s.connections = None
    elif kind == "sources str":
        s.sources = "sine"
    elif kind == "base_dir int":
        s.base_dir = 10 ** 400
    elif kind == "fine":
        pass
    return s


class _Opaque:
    def __repr__(self):
        return "<object>"


BIG = 10 ** 400
GENERIC = [None, "", " ", "../X", "a\0b", "x" * 100_000, BIG, -BIG, -1, 0, 1.5, math.nan, math.inf, -math.inf,
           True, False, b"bytes", [], {}, [1, 2], {"a": 1}, _Opaque(), np.float64(0.5), np.int64(3), np.bool_(True),
           np.str_("afsmc"), np.array([1.0, 2.0]), Path("../X"), complex(1, 1), Fraction(1, 3), Decimal("0.05"),
           set(), range(3), "\u2028", "名前"]
FLAGS = [True, False, None, 0, 1, "yes", "", np.bool_(True), np.bool_(False), [], 2, math.nan, _Opaque(), "False"]
NON_CALLABLE = [1, "x", _Opaque(), [], True, np.float64(1), {}, b"x", math.nan]
STOP = [0, -1, -0.0, math.nan, math.inf, -math.inf, 1e300, BIG, -BIG, "1", "abc", "0.05", None, np.float64(0.05),
        np.float32(0.05), np.int64(1), Fraction(1, 20), Decimal("0.05"), True, False, 0.05, [], 1e-300, 5e-324,
        np.array(0.05), np.array([0.05]), complex(0.05, 0), 0.1]
STEP = [0, -0.0, -1, math.nan, math.inf, -math.inf, 1e-300, 1e-9, BIG, "0.001", np.float64(0.001),
        np.float32(0.001), True, 1, 0.05, 0.03, Decimal("0.001"), Fraction(1, 1000), [], None, 0.025, 0.0125]
PARAMS = [{"plant.J": BIG}, {"plant.J": math.nan}, {"plant.J": "abc"}, {"plant.J": np.float64(0.01)},
          {"plant.J": np.int64(1)}, {"plant.J": None}, {"plant.J": []}, {"": 1}, {"../X.J": 1}, {"plant.": 1},
          {".J": 1}, {"plant.J\0": 1}, {"source.1.amplitude": 1e300}, {"source.99.amplitude": 1},
          {"source.0.amplitude": 1}, {"source.1.kind": 1}, {"plant.J": True}, "plant.J=1", ["plant.J=1"],
          ["plant.J"], [1, 2], BIG, {BIG: 1}, {None: 1}, {"plant.J": complex(1, 1)}, {"plant.J": Decimal("0.01")},
          {"plant.J": Fraction(1, 100)}, {"plant.J": 1e-300}, {"plant.v_s": 1e-300}, {"controller.u_max": -1},
          np.array([1]), {"plant.J": np.array([0.01])}, {"plant.J": "0.01"}, {"plant.J": "nan"},
          {"controller": 1}, {"source.1.amplitude": "x"}, {"plant.J": 1, "plant.J ": 2}, {"plant.nope": 1},
          {"x" * 100_000: 1}, {"plant.J": -BIG}, {"plant.J": "1e400"}]
SYSTEMS = [Token("file", "input/paper.toml"), Token("file", "input/sub"), Token("file", "input/file.txt"),
           Token("path", "input/paper.toml"), Token("np_str", "input/paper.toml"), "paper", "nope", "load_steps",
           "/nonexistent/x.toml", "x.toml", "x.ssp", "x.json", "/", ".", Token("system", "nan stop"),
           Token("system", "no instances"), Token("system", "huge name"), Token("system", "instances list"),
           Token("system", "step str"), Token("system", "bad instance name"), Token("system", "connections none"),
           Token("system", "sources str"), Token("system", "base_dir int"), Token("system", "fine"),
           Token("file", "input/runs/good"), "x" * 100_000 + ".toml", "a\0b.toml"]
SCENARIOS = ["paper", "load_steps", "nope", "", Token("file", "input/paper.toml"), Token("file", "input/sub"),
             "../X.toml", "a\0b", "sensor_all ", "LOAD_STEPS", "x" * 100_000]
CONTROLLERS_ONE = ["afsmc", "AFSMC", "pid ", "nope", "x.fmu", "../X.fmu", Token("file", "input/file.txt"),
                   Token("file", "input/sub"), "a\0b.fmu", "x" * 100_000 + ".fmu", Token("file", "fmus/DCMotor.fmu"),
                   Token("file", "fmus/PID.fmu"), Token("path", "fmus/SMC.fmu"), Token("file", "fmus/Sensor.fmu"),
                   Token("file", "input/broken.fmu"), Token("file", "input/sub.fmu")]
PLANTS = ["x.fmu", "../X.fmu", Token("file", "fmus/AFSMC.fmu"), Token("file", "fmus/Sensor.fmu"),
          Token("path", "fmus/DCMotor.fmu"), Token("file", "input/broken.fmu"), Token("file", "input/file.txt"),
          Token("file", "input/sub.fmu"), "DCMotor", "a\0b.fmu", "x" * 100_000 + ".fmu"]
FMU_DIRS = [None, "", Token("file", "input/file.txt"), Token("file", "input/paper.toml"),
            "/proc/1/x", BIG, b"x", "a\0b", "x" * 100_000, [], _Opaque(), Token("np_str", "fmus"),
            Token("path", "fmus"), 1.5, True]
OUTS = [None, "", "../X", ".", "..", Token("file", "input"), Token("file", "input/file.txt"),
        Token("file", "input/runs/good"), "a\0b", "x" * 100_000, BIG, b"out", Path("../Y"),
        Token("new_folder", ("..", "x")), Token("new_folder", ("", "../X")), Token("new_folder", (BIG, "x")),
        Token("new_folder", (".", "")), Token("new_folder", (".", "a/b")), Token("new_folder", (".", "x" * 300)),
        np.str_("../Z"), [], True, 1.5, "new/deeper/run", Token("escape")]
CONTROLLER_LISTS = [[], "", "afsmc,afsmc", ["afsmc", "AFSMC"], ["nope"], "afsmc,,pid", {"a/b": "afsmc"}, {"": "pid"},
                    {"../X": "afsmc"}, {"x": 1}, [None], [1, 2], "x" * 100_000, ["../X.fmu"], BIG,
                    np.array(["afsmc"]), ("afsmc",), {"afsmc"}, Token("escape_dict"), {"x" * 300: "pid"},
                    {"a\u2028b": "pid"}, {"afsmc": Token("file", "fmus/DCMotor.fmu")}, "afsmc, pid", ["afsmc", 7]]
GRIDS = [{"plant.J": []}, {"plant.J": "abc"}, {"": [1]}, {"../X": [1]}, {"plant.J": [math.nan]}, {"plant.J": [BIG]},
         {"plant.J": np.array([0.01])}, {"plant.J": "1:2:0"}, {"plant.J": "1:2:log0"}, {"plant.J": [True]},
         {"plant.J": [_Opaque()]}, "plant.J=1", [("plant.J", [1])], BIG, {"source.1.amplitude": [1e300]},
         {"plant.J": "1:2:-1"}, {"plant.J": [0.01, 0.01]}, {"plant.J": None}, {"plant.J": 0.01},
         {"plant.J": "0.01"}, {"plant.J": [0.01], "plant.J ": [0.02]}, {"plant.J": "1:2:1e400"}, {"x" * 100_000: [1]},
         {"plant.J": ["0.01"]}, {"controller": ["afsmc"]}, {"plant.J": [np.float64(0.01)]}, {"plant.J": "a:b:3"}]
RANDOMS = [{"plant.J": "uniform:1:2"}, {"plant.J": "uniform:2:1"}, {"plant.J": "normal:0:-1"},
           {"plant.J": "loguniform:-1:1"}, {"plant.J": "bogus"}, {"plant.J": ""}, {"plant.J": 1}, {"plant.J": None},
           "plant.J=uniform:1:2", {"": "uniform:1:2"}, {"plant.J": "uniform:nan:1"}, {"plant.J": "uniform:1e400:1"},
           [1], BIG]
COUNTS = [0, -1, BIG, 1.5, "3", math.nan, None, np.int64(1), True, [], 100_001, -BIG, np.float64(1.0)]
WORKERS = [0, -1, 1.5, "1", None, True, False, np.int64(1), math.nan, [], 1, -BIG, np.float64(1.0)]
STUDIES = ["nope", "", "../X.toml", Token("file", "input/paper.toml"), Token("file", "input/file.txt"), BIG,
           "a\0b", Token("file", "input/sub")]
WINDOWS = [math.nan, math.inf, -1.0, 1e300, BIG, "1", None, np.float64(0.0), 0.01, 0.05, 100.0, True, []]
FOLDERS = [None, "", ".", "..", "../X", "/nonexistent", Token("file", "input/file.txt"), Token("file", "input/sub"),
           Token("file", "input/runs/good"), Token("file", "input/runs/bad_json"),
           Token("file", "input/runs/bad_system"), Token("file", "input/runs/bad_results"),
           Token("file", "input/runs/cmp_escape"), Token("file", "input/runs/cmp_empty"),
           Token("file", "input/runs/sweep_ragged"), Token("file", "input/runs/bench_bad"),
           Token("file", "input/runs/results_dir"), BIG, b"x", "a\0b", "x" * 100_000, np.str_("."),
           Path("."), 1.5, [], _Opaque(), Token("path", "input/runs/good"), Token("np_str", "input/runs/good")]
SSP_FILES = ["", "x.ssp", "../X.ssp", "x.SSP", "x", ".ssp", "a\0b.ssp", "x" * 100_000 + ".ssp", BIG, b"x.ssp",
             Path("../Y.ssp"), Token("file", "input/sub"), Token("file", "input/existing.ssp"), np.str_("y.ssp"),
             "newdir/x.ssp", Token("file", "input/file.txt"), "..ssp", "x.ssp/", Token("path", "input/existing.ssp")]

#: per function: the valid call and the arguments to damage -> their hostile values
BASE = {
    "run": {"stop_time": STOP_TIME, "fmu_dir": Token("fmu_dir"), "figures": False},
    "compare_controllers": {"controllers": ["afsmc", "pid"], "stop_time": STOP_TIME, "fmu_dir": Token("fmu_dir"),
                            "figures": False},
    "parameter_sweep": {"grid": {"plant.J": [0.01]}, "stop_time": STOP_TIME, "fmu_dir": Token("fmu_dir"),
                        "workers": 1, "figures": False, "window_start": 0.0},
    "load": {"folder": Token("file", "input/runs/good")},
    "export_ssp": {"file": "x.ssp", "stop_time": STOP_TIME, "fmu_dir": Token("fmu_dir")},
}
_EXPERIMENT = {"system": SYSTEMS, "scenario": SCENARIOS, "plant": PLANTS, "params": PARAMS, "stop_time": STOP,
               "step": STEP, "algorithm": ["jacobi", "gauss-seidel", "", "JACOBI", "newton", None],
               "fmu_dir": FMU_DIRS}
POOLS = {
    "run": {**_EXPERIMENT, "controller": CONTROLLERS_ONE, "backend": ["fmi", "direct", "", "FMI", "c", None],
            "out": OUTS, "overwrite": FLAGS, "figures": FLAGS, "progress": NON_CALLABLE},
    "compare_controllers": {**_EXPERIMENT, "controllers": CONTROLLER_LISTS, "backend": ["fmi", "direct", "", None],
                            "out": OUTS, "overwrite": FLAGS, "figures": FLAGS, "progress": NON_CALLABLE},
    "parameter_sweep": {**_EXPERIMENT, "grid": GRIDS, "random": RANDOMS, "samples": COUNTS, "seed": COUNTS,
                        "study": STUDIES, "controllers": CONTROLLER_LISTS, "window_start": WINDOWS,
                        "workers": WORKERS, "out": OUTS, "resume": FLAGS, "retry_failed": FLAGS,
                        "keep_runs": FLAGS, "figures": FLAGS, "progress": FLAGS},
    "load": {"folder": FOLDERS},
    "export_ssp": {**_EXPERIMENT, "file": SSP_FILES, "controller": CONTROLLERS_ONE, "overwrite": FLAGS},
}
#: arguments whose values come from their pool only (a random number there could make a long run)
SAFE_ONLY = {"stop_time", "step", "grid", "random", "samples", "seed", "workers", "fmu_dir", "out", "file",
             "window_start", "controllers", "study", "folder"}


def value_strategy(func: str, key: str):
    pool = st.sampled_from(POOLS[func][key])
    if key in SAFE_ONLY:
        return pool
    return st.one_of(pool, st.sampled_from(GENERIC), st.text(max_size=12), st.integers(-10 ** 30, 10 ** 30),
                     st.floats())


@st.composite
def api_call(draw, func: str):
    """The keyword arguments of one call of ``cosim.<func>``: the valid call with one or two
    arguments replaced by hostile values."""
    keys = sorted(POOLS[func])
    n = draw(st.integers(1, min(2, len(keys))))
    chosen = draw(st.lists(st.sampled_from(keys), min_size=n, max_size=n, unique=True))
    kwargs = dict(BASE[func])
    for k in chosen:
        kwargs[k] = draw(value_strategy(func, k))
    return kwargs


def describe(func: str, kwargs: dict) -> str:
    def short(v):
        if isinstance(v, str) and len(v) > 40:
            return f"{v[:12]!r}*{len(v)}"
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10 ** 20:
            return f"{'-' if v < 0 else ''}10**{len(str(abs(v))) - 1}"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{short(k)}: {short(x)}" for k, x in v.items()) + "}"
        if isinstance(v, (list, tuple)) and not isinstance(v, str):
            inner = ", ".join(short(x) for x in v)
            return f"[{inner}]" if isinstance(v, list) else f"({inner})"
        r = repr(v)
        return r if len(r) <= 80 else r[:80] + "..."
    return f"cosim.{func}(" + ", ".join(f"{k}={short(v)}" for k, v in kwargs.items()) + ")"


def fill_api_folder(d, corpus_folder: Path) -> None:
    """The files that the hostile values name: a system, an empty folder, a text file, a broken
    FMU, an existing archive, and output folders (a good run and damaged ones)."""
    inp = d.input
    shutil.copyfile(corpus_folder / "files" / "paper.toml" / "paper.toml", inp / "paper.toml")
    (inp / "sub").mkdir()
    (inp / "sub.fmu").mkdir()
    (inp / "file.txt").write_text("not a system\n")
    (inp / "broken.fmu").write_bytes(b"PK\x03\x04 not really")
    (inp / "existing.ssp").write_bytes(b"an existing file")
    runs = inp / "runs"
    good = corpus_folder / "run_ok"
    if good.is_dir():
        shutil.copytree(good, runs / "good")
    for name, files in {
        "bad_json": {"results.csv": "time\n0\n", "metrics.json": "{", "system.json": "[]"},
        "bad_system": {"results.csv": "time\n0\n", "metrics.json": "{}", "system.json": '{"instances": 1}'},
        "bad_results": {"results.csv": "time,a\n0,1,2\nx\n", "metrics.json": "[]",
                        "system.json": (good / "system.json").read_text() if good.is_dir() else "{}"},
        "cmp_escape": {"comparison.csv": "controller,x\n../../x,1\n/etc,2\n,3\n"},
        "cmp_empty": {"comparison.csv": ""},
        "sweep_ragged": {"summary.csv": "case_id,status,a\n1,ok\n2,ok,3,4\n\"unterminated\n", "sweep.json": "{"},
        "bench_bad": {"scorecard.csv": "a,b\n1\n", "runs.csv": "\0\0", "bench.json": "null"},
    }.items():
        (runs / name).mkdir(parents=True)
        for f, text in files.items():
            (runs / name / f).write_text(text)
    (runs / "results_dir" / "results.csv").mkdir(parents=True)
    (runs / "results_dir" / "metrics.json").write_text("{}")
    (runs / "results_dir" / "system.json").write_text("{}")


def make_good_run(corpus_folder: Path, fmu_dir: Path) -> None:
    """A real run folder (``cosim.run(out=...)``) for ``load`` to read."""
    import warnings

    import cosim
    target = corpus_folder / "run_ok"
    if target.is_dir():
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cosim.run(stop_time=STOP_TIME, fmu_dir=str(fmu_dir), out=str(target), figures=False)


def stable_multiprocessing_temp(folder: Path) -> None:
    """Give this process's multiprocessing a temporary folder that outlives the cases.

    A sweep's fork server keeps its socket in the folder multiprocessing chose when it
    started (``$TMPDIR/cosim_mp_PID``, cosim.sweep.execute.client_temp_dir); a case's TMPDIR
    is removed after the case, so a later sweep of the same process could not reach the
    server. The harness, not the code under test, removes folders under a running process."""
    from multiprocessing import process
    config = process.current_process()._config
    current = config.get("tempdir")
    if current is None or not os.path.isdir(current):
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        config["tempdir"] = str(folder)


def stable_sweep_server(folder: Path) -> None:
    """Start the sweeps' fork server now, with its own HOME and TMPDIR in ``folder``.

    The fork server outlives the call that started it: every later sweep's workers are
    forked from it and inherit its environment. Started inside a case, it would keep that
    case's HOME and TMPDIR, which are removed after the case, and the workers of later cases
    would write their caches there (a harness artefact: a process does not change its HOME
    between two calls). Its socket folder too (:func:`stable_multiprocessing_temp`)."""
    folder = Path(folder)
    stable_multiprocessing_temp(folder / "mp")
    from cosim.sweep.execute import mp_context
    ctx = mp_context()
    if ctx.get_start_method() != "forkserver":
        return
    from multiprocessing import forkserver
    keys = ("HOME", "TMPDIR")
    saved = {k: os.environ.get(k) for k in keys}
    for k in keys:
        (folder / k.lower()).mkdir(parents=True, exist_ok=True)
        os.environ[k] = str(folder / k.lower())
    try:
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def check_api_call(ws: Workspace, func: str, kwargs: dict, case_id: str, keep: Path | None = None) -> Outcome:
    """Call ``cosim.<func>(**kwargs)`` in a fresh case folder; the outcome (module docstring)."""
    import cosim
    if func == "parameter_sweep":
        stable_sweep_server(ws.root.parent / f"{ws.root.name}-sweeps")
    d = ws.make_dirs(case_id)
    fill_api_folder(d, ws.corpus.folder)
    fn = getattr(cosim, func)
    # resolved inside the call: a NewFolder or a System refusing its arguments is the API's answer
    out, _ = ws.call(d, lambda: fn(**self_resolve(kwargs, d, ws)), None, stage="api")
    out.message = out.message or ""
    out.api = describe(func, kwargs)
    if keep is not None and not out.ok:
        target = Path(keep) / case_id
        target.mkdir(parents=True, exist_ok=True)
        (target / "call.txt").write_text(out.api + "\n")
    shutil.rmtree(d.case, ignore_errors=True)
    return out
