"""TOML and JSON writers for the fuzzer: plain data plus what a dict cannot hold.

``to_toml(data)`` / ``to_json(data)`` write ``data`` (dicts, lists, str, int, float, bool,
None) and two markers:

* :class:`Pairs` -- an object written from a list of (key, value) pairs, so a key may appear
  twice (a duplicate instance, a duplicate top-level key);
* :class:`Deep` -- ``depth`` nested lists or tables around a leaf, written without
  recursion (a depth of 10^5 costs no stack here; the reader's stack is what is tested).

TOML: every top-level key is one ``"key" = value`` line with inline tables and arrays
(valid TOML 1.0 for any data); NaN and infinities are ``nan``/``inf``; None, which TOML has
no word for, is written as an empty table ``{}``. JSON: NaN and infinities as Python's
json module writes them (``NaN``, ``Infinity``), which Python's reader accepts; integers of
any size as their digits.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any


@dataclass
class Pairs:
    """An object with its entries in order, duplicate keys allowed."""
    items: list

    def __repr__(self) -> str:
        return f"Pairs({self.items!r})"[:200]


@dataclass
class Deep:
    """``depth`` nested ``kind`` ("list" or "table") containers around ``leaf``."""
    depth: int
    kind: str = "list"
    leaf: Any = 0

    def __repr__(self) -> str:
        return f"Deep(depth={self.depth}, kind={self.kind!r})"


def _toml_string(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 and ch != "\t" or o == 0x7F:
            out.append(f"\\u{o:04X}")
        elif 0xD800 <= o <= 0xDFFF:     # a lone surrogate has no UTF-8 form
            out.append("\\uFFFD")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_float(f: float) -> str:
    if math.isnan(f):
        return "nan"
    if math.isinf(f):
        return "inf" if f > 0 else "-inf"
    r = repr(f)
    return r if any(c in r for c in ".eE") else r + ".0"


def toml_value(v: Any) -> str:
    if isinstance(v, Deep):
        leaf = toml_value(v.leaf)
        if v.kind == "table":
            return '{"a" = ' * v.depth + leaf + "}" * v.depth
        return "[" * v.depth + leaf + "]" * v.depth
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _toml_float(v)
    if isinstance(v, str):
        return _toml_string(v)
    if v is None:
        return "{}"
    if isinstance(v, Pairs):
        items = v.items
    elif isinstance(v, dict):
        items = list(v.items())
    else:
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{_toml_string(str(k))} = {toml_value(x)}" for k, x in items) + "}"


def to_toml(data: Any) -> str:
    """TOML text of the table ``data`` (a dict or Pairs): one line per top-level key."""
    items = data.items if isinstance(data, Pairs) else list(data.items())
    return "".join(f"{_toml_string(str(k))} = {toml_value(v)}\n" for k, v in items)


def json_value(v: Any) -> str:
    if isinstance(v, Deep):
        leaf = json_value(v.leaf)
        if v.kind == "table":
            return '{"a": ' * v.depth + leaf + "}" * v.depth
        return "[" * v.depth + leaf + "]" * v.depth
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return json.dumps(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, Pairs):
        items = v.items
    elif isinstance(v, dict):
        items = list(v.items())
    else:
        return "[" + ", ".join(json_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(str(k), ensure_ascii=False)}: {json_value(x)}" for k, x in items) + "}"


def to_json(data: Any) -> str:
    return json_value(data) + "\n"


def encode(text: str) -> bytes:
    """UTF-8 bytes of ``text`` (a lone surrogate written as U+FFFD)."""
    return text.encode("utf-8", errors="replace")
