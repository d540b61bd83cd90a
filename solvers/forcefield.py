"""Forces and energy of an EquilibriumProblem per damped-dynamics step, every index array precomputed."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .bonds import BondGeometry, add_grounding_force, grounding_energy
from .linalg import dot
from .problem import EquilibriumProblem

ACCUMULATE = ("sparse", "bincount")


@dataclass(frozen=True, eq=False)
class ForceField:
    """Per-step force and energy evaluation with every index array precomputed.

    Works on a flat (2N,) displacement vector. Bond kinematics are those of
    :class:`solvers.bonds.BondGeometry`, the bond vectors stacked [x; y], lengths and δ in
    preallocated (M,) work buffers (a single ForceField is not thread-safe).
    ``accumulate="sparse"`` gathers bond vectors and scatters bond forces with one sparse
    product each (BondGeometry's ``gather`` and ``spread``); ``"bincount"`` uses ``take``
    and ``np.bincount``. Sparse is the default: the faster at the paper's size, about equal at
    25,162 particles (benchmarks/bench_dynamics.py; benchmarks/README.md).
    """

    problem: EquilibriumProblem
    geometry: BondGeometry
    constrained: np.ndarray  # fixed and prescribed DOFs, whose force is zeroed
    free_mask: np.ndarray  # (2N,) 1.0 on free DOFs, 0.0 elsewhere
    buffers: tuple  # two (M,) work arrays
    accumulate: str

    @classmethod
    def build(cls, problem: EquilibriumProblem, accumulate: str = "sparse") -> "ForceField":
        if accumulate not in ACCUMULATE:
            raise ValueError(f"accumulate={accumulate!r}: allowed {', '.join(ACCUMULATE)}")
        geometry = BondGeometry(problem, incidence=accumulate == "sparse")
        free_mask = np.zeros(problem.n_dofs)
        free_mask[problem.free_dofs] = 1.0
        m = len(geometry.i)
        return cls(problem=problem, geometry=geometry,
                   constrained=np.asarray(problem.constrained_dofs, dtype=np.intp), free_mask=free_mask,
                   buffers=(np.empty(m), np.empty(m)), accumulate=accumulate)

    def _internal(self, u: np.ndarray, with_energy: bool) -> tuple[np.ndarray, float]:
        """(g = ∂U/∂u (2N,), strain energy U or nan) at displacement u."""
        p, geometry = self.problem, self.geometry
        k = geometry.kinematics(u, self.buffers)
        pairs = k.stacked.reshape(2, -1)  # [x; y] rows, overwritten by the bond forces' components
        if p.geometric_nonlinearity:
            scale = p.potential.force(k.delta)
            np.multiply(scale, p.kappa, out=scale)
            np.divide(scale, k.length, out=scale)  # tension / current length
            np.multiply(pairs, scale, out=pairs)
        else:
            tension = p.potential.force(k.delta)
            np.multiply(tension, p.kappa, out=tension)
            np.multiply(geometry.n0_stacked, tension, out=pairs)
        g = geometry.scatter(k.stacked)
        energy = math.nan
        if with_energy:
            energy = dot(p.kappa, p.potential.energy(k.delta)) + grounding_energy(p, u, self.free_mask)
        add_grounding_force(p, u, g, self.free_mask)
        return g, energy

    def evaluate(self, u: np.ndarray, with_energy: bool = False) -> tuple[np.ndarray, float]:
        """Force F = −∂Π/∂u (2N,), zero on fixed and prescribed DOFs, and the strain energy U
        (nan unless ``with_energy``): one bond-kinematics pass for both.

        The monitor watches U, not Π = U − f_ext·u: under force control Π is flat at the
        minimum (its error is quadratic in the displacement error, U's is linear), so a
        relative-change test on Π stops 10–100× farther from equilibrium (measured).
        """
        g, energy = self._internal(u, with_energy)
        force = self.problem.applied_forces - g
        force[self.constrained] = 0.0
        return force, energy

    def internal_forces(self, u: np.ndarray) -> np.ndarray:
        """(2N,) ∂U/∂u including constrained DOFs (for reactions)."""
        return self._internal(u, False)[0]

    def strain_energy(self, u: np.ndarray) -> float:
        return self._internal(u, True)[1]
