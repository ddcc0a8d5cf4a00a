"""Scenario suites for ``cosim bench``: seeded loads and references no design is tuned on.

Contract:
  * ``suite_names()`` -> the suite names; ``suite_cases(name, seeds)`` -> ``list[Case]``,
    deterministic: the same (name, seeds) give equal cases on any machine (every random
    draw comes from ``numpy.random.Generator(PCG64(seed))``), other seeds other cases.
  * ``parse_seeds(text)`` reads ``--seeds``: ``train`` (seeds 0-4, for developing a
    design), ``test`` (100-104, for reporting only), integers ``7,8``, ranges ``10-14``
    or a mix (``train,test``); ConfigError with one line otherwise.
  * ``case_system(case, controller_fmu)`` -> the System to run (base system or named
    scenario, the case's sources and ``sets``, the scenario's controller parameters set
    after the controller is chosen).

A ``Case`` holds source specs in the system-file format (``cosim.signals`` kinds plus
``targets``): the reference feeds ``controller.theta_ref/omega_ref/alpha_ref`` (orders
0/1/2, exact derivatives), the load feeds ``plant.T_load``. Signals are generated over
``HORIZON`` = 60 s (beyond it they hold their last value), so a case does not depend on
the stop time of the run.

Suites:
  * ``standard`` -- for every seed, every load family x every reference family.
    Loads [N.m]: ``noise`` (band-limited: 12 sines at random frequencies in 0.1-3 Hz with
    random phases, rms 2.5-4), ``steps`` (piecewise constant: levels in +-10 held 1-3 s),
    ``ramps`` (piecewise linear: knots 1-4 s apart, values in +-10), ``offset`` (a
    constant 3-10 of either sign), ``sine`` (amplitude 3-10 at a frequency at least 15 %
    away from every frequency of the reference). References [rad]: ``sine`` (0.2-3 Hz,
    amplitude 0.02-0.1, phase 0 or pi), ``multisine`` (3 sines in 0.2-3 Hz with random
    phases, total amplitude 0.03-0.1, peak |theta_ref| <= ``MAX_REF`` = 0.1),
    ``moves`` (minimum-jerk point-to-point moves between positions in +-0.1 rad, 0.4-1.5 s
    each, holds of 0-1 s). Every reference starts at 0 and its peak acceleration is at
    most ``MAX_REF_ACCEL`` = 8 rad/s^2 (the paper's is 2), so with J = 1 kg m^2 the
    inertial torque stays of the order of the load.
  * ``robustness`` -- the 12 named robustness scenarios of ``cosim/scenarios/`` (``cosim run
    --scenario``; not the nominal ``paper``), seedless.
  * ``tiny`` -- two cases of the first seed (steps load + sine reference, noise load +
    moves reference), for CI.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import ConfigError, suggest

HORIZON = 60.0                     # [s] signals are generated up to here
MAX_REF = 0.1                      # [rad] bound on |theta_ref|
MAX_REF_ACCEL = 8.0                # [rad/s^2] bound on |alpha_ref|
TRAIN_SEEDS = tuple(range(0, 5))
TEST_SEEDS = tuple(range(100, 105))
SEED_SETS = {"train": TRAIN_SEEDS, "test": TEST_SEEDS}
MAX_SEED = 2 ** 32 - 1
MAX_SEEDS = 10_000

REF_TARGETS = {"controller.theta_ref": 0, "controller.omega_ref": 1, "controller.alpha_ref": 2}
LOAD_TARGETS = {"plant.T_load": 0}


@dataclass(frozen=True)
class Case:
    """One benchmark case.

    name: unique in its suite (``<load>-<reference>-s<seed>`` or the scenario name);
    family: ``load=<family> ref=<family>`` or ``scenario``; seed: int or None;
    sources: source specs (dicts with ``kind``, fields, ``targets``) that replace the
    base's sources (empty: keep the base's); sets: ``"instance.parameter" -> value``;
    base: named scenario (cosim/scenarios/) or None for the paper system.
    """
    name: str
    family: str
    seed: int | None
    sources: tuple = ()
    sets: dict = field(default_factory=dict)
    base: str | None = None
    load_family: str = ""
    ref_family: str = ""


def _r(x) -> float:
    """Round to 9 significant digits (readable system.json; still deterministic)."""
    return float(f"{float(x):.9g}")


def _rl(xs) -> list[float]:
    return [_r(x) for x in xs]


# ---------------------------------------------------------------------- references
def _ref_sine(rng: np.random.Generator) -> tuple[dict, list[float]]:
    f = math.exp(rng.uniform(math.log(0.2), math.log(3.0)))
    w = 2 * math.pi * f
    a = rng.uniform(0.02, min(0.1, max(0.02, MAX_REF_ACCEL / w ** 2)))
    ph = float(rng.choice([0.0, math.pi]))      # starts at 0, either direction
    return {"kind": "sine", "amplitude": _r(a), "frequency": _r(f), "phase": _r(ph), "offset": 0.0}, [f]


def _ref_multisine(rng: np.random.Generator) -> tuple[dict, list[float]]:
    k = 3
    f = np.exp(rng.uniform(math.log(0.2), math.log(3.0), k))
    raw = rng.uniform(0.3, 1.0, k)
    a = raw / raw.sum() * rng.uniform(0.03, 0.1)
    accel = float(np.sum(a * (2 * math.pi * f) ** 2))
    if accel > MAX_REF_ACCEL:
        a = a * (MAX_REF_ACCEL / accel)
    ph = rng.uniform(0, 2 * math.pi, k)
    # offset so that theta_ref(0) = 0; then scaled so that |theta_ref| <= MAX_REF over the horizon
    t = np.arange(0.0, HORIZON, 0.005)
    peak = float(np.max(np.abs(np.sin(np.multiply.outer(t, 2 * math.pi * f) + ph) @ a - np.sum(a * np.sin(ph)))))
    if peak > MAX_REF:
        a = a * (MAX_REF / peak)
    a, f, ph = np.array(_rl(a)), np.array(_rl(f)), np.array(_rl(ph))
    return ({"kind": "multisine", "amplitudes": a.tolist(), "frequencies": f.tolist(), "phases": ph.tolist(),
             "offset": _r(-np.sum(a * np.sin(ph)))}, list(f))


def _ref_moves(rng: np.random.Generator) -> tuple[dict, list[float]]:
    times, pos = [0.0], [0.0]
    t = rng.uniform(0.2, 1.0)          # first move starts after a short rest
    times.append(t)
    pos.append(0.0)
    while t < HORIZON:
        target = rng.uniform(-MAX_REF, MAX_REF)
        dur = rng.uniform(0.4, 1.5)
        # minimum-jerk peak acceleration 10/sqrt(3) |dp| / T^2: keep it below MAX_REF_ACCEL
        dur = max(dur, math.sqrt(10 / math.sqrt(3) * abs(target - pos[-1]) / MAX_REF_ACCEL))
        t += dur
        times.append(t)
        pos.append(target)
        hold = rng.uniform(0.0, 1.0)
        if hold > 0.05:
            t += hold
            times.append(t)
            pos.append(target)
    return {"kind": "moves", "times": _rl(times), "positions": _rl(pos)}, []


# ---------------------------------------------------------------------- loads
def _load_noise(rng: np.random.Generator, ref_freqs: list[float]) -> dict:
    k = 12
    f = np.sort(rng.uniform(0.1, 3.0, k))
    level = rng.uniform(2.5, 4.0)      # rms [N.m]
    a = np.full(k, level * math.sqrt(2.0 / k))
    ph = rng.uniform(0, 2 * math.pi, k)
    return {"kind": "multisine", "amplitudes": _rl(a), "frequencies": _rl(f), "phases": _rl(ph), "offset": 0.0}


def _load_steps(rng: np.random.Generator, ref_freqs: list[float]) -> dict:
    times, values = [0.0], [0.0]
    t = rng.uniform(0.5, 2.5)
    while t < HORIZON:
        times.append(t)
        values.append(rng.uniform(-10.0, 10.0))
        t += rng.uniform(1.0, 3.0)
    return {"kind": "table", "times": _rl(times), "values": _rl(values), "interpolation": "hold"}


def _load_ramps(rng: np.random.Generator, ref_freqs: list[float]) -> dict:
    times, values = [0.0], [0.0]
    t = 0.0
    while t < HORIZON:
        t += rng.uniform(1.0, 4.0)
        times.append(t)
        values.append(rng.uniform(-10.0, 10.0))
    return {"kind": "table", "times": _rl(times), "values": _rl(values), "interpolation": "linear"}


def _load_offset(rng: np.random.Generator, ref_freqs: list[float]) -> dict:
    return {"kind": "constant", "value": _r(rng.choice([-1.0, 1.0]) * rng.uniform(3.0, 10.0))}


def _load_sine(rng: np.random.Generator, ref_freqs: list[float]) -> dict:
    for _ in range(1000):
        f = math.exp(rng.uniform(math.log(0.1), math.log(3.0)))
        if all(abs(f - fr) >= 0.15 * fr for fr in ref_freqs):
            break
    else:  # pragma: no cover - the reference has at most 3 frequencies
        raise RuntimeError("no load frequency away from the reference's")
    return {"kind": "sine", "amplitude": _r(rng.uniform(3.0, 10.0)), "frequency": _r(f),
            "phase": _r(rng.uniform(0, 2 * math.pi)), "offset": 0.0}


LOADS: dict[str, Callable] = {"noise": _load_noise, "steps": _load_steps, "ramps": _load_ramps,
                              "offset": _load_offset, "sine": _load_sine}
REFERENCES: dict[str, Callable] = {"sine": _ref_sine, "multisine": _ref_multisine, "moves": _ref_moves}
#: load families whose lumped-estimate floor is relaxed (a step cannot be followed at once)
PIECEWISE_CONSTANT_LOADS = ("steps",)
PIECEWISE_CONSTANT_SCENARIOS = ("load_steps",)


def generated_case(load: str, ref: str, seed: int) -> Case:
    """The case of load family ``load`` and reference family ``ref`` for ``seed``.

    The generator is seeded from (seed, family indices), so a case does not change when
    other families are added or the suite is asked for other seeds.
    """
    if load not in LOADS:
        raise ConfigError(f"unknown load family {load!r}{suggest(load, LOADS)}")
    if ref not in REFERENCES:
        raise ConfigError(f"unknown reference family {ref!r}{suggest(ref, REFERENCES)}")
    li, ri = list(LOADS).index(load), list(REFERENCES).index(ref)
    rng = np.random.Generator(np.random.PCG64([int(seed), li, ri]))
    ref_spec, ref_freqs = REFERENCES[ref](rng)
    load_spec = LOADS[load](rng, ref_freqs)
    sources = ({**ref_spec, "targets": dict(REF_TARGETS)}, {**load_spec, "targets": dict(LOAD_TARGETS)})
    return Case(name=f"{load}-{ref}-s{seed}", family=f"load={load} ref={ref}", seed=int(seed),
                sources=sources, load_family=load, ref_family=ref)


def _standard(seeds: list[int]) -> list[Case]:
    return [generated_case(load, ref, s) for s in seeds for load in LOADS for ref in REFERENCES]


#: the nominal scenario (``cosim run --scenario paper`` is ``cosim run``): not a robustness case
NOMINAL_SCENARIO = "paper"


def _robustness(seeds: list[int]) -> list[Case]:
    from ..scenarios import list_scenarios
    return [Case(name=n, family="scenario", seed=None, base=n,
                 load_family="steps" if n in PIECEWISE_CONSTANT_SCENARIOS else "scenario", ref_family="scenario")
            for n in list_scenarios() if n != NOMINAL_SCENARIO]


def _tiny(seeds: list[int]) -> list[Case]:
    s = seeds[0]
    return [generated_case("steps", "sine", s), generated_case("noise", "moves", s)]


SUITES: dict[str, Callable[[list[int]], list[Case]]] = {"standard": _standard, "robustness": _robustness,
                                                        "tiny": _tiny}
SEEDLESS = ("robustness",)


def suite_names() -> list[str]:
    return list(SUITES)


def suite_cases(name: str, seeds=TRAIN_SEEDS) -> list[Case]:
    """The cases of suite ``name`` for ``seeds`` (ints, or a ``--seeds`` text)."""
    if name not in SUITES:
        raise ConfigError(f"unknown suite {name!r}{suggest(str(name), SUITES)}")
    seeds = parse_seeds(seeds) if isinstance(seeds, str) else [_check_seed(s, "seed") for s in seeds]
    if not seeds:
        raise ConfigError("--seeds: no seeds given")
    return SUITES[name](list(seeds))


def _check_seed(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) <= MAX_SEED:
        raise ConfigError(f"{where} {v!r}: a seed must be an integer in 0..{MAX_SEED}")
    return int(v)


def parse_seeds(text: str) -> list[int]:
    """``--seeds`` text -> list of distinct seeds, in the given order.

    Tokens separated by commas: ``train`` (0-4), ``test`` (100-104), an integer, or a range
    ``A-B`` (A <= B, both included).
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError("--seeds: empty; expected train, test, integers (7,8) or ranges (0-4)")
    out: list[int] = []
    for tok in (t.strip() for t in text.split(",")):
        if not tok:
            raise ConfigError(f"--seeds {text!r}: empty item")
        if tok.lower() in SEED_SETS:
            vals = list(SEED_SETS[tok.lower()])
        elif "-" in tok.lstrip("-"):
            a, b = tok.split("-", 1) if not tok.startswith("-") else ("", "")
            if not (a.strip().isdigit() and b.strip().isdigit()) or int(a) > int(b):
                raise ConfigError(f"--seeds {text!r}: {tok!r} is not a range A-B of integers with A <= B")
            vals = list(range(int(a), int(b) + 1))
        else:
            try:
                v = int(tok)
            except ValueError:
                raise ConfigError(f"--seeds {text!r}: {tok!r} is not train, test, an integer or a range A-B") from None
            vals = [v]
        for v in vals:
            _check_seed(v, "--seeds")
            if len(vals) > MAX_SEEDS or len(out) >= MAX_SEEDS:
                raise ConfigError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
            if v in out:
                raise ConfigError(f"--seeds {text!r}: seed {v} is given twice")
            out.append(v)
    return out


# ---------------------------------------------------------------------- systems
def base_system(case: Case):
    """(System, controller parameters) of the case's base: paper system or named scenario."""
    if case.base is None:
        from ..system_files import load_builtin_system
        return load_builtin_system("paper"), {}
    from ..scenarios import load_scenario
    scen = load_scenario(case.base)
    return scen.system, dict(scen.controller_parameters)


def case_system(case: Case, controller_fmu: str | None = None, base=None):
    """The System of ``case`` with ``controller_fmu`` (built-in name or .fmu path) as the
    'controller' instance. ``base``: an already loaded ``base_system(case)`` (reuse)."""
    from ..system import Source, override
    system, ctrl_params = base if base is not None else base_system(case)
    system = copy.deepcopy(system)
    if case.sources:
        system.sources = [Source({k: copy.deepcopy(v) for k, v in s.items() if k != "targets"}, dict(s["targets"]))
                          for s in case.sources]
    if controller_fmu is not None:
        if "controller" not in system.instances:
            raise ConfigError(f"case {case.name}: the system has no instance named 'controller'")
        system.instances["controller"].fmu = controller_fmu
        system.instances["controller"].parameters = {}
    system.instances["controller"].parameters.update(ctrl_params)
    if case.sets:
        system = override(system, [f"{k}={v}" for k, v in case.sets.items()])
    return system.validate()
