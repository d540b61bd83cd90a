"""Benchmark scenes, from the shared case definitions (``deto_newton.load_case``).

``three_support_top_problem(nelx, nely, material, chi)`` is DESIGN.md case 1 at any size: the
case file writes its regions relative to the domain; the imposed displacement stays −0.4 mm.
"""
from __future__ import annotations

import numpy as np

import deto_newton as dn


def three_support_top_problem(nelx: int = 90, nely: int = 30, material: str = "weak",
                              chi: float | np.ndarray = 0.3, **overrides):
    """(EquilibriumProblem, Lattice) of three_support_top at size nelx × nely with design χ."""
    scene = dn.load_case("three_support_top", material=material, nelx=nelx, nely=nely, **overrides)
    return dn.equilibrium_problem(scene, chi), scene.lattice
