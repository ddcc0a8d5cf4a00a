"""Named robustness scenarios (``cosim run --scenario NAME``, ``cosim run --list-scenarios``).

A scenario is a TOML file in this folder: a ``[scenario]`` table and system keys
(schema of :mod:`cosim.system`) deep-merged onto a built-in base system::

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

import copy
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from ..errors import ConfigError, suggest

SCENARIO_KEYS = {"description", "base", "controller_parameters"}


@dataclass
class Scenario:
    name: str
    description: str
    system: Any                                   # cosim.system.System
    controller_parameters: dict = field(default_factory=dict)

    def apply_controller_parameters(self, system, instance: str = "controller"):
        """Copy of ``system`` with the scenario's controller parameters set on ``instance``."""
        if not self.controller_parameters:
            return system
        if instance not in system.instances:
            raise ConfigError(f"scenario {self.name!r}: the system has no instance '{instance}'")
        new = copy.deepcopy(system)
        new.instances[instance].parameters.update(self.controller_parameters)
        return new


def _folder() -> Path:
    return Path(str(resources.files("cosim") / "scenarios"))


def _read(path: Path) -> dict:
    from ..system_files import toml_loads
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


def _merge(base: dict, over: Mapping) -> dict:
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def load_scenario(name: str) -> Scenario:
    """The scenario ``name`` (its system validated); ConfigError if unknown or invalid."""
    from ..system import system_from_dict
    from ..system_files import toml_loads
    folder = _folder()
    path = folder / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(f"unknown scenario {name!r}{suggest(name, list_scenarios())}")
    data = _read(path)
    meta = data.pop("scenario", {})
    if not isinstance(meta, Mapping):
        raise ConfigError(f"scenario {name!r}: [scenario] must be a table")
    for k in meta:
        if k not in SCENARIO_KEYS:
            raise ConfigError(f"scenario {name!r}: unknown key scenario.{k}{suggest(str(k), sorted(SCENARIO_KEYS))}")
    base_name = meta.get("base", "paper")
    systems = resources.files("cosim") / "systems"
    base_file = systems / f"{base_name}.toml"
    if not base_file.is_file():
        raise ConfigError(f"scenario {name!r}: unknown base system {base_name!r}")
    base = toml_loads(base_file.read_text())
    merged = _merge(base, data)
    try:
        system = system_from_dict(merged, base_dir=folder)
    except ConfigError as e:
        raise ConfigError(f"scenario {name!r}: {e}") from None
    params = dict(meta.get("controller_parameters", {}))
    return Scenario(name, " ".join(str(meta.get("description", "")).split()), system, params)
