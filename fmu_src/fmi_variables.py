"""The variable table of an FMI face: its rows (`Var`), the unit table (`Unit`, UNITS)
and the FMI 2.0 rules a table must follow (`check_table`). No FMI calls here: the face
(fmi_face.py) registers the rows, the build (fmi_build.py) writes them into the
modelDescription.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional


@dataclass(frozen=True)
class Var:
    """One row of a slave's interface table.

    type: 'Real' | 'Integer' | 'Boolean'; causality: parameter | input | output | local;
    variability: constant | fixed | tunable | discrete | continuous; initial: exact |
    approx | calculated | None (None only where FMI 2 forbids it: inputs).
    size: None for a scalar; n for an array, registered as name[1]..name[n].
    unit: required for Real (a key of the unit table); Integer/Boolean have none in FMI 2.
    """
    name: str
    type: str
    causality: str
    variability: str
    description: str
    unit: Optional[str] = None
    start: Any = None
    min: Any = None
    max: Any = None
    initial: Optional[str] = None
    display_unit: Optional[str] = None
    size: Optional[int] = None

    def expand(self) -> list["Var"]:
        """Scalar rows: the row itself, or name[i] for i = 1..size."""
        if self.size is None:
            return [self]
        return [Var(f"{self.name}[{i}]", self.type, self.causality, self.variability,
                    f"{self.description} (i = {i})", self.unit, self.start, self.min,
                    self.max, self.initial, self.display_unit, None)
                for i in range(1, self.size + 1)]


@dataclass(frozen=True)
class Unit:
    """A unit: SI base-unit exponents (None: no BaseUnit, e.g. non-integer exponents) and
    display units as (name, factor, offset) with display = factor * value + offset."""
    base: Optional[dict]
    display: tuple = ()


_DEG = 180.0 / math.pi
UNITS = {
    "1": Unit({}),
    "s": Unit({"s": 1}, (("ms", 1e3, 0.0),)),
    "m": Unit({"m": 1}, (("mm", 1e3, 0.0), ("um", 1e6, 0.0))),
    "m/s": Unit({"m": 1, "s": -1}, (("mm/s", 1e3, 0.0),)),
    "rad": Unit({"rad": 1}, (("deg", _DEG, 0.0),)),
    "1/rad": Unit({"rad": -1}, (("1/deg", 1.0 / _DEG, 0.0),)),
    "rad/s": Unit({"rad": 1, "s": -1}, (("rpm", 30.0 / math.pi, 0.0),)),
    "N": Unit({"kg": 1, "m": 1, "s": -2}, (("mN", 1e3, 0.0),)),
    "N/m": Unit({"kg": 1, "s": -2}, (("N/mm", 1e-3, 0.0),)),
    "N/m1.5": Unit(None, (("N/mm1.5", 1e-3 ** 1.5, 0.0),)),  # exponent 1.5: no FMI 2 BaseUnit
    "N.m": Unit({"kg": 1, "m": 2, "s": -2}, (("N.mm", 1e3, 0.0),)),
    "N.m/rad": Unit({"kg": 1, "m": 2, "s": -2, "rad": -1}, (("N.mm/rad", 1e3, 0.0),)),
    "N.m.s/rad": Unit({"kg": 1, "m": 2, "s": -1, "rad": -1}),
    "N.m2": Unit({"kg": 1, "m": 3, "s": -2}),                 # bending stiffness EI
    "kg": Unit({"kg": 1}),
    "kg/m3": Unit({"kg": 1, "m": -3}),
    "kg.m2": Unit({"kg": 1, "m": 2}),
    "V": Unit({"kg": 1, "m": 2, "s": -3, "A": -1}),
    "A": Unit({"A": 1}),
    "Ohm": Unit({"kg": 1, "m": 2, "s": -3, "A": -2}),
    "H": Unit({"kg": 1, "m": 2, "s": -2, "A": -2}),
    "W": Unit({"kg": 1, "m": 2, "s": -3}),
    "N.m/A": Unit({"kg": 1, "m": 2, "s": -2, "A": -1}),
    "V.s/rad": Unit({"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}),
}

# FMI 2 (Table in 2.2.7): which `initial` each causality/variability admits.
_INITIAL_ALLOWED = {
    ("parameter", "fixed"): {"exact"}, ("parameter", "tunable"): {"exact"},
    ("input", "discrete"): {None}, ("input", "continuous"): {None},
    ("output", "constant"): {"exact"},
    ("output", "discrete"): {"approx", "calculated"},
    ("output", "continuous"): {"approx", "calculated"},
    ("local", "constant"): {"exact"},
    ("local", "fixed"): {"calculated", "approx"}, ("local", "tunable"): {"calculated", "approx"},
    ("local", "discrete"): {"exact", "approx", "calculated"},
    ("local", "continuous"): {"exact", "approx", "calculated"},
    ("calculatedParameter", "fixed"): {"calculated", "approx"},
    ("calculatedParameter", "tunable"): {"calculated", "approx"},
}


def check_table(table: list[Var], units: dict) -> None:
    """Raise ValueError for a table row that breaks FMI 2 or the team rules."""
    seen = set()
    for v in table:
        if v.name in seen:
            raise ValueError(f"{v.name}: duplicate name")
        seen.add(v.name)
        if not v.description:
            raise ValueError(f"{v.name}: needs a description")
        if v.type not in ("Real", "Integer", "Boolean"):
            raise ValueError(f"{v.name}: type {v.type!r} not supported")
        if v.type == "Real":
            if v.unit not in units:
                raise ValueError(f"{v.name}: Real needs a unit of the unit table, got {v.unit!r}")
            if v.display_unit and v.display_unit not in [d[0] for d in units[v.unit].display]:
                raise ValueError(f"{v.name}: display unit {v.display_unit!r} not in {v.unit!r}")
        elif v.unit is not None:
            raise ValueError(f"{v.name}: FMI 2 {v.type} has no unit")
        if v.type != "Real" and v.variability == "continuous":
            raise ValueError(f"{v.name}: {v.type} cannot be continuous (use discrete)")
        if v.initial not in _INITIAL_ALLOWED.get((v.causality, v.variability), ()):
            raise ValueError(f"{v.name}: initial={v.initial!r} not allowed for "
                             f"{v.causality}/{v.variability}")
        needs_start = v.initial in ("exact", "approx") or v.causality in ("input", "parameter")
        if needs_start and v.start is None:
            raise ValueError(f"{v.name}: needs a start value")
        if v.start is not None and not needs_start:
            raise ValueError(f"{v.name}: must not have a start value")
        if v.min is not None and v.max is not None and v.min > v.max:
            raise ValueError(f"{v.name}: min > max")
