"""Energy, residual and tangent of one problem at displacement states, with their timings.

A :class:`Point` is one evaluated state: bond kinematics and Π always, forces on demand.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..assembly import TangentAssembler, block_coefficients, needs_projection
from ..bonds import BondGeometry, BondState, add_grounding_force, grounding_energy, scatter_bond_forces
from ..linalg import dot
from ..problem import EquilibriumProblem


@dataclass
class Point:
    """One evaluated displacement state: bond kinematics and energy; forces on demand."""

    u: np.ndarray  # (2N,) mm
    state: BondState
    energy: float  # Π, kN·mm (+inf where not finite)
    energy_scale: float  # Σ|κU| + |f·u| + grounding energy, kN·mm
    tension: np.ndarray | None = None  # κF, kN
    residual: np.ndarray | None = None  # (2N,) g − f_ext, kN

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.energy))


class Model:
    """Π, its gradient and its tangent for one problem; counts evaluations and their seconds."""

    def __init__(self, problem: EquilibriumProblem, assembler: TangentAssembler, triangle: str):
        self.problem = problem
        self.geometry = BondGeometry(problem)
        self.assembler = assembler
        self.triangle = triangle
        self.free = problem.free_dofs
        self.constrained = problem.constrained_dofs
        self.f_ext = problem.applied_forces
        self.kg = float(problem.grounding_stiffness)
        self.seconds_evaluation = 0.0
        self.seconds_assembly = 0.0
        self.energy_evaluations = 0
        self.force_evaluations = 0

    def point(self, u: np.ndarray) -> Point:
        """Kinematics (solvers.bonds.BondGeometry, built once per model) and Π at u."""
        t0 = time.perf_counter()
        p = self.problem
        with np.errstate(all="ignore"):  # a collapsed bond (L = 0) gives Π = inf below, not a warning
            state = self.geometry.state(u)
            energies = p.kappa * p.potential.energy(state.delta)
            strain = float(np.sum(energies))
            grounding = grounding_energy(p, u)
            work = dot(self.f_ext, u)
            energy = strain + grounding - work
            scale = float(np.sum(np.abs(energies))) + abs(work) + grounding
        if not np.isfinite(energy) or (p.geometric_nonlinearity and not np.all(state.length > 0)):
            energy = np.inf
        self.energy_evaluations += 1
        self.seconds_evaluation += time.perf_counter() - t0
        return Point(u=u, state=state, energy=energy, energy_scale=scale)

    def residual(self, point: Point) -> np.ndarray:
        """(2N,) g − f_ext at ``point`` (kN), computed once per point."""
        if point.residual is None:
            t0 = time.perf_counter()
            p = self.problem
            with np.errstate(all="ignore"):
                point.tension = p.kappa * p.potential.force(point.state.delta)
                g = add_grounding_force(p, point.u, scatter_bond_forces(p, point.state, point.tension))
            point.residual = g - self.f_ext
            self.force_evaluations += 1
            self.seconds_evaluation += time.perf_counter() - t0
        return point.residual

    def force_scale(self, point: Point) -> float:
        """max(max|reaction on a constrained DOF|, max|f_ext|), kN."""
        r = self.residual(point)
        reactions = float(np.max(np.abs(r[self.constrained]))) if len(self.constrained) else 0.0
        applied = float(np.max(np.abs(self.f_ext))) if len(self.f_ext) else 0.0
        return max(reactions, applied)

    def tangent(self, point: Point, tau: float):
        """(CSC tangent in the backend's triangle, block coefficients, any block indefinite?)."""
        t0 = time.perf_counter()
        self.residual(point)
        with np.errstate(all="ignore"):
            k = self.problem.potential.stiffness(point.state.delta)
        indefinite = needs_projection(self.problem, point.state, point.tension, k)
        coefficients = block_coefficients(self.problem, point.state, point.tension, k, tau if indefinite else 0.0)
        matrix = self.assembler.fill(coefficients, self.kg, self.triangle)
        self.seconds_assembly += time.perf_counter() - t0
        return matrix, coefficients, indefinite
