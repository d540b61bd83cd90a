"""Recording the load path (force–displacement curve) of a Newton solve."""
from __future__ import annotations

import numpy as np

from ..linalg import dot
from ..problem import EquilibriumProblem
from ..result import LoadPath, reaction_along_imposed
from .model import Model, Point

PATH_INCREMENT = 0.1  # largest load increment when a path is traced without path_points


def imposed_magnitude(problem: EquilibriumProblem) -> float | None:
    """max |target| of the prescribed DOFs (mm), None under force control."""
    targets = problem.prescribed_mm
    return float(np.max(np.abs(targets))) if len(targets) and np.any(targets != 0) else None


class PathRecorder:
    """Load path at requested load factors (path_points) or at every converged increment."""

    def __init__(self, problem: EquilibriumProblem, path_points):
        self.problem = problem
        self.requested = None if path_points is None else np.unique(np.clip(np.asarray(path_points, float), 0, 1))
        self.rows = []
        self.magnitude = imposed_magnitude(problem)

    def start(self):
        if self.requested is not None and len(self.requested) and self.requested[0] == 0.0:
            self.rows.append((0.0, 0.0, 0.0, 0.0))

    def clip(self, lam: float, target: float) -> float:
        """The target load factor, shortened so that no requested point is stepped over."""
        if self.requested is None:
            return target
        ahead = self.requested[(self.requested > lam + 1e-12) & (self.requested < target - 1e-12)]
        return float(ahead[0]) if len(ahead) else target

    def _row(self, model: Model, lam: float, point: Point):
        problem = self.problem
        reaction = reaction_along_imposed(problem, model.residual(point) + problem.applied_forces)
        if self.magnitude is not None:
            displacement = lam * self.magnitude
        else:  # force control: displacement along the load, load applied so far (λ Σ|f|)
            displacement = _along_load(problem, point.u)[0]
            reaction *= lam
        return (lam, displacement, reaction, point.energy + dot(problem.applied_forces, point.u))

    def add(self, model: Model, lam: float, point: Point):
        if self.requested is None or np.any(np.abs(self.requested - lam) <= 1e-12):
            self.rows.append(self._row(model, lam, point))

    def scaled(self, model: Model, u: np.ndarray):
        """Linear problem: displacement and reaction ∝ λ, energy ∝ λ²; no extra solves."""
        _, displacement, reaction, energy = self._row(model, 1.0, model.point(u))
        factors = self.requested if self.requested is not None else np.array([1.0])
        self.rows = [(s, s * displacement, s * reaction, s * s * energy) for s in factors]

    def result(self) -> LoadPath:
        rows = np.array(self.rows, dtype=float).reshape(-1, 4)
        return LoadPath(load_factor=rows[:, 0], displacement_mm=rows[:, 1], reaction_kN=rows[:, 2],
                        energy=rows[:, 3])


def _along_load(problem: EquilibriumProblem, u: np.ndarray) -> tuple[float, float]:
    """(displacement along the applied load f·u / Σ|f| in mm, total load Σ|f| in kN)."""
    f = problem.applied_forces
    total = float(np.sum(np.abs(f)))
    return (dot(f, u) / total if total > 0 else 0.0), total


def extend_path(path: LoadPath, problem: EquilibriumProblem, final) -> LoadPath:
    """``path`` with the final equilibrium ``final`` (an EquilibriumResult at full load) appended."""
    displacement = imposed_magnitude(problem)
    if displacement is None:
        displacement = _along_load(problem, final.displacements.ravel())[0]
    return LoadPath(load_factor=np.r_[path.load_factor, 1.0], displacement_mm=np.r_[path.displacement_mm, displacement],
                    reaction_kN=np.r_[path.reaction_kN, final.reaction], energy=np.r_[path.energy, final.energy])
