"""Numerics for the static equilibrium of bonded particle networks, independent of any optimiser.

Solvers: ``solvers.newton`` (sparse Newton–Raphson, the default), ``solvers.fire`` and
``solvers.quickmin`` (damped dynamics). All take an :class:`EquilibriumProblem` and return
an :class:`EquilibriumResult`.
"""
from .problem import EquilibriumProblem
from .result import EquilibriumResult, LoadPath

__all__ = ["EquilibriumProblem", "EquilibriumResult", "LoadPath"]
