"""What every solver's options type shares: construction with overrides, and value checks.

Each solver has one frozen dataclass of options (``NewtonOptions``, ``FireOptions``,
``QuickMinOptions``), the only place its defaults live. :func:`resolve` makes the options of
one call from an instance (or None: the defaults) and keyword overrides, and words an unknown
name as an error that lists the valid ones and the closest.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import fields, replace


def closest_name(name: str, allowed) -> str | None:
    """The valid name nearest to a misspelt ``name``, or None."""
    close = difflib.get_close_matches(name, list(allowed), n=1)
    return close[0] if close else None


class UnknownOption(TypeError):
    """Option names the solver does not have; ``names``, ``allowed`` and ``closest`` say more."""

    def __init__(self, solver: str, names: list[str], allowed: tuple[str, ...]):
        self.solver, self.names, self.allowed = solver, names, allowed
        self.closest = closest_name(names[0], allowed)
        hint = f" (did you mean {self.closest!r}?)" if self.closest else ""
        listed = ", ".join(repr(n) for n in names)
        super().__init__(f"{solver}: unknown option(s) {listed}{hint}; allowed: {', '.join(allowed)}")


def option_names(options_type) -> tuple[str, ...]:
    """The field names of an options dataclass, in declaration order."""
    return tuple(f.name for f in fields(options_type))


def resolve(options_type, solver: str, options=None, overrides: dict | None = None):
    """``options`` (an ``options_type``, or None for the defaults) with ``overrides`` applied."""
    if options is None:
        options = options_type()
    elif not isinstance(options, options_type):
        raise TypeError(f"{solver}: options must be a {options_type.__name__}, not {type(options).__name__}")
    if not overrides:
        return options
    allowed = option_names(options_type)
    unknown = sorted(name for name in overrides if name not in allowed)
    if unknown:
        raise UnknownOption(solver, unknown, allowed)
    return replace(options, **overrides)


# --- value checks, for the options types' __post_init__ ---------------------------------------

def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def is_integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class InvalidOption(ValueError):
    """An option value outside what its field allows; ``name``, ``value`` and ``reason`` say which."""

    def __init__(self, options_type: str, name: str, value, reason: str):
        super().__init__(f"{options_type}: {name} = {value!r} {reason}")
        self.name, self.value, self.reason = name, value, reason


def require(options, name: str, ok: bool, reason: str) -> None:
    """InvalidOption naming the options type, the field and its value unless ``ok``."""
    if not ok:
        raise InvalidOption(type(options).__name__, name, getattr(options, name), reason)


def require_positive(options, *names: str) -> None:
    for name in names:
        require(options, name, is_number(getattr(options, name)) and getattr(options, name) > 0,
                "must be a finite number > 0")


def require_count(options, *names: str, minimum: int = 1) -> None:
    for name in names:
        require(options, name, is_integer(getattr(options, name)) and getattr(options, name) >= minimum,
                f"must be an integer >= {minimum}")


def require_fraction(options, *names: str) -> None:
    for name in names:
        value = getattr(options, name)
        require(options, name, is_number(value) and 0 <= value <= 1, "must be a fraction in [0, 1]")


def require_optional_positive(options, *names: str) -> None:
    for name in names:
        value = getattr(options, name)
        require(options, name, value is None or (is_number(value) and value > 0), "must be None or a number > 0")


def require_bool(options, *names: str) -> None:
    for name in names:
        require(options, name, isinstance(getattr(options, name), bool), "must be true or false")
