"""Named robustness scenarios (``cosim run --scenario NAME``, ``cosim run --list-scenarios``).

A scenario is a TOML file in this folder: a ``[scenario]`` table and system keys
(schema of :mod:`cosim.system`) deep-merged onto a base system; the format is described
in :mod:`cosim.system_files`, which reads it (any scenario file can also be passed to
``--system``)::

    [scenario]
    description = "one line shown by --list-scenarios"
    base = "paper"                        # built-in system it starts from (cosim/systems/)
    controller_parameters = { u_max = 5.0 }   # set on the 'controller' instance, whichever
                                          # controller runs (AFSMC, SMC and PID share a, b, u_max)
    [instances.plant.parameters]          # anything else: merged onto the base system;
    F_c = 5.0                             # tables are merged key by key, lists replaced whole

Relative file paths (table sources, FMU files) are relative to this folder.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import ConfigError, suggest
from ..system_files import SCENARIO_KEYS, Scenario, load_scenario_file, toml_loads

__all__ = ["SCENARIO_KEYS", "Scenario", "controller_parameters_set", "list_scenarios", "load_scenario"]


def _folder() -> Path:
    return Path(str(resources.files("cosim") / "scenarios"))


def _read(path: Path) -> dict:
    try:
        return toml_loads(path.read_text())
    except Exception as e:
        raise ConfigError(f"scenario file {path.name}: invalid TOML: {e}") from None


def list_scenarios() -> dict[str, str]:
    """Scenario name -> one-line description, sorted by name."""
    out = {}
    for p in sorted(_folder().glob("*.toml")):
        meta = _read(p).get("scenario", {})
        out[p.stem] = " ".join(str(meta.get("description", "")).split())
    return out


def load_scenario(name: str) -> Scenario:
    """The scenario ``name`` (its system validated); ConfigError if unknown or invalid."""
    path = _folder() / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(f"unknown scenario {name!r}{suggest(name, list_scenarios())}")
    return load_scenario_file(path)


def controller_parameters_set() -> dict[str, list[str]]:
    """Controller parameter name -> the named scenarios and shipped studies that set it
    (scenario ``controller_parameters``; a study's ``controller.NAME`` in ``[grid]``,
    ``[random]`` or ``[sets]``), sorted: what a controller FMU may offer to be run with
    them (one without runs without, with a warning). README.md lists it (generated)."""
    found: dict[str, set[str]] = {}
    for p in sorted(_folder().glob("*.toml")):
        for name in _read(p).get("scenario", {}).get("controller_parameters", {}):
            found.setdefault(name, set()).add(f"scenario {p.stem}")
    for p in sorted(Path(str(resources.files("cosim") / "studies")).glob("*.toml")):
        data = _read(p)
        for table in ("grid", "random", "sets"):
            for ref in data.get(table, {}) or {}:
                if str(ref).startswith("controller."):
                    found.setdefault(str(ref).split(".", 1)[1], set()).add(f"study {p.stem}")
    return {name: sorted(found[name]) for name in sorted(found)}
