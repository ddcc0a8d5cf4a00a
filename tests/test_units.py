"""The FMUs' unit table (fmu_sources/servo/units.py) against the SI definitions, in-process.

Every unit symbol of the table is parsed here (products with '.', one '/', parentheses,
integer exponents) over the SI definitions of its atoms (N = kg m s^-2, V = W/A, ...), and
the exponents must equal the table's; every unit an FMU declares must be in the table.
"""
from __future__ import annotations

import re
from collections import Counter

import pytest

from fmu_sources.servo import units

#: atoms as exponents of the FMI base units kg, m, s, A, rad
ATOMS = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},                     # newton: kg m / s^2
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},            # volt: watt per ampere
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},          # ohm: volt per ampere
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},            # henry: ohm second
    "Hz": {"s": -1},
}


def _product(text: str) -> Counter:
    total = Counter()
    text = text.strip("()")
    if text in ("", "1"):
        return total
    for factor in text.split("."):
        m = re.fullmatch(r"([A-Za-z]+)(\d*)", factor)
        assert m and m.group(1) in ATOMS, f"cannot read {factor!r}"
        power = int(m.group(2) or 1)
        for base, e in ATOMS[m.group(1)].items():
            total[base] += power * e
    return total


def si_exponents(symbol: str) -> dict:
    num, _, den = symbol.partition("/")
    total = _product(num)
    total.subtract(_product(den))
    return {k: v for k, v in total.items() if v}


def test_every_unit_has_its_si_exponents():
    assert len(units.BASE_UNITS) == 28
    for symbol, exponents in units.BASE_UNITS.items():
        assert exponents == si_exponents(symbol), symbol
        assert all(v != 0 for v in exponents.values()), symbol


def test_parser_of_this_test_by_hand():
    assert si_exponents("N.m.s/rad") == {"kg": 1, "m": 2, "s": -1, "rad": -1}
    assert si_exponents("rad/(V.s2)") == {"rad": 1, "kg": -1, "m": -2, "s": 1, "A": 1}
    assert si_exponents("1") == si_exponents("") == {}


@pytest.mark.parametrize("symbol, attributes", [
    ("", {}), ("1", {}), ("s", {"s": "1"}), ("1/s2", {"s": "-2"}), ("rad.s", {"rad": "1", "s": "1"}),
    ("V", {"kg": "1", "m": "2", "s": "-3", "A": "-1"}),
    ("V.s/rad", {"kg": "1", "m": "2", "s": "-2", "A": "-1", "rad": "-1"}),
])
def test_base_unit_attributes_are_strings(symbol, attributes):
    assert units.base_unit_attributes(symbol) == attributes


def test_unknown_unit_is_a_key_error():
    with pytest.raises(KeyError) as exc:
        units.base_unit_attributes("rad/sec")
    assert exc.value.args == ("rad/sec",)


def test_every_unit_an_fmu_declares_is_in_the_table():
    from fmu_sources import AFSMC, PID, SMC, ConstantSignal, DCMotor, RampSignal, Sensor, SineSignal, StepSignal, \
        TableSignal
    used = set()
    for module in (AFSMC, PID, SMC, ConstantSignal, DCMotor, RampSignal, Sensor, SineSignal, StepSignal,
                   TableSignal):
        cls = getattr(module, module.__name__.rsplit(".", 1)[1])
        used |= {p.unit for p in (*cls.PARAMETERS, *cls.INPUTS, *cls.OUTPUTS)}
    assert used <= set(units.BASE_UNITS), used - set(units.BASE_UNITS)
    assert len(used) > 10
