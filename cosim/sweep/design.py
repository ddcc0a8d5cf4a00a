"""Designs of a parameter study (``cosim sweep``): what varies, over which values.

Pure data and parsing, no FMU is touched here (the CLI checks the names against the
FMUs' modelDescriptions, see ``cosim.sweep``).

Parameter names
---------------
* ``<instance>.<parameter>`` -- an FMU parameter, e.g. ``plant.sigma0``, ``controller.eta``.
* ``source.<N>.<field>`` -- a numeric field of the N-th entry (1-based, in file order, as in
  the master's messages "source #2") of the system's ``[[sources]]`` list, e.g.
  ``source.2.amplitude`` is the load torque amplitude of the paper scenario. Fields are
  those of the source's kind (sine: amplitude, frequency, phase, offset; step: time,
  before, after; ramp: start, slope, offset, stop; constant: value). If the system has
  an instance named ``source``, ``source.<N>...`` still means a signal source.

Values of a grid axis (``--grid NAME=VALUES`` or ``NAME = VALUES`` in a study's [grid])
------------------------------------------------------------------------------------
* ``v1,v2,v3`` -- a list (a TOML array of numbers in a study file); a single ``v`` too;
* ``a:b:N`` -- N values linearly spaced from a to b, both included (N >= 1; N = 1 needs a = b);
* ``a:b:logN`` -- N values log-spaced from a to b (a, b > 0), e.g. ``1e-5:1e-3:log5``.
  Range values are rounded to 12 significant digits (so ``0:1:11`` gives 0.3, not
  0.30000000000000004), which keeps them readable and their case ids reproducible.

Distributions (``--random NAME=DIST`` or ``NAME = "DIST"`` in a study's [random])
-------------------------------------------------------------------------------
``uniform:LO:HI`` (LO < HI), ``normal:MEAN:STD`` (STD > 0), ``loguniform:LO:HI`` (0 < LO < HI).
``--samples S`` values are drawn per random parameter with ``numpy.random.default_rng(seed)``,
parameters in the order given. Grid and random combine as a product: every grid point
(and every controller) runs the same S samples (common random numbers).

Cases and their ids
-------------------
A case is a controller label (or none) and the values of every varied parameter. Its id
is the first 12 hex digits of the sha256 of ``{"controller": label, "params": {name:
repr(value)}}`` as canonical JSON: the same values always give the same id, whatever
the order of the design or the worker, which is what ``--resume`` relies on.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..boundary import decimal
from ..errors import ConfigError, suggest
# parameter assignment belongs to the System (cosim.system); re-exported for the sweep's callers
from ..system import (SOURCE_PREFIX, apply_params, check_param_name, is_source_param,  # noqa: F401
                      parse_set_value)

#: Most cases of one sweep (each a full co-simulation: 1e5 of them are days of work);
#: beyond it listing the design alone would not end.
MAX_CASES = 100_000
DISTRIBUTIONS = ("uniform", "normal", "loguniform")


# ---------------------------------------------------------------------- numbers
def parse_values(text: Any, where: str) -> tuple[list[float], bool]:
    """Values of a grid axis from ``a,b,c`` / ``a:b:N`` / ``a:b:logN`` or a list of numbers.

    Returns (values, log_spaced). ConfigError on an empty or malformed spec."""
    if isinstance(text, (list, tuple)):
        if not text:
            raise ConfigError(f"{where}: empty list of values")
        vals = []
        for v in text:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: value {v!r} is not a number")
            vals.append(decimal(v, where))
        return _unique(vals, where), False
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ConfigError(f"{where}: expected a list of numbers or a string 'a,b,c', 'a:b:N' or 'a:b:logN', got {text!r}")
    s = str(text).strip()
    if not s:
        raise ConfigError(f"{where}: empty list of values (give 'a,b,c', 'a:b:N' or 'a:b:logN')")
    if ":" in s:
        parts = s.split(":")
        if len(parts) != 3:
            raise ConfigError(f"{where}: range {s!r} must be 'a:b:N' (linear) or 'a:b:logN' (log-spaced)")
        a, b = decimal(parts[0], where), decimal(parts[1], where)
        m = re.fullmatch(r"(log)?\s*([+-]?\d+)", parts[2].strip())
        if not m:
            raise ConfigError(f"{where}: range {s!r}: the count {parts[2]!r} must be an integer N or logN")
        log, n = bool(m.group(1)), int(m.group(2))
        if n < 1:
            raise ConfigError(f"{where}: range {s!r} is empty (N = {n}; N must be >= 1)")
        if n > MAX_CASES:
            raise ConfigError(f"{where}: range {s!r}: N = {n} is out of range; allowed range: 1 <= N <= {MAX_CASES}")
        if n == 1 and a != b:
            raise ConfigError(f"{where}: range {s!r} has N = 1 but a != b (use a single value instead)")
        if log:
            if a <= 0 or b <= 0:
                raise ConfigError(f"{where}: log range {s!r} needs a > 0 and b > 0")
            vals = list(np.logspace(math.log10(a), math.log10(b), n))
            vals[0], vals[-1] = a, b      # exact end points
        else:
            vals = list(np.linspace(a, b, n))
        # 12 significant digits: 1:2:log3 gives 1.41421356237, 0:1:11 gives 0.3, not 0.30000000000000004
        return _unique([float(f"{float(v):.12g}") for v in vals], where), log
    items = [p for p in s.split(",")]
    if any(not p.strip() for p in items):
        raise ConfigError(f"{where}: empty item in list {s!r}")
    return _unique([decimal(p, where) for p in items], where), False


def _unique(vals: list[float], where: str) -> list[float]:
    seen = set()
    for v in vals:
        if v in seen:
            raise ConfigError(f"{where}: value {v!r} is given twice")
        seen.add(v)
    return vals


@dataclass(frozen=True)
class Distribution:
    kind: str
    a: float
    b: float
    text: str

    @classmethod
    def parse(cls, text: Any, where: str) -> "Distribution":
        syntax = "expected 'uniform:LO:HI', 'normal:MEAN:STD' or 'loguniform:LO:HI'"
        if not isinstance(text, str):
            raise ConfigError(f"{where}: {text!r}: {syntax}")
        parts = [p.strip() for p in text.strip().split(":")]
        if len(parts) != 3:
            raise ConfigError(f"{where}: malformed distribution {text!r}: {syntax}")
        kind = parts[0].lower()
        if kind not in DISTRIBUTIONS:
            raise ConfigError(f"{where}: unknown distribution {parts[0]!r}{suggest(kind, DISTRIBUTIONS)}")
        a, b = decimal(parts[1], where), decimal(parts[2], where)
        if kind == "normal" and not b > 0:
            raise ConfigError(f"{where}: normal:{a:g}:{b:g}: the standard deviation must be > 0")
        if kind in ("uniform", "loguniform") and not a < b:
            raise ConfigError(f"{where}: {text!r}: needs LO < HI")
        if kind == "loguniform" and a <= 0:
            raise ConfigError(f"{where}: {text!r}: loguniform needs LO > 0")
        return cls(kind, a, b, text.strip())

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "uniform":
            return rng.uniform(self.a, self.b, n)
        if self.kind == "normal":
            return rng.normal(self.a, self.b, n)
        return np.exp(rng.uniform(math.log(self.a), math.log(self.b), n))


# ---------------------------------------------------------------------- design
@dataclass
class Axis:
    name: str
    values: list[float]
    log: bool = False


@dataclass
class RandomParam:
    name: str
    dist: Distribution


@dataclass
class Case:
    index: int                         # position in the design (0-based)
    case_id: str
    params: dict[str, float]           # name -> value, grid axes then random parameters
    controller: str | None = None      # controller label, None: the system's own
    sample: int | None = None          # Monte Carlo sample number (0-based), if any

    def task(self) -> dict[str, Any]:
        return {"index": self.index, "case_id": self.case_id, "params": dict(self.params),
                "controller": self.controller}


def case_id(params: Mapping[str, float], controller: str | None) -> str:
    data = {"controller": controller, "params": {k: repr(float(v)) for k, v in sorted(params.items())}}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass
class Design:
    grid: list[Axis] = field(default_factory=list)
    random: list[RandomParam] = field(default_factory=list)
    samples: int | None = None
    seed: int = 0
    controllers: list[str] | None = None    # labels; None: the system's controller

    @property
    def names(self) -> list[str]:
        return [a.name for a in self.grid] + [r.name for r in self.random]

    def validate(self) -> "Design":
        names = self.names
        for n in names:
            if names.count(n) > 1:
                raise ConfigError(f"parameter {n!r} is varied twice (in the grid and/or as random)")
        if self.random and self.samples is None:
            raise ConfigError("--random needs --samples N (the number of Monte Carlo samples)")
        if self.samples is not None and not self.random:
            raise ConfigError("--samples is given but no --random parameter")
        if self.samples is not None and (isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1):
            raise ConfigError(f"--samples must be an integer >= 1, got {self.samples!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"--seed must be an integer >= 0, got {self.seed!r}")
        if self.samples is not None and self.samples > MAX_CASES:
            raise ConfigError(f"--samples {self.samples} is out of range; allowed range: 1 <= samples <= {MAX_CASES}")
        if not names and not self.controllers:
            raise ConfigError("nothing to vary: give --grid, --random (with --samples) or a study")
        n = max(1, len(self.controllers or ()))
        for axis in self.grid:
            n *= len(axis.values)
        n *= self.samples or 1
        if n > MAX_CASES:
            sizes = [str(len(self.controllers))] if self.controllers else []
            sizes += [str(len(a.values)) for a in self.grid] + ([str(self.samples)] if self.samples else [])
            raise ConfigError(f"the design has {' x '.join(sizes)} = {n} cases; allowed range: 1 <= cases <= "
                              f"{MAX_CASES} (split the study)")
        return self

    def cases(self) -> list[Case]:
        self.validate()
        grid_points: list[dict[str, float]] = [{}]
        for axis in self.grid:
            grid_points = [{**p, axis.name: v} for p in grid_points for v in axis.values]
        samples: list[dict[str, float] | None] = [None]
        if self.random:
            rng = np.random.default_rng(self.seed)
            drawn = {r.name: r.dist.sample(rng, self.samples) for r in self.random}
            samples = [{n: float(drawn[n][i]) for n in drawn} for i in range(self.samples)]
        cases: list[Case] = []
        seen: set[str] = set()
        for ctrl in (self.controllers or [None]):
            for point in grid_points:
                for i, smp in enumerate(samples):
                    params = {**point, **(smp or {})}
                    cid = case_id(params, ctrl)
                    if cid in seen:
                        continue   # duplicate Monte Carlo draw (practically never)
                    seen.add(cid)
                    cases.append(Case(len(cases), cid, params, ctrl, i if smp is not None else None))
        return cases


def parse_assignment(text: str, option: str) -> tuple[str, str]:
    """Split 'NAME=VALUE' (ConfigError otherwise)."""
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"{option} {text!r}: expected NAME=VALUES, e.g. plant.sigma0=200,260,320")
    name, value = text.split("=", 1)
    name = name.strip()
    if not name:
        raise ConfigError(f"{option} {text!r}: empty parameter name")
    return name, value


# ---------------------------------------------------------------------- study files
STUDY_KEYS = {"name", "description", "system", "plant", "controller", "controllers", "stop_time", "step",
              "algorithm", "window_start", "sets", "grid", "random", "samples", "seed"}


@dataclass
class Study:
    """What a study file holds (every key optional; the CLI options override them)."""
    name: str = ""
    description: str = ""
    system: str | None = None               # built-in name ("paper") or a path
    plant: str | None = None
    controllers: list[str] | None = None
    stop_time: float | None = None
    step: float | None = None
    algorithm: str | None = None
    window_start: float | None = None
    sets: dict[str, Any] = field(default_factory=dict)
    grid: list[Axis] = field(default_factory=list)
    random: list[RandomParam] = field(default_factory=list)
    samples: int | None = None
    seed: int | None = None
    base_dir: Path | None = None


def _opt_number(d: Mapping, key: str, where: str) -> float | None:
    if key not in d:
        return None
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: '{key}' must be a finite number, got {v!r}")
    return float(v)


def study_from_dict(d: Mapping[str, Any], where: str = "study", base_dir: Path | None = None) -> Study:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: must be a table")
    for k in d:
        if k not in STUDY_KEYS:
            raise ConfigError(f"{where}: unknown key '{k}'{suggest(str(k), sorted(STUDY_KEYS))}")
    st = Study(base_dir=base_dir)
    for key in ("name", "description", "system", "plant", "algorithm"):
        if key in d:
            if not isinstance(d[key], str) or not d[key]:
                raise ConfigError(f"{where}: '{key}' must be a non-empty string, got {d[key]!r}")
            setattr(st, key, d[key])
    if "controller" in d and "controllers" in d:
        raise ConfigError(f"{where}: give 'controller' or 'controllers', not both")
    ctrl = d.get("controllers", d.get("controller"))
    if ctrl is not None:
        ctrl = [ctrl] if isinstance(ctrl, str) else ctrl
        if not isinstance(ctrl, list) or not ctrl or not all(isinstance(c, str) and c for c in ctrl):
            raise ConfigError(f"{where}: 'controllers' must be a non-empty list of names or .fmu paths")
        st.controllers = list(ctrl)
    st.stop_time = _opt_number(d, "stop_time", where)
    st.step = _opt_number(d, "step", where)
    st.window_start = _opt_number(d, "window_start", where)
    sets = d.get("sets", {})
    if isinstance(sets, list):
        pairs = [parse_assignment(s, f"{where}: sets") for s in sets]
        sets = {n: v for n, v in pairs}
    if not isinstance(sets, Mapping):
        raise ConfigError(f"{where}: 'sets' must be a table of NAME = value (or a list of 'NAME=value')")
    for n, v in sets.items():
        if isinstance(v, str):
            v = parse_set_value(v, f"{where}: sets.{n}")
        elif not isinstance(v, (bool, int, float)) or (not isinstance(v, bool) and not math.isfinite(v)):
            raise ConfigError(f"{where}: sets.{n} must be a number or a boolean, got {v!r}")
        st.sets[str(n)] = v if isinstance(v, bool) else float(v)
    grid = d.get("grid", {})
    if not isinstance(grid, Mapping):
        raise ConfigError(f"{where}: [grid] must be a table of NAME = values")
    for n, spec in grid.items():
        vals, log = parse_values(spec, f"{where}: grid {n}")
        st.grid.append(Axis(str(n), vals, log))
    rnd = d.get("random", {})
    if not isinstance(rnd, Mapping):
        raise ConfigError(f"{where}: [random] must be a table of NAME = \"distribution\"")
    for n, spec in rnd.items():
        st.random.append(RandomParam(str(n), Distribution.parse(spec, f"{where}: random {n}")))
    for key in ("samples", "seed"):
        if key in d:
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{where}: '{key}' must be an integer, got {v!r}")
            setattr(st, key, v)
    return st


def studies_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "studies"


def builtin_studies() -> list[str]:
    return sorted(p.stem for p in studies_dir().glob("*.toml"))


def load_study(name_or_path: str) -> Study:
    """A shipped study by name (cosim/studies/<name>.toml) or a study file (TOML)."""
    from ..system_files import toml_loads
    p = Path(name_or_path)
    if not (p.suffix.lower() == ".toml" or "/" in name_or_path or "\\" in name_or_path):
        cand = studies_dir() / f"{name_or_path}.toml"
        if not cand.is_file():
            raise ConfigError(f"--study {name_or_path!r}: no such shipped study and not a .toml file"
                              f"{suggest(name_or_path, builtin_studies())}")
        p = cand
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read study file {p}: {e.strerror or e}") from None
    try:
        data = toml_loads(text)
    except Exception as e:
        raise ConfigError(f"{p}: invalid TOML: {e}") from None
    return study_from_dict(data, where=p.name, base_dir=p.resolve().parent)
