"""The system file's schema, declared once.

``SCHEMA`` is a JSON Schema (draft 2020-12) of a system file (TOML or JSON: the same data).
It is the declaration the reader works from: :func:`cosim.system.system_from_dict` takes
every table's allowed keys and its required keys from it (:func:`keys`, :func:`required`),
and the kinds of signal source and their fields come from ``cosim.signals`` (the one table
of each kind's fields and defaults). What a schema cannot say (a connection's ends are
inputs and outputs of the FMUs, ``stop_time - start_time`` is a whole number of steps, an
input is fed once) is checked by the reader and the FMU checks after it.

Published as ``cosim/system.schema.json`` (editors use it for completion and checks: in
VS Code with Even Better TOML, ``#:schema ./system.schema.json`` on the first line) and as
the reference docs/system_file.md; both are generated::

    python -m cosim.system_schema            # rewrite both
    python -m cosim.system_schema --check    # exit 1 if either is stale (a test runs this)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .boundary import NAME_MAX
from .signals import INTERPOLATIONS, REQUIRED, SOURCE_FIELDS as SIGNAL_FIELDS

REF = {"type": "string", "pattern": r"^[A-Za-z][A-Za-z0-9_ -]*\..+$",
       "description": "instance.variable"}
NAME_PATTERN = r"^[A-Za-z](?:[A-Za-z0-9_ -]{0,%d}[A-Za-z0-9_-])?$" % (NAME_MAX - 2)
NUMBER = {"type": "number"}
TEXT = {"type": "string", "maxLength": 200}

_SOURCE_FIELD_SCHEMAS = {
    "amplitudes": {"type": "array", "items": NUMBER, "minItems": 1},
    "frequencies": {"type": "array", "items": NUMBER, "minItems": 1},
    "phases": {"type": "array", "items": NUMBER, "minItems": 1},
    "times": {"type": "array", "items": NUMBER, "minItems": 1},
    "values": {"type": "array", "items": NUMBER, "minItems": 1},
    "positions": {"type": "array", "items": NUMBER, "minItems": 1},
    "file": {"type": "string", "minLength": 1, "description": "CSV file time,value (relative to the system file)"},
    "interpolation": {"enum": list(INTERPOLATIONS)},
    "stop": {"type": ["number", "null"]},
}


def _source_schema() -> dict:
    kinds = []
    for kind, fields in SIGNAL_FIELDS.items():
        props = {"kind": {"const": kind},
                 "targets": {"type": "object", "minProperties": 1,
                             "propertyNames": {"pattern": REF["pattern"]},
                             "additionalProperties": {"enum": [0, 1, 2]},
                             "description": "input -> derivative order of the signal it gets (0, 1 or 2)"}}
        for name, default in fields.items():
            props[name] = dict(_SOURCE_FIELD_SCHEMAS.get(name, NUMBER))
            if default is not REQUIRED and default is not None:
                props[name]["default"] = default
        req = ["kind", "targets"] + [n for n, d in fields.items() if d is REQUIRED]
        one = {"if": {"properties": {"kind": {"const": kind}}, "required": ["kind"]},
               "then": {"properties": props, "required": req, "additionalProperties": False}}
        if kind == "table":
            one["then"]["oneOf"] = [{"required": ["file"]}, {"required": ["times", "values"]}]
        kinds.append(one)
    return {"type": "object", "required": ["kind", "targets"],
            "properties": {"kind": {"enum": list(SIGNAL_FIELDS)}}, "allOf": kinds}


SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "urn:servo-cosim:system",
    "title": "servo-cosim system file",
    "description": "FMU instances, their connections, signal sources, the experiment, measures and figures. "
                   "Everything is SI, times in s.",
    "type": "object",
    "additionalProperties": False,
    "required": ["instances", "stop_time", "step"],
    "properties": {
        "name": {**TEXT, "description": "free text shown in figure titles"},
        "start_time": {**NUMBER, "default": 0.0, "description": "[s]"},
        "stop_time": {**NUMBER, "description": "[s], > start_time; (stop - start) / step a whole number"},
        "step": {**NUMBER, "exclusiveMinimum": 0, "description": "communication step h [s]"},
        "algorithm": {"enum": ["gauss-seidel", "jacobi"], "default": "gauss-seidel"},
        "order": {"type": "array", "items": {"type": "string"},
                  "description": "Gauss-Seidel order: every instance once (default: from the feedthrough)"},
        "instances": {
            "type": "object", "minProperties": 1,
            "propertyNames": {"pattern": NAME_PATTERN},
            "description": "instance name -> its FMU; a name is 1-64 characters: an ASCII letter first, then "
                           "letters, digits, '_', '-' or spaces",
            "additionalProperties": {
                "type": "object", "additionalProperties": False, "required": ["fmu"],
                "properties": {
                    "fmu": {"type": "string", "minLength": 1,
                            "description": "a built-in model name (DCMotor, AFSMC, SMC, PID, ...) or an .fmu path"},
                    "parameters": {"type": "object",
                                   "additionalProperties": {"type": ["number", "boolean"]},
                                   "description": "parameter name -> value"},
                },
            },
        },
        "connections": {
            "type": "array",
            "items": {"oneOf": [
                {"type": "object", "additionalProperties": False, "required": ["from", "to"],
                 "properties": {"from": REF, "to": REF}},
                {"type": "array", "prefixItems": [REF, REF], "minItems": 2, "maxItems": 2},
            ]},
            "description": "output 'a.y' feeds input 'b.u'; each input is fed once",
        },
        "sources": {"type": "array", "items": _source_schema(),
                    "description": "signals computed by the master that feed inputs"},
        "unconnected": {"type": "array", "items": REF, "uniqueItems": True,
                        "description": "inputs fed by nothing on purpose (held at their start value, no warning)"},
        "metrics": {
            "type": "object", "additionalProperties": False, "required": ["window_start"],
            "properties": {
                "window_start": {**NUMBER, "description": "[s] the measures start here"},
                "window_end": {**NUMBER, "description": "[s] (default: the end of the run)"},
                "tracking": {"type": "object", "additionalProperties": False, "required": ["actual", "reference"],
                             "properties": {"actual": REF, "reference": REF}},
                "control": REF,
                "estimates": {"type": "object",
                              "additionalProperties": {"type": "object", "additionalProperties": False,
                                                       "required": ["estimate", "truth"],
                                                       "properties": {"estimate": REF, "truth": REF}}},
            },
        },
        "figures": {
            "type": "array",
            "items": {
                "type": "object", "additionalProperties": False, "required": ["file", "series"],
                "properties": {
                    "file": {"type": "string", "pattern": NAME_PATTERN[:-1] + r"\.[pP][nN][gG]$"},
                    "title": TEXT, "ylabel": TEXT,
                    "series": {"type": "array", "minItems": 1, "items": {
                        "type": "object", "additionalProperties": False,
                        "oneOf": [{"required": ["column"]}, {"required": ["expr"]}],
                        "properties": {"column": REF, "expr": {"type": "string", "minLength": 1,
                                                               "description": "a column or 'a.x - b.y'"},
                                       "label": TEXT,
                                       "title": {**TEXT, "description": (
                                           "what the series is in the figure's title when the figure "
                                           "is drawn without some of its series (a swapped-in FMU "
                                           "lacks their column), e.g. 'Friction torque'")}}}},
                },
            },
        },
        "limits": {"type": "object", "additionalProperties": {"type": "number", "exclusiveMinimum": 0},
                   "description": "'instance.output' (or 'default', 1e6) -> bound on |output|; the run stops "
                                  "beyond it"},
    },
}


def _node(path: tuple[str, ...]) -> dict:
    node = SCHEMA
    for part in path:
        node = node["properties"][part] if part != "*" else node["additionalProperties"]
        if node.get("type") == "array" and "items" in node and "properties" in node["items"]:
            node = node["items"]
    return node


def keys(*path: str) -> set[str]:
    """The keys the table at ``path`` may hold (``keys()``: the top level; ``keys("metrics")``;
    ``keys("instances", "*")``: an instance's table; ``keys("figures")``: a figure's)."""
    return set(_node(path)["properties"])


def required(*path: str) -> list[str]:
    """The keys the table at ``path`` must hold."""
    return list(_node(path).get("required", ()))


# ------------------------------------------------------------------ generated files
HERE = Path(__file__).parent
SCHEMA_FILE = HERE / "system.schema.json"
DOC_FILE = HERE.parent / "docs" / "system_file.md"


def schema_text() -> str:
    return json.dumps(SCHEMA, indent=2) + "\n"


def _type(node: dict) -> str:
    if "const" in node:
        return json.dumps(node["const"])
    if "enum" in node:
        return " \\| ".join(json.dumps(v) for v in node["enum"])
    t = node.get("type", "")
    if isinstance(t, list):
        t = " or ".join(t)
    if t == "array" and isinstance(node.get("items"), dict) and node["items"].get("type"):
        t = f"array of {node['items']['type']}"
    return t or "see below"


def markdown() -> str:
    """docs/system_file.md: a table per part of the schema."""
    lines = ["# The system file", "",
             "<!-- generated by `python -m cosim.system_schema` from cosim/system_schema.py; do not edit -->", "",
             "A system file (TOML, or JSON with the same data) describes what `cosim run --system FILE` runs. "
             "Its JSON Schema is `cosim/system.schema.json` (for editors). The reader refuses, in one line naming "
             "the file and the key: an unknown key, a missing required key, a value of the wrong type or out of "
             "its range, a name that breaks the name rule, a key given twice. A field not listed as required "
             "takes the default shown.", ""]

    def table(title: str, node: dict) -> None:
        lines.extend([f"## {title}", "", "| key | required | type | default | meaning |", "| --- | --- | --- | --- | --- |"])
        req = set(node.get("required", ()))
        for k, v in node["properties"].items():
            default = json.dumps(v["default"]) if "default" in v else ""
            lines.append(f"| `{k}` | {'yes' if k in req else ''} | {_type(v)} | {default} | "
                         f"{v.get('description', '')} |")
        lines.append("")

    table("Top level", SCHEMA)
    table("`[instances.<name>]`", SCHEMA["properties"]["instances"]["additionalProperties"])
    table("`[metrics]`", SCHEMA["properties"]["metrics"])
    table("`[[figures]]`", SCHEMA["properties"]["figures"]["items"])
    table("`series` of a figure (each one `column` or `expr`)",
          SCHEMA["properties"]["figures"]["items"]["properties"]["series"]["items"])
    lines.extend(["## `[[sources]]`", "", "Each source has `kind`, `targets` (a table input -> derivative order "
                  "0, 1 or 2) and the fields of its kind:", "", "| kind | required | optional (default) |",
                  "| --- | --- | --- |"])
    for kind, fields in SIGNAL_FIELDS.items():
        req = [f"`{n}`" for n, d in fields.items() if d is REQUIRED]
        opt = [f"`{n}` ({'none' if d is None else d})" for n, d in fields.items() if d is not REQUIRED]
        if kind == "table":
            req = ["`file`, or `times` and `values`", "`interpolation`"]
            opt = []
        lines.append(f"| `{kind}` | {', '.join(req)} | {', '.join(opt)} |")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    outputs = {SCHEMA_FILE: schema_text(), DOC_FILE: markdown()}
    if "--check" in argv:
        stale = [str(p) for p, text in outputs.items() if not p.is_file() or p.read_text() != text]
        if stale:
            print(f"stale: {', '.join(stale)} (run python -m cosim.system_schema)", file=sys.stderr)
            return 1
        return 0
    for p, text in outputs.items():
        p.write_text(text)
        print(f"written: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
