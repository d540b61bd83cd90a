"""Forces and energy of an EquilibriumProblem per damped-dynamics step, every index array precomputed."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .linalg import dot
from .problem import EquilibriumProblem

ACCUMULATE = ("sparse", "bincount")


@dataclass(frozen=True, eq=False)
class ForceField:
    """Per-step force and energy evaluation with every index array precomputed.

    Works on a flat (2N,) displacement vector. Bond kinematics are those of
    :mod:`solvers.bonds`, evaluated on x and y components separately, in preallocated
    (M,) work buffers (a single ForceField is not thread-safe). ``accumulate="sparse"``
    gathers bond vectors with the (M, N) transposed incidence matrix and scatters bond
    forces with the (N, M) incidence matrix; ``"bincount"`` uses ``take`` and
    ``np.bincount``. Sparse is the faster at every size benchmarked
    (benchmarks/bench_dynamics.py) and the default.
    """

    problem: EquilibriumProblem
    bond_i: np.ndarray  # (M,) first particle of each bond
    bond_j: np.ndarray  # (M,) second particle
    d0x: np.ndarray  # (M,) undeformed bond vector i -> j, mm
    d0y: np.ndarray
    n0x: np.ndarray  # (M,) undeformed unit bond vector
    n0y: np.ndarray
    constrained: np.ndarray  # fixed and prescribed DOFs, whose force is zeroed
    free_mask: np.ndarray  # (2N,) 1.0 on free DOFs, 0.0 elsewhere
    incidence: sp.csr_matrix | None  # (N, M): +1 at (j, b), −1 at (i, b)
    incidence_t: sp.csr_matrix | None  # (M, N): row b gives x_j − x_i
    buffers: tuple  # two (M,) work arrays
    accumulate: str

    @classmethod
    def build(cls, problem: EquilibriumProblem, accumulate: str = "sparse") -> "ForceField":
        if accumulate not in ACCUMULATE:
            raise ValueError(f"accumulate={accumulate!r}: allowed {', '.join(ACCUMULATE)}")
        i = np.ascontiguousarray(problem.bonds[:, 0], dtype=np.intp)
        j = np.ascontiguousarray(problem.bonds[:, 1], dtype=np.intp)
        d0 = problem.positions[j] - problem.positions[i]
        n, m = problem.n_particles, len(i)
        incidence = incidence_t = None
        if accumulate == "sparse":
            bonds = np.arange(m)
            incidence = sp.csr_matrix(
                (np.r_[np.ones(m), -np.ones(m)], (np.r_[j, i], np.r_[bonds, bonds])), shape=(n, m)
            )
            incidence_t = incidence.T.tocsr()
        free_mask = np.zeros(problem.n_dofs)
        free_mask[problem.free_dofs] = 1.0
        return cls(
            problem=problem, bond_i=i, bond_j=j,
            d0x=d0[:, 0].copy(), d0y=d0[:, 1].copy(),
            n0x=d0[:, 0] / problem.rest_lengths, n0y=d0[:, 1] / problem.rest_lengths,
            constrained=np.asarray(problem.constrained_dofs, dtype=np.intp), free_mask=free_mask,
            incidence=incidence, incidence_t=incidence_t, buffers=(np.empty(m), np.empty(m)),
            accumulate=accumulate,
        )

    def _differences(self, values: np.ndarray) -> np.ndarray:
        """(M,) values[j] − values[i] for an (N,) array."""
        if self.incidence_t is not None:
            return self.incidence_t @ values
        return values.take(self.bond_j) - values.take(self.bond_i)

    def _scatter(self, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
        """(2N,) Σ over bonds of +f at end j and −f at end i."""
        g = np.empty(self.problem.n_dofs)
        if self.incidence is not None:
            g[0::2] = self.incidence @ fx
            g[1::2] = self.incidence @ fy
        else:
            n = self.problem.n_particles
            i, j = self.bond_i, self.bond_j
            g[0::2] = np.bincount(j, fx, n) - np.bincount(i, fx, n)
            g[1::2] = np.bincount(j, fy, n) - np.bincount(i, fy, n)
        return g

    def _internal(self, u: np.ndarray, with_energy: bool) -> tuple[np.ndarray, float]:
        """(g = ∂U/∂u (2N,), strain energy U or nan) at displacement u."""
        p = self.problem
        work, delta = self.buffers
        if p.geometric_nonlinearity:
            dx = self._differences(u[0::2])  # current bond vectors d0 + (u_j − u_i): adding the
            dy = self._differences(u[1::2])  # small displacement difference keeps δ accurate
            dx += self.d0x
            dy += self.d0y
            np.multiply(dx, dx, out=work)
            np.multiply(dy, dy, out=delta)
            np.add(work, delta, out=work)
            length = np.sqrt(work, out=work)
            np.subtract(length, p.rest_lengths, out=delta)
            scale = p.potential.force(delta)
            np.multiply(scale, p.kappa, out=scale)
            np.divide(scale, length, out=scale)  # tension / current length
            np.multiply(dx, scale, out=dx)
            np.multiply(dy, scale, out=dy)
            g = self._scatter(dx, dy)
        else:
            dux = self._differences(u[0::2])
            duy = self._differences(u[1::2])
            np.multiply(self.n0x, dux, out=delta)
            np.multiply(self.n0y, duy, out=work)
            np.add(delta, work, out=delta)
            tension = p.potential.force(delta)
            np.multiply(tension, p.kappa, out=tension)
            g = self._scatter(np.multiply(tension, self.n0x, out=dux), np.multiply(tension, self.n0y, out=duy))
        energy = math.nan
        if with_energy:
            energy = dot(p.kappa, p.potential.energy(delta))
        if p.grounding_stiffness:
            uf = u * self.free_mask
            g += p.grounding_stiffness * uf
            if with_energy:
                energy += 0.5 * p.grounding_stiffness * dot(uf, uf)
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
