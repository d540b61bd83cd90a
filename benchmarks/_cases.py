"""Benchmark scenes, from the shared case definitions (``deto_newton.load_case``), and the
command-line pieces the scripts share to select them.

``three_support_top_problem(nelx, nely, material, chi)`` is DESIGN.md case 1 at any size: the
case file writes its regions relative to the domain; the imposed displacement stays −0.4 mm.
``lattice_size`` reads ``--nelx/--nely``; ``literal_assignments`` reads repeated ``NAME=VALUE``
arguments (Newton options for ``--option``, scene overrides for ``--set``).
"""
from __future__ import annotations

import ast

import numpy as np

import deto_newton as dn


def three_support_top_problem(nelx: int = 90, nely: int = 30, material: str = "weak",
                              chi: float | np.ndarray = 0.3, **overrides):
    """(EquilibriumProblem, Lattice) of three_support_top at size nelx × nely with design χ."""
    scene = dn.load_case("three_support_top", material=material, nelx=nelx, nely=nely, **overrides)
    return dn.equilibrium_problem(scene, chi), scene.lattice


def lattice_size(nelx: int | None, nely: int | None) -> dict:
    """The ``load_case`` overrides for a lattice size given on the command line (None: the case's)."""
    return {k: v for k, v in (("nelx", nelx), ("nely", nely)) if v is not None}


def literal_assignments(pairs: list[str]) -> dict:
    """``NAME=VALUE`` arguments as {NAME: VALUE}, each value a Python literal."""
    return {k: ast.literal_eval(v) for k, v in (pair.split("=", 1) for pair in pairs)}
