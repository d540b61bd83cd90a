"""Sparse tangent stiffness on the free DOFs, with its sparsity pattern fixed per scene.

Bond b = (i, j) with current unit vector n, current length L, elongation δ and scale κ has
the 2×2 block (DOFs 2i, 2i+1 against 2j, 2j+1 enter as [[B, −B], [−B, B]]):

    B_b = κ_b [ k(δ) n nᵀ + (F(δ)/L)(I − n nᵀ) ]     geometric nonlinearity on
    B_b = κ_b k(δ) n0 n0ᵀ                            geometric nonlinearity off

``projected=True`` clips each block to positive semi-definite (k ≥ 0, F/L ≥ 0), so the
assembled matrix is PSD and a Newton step with it is a descent direction; a fraction
τ ∈ (0, 1) clips only that fraction of the negative parts.

Like top88, everything that depends only on the pattern (which bonds, which DOFs are free)
is computed once in :class:`TangentAssembler`: the CSC structure and a sparse scatter
operator S from the three distinct block entries (a, b, c) of every bond, plus the
grounding spring, to the CSC data array. A tangent is then ``data = S @ coefficients``:
one vectorised pass, no Python loop over bonds. :class:`Workspace` holds one
assembler (and the backends with its symbolic factorisation) for a caller to reuse across
every design of an optimisation (same bonds, same supports, other κ) and every Newton iteration.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .bonds import BondState, add_grounding_force, scatter_ends
from .problem import EquilibriumProblem

TRIANGLES = ("lower", "full")


def block_coefficients(problem: EquilibriumProblem, state: BondState, tension: np.ndarray | None = None,
                       stiffness: np.ndarray | None = None, projected: bool | float = False):
    """The distinct entries (a, b, c) of every bond block B_b = [[a, b], [b, c]] (kN/mm).

    ``tension`` (κF, kN) and ``stiffness`` (k without κ, kN/mm) may be passed when the caller
    already has them at this state. ``projected=True`` clips the block to PSD (k ≥ 0, F/L ≥ 0);
    a fraction τ in [0, 1] clips partially: the negative parts of k and F/L are scaled by 1 − τ
    (τ = 0 is the true tangent, τ = 1 the projected one).
    """
    tau = float(projected)
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"projected = {projected!r} must be a bool or a fraction in [0, 1]")
    kappa = problem.kappa
    k = problem.potential.stiffness(state.delta) if stiffness is None else stiffness
    if tau:
        k = _clip_negative(k, tau)
    axial = kappa * k
    n = state.direction
    nx, ny = n[:, 0], n[:, 1]
    if not problem.geometric_nonlinearity:
        return axial * nx * nx, axial * nx * ny, axial * ny * ny
    t = (problem.kappa * problem.potential.force(state.delta) if tension is None else tension) / state.length
    if tau:
        t = _clip_negative(t, tau)
    # k n nᵀ + t (I − n nᵀ) = t I + (k − t) n nᵀ
    along = axial - t
    return t + along * nx * nx, along * nx * ny, t + along * ny * ny


def _clip_negative(values: np.ndarray, tau: float) -> np.ndarray:
    if tau >= 1.0:
        return np.maximum(values, 0.0)
    return np.where(values < 0, (1.0 - tau) * values, values)


def needs_projection(problem: EquilibriumProblem, state: BondState, tension: np.ndarray,
                     stiffness: np.ndarray) -> bool:
    """True when some bond block is indefinite, so projecting changes the tangent."""
    if np.any(stiffness < 0):
        return True
    return bool(problem.geometric_nonlinearity and np.any(tension < 0))


class TangentAssembler:
    """Free-DOF tangent for one pattern (bonds, particle count, free DOFs), refilled per call.

    Build it once per scene; :meth:`matrix` returns a CSC matrix whose structure (indptr,
    indices) is shared between calls and whose data is refilled. ``triangle="lower"`` is
    what CHOLMOD reads (it only uses the lower triangle); ``"full"`` is the whole symmetric
    matrix (SuperLU, products, tests). Every free DOF has a diagonal entry, even where no
    bond reaches it.
    """

    def __init__(self, bonds: np.ndarray, n_particles: int, free_dofs: np.ndarray):
        self.bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
        self.n_particles = int(n_particles)
        self.free_dofs = np.asarray(free_dofs, dtype=np.int64).ravel()
        self.n_free = len(self.free_dofs)
        self.n_bonds = len(self.bonds)
        self._patterns: dict[str, tuple] = {}
        self._matrices: dict[str, sp.csc_matrix] = {}

    # --- pattern (once) ----------------------------------------------------------------------

    def _build_pattern(self, triangle: str):
        if triangle not in TRIANGLES:
            raise ValueError(f"triangle {triangle!r} must be one of {TRIANGLES}")
        m, nf = self.n_bonds, self.n_free
        free_index = np.full(2 * self.n_particles, -1, dtype=np.int32)  # 32-bit contributions: half the memory
        free_index[self.free_dofs] = np.arange(nf)
        ends = np.stack([2 * self.bonds[:, 0], 2 * self.bonds[:, 0] + 1,
                         2 * self.bonds[:, 1], 2 * self.bonds[:, 1] + 1], axis=1)  # (M, 4) local DOFs
        local = free_index[ends]
        rows, cols, coef, sign = [], [], [], []
        bond_ids = np.arange(m, dtype=np.int32 if 3 * m + 1 < 2**31 else np.int64)
        for p in range(4):
            for q in range(4):
                r, c = local[:, p], local[:, q]
                keep = (r >= 0) & (c >= 0)
                if triangle == "lower":
                    keep &= r >= c
                component = (p % 2) + (q % 2)  # 0: a (xx), 1: b (xy), 2: c (yy)
                rows.append(r[keep])
                cols.append(c[keep])
                coef.append(component * m + bond_ids[keep])
                sign.append(np.full(int(keep.sum()), 1 if (p < 2) == (q < 2) else -1, dtype=np.int8))
        diag = np.arange(nf, dtype=np.int32)
        rows.append(diag)
        cols.append(diag)
        coef.append(np.full(nf, 3 * m, dtype=bond_ids.dtype))  # grounding spring slot
        sign.append(np.ones(nf, dtype=np.int8))
        key = np.concatenate(cols).astype(np.int64) * nf + np.concatenate(rows)  # CSC order: by column, then row
        del rows, cols  # at 10⁶ particles each contribution array is ~250 MB: keep few alive at once
        order = np.argsort(key, kind="stable")
        key = key[order]
        first = np.r_[True, key[1:] != key[:-1]]
        unique_key = key[first]
        del key
        counts = np.diff(np.r_[np.flatnonzero(first), len(first)])  # contributions per CSC data position
        del first
        indices = (unique_key % nf).astype(np.int32) if nf else np.zeros(0, np.int32)
        col_of = unique_key // nf if nf else np.zeros(0, np.int64)
        del unique_key
        indptr = np.zeros(nf + 1, dtype=np.int32)
        np.cumsum(np.bincount(col_of, minlength=nf), out=indptr[1:])
        # the scatter operator S (data position × bond coefficient), its rows already in order
        scatter_indptr = np.zeros(len(indices) + 1, dtype=np.int64)
        np.cumsum(counts, out=scatter_indptr[1:])
        data = np.concatenate(sign)[order].astype(float)
        scatter = sp.csr_matrix((data, np.concatenate(coef)[order], scatter_indptr), shape=(len(indices), 3 * m + 1))
        del order
        scatter.sum_duplicates()
        diagonal_slots = np.flatnonzero(indices == col_of)
        self._patterns[triangle] = (indptr, indices, scatter, diagonal_slots)
        matrix = sp.csc_matrix((np.zeros(len(indices)), indices, indptr), shape=(nf, nf))
        matrix.has_sorted_indices = True
        self._matrices[triangle] = matrix

    def pattern(self, triangle: str = "lower"):
        """(indptr, indices, scatter operator S, positions of the diagonal in the data array)."""
        if triangle not in self._patterns:
            self._build_pattern(triangle)
        return self._patterns[triangle]

    def csc(self, triangle: str = "lower") -> sp.csc_matrix:
        """The CSC matrix object that :meth:`fill` refills (its structure never changes)."""
        self.pattern(triangle)
        return self._matrices[triangle]

    @property
    def nnz(self) -> int:
        return len(self.pattern("lower")[1])

    # --- refill (every call) ------------------------------------------------------------------

    def fill(self, coefficients, grounding_stiffness: float = 0.0, triangle: str = "lower") -> sp.csc_matrix:
        """CSC tangent from block coefficients (a, b, c), each (M,), plus the grounding spring.

        The returned matrix object and its index arrays are reused by later calls: copy it to
        keep one.
        """
        scatter = self.pattern(triangle)[2]
        a, b, c = coefficients
        values = np.concatenate([a, b, c, [float(grounding_stiffness)]])
        matrix = self._matrices[triangle]
        matrix.data = scatter @ values
        return matrix

    def matrix(self, problem: EquilibriumProblem, state: BondState, *, projected: bool = False,
               tension: np.ndarray | None = None, stiffness: np.ndarray | None = None,
               triangle: str = "lower") -> sp.csc_matrix:
        """Free-DOF tangent ∂²Π/∂u_f² of ``problem`` at bond state ``state`` (kN/mm)."""
        self.check(problem)
        coefficients = block_coefficients(problem, state, tension, stiffness, projected)
        return self.fill(coefficients, problem.grounding_stiffness, triangle)

    def check(self, problem: EquilibriumProblem):
        if not self.matches(problem):
            raise ValueError("TangentAssembler: the problem's bonds or free DOFs differ from this pattern")

    def matches(self, problem: EquilibriumProblem) -> bool:
        if problem.n_particles != self.n_particles or problem.bonds.shape != self.bonds.shape:
            return False
        if not _same_memory(problem.bonds, self.bonds) and not np.array_equal(problem.bonds, self.bonds):
            return False
        return np.array_equal(problem.free_dofs, self.free_dofs)


def tangent_product(problem: EquilibriumProblem, coefficients, v: np.ndarray) -> np.ndarray:
    """(2N,) K v over ALL DOFs, matrix-free from the bond blocks (a, b, c) (kN).

    Used for K_fp Δu_p (the load a prescribed-displacement increment puts on the free DOFs)
    without assembling the coupling block. Grounding springs act on free DOFs only.
    """
    a, b, c = coefficients
    i, j = problem.bonds[:, 0], problem.bonds[:, 1]
    vv = v.reshape(-1, 2)
    dv = vv[j] - vv[i]
    wx = a * dv[:, 0] + b * dv[:, 1]
    wy = b * dv[:, 0] + c * dv[:, 1]
    return add_grounding_force(problem, v, scatter_ends(i, j, problem.n_particles, wx, wy))


def _same_memory(x: np.ndarray, y: np.ndarray) -> bool:
    ax, ay = x.__array_interface__, y.__array_interface__
    return ax["data"] == ay["data"] and ax["shape"] == ay["shape"] and ax["strides"] == ay["strides"]


# --- workspace: what the solves of one scene share ----------------------------------------------

class Workspace:
    """The assembler of one (bonds, free DOFs) pattern and the linear-solver backends that hold
    its symbolic factorisation. Create it once per scene (the optimiser does) and pass it to
    ``newton.solve(workspace=...)``: every design (other κ) and every Newton iteration then
    reuses one pattern and one symbolic analysis."""

    def __init__(self, problem: EquilibriumProblem):
        self.assembler = TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
        self._backends: dict[str, object] = {}

    def check(self, problem: EquilibriumProblem) -> None:
        """ValueError unless ``problem`` has this workspace's pattern."""
        self.assembler.check(problem)

    def backend(self, name: str, make):
        """The backend called ``name``, made by ``make(name)`` on first use."""
        if name not in self._backends:
            self._backends[name] = make(name)
        return self._backends[name]

    def backend_counters(self, name: str) -> dict:
        """The counters of backend ``name`` ({} while it has not been made)."""
        backend = self._backends.get(name)
        return dict(backend.counters()) if backend is not None else {}
