"""Grouping violations by cause and writing them out (the CI test's failure text, the
campaign's markdown report).

A cause is (violation kind, where it was raised, the message with names, paths and numbers
blanked): the same bug met by many damaged inputs is one group, with its first cases as
reproductions.
"""
from __future__ import annotations

from collections import Counter, OrderedDict

from .runner import RESULTS, VIOLATION_KINDS, normalize


def _where(v) -> str:
    """file:function of a violation (the line number left out: the code moves under edits)."""
    return ":".join(v.where.split(":")[:2]) if v.where else ""


def group(outcomes) -> "OrderedDict[tuple, list]":
    """(kind, where, normalized message) -> [(outcome, violation)], the largest group first."""
    groups: dict = {}
    for o in outcomes:
        for v in o.violations:
            key = (v.kind, _where(v), normalize(v.detail))
            items = groups.setdefault(key, [])
            if not any(other is o for other, _ in items):     # a case once per cause
                items.append((o, v))
    return OrderedDict(sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0])))


def label(o) -> str:
    if o.case is not None:
        return f"{o.case.id} (seed {o.case.seed} of {o.case.fmt}, from {o.case.base})"
    return o.api


def reproduction(o) -> str:
    if o.case is not None:
        return "; ".join(o.case.mutations)
    return o.api


def text_report(outcomes, limit: int = 3) -> str:
    """The grouped violations as plain text (an assertion message)."""
    bad = [o for o in outcomes if o.violations]
    lines = [f"{len(bad)} case(s) with violations, {len(group(bad))} cause(s):"]
    for (kind, where, pattern), items in group(bad).items():
        lines.append(f"* {kind}{f' at {where}' if where else ''} ({len(items)} case(s)): {pattern}")
        for o, v in items[:limit]:
            lines.append(f"    - {label(o)} [{o.stage}]: {reproduction(o)[:300]}")
            lines.append(f"      {v.detail[:300]}")
    return "\n".join(lines)


def counts(outcomes) -> dict:
    """result -> number of cases, and violation kind -> number of cases."""
    c = Counter()
    for o in outcomes:
        c["cases"] += 1
        c[o.result if o.result in RESULTS else "other"] += 1
        kinds = {v.kind for v in o.violations}
        if kinds:
            c["violations"] += 1
        for k in kinds:
            c[k] += 1
        if o.notes:
            c["long refusal"] += 1
    return c


def markdown(outcomes_by_format: dict, header: str, limit: int = 3) -> str:
    """The campaign report: counts per format, then the violations grouped by cause."""
    out = [header, ""]
    cols = ["cases", "accepted and ran", "refused (exit 2)", "run failed (exit 1)", "cases with violations",
            *VIOLATION_KINDS]
    out.append("| format | " + " | ".join(cols) + " |")
    out.append("|---|" + "---:|" * len(cols))
    total = Counter()
    for fmt, outcomes in outcomes_by_format.items():
        c = counts(outcomes)
        total.update(c)
        row = [c["cases"], c["ran"] + c["accepted"], c["refused"], c["run failed"], c["violations"],
               *(c[k] for k in VIOLATION_KINDS)]
        out.append(f"| {fmt} | " + " | ".join(str(x) for x in row) + " |")
    row = [total["cases"], total["ran"] + total["accepted"], total["refused"], total["run failed"],
           total["violations"], *(total[k] for k in VIOLATION_KINDS)]
    out.append("| **all** | " + " | ".join(f"**{x}**" for x in row) + " |")
    out.append("")
    out.append("*accepted and ran*: the command ran the case (exit 0), or an input refused by nothing was "
               "accepted in-process (prepare, a call of the API that returned); *refused*: a one-line "
               "ConfigError before anything ran; *run failed*: a documented run failure (SimulationError, "
               "BuildError, exit 1). A case counts once per kind of violation it shows.")
    if total["long refusal"]:
        out.append(f"\nNote (not a violation): {total['long refusal']} refusal(s) of one line longer than 2000 "
                   "characters (the hostile value quoted whole), by where they were raised:")
        out.append("")
        where = Counter()
        for outcomes in outcomes_by_format.values():
            for o in outcomes:
                for n in o.notes:
                    at = n.split(" at ", 1)[1].split(":")[:2] if " at " in n else ["?"]
                    where[":".join(at)] += 1
        for w, k in where.most_common():
            out.append(f"* `{w}`: {k}")
    out.append("")
    bad = [o for outcomes in outcomes_by_format.values() for o in outcomes if o.violations]
    groups = group(bad)
    out.append(f"## Violations by cause ({len(groups)})")
    out.append("")
    if not groups:
        out.append("None.")
    for n, ((kind, where, pattern), items) in enumerate(groups.items(), start=1):
        formats = Counter(o.case.fmt if o.case else "api" for o, _ in items)
        out.append(f"### {n}. {kind}{f' at `{where}`' if where else ''}: {len(items)} case(s) "
                   f"({', '.join(f'{f} {k}' for f, k in formats.items())})")
        out.append("")
        out.append(f"Message pattern: `{pattern.replace('`', chr(39))}`")
        out.append("")
        for o, v in items[:limit]:
            out.append(f"* `{label(o)}` [{o.stage}]: {_md(reproduction(o), 400)}")
            out.append(f"  -> {_md(v.detail, 400)}")
        out.append("")
    return "\n".join(out) + "\n"


def _md(text: str, n: int) -> str:
    t = " ".join(str(text).split())
    t = t if len(t) <= n else t[:n] + "..."
    return t.replace("|", "\\|").replace("<", "&lt;")
