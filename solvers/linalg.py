"""Linear-algebra backends for symmetric positive-definite tangents: small objects, chosen by name.

A backend factors a sparse symmetric matrix and solves with the factor. It keeps the
symbolic analysis (fill-reducing ordering) of the last pattern and only refactors the
numbers when the pattern repeats, counts factorisations and solves, and raises
:class:`NotPositiveDefinite` naming the failing column when the matrix is not positive
definite, which Newton uses to switch to the projected tangent. :func:`describe_dof` maps
that column back to a particle and a direction.

- :class:`Cholmod`: scikit-sparse's CHOLMOD (reads the lower triangle): simplicial LDLᵀ up to
  :data:`SIMPLICIAL_MAX_DOFS` rows, supernodal LLᵀ above (``mode="auto"``).
- :class:`SuperLU`: scipy's SuperLU in symmetric mode without pivoting, so that the signs of
  U's diagonal are the inertia of the matrix (Sylvester); for comparison.
"""
from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp

# Cholmod(mode="auto") factors matrices up to this many rows simplicially (LDLᵀ), larger ones
# supernodally: on the three_support_top tangents simplicial took 0.56-0.66x the supernodal
# time up to 4,780 particles (9,500 rows), 0.84x at 10,770 and 1.08-1.33x from 19,160 on
# (benchmarks/README.md, bench_ordering.py --modes supernodal simplicial), with CHOLMOD's OpenMP
# threads on (before load_cholmod); without them supernodal was the faster from 2,685 particles on
# in one run (the same entry): the limit is to be remeasured.
SIMPLICIAL_MAX_DOFS = 10_000
OPENMP_THREAD_LIMIT = "1"  # OMP_THREAD_LIMIT set before CHOLMOD loads libgomp, unless already set (load_cholmod)


def load_cholmod():
    """scikit-sparse's ``cholmod`` module, imported with OpenMP held to one thread unless the user chose.

    CHOLMOD 3.0 (Debian 12's SuiteSparse 5.12) runs two small loops of every large supernode of a
    supernodal factorisation (scattering row indices, clearing its update matrix) in OpenMP regions
    of CHOLMOD_OMP_NUM_THREADS = 4 threads, a compile-time constant that OMP_NUM_THREADS does not
    lower. On 2 cores the threads' spinning and futex waits slowed a factorisation at 29,950
    particles 2.4×, a continuation analysis there and a path at 10,770 particles 1.75×
    (benchmarks/bench_openmp.py; benchmarks/README.md, "CHOLMOD is loaded with
    OMP_THREAD_LIMIT=1"). Simplicial factorisations have no such region. OMP_THREAD_LIMIT caps
    those regions; libgomp reads it once, when it is first loaded (by this import, in a process that
    has not loaded it for something else), so it is set here, only where the environment has no
    value. The loops move no numbers: the factor is the same bit for bit. It also caps any other
    OpenMP code in the process; set OMP_THREAD_LIMIT yourself to choose otherwise.
    """
    os.environ.setdefault("OMP_THREAD_LIMIT", OPENMP_THREAD_LIMIT)
    from sksparse import cholmod

    return cholmod


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """a·b of 1-D arrays without BLAS.

    numpy's bundled OpenBLAS and the system OpenBLAS that CHOLMOD links each keep a thread
    pool; on 2 cores their spinning threads slow factorisations and solves several-fold, and a
    BLAS dot above ~10^4 entries stalls when the other core is busy (benchmarks/README.md).
    """
    return float(np.einsum("i,i->", a, b))


class NotPositiveDefinite(Exception):
    """The matrix is not (numerically) positive definite; ``column`` is a row/column of it."""

    def __init__(self, message: str, column: int | None = None):
        super().__init__(message)
        self.column = column


def describe_dof(free_dofs: np.ndarray, column: int | None) -> dict:
    """{"column", "dof", "particle", "direction"} of free-DOF column ``column``."""
    if column is None or not 0 <= column < len(free_dofs):
        return {"column": column, "dof": None, "particle": None, "direction": None}
    dof = int(free_dofs[column])
    return {"column": int(column), "dof": dof, "particle": dof // 2, "direction": "xy"[dof % 2]}


class _Backend:
    name = ""
    triangle = "full"  # which part of the symmetric matrix the backend reads

    def __init__(self):
        self.factorisations = 0  # numeric factorisations attempted
        self.failed_factorisations = 0
        self.solves = 0
        self.analyses = 0  # symbolic analyses (orderings)
        self._indptr = None
        self._indices = None

    def counters(self) -> dict:
        return {"factorisations": self.factorisations, "failed_factorisations": self.failed_factorisations,
                "solves": self.solves, "analyses": self.analyses}

    @property
    def ready(self) -> bool:
        """True when a numeric factorisation is held and solve() can be called."""
        return False

    def _same_pattern(self, matrix) -> bool:
        if self._indices is None:
            return False
        if matrix.indices is self._indices and matrix.indptr is self._indptr:
            return True
        return (matrix.shape[0] + 1 == len(self._indptr) and np.array_equal(matrix.indptr, self._indptr)
                and np.array_equal(matrix.indices, self._indices))

    def _remember_pattern(self, matrix):
        self._indptr, self._indices = matrix.indptr, matrix.indices

    def factorize(self, matrix: sp.csc_matrix, shift: float = 0.0):  # pragma: no cover - interface
        raise NotImplementedError

    def solve(self, rhs: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


class Cholmod(_Backend):
    """CHOLMOD (scikit-sparse): symbolic analysis once per pattern, numeric refactorisation per call.

    ``mode="supernodal"`` is an LLᵀ factorisation that stops at the first non-positive pivot;
    in "simplicial" mode CHOLMOD computes LDLᵀ and the signs of D are checked instead (the
    pivots stay readable after a failure: :meth:`negative_pivots`). ``"auto"`` (default) is
    simplicial up to :data:`SIMPLICIAL_MAX_DOFS` rows, supernodal above; ``factor_mode`` says
    which the current pattern uses.
    """

    name = "cholmod"
    triangle = "lower"
    MODES = ("auto", "supernodal", "simplicial")

    def __init__(self, mode: str = "auto", ordering_method: str = "default"):
        super().__init__()
        cholmod = load_cholmod()  # imported here so SuperLU works without it

        if mode not in self.MODES:
            raise ValueError(f"Cholmod mode {mode!r} is unknown; allowed: {', '.join(self.MODES)}")
        self._cholmod = cholmod
        self.mode = mode
        self.ordering_method = ordering_method
        self.factor_mode = None  # "supernodal" or "simplicial" once a pattern is analysed
        self._factor = None
        self._ok = False
        self._pivots = None  # D of the last simplicial factorisation, failed or not

    def factorize(self, matrix: sp.csc_matrix, shift: float = 0.0):
        """Factor matrix + shift·I; raises NotPositiveDefinite (column in the matrix's numbering)."""
        cholmod = self._cholmod
        if self._factor is None or not self._same_pattern(matrix):
            self.factor_mode = self.mode if self.mode != "auto" else (
                "simplicial" if matrix.shape[0] <= SIMPLICIAL_MAX_DOFS else "supernodal")
            self._factor = cholmod.analyze(matrix, mode=self.factor_mode, ordering_method=self.ordering_method)
            self.analyses += 1
            self._remember_pattern(matrix)
        self.factorisations += 1
        self._ok = False
        self._pivots = None
        try:
            self._factor.cholesky_inplace(matrix, beta=shift)
        except cholmod.CholmodNotPositiveDefiniteError as error:
            self.failed_factorisations += 1
            column = getattr(error, "column", None)
            column = int(self._factor.P()[column]) if column is not None else None
            raise NotPositiveDefinite(f"CHOLMOD: matrix not positive definite (column {column})", column) from None
        if self.factor_mode == "simplicial":
            self._pivots = d = self._factor.D()
            bad = np.flatnonzero(~(d > 0))
            if bad.size:
                self.failed_factorisations += 1
                column = int(self._factor.P()[bad[0]])
                raise NotPositiveDefinite(f"CHOLMOD: non-positive pivot (column {column})", column)
        self._ok = True

    def negative_pivots(self) -> int | None:
        """Negative pivots of the last simplicial LDLᵀ (its matrix's eigenvalues below zero, by
        Sylvester's law), None after a supernodal or an aborted factorisation."""
        return None if self._pivots is None else int(np.count_nonzero(self._pivots < 0))

    @property
    def ready(self) -> bool:
        return self._ok

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if not self._ok:
            raise RuntimeError("Cholmod.solve: no valid factorisation")
        self.solves += 1
        return self._factor.solve_A(rhs)


class SuperLU(_Backend):
    """scipy.sparse.linalg.splu, symmetric mode, no pivoting: U's diagonal gives the inertia.

    SuperLU has no separate symbolic phase in scipy, so every factorisation redoes the
    ordering; ``analyses`` counts only pattern changes.
    """

    name = "superlu"
    triangle = "full"

    def __init__(self, permc_spec: str = "MMD_AT_PLUS_A"):
        super().__init__()
        self.permc_spec = permc_spec
        self._lu = None

    def factorize(self, matrix: sp.csc_matrix, shift: float = 0.0):
        from scipy.sparse.linalg import splu

        if not self._same_pattern(matrix):
            self.analyses += 1
            self._remember_pattern(matrix)
        a = matrix if not shift else (matrix + shift * sp.identity(matrix.shape[0], format="csc")).tocsc()
        self.factorisations += 1
        self._lu = None
        try:
            lu = splu(a, permc_spec=self.permc_spec, diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        except RuntimeError as error:  # exactly singular
            self.failed_factorisations += 1
            raise NotPositiveDefinite(f"SuperLU: {error}", None) from None
        pivots = lu.U.diagonal()
        bad = np.flatnonzero(~(pivots > 0))
        if bad.size:
            self.failed_factorisations += 1
            column = int(np.argsort(lu.perm_c)[bad[0]])
            raise NotPositiveDefinite(f"SuperLU: non-positive pivot (column {column})", column)
        self._lu = lu

    @property
    def ready(self) -> bool:
        return self._lu is not None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self._lu is None:
            raise RuntimeError("SuperLU.solve: no valid factorisation")
        self.solves += 1
        return self._lu.solve(np.asarray(rhs, dtype=float))


BACKENDS = {"cholmod": Cholmod, "superlu": SuperLU}


def get_linear_solver(name_or_backend="cholmod", **options):
    """A backend instance from a name ("cholmod", "superlu") or the backend object itself."""
    if isinstance(name_or_backend, _Backend) or hasattr(name_or_backend, "factorize"):
        return name_or_backend
    if name_or_backend not in BACKENDS:
        raise ValueError(f"linear solver {name_or_backend!r} is unknown; allowed: {', '.join(BACKENDS)}")
    return BACKENDS[name_or_backend](**options)
