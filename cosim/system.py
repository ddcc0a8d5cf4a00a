"""System description: FMU instances, connections, signal sources, experiment, metrics, figures.

Contract:
  * A ``System`` is plain data. Build it with the dataclasses, with ``system_from_dict``
    (the schema below) or with ``cosim.system_files.load_system(path)`` (TOML, JSON or SSP).
    ``System.to_dict()`` / ``to_json()`` give back the same schema (``system.json``).
  * ``System.validate()`` runs every check that needs no FMU (experiment, names of
    instances, inputs fed twice, order) and raises ``ConfigError`` with one line.
    Checks that need the FMUs' modelDescription (variable names, causality, type,
    parameter names) are in ``cosim.fmu_loader.check_system``.
  * ``override(system, ["inst.name=value", ...])`` returns a copy with parameters set;
    ``check_param_name``, ``apply_params`` and ``parse_set_value`` are its parts (also
    used by ``cosim sweep`` and the Python API): names ``inst.param`` or ``source.N.field``.

Schema (keys; everything is SI, times in s; declared in ``cosim.system_schema``, published as
cosim/system.schema.json and docs/system_file.md)::

    name = "..."                    # optional, free text
    start_time = 0.0                # [s], default 0
    stop_time = 10.0                # [s], required, > start_time
    step = 1e-3                     # communication step h [s]; (stop-start)/h integer
    algorithm = "gauss-seidel"      # or "jacobi"
    order = ["controller", "plant"] # optional Gauss-Seidel order (all instances)
    [instances.<name>]
    fmu = "DCMotor"                 # built-in model name, or a path to an .fmu file
    parameters = { R = 0.5 }        # parameter name -> number (bool for Boolean)
    connections = [ { from = "plant.theta", to = "controller.theta" } ]  # or [["a.y","b.u"]]
    [[sources]]
    kind = "sine"                   # sine | step | ramp | constant | table | multisine | moves (cosim.signals)
    amplitude = 0.05                # ... fields of the kind (docs/system_file.md)
    frequency = 1.0
    targets = { "controller.theta_ref" = 0, "controller.omega_ref" = 1 }  # input -> derivative order
    [metrics]  (see cosim.metrics)  and  [[figures]]  (see cosim.plots)
    [limits]                        # divergence guard: bound on |output|, checked at every read
    "plant.theta" = 100.0           # "inst.output" = bound (> 0); the run stops beyond it
    default = 1e6                   # bound of every other output (default 1e6; inf = off)

Relative paths (fmu files, table files) are relative to the system file's folder.
Instance names may not contain '.'; in "inst.var" the part after the first '.' is the
variable name.
"""

from __future__ import annotations

import copy
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from . import system_schema as schema
from .boundary import check_name, check_name_with_ext, check_numbers, decimal, quote
from .errors import ConfigError, suggest
from .signals import make_signal

#: bound on |output| when the system names none (a divergence guard, see [limits])
DEFAULT_OUTPUT_LIMIT = 1e6

ALGORITHMS = ("gauss-seidel", "jacobi")
#: Most communication steps of one run: 1e7 steps are hours of wall time and about 2 GB of
#: results.csv; beyond it a run (stop_time = 1e300) would never end.
MAX_STEPS = 10_000_000
STEP_REL_TOL = 1e-9
#: longest free text of a system (its name, a figure's title, y label or series label): a
#: name of 10^6 characters would take minutes to lay out in every figure title
MAX_TEXT = 200


def is_fmu_path(fmu: str) -> bool:
    """True if ``fmu`` names a file (ends with .fmu or contains a path separator)."""
    return fmu.lower().endswith(".fmu") or "/" in fmu or "\\" in fmu


def split_ref(ref: str, what: str = "variable reference") -> tuple[str, str]:
    """Split "inst.var" at the first '.'; ConfigError if malformed."""
    if not isinstance(ref, str) or "." not in ref or ref.startswith(".") or ref.endswith("."):
        raise ConfigError(f"malformed {what} {quote(ref)}: expected 'instance.variable'")
    inst, var = ref.split(".", 1)
    return inst.strip(), var.strip()


@dataclass
class InstanceSpec:
    """One FMU instance: ``fmu`` = built-in model name or .fmu path; parameter values."""
    fmu: str
    parameters: dict[str, Any] = field(default_factory=dict)


@dataclass
class Connection:
    """Output ``source`` ("inst.out") feeds input ``target`` ("inst.in")."""
    source: str
    target: str


@dataclass
class Source:
    """A signal (``spec``: dict with ``kind`` and its fields, see cosim.signals) feeding
    ``targets``: input "inst.var" -> derivative order 0/1/2 of the signal."""
    spec: dict[str, Any]
    targets: dict[str, int]

    def make(self, base_dir: Path | None = None, where: str | None = None):
        return make_signal(self.spec, base_dir, where)


@dataclass
class EstimateSpec:
    estimate: str
    truth: str


@dataclass
class MetricsSpec:
    """Which columns the generic metrics use (see cosim.metrics)."""
    window_start: float = 0.0
    window_end: float | None = None                  # None: to the end of the run
    tracking: tuple[str, str] | None = None          # (actual, reference)
    control: str | None = None
    estimates: dict[str, EstimateSpec] = field(default_factory=dict)

    def columns(self) -> list[str]:
        cols = list(self.tracking or ())
        if self.control:
            cols.append(self.control)
        for e in self.estimates.values():
            cols += [e.estimate, e.truth]
        return cols


@dataclass
class SeriesSpec:
    """A plotted series: ``column`` or ``expr`` ("a.x - b.y" or a single column); ``title``:
    what the series is, in the figure's title when the figure is drawn without some of its
    series (:meth:`FigureSpec.title_of`)."""
    label: str
    column: str | None = None
    expr: str | None = None
    title: str = ""

    def operands(self) -> tuple[str, str | None]:
        """(column, subtracted column or None)."""
        text = self.column if self.column is not None else self.expr
        if text is None:
            raise ConfigError(f"series {quote(self.label)}: needs 'column' or 'expr'")
        parts = [p.strip() for p in text.split(" - ")] if " - " in text else [text.strip()]
        if len(parts) > 2 or not all(parts) or (self.column is not None and len(parts) != 1):
            raise ConfigError(f"series {quote(self.label)}: expression {quote(text)} must be a column or 'a.x - b.y'")
        for p in parts:
            split_ref(p, "column")
        return parts[0], (parts[1] if len(parts) == 2 else None)


@dataclass
class FigureSpec:
    file: str
    series: list[SeriesSpec]
    title: str = ""
    ylabel: str = ""
    #: start [s] of the measure window, set by the master (not a file key): a figure whose
    #: curves move much less there than over the whole run also shows the window at its own scale
    zoom_from: float | None = None

    def title_of(self, drawn: list[SeriesSpec]) -> str:
        """The title of this figure drawing only the series ``drawn`` (cosim.degrade drops a
        series whose column a swapped-in FMU lacks): its ``title`` when every series is drawn;
        else what the drawn series are, from their own ``title`` ("Friction torque"), a series
        without one by its label after the quantity of the y label ("Torque: true"), so that
        the title never names a curve that is not drawn."""
        if len(drawn) == len(self.series) or not drawn:
            return self.title
        titles = [s.title for s in drawn if s.title]
        labels = [s.label for s in drawn if not s.title]
        if labels:
            quantity = re.sub(r"\s*\[[^\]]*\]\s*$", "", self.ylabel).strip()
            titles.append(f"{quantity}: {', '.join(labels)}" if quantity else ", ".join(labels))
        text = titles[0] if len(titles) == 1 else ", ".join(titles[:-1]) + " and " + titles[-1]
        return text[:1].upper() + text[1:]


@dataclass
class System:
    """A complete co-simulation scenario (see module docstring for the schema)."""
    instances: dict[str, InstanceSpec]
    stop_time: float
    step: float
    connections: list[Connection] = field(default_factory=list)
    sources: list[Source] = field(default_factory=list)
    start_time: float = 0.0
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    metrics: MetricsSpec | None = None
    figures: list[FigureSpec] = field(default_factory=list)
    name: str = ""
    base_dir: Path | None = None
    limits: dict[str, float] = field(default_factory=dict)   # "inst.out" or "default" -> bound
    #: instances whose FMU was swapped in after the system was written (--plant,
    #: --controller): their missing metric/figure columns are dropped (cosim.degrade)
    swapped: set[str] = field(default_factory=set)
    #: inputs ("inst.var") deliberately fed by nothing: held at their start value without
    #: the warning that an input no connection or source feeds gets
    unconnected: list[str] = field(default_factory=list)
    #: instance -> parameter names a scenario set without knowing the instance's FMU
    #: (``controller_parameters``): applied where the FMU has them, the others dropped
    #: with one warning (cosim.degrade); a --set of a name makes it required again
    optional_parameters: dict[str, set[str]] = field(default_factory=dict)

    # ------------------------------------------------------------------ limits
    @property
    def default_limit(self) -> float:
        """Bound on |output| of outputs not named in ``limits`` (DEFAULT_OUTPUT_LIMIT)."""
        return float(self.limits.get("default", DEFAULT_OUTPUT_LIMIT))

    def limits_for(self, instance: str) -> dict[str, float]:
        """Output name -> bound for one instance (outputs named in ``limits``)."""
        out = {}
        for ref, v in self.limits.items():
            if ref != "default":
                inst, var = split_ref(ref, "limit")
                if inst == instance:
                    out[var] = float(v)
        return out

    # ------------------------------------------------------------------ experiment
    @property
    def n_steps(self) -> int:
        """N = round((stop-start)/h); validate() guarantees it is exact within 1e-9."""
        return int(round((self.stop_time - self.start_time) / self.step))

    def time(self, k):
        """t_k = start + k*h, from the integer k (never accumulated)."""
        return self.start_time + k * self.step

    def fmu_path(self, name: str) -> Path | None:
        """Absolute path of a path-type instance, None for a built-in model name."""
        fmu = self.instances[name].fmu
        if not is_fmu_path(fmu):
            return None
        p = Path(fmu).expanduser()
        if not p.is_absolute() and self.base_dir is not None:
            p = Path(self.base_dir) / p
        return p.resolve()

    def input_files(self) -> list[Path]:
        """Absolute paths of the files this system reads: FMU paths and table CSV files."""
        out = [p for p in (self.fmu_path(n) for n in self.instances) if p is not None]
        for s in self.sources:
            f = s.spec.get("file") if s.spec.get("kind") == "table" else None
            if isinstance(f, str) and f:
                p = Path(f).expanduser()
                if not p.is_absolute() and self.base_dir is not None:
                    p = Path(self.base_dir) / p
                out.append(p.absolute())
        return out

    # ------------------------------------------------------------------ validation
    def validate(self) -> "System":
        """Structural checks (no FMU needed); returns self; ConfigError on failure."""
        for key in ("start_time", "stop_time", "step"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{key} must be a finite number, got {quote(v)}")
        if self.step <= 0:
            raise ConfigError(f"step must be > 0, got {quote(self.step)}")
        if self.stop_time <= self.start_time:
            raise ConfigError(f"stop_time ({quote(self.stop_time)}) must be greater than start_time ({quote(self.start_time)})")
        span = self.stop_time - self.start_time
        n = round(span / self.step)
        if n < 1 or abs(n * self.step - span) > STEP_REL_TOL * span:
            raise ConfigError(
                f"stop_time - start_time = {quote(span)} s is not an integer multiple of step = {quote(self.step)} s "
                f"(within {STEP_REL_TOL:g} relative); choose stop_time = start_time + N*step")
        if n > MAX_STEPS:
            raise ConfigError(
                f"stop_time - start_time = {span:g} s with step = {self.step:g} s is {n:.3g} communication steps; "
                f"allowed range: 1 <= steps <= {MAX_STEPS:g} (a longer run would not end in hours and would fill "
                f"the disk with results.csv): shorten stop_time or lengthen step")
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(f"unknown algorithm {quote(self.algorithm)}{suggest(str(self.algorithm), ALGORITHMS)}")
        if not self.instances:
            raise ConfigError("system has no instances")
        names = list(self.instances)
        _text(self.name, "system name")
        for name, spec in self.instances.items():
            check_name(name, "instance name")
            if not isinstance(spec.fmu, str) or not spec.fmu:
                raise ConfigError(f"instance '{name}': 'fmu' must be a model name or an .fmu path")
            for p, v in spec.parameters.items():
                _check_param_value(name, p, v)
        if self.order is not None:
            for o in self.order:
                if o not in self.instances:
                    raise ConfigError(f"order names unknown instance {quote(o)}{suggest(str(o), names)}")
            if sorted(self.order) != sorted(names):
                missing = [n for n in names if n not in self.order]
                raise ConfigError(f"order must list every instance exactly once (missing: {', '.join(missing) or 'none'}; given: {', '.join(self.order)})")
        fed: dict[str, str] = {}
        for c in self.connections:
            self._check_ref(c.source, "connection source")
            self._check_ref(c.target, "connection target")
            if c.target in fed:
                raise ConfigError(f"input {c.target} is fed twice: by {fed[c.target]} and by connection from {c.source}")
            fed[c.target] = f"connection from {c.source}"
        for i, s in enumerate(self.sources):
            s.make(self.base_dir, f"source #{i + 1} ({s.spec.get('kind')})")
            if not s.targets:
                raise ConfigError(f"source #{i + 1} ({s.spec.get('kind')}) has no targets")
            for tgt, order in s.targets.items():
                self._check_ref(tgt, "source target")
                if isinstance(order, bool) or order not in (0, 1, 2):
                    raise ConfigError(f"source #{i + 1} target {tgt}: derivative order must be 0, 1 or 2, got {quote(order)}")
                if tgt in fed:
                    raise ConfigError(f"input {tgt} is fed twice: by {fed[tgt]} and by source #{i + 1} ({s.spec.get('kind')})")
                fed[tgt] = f"source #{i + 1} ({s.spec.get('kind')})"
        for col in self.referenced_columns():
            self._check_ref(col, "column")
        fed_or_declared = set(fed)
        for ref in self.unconnected:
            self._check_ref(ref, "unconnected")
            if ref in fed_or_declared:
                raise ConfigError(f"unconnected: input {ref} is declared unconnected but is fed by {fed[ref]}"
                                  if ref in fed else f"unconnected: input {ref} is listed twice")
            fed_or_declared.add(ref)
        for ref, v in self.limits.items():
            if ref != "default":
                self._check_ref(ref, "limit")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ConfigError(f"limits: bound of {quote(ref)} must be a number > 0 (inf = no bound), got {quote(v)}")
        if self.metrics is not None and not math.isfinite(self.metrics.window_start):
            raise ConfigError("metrics.window_start must be finite")
        if self.metrics is not None and self.metrics.window_end is not None:
            we = self.metrics.window_end
            if not (math.isfinite(we) and we > self.metrics.window_start):
                raise ConfigError(f"metrics.window_end must be finite and > window_start "
                                  f"({self.metrics.window_start:g} s), got {quote(we)}")
        files = [f.file for f in self.figures]
        for f in self.figures:
            check_name_with_ext(f.file, "figure file", (".png",))
            if files.count(f.file) > 1:
                raise ConfigError(f"figure file {quote(f.file)} is declared twice")
            if not f.series:
                raise ConfigError(f"figure {quote(f.file)} has no series")
            _text(f.title, f"figure {quote(f.file)} title")
            _text(f.ylabel, f"figure {quote(f.file)} ylabel")
            for sr in f.series:
                _text(sr.label, f"figure {quote(f.file)} series label")
                _text(sr.title, f"figure {quote(f.file)} series title")
        return self

    def fed_inputs(self) -> set[str]:
        """The inputs ("inst.var") a connection or a source feeds."""
        return {c.target for c in self.connections} | {t for s in self.sources for t in s.targets}

    def referenced_columns(self) -> list[str]:
        """Columns named by the metrics and figures specs."""
        cols = self.metrics.columns() if self.metrics else []
        for f in self.figures:
            for s in f.series:
                a, b = s.operands()
                cols += [a] + ([b] if b else [])
        return cols

    def _check_ref(self, ref: str, what: str) -> None:
        inst, _ = split_ref(ref, what)
        if inst not in self.instances:
            raise ConfigError(f"{what} {quote(ref)}: unknown instance '{inst}'{suggest(inst, self.instances)}")

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain data in the file schema; file paths made absolute when base_dir is known."""
        d: dict[str, Any] = {}
        if self.name:
            d["name"] = self.name
        d.update(start_time=self.start_time, stop_time=self.stop_time, step=self.step,
                 algorithm=self.algorithm)
        if self.order is not None:
            d["order"] = list(self.order)
        d["instances"] = {}
        for n, spec in self.instances.items():
            p = self.fmu_path(n)
            d["instances"][n] = {"fmu": str(p) if p is not None else spec.fmu,
                                 "parameters": dict(spec.parameters)}
        d["connections"] = [{"from": c.source, "to": c.target} for c in self.connections]
        d["sources"] = []
        for s in self.sources:
            sd = dict(s.spec)
            if (sd.get("kind") == "table" and "file" in sd and self.base_dir is not None
                    and not Path(sd["file"]).is_absolute()):
                sd["file"] = str((Path(self.base_dir) / sd["file"]).resolve())
            sd["targets"] = dict(s.targets)
            d["sources"].append(sd)
        if self.metrics is not None:
            m = self.metrics
            md: dict[str, Any] = {"window_start": m.window_start}
            if m.window_end is not None:
                md["window_end"] = m.window_end
            if m.tracking:
                md["tracking"] = {"actual": m.tracking[0], "reference": m.tracking[1]}
            if m.control:
                md["control"] = m.control
            if m.estimates:
                md["estimates"] = {k: {"estimate": e.estimate, "truth": e.truth} for k, e in m.estimates.items()}
            d["metrics"] = md
        d["figures"] = []
        for f in self.figures:
            series = []
            for s in f.series:
                sd = {"label": s.label}
                if s.column is not None:
                    sd["column"] = s.column
                else:
                    sd["expr"] = s.expr
                if s.title:
                    sd["title"] = s.title
                series.append(sd)
            d["figures"].append({"file": f.file, "title": f.title, "ylabel": f.ylabel, "series": series})
        if self.limits:
            d["limits"] = dict(self.limits)
        if self.unconnected:
            d["unconnected"] = list(self.unconnected)
        return d

    def to_json(self, path: str | Path | None = None) -> str:
        """JSON text of ``to_dict()``; also written to ``path`` if given."""
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        if path is not None:
            Path(path).write_text(text)
        return text


def _text(text: Any, what: str) -> None:
    """ConfigError unless ``text`` is a string of at most MAX_TEXT characters, without control
    characters, whose mathtext (an even number of unescaped '$', as matplotlib reads it) parses."""
    if not isinstance(text, str):
        raise ConfigError(f"{what} must be a string, got {quote(text)}")
    if len(text) > MAX_TEXT:
        raise ConfigError(f"{what} {quote(text)}: at most {MAX_TEXT} characters")
    if any(ord(c) < 32 or 0x7f <= ord(c) < 0xa0 or c in "\u2028\u2029" for c in text):
        raise ConfigError(f"{what} {quote(text)}: control characters are not allowed")
    dollars = text.count("$") - text.count("\\$")
    if dollars and dollars % 2 == 0:
        from matplotlib.mathtext import MathTextParser     # only for a text with mathtext in it
        try:
            MathTextParser("path").parse(text)
        except Exception as e:
            col = re.search(r"col:(\d+)", str(e))
            where = f" at character {col.group(1)} of the math between '$'" if col else ""
            raise ConfigError(f"{what} {quote(text)}: broken mathtext{where}; write matplotlib mathtext "
                              "between '$' or escape a literal '$' as '\\$'") from None


def _check_param_value(inst: str, name: str, v: Any) -> None:
    if isinstance(v, bool):
        return
    if not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"instance '{inst}': parameter '{name}' must be a finite number or a boolean, got {quote(v)}")


# ---------------------------------------------------------------------- loading
# the allowed keys of each table, from the one declaration of the file's schema
_TOP_KEYS = schema.keys()
_INSTANCE_KEYS = schema.keys("instances", "*")
_METRICS_KEYS = schema.keys("metrics")
_FIGURE_KEYS = schema.keys("figures")
_SERIES_KEYS = schema.keys("figures", "series")


def _expect(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _keys(d: Mapping, allowed: set[str], where: str) -> None:
    _expect(isinstance(d, Mapping), f"{where} must be a table/object, got {type(d).__name__}")
    for k in d:
        if k not in allowed:
            raise ConfigError(f"{where}: unknown key {quote(str(k))}{suggest(str(k), sorted(allowed))}")


def _str(v: Any, where: str) -> str:
    _expect(isinstance(v, str) and v != "", f"{where} must be a non-empty string, got {quote(v)}")
    return v


def _number(v: Any, where: str) -> float:
    _expect(not isinstance(v, bool) and isinstance(v, (int, float)), f"{where} must be a number, got {quote(v)}")
    return float(v)


def system_from_dict(d: Mapping[str, Any], base_dir: str | Path | None = None) -> System:
    """Build and validate a System from data of the file schema."""
    _keys(d, _TOP_KEYS, "system")
    check_numbers(d, "system")
    _expect("instances" in d, "system: 'instances' is required")
    _expect("stop_time" in d, "system: 'stop_time' is required")
    _expect("step" in d, "system: 'step' is required")
    instances: dict[str, InstanceSpec] = {}
    _expect(isinstance(d["instances"], Mapping), "system: 'instances' must be a table of name -> {fmu, parameters}")
    for name, spec in d["instances"].items():
        _keys(spec, _INSTANCE_KEYS, f"instance '{name}'")
        _expect("fmu" in spec, f"instance '{name}': 'fmu' (model name or .fmu path) is required")
        params = spec.get("parameters", {})
        _expect(isinstance(params, Mapping), f"instance '{name}': 'parameters' must be a table")
        instances[str(name)] = InstanceSpec(_str(spec["fmu"], f"instance '{name}' fmu"), dict(params))
    connections = []
    raw_conns = d.get("connections", [])
    _expect(isinstance(raw_conns, list), "system: 'connections' must be a list")
    for c in raw_conns:
        if isinstance(c, Mapping):
            _keys(c, {"from", "to"}, "connection")
            _expect("from" in c and "to" in c, f"connection {quote(dict(c))} needs 'from' and 'to'")
            connections.append(Connection(_str(c["from"], "connection 'from'"), _str(c["to"], "connection 'to'")))
        elif isinstance(c, (list, tuple)) and len(c) == 2:
            connections.append(Connection(_str(c[0], "connection source"), _str(c[1], "connection target")))
        else:
            raise ConfigError(f"connection {quote(c)} must be {{from = 'a.y', to = 'b.u'}} or ['a.y', 'b.u']")
    sources = []
    raw_src = d.get("sources", [])
    _expect(isinstance(raw_src, list), "system: 'sources' must be a list of tables")
    for i, s in enumerate(raw_src):
        _expect(isinstance(s, Mapping), f"source #{i + 1} must be a table")
        spec = {k: v for k, v in s.items() if k != "targets"}
        tg = s.get("targets")
        # a list of inputs would have to guess each one's derivative order (omega_ref fed the
        # position): the order is always written
        _expect(isinstance(tg, Mapping) and len(tg) > 0,
                f"source #{i + 1}: 'targets' must be a table of input -> derivative order "
                f"({{ \"inst.var\" = 0 }}, 0 = the signal, 1 and 2 its derivatives), got {quote(tg)}")
        sources.append(Source(spec, {str(k): v for k, v in tg.items()}))
    metrics = None
    if "metrics" in d:
        m = d["metrics"]
        _keys(m, _METRICS_KEYS, "metrics")
        tracking = None
        if "tracking" in m:
            _keys(m["tracking"], {"actual", "reference"}, "metrics.tracking")
            _expect("actual" in m["tracking"] and "reference" in m["tracking"], "metrics.tracking needs 'actual' and 'reference'")
            tracking = (_str(m["tracking"]["actual"], "metrics.tracking.actual"),
                        _str(m["tracking"]["reference"], "metrics.tracking.reference"))
        est = {}
        ests = m.get("estimates", {})
        _expect(isinstance(ests, Mapping), "metrics.estimates must be a table")
        for k, e in ests.items():
            _keys(e, {"estimate", "truth"}, f"metrics.estimates.{k}")
            _expect("estimate" in e and "truth" in e, f"metrics.estimates.{k} needs 'estimate' and 'truth'")
            est[str(k)] = EstimateSpec(_str(e["estimate"], f"metrics.estimates.{k}.estimate"),
                                       _str(e["truth"], f"metrics.estimates.{k}.truth"))
        # where the measures start changes every measure: written, never assumed
        _expect("window_start" in m, "metrics: 'window_start' is required (the time [s] the measures start at, "
                "e.g. window_start = 2.0 after the start-up transient)")
        metrics = MetricsSpec(window_start=_number(m["window_start"], "metrics.window_start"),
                              window_end=(_number(m["window_end"], "metrics.window_end")
                                          if m.get("window_end") is not None else None),
                              tracking=tracking,
                              control=_str(m["control"], "metrics.control") if "control" in m else None,
                              estimates=est)
    figures = []
    raw_figs = d.get("figures", [])
    _expect(isinstance(raw_figs, list), "system: 'figures' must be a list of tables")
    for f in raw_figs:
        _keys(f, _FIGURE_KEYS, "figure")
        _expect("file" in f, "figure: 'file' is required")
        series = []
        _expect(isinstance(f.get("series"), list), f"figure {quote(f['file'])}: 'series' must be a list")
        for s in f["series"]:
            _keys(s, _SERIES_KEYS, f"figure {quote(f['file'])} series")
            _expect(("column" in s) != ("expr" in s), f"figure {quote(f['file'])}: each series needs exactly one of 'column' or 'expr'")
            key = "column" if "column" in s else "expr"
            col = _str(s[key], f"figure {quote(f['file'])} series {key}")
            label = s.get("label", col)
            series.append(SeriesSpec(label=label, column=s.get("column"), expr=s.get("expr"),
                                     title=s.get("title", "")))
        figures.append(FigureSpec(file=_str(f["file"], "figure file"), series=series,
                                  title=f.get("title", ""), ylabel=f.get("ylabel", "")))
    order = d.get("order")
    if order is not None:
        _expect(isinstance(order, list) and all(isinstance(o, str) for o in order), "order must be a list of instance names")
    algorithm = d.get("algorithm", "gauss-seidel")
    limits = d.get("limits", {})
    _expect(isinstance(limits, Mapping), "system: 'limits' must be a table of 'instance.output' = bound")
    unconnected = d.get("unconnected", [])
    _expect(isinstance(unconnected, list) and all(isinstance(u, str) for u in unconnected),
            "system: 'unconnected' must be a list of inputs 'instance.variable' fed by nothing on purpose")
    system = System(limits={str(k): v for k, v in limits.items()}, instances=instances, connections=connections, sources=sources,
                    unconnected=list(unconnected),
                    start_time=_number(d.get("start_time", 0.0), "start_time"),
                    stop_time=_number(d["stop_time"], "stop_time"), step=_number(d["step"], "step"),
                    algorithm=algorithm, order=list(order) if order is not None else None,
                    metrics=metrics, figures=figures, name=d.get("name", ""),
                    base_dir=Path(base_dir) if base_dir is not None else None)
    return system.validate()


# ---------------------------------------------------------------------- parameter assignment
# Names (as in ``--set``, ``cosim sweep`` and the Python API's ``params``): ``<instance>.<parameter>``
# an FMU parameter; ``source.<N>.<field>`` a numeric field of the N-th (1-based) signal source.
SOURCE_PREFIX = "source"
_NUMERIC_SOURCE_FIELDS = {
    "sine": ("amplitude", "frequency", "phase", "offset"),
    "step": ("time", "before", "after"),
    "ramp": ("start", "slope", "offset", "stop"),
    "constant": ("value",),
    "table": (),
}


def is_source_param(name: str) -> bool:
    parts = name.split(".")
    return len(parts) == 3 and parts[0] == SOURCE_PREFIX and parts[1].strip().lstrip("+-").isdigit()


def _describe_sources(system: System) -> str:
    if not system.sources:
        return "the system has no sources"
    items = [f"source.{i + 1} ({s.spec.get('kind')} -> {', '.join(s.targets)})" for i, s in enumerate(system.sources)]
    return "sources: " + "; ".join(items)


def check_param_name(system: System, name: str, models: Mapping[str, Any] | None = None) -> None:
    """ConfigError (one line) if ``name`` is not a settable parameter of ``system``."""
    if is_source_param(name):
        _, idx, fld = name.split(".")
        i = int(idx)
        if not 1 <= i <= len(system.sources):
            raise ConfigError(f"parameter {quote(name)}: no source number {i} ({_describe_sources(system)})")
        kind = system.sources[i - 1].spec.get("kind")
        valid = _NUMERIC_SOURCE_FIELDS.get(kind, ())
        if fld not in valid:
            raise ConfigError(f"parameter {quote(name)}: source.{i} is a {kind} source without a numeric field "
                              f"'{fld}'{suggest(fld, valid)}")
        return
    if name.startswith(SOURCE_PREFIX + ".") and SOURCE_PREFIX not in system.instances:
        raise ConfigError(f"parameter {quote(name)}: signal parameters are 'source.N.field' with N = 1.."
                          f"{len(system.sources)} ({_describe_sources(system)})")
    if name == "controller":
        raise ConfigError("'controller' is not a parameter: vary the controller with --controller a,b")
    inst, pname = split_ref(name, "parameter")
    if inst not in system.instances:
        valid = list(system.instances) + ([f"{SOURCE_PREFIX}.N"] if system.sources else [])
        raise ConfigError(f"parameter {quote(name)}: unknown instance '{inst}'{suggest(inst, valid)}")
    if models is not None and inst in models:
        info = models[inst]
        if pname not in info.parameter_names:
            raise ConfigError(f"parameter {quote(name)}: instance '{inst}' ({info.model_name}) has no parameter "
                              f"'{pname}'{suggest(pname, info.parameter_names)}")


def apply_params(system: System, values: Mapping[str, Any]) -> System:
    """Copy of ``system`` with instance parameters and source fields set (no checks
    beyond the name syntax; ``check_param_name`` does the checks)."""
    new = copy.deepcopy(system)
    for name, value in values.items():
        if is_source_param(name):
            _, idx, fld = name.split(".")
            src = new.sources[int(idx) - 1]
            src.spec = {**src.spec, fld: float(value)}
        else:
            inst, pname = split_ref(name, "parameter")
            new.instances[inst].parameters[pname] = value
    return new


def parse_set_value(text: str, where: str) -> Any:
    """The value of a ``NAME=VALUE`` assignment: ``true``/``false`` (any case) as a bool,
    anything else as a finite float; ConfigError naming ``where`` otherwise."""
    t = str(text).strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    return decimal(t, where)


def override(system: System, sets: list[str], models: Mapping[str, Any] | None = None) -> System:
    """Return a copy of ``system`` with ``"instance.name=value"`` parameter overrides
    (and ``"source.N.field=value"``: a numeric field of the N-th signal source, as in
    ``cosim sweep``; cosim.sweep.design).

    Checks: syntax, known instance, value a finite float (or true/false). If ``models``
    (instance -> cosim.fmu_loader.ModelInfo) is given, the parameter name is checked now;
    otherwise it is checked against the modelDescription when the run starts
    (``cosim.fmu_loader.check_system``), with the same message.
    """
    new = copy.deepcopy(system)
    given: dict[str, str] = {}
    for s in sets:
        if not isinstance(s, str) or "=" not in s:
            raise ConfigError(f"--set {quote(s)}: expected 'instance.parameter=value'")
        lhs, rhs = s.split("=", 1)
        if is_source_param(lhs.strip()) and "source" not in new.instances:   # source.N.field, as in a sweep
            name = lhs.strip()
            if name in given:
                raise ConfigError(f"--set {name} is given twice ({quote(given[name])} and {quote(s)}); give each parameter once")
            given[name] = s
            try:
                check_param_name(new, name)
            except ConfigError as e:
                raise ConfigError(f"--set {quote(s)}: {e}") from None
            value = parse_set_value(rhs, f"--set {quote(s)}")
            if isinstance(value, bool):
                raise ConfigError(f"--set {quote(s)}: a source field takes a number")
            new = apply_params(new, {name: value})
            continue
        inst, pname = split_ref(lhs.strip(), "--set target")
        if f"{inst}.{pname}" in given:
            raise ConfigError(f"--set {inst}.{pname} is given twice ({given[f'{inst}.{pname}']!r} and {quote(s)}); "
                              "give each parameter once")
        given[f"{inst}.{pname}"] = s
        if inst not in new.instances:
            valid = list(new.instances) + (["source.N.field"] if new.sources else [])
            raise ConfigError(f"--set {quote(s)}: unknown instance '{inst}'{suggest(inst, valid)}")
        text = rhs.strip()
        if text.lower() in ("true", "false"):
            value: Any = text.lower() == "true"
        else:
            value = decimal(text, f"--set {quote(s)}: value")
        if models is not None and inst in models:
            valid = models[inst].parameter_names
            if pname not in valid:
                raise ConfigError(f"--set {quote(s)}: instance '{inst}' has no parameter '{pname}'{suggest(pname, valid)}")
        new.instances[inst].parameters[pname] = value
        new.optional_parameters.get(inst, set()).discard(pname)     # given by the user: must exist
    return new
