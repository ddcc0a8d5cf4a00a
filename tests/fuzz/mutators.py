"""Seeded mutators per format and the damaged input of one case.

``make_case(corpus, fmt, seed, root)`` picks a valid seed input of format ``fmt`` (``toml``,
``json``, ``ssp``, ``csv``) and applies one to three mutations chosen by
``random.Random(f"{fmt}/{seed}")``: the same (fmt, seed, root) always gives the same bytes.
Each mutation is described in one line (``Case.mutations``), the reproduction of a case.

* TOML/JSON, structure-aware (on the parsed data, then written back with
  :mod:`fuzz.textformats`): delete a key, a connection or a field; change a value's type
  (string, number, list, table, null, bool); huge, negative, tiny, NaN or infinite numbers
  and integers beyond any float (10^400); strings of 10^5-10^6 characters; names with
  '/', '..', NUL, line separators or non-ASCII letters (instances renamed consistently or
  not); duplicate keys, instances and list entries; nesting 50 to 10^5 deep; unknown keys;
  a device or a FIFO as an FMU, a table or a scenario base (those cases run only through
  the command, with a timeout).
* TOML/JSON, byte-level: truncate, flip bytes, insert NUL, drop or repeat a line, CR or
  CRLF line ends, a byte-order mark, re-encoded as UTF-16 or Latin-1.
* SSP: the SSD's XML (component names with path escapes ``x/../../<root>/NAME``, connectors,
  connections, parameter values such as ``abc``, missing attributes, duplicate components
  and parameters), our ``org.servo-cosim`` annotation (truncated, null, a list, an unknown
  source kind, deep nesting, and every structure mutation above on its JSON), SSV files,
  and the zip itself (corrupt deflate data of an inner FMU, a truncated archive, a missing
  or duplicate entry, a lying size, an unknown compression method).
* CSV tables: quotes, line separators U+2028/U+0085/\\x0b/\\x0c, ``1_0``, non-ASCII digits,
  lines of 10^6 characters, NaN/inf, empty, a byte-order mark, UTF-16, NUL, times not
  increasing, 10^6 rows, a FIFO or a device in the table's place.

``Case.unfed`` lists the inputs that a connection of the valid input fed and that nothing
feeds after the mutations (a connection deleted, in the data or as a line of text): the
command must warn about each one when it runs such a system.
"""
from __future__ import annotations

import copy
import functools
import io
import json
import math
import random
import re
import struct
import zipfile
from dataclasses import dataclass, field
from typing import Any

from .corpus import Corpus, paper_connections
from .textformats import Deep, Pairs, encode, to_json, to_toml

FORMATS = ("toml", "json", "ssp", "csv")

#: numbers that break assumptions (no tiny step that makes a valid but endless run)
SPECIAL_NUMBERS = [0, -1, -0.0, 1e300, -1e300, 1e-300, 5e-324, math.nan, math.inf, -math.inf, 10 ** 400,
                   -10 ** 400, 2 ** 63, -2 ** 63 - 1, 2 ** 64, 1.7976931348623157e308, 1e-9, 7, -2.5, 3.0]
LINE_BREAKS = ["\u2028", "\u2029", "\x85", "\x0b", "\x0c", "\x1c", "\r", "\n", "\r\n"]
WEIRD_NAMES = ["a/b", "../x", "..", ".", "x/../../etc", "/abs/name", "nul\0byte", "tab\tname", "cr\rname",
               "lf\nname", "ls\u2028name", "nel\x85name", "vt\x0bname", "ff\x0cname", "plänt", "контроллер",
               "名前", "emoji\U0001F600", "", " ", "CON", "x" * 300, "-rf", "$HOME", "~", "trailing ",
               "a:b", "C:\\x", "\\\\server\\share", "%s%n", "{}", "'quote", '"dq', "\u202eRTL", "\ufeffbom",
               "a.b", "plant.theta", "..\\..\\x", "NUL", "\x1b[31mred"]
WEIRD_VALUES = ["abc", "", " ", "nan", "NaN", "inf", "-INF", "1e400", "-1e400", "0x10", "1_0", " 1 ", "١٢",
                "１", "1,5", "true", "maybe", "99999999999999999999999999", "1.5", "-0", "None", "null"]


@dataclass
class Case:
    """One damaged input: the files written into the case's input folder and how they were made."""
    fmt: str
    seed: int
    base: str
    system: str                                   # the file given as --system
    files: dict = field(default_factory=dict)     # name -> bytes
    mutations: list = field(default_factory=list)
    unfed: list = field(default_factory=list)     # inputs a deleted connection left unconnected
    fifos: list = field(default_factory=list)     # names in input/ made FIFOs
    links: dict = field(default_factory=dict)     # name in input/ -> symlink target
    dirs: list = field(default_factory=list)      # names in input/ made folders
    cli_only: bool = False                        # reads a device or a FIFO: the command only
    marker: str = ""                              # name of the file a path escape would create
    command: str = "run"                          # run | export-ssp

    @property
    def id(self) -> str:
        return f"{self.fmt}-{self.seed}"

    def describe(self) -> str:
        return f"{self.id} from {self.base}: " + "; ".join(self.mutations)


class _Ctx:
    def __init__(self, rng: random.Random, case: Case, root: str, corpus: Corpus):
        self.rng, self.case, self.root, self.corpus = rng, case, root, corpus
        self.duplicates: list = []     # paths of dict entries to write twice

    def note(self, text: str) -> None:
        self.case.mutations.append(text)

    def escape_name(self) -> str:
        """A name that, used as a path below any folder, lands in the watched root."""
        return "x" + "/.." * 40 + f"{self.root}/{self.case.marker}"

    def weird_name(self, xml: bool = False) -> str:
        """A hostile name; with ``xml``, one that an XML attribute can hold."""
        for _ in range(50):
            name = self._weird_name()
            if not xml or _xml_ok(name):
                return name
        return "a/b"

    def _weird_name(self) -> str:
        r = self.rng.random()
        if r < 0.15:
            return self.escape_name()
        if r < 0.25:
            return self.long_string(self.rng.choice([1000, 100_000]))
        return self.rng.choice(WEIRD_NAMES)

    def long_string(self, n: int | None = None) -> str:
        n = n or self.rng.choice([100_000, 300_000, 1_000_000])
        unit = self.rng.choice(["a", "é", "/", "../", "名", "x\u2028", "\\", "0"])
        return (unit * (n // len(unit) + 1))[:n]

    def number(self):
        return self.rng.choice(SPECIAL_NUMBERS)


def _xml_ok(s: str) -> bool:
    """True if XML 1.0 text can hold ``s``."""
    return all(c in "\t\n\r" or 0x20 <= ord(c) <= 0xD7FF or 0xE000 <= ord(c) <= 0xFFFD or ord(c) >= 0x10000
               for c in s)


def _short(v: Any, n: int = 60) -> str:
    if isinstance(v, str) and len(v) > n:
        return f"{v[:20]!r}... ({len(v)} characters)"
    try:
        r = repr(v)
    except (RecursionError, ValueError):
        r = f"<{type(v).__name__}>"
    return r if len(r) <= n else r[:n] + "..."


# ----------------------------------------------------------------------------- data trees
def _nodes(data, path=()):
    """(path, value) of every entry below ``data`` (dict entries, list elements)."""
    out = []
    stack = [(path, data)]
    while stack:
        p, d = stack.pop()
        if isinstance(d, dict):
            items = list(d.items())
        elif isinstance(d, list):
            items = list(enumerate(d))
        else:
            continue
        for k, v in items:
            out.append((p + (k,), v))
            if len(out) > 20000:
                return out
            stack.append((p + (k,), v))
    out.sort(key=lambda pv: [str(x) for x in pv[0]])
    return out


def _parent(data, path):
    d = data
    for k in path[:-1]:
        d = d[k]
    return d


def _path_text(path) -> str:
    return ".".join(_short(k, 30) if not isinstance(k, str) or len(k) > 30 else k for k in map(
        lambda k: f"[{k}]" if isinstance(k, int) else k, path)) or "<top>"


def _other_type_value(ctx: _Ctx, old, fmt: str):
    kinds = ["string", "number", "list", "table", "bool"] + (["null"] if fmt == "json" else [])
    current = ("bool" if isinstance(old, bool) else "number" if isinstance(old, (int, float)) else
               "string" if isinstance(old, str) else "list" if isinstance(old, list) else
               "table" if isinstance(old, dict) else "null")
    kind = ctx.rng.choice([k for k in kinds if k != current])
    if kind == "string":
        value = ctx.rng.choice(WEIRD_VALUES + [str(old)[:50]])
    elif kind == "number":
        value = ctx.rng.choice([1.5, 0, -3, 42, 1e300, math.nan])
    elif kind == "list":
        value = ctx.rng.choice([[], [old], [1, "a", None] if fmt == "json" else [1, "a"], [[old]]])
    elif kind == "table":
        value = ctx.rng.choice([{}, {"x": old}, {"kind": "sine"}])
    elif kind == "bool":
        value = ctx.rng.choice([True, False])
    else:
        value = None
    return kind, value


def _scalar_paths(nodes, types):
    return [(p, v) for p, v in nodes if isinstance(v, types) and not isinstance(v, bool)]


def mutate_data(ctx: _Ctx, data: dict, fmt: str, *, weights=None) -> dict:
    """One structure-aware mutation of ``data`` (a system, scenario or annotation), in place."""
    rng = ctx.rng
    ops = {"delete_key": 3, "delete_connection": 3, "delete_field": 2, "change_type": 4, "special_number": 4,
           "overlong_string": 2, "weird_name": 4, "duplicate": 2, "deep_nesting": 2, "unknown_key": 1,
           "swap_connection": 1, "device": 1, "semantic": 3}
    if weights:
        ops.update(weights)
    for _ in range(10):
        op = rng.choices(list(ops), weights=list(ops.values()))[0]
        done = globals()[f"_op_{op}"](ctx, data, fmt)
        if done:
            return data
    return data


def _op_delete_key(ctx, data, fmt):
    nodes = [(p, v) for p, v in _nodes(data) if isinstance(_parent(data, p), dict)]
    if not nodes:
        return False
    path, _ = ctx.rng.choice(nodes)
    del _parent(data, path)[path[-1]]
    ctx.note(f"delete key {_path_text(path)}")
    return True


def _op_delete_connection(ctx, data, fmt):
    conns = data.get("connections")
    if not isinstance(conns, list) or not conns:
        if "scenario" in data and "connections" not in data:     # a scenario: the base's connections minus one
            conns = paper_connections(ctx.corpus)
            i = ctx.rng.randrange(len(conns))
            gone = conns.pop(i)
            data["connections"] = conns
            ctx.note(f"scenario connections = the base's without #{i + 1} ({_short(gone, 80)})")
            return True
        return False
    i = ctx.rng.randrange(len(conns))
    gone = conns.pop(i)
    ctx.note(f"delete connection #{i + 1} ({_short(gone, 80)})")
    return True


def _op_delete_field(ctx, data, fmt):
    tables = [(p, v) for p, v in _nodes(data) if isinstance(v, dict) and v and isinstance(p[0], str)
              and p[0] in ("instances", "sources", "metrics", "figures", "scenario", "limits")]
    if not tables:
        return False
    path, table = ctx.rng.choice(tables)
    key = ctx.rng.choice(list(table))
    del table[key]
    ctx.note(f"delete field {_path_text(path + (key,))}")
    return True


def _op_change_type(ctx, data, fmt):
    nodes = _nodes(data)
    if not nodes:
        return False
    path, old = ctx.rng.choice(nodes)
    kind, value = _other_type_value(ctx, old, fmt)
    _parent(data, path)[path[-1]] = value
    ctx.note(f"{_path_text(path)}: {type(old).__name__} -> {kind} {_short(value)}")
    return True


def _op_special_number(ctx, data, fmt):
    nodes = _nodes(data)
    numeric = _scalar_paths(nodes, (int, float))
    pool = numeric if numeric and ctx.rng.random() < 0.85 else nodes
    if not pool:
        return False
    path, old = ctx.rng.choice(pool)
    value = ctx.number()
    _parent(data, path)[path[-1]] = value
    ctx.note(f"{_path_text(path)} = {_short(value)} (was {_short(old, 30)})")
    return True


def _op_overlong_string(ctx, data, fmt):
    nodes = _nodes(data)
    strings = _scalar_paths(nodes, (str,))
    long = ctx.long_string()
    if ctx.rng.random() < 0.3:          # a long key
        tables = [(p, v) for p, v in nodes if isinstance(v, dict) and v] + [((), data)]
        path, table = ctx.rng.choice(tables)
        key = ctx.rng.choice(list(table))
        table[long] = table.pop(key)
        ctx.note(f"key {_path_text(path + (key,))} renamed to {_short(long)}")
        return True
    if not strings:
        return False
    path, old = ctx.rng.choice(strings)
    _parent(data, path)[path[-1]] = long
    ctx.note(f"{_path_text(path)} = {_short(long)}")
    return True


def _rename_refs(value, old: str, new: str):
    """``value`` with every reference 'old.x' (and 'old') replaced by 'new.x'."""
    if isinstance(value, str):
        if value == old:
            return new
        if value.startswith(old + "."):
            return new + value[len(old):]
        if " - " in value:
            return " - ".join(_rename_refs(p, old, new) for p in value.split(" - "))
        return value
    if isinstance(value, list):
        return [_rename_refs(v, old, new) for v in value]
    if isinstance(value, dict):
        return {_rename_refs(k, old, new) if isinstance(k, str) else k: _rename_refs(v, old, new)
                for k, v in value.items()}
    return value


def _op_weird_name(ctx, data, fmt):
    rng = ctx.rng
    name = ctx.weird_name()
    instances = data.get("instances")
    r = rng.random()
    if isinstance(instances, dict) and instances and r < 0.5:
        old = rng.choice(list(instances))
        if rng.random() < 0.6:           # consistent: every reference follows
            spec = instances.pop(old)
            renamed = _rename_refs({k: v for k, v in data.items() if k != "instances"}, old, name)
            data.clear()
            data.update(renamed)
            data["instances"] = {**{k: v for k, v in instances.items()}, name: spec}
            ctx.note(f"instance {old!r} renamed to {_short(name)} everywhere")
        else:
            instances[name] = instances.pop(old)
            ctx.note(f"instance key {old!r} renamed to {_short(name)} (references unchanged)")
        return True
    strings = _scalar_paths(_nodes(data), (str,))
    if not strings:
        return False
    path, old = rng.choice(strings)
    if isinstance(old, str) and "." in old and rng.random() < 0.5:     # a reference: weird instance part
        value = name + old[old.index("."):]
    else:
        value = name
    _parent(data, path)[path[-1]] = value
    ctx.note(f"{_path_text(path)} = {_short(value)}")
    return True


def _op_duplicate(ctx, data, fmt):
    rng = ctx.rng
    nodes = _nodes(data)
    lists = [(p, v) for p, v in nodes if isinstance(v, list) and v]
    if lists and rng.random() < 0.5:
        path, lst = rng.choice(lists)
        i = rng.randrange(len(lst))
        lst.insert(i, copy.deepcopy(lst[i]))
        ctx.note(f"duplicate list entry {_path_text(path + (i,))}")
        return True
    entries = [p for p, v in nodes if isinstance(_parent(data, p), dict)] + [(k,) for k in data]
    if not entries:
        return False
    instances = [p for p in entries if len(p) == 2 and p[0] == "instances"]
    path = rng.choice(instances) if instances and rng.random() < 0.5 else rng.choice(entries)
    ctx.duplicates.append(path)
    ctx.note(f"duplicate key {_path_text(path)}")
    return True


def _op_deep_nesting(ctx, data, fmt):
    nodes = _nodes(data)
    if not nodes:
        return False
    path, _ = ctx.rng.choice(nodes)
    deep = Deep(ctx.rng.choice([50, 500, 5000, 100_000]), ctx.rng.choice(["list", "table"]),
                ctx.rng.choice([0, "x", 1.5]))
    _parent(data, path)[path[-1]] = deep
    ctx.note(f"{_path_text(path)} = {deep!r}")
    return True


def _op_unknown_key(ctx, data, fmt):
    tables = [(p, v) for p, v in _nodes(data) if isinstance(v, dict)] + [((), data)]
    path, table = ctx.rng.choice(tables)
    key = ctx.rng.choice(["bogus", "kind", "fmu", "", "__proto__", "targets", ctx.weird_name()])
    table[key] = ctx.rng.choice([1, "x", [], {}])
    ctx.note(f"add key {_path_text(path + (key,))} = {_short(table[key])}")
    return True


def _op_swap_connection(ctx, data, fmt):
    conns = data.get("connections")
    if not isinstance(conns, list) or not conns:
        return False
    i = ctx.rng.randrange(len(conns))
    c = conns[i]
    if isinstance(c, dict) and "from" in c and "to" in c:
        c["from"], c["to"] = c["to"], c["from"]
    elif isinstance(c, list) and len(c) == 2:
        c.reverse()
    else:
        return False
    ctx.note(f"connection #{i + 1}: from and to swapped")
    return True


def _op_device(ctx, data, fmt):
    """A device, a FIFO or a link to a device where a file is read (the command only)."""
    rng = ctx.rng
    spots = []
    instances = data.get("instances")
    if isinstance(instances, dict):
        spots += [("instances", k, "fmu") for k, v in instances.items() if isinstance(v, dict)]
    sources = data.get("sources")
    if isinstance(sources, list):
        spots += [("sources", i, "file") for i, s in enumerate(sources) if isinstance(s, dict)
                  and s.get("kind") == "table"]
    if isinstance(data.get("scenario"), dict):
        spots.append(("scenario", None, "base"))
    if not spots:
        return False
    where = rng.choice(spots)
    ext = {"fmu": ".fmu", "file": ".csv", "base": ".toml"}[where[2]]
    kind = rng.choice(["/dev/zero", "/dev/urandom", "fifo", "link", "folder"])
    if kind == "fifo":
        value = f"fifo{ext}"
        ctx.case.fifos.append(value)
    elif kind == "link":
        value = f"zero_link{ext}"
        ctx.case.links[value] = "/dev/zero"
    elif kind == "folder":
        value = f"folder{ext}"
        ctx.case.dirs.append(value)
    else:
        value = kind
    if where[0] == "scenario":
        data["scenario"]["base"] = value
    else:
        data[where[0]][where[1]][where[2]] = value
    ctx.case.cli_only = ctx.case.cli_only or kind != "folder"
    ctx.note(f"{where[0]}.{where[1]}.{where[2]} = {value!r} ({kind})")
    return True


def _op_semantic(ctx, data, fmt):
    """Values of the right type that mean something odd (kinds, orders, algorithms, windows)."""
    rng = ctx.rng
    choices = []
    sources = data.get("sources")
    if isinstance(sources, list) and sources:
        choices += ["kind", "order", "interpolation", "targets"]
    if "algorithm" in data or "instances" in data:
        choices += ["algorithm", "order_list", "fmu"]
    if isinstance(data.get("metrics"), dict):
        choices.append("window")
    if isinstance(data.get("figures"), list) and data["figures"]:
        choices.append("figure")
    if isinstance(data.get("scenario"), dict):
        choices += ["base", "controller_parameters"]
    if not choices:
        return False
    what = rng.choice(choices)
    if what in ("kind", "order", "interpolation", "targets"):
        i = rng.randrange(len(sources))
        s = sources[i]
        if not isinstance(s, dict):
            return False
        if what == "kind":
            s["kind"] = rng.choice(["multisine", "moves", "table", "step", "ramp", "constant", "Sine", "bogus"])
            ctx.note(f"sources[{i}].kind = {s['kind']!r}")
        elif what == "order":
            tg = s.get("targets")
            if not isinstance(tg, dict) or not tg:
                return False
            k = rng.choice(list(tg))
            tg[k] = rng.choice([3, -1, 1.5, True, "0", 10 ** 400, None if fmt == "json" else "x"])
            ctx.note(f"sources[{i}].targets[{k!r}] = {_short(tg[k])}")
        elif what == "interpolation":
            s["interpolation"] = rng.choice(["cubic", "", "HOLD", 1])
            ctx.note(f"sources[{i}].interpolation = {s['interpolation']!r}")
        else:
            s["targets"] = rng.choice([[], {}, "plant.u", ["plant.u", "plant.u"], {"plant.nope": 0},
                                       {"nope.u": 0}, {"plant": 0}, {".u": 0}, {"plant.": 0}])
            ctx.note(f"sources[{i}].targets = {_short(s['targets'])}")
    elif what == "algorithm":
        data["algorithm"] = rng.choice(["Jacobi", "gauss_seidel", "", "newton", 1])
        ctx.note(f"algorithm = {data['algorithm']!r}")
    elif what == "order_list":
        names = list(data.get("instances", {}) or {}) if isinstance(data.get("instances"), dict) else []
        data["order"] = rng.choice([[], names + names, names[:1], ["nope"], names[::-1] + ["x"]])
        ctx.note(f"order = {_short(data['order'])}")
    elif what == "fmu":
        inst = data.get("instances")
        if not isinstance(inst, dict) or not inst:
            return False
        k = rng.choice(list(inst))
        if not isinstance(inst[k], dict):
            return False
        inst[k]["fmu"] = rng.choice(["PID", "SMC", "Sensor", "SineSignal", "DCMotor", "nope", "nope.fmu",
                                     "../x.fmu", "/nonexistent/x.fmu", "paper.toml", "AFSMC.FMU", "dcmotor"])
        ctx.note(f"instances.{k}.fmu = {inst[k]['fmu']!r}")
    elif what == "window":
        m = data["metrics"]
        key = rng.choice(["window_start", "window_end"])
        m[key] = rng.choice([-1.0, 1e300, 0.0, 0.01, 100.0, math.nan])
        ctx.note(f"metrics.{key} = {m[key]!r}")
    elif what == "figure":
        f = rng.choice(data["figures"])
        if not isinstance(f, dict):
            return False
        f["file"] = rng.choice(["../x.png", "/tmp/x.png", "x.PNG", ".png", "..png", "x.svg", "a/b.png",
                                f"{ctx.escape_name()}.png", "CON.png", "x\0.png", "x\u2028.png"])
        ctx.note(f"a figure's file = {_short(f['file'])}")
    elif what == "base":
        data["scenario"]["base"] = rng.choice(["nope", "", "paper.toml", "../paper.toml", "/etc/passwd",
                                               "/nonexistent.toml", "load_steps.toml", "sensor_all",
                                               "x/y", "C:\\x.toml", "paper.json"])
        ctx.note(f"scenario.base = {data['scenario']['base']!r}")
    else:
        data["scenario"]["controller_parameters"] = rng.choice([
            {"u_max": -1.0}, {"nope": 1.0}, {"u_max": "x"}, {"u_max": math.nan}, {"": 1}, [], "u_max=5",
            {"u_max": 10 ** 400}, {"a": {"b": 1}}])
        ctx.note(f"scenario.controller_parameters = {_short(data['scenario']['controller_parameters'])}")
    return True


def apply_duplicates(data, paths):
    """``data`` with each dict entry at ``paths`` written twice (dicts become Pairs)."""
    for path in paths:
        try:
            parent = _parent(data, path) if len(path) > 1 else data
        except (KeyError, IndexError, TypeError):
            continue
        key = path[-1]
        if isinstance(parent, Pairs):
            items = parent.items
        elif isinstance(parent, dict):
            if key not in parent:
                continue
            items = list(parent.items())
        else:
            continue
        for i, (k, v) in enumerate(items):
            if k == key:
                items.insert(i + 1, (k, copy.deepcopy(v)))
                break
        pairs = Pairs(items)
        if len(path) == 1:
            data = pairs
        else:
            _parent(data, path[:-1])[path[-2]] = pairs
    return data


# ----------------------------------------------------------------------------- bytes
def mutate_bytes(ctx: _Ctx, data: bytes, kind: str) -> bytes:
    """One byte-level mutation of a text file (``kind``: toml, json or csv)."""
    rng = ctx.rng
    op = rng.choice(["truncate", "flip", "nul", "utf16", "latin1", "bom", "crlf", "cr", "drop_line",
                     "repeat_line", "garbage"])
    if op == "truncate" and data:
        n = rng.randrange(len(data))
        ctx.note(f"truncated to {n} of {len(data)} bytes")
        return data[:n]
    if op == "flip" and data:
        out = bytearray(data)
        where = sorted(rng.randrange(len(out)) for _ in range(rng.randint(1, 8)))
        for i in where:
            out[i] ^= rng.randrange(1, 256)
        ctx.note(f"bytes flipped at {where}")
        return bytes(out)
    if op == "nul":
        i = rng.randrange(len(data) + 1)
        ctx.note(f"NUL byte inserted at {i}")
        return data[:i] + b"\0" + data[i:]
    if op == "utf16":
        enc = rng.choice(["utf-16", "utf-16-le", "utf-16-be"])
        ctx.note(f"re-encoded as {enc.upper()}")
        return data.decode("utf-8", "replace").encode(enc)
    if op == "latin1":
        text = data.decode("utf-8", "replace")
        if all(ord(c) < 128 for c in text):
            i = text.find("paper")
            text = text.replace("paper", "pâpér", 1) if i >= 0 else "# café\n" + text if kind != "json" \
                else text.replace('"', '"é', 1)
        ctx.note("re-encoded as Latin-1 (with non-ASCII letters)")
        return text.encode("latin-1", "replace")
    if op == "bom":
        ctx.note("UTF-8 byte-order mark in front")
        return b"\xef\xbb\xbf" + data
    if op == "crlf":
        ctx.note("CRLF line ends")
        return data.replace(b"\n", b"\r\n")
    if op == "cr":
        ctx.note("CR line ends (no LF)")
        return data.replace(b"\n", b"\r")
    lines = data.split(b"\n")
    if op in ("drop_line", "repeat_line") and len(lines) > 1:
        i = rng.randrange(len(lines))
        if op == "drop_line":
            ctx.note(f"line {i + 1} deleted ({_short(lines[i].decode('utf-8', 'replace'), 60)})")
            del lines[i]
        else:
            ctx.note(f"line {i + 1} repeated ({_short(lines[i].decode('utf-8', 'replace'), 60)})")
            lines.insert(i, lines[i])
        return b"\n".join(lines)
    i = rng.randrange(len(data) + 1)
    junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 32)))
    ctx.note(f"{len(junk)} random bytes inserted at {i}")
    return data[:i] + junk + data[i:]


# ----------------------------------------------------------------------------- system files
def _loads(data: bytes, fmt: str):
    """The data the loader would read from ``data``, or None where it would refuse it (a TOML
    line beyond the loader's limit is refused before it is parsed)."""
    try:
        text = data.decode("utf-8")
        if fmt == "json":
            return json.loads(text)
        from cosim.system_files import check_toml_lines
        check_toml_lines(text, "case")
        import tomllib
        return tomllib.loads(text)
    except (ValueError, RecursionError, UnicodeDecodeError):
        return None


def _merge(base: dict, over: dict) -> dict:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def _effective(data, corpus: Corpus):
    """The system data a file means (a scenario merged onto the paper base), or None."""
    if not isinstance(data, dict):
        return None
    if "scenario" in data:
        meta = data.get("scenario")
        if not isinstance(meta, dict) or meta.get("base", "paper") != "paper":
            return None
        over = {k: v for k, v in data.items() if k != "scenario"}
        try:
            return _merge(copy.deepcopy(corpus.paper_data), over)
        except (TypeError, RecursionError):
            return None
    return data


def _feeds(system) -> tuple[set, set, dict]:
    """(inputs fed by connections, inputs fed by anything, instance -> fmu) of system data."""
    by_conn, fed, fmus = set(), set(), {}
    if not isinstance(system, dict):
        return by_conn, fed, fmus
    inst = system.get("instances")
    if isinstance(inst, dict):
        fmus = {k: v.get("fmu") for k, v in inst.items() if isinstance(v, dict)}
    conns = system.get("connections")
    for c in conns if isinstance(conns, list) else []:
        to = c.get("to") if isinstance(c, dict) else c[1] if isinstance(c, list) and len(c) == 2 else None
        if isinstance(to, str):
            by_conn.add(to.strip())
            fed.add(to.strip())
    sources = system.get("sources")
    for s in sources if isinstance(sources, list) else []:
        tg = s.get("targets") if isinstance(s, dict) else None
        if isinstance(tg, dict):
            fed.update(str(k) for k in tg)
        elif isinstance(tg, list):
            fed.update(str(k) for k in tg)
        elif isinstance(tg, str):
            fed.add(tg)
    return by_conn, fed, fmus


def unfed_inputs(before, after) -> list:
    """Inputs fed by a connection in ``before`` that nothing feeds in ``after`` (same FMU)."""
    if before is None or after is None:
        return []
    conn0, _, fmus0 = _feeds(before)
    _, fed1, fmus1 = _feeds(after)
    out = []
    for ref in sorted(conn0 - fed1):
        inst = ref.split(".", 1)[0]
        if inst in fmus1 and fmus1[inst] == fmus0.get(inst):
            out.append(ref)
    return out


def _system_case(ctx: _Ctx, seed, fmt: str) -> None:
    rng = ctx.rng
    original = seed.data
    parsed = _loads(original, fmt)
    n = rng.choices([1, 2, 3], weights=[6, 3, 1])[0]
    byte_ops = 0
    r = rng.random()
    if r < 0.25:
        byte_ops, n = 1, rng.choice([0, 0, 1])          # byte-level alone, or after one data mutation
    data = copy.deepcopy(parsed)
    for _ in range(n):
        with _guard(ctx, "data mutation"):
            mutate_data(ctx, data, fmt)
    if n:
        data = apply_duplicates(data, ctx.duplicates)
        text = to_json(data) if fmt == "json" else to_toml(data)
        out = encode(text)
    else:
        out = original
    for _ in range(byte_ops):
        out = mutate_bytes(ctx, out, fmt)
    ctx.case.files[seed.target] = out
    before = _effective(parsed, ctx.corpus)
    after = _effective(_loads(out, fmt), ctx.corpus)
    ctx.case.unfed = unfed_inputs(before, after)
    if rng.random() < 0.15 and not ctx.case.cli_only:
        ctx.case.command = "export-ssp"


# ----------------------------------------------------------------------------- CSV tables
def _csv_case(ctx: _Ctx, seed) -> None:
    rng = ctx.rng
    text = seed.data.decode()
    n = rng.choices([1, 2, 3], weights=[6, 3, 1])[0]
    raw = None
    for _ in range(n):
        result = text
        with _guard(ctx, "csv mutation"):
            result = _csv_op(ctx, text)
        if result is None:            # the table is a FIFO, a link to a device or a folder
            return
        if isinstance(result, bytes):
            raw = result
            break
        text = result
    ctx.case.files[seed.target] = raw if raw is not None else text.encode("utf-8", "replace")
    if rng.random() < 0.2:
        ctx.case.files[seed.target] = mutate_bytes(ctx, ctx.case.files[seed.target], "csv")


@functools.lru_cache(maxsize=2)
def _many_rows(n: int) -> str:
    """A table of ``n`` data rows (made once per size: the cases that use it take it as it is)."""
    return "\n".join(["time,value"] + [f"{k * 1e-6!r},{k % 7}" for k in range(n)])


def _csv_op(ctx: _Ctx, text: str):
    rng = ctx.rng
    lines = text.split("\n")
    data_idx = [i for i, ln in enumerate(lines) if ln and ln[0].isdigit()]
    op = rng.choice(["quotes", "separator", "underscore", "digits", "long_line", "nonfinite", "empty", "bom",
                     "utf16", "nul", "decreasing", "many_rows", "columns", "spaces", "decimal_comma",
                     "header_again", "comment", "huge", "device", "latin1", "unbalanced"])
    if op == "quotes":
        lines = [",".join(f'"{c}"' for c in ln.split(",")) if ln and not ln.startswith("#") else ln for ln in lines]
        ctx.note("every cell quoted")
    elif op == "unbalanced" and data_idx:
        i = rng.choice(data_idx)
        lines[i] = '"' + lines[i]
        ctx.note(f"line {i + 1}: an unbalanced quote")
    elif op == "separator":
        sep = rng.choice(LINE_BREAKS[:7])
        ctx.note(f"rows separated by {sep!r}")
        return sep.join(lines)
    elif op == "underscore" and data_idx:
        i = rng.choice(data_idx)
        lines[i] = re.sub(r"(\d)(\d*)", lambda m: m.group(1) + "_0" + m.group(2), lines[i], count=1)
        ctx.note(f"line {i + 1}: underscores in numbers ({lines[i]!r})")
    elif op == "digits" and data_idx:
        i = rng.choice(data_idx)
        table = str.maketrans("0123456789", rng.choice(["٠١٢٣٤٥٦٧٨٩", "０１２３４５６７８９", "०१२३४५६७८९",
                                                        "⁰¹²³⁴⁵⁶⁷⁸⁹"]))
        lines[i] = lines[i].translate(table)
        ctx.note(f"line {i + 1}: non-ASCII digits ({lines[i]!r})")
    elif op == "long_line":
        n = rng.choice([100_000, 1_000_000])
        i = rng.choice(data_idx) if data_idx else 0
        kind = rng.choice(["digits", "cells", "comment", "text"])
        if kind == "digits":
            lines[i] = lines[i] + "1" * n
        elif kind == "cells":
            lines[i] = lines[i] + ",1" * (n // 2)
        elif kind == "comment":
            lines[i] = lines[i] + " #" + "x" * n
        else:
            lines[i] = "y" * n
        ctx.note(f"line {i + 1}: {n} more characters ({kind})")
    elif op == "nonfinite" and data_idx:
        i = rng.choice(data_idx)
        v = rng.choice(["nan", "inf", "-inf", "NaN", "Infinity", "1e400", "-1e400", "1e-400"])
        t, _, rest = lines[i].partition(",")
        lines[i] = f"{v},{rest}" if rng.random() < 0.5 else f"{t},{v}"
        ctx.note(f"line {i + 1} = {lines[i]!r}")
    elif op == "empty":
        choice = rng.choice(["", "\n", "time,T_load\n", "# nothing\n", ",\n", "\ufeff"])
        ctx.note(f"file = {choice!r}")
        return choice
    elif op == "bom":
        ctx.note("a byte-order mark in front")
        return "\ufeff" + "\n".join(lines)
    elif op == "utf16":
        enc = rng.choice(["utf-16", "utf-16-le"])
        ctx.note(f"re-encoded as {enc.upper()}")
        return "\n".join(lines).encode(enc)
    elif op == "latin1":
        ctx.note("a Latin-1 byte in the header")
        return ("\n".join(lines)).replace("T_load", "T_löad").encode("latin-1", "replace")
    elif op == "nul":
        i = rng.randrange(len(text) + 1)
        ctx.note(f"NUL at {i}")
        return text[:i] + "\0" + text[i:]
    elif op == "decreasing" and len(data_idx) > 1:
        i, j = rng.sample(data_idx, 2)
        if rng.random() < 0.5:
            lines[i], lines[j] = lines[j], lines[i]
            ctx.note(f"lines {i + 1} and {j + 1} swapped")
        else:
            lines[j] = lines[i]
            ctx.note(f"line {j + 1} = line {i + 1} (a repeated time)")
    elif op == "many_rows":
        n = rng.choice([200_000, 1_000_001])
        ctx.note(f"{n} data rows")
        return _many_rows(n)
    elif op == "columns" and data_idx:
        i = rng.choice(data_idx)
        lines[i] = rng.choice([lines[i] + ",1", lines[i].split(",")[0], lines[i] + ",", "," + lines[i]])
        ctx.note(f"line {i + 1} = {lines[i]!r}")
    elif op == "spaces" and data_idx:
        i = rng.choice(data_idx)
        sep = rng.choice(["\t", " ", ";", " , ", "\u00a0", "\u3000"])
        lines[i] = lines[i].replace(",", sep)
        ctx.note(f"line {i + 1}: separator {sep!r}")
    elif op == "decimal_comma" and data_idx:
        i = rng.choice(data_idx)
        lines[i] = lines[i].replace(",", ";").replace(".", ",")
        ctx.note(f"line {i + 1} = {lines[i]!r} (decimal comma)")
    elif op == "header_again" and data_idx:
        i = rng.choice(data_idx)
        lines.insert(i, "time,T_load")
        ctx.note(f"header repeated at line {i + 1}")
    elif op == "comment" and data_idx:
        i = rng.choice(data_idx)
        lines[i] = rng.choice(["#" + lines[i], lines[i] + "#,1", '"#",' + lines[i], lines[i].replace(",", "#,")])
        ctx.note(f"line {i + 1} = {lines[i]!r}")
    elif op == "huge" and data_idx:
        i = rng.choice(data_idx)
        t, _, v = lines[i].partition(",")
        lines[i] = rng.choice([f"{t},1e308", f"1e308,{v}", f"{t},-1e308", f"-1e308,{v}", f"{t},5e-324",
                               f"{t},{'9' * 400}"])
        ctx.note(f"line {i + 1} = {_short(lines[i])}")
    elif op == "device":
        kind = rng.choice(["fifo", "link", "folder"])
        name = ctx.case.system
        table = [k for k in ctx.case.files if k.endswith(".csv")][0]
        ctx.case.files.pop(table)
        if kind == "fifo":
            ctx.case.fifos.append(table)
        elif kind == "link":
            ctx.case.links[table] = rng.choice(["/dev/zero", "/dev/urandom"])
        else:
            ctx.case.dirs.append(table)
        ctx.case.cli_only = kind != "folder"
        ctx.note(f"{table} is a {kind} (read by {name})")
        return None
    else:
        i = rng.randrange(len(lines))
        lines[i] = lines[i] + rng.choice(LINE_BREAKS)
        ctx.note(f"line {i + 1}: a line break character at its end")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- SSP
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "servo": "urn:servo-cosim:ssp",
}
SSD = "SystemStructure.ssd"


def _q(prefix, name):
    return f"{{{NS[prefix]}}}{name}"


class _Archive:
    """An SSP archive being damaged: its entries, the SSD tree, the annotation data."""

    def __init__(self, data: bytes):
        from lxml import etree
        zf = zipfile.ZipFile(io.BytesIO(data))
        self.entries = [[i.filename, zf.read(i.filename)] for i in zf.infolist()]
        self.root = etree.fromstring(self.get(SSD))
        self.ann_el = None
        for ann in self.root.iter(_q("ssc", "Annotation")):
            if ann.get("type") == "org.servo-cosim":
                self.ann_el = ann.find(_q("servo", "System"))
        self.annotation = json.loads(self.ann_el.text) if self.ann_el is not None else None
        self.ann_text = None            # raw text replacing the annotation
        self.ssd_bytes = None           # raw bytes replacing the SSD
        self.deflate = set()            # entries whose deflate data is to be damaged
        self.zip_ops = []
        self.duplicates = []            # annotation entries to write twice
        self.ssd_dropped = False

    def get(self, name):
        for n, d in self.entries:
            if n == name:
                return d
        return None

    def set(self, name, data):
        for e in self.entries:
            if e[0] == name:
                e[1] = data
                return
        self.entries.append([name, data])

    def components(self):
        return list(self.root.iter(_q("ssd", "Component")))

    def connections(self):
        return list(self.root.iter(_q("ssd", "Connection")))

    def feeds(self, root=None) -> tuple[set, dict]:
        """(inputs fed by a connection as 'instance.connector', component -> source)."""
        root = self.root if root is None else root
        names = (self.annotation or {}).get("instances") if isinstance(self.annotation, dict) else None
        names = {k: v for k, v in names.items() if isinstance(v, str)} if isinstance(names, dict) else {}
        fed = set()
        for c in root.iter(_q("ssd", "Connection")):
            e, k = c.get("endElement"), c.get("endConnector")
            if e is not None and k is not None:
                fed.add(f"{names.get(e, e)}.{k}")
        comps = {c.get("name"): c.get("source") for c in root.iter(_q("ssd", "Component"))}
        return fed, {names.get(k, k): v for k, v in comps.items()}

    def to_bytes(self) -> bytes:
        from lxml import etree
        if self.ann_el is not None:
            if self.ann_text is not None:
                self.ann_el.text = self.ann_text
            elif self.annotation is not None:
                self.ann_el.text = to_json(apply_duplicates(self.annotation, self.duplicates)).strip()
        if not self.ssd_dropped:
            self.set(SSD, self.ssd_bytes if self.ssd_bytes is not None else etree.tostring(
                self.root, xml_declaration=True, encoding="UTF-8", pretty_print=True))
        out = io.BytesIO()
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # duplicate names are what some cases want
            with zipfile.ZipFile(out, "w") as zf:
                for name, data in self.entries:
                    method = zipfile.ZIP_DEFLATED if (name in self.deflate or not name.endswith(".fmu")) \
                        else zipfile.ZIP_STORED
                    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                    info.compress_type = method
                    info.external_attr = (0o40755 << 16) | 0x10 if name.endswith("/") else 0o100644 << 16
                    zf.writestr(info, data, compresslevel=1)
        return out.getvalue()


def _ssd_op(ctx: _Ctx, ar: _Archive) -> None:
    rng = ctx.rng
    from lxml import etree
    op = rng.choice(["rename_component", "rename_component", "escape_table", "connector", "delete_connection",
                     "delete_connection", "parameter_value", "parameter_value", "parameter_type", "delete_attribute",
                     "weird_attribute", "duplicate", "delete_element", "component_source", "ssd_text"])
    comps = ar.components()
    if op in ("rename_component", "escape_table"):
        if op == "escape_table":
            tables = [c for c in comps if "Table" in (c.get("source") or "")]
            comp = tables[0] if tables else rng.choice(comps)
            new = ctx.escape_name()
            ar.entries.append(["table_x/", b""])          # the folder the escape walks up from
        else:
            comp = rng.choice(comps)
            new = ctx.weird_name(xml=True)
        old = comp.get("name")
        consistent = op == "escape_table" or rng.random() < 0.7
        comp.set("name", new)
        if consistent:
            for c in ar.connections():
                for attr in ("startElement", "endElement"):
                    if c.get(attr) == old:
                        c.set(attr, new)
            a = ar.annotation
            if isinstance(a, dict):
                for s in a.get("sources", []) or []:
                    if isinstance(s, dict) and s.get("component") == old:
                        s["component"] = new
                if isinstance(a.get("instances"), dict) and old in a["instances"]:
                    a["instances"][new] = a["instances"].pop(old)
        ctx.note(f"component {old!r} renamed to {_short(new, 120)}{' everywhere' if consistent else ' (only there)'}"
                 + (" with a folder table_x/ in the archive" if op == "escape_table" else ""))
    elif op == "connector":
        conns = list(ar.root.iter(_q("ssd", "Connector")))
        c = rng.choice(conns)
        owner = next(c.iterancestors(_q("ssd", "Component"))).get("name")
        what = rng.choice(["delete", "rename", "kind", "type"])
        if what == "delete":
            c.getparent().remove(c)
        elif what == "rename":
            c.set("name", ctx.weird_name(xml=True))
        elif what == "kind":
            c.set("kind", rng.choice(["output", "input", "parameter", "calculatedParameter", "inout"]))
        else:
            for ch in list(c):
                c.remove(ch)
            etree.SubElement(c, _q("ssc", rng.choice(["Integer", "Boolean", "String"])))
        ctx.note(f"connector {owner}.{c.get('name')!r}: {what}")
    elif op == "delete_connection":
        conns = ar.connections()
        c = rng.choice(conns)
        c.getparent().remove(c)
        ctx.note(f"connection {c.get('startElement')}.{c.get('startConnector')} -> "
                 f"{c.get('endElement')}.{c.get('endConnector')} deleted")
    elif op in ("parameter_value", "parameter_type"):
        params = list(ar.root.iter(_q("ssv", "Parameter")))
        if not params:
            ctx.note("no parameter to damage")
            return
        p = rng.choice(params)
        value_el = p[0] if len(p) else None
        if op == "parameter_value" and value_el is not None:
            if rng.random() < 0.15:
                del value_el.attrib["value"]
                ctx.note(f"parameter {p.get('name')!r}: value attribute removed")
            else:
                v = rng.choice(WEIRD_VALUES + [ctx.long_string(100_000)])
                value_el.set("value", v)
                ctx.note(f"parameter {p.get('name')!r} value = {_short(v)}")
        else:
            for ch in list(p):
                p.remove(ch)
            t = rng.choice(["Real", "Integer", "Boolean", "String", "Enumeration", None])
            if t is not None:
                etree.SubElement(p, _q("ssv", t), value=rng.choice(["1.5", "abc", "true", "7", ""]))
            ctx.note(f"parameter {p.get('name')!r} typed {t}")
    elif op == "delete_attribute":
        els = [e for e in ar.root.iter() if isinstance(e.tag, str) and e.attrib]
        e = rng.choice(els)
        a = rng.choice(list(e.attrib))
        del e.attrib[a]
        ctx.note(f"attribute {a} of {etree.QName(e).localname} {e.get('name', '')!r} removed")
    elif op == "weird_attribute":
        targets = [(e, a) for e in ar.root.iter() if isinstance(e.tag, str)
                   for a in e.attrib if a in ("startTime", "stopTime", "baseStepSize", "stepSize", "name",
                                              "startConnector", "endConnector", "version", "type", "kind")]
        e, a = rng.choice(targets)
        v = rng.choice(WEIRD_VALUES + ["1e-300", "-1", "0", "1e300", "INF", "NaN", "1e9"])
        e.set(a, v)
        ctx.note(f"{etree.QName(e).localname}/@{a} = {v!r}")
    elif op == "duplicate":
        kind = rng.choice([("ssd", "Component"), ("ssd", "Connection"), ("ssd", "Connector"), ("ssv", "Parameter")])
        els = list(ar.root.iter(_q(*kind))) or ar.components()
        e = rng.choice(els)
        e.addnext(copy.deepcopy(e))
        ctx.note(f"{etree.QName(e).localname} {e.get('name', e.get('endConnector', ''))!r} duplicated")
    elif op == "delete_element":
        kinds = ["Component", "DefaultExperiment", "Elements", "Connections", "ParameterBindings", "Connectors",
                 "Annotations"]
        k = rng.choice(kinds)
        els = list(ar.root.iter(_q("ssd", k)))
        if not els:
            return
        e = rng.choice(els)
        e.getparent().remove(e)
        ctx.note(f"element {k} {e.get('name', '')!r} deleted")
    elif op == "component_source":
        comp = rng.choice(comps)
        v = rng.choice(["../x.fmu", "/etc/passwd", "resources/missing.fmu", "", "resources", "resources/",
                        SSD, "resources/../resources/DCMotor.fmu", "RESOURCES/DCMotor.fmu", "x\\y.fmu",
                        "C:/x.fmu", "resources/DCMotor.fmu%00x", ctx.escape_name() + ".fmu",
                        "https://example.invalid/x.fmu", "file:///etc/passwd"])
        comp.set("source", v)
        ctx.note(f"component {comp.get('name')!r} source = {_short(v, 100)}")
    else:
        raw = etree.tostring(ar.root, xml_declaration=True, encoding="UTF-8")
        what = rng.choice(["truncate", "flip", "entity", "xxe", "deep", "utf16", "encoding_lie"])
        if what == "truncate":
            raw = raw[:rng.randrange(len(raw))]
        elif what == "flip":
            b = bytearray(raw)
            for _ in range(rng.randint(1, 6)):
                b[rng.randrange(len(b))] ^= rng.randrange(1, 256)
            raw = bytes(b)
        elif what == "entity":
            body = raw.split(b"?>", 1)[1]
            ents = '<!ENTITY a0 "lol">' + "".join(f'<!ENTITY a{i} "{("&a%d;" % (i - 1)) * 10}">' for i in range(1, 7))
            raw = (b"<?xml version='1.0' encoding='UTF-8'?>\n<!DOCTYPE x [" + ents.encode() + b"]>"
                   + body.replace(b'name="plant"', b'name="&a6;"', 1))
        elif what == "xxe":
            body = raw.split(b"?>", 1)[1]
            raw = (b"<?xml version='1.0' encoding='UTF-8'?>\n<!DOCTYPE x [<!ENTITY e SYSTEM \"file:///etc/hostname\">]>"
                   + body.replace(b'name="plant"', b'name="&e;"', 1))
        elif what == "deep":
            depth = rng.choice([300, 5000, 100_000])
            raw = raw.replace(b"</ssd:Elements>", b"<a>" * depth + b"</a>" * depth + b"</ssd:Elements>", 1)
        elif what == "utf16":
            raw = raw.decode().replace("encoding='UTF-8'", "encoding='UTF-16'").encode("utf-16")
        else:
            raw = raw.replace(b"encoding='UTF-8'", b"encoding='UTF-16'")
        ar.ssd_bytes = raw
        ctx.note(f"SystemStructure.ssd text: {what}")


def _annotation_op(ctx: _Ctx, ar: _Archive) -> None:
    rng = ctx.rng
    if ar.ann_el is None or ar.annotation is None:
        ctx.note("no annotation to damage")
        return
    op = rng.choice(["text", "text", "kind", "sources", "instances", "data", "data", "data"])
    if op == "text":
        text = to_json(ar.annotation).strip()
        v = rng.choice(["truncate", "null", "[]", "123", '"x"', "{}", "deep", "nan", "empty", "deep_table"])
        if v == "truncate":
            ar.ann_text = text[:rng.randrange(len(text))]
        elif v == "null":
            ar.ann_text = "null"
        elif v == "deep":
            d = rng.choice([500, 5000, 100_000])
            ar.ann_text = "[" * d + "]" * d
        elif v == "deep_table":
            d = rng.choice([500, 5000, 100_000])
            ar.ann_text = '{"sources": ' + '{"a": ' * d + "1" + "}" * d + "}"
        elif v == "nan":
            ar.ann_text = text.replace('"step": 0.001', '"step": NaN')
        elif v == "empty":
            ar.ann_text = ""
        else:
            ar.ann_text = v
        ctx.note(f"annotation JSON: {v}")
    elif op == "kind":
        srcs = ar.annotation.get("sources") or []
        if not srcs:
            return
        s = rng.choice(srcs)
        s["spec"]["kind"] = rng.choice(["bogus", "multisine", "moves", "Sine", "", 1, None, "table", "step"])
        ctx.note(f"annotation source {s.get('component')!r}: kind = {s['spec']['kind']!r}")
    elif op == "sources":
        a = ar.annotation
        v = rng.choice(["null", "dict", "ints", "missing component", "no spec", "no kind", "targets", "string"])
        if v == "null":
            a["sources"] = None
        elif v == "dict":
            a["sources"] = {"a": 1}
        elif v == "ints":
            a["sources"] = [1, 2]
        elif v == "string":
            a["sources"] = "source1_sine"
        elif a.get("sources"):
            s = rng.choice(a["sources"])
            if v == "missing component":
                s["component"] = rng.choice(["nope", "", None, 1, "plant"])
            elif v == "no spec":
                s.pop("spec", None)
            elif v == "no kind":
                s["spec"].pop("kind", None)
            else:
                s["targets"] = rng.choice([None, [], "x", {"plant.u": 9}])
        ctx.note(f"annotation sources: {v}")
    elif op == "instances":
        a = ar.annotation
        a["instances"] = rng.choice([None, [], "plant", {"plant": 1}, {"plant": "controller"}, {"nope": "x"},
                                     {"plant": "../x"}, {"plant": ctx.escape_name()}, {"plant": ""},
                                     {"plant": "a/b"}, {"controller": "plant", "plant": "controller"}])
        ctx.note(f"annotation instances = {_short(a['instances'], 100)}")
    else:
        sub = _Ctx(rng, ctx.case, ctx.root, ctx.corpus)
        n = len(ctx.case.mutations)
        mutate_data(sub, ar.annotation, "json", weights={"device": 0, "delete_connection": 0,
                                                         "swap_connection": 0})
        ar.duplicates += sub.duplicates
        notes = ctx.case.mutations[n:]
        del ctx.case.mutations[n:]
        ctx.note("annotation: " + "; ".join(notes))


def _ssv_op(ctx: _Ctx, ar: _Archive) -> None:
    rng = ctx.rng
    ssvs = [n for n, _ in ar.entries if n.endswith(".ssv")]
    bindings = [pb for pb in ar.root.iter(_q("ssd", "ParameterBinding")) if pb.get("source")]
    if not ssvs or not bindings:
        _ssd_op(ctx, ar)
        return
    op = rng.choice(["truncate", "not_xml", "wrong_root", "source", "value", "drop", "deep"])
    name = rng.choice(ssvs)
    data = ar.get(name)
    if op == "truncate":
        ar.set(name, data[:rng.randrange(len(data))])
    elif op == "not_xml":
        ar.set(name, rng.choice([b"", b"not xml", b"\xff\xfe\0<", b"<a>" * 10]))
    elif op == "wrong_root":
        ar.set(name, b"<?xml version='1.0'?><ssd:SystemStructureDescription xmlns:ssd='" + NS["ssd"].encode()
               + b"' version='1.0' name='x'/>")
    elif op == "source":
        pb = rng.choice(bindings)
        v = rng.choice(["../x.ssv", "/etc/passwd", "missing.ssv", "", "resources", "resources/",
                        ctx.escape_name() + ".ssv", "SystemStructure.ssd", "resources/DCMotor.fmu", "x\\y.ssv",
                        "file:///etc/passwd"])
        pb.set("source", v)
        name = f"binding source {v!r}"
    elif op == "value":
        text = data.decode()
        v = rng.choice(WEIRD_VALUES)
        text = re.sub(r'value="[^"]*"', f'value="{v}"', text, count=1)
        ar.set(name, text.encode())
        name = f"{name}: first value = {v!r}"
    elif op == "drop":
        ar.entries = [e for e in ar.entries if e[0] != name]
    else:
        d = rng.choice([300, 5000])
        ar.set(name, data.replace(b"</ssv:Parameters>", b"<a>" * d + b"</a>" * d + b"</ssv:Parameters>", 1))
    ctx.note(f"SSV {op}: {name}")


def _zip_op(ctx: _Ctx, ar: _Archive) -> None:
    rng = ctx.rng
    op = rng.choice(["deflate", "deflate", "truncate", "flip", "drop", "duplicate", "add", "fmu", "size_lie",
                     "method", "dir_fmu"])
    fmus = [n for n, _ in ar.entries if n.endswith(".fmu")]
    if op == "deflate":
        name = rng.choice(fmus + [SSD])
        ar.deflate.add(name)
        ar.zip_ops.append(("deflate", name))
        ctx.note(f"deflate data of {name} corrupted")
    elif op == "truncate":
        ar.zip_ops.append(("truncate", rng.random()))
        ctx.note("archive truncated")
    elif op == "flip":
        ar.zip_ops.append(("flip", rng.randint(1, 16)))
        ctx.note("random bytes of the archive flipped")
    elif op == "drop":
        name = rng.choice([n for n, _ in ar.entries])
        ar.entries = [e for e in ar.entries if e[0] != name]
        ar.ssd_dropped = ar.ssd_dropped or name == SSD
        ctx.note(f"entry {name} removed")
    elif op == "duplicate":
        name = rng.choice([n for n, _ in ar.entries])
        ar.zip_ops.append(("duplicate", name))
        ctx.note(f"entry {name} twice in the archive")
    elif op == "add":
        name = rng.choice(["resources/../../x", "/abs/x", "resources/x\\..\\y", "a" * 300, "resources/\u2028x",
                           "resources/" + "d/" * 200 + "x", "table_x/", "resources/evil.fmu", ".hidden",
                           "resources/nul\0x"])
        ar.entries.append([name, b"x"])
        ctx.note(f"entry {name[:60]!r} added")
    elif op == "fmu":
        name = rng.choice(fmus)
        data = ar.get(name)
        v = rng.choice(["truncated", "garbage", "empty", "no_md", "bad_md"])
        if v == "truncated":
            ar.set(name, data[:rng.randrange(len(data))])
        elif v == "garbage":
            ar.set(name, b"PK\x03\x04" + bytes(rng.randrange(256) for _ in range(200)))
        elif v == "empty":
            ar.set(name, b"")
        else:
            zin = zipfile.ZipFile(io.BytesIO(data))
            out = io.BytesIO()
            with zipfile.ZipFile(out, "w") as zout:
                for i in zin.infolist():
                    d = zin.read(i.filename)
                    if i.filename == "modelDescription.xml":
                        if v == "no_md":
                            continue
                        d = d[:len(d) // 2]
                    zout.writestr(i, d)
            ar.set(name, out.getvalue())
        ctx.note(f"inner FMU {name}: {v}")
    elif op == "size_lie":
        ar.zip_ops.append(("size_lie", rng.choice(fmus)))
        ctx.note("an entry declares 4 GiB uncompressed")
    elif op == "method":
        ar.zip_ops.append(("method", rng.choice([n for n, _ in ar.entries])))
        ctx.note("an entry's compression method set to 99")
    else:
        name = rng.choice(fmus)
        ar.entries = [e for e in ar.entries if e[0] != name] + [[name + "/", b""]]
        ctx.note(f"{name} is a folder entry")


def _apply_zip_ops(ctx: _Ctx, ar: _Archive, data: bytes) -> bytes:
    rng = ctx.rng
    for op, arg in ar.zip_ops:
        with _guard(ctx, op):
            data = _zip_bytes_op(rng, op, arg, data)
    return data


def _zip_bytes_op(rng, op, arg, data: bytes) -> bytes:
    if True:
        if op == "deflate":
            data = _damage_entry_data(rng, data, arg)
        elif op == "truncate":
            data = data[:max(1, int(len(data) * arg))]
        elif op == "flip":
            b = bytearray(data)
            for _ in range(arg):
                b[rng.randrange(len(b))] ^= rng.randrange(1, 256)
            data = bytes(b)
        elif op == "duplicate":
            zf = zipfile.ZipFile(io.BytesIO(data))
            out = io.BytesIO(data)
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with zipfile.ZipFile(out, "a") as za:
                    za.writestr(arg, zf.read(arg) if arg in zf.namelist() else b"x")
            data = out.getvalue()
        elif op in ("size_lie", "method"):
            data = _patch_headers(data, arg, op)
    return data


class _guard:
    """A mutation that does not apply to what earlier mutations left (a list where a table
    was, an archive no longer a zip) is skipped, and the skip is noted."""
    SKIPPED = (KeyError, IndexError, TypeError, ValueError, AttributeError, zipfile.BadZipFile, struct.error)

    def __init__(self, ctx, what):
        self.ctx, self.what = ctx, what

    def __enter__(self):
        return self

    def __exit__(self, et, e, tb):
        if et is not None and issubclass(et, self.SKIPPED):
            self.ctx.note(f"({self.what.strip('_')} skipped: {et.__name__} on what earlier mutations left)")
            return True
        return False


def _entry_span(data: bytes, name: str):
    zf = zipfile.ZipFile(io.BytesIO(data))
    info = zf.getinfo(name)
    off = info.header_offset
    n, m = struct.unpack("<HH", data[off + 26:off + 30])
    start = off + 30 + n + m
    return info, start, start + info.compress_size


def _damage_entry_data(rng, data: bytes, name: str) -> bytes:
    try:
        info, a, b = _entry_span(data, name)
    except (KeyError, zipfile.BadZipFile, struct.error):
        return data
    buf = bytearray(data)
    if b - a > 16:
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(a + (b - a) // 4, b)
            buf[i] ^= rng.randrange(1, 256)
    return bytes(buf)


def _patch_headers(data: bytes, name: str, op: str) -> bytes:
    buf = bytearray(data)
    enc = name.encode()
    pos = 0
    while True:
        i = buf.find(b"PK\x01\x02", pos)
        if i < 0:
            break
        n = struct.unpack("<H", buf[i + 28:i + 30])[0]
        if bytes(buf[i + 46:i + 46 + n]) == enc:
            if op == "size_lie":
                buf[i + 24:i + 28] = struct.pack("<I", 0xFFFFFFF0)
            else:
                buf[i + 10:i + 12] = struct.pack("<H", 99)
                local = struct.unpack("<I", buf[i + 42:i + 46])[0]
                buf[local + 8:local + 10] = struct.pack("<H", 99)
        pos = i + 4
    return bytes(buf)


def _ssp_case(ctx: _Ctx, seed) -> None:
    rng = ctx.rng
    ar = _Archive(seed.data)
    before = ar.feeds()
    n = rng.choices([1, 2, 3], weights=[6, 3, 1])[0]
    for _ in range(n):
        r = rng.random()
        op = (_ssd_op if r < 0.45 else _annotation_op if r < 0.7 else
              _ssv_op if r < 0.8 and seed.name.startswith("paper_ssv") else _zip_op)
        with _guard(ctx, op.__name__):
            op(ctx, ar)
    data = ar.to_bytes()
    data = _apply_zip_ops(ctx, ar, data)
    ctx.case.files[seed.target] = data
    # inputs a deleted connection left unfed: the SSD as written must still parse
    if ar.ssd_bytes is None and not ar.zip_ops and not ar.ssd_dropped:
        fed1, comps1 = ar.feeds()
        fed0, comps0 = before
        ctx.case.unfed = sorted(r for r in fed0 - fed1 if r.split(".", 1)[0] in comps1
                                and comps1[r.split(".", 1)[0]] == comps0.get(r.split(".", 1)[0]))


# ----------------------------------------------------------------------------- cases
def make_case(corpus: Corpus, fmt: str, seed: int, root: str, base: str | None = None) -> Case:
    """The damaged input of case (fmt, seed); path escapes aim at ``root`` (the watched root)."""
    rng = random.Random(f"{fmt}/{seed}")
    seeds = corpus.seeds[fmt]
    chosen = corpus.seed(base) if base else rng.choice(seeds)
    case = Case(fmt=fmt, seed=seed, base=chosen.name, system=chosen.system, files=dict(chosen.files),
                marker=f"ESCAPED_{fmt}_{seed}")
    ctx = _Ctx(rng, case, str(root), corpus)
    if fmt in ("toml", "json"):
        _system_case(ctx, chosen, fmt)
    elif fmt == "ssp":
        _ssp_case(ctx, chosen)
    elif fmt == "csv":
        _csv_case(ctx, chosen)
    else:
        raise ValueError(f"unknown format {fmt!r}")
    return case
