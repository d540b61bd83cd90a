"""Leaving a saddle: at a converged point reached with a modified tangent, check the true one,
and where it is indefinite move along the direction of negative curvature while Π decreases.

Off by default (``escape_saddles=0``): the stability certificate reports such a state instead.
"""
from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..assembly import tangent_product
from .events import dof_text
from .linesearch import largest_nodal
from .model import Point
from .tangent import TAU_FIRST

if TYPE_CHECKING:
    from .iteration import Context


def escape_saddle(ctx: "Context", point: Point, negligible: float):
    """The point reached by leaving ``point`` along negative curvature, or None.

    None when the true tangent at ``point`` is positive definite (a minimum), when no
    direction of negative curvature is found, or when the descent along it is below
    ``negligible`` (kN·mm; e.g. void particles of κ = 1e-12 buckling: of no consequence).
    The direction is the smallest generalised eigenvector of (K_true, K_PD), by LOBPCG
    preconditioned with the positive-definite factor (dense for small problems).
    """
    lin, model, max_step = ctx.lin, ctx.model, ctx.max_step
    ctx.counts.stability_checks += 1
    positive_definite, true_coefficients = lin.factor_true(point)
    if positive_definite:
        return None
    saved_tau = lin.tau
    lin.tau = max(lin.tau, TAU_FIRST)
    lin.factor(point)  # a positive-definite tangent to precondition with (and for the next step)
    lin.tau = saved_tau
    direction, theta = negative_curvature(ctx, true_coefficients)
    if direction is None:
        return None
    best = point
    for sign in (1.0, -1.0):
        beta = 1e-3 * max_step
        candidate = point
        while beta <= max_step:
            trial = model.point(point.u + sign * beta * direction)
            if not (trial.finite and trial.energy < candidate.energy):
                break
            candidate, beta = trial, 2.0 * beta
        if candidate.energy < best.energy:
            best = candidate
    if best is point or point.energy - best.energy <= negligible:
        return None
    ctx.counts.saddle_escapes += 1
    ctx.monitor.note(f"converged point is a saddle (curvature ratio {theta:.2e} at "
                     f"{dof_text(lin.last_failed_dof)}); moved along the negative-curvature direction")
    lin.tau = 0.0
    return best


def negative_curvature(ctx: "Context", true_coefficients):
    """(unit-nodal-step direction d, θ) with dᵀK_true d = θ dᵀK_PD d < 0, or (None, θ)."""
    from scipy.sparse.linalg import LinearOperator, lobpcg

    lin, problem, free = ctx.lin, ctx.model.problem, ctx.model.free
    n = len(free)
    if n <= 64:  # small: dense generalised eigenproblem
        import scipy.linalg

        identity = np.eye(problem.n_dofs)[:, free]
        true = np.column_stack([tangent_product(problem, true_coefficients, e)[free] for e in identity.T])
        pd = np.column_stack([tangent_product(problem, lin.factor_coefficients, e)[free] for e in identity.T])
        try:
            values, vectors = scipy.linalg.eigh(true, pd + 1e-300 * np.eye(n))
        except (np.linalg.LinAlgError, ValueError):
            return None, 0.0
        theta = float(values[0])
        if not theta < 0:
            return None, theta
        d = np.zeros(problem.n_dofs)
        d[free] = vectors[:, 0]
        return d / max(largest_nodal(d), 1e-300), theta

    def product(coefficients):
        def apply(x):
            x = np.asarray(x, dtype=float)
            cols = x.reshape(n, -1)
            out = np.empty_like(cols)
            full = np.zeros(problem.n_dofs)
            for c in range(cols.shape[1]):
                full[free] = cols[:, c]
                out[:, c] = tangent_product(problem, coefficients, full)[free]
            return out.reshape(x.shape)
        return LinearOperator((n, n), matvec=apply, matmat=apply, dtype=float)

    def precondition(x):
        x = np.asarray(x, dtype=float)
        cols = x.reshape(n, -1)
        return np.column_stack([lin.solve(cols[:, c]) for c in range(cols.shape[1])]).reshape(x.shape)

    x0 = np.random.default_rng(0).standard_normal((n, 1))
    column = (lin.last_failed_dof or {}).get("column")
    if column is not None:
        x0[column, 0] += 10.0 * np.sqrt(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            theta, vectors = lobpcg(product(true_coefficients), x0, B=product(lin.factor_coefficients),
                                    M=LinearOperator((n, n), matvec=precondition, matmat=precondition),
                                    largest=False, maxiter=40, tol=1e-4)
        except Exception:  # LOBPCG can break down; then we cannot tell
            return None, 0.0
    theta = float(np.ravel(theta)[0])
    if not theta < 0:
        return None, theta
    d = np.zeros(problem.n_dofs)
    d[free] = vectors[:, 0]
    return d / max(largest_nodal(d), 1e-300), theta
