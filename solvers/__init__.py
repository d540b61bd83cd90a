"""Numerics for the static equilibrium of bonded particle networks, independent of any optimiser.

Every solver takes an :class:`EquilibriumProblem` and returns an :class:`EquilibriumResult`;
:mod:`solvers.registry` says which solvers exist and how to call them. Which file does what:

    problem.py     EquilibriumProblem: geometry, bonds, κ, potential, supports, loads (frozen)
    result.py      EquilibriumResult and LoadPath: the answer, reason, counters, path
    bonds.py       bond kinematics, energies, internal forces (one evaluator for everyone)
    assembly.py    sparse tangent on the free DOFs, pattern built once (TangentAssembler, Workspace)
    linalg.py      CHOLMOD / SuperLU backends behind one factory; the BLAS-free dot
    options.py     what the options dataclasses share: overrides, unknown names, value checks
    registry.py    the solvers by name: solve function, options type, warm start, workspace
    newton/        sparse Newton (its __init__ lists one module per job)
    dynamics.py    damped dynamics: DampedOptions (Table 2), the ramp, the energy criterion, the driver
    forcefield.py  per-step forces of damped dynamics, index arrays precomputed
    fire.py, quickmin.py   the two integrators (init / step) and their solve()
"""
from .problem import EquilibriumProblem
from .result import EquilibriumResult, LoadPath

__all__ = ["EquilibriumProblem", "EquilibriumResult", "LoadPath"]
