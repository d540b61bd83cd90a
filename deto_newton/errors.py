"""Errors and warnings for bad scene input (TOML files, overrides, designs)."""
from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

from solvers.registry import solver_names


def show_value(value) -> str:
    """A value written as it would appear in a TOML file (for error messages)."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {show_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, np.ndarray) and value.size > 8:
        return f"<array of shape {value.shape}>"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(show_value(v) for v in value) + "]"
    return repr(value)


def show_key(key: str) -> str:
    """A dotted key as a reader of the TOML file finds it.

    ``optimization.f`` -> ``[optimization] f``, ``solver.fire.dt`` -> ``[solver.fire] dt``,
    ``support[2].region.x`` -> ``[[support]] #2 region.x``; an undotted key stays as it is.
    """
    head, dot, rest = key.partition(".")
    if "[" in head and head.endswith("]"):
        name, _, number = head[:-1].partition("[")
        return f"[[{name}]] #{number}" + (f" {rest}" if rest else "")
    if not dot:
        return key
    if head == "solver" and rest.partition(".")[0] in solver_names() and "." in rest:
        table, _, leaf = rest.partition(".")
        return f"[solver.{table}] {leaf}"
    return f"[{head}] {rest}"


class SceneError(ValueError):
    """Bad scene input. ``key`` names the TOML key (dotted, e.g. ``optimization.f``) or the
    override; ``value`` is the offending value.

    ``SceneError(key, value, reason)`` reads ``[optimization] f = 1.5 is outside ...``;
    ``message=`` replaces the composed text by a full sentence.
    """

    def __init__(self, key: str | None = None, value=None, reason: str = "", *, message: str | None = None):
        if message is None:
            shown = show_key(key) if key else "value"
            message = f"{shown} = {show_value(value)} {reason}".rstrip()
        super().__init__(message)
        self.key = key
        self.value = value
        self.reason = reason


class SceneWarning(UserWarning):
    """A scene runs, but not as written (e.g. grounding springs remove a rigid-body mode)."""
