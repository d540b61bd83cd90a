"""Sparse Newton–Raphson for the static equilibrium of a bonded particle network.

``solve(problem, options=None, **overrides)`` minimises
Π(u) = Σ_b κ_b U(δ_b(u)) + ½ k_g |u_f|² − f_ext·u over the free DOFs, the prescribed DOFs
held at λ × their targets, λ going from 0 to 1 in increments, and returns an
:class:`~solvers.result.EquilibriumResult`. Options: :class:`NewtonOptions`.

Modules, one job each:
    options.py     NewtonOptions, the only place a default lives
    model.py       Π, residual and tangent at a displacement state (Point, Model)
    tangent.py     the projection policy: the least-modified tangent that factors; the true one
    linesearch.py  backtracking line search on Π, the per-particle step cap
    iteration.py   the Newton iteration at one load factor and its convergence test
    saddle.py      leaving a converged saddle along negative curvature (off by default)
    stepping.py    load increments, the predictor, warm starts, the linear one-solve case
    path.py        recording the force–displacement curve
    fallback.py    the Newton → FIRE → Newton chain when Newton gives up

Reason codes: "converged", "max-iterations" (``max_iterations`` in total), "min-increment",
"callback" (the callback returned True), "singular-tangent" (a linear problem whose tangent
does not factor), with ``adaptive_increments=False`` the failure of the increment itself
("max-increment-iterations", "stalled", "line-search-failed", "singular-tangent",
"non-finite"), and after the fallback "converged-after-fallback" or the Newton reason
followed by "(fallback failed)". A solve that gives up returns its last converged state
(never NaN), with ``stats["load_factor"]`` < 1.

``stats`` (solver-specific extras): load_factor, increments, increment_attempts,
increment_failures (reason -> count), last_increment_failure (with "min-increment"),
backtracks, expansions, chord_steps, saddle_escapes, stability_checks, accepted_solves
(increments, levels and falls ended at the acceptable residual, not at rtol: options
acceptable_rtol, acceptable_iterations), failed_factorisations, analyses (symbolic),
final_tangent ("true", "nudged", "partial", "projected", "shifted": the tangent of the last
factorisation), projected_steps (τ = 1), partial_steps (0 < τ < 1), shifted_steps,
nudged_steps (the true tangent plus 1e-10 × its largest diagonal entry: option nudge_true_tangent),
trust_factorisations (of K + σI for a step longer than the cap, option trust_steps),
shift_cg_iterations (CG on the unshifted tangent where the factor was shifted:
tangent.Linearisation.step), failed_true_tangents, last_failed_dof (particle and direction of
the last failed factorisation), linear_solver, warm_start ("none", "used", "failed, restarted
cold"; the path: "path", "path, last level only", "path, dropped after load factor …", "path,
last level failed: from rest", "path, last level unstable: from rest"),
seconds_{assembly, evaluation, factorisation, solve}, criterion ("relative-residual",
"absolute-residual", "acceptable-residual", ...: what ended the last solve),
residual_norm, force_scale, tolerance, relative_residual, energy_decrement, fallback,
nudged_retry (the first solve's reason, iterations, load factor and seconds, where it gave up and
the result is the retry's with nudge_true_tangent: option retry_nudged),
certificate_factorisations and certificate_solves (the stability certificates' work, not in
the result's factorisations / solves), warm_levels (protocol "path": levels started from the
warm path), levels_solved (protocol "path": load levels solved, 1 where the warm last level
was the answer), path_states ((levels, 2N), protocol "path": the states at the path's load
levels, a neighbouring design's warm_path).
"""
from __future__ import annotations

from ..assembly import Workspace
from ..options import resolve
from ..problem import EquilibriumProblem
from ..result import EquilibriumResult
from .events import IterationRecord
from .fallback import solve_with_fallback
from .options import NewtonOptions
from .path import PATH_INCREMENT
from .stepping import default_atol

__all__ = ["IterationRecord", "NewtonOptions", "PATH_INCREMENT", "default_atol", "solve"]


def solve(problem: EquilibriumProblem, options: NewtonOptions | None = None, *, workspace: Workspace | None = None,
          warm_start=None, warm_path=None, trace_path: bool = False, path_points=None, callback=None, log=False,
          fallback_options: dict | None = None, **overrides) -> EquilibriumResult:
    """Static equilibrium of ``problem`` by sparse (projected) Newton–Raphson.

    ``options`` (a :class:`NewtonOptions`, default all defaults) with ``overrides`` applied
    (``solve(problem, rtol=1e-8)``). Per call: ``workspace`` (a
    :class:`solvers.assembly.Workspace` of the problem's pattern, shared by the solves of one
    scene: one assembler, one symbolic factorisation); ``warm_start`` ((2N,) or (N, 2)
    displacements of a neighbouring design at full load, protocol "continuation"); ``warm_path``
    ((n_levels, 2N) states of a neighbouring design at the path's load levels, protocol "path":
    ``result.stats["path_states"]`` of its solve); ``trace_path`` and ``path_points``
    (load factors in [0, 1]; None: every converged increment, increments then at most
    PATH_INCREMENT) for ``result.path``; ``callback(IterationRecord)`` after each iteration
    (returning True stops); ``log`` (True: one line per iteration on stdout; a callable gets
    the line); ``fallback_options`` for ``solvers.fire.solve`` when the fallback runs.
    """
    opts = resolve(NewtonOptions, "newton", options, overrides)
    return solve_with_fallback(problem, opts, workspace=workspace, fallback_options=fallback_options,
                               trace_path=trace_path, warm_start=warm_start, warm_path=warm_path,
                               path_points=path_points,
                               callback=callback, log=log)
