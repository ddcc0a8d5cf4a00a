"""Reading a System from files: TOML or JSON of the schema in ``cosim.system``, an SSP 1.0
archive (``cosim.ssp``), a scenario file, or a system shipped in the package
(``cosim/systems/<name>.toml``).

``cosim.system`` is plain data and reads no files; this module does, so that ``cosim.ssp``
(which builds Systems) and ``cosim.system`` do not import each other.

A scenario file is a TOML file with a ``[scenario]`` table: system keys deep-merged onto a
base system (tables merged key by key, lists replaced whole)::

    [scenario]
    description = "one line shown by --list-scenarios"
    base = "paper"                          # a built-in system name, or a system file
                                            # (relative to the scenario file)
    controller_parameters = { u_max = 5.0 } # set on the 'controller' instance, whichever
                                            # controller runs (AFSMC, SMC and PID share a, b, u_max)
    [instances.plant.parameters]            # anything else: merged onto the base system
    F_c = 5.0

Relative file paths of the merged system (table sources, FMU files) are relative to the
scenario file's folder. ``load_system`` of a scenario file returns the merged system with
the controller parameters set; ``load_scenario_file`` keeps them apart (a caller that
changes the controller sets them again, ``Scenario.apply_controller_parameters``).
"""

from __future__ import annotations

import copy
import json
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from .boundary import MAX_SYSTEM_FILE_BYTES, check_numbers, is_name, quote, read_text, unique_keys
from .errors import ConfigError, suggest
from .ssp import import_ssp
from .system import MAX_TEXT, System, system_from_dict

SCENARIO_KEYS = {"description", "base", "controller_parameters"}
#: longest line of a TOML system or scenario file, in characters: checked before the file is
#: parsed (TOML's parser takes about a second per 10^7 characters of a string), so a hostile
#: line of megabytes is refused at once. An array may span several lines; a long table
#: belongs in a CSV file (a ``table`` source's ``file``).
MAX_TOML_LINE = 256 * 1024


def toml_loads(text: str) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    return tomllib.loads(text)


def check_toml_lines(text: str, where) -> None:
    """ConfigError ``<where>:<line>: a line of N characters, more than the limit of
    MAX_TOML_LINE ...`` for the first line of ``text`` longer than :data:`MAX_TOML_LINE`."""
    if len(text) <= MAX_TOML_LINE:
        return
    lines = text.split("\n")
    if max(map(len, lines)) <= MAX_TOML_LINE:
        return
    lineno = next(i for i, line in enumerate(lines, 1) if len(line) > MAX_TOML_LINE)
    raise ConfigError(f"{where}:{lineno}: a line of {len(lines[lineno - 1])} characters, more than the limit of "
                      f"{MAX_TOML_LINE} characters of a TOML line (an array may span several lines; a long table "
                      f"belongs in a CSV file)")


def _read_data(path: Path) -> dict:
    """The JSON or TOML data of a system or scenario file; ConfigError on any problem.

    The file is read through :mod:`cosim.boundary` (a regular file of at most
    MAX_SYSTEM_FILE_BYTES, UTF-8), a TOML file's lines of at most MAX_TOML_LINE characters are
    checked before it is parsed (:func:`check_toml_lines`); a JSON object with a key twice is refused (TOML's parser
    refuses it already), and so is nesting deeper than the parsers can take."""
    if path.suffix.lower() == ".fmu":
        raise ConfigError(f"{path}: an .fmu is a model, not a system file: give it as --controller or --plant "
                          "(or as an instance's 'fmu' in a system file)")
    text = read_text(path, "system file", MAX_SYSTEM_FILE_BYTES)
    kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
    if kind == "TOML":
        check_toml_lines(text, path)
    try:
        data = json.loads(text, object_pairs_hook=unique_keys) if kind == "JSON" else toml_loads(text)
    except RecursionError:
        raise ConfigError(f"{path}: invalid {kind}: nested too deeply") from None
    except ConfigError as e:
        raise ConfigError(f"{path}: invalid JSON: {e}") from None
    except Exception as e:  # json.JSONDecodeError, tomllib.TOMLDecodeError
        raise ConfigError(f"{path}: invalid {kind}: {' '.join(str(e).split())}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table of system keys at the top level")
    check_numbers(data, str(path))
    return data


def load_system(path: str | Path) -> System:
    """Load a system file: .json is JSON, .ssp an SSP 1.0 archive (cosim.ssp), anything
    else TOML; a TOML file with a [scenario] table is a scenario file (module doc).
    ConfigError on any problem."""
    return read_system_file(path)[1]


def read_system_file(path: str | Path) -> tuple[Scenario | None, System]:
    """(scenario, system) of a system file, read once: the Scenario of a TOML scenario file
    (:func:`is_scenario_file`) or None, and the system :func:`load_system` gives (a scenario
    file's merged system with its controller parameters set). ConfigError on any problem."""
    path = Path(path)
    if path.suffix.lower() == ".ssp":
        return None, import_ssp(path)
    data = _read_data(path)
    if "scenario" in data:
        scenario = scenario_from_data(data, path.stem, path.resolve().parent)
        return (None if path.suffix.lower() == ".json" else scenario), \
            scenario.apply_controller_parameters(scenario.system)
    try:
        return None, system_from_dict(data, base_dir=path.resolve().parent)
    except ConfigError as e:
        raise ConfigError(f"{path.name}: {e}") from None


def builtin_systems_folder() -> Path:
    return Path(str(resources.files("cosim") / "systems"))


def load_builtin_system(name: str = "paper") -> System:
    """Load a system shipped in the package (cosim/systems/<name>.toml)."""
    files = resources.files("cosim") / "systems"
    res = files / f"{name}.toml"
    if not res.is_file():
        avail = sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))
        raise ConfigError(f"no built-in system {quote(name)}{suggest(name, avail)}")
    with resources.as_file(res) as p:
        return load_system(p)


# ------------------------------------------------------------------ scenario files
@dataclass
class Scenario:
    name: str
    description: str
    system: System
    controller_parameters: dict = field(default_factory=dict)

    def apply_controller_parameters(self, system: System, instance: str = "controller") -> System:
        """Copy of ``system`` with the scenario's controller parameters set on ``instance``,
        marked optional (``System.optional_parameters``): an FMU without one runs without it."""
        if not self.controller_parameters:
            return system
        if instance not in system.instances:
            raise ConfigError(f"scenario {quote(self.name)}: the system has no instance '{instance}'")
        new = copy.deepcopy(system)
        new.instances[instance].parameters.update(self.controller_parameters)
        # the scenario does not know which controller runs: a controller without one of
        # them runs without it (cosim.degrade drops it with a warning), not refused
        new.optional_parameters = {**new.optional_parameters,
                                   instance: set(new.optional_parameters.get(instance, set()))
                                   | set(self.controller_parameters)}
        return new


def is_scenario_file(path: str | Path) -> bool:
    """True for a readable TOML file with a [scenario] table (False for anything else)."""
    path = Path(path)
    if path.suffix.lower() in (".json", ".ssp"):
        return False
    try:
        text = read_text(path, "system file", MAX_SYSTEM_FILE_BYTES)
        check_toml_lines(text, path)
        return "scenario" in toml_loads(text)
    except Exception:
        return False


def _merge(base: dict, over: Mapping) -> dict:
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def _base_data(base: Any, name: str, folder: Path) -> dict:
    """System data of a scenario's base: a built-in system name or a system file."""
    if not isinstance(base, str) or not base:
        raise ConfigError(f"scenario {quote(name)}: scenario.base must be a built-in system name or a system file")
    if base.lower().endswith((".toml", ".json")) or "/" in base or "\\" in base:
        path = Path(base).expanduser()
        path = path if path.is_absolute() else folder / path
        data = _read_data(path)
        if "scenario" in data:
            raise ConfigError(f"scenario {quote(name)}: its base {quote(base)} is a scenario file, not a system file")
        return data
    path = builtin_systems_folder() / f"{base}.toml"
    if not is_name(base) or not path.is_file():
        avail = sorted(p.stem for p in builtin_systems_folder().glob("*.toml"))
        raise ConfigError(f"scenario {quote(name)}: unknown base system {quote(base)}{suggest(base[:100], avail)}")
    return _read_data(path)


def scenario_from_data(data: Mapping, name: str, folder: Path) -> Scenario:
    """A Scenario from the data of a scenario file in ``folder`` (its system validated)."""
    data = dict(data)
    meta = data.pop("scenario", {})
    if not isinstance(meta, Mapping):
        raise ConfigError(f"scenario {quote(name)}: [scenario] must be a table")
    for k in meta:
        if k not in SCENARIO_KEYS:
            raise ConfigError(f"scenario {quote(name)}: unknown key scenario.{k}{suggest(str(k), sorted(SCENARIO_KEYS))}")
    params = meta.get("controller_parameters", {})
    if not isinstance(params, Mapping):
        raise ConfigError(f"scenario {quote(name)}: scenario.controller_parameters must be a table of name = value")
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"scenario {quote(name)}: scenario.controller_parameters.{k} must be a finite number, "
                              f"got {quote(v)}")
    description = meta.get("description", "")
    if not isinstance(description, str) or len(description) > MAX_TEXT:
        raise ConfigError(f"scenario {quote(name)}: scenario.description must be one line of text of at most "
                          f"{MAX_TEXT} characters, got {quote(description)}")
    merged = _merge(_base_data(meta.get("base", "paper"), name, folder), data)
    try:
        system = system_from_dict(merged, base_dir=folder)
    except ConfigError as e:
        raise ConfigError(f"scenario {quote(name)}: {e}") from None
    return Scenario(name, " ".join(description.split()), system, dict(params))


def load_scenario_file(path: str | Path) -> Scenario:
    """The scenario of a scenario file (named after the file); ConfigError if it is none."""
    path = Path(path)
    data = _read_data(path)
    if "scenario" not in data:
        raise ConfigError(f"{path}: not a scenario file (no [scenario] table)")
    return scenario_from_data(data, path.stem, path.resolve().parent)
