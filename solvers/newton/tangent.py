"""The tangent Newton steps with, and the projection policy that keeps it positive definite.

In compression with geometric nonlinearity the transverse term F/L < 0 can make the true
tangent indefinite. Then the negative parts of every bond block's k and F/L are scaled by
1 − τ (τ = 1: fully projected, k ≥ 0 and F/L ≥ 0), τ raised 0 → 0.01 → 0.1 → 1 until the
tangent factors, and relaxed by 4× after each first-try success (below 1e-3: the true
tangent, for quadratic convergence). The least modification that factors converges much
faster than a full projection (benchmarks/README.md). A tangent that does not factor even at
τ = 1 (a mechanism) gets a small diagonal shift; where Newton is to converge what L-BFGS left,
its factor preconditions CG on the unshifted tangent (:meth:`Linearisation.step`). With the
option ``nudge_true_tangent`` an indefinite true tangent is first retried as K + NUDGE·max K_ii·I
("nudged"), and a mechanism's shift is tried on the true tangent before any projection
(:meth:`Linearisation._factor_nudged`).
"""
from __future__ import annotations

import time

import numpy as np

from ..assembly import tangent_product
from ..linalg import NotPositiveDefinite, describe_dof
from .events import Failure, Monitor, dof_text
from .linesearch import largest_nodal
from .model import Model, Point

TAU_FIRST, TAU_MIN = 1e-2, 1e-3  # first partial projection after a failure; below this, true tangent
SHIFT_TAUS = (TAU_FIRST, 0.1)  # partial projections a mechanism's shift is tried on before the full one
NUDGE = 1e-10  # × the largest diagonal entry: the shift of a nudged true tangent (nudge_true_tangent)
SHIFT_CG_ITERATIONS = 5  # CG iterations on the unshifted tangent per step with a shifted factor (step)
SHIFT_CG_RTOL = 1e-3  # ... until ‖K p − rhs‖ ≤ this × ‖rhs‖ (an inexact Newton step)


class Linearisation:
    """Assembles and factors a positive-definite tangent (true, partially/fully projected, shifted)."""

    def __init__(self, model: Model, backend, monitor: Monitor):
        self.model = model
        self.backend = backend
        self.monitor = monitor
        self.seconds_factorisation = 0.0
        self.seconds_solve = 0.0
        self.tau = 0.0  # projection to start the next factorisation with
        self.modified_steps = 0  # factorisations with τ > 0 ...
        self.projected_steps = 0  # ... of which τ = 1
        self.shifted_steps = 0
        self.nudge = False  # retry an indefinite true tangent nudged before projecting it (_factor_nudged)
        self.nudged_steps = 0
        self.trust_factorisations = 0  # factorisations of K + σI for a capped step (iteration._trust_step)
        self.shift_cg = False  # CG on the unshifted tangent where the factor is shifted (step)
        self.shift_cg_iterations = 0  # ... its iterations
        self.failed_true = 0
        self.last_failed_dof = None
        self.factor_at = None  # point whose tangent is factored (None: no valid factor)
        self.factor_coefficients = None  # its bond blocks, for K·v products
        self.kind, self.tau_used = "true", 0.0
        self.indefinite = False
        self.mechanism = False  # the last factorisation needed a shift: the next goes to it straight away

    def _factorize(self, matrix, shift=0.0):
        t0 = time.perf_counter()
        try:
            self.backend.factorize(matrix, shift)
        finally:
            self.seconds_factorisation += time.perf_counter() - t0

    def factor(self, point: Point, allow_shift: bool = True) -> str:
        """Factor the least-projected tangent at ``point`` that is positive definite; its kind."""
        model = self.model
        self.factor_at = None
        tau = self.tau
        failed = False
        while True:
            matrix, coefficients, indefinite = model.tangent(point, tau)
            try:
                self._factorize(matrix)
            except NotPositiveDefinite as error:
                failed = True
                self.last_failed_dof = describe_dof(model.free, error.column)
                if tau == 0.0:
                    self.failed_true += 1
                    if self.nudge and indefinite and self._factor_nudged(matrix):
                        self.indefinite, self.mechanism = indefinite, False
                        return self._hold(point, "nudged", 0.0, coefficients)
                if not indefinite or tau >= 1.0 or self.mechanism:
                    self.monitor.note(f"tangent (tau = {tau:g}) not positive definite: "
                                      f"{dof_text(self.last_failed_dof)} has no stiffness; shifting")
                    break
                self.monitor.note(f"tangent (tau = {tau:g}) not positive definite: "
                                  f"{dof_text(self.last_failed_dof)} lost its stiffness")
                tau = TAU_FIRST if tau == 0.0 else min(1.0, 10.0 * tau)
                continue
            self.indefinite, self.mechanism = indefinite, False
            if indefinite:  # relax towards the true tangent, but not straight back to a level that just failed
                self.tau = tau if failed else (0.25 * tau if 0.25 * tau >= TAU_MIN else 0.0)
            else:
                tau = 0.0  # nothing to project; keep self.tau for the next indefinite tangent
            kind = "true" if tau == 0.0 else ("projected" if tau >= 1.0 else "partial")
            self.modified_steps += tau > 0.0
            self.projected_steps += tau >= 1.0
            return self._hold(point, kind, tau, coefficients)
        if not allow_shift:
            raise Failure("singular-tangent", f"the tangent is not positive definite: "
                                              f"{dof_text(self.last_failed_dof)} has no stiffness")
        return self._factor_shifted(point, matrix, coefficients, tau if indefinite else None)

    def _factor_nudged(self, matrix) -> bool:
        """Factor the true tangent ``matrix`` plus NUDGE × its largest diagonal entry; True if it factors.

        It factors where the true tangent's negative eigenvalues lie within that shift of zero:
        grey and void material on the force plateau, whose compressed bonds leave eigenvalues of
        ~−1e-12 of the largest diagonal entry (the certificate calls such a state stable, to
        1e-8). Newton then keeps (nearly) the true tangent's curvature, which the projection
        ladder removes: a level that crawled at 0.5 % a step on projected and shifted tangents
        converges in a few steps (tests/test_crawling_level.py). Only with ``nudge_true_tangent``."""
        model = self.model
        diagonal = matrix.data[model.assembler.pattern(model.triangle)[3]]
        largest = float(np.max(np.abs(diagonal))) if len(diagonal) else 0.0
        if not (largest > 0 and np.isfinite(largest)):
            return False
        try:
            self._factorize(matrix, shift=NUDGE * largest)
        except NotPositiveDefinite:
            return False
        self.nudged_steps += 1
        return True

    def _factor_shifted(self, point: Point, matrix, coefficients, tau: float | None) -> str:
        """A mechanism (particles without stiffness, e.g. void on a plateau): add a small diagonal shift.

        ``matrix`` is the tangent that failed at projection ``tau`` (None: no block is indefinite,
        so projecting changes nothing and only ``matrix`` is shifted). The shift is tried on the
        least projection first: SHIFT_TAUS (from ``tau`` up, or all of them after a failure at
        τ = 1), then the full projection: a full projection drops the
        negative curvature of grey material on the compressive plateau, and Newton with it
        converges only linearly (``bench_quasistatic.py shifts``). The τ that factored is where
        the next factorisation starts, and while the mechanism lasts the next one goes to the
        shift after a single unshifted attempt instead of climbing the projection ladder again.
        """
        model = self.model
        diagonal = matrix.data[model.assembler.pattern(model.triangle)[3]]
        base = float(np.mean(np.abs(diagonal))) if len(diagonal) else 1.0
        base = base if base > 0 and np.isfinite(base) else 1.0
        nudged_first = self.nudge and tau == 0.0  # factor() has just tried the true tangent nudged
        if tau is None:
            ladder, tau = [1.0], 1.0
        else:
            ladder = [t for t in sorted({*SHIFT_TAUS, tau, 1.0}) if t >= tau or tau >= 1.0]
            if self.nudge:  # the true tangent shifted first: its curvature is what Newton converges with
                ladder = [0.0] + [t for t in ladder if t > 0.0]
        assembled = tau  # the projection ``matrix`` holds
        for partial in ladder:
            if partial != assembled:
                matrix, coefficients, _ = model.tangent(point, partial)
                assembled = partial
            exponents = (-10, -8, -6, -4, -2) if partial >= 1.0 else (-10, -8)
            if partial == 0.0 and nudged_first:  # base·1e-10 ≤ NUDGE·max K_ii, which just failed
                exponents = exponents[1:]
            for exponent in exponents:
                try:
                    self._factorize(matrix, shift=base * 10.0**exponent)
                except NotPositiveDefinite as error:
                    self.last_failed_dof = describe_dof(model.free, error.column)
                    continue
                self.shifted_steps += 1
                self.tau, self.mechanism = partial, True
                return self._hold(point, "shifted", partial, coefficients)
        raise Failure("singular-tangent", f"no positive-definite tangent: {dof_text(self.last_failed_dof)} "
                                          f"has no stiffness")

    def refactor_shifted(self, point: Point, shift: float) -> bool:
        """Factor the held tangent's kind at ``point`` plus ``shift``·I (kN/mm); False if it fails."""
        matrix, coefficients, _ = self.model.tangent(point, self.tau_used)
        try:
            self._factorize(matrix, shift=shift)
        except NotPositiveDefinite:
            self.factor_at = None
            return False
        self.trust_factorisations += 1
        self._hold(point, self.kind, self.tau_used, coefficients)
        return True

    def factor_true(self, point: Point) -> tuple[bool, tuple]:
        """(is the true tangent at ``point`` positive definite?, its bond blocks).

        Factors it only when some bond block is indefinite; a successful factor is held for
        the next step. A failure records the DOF where it broke in ``last_failed_dof``.
        """
        matrix, true_coefficients, indefinite = self.model.tangent(point, 0.0)
        if not indefinite:
            return True, true_coefficients
        try:
            self._factorize(matrix)
        except NotPositiveDefinite as error:
            self.last_failed_dof = describe_dof(self.model.free, error.column)
            return False, true_coefficients
        self._hold(point, "true", 0.0, true_coefficients)
        return True, true_coefficients

    def raise_projection(self):
        """The last step had to be cut hard: project more at the next factorisation."""
        if self.indefinite:
            self.tau = max(self.tau, TAU_FIRST if self.tau_used == 0.0 else min(1.0, 10.0 * self.tau_used))

    @property
    def reusable(self) -> bool:
        """A factorisation is held that a chord step may use."""
        return self.factor_at is not None

    def invalidate(self):
        self.factor_at = None

    def _hold(self, point, kind, tau, coefficients):
        self.factor_at, self.factor_coefficients = point, coefficients
        self.kind, self.tau_used = kind, tau
        return kind

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            return self.backend.solve(rhs)
        finally:
            self.seconds_solve += time.perf_counter() - t0

    def step(self, rhs: np.ndarray, max_nodal_mm: float) -> np.ndarray:
        """K⁻¹ rhs over the free DOFs with the held factor.

        A shifted factor (K + sI, a mechanism) solves a mode of stiffness k ≪ s short by k/s, and
        Newton then crawls, the residual falling by that factor per iteration. With ``shift_cg``
        (set by the Newton that converges what L-BFGS left, quasistatic._minimise_and_converge,
        or everywhere by the option of that name) the factor preconditions conjugate gradients on
        the unshifted K instead (matrix-free, from the held bond blocks): the few soft modes are
        the preconditioned operator's outlying eigenvalues, which CG resolves in a few
        iterations. CG stops at SHIFT_CG_RTOL, after SHIFT_CG_ITERATIONS, on a direction of no
        positive curvature (a true mechanism), or before a particle's step would exceed
        ``max_nodal_mm`` (Steihaug's trust-region CG): the step so far."""
        first = self.solve(rhs)
        if self.kind != "shifted" or not self.shift_cg:
            return first
        problem, free = self.model.problem, self.model.free
        full = np.zeros(problem.n_dofs)

        def product(v: np.ndarray) -> np.ndarray:
            full[free] = v
            return tangent_product(problem, self.factor_coefficients, full)[free]

        with np.errstate(over="ignore", invalid="ignore"):  # a wild iterate's residual: the plain step
            x, res, z = np.zeros_like(rhs), rhs.copy(), first
            direction, rz = z.copy(), float(np.dot(rhs, z))
            target = SHIFT_CG_RTOL * float(np.linalg.norm(rhs))
            for _ in range(SHIFT_CG_ITERATIONS):
                kd = product(direction)
                curvature = float(np.dot(direction, kd))
                if not (curvature > 0 and rz > 0):
                    break
                self.shift_cg_iterations += 1
                alpha = rz / curvature
                longer = x + alpha * direction
                full[free] = longer
                if largest_nodal(full) > max_nodal_mm:
                    break
                x = longer
                res -= alpha * kd
                if not np.linalg.norm(res) > target:
                    break
                z = self.solve(res)
                rz, previous = float(np.dot(res, z)), rz
                direction = z + (rz / previous) * direction
        return x if np.any(x) and np.all(np.isfinite(x)) else first
