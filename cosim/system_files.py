"""Reading a System from files: TOML or JSON of the schema in ``cosim.system``, an SSP 1.0
archive (``cosim.ssp``), or a system shipped in the package (``cosim/systems/<name>.toml``).

``cosim.system`` is plain data and reads no files; this module does, so that ``cosim.ssp``
(which builds Systems) and ``cosim.system`` do not import each other.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .errors import ConfigError, suggest
from .ssp import import_ssp
from .system import System, system_from_dict


def toml_loads(text: str) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    return tomllib.loads(text)


def load_system(path: str | Path) -> System:
    """Load a system file: .json is JSON, .ssp an SSP 1.0 archive (cosim.ssp), anything
    else TOML. ConfigError on any problem."""
    path = Path(path)
    if path.suffix.lower() == ".ssp":
        return import_ssp(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read system file {path}: {e.strerror or e}")
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else toml_loads(text)
    except Exception as e:  # json.JSONDecodeError, tomllib.TOMLDecodeError
        raise ConfigError(f"{path}: invalid {'JSON' if path.suffix.lower() == '.json' else 'TOML'}: {e}")
    try:
        return system_from_dict(data, base_dir=path.resolve().parent)
    except ConfigError as e:
        raise ConfigError(f"{path.name}: {e}") from None


def load_builtin_system(name: str = "paper") -> System:
    """Load a system shipped in the package (cosim/systems/<name>.toml)."""
    from importlib import resources
    files = resources.files("cosim") / "systems"
    res = files / f"{name}.toml"
    if not res.is_file():
        avail = sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))
        raise ConfigError(f"no built-in system {name!r}{suggest(name, avail)}")
    with resources.as_file(res) as p:
        return load_system(p)
