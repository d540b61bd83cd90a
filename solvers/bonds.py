"""Bond kinematics, energy and internal forces of an EquilibriumProblem at a displacement state.

One evaluator, :class:`BondGeometry`, serves every solver: Newton and the result builder
through :func:`bond_state`, damped dynamics through :class:`solvers.forcefield.ForceField`.
With geometric nonlinearity on, δ uses the deformed length and the bond forces act along the
current direction; off, δ = n0·(u_j − u_i) and directions stay frozen at their undeformed values.
The grounding springs (½ k_g u² on every free DOF) live here too.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .linalg import dot
from .problem import EquilibriumProblem


@dataclass(frozen=True)
class BondState:
    """Per-bond quantities at one displacement state u (2N,)."""

    delta: np.ndarray  # (M,) elongation, mm
    length: np.ndarray  # (M,) current length (rest length when geometric nonlinearity is off), mm
    direction: np.ndarray  # (M, 2) unit vector i -> j used for the forces


class Kinematics(NamedTuple):
    """Bond kinematics at one state, by component: what :meth:`BondGeometry.kinematics` returns."""

    vx: np.ndarray  # (M,) current bond vector d0 + (u_j − u_i), x (geometric nonlinearity off: u_j − u_i)
    vy: np.ndarray  # (M,) the same, y
    length: np.ndarray  # (M,) current length, mm (off: the rest length)
    delta: np.ndarray  # (M,) elongation δ, mm
    stacked: np.ndarray  # (2M,) [vx; vy] in one array: vx and vy are its halves (views)


class BondGeometry:
    """The undeformed bonds of one problem, precomputed once, and their kinematics at any u.

    Holds the ends i, j, the undeformed bond vectors d0 = x_j − x_i and unit vectors n0 by
    component (contiguous, for the hot paths), and with ``incidence=True`` two sparse matrices
    that gather bond differences and scatter bond forces faster than ``take`` / ``bincount``
    (damped dynamics): ``gather`` (2M, 2N) takes the interleaved u to the stacked differences
    [x; y] (+1 at u_j, −1 at u_i), ``spread`` = gatherᵀ (2N, 2M) takes stacked bond forces
    [f_x; f_y] to the interleaved nodal sums, one product each way for both components. Both ways
    give bit-identical differences (±1 products are exact); ``spread`` sums each DOF's bonds in
    bond order.
    """

    def __init__(self, problem: EquilibriumProblem, incidence: bool = False):
        self.problem = problem
        self.i = np.ascontiguousarray(problem.bonds[:, 0], dtype=np.intp)
        self.j = np.ascontiguousarray(problem.bonds[:, 1], dtype=np.intp)
        # np.take is several times faster than fancy indexing of (N, 2) rows
        d0 = np.take(problem.positions, self.j, axis=0) - np.take(problem.positions, self.i, axis=0)
        self.d0 = np.concatenate([d0[:, 0], d0[:, 1]])  # (2M,) stacked [x; y]
        m = len(self.i)
        self.d0x, self.d0y = self.d0[:m], self.d0[m:]
        self.gather = self.spread = None
        if incidence:
            n, bonds, ones = problem.n_particles, np.arange(m), np.ones(m)
            rows = np.r_[bonds, bonds, bonds + m, bonds + m]
            columns = np.r_[2 * self.j, 2 * self.i, 2 * self.j + 1, 2 * self.i + 1]
            self.gather = sp.csr_matrix((np.r_[ones, -ones, ones, -ones], (rows, columns)), shape=(2 * m, 2 * n))
            self.spread = self.gather.T.tocsr()

    @cached_property
    def n0x(self) -> np.ndarray:
        """(M,) undeformed unit bond vector, x."""
        return self.d0x / self.problem.rest_lengths

    @cached_property
    def n0y(self) -> np.ndarray:
        return self.d0y / self.problem.rest_lengths

    @cached_property
    def n0(self) -> np.ndarray:
        """(M, 2) undeformed unit bond vectors (the frozen directions with geometric nonlinearity off)."""
        return np.column_stack([self.n0x, self.n0y])

    @cached_property
    def n0_stacked(self) -> np.ndarray:
        """(2, M) undeformed unit bond vectors, [x; y]."""
        return np.stack([self.n0x, self.n0y])

    def differences(self, u: np.ndarray) -> np.ndarray:
        """(2M,) u_j − u_i of every bond for an interleaved (2N,) u, stacked [x; y]."""
        if self.gather is not None:
            return self.gather @ u
        m = len(self.i)
        stacked = np.empty(2 * m)
        for component, half in enumerate((stacked[:m], stacked[m:])):
            values = u[component::2]
            np.subtract(values.take(self.j), values.take(self.i), out=half)
        return stacked

    def scatter(self, forces: np.ndarray) -> np.ndarray:
        """(2N,) Σ over bonds of +f at end j and −f at end i, f the stacked (2M,) [f_x; f_y]:
        one product with ``spread``, or ``np.bincount`` without the incidence matrices."""
        if self.spread is not None:
            return self.spread @ forces
        m = len(self.i)
        return scatter_ends(self.i, self.j, self.problem.n_particles, forces[:m], forces[m:])

    def kinematics(self, u: np.ndarray, work: tuple | None = None) -> Kinematics:
        """Bond vectors, lengths and elongations at displacement u (2N,).

        d = d0 + (u_j − u_i) (adding the small difference keeps δ accurate). ``work``: two (M,)
        buffers that then hold length and δ, with L = sqrt(dx² + dy²) computed in place (the
        damped dynamics' hot path); without it L = hypot(dx, dy) in fresh arrays (Newton and
        results). The two lengths differ in the last bit at most; each path keeps the one its
        stored regression numbers were made with.
        """
        p = self.problem
        stacked = self.differences(u)
        m = len(self.i)
        vx, vy = stacked[:m], stacked[m:]
        if not p.geometric_nonlinearity:
            if work is None:
                delta = self.n0x * vx + self.n0y * vy
            else:
                buffer, delta = work
                np.multiply(self.n0x, vx, out=delta)
                np.add(delta, np.multiply(self.n0y, vy, out=buffer), out=delta)
            return Kinematics(vx, vy, p.rest_lengths, delta, stacked)
        stacked += self.d0
        if work is None:
            length = np.hypot(vx, vy)
            return Kinematics(vx, vy, length, length - p.rest_lengths, stacked)
        length, delta = work
        np.multiply(vx, vx, out=length)
        np.multiply(vy, vy, out=delta)
        np.add(length, delta, out=length)
        np.sqrt(length, out=length)
        np.subtract(length, p.rest_lengths, out=delta)
        return Kinematics(vx, vy, length, delta, stacked)

    def state(self, u: np.ndarray) -> BondState:
        """:class:`BondState` at displacement u (2N,): δ, length and the force directions."""
        k = self.kinematics(u)
        if not self.problem.geometric_nonlinearity:
            return BondState(delta=k.delta, length=k.length, direction=self.n0)
        direction = np.empty((len(k.vx), 2))
        np.divide(k.vx, k.length, out=direction[:, 0])
        np.divide(k.vy, k.length, out=direction[:, 1])
        return BondState(delta=k.delta, length=k.length, direction=direction)


def bond_state(problem: EquilibriumProblem, u: np.ndarray) -> BondState:
    """:class:`BondState` of ``problem`` at u (builds the geometry; hold a BondGeometry to reuse it)."""
    return BondGeometry(problem).state(u)


def bond_energies(problem: EquilibriumProblem, state: BondState) -> np.ndarray:
    """(M,) κ_b U(δ_b), kN·mm."""
    return problem.kappa * problem.potential.energy(state.delta)


def bond_forces(problem: EquilibriumProblem, state: BondState) -> np.ndarray:
    """(M,) bond tensions κ_b F(δ_b), kN (positive in tension)."""
    return problem.kappa * problem.potential.force(state.delta)


def scatter_bond_forces(problem: EquilibriumProblem, state: BondState, tension: np.ndarray) -> np.ndarray:
    """(2N,) internal force vector g = ∂U/∂u from bond tensions (kN)."""
    f = tension[:, None] * state.direction  # ∂U_b/∂u_j = +f, ∂U_b/∂u_i = −f
    return scatter_ends(problem.bonds[:, 0], problem.bonds[:, 1], problem.n_particles, f[:, 0], f[:, 1])


def scatter_ends(i: np.ndarray, j: np.ndarray, n_particles: int, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """(2N,) Σ over bonds (i, j) of +f at particle j and −f at particle i, by np.bincount."""
    g = np.empty(2 * n_particles)
    g[0::2] = np.bincount(j, fx, n_particles) - np.bincount(i, fx, n_particles)
    g[1::2] = np.bincount(j, fy, n_particles) - np.bincount(i, fy, n_particles)
    return g


def add_grounding_force(problem: EquilibriumProblem, u: np.ndarray, g: np.ndarray,
                        free_mask: np.ndarray | None = None) -> np.ndarray:
    """g += k_g u on the free DOFs, in place (the grounding springs' force, kN); returns g.

    ``free_mask`` ((2N,), 1.0 on free DOFs, 0.0 elsewhere) adds k_g (u·mask) over all DOFs
    instead of indexing the free ones: the same numbers, faster in the dynamics' hot path.
    """
    kg = problem.grounding_stiffness
    if kg:
        if free_mask is None:
            free = problem.free_dofs
            g[free] += kg * u[free]
        else:
            g += kg * (u * free_mask)
    return g


def grounding_energy(problem: EquilibriumProblem, u: np.ndarray, free_mask: np.ndarray | None = None) -> float:
    """½ k_g |u_f|² of the grounding springs on the free DOFs, kN·mm (0 without them).

    ``free_mask`` as in :func:`add_grounding_force` (the same value up to summation order).
    """
    kg = problem.grounding_stiffness
    if not kg:
        return 0.0
    uf = u[problem.free_dofs] if free_mask is None else u * free_mask
    return 0.5 * kg * dot(uf, uf)


def strain_energy(problem: EquilibriumProblem, u: np.ndarray) -> float:
    """Σ_b κ_b U(δ_b) + grounding-spring energy, kN·mm (excludes the work of applied forces)."""
    return float(np.sum(bond_energies(problem, bond_state(problem, u)))) + grounding_energy(problem, u)


def total_potential(problem: EquilibriumProblem, u: np.ndarray) -> float:
    """Π(u) = strain energy − f_ext·u, kN·mm."""
    return strain_energy(problem, u) - float(problem.applied_forces @ u)


def internal_forces(problem: EquilibriumProblem, u: np.ndarray) -> np.ndarray:
    """(2N,) ∂(strain energy)/∂u, kN, including grounding springs on free DOFs."""
    state = bond_state(problem, u)
    return add_grounding_force(problem, u, scatter_bond_forces(problem, state, bond_forces(problem, state)))


def residual(problem: EquilibriumProblem, u: np.ndarray) -> np.ndarray:
    """(2N,) out-of-balance force ∂Π/∂u = g(u) − f_ext, kN; zero on free DOFs at equilibrium."""
    return internal_forces(problem, u) - problem.applied_forces
