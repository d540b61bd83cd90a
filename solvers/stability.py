"""Stability certificate of an equilibrium state: the inertia of the true tangent there.

A state u is a stable minimum of Π when the true tangent K = ∂²Π/∂u_f² on the free DOFs
(every bond block unprojected, F/L < 0 included, grounding springs included) has no negative
eigenvalue. :func:`certify` counts the eigenvalues below −tol and estimates the smallest one
with its mode:

1. assemble K at u on the workspace's pattern, into a matrix object of its own;
2. tol = ``relative_tolerance`` × max_i K_ii (kN/mm);
3. a Cholesky factorisation of K + tol·I (:class:`~solvers.linalg.Cholmod`, supernodal LLᵀ or,
   up to SIMPLICIAL_MAX_DOFS rows, simplicial LDLᵀ): positive pivots exactly when no eigenvalue
   is below −tol (method "cholesky-shift", the common case, about the cost of one Newton
   factorisation);
4. otherwise the negative pivots of a simplicial LDLᵀ of K + tol·I without pivoting (step 3's
   own where it was simplicial, else one more): by Sylvester's law of inertia their number is
   the number of eigenvalues of K below −tol (method "ldlt"; CHOLMOD's simplicial LDLᵀ accepts
   indefinite matrices and only stops on an exactly zero pivot, when the shift is nudged);
5. the smallest eigenpair: dense ``eigh`` up to :data:`DENSE_LIMIT` free DOFs; above it, the
   smallest Ritz pair of K on a :data:`KRYLOV_STEPS`-dimensional Krylov space of (K + c·I)⁻¹
   (shift-invert Lanczos with full reorthogonalisation), using step 3's factorisation of the
   positive-definite K + c·I: c = tol for a stable state (that factor exists already); for an
   unstable one c is bracketed by bisection on whether K + c·I factors, to |λ_min| < c ≤
   4 × a shift that failed. The value is a Rayleigh quotient, so an upper bound of λ_min:
   converged (to ~1e-10 relative in the measurements) when λ_min stands apart on the scale of
   c, as a real instability or a stable solid structure does; inside the cluster of void
   eigenvalues at the bottom of a stable void-heavy spectrum it is only within about tol of
   λ_min, and its mode is a mixture of void-particle motions. A stable state's estimate stops
   once its Lanczos residual is :data:`STOP_RESIDUAL` × max K_ii (its mode is only reported):
   on the ten paper runs' uniform designs that is 6–14 of the 19 solves at their own size and
   7–13 at 89,874 particles, the value within 2e-10 (relative) of the full space's, while the
   main job's void-heavy final design never meets it and takes all of them
   (``benchmarks/bench_certificate.py``). An
   unstable state's mode starts the snap, so it always takes the full space: trajectories do
   not depend on the stop.

The tolerance. Void (χ = 1e-3: κ = 1e-12 between void particles, 1e-6 between void and
solid) and weak bonds on their force plateau (k = k0 sech²(aδ) ≈ 0) put thousands of
eigenvalues near zero: on the main job's final design (5292 free DOFs, weak, u = 0.4 mm),
max K_ii ≈ 300 kN/mm, λ_max ≈ 572, λ_min = 3.1e-13 (dense eigh), ~1700 eigenvalues below
3e-10 and ~3100 below 3e-8, and the pivots of an unshifted LDLᵀ span |D|min/|D|max =
5.7e-14 to 1.6e-13 for its Newton states (one increment; increments of 0.1, 0.05, and every
state of the 0.05 path), none of them negative. That is at CHOLMOD's round-off
(eps × max K_ii ≈ 7e-14 kN/mm): an unshifted LLᵀ may fail there, which is not a verdict.
Void regions can also carry genuinely negative curvature of no consequence: on 30 × 12
versions of the same case, the optimiser's designs have up to ~100 eigenvalues between
−5e-11 kN/mm and 0 (dense, reproducible, ≈ −2e-13 × max K_ii), and a void particle pressed
by bonds on the compressive plateau is bounded by χ_min²·F_plateau/L ≈ 2.5e-7 kN/mm per bond
(≲ 1e-9 × max K_ii). A real instability of solid or grey material is of the order of κF/L of
its bonds: 1e-3 to 1e-1 kN/mm for solid (a strut past its Euler load, the von Mises truss
between its limit points, the main job's design under a uniform 0.05 % and 0.3 % compression:
λ_min = −1.4e-3 and −3.1e-2 kN/mm), 2.5e-5 kN/mm for χ = 0.1 on the plateau. The default, 1e-8 × max K_ii
(≈ 3e-6 kN/mm on the paper's scenes), sits between: 4·10⁷ × the round-off, 10⁵ × the void
negatives measured, ≳ 4 × the void-bond bound, and below grey material down to χ ≈ 0.06. It
is blind only to states within ~1e-8 (relative) of a critical point, which path-following
locates by bisection anyway. The tolerance scales with the design: a uniform grey start
(χ = 0.25) has max K_ii ≈ 1 kN/mm, so tol ≈ 1e-8 kN/mm.

The factorisations use the workspace's backends under names of their own (:data:`LLT_BACKEND`,
:data:`LDLT_BACKEND`), so their symbolic analyses are reused from call to call and Newton's
own factor is never touched.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from .assembly import Workspace, block_coefficients
from .bonds import bond_forces, bond_state
from .linalg import Cholmod, NotPositiveDefinite
from .problem import EquilibriumProblem

DEFAULT_RELATIVE_TOLERANCE = 1e-8  # × the largest diagonal entry of the true tangent
DENSE_LIMIT = 64  # free DOFs up to which the smallest eigenpair comes from a dense eigh
LLT_BACKEND = "cholmod-certificate"
LDLT_BACKEND = "cholmod-certificate-ldlt"
KRYLOV_STEPS = 20  # solves of the smallest-eigenpair estimate above DENSE_LIMIT, at most
STOP_RESIDUAL = 1e-10  # × max K_ii: a stable state's estimate stops at this Lanczos residual
_BRACKET_RATIO = 4.0  # an unstable state's shift c is bracketed to |λ_min| < c ≤ 4·(bracket's lower end)


@dataclass(frozen=True)
class StabilityCertificate:
    """Inertia of the true tangent at one state, and its smallest eigenpair.

    ``stable``: True when no eigenvalue is below −``tolerance``, False when at least one is,
    None when not checked. ``negative_eigenvalues``: how many are below −``tolerance``
    (Sylvester's count of K + tolerance·I). ``min_eigenvalue`` (kN/mm) and ``mode`` ((2N,),
    zero on constrained DOFs, largest nodal displacement 1, oriented as _normalised_mode says):
    the smallest eigenpair, None when not estimated. ``method``: "cholesky-shift" (the
    shifted LLᵀ existed), "ldlt" (negative pivots counted), "no-free-dofs", "non-finite"
    (the tangent has NaN/inf entries: not checked), "not-checked".
    """

    stable: bool | None
    negative_eigenvalues: int | None
    min_eigenvalue: float | None
    mode: np.ndarray | None = field(repr=False)
    tolerance: float = 0.0
    method: str = "not-checked"
    seconds: float = 0.0

    def to_dict(self) -> dict:
        """JSON-friendly fields (plain Python numbers, no mode array)."""
        return {
            "stable": self.stable,
            "negative_eigenvalues": self.negative_eigenvalues,
            "min_eigenvalue": None if self.min_eigenvalue is None else float(self.min_eigenvalue),
            "tolerance": float(self.tolerance),
            "method": self.method,
            "seconds": float(self.seconds),
        }


NOT_CHECKED = StabilityCertificate(stable=None, negative_eigenvalues=None, min_eigenvalue=None, mode=None,
                                   tolerance=0.0, method="not-checked")


def certify(problem: EquilibriumProblem, u: np.ndarray, *, workspace: Workspace | None = None,
            estimate_eigenvalue: bool = True, relative_tolerance: float = DEFAULT_RELATIVE_TOLERANCE,
            llt: Cholmod | None = None) -> StabilityCertificate:
    """Stability certificate of displacement state ``u`` ((2N,) or (N, 2), mm) of ``problem``.

    ``workspace`` (of the problem's pattern) keeps the certificate's factorisations' symbolic
    analyses between calls; ``estimate_eigenvalue=False`` gives the inertia only (one
    factorisation when stable). ``llt``: a CHOLMOD backend of the same pattern to
    factor on instead of the certificate's own (a finished Newton solve's, so that one factor,
    not two, is held: at 10⁶ particles each is ~2 GB); its factor is overwritten. See the
    module docstring for the method and the tolerance.
    """
    t0 = time.perf_counter()
    u = np.asarray(u, dtype=float).ravel()
    if u.shape != (problem.n_dofs,):
        raise ValueError(f"u has {u.size} entries; the problem has {problem.n_dofs} DOFs")
    if not relative_tolerance > 0:
        raise ValueError(f"relative_tolerance = {relative_tolerance!r} must be > 0")
    free = problem.free_dofs
    n = len(free)
    if n == 0:
        return StabilityCertificate(True, 0, None, None, 0.0, "no-free-dofs", time.perf_counter() - t0)
    if workspace is None:
        workspace = Workspace(problem)
    else:
        workspace.check(problem)

    matrix, diagonal = true_tangent(workspace, problem, u)
    if not np.all(np.isfinite(matrix.data)):
        return StabilityCertificate(None, None, None, None, 0.0, "non-finite", time.perf_counter() - t0)
    scale = float(np.max(np.abs(diagonal)))
    tolerance = relative_tolerance * scale if scale > 0 else float(np.finfo(float).tiny)

    if llt is None:
        llt = workspace.backend(LLT_BACKEND, lambda name: Cholmod())
    try:
        llt.factorize(matrix, shift=tolerance)
        negatives, method = 0, "cholesky-shift"
    except NotPositiveDefinite:
        negatives = llt.negative_pivots()  # a simplicial factor's pivots count them already
        if negatives is None:
            negatives = _count_negative_pivots(workspace, matrix, tolerance)
        method = "ldlt"

    value = mode = None
    if estimate_eigenvalue:
        value, vector = _smallest_eigenpair(matrix, llt, tolerance, negatives, scale)
        if vector is not None:
            mode = np.zeros(problem.n_dofs)
            mode[free] = vector
            mode = _normalised_mode(mode)
    return StabilityCertificate(negatives == 0, int(negatives), value, mode, float(tolerance), method,
                                time.perf_counter() - t0)


# --- pieces ----------------------------------------------------------------------------------

def true_tangent(workspace: Workspace, problem: EquilibriumProblem, u: np.ndarray):
    """(lower-triangle CSC of the true tangent at ``u`` (2N,), its diagonal), kN/mm: every bond
    block unprojected, grounding springs included; the matrix the certificate factors."""
    state = bond_state(problem, u)
    return _lower_tangent(workspace, problem,
                          block_coefficients(problem, state, bond_forces(problem, state), projected=False))


def _lower_tangent(workspace: Workspace, problem: EquilibriumProblem, coefficients):
    """(lower-triangle CSC of the true tangent, its diagonal), a matrix object of its own."""
    indptr, indices, scatter, diagonal_slots = workspace.assembler.pattern("lower")
    a, b, c = coefficients
    data = scatter @ np.concatenate([a, b, c, [float(problem.grounding_stiffness)]])
    n = workspace.assembler.n_free
    matrix = sp.csc_matrix((data, indices, indptr), shape=(n, n), copy=False)
    matrix.has_sorted_indices = True
    return matrix, data[diagonal_slots]


def _count_negative_pivots(workspace: Workspace, matrix: sp.csc_matrix, tolerance: float) -> int:
    """Negative pivots of a simplicial LDLᵀ of matrix + tolerance·I (the workspace's own backend)."""
    ldlt = workspace.backend(LDLT_BACKEND, lambda name: Cholmod(mode="simplicial"))
    shift = tolerance
    for _ in range(4):  # an exactly zero pivot at this shift stops CHOLMOD without pivots: nudge it
        try:
            ldlt.factorize(matrix, shift=shift)
            return 0
        except NotPositiveDefinite:
            negatives = ldlt.negative_pivots()
            if negatives is not None:
                return negatives
        shift *= 1.0 + 1e-6
    raise NotPositiveDefinite("CHOLMOD LDLt: zero pivots at every nudged shift")


def _smallest_eigenpair(matrix, llt, tolerance, negatives, scale):
    """(λ_min, its eigenvector on the free DOFs) of the true tangent, (None, None) if not found."""
    n = matrix.shape[0]
    if n <= DENSE_LIMIT:
        lower = matrix.toarray()
        dense = lower + np.tril(lower, -1).T
        values, vectors = scipy.linalg.eigh(dense, subset_by_index=[0, 0])
        return float(values[0]), vectors[:, 0]
    if negatives == 0 and llt.ready:  # K + tol·I is factored already; the mode of a stable state is not used
        return _shift_invert(matrix, llt, tolerance, stop_residual=STOP_RESIDUAL * scale)
    shift = _bracket_shift(llt, matrix, tolerance, scale)
    if shift is None:
        return None, None
    return _shift_invert(matrix, llt, shift)


def _bracket_shift(llt, matrix, lower: float, scale: float):
    """A shift c at which K + c·I is factored (left in ``llt``), with c ≤ 4 × a shift at which
    it is not, so |λ_min| < c ≤ 4|λ_min|: bisection in log c from ``lower`` (a shift that failed)
    to the Gershgorin bound (largest absolute row sum of K), above which K + c·I is positive
    definite. None if even that does not factor (round-off)."""
    full = matrix + sp.tril(matrix, -1).T
    gershgorin = float(np.max(np.asarray(abs(full).sum(axis=1)).ravel()))
    upper = 1.01 * max(gershgorin, scale) + lower
    while upper > _BRACKET_RATIO * lower:
        middle = np.sqrt(lower * upper)
        try:
            llt.factorize(matrix, shift=middle)
        except NotPositiveDefinite:
            lower = middle
        else:
            upper = middle
    try:
        llt.factorize(matrix, shift=upper)
    except NotPositiveDefinite:  # round-off at the Gershgorin end: give up the estimate
        return None
    return upper


def _shift_invert(matrix, llt, shift, steps=KRYLOV_STEPS, stop_residual=None):
    """Smallest Ritz pair of K on the Krylov space of (K + c·I)⁻¹ (shift-invert Lanczos).

    Full reorthogonalisation, at most ``steps`` solves: the Ritz value is a Rayleigh quotient of
    K, so an upper bound of λ_min, converged where λ_min stands apart from the rest of the
    spectrum on the scale of c (an instability, a solid stable structure) and within about c of
    it inside a cluster at the bottom of the spectrum (void). ``stop_residual`` (kN/mm): stop as
    soon as the Lanczos pair (μ, y) of A = (K + c·I)⁻¹ (largest eigenpair of T = VᵀAV, from the
    Gram–Schmidt coefficients) makes ‖K y − θ y‖ ≤ this, θ = 1/μ − c, which puts an eigenvalue
    of K within it of θ; by A V = V T + ρ v e_kᵀ that residual is |ρ s_k|/μ · ‖(K + c·I) v‖, one
    vector norm per step. Returned is still the Rayleigh–Ritz pair of K on the space (θ_RR ≤
    θ). None: always ``steps`` solves (the states whose mode is used, so that their snaps do not
    move with the test). Products and projections use einsum and CHOLMOD, not numpy's BLAS (its
    threads fight CHOLMOD's).
    """
    n = matrix.shape[0]
    diagonal = matrix.diagonal()
    upper = matrix.T.tocsr()  # the strictly upper part's products through the transposed lower triangle

    def product(x):
        return matrix @ x + upper @ x - diagonal * x

    steps = min(steps, n)
    basis, images = np.empty((steps, n)), np.empty((steps, n))
    hessenberg = np.zeros((steps, steps))  # column j: A·basis[j] in the basis (Gram–Schmidt's coefficients)
    x = 1.0 + 0.1 * np.random.default_rng(0).standard_normal(n)
    size = 0
    for k in range(steps):
        if k:
            x = llt.solve(basis[k - 1])
        before = float(np.sqrt(np.einsum("i,i->", x, x)))
        for _ in range(2):  # classical Gram–Schmidt, twice
            coefficients = np.einsum("kn,n->k", basis[:k], x)
            x = x - np.einsum("k,kn->n", coefficients, basis[:k])
            if k:
                hessenberg[:k, k - 1] += coefficients
        norm = float(np.sqrt(np.einsum("i,i->", x, x)))
        if not (norm > 1e-10 * before and np.isfinite(norm)):
            break  # an invariant subspace: the Krylov space is complete
        basis[k] = x / norm
        images[k] = product(basis[k])
        size = k + 1
        if stop_residual is not None and 1 < size < steps:
            hessenberg[k, k - 1] = norm
            if _lanczos_residual(hessenberg[:k, :k], norm, images[k] + shift * basis[k]) <= stop_residual:
                break
    basis, images = basis[:size], images[:size]
    value, weights = _lowest_ritz(np.einsum("kn,ln->kl", basis, images))
    return value, np.einsum("k,kn->n", weights, basis)


def _lanczos_residual(tridiagonal: np.ndarray, rho: float, shifted_image: np.ndarray) -> float:
    """‖K y − (1/μ − c) y‖ of the largest Lanczos pair (μ, y = V s) of A = (K + c·I)⁻¹, from
    T = VᵀAV (symmetrised), ρ = T's next subdiagonal entry and (K + c·I) v of the next vector."""
    values, vectors = scipy.linalg.eigh(0.5 * (tridiagonal + tridiagonal.T))
    mu = float(values[-1])
    if not mu > 0:
        return np.inf
    return abs(rho * float(vectors[-1, -1])) / mu * float(np.sqrt(np.einsum("i,i->", shifted_image, shifted_image)))


def _lowest_ritz(projected: np.ndarray):
    """(smallest eigenvalue, its unit eigenvector) of the projected matrix (symmetrised)."""
    values, vectors = scipy.linalg.eigh(0.5 * (projected + projected.T))
    return float(values[0]), vectors[:, 0]


def _normalised_mode(mode: np.ndarray) -> np.ndarray:
    """``mode`` scaled to largest nodal displacement 1 and oriented canonically: its projection
    on the DOF-index ramp g_i = (i + 1)/n positive (its largest entry positive where that
    projection vanishes). A mirror-symmetric scene has tied largest entries at mirror DOFs,
    which round-off would pick between; the ramp is not mirror-symmetric, so the orientation
    is a property of the mode."""
    nodal = np.hypot(mode[0::2], mode[1::2])
    largest = float(np.max(nodal))
    if not largest > 0:
        return mode
    mode = mode / largest
    ramp = np.arange(1, len(mode) + 1) / len(mode)
    projection = float(np.einsum("i,i->", ramp, mode))
    if abs(projection) > 1e-8 * float(np.einsum("i,i->", ramp, np.abs(mode))):
        return mode if projection > 0 else -mode
    return -mode if mode[int(np.argmax(np.abs(mode)))] < 0 else mode
