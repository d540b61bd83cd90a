"""Which equilibrium solvers exist, what each takes, and how to call it: the one place that knows.

Callers ask :func:`get_solver` for a :class:`SolverSpec` instead of comparing names.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from . import fire, newton, quickmin
from .options import closest_name, option_names, resolve


@dataclass(frozen=True)
class SolverSpec:
    """One solver: its name, its ``solve`` and options type, and what it accepts per call."""

    name: str
    solve: Callable  # solve(problem, options=None, **per_call_and_overrides) -> EquilibriumResult
    options_type: type
    takes_warm_start: bool  # accepts warm_start= (displacements of a neighbouring design at full load)
    takes_warm_path: bool  # accepts warm_path= (a neighbouring design's states at the path's load levels)
    takes_workspace: bool  # accepts workspace= (a solvers.assembly.Workspace shared by one scene's solves)
    restarts_from_rest: bool  # every analysis ramps the load from the undeformed state (the paper's protocol)
    takes_path_points: bool  # accepts path_points= (load factors to record the load path at)
    summary: str

    @property
    def option_names(self) -> tuple[str, ...]:
        return option_names(self.options_type)

    def options(self, **values):
        """An options instance from keyword values; unknown names raise solvers.options.UnknownOption."""
        return resolve(self.options_type, self.name, None, values)


SOLVERS = {
    "newton": SolverSpec("newton", newton.solve, newton.NewtonOptions, takes_warm_start=True, takes_warm_path=True,
                         takes_workspace=True,
                         restarts_from_rest=False, takes_path_points=True, summary="sparse incremental Newton–Raphson (CHOLMOD)"),
    "fire": SolverSpec("fire", fire.solve, fire.FireOptions, takes_warm_start=False, takes_warm_path=False,
                       takes_workspace=False,
                       restarts_from_rest=True, takes_path_points=False, summary="FIRE 2.0 damped dynamics, the paper's ramp"),
    "quickmin": SolverSpec("quickmin", quickmin.solve, quickmin.QuickMinOptions, takes_warm_start=False, takes_warm_path=False,
                           takes_workspace=False, restarts_from_rest=True, takes_path_points=False,
                           summary="quick-min damped dynamics, the original DETO code's scheme"),
}
ALIASES = {"quick-min": "quickmin", "quick_min": "quickmin"}


def solver_names() -> tuple[str, ...]:
    return tuple(SOLVERS)


class UnknownSolver(ValueError):
    """A solver name that is not registered; the message lists the valid ones."""

    def __init__(self, name):
        close = closest_name(str(name), SOLVERS)
        hint = f" (did you mean {close!r}?)" if close else ""
        self.name = name
        self.reason = f"is unknown{hint}; allowed: {', '.join(SOLVERS)}"  # what follows the name in messages
        super().__init__(f"solver {name!r} {self.reason}")


def get_solver(name: str) -> SolverSpec:
    """The registered solver called ``name`` (aliases such as "quick-min" accepted)."""
    spec = SOLVERS.get(ALIASES.get(name, name)) if isinstance(name, str) else None
    if spec is None:
        raise UnknownSolver(name)
    return spec
