"""Bond kinematics, energy and internal forces of an EquilibriumProblem at a displacement state.

Shared by every solver. With geometric nonlinearity on, δ uses the deformed length and
the bond forces act along the current direction; off, δ = n0·(u_j − u_i) and directions
stay frozen at their undeformed values.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import EquilibriumProblem


@dataclass(frozen=True)
class BondState:
    """Per-bond quantities at one displacement state u (2N,)."""

    delta: np.ndarray  # (M,) elongation, mm
    length: np.ndarray  # (M,) current length (rest length when geometric nonlinearity is off), mm
    direction: np.ndarray  # (M, 2) unit vector i -> j used for the forces


def bond_state(problem: EquilibriumProblem, u: np.ndarray) -> BondState:
    i, j = problem.bonds[:, 0], problem.bonds[:, 1]
    # np.take is several times faster than fancy indexing of (N, 2) rows
    d0 = np.take(problem.positions, j, axis=0) - np.take(problem.positions, i, axis=0)
    uu = u.reshape(-1, 2)
    du = np.take(uu, j, axis=0) - np.take(uu, i, axis=0)
    if problem.geometric_nonlinearity:
        d = d0 + du
        length = np.hypot(d[:, 0], d[:, 1])
        return BondState(delta=length - problem.rest_lengths, length=length, direction=d / length[:, None])
    n0 = d0 / problem.rest_lengths[:, None]
    delta = np.einsum("bk,bk->b", n0, du)
    return BondState(delta=delta, length=problem.rest_lengths, direction=n0)


def bond_energies(problem: EquilibriumProblem, state: BondState) -> np.ndarray:
    """(M,) κ_b U(δ_b), kN·mm."""
    return problem.kappa * problem.potential.energy(state.delta)


def bond_forces(problem: EquilibriumProblem, state: BondState) -> np.ndarray:
    """(M,) bond tensions κ_b F(δ_b), kN (positive in tension)."""
    return problem.kappa * problem.potential.force(state.delta)


def scatter_bond_forces(problem: EquilibriumProblem, state: BondState, tension: np.ndarray) -> np.ndarray:
    """(2N,) internal force vector g = ∂U/∂u from bond tensions (kN)."""
    f = tension[:, None] * state.direction  # ∂U_b/∂u_j = +f, ∂U_b/∂u_i = −f
    n = problem.n_particles
    g = np.zeros((n, 2))
    for axis in (0, 1):
        g[:, axis] = np.bincount(problem.bonds[:, 1], weights=f[:, axis], minlength=n) - np.bincount(
            problem.bonds[:, 0], weights=f[:, axis], minlength=n
        )
    return g.ravel()


def grounding_energy(problem: EquilibriumProblem, u: np.ndarray) -> float:
    """½ k_g |u_f|² of the grounding springs on the free DOFs, kN·mm (0 without them)."""
    if not problem.grounding_stiffness:
        return 0.0
    uf = u[problem.free_dofs]
    return 0.5 * problem.grounding_stiffness * float(uf @ uf)


def strain_energy(problem: EquilibriumProblem, u: np.ndarray) -> float:
    """Σ_b κ_b U(δ_b) + grounding-spring energy, kN·mm (excludes the work of applied forces)."""
    return float(np.sum(bond_energies(problem, bond_state(problem, u)))) + grounding_energy(problem, u)


def total_potential(problem: EquilibriumProblem, u: np.ndarray) -> float:
    """Π(u) = strain energy − f_ext·u, kN·mm."""
    return strain_energy(problem, u) - float(problem.applied_forces @ u)


def internal_forces(problem: EquilibriumProblem, u: np.ndarray) -> np.ndarray:
    """(2N,) ∂(strain energy)/∂u, kN, including grounding springs on free DOFs."""
    state = bond_state(problem, u)
    g = scatter_bond_forces(problem, state, bond_forces(problem, state))
    if problem.grounding_stiffness:
        g[problem.free_dofs] += problem.grounding_stiffness * u[problem.free_dofs]
    return g


def residual(problem: EquilibriumProblem, u: np.ndarray) -> np.ndarray:
    """(2N,) out-of-balance force ∂Π/∂u = g(u) − f_ext, kN; zero on free DOFs at equilibrium."""
    return internal_forces(problem, u) - problem.applied_forces
