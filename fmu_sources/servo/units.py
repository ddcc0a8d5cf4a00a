"""Units used by the FMUs, with their SI base-unit exponents for ``UnitDefinitions``.

FMI 2.0 (section 2.2.2) lets each unit carry a ``BaseUnit`` with exponents of
kg, m, s, A, K, mol, cd and rad, so that importing tools can check and convert units.
"""
from __future__ import annotations

#: unit symbol -> exponents of (kg, m, s, A, rad); omitted exponents are 0.
BASE_UNITS = {
    "": {},
    "1": {},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "rad.s": {"rad": 1, "s": 1},
    "A": {"A": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "rad/(V.s2)": {"rad": 1, "s": 1, "kg": -1, "m": -2, "A": 1},
    "1/(kg.m2)": {"kg": -1, "m": -2},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "V/rad": {"kg": 1, "m": 2, "s": -3, "A": -1, "rad": -1},
    "V/(rad.s)": {"kg": 1, "m": 2, "s": -4, "A": -1, "rad": -1},
    "s/rad": {"s": 1, "rad": -1},
    "rad2/s3": {"rad": 2, "s": -3},
    "Hz": {"s": -1},
    "1/s2": {"s": -2},
    "s2": {"s": 2},
}


def base_unit_attributes(unit: str) -> dict:
    """Attributes of the FMI ``BaseUnit`` element for ``unit`` (empty if dimensionless).

    Raises KeyError for a unit this table does not know, so that a typo in a unit
    name fails the build instead of producing an undefined unit.
    """
    return {k: str(v) for k, v in BASE_UNITS[unit].items()}
