"""Parameter metadata: the one source of truth for every FMU parameter.

Each :class:`Parameter` holds a name, unit, default, allowed range, description and
source. The FMU wrappers register their FMI variables from these tables, the range
checks the FMUs run at initialisation come from them, and the documentation is
generated from them, so a parameter is defined in exactly one place.

A range is given by ``low``/``high`` bounds, each inclusive or exclusive; ``None``
means unbounded. ``Parameter.check(value)`` returns ``None`` for an allowed value and
otherwise a one-line message naming the parameter and its allowed range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Optional


@dataclass(frozen=True)
class Parameter:
    """Metadata of one real-valued parameter.

    Attributes:
        name: FMI variable name.
        unit: unit symbol as written in the modelDescription ("" for dimensionless).
        default: default (start) value.
        description: one-line description.
        low, high: range bounds, ``None`` for unbounded.
        low_inclusive, high_inclusive: whether the bound itself is allowed.
        source: where the default comes from (e.g. "paper", "chosen").
        integer: whether only whole numbers are allowed (a count, a switch, a seed; FMI
            Real so that any master can set it like the others).
    """

    name: str
    unit: str
    default: float
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    low_inclusive: bool = True
    high_inclusive: bool = True
    source: str = "chosen"
    integer: bool = False

    def range_text(self) -> str:
        """The allowed range in words, e.g. ``R > 0`` or ``0 <= z0 <= 1``."""
        lo = None if self.low is None else (f"{self.low:g}", "<=" if self.low_inclusive else "<")
        hi = None if self.high is None else (f"{self.high:g}", "<=" if self.high_inclusive else "<")
        if lo and hi:
            return f"{lo[0]} {lo[1]} {self.name} {hi[1]} {hi[0]}"
        if lo:
            return f"{self.name} {'>=' if self.low_inclusive else '>'} {lo[0]}"
        if hi:
            return f"{self.name} {hi[1]} {hi[0]}"
        return f"{self.name} finite"

    def check(self, value: float) -> Optional[str]:
        """Return ``None`` if ``value`` is allowed, else a one-line message."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            return f"parameter {self.name} = {value!r} is not a number; allowed range: {self.range_text()}"
        ok = math.isfinite(v)
        if ok and self.low is not None:
            ok = v >= self.low if self.low_inclusive else v > self.low
        if ok and self.high is not None:
            ok = v <= self.high if self.high_inclusive else v < self.high
        if not ok:
            return (f"parameter {self.name} = {v:g} {self.unit}".rstrip()
                    + f" is out of range; allowed range: {self.range_text()}")
        if self.integer and v != round(v):
            return f"parameter {self.name} = {v:g} is not an integer"
        return None

    @property
    def xml_min(self) -> Optional[float]:
        """Bound to write as the FMI ``min`` attribute. FMI bounds are inclusive: for an
        exclusive bound (``R > 0``) this is its closure, so a master can refuse values
        beyond it before anything runs; the FMU itself also refuses the bound value."""
        return self.low

    @property
    def xml_max(self) -> Optional[float]:
        """Bound to write as the FMI ``max`` attribute (the closure, as :attr:`xml_min`)."""
        return self.high


def positive(name, unit, default, description, source="chosen") -> Parameter:
    """A parameter that must be strictly positive."""
    return Parameter(name, unit, default, description, low=0.0, low_inclusive=False, source=source)


def nonnegative(name, unit, default, description, source="chosen") -> Parameter:
    """A parameter that must be zero or positive."""
    return Parameter(name, unit, default, description, low=0.0, source=source)


def finite(name, unit, default, description, source="chosen") -> Parameter:
    """A parameter that may take any finite value."""
    return Parameter(name, unit, default, description, source=source)


def defaults(table: Iterable[Parameter]) -> dict:
    """Map of name -> default value for a parameter table."""
    return {p.name: p.default for p in table}


def validate(table: Iterable[Parameter], values: Mapping[str, float]) -> list:
    """Check ``values`` against ``table``; return the list of messages (empty if all ok)."""
    problems = []
    for p in table:
        if p.name in values:
            msg = p.check(values[p.name])
            if msg:
                problems.append(msg)
    return problems
