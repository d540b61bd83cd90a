"""The TOML schema of a scene's plain sections, and the checks that read raw values against it.

:data:`SCHEMA` gives every key of [lattice], [material], [optimization], [physics] and
[output] its kind, default and validity test; :func:`coerce` turns a raw TOML value into
that kind and :class:`ParseContext` words the error, naming the override that set the key.
The scene format itself is described in :mod:`deto_newton.scene`.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import SceneError, show_key, show_value
from .potentials import POTENTIALS
from .thermo import QUANTITIES as THERMO_QUANTITIES

_REQUIRED = object()


# --- schema of the plain sections ---------------------------------------------------------

@dataclass(frozen=True)
class _Key:
    kind: str  # "int", "float", "bool", "str", "grounding"
    default: Any = _REQUIRED
    valid: Callable[[Any], bool] = lambda value: True
    reason: str = ""  # what is wrong when `valid` fails, e.g. "must be > 0"


def _positive(reason_unit: str = "") -> dict:
    return {"valid": lambda v: v > 0, "reason": f"must be > 0{reason_unit}"}


SCHEMA: dict[str, dict[str, _Key]] = {
    "lattice": {
        "nelx": _Key("int", valid=lambda v: v >= 2, reason="must be an integer >= 2 (particles on even rows)"),
        "nely": _Key("int", valid=lambda v: v >= 1, reason="must be an integer >= 1 (rows)"),
        "diameter_mm": _Key("float", 1.0, **_positive(" (mm)")),
    },
    "material": {
        "potential": _Key("str", valid=lambda v: v in POTENTIALS, reason=f"is unknown; allowed: {', '.join(POTENTIALS)}"),
        "k0": _Key("float", 100.0, **_positive(" (kN/mm)")),
        "a": _Key("float", 400.0, **_positive(" (1/mm)")),
    },
    "optimization": {
        "f": _Key("float"),  # checked against chi_min below
        "p": _Key("float", 2.0, **_positive()),
        "chi_min": _Key("float", 1e-3, valid=lambda v: 0 < v < 1, reason="is outside (0, 1)"),
        "move": _Key("float", 0.1, valid=lambda v: 0 < v <= 1, reason="is outside (0, 1]"),
        "tol": _Key("float", 0.004, **_positive()),
        "max_steps": _Key("int", 200, valid=lambda v: v >= 1, reason="must be an integer >= 1"),
        "r_min": _Key("float", 1.1, **_positive(" (mm)")),
        "beta": _Key("float", 1.0, valid=lambda v: v >= 0, reason="must be >= 0"),
        "alpha": _Key("float", 0.5, **_positive()),
        "filter": _Key("bool", True),
        "warm_path": _Key("bool", True),
        "adapt_move": _Key("bool", True),
        "average_sensitivities": _Key("bool", True),
        "stagnation_window": _Key("int", 10, valid=lambda v: v >= 0, reason="must be an integer >= 0"),
        "objective_tol": _Key("float", 1e-3, valid=lambda v: 0 <= v < 1, reason="is outside [0, 1)"),
        "initial_chi": _Key("float", None),  # checked against chi_min below
    },
    "physics": {
        "geometric_nonlinearity": _Key("bool", True),
        "grounding": _Key("grounding", False),
        "mass_mg": _Key("float", 1.0, **_positive(" (mg)")),
    },
    "output": {
        "thermo": _Key("thermo", ()),  # particle ids checked against the lattice in _build
    },
}


# --- reading raw values -------------------------------------------------------------------

class ParseContext:
    """Where the values came from, so an error can name the override that set a key."""

    def __init__(self, origins: Mapping[str, str]):
        self.origins = origins

    def error(self, key: str, value, reason: str) -> SceneError:
        via = f" (set by override {self.origins[key]})" if key in self.origins else ""
        return SceneError(key, value, reason, message=f"{show_key(key)} = {show_value(value)}{via} {reason}")

    def unknown_option(self, key: str, value, allowed, closest: str | None) -> SceneError:
        """An unknown key of a [solver.NAME] table, with the closest valid name."""
        via = f" (set by override {self.origins[key]})" if key in self.origins else ""
        hint = f"; did you mean {closest!r}?" if closest else ""
        section, _, name = key.rpartition(".")
        return SceneError(key, value, "is an unknown key", message=(
            f"{show_key(key)}{via}: unknown key {name!r} in [{section}]{hint} (allowed: {', '.join(allowed)})"))

    def unknown(self, key: str, value, allowed) -> SceneError:
        via = f" (set by override {self.origins[key]})" if key in self.origins else ""
        return SceneError(key, value, "is an unknown key", message=(
            f"{show_key(key)}{via}: unknown key; allowed: {', '.join(allowed)}"))


def coerce(ctx: ParseContext, key: str, value, kind: str):
    if kind == "int":
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ctx.error(key, value, "is not an integer")
        return int(value)
    if kind == "float":
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ctx.error(key, value, "is not a number")
        if not math.isfinite(float(value)):
            raise ctx.error(key, value, "is not a finite number")
        return float(value)
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ctx.error(key, value, "is not true or false")
        return bool(value)
    if kind == "str":
        if not isinstance(value, str):
            raise ctx.error(key, value, "is not a string")
        return value
    if kind == "grounding":
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value) and value >= 0:
            return float(value)
        raise ctx.error(key, value, "must be true, false or a spring stiffness >= 0 (kN/mm)")
    if kind == "thermo":
        pairs = []
        for pair in value if isinstance(value, (list, tuple)) else [None]:
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2 or pair[0] not in THERMO_QUANTITIES
                    or isinstance(pair[1], (bool, np.bool_)) or not isinstance(pair[1], (int, np.integer))):
                raise ctx.error(key, value, f"must be an array of [quantity, particle id] pairs, quantity one "
                                            f"of {', '.join(THERMO_QUANTITIES)}")
            pairs.append((str(pair[0]), int(pair[1])))
        return tuple(dict.fromkeys(pairs))  # a repeated pair is one column
    raise AssertionError(kind)


def section_table(ctx: ParseContext, raw: Mapping, section: str) -> Mapping:
    table = raw.get(section, {})
    if not isinstance(table, Mapping):
        raise ctx.error(section, table, f"must be a table [{section}]")
    return table


def read_section(ctx: ParseContext, raw: Mapping, section: str) -> dict:
    schema = SCHEMA[section]
    table = section_table(ctx, raw, section)
    for key in table:
        if key not in schema:
            raise ctx.unknown(f"{section}.{key}", table[key], schema)
    out = {}
    for key, spec in schema.items():
        path = f"{section}.{key}"
        if key not in table:
            if spec.default is _REQUIRED:
                raise SceneError(path, None, "is missing", message=f"{show_key(path)} is missing (required)")
            out[key] = spec.default
            continue
        value = table[key]
        out[key] = coerce(ctx, path, value, spec.kind)
        if not spec.valid(out[key]):
            raise ctx.error(path, value, spec.reason)
    return out
