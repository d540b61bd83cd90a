"""The Newton iteration at one load factor: step, line search, convergence test, stall test,
acceptance at the acceptable residual."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..linalg import dot
from .events import Failure, IterationRecord, Monitor
from .linesearch import cap_factor, clip_particles, largest_nodal, line_search
from .model import Model, Point
from .options import NewtonOptions
from .saddle import escape_saddle
from .tangent import Linearisation


@dataclass
class Counts:
    """What one solve counts, besides the backend's factorisations and solves."""

    iterations: int = 0
    increments: int = 0  # converged load increments
    increment_attempts: int = 0
    backtracks: int = 0
    expansions: int = 0  # line searches that extended the Newton step
    chord_steps: int = 0  # steps with the factor of an earlier iterate
    saddle_escapes: int = 0
    stability_checks: int = 0
    accepted: int = 0  # solves ended at the acceptable residual (iteration.iterate), not at rtol
    increment_failures: dict = field(default_factory=dict)  # reason -> count of failed increments

    def failed(self, reason: str):
        self.increment_failures[reason] = self.increment_failures.get(reason, 0) + 1


@dataclass(frozen=True)
class Convergence:
    """The convergence test at the last point checked."""

    residual_norm: float  # max|r_f|, kN
    force_scale: float  # kN
    tolerance: float  # rtol·scale + atol, kN
    relative_residual: float
    energy_decrement: float  # energy the last step left to gain, kN·mm
    criterion: str  # "relative-residual", "absolute-residual" (which term of the tolerance governs) or
    # "acceptable-residual" (accepted at acceptable_rtol: iteration.iterate)


@dataclass
class Context:
    """The pieces every iteration of one solve shares."""

    model: Model
    lin: Linearisation
    monitor: Monitor
    options: NewtonOptions
    atol: float  # kN
    max_step: float  # mm
    counts: Counts = field(default_factory=Counts)
    convergence: Convergence | None = None
    iteration_limit: int | None = None  # counts.iterations at which to stop (None: options.max_iterations)
    rtol: float | None = None  # residual tolerance now (None: options.rtol)
    leash: Callable[[Point], bool] | None = None  # True once an iterate has left the branch (quasistatic._solve_at)


def check_convergence(ctx: Context, point: Point, decrement: float) -> tuple[float, float, float]:
    """(max|r_f|, force scale, tolerance) at ``point``; kept in ``ctx.convergence``."""
    model = ctx.model
    r = model.residual(point)
    rnorm = float(np.max(np.abs(r[model.free])))
    scale = model.force_scale(point)
    relative_part = _rtol(ctx) * scale
    tol = relative_part + ctx.atol
    ctx.convergence = Convergence(
        residual_norm=rnorm, force_scale=scale, tolerance=tol, energy_decrement=decrement,
        relative_residual=rnorm / scale if scale > 0 else (0.0 if rnorm == 0 else np.inf),
        criterion="relative-residual" if relative_part >= ctx.atol else "absolute-residual")
    return rnorm, scale, tol


def iterate(ctx: Context, point: Point, lam: float, attempt: int, budget: int):
    """At most ``budget`` Newton iterations at load factor ``lam`` from ``point``:
    (converged point, iterations) or Failure.

    Converged when max|r_f| ≤ rtol·scale + atol and the energy the last step left to gain,
    ½ r·K⁻¹r·(1 − α)², is ≤ etol × the energy scale. Accepted (criterion "acceptable-residual",
    counted in ``counts.accepted``) when for ``acceptable_iterations`` iterations in a row
    max|r_f| ≤ acceptable_rtol·scale + atol while Π dropped by at most etol × its scale: grey
    material on the force plateau can leave a residual of ~1e-10 of the force scale that drives
    a slide too flat for Newton's model, which then crawls at a constant residual (IPOPT's
    "acceptable level" rule; benchmarks/README.md). After a step that cut the residual below
    ``reuse_below`` × its previous value the next reuses the factor (a chord step). A Newton
    step longer than the cap is clipped particle by particle; with ``trust_steps`` it is first
    re-solved on K + σI (:func:`_trust_step`).
    """
    model, lin, opts, counts = ctx.model, ctx.lin, ctx.options, ctx.counts
    free = model.free
    remaining = None  # energy the last step left to gain (None: no step yet)
    history = []  # relative residual after each iteration, for the stall test
    energies = []  # ... and Π
    window = int(opts.stall_iterations)
    span, acceptable_run = int(opts.acceptable_iterations), 0  # iterations in a row at the acceptable residual
    reuses, contraction, escapes = 0, np.inf, 0
    for iteration in range(budget + 1):
        rnorm, scale, tol = check_convergence(ctx, point, remaining or 0.0)
        if not np.isfinite(rnorm):
            raise Failure("non-finite", "the residual is not finite")
        if rnorm <= tol and (remaining is None or remaining <= opts.etol * point.energy_scale):
            if escapes >= opts.escape_saddles or lin.kind == "true":
                return point, iteration
            escaped = escape_saddle(ctx, point, opts.etol * point.energy_scale)
            if escaped is None:
                return point, iteration
            point, remaining, escapes, contraction = escaped, None, escapes + 1, np.inf
            history.clear()
            energies.clear()
            continue
        if iteration == budget:
            break
        limit = opts.max_iterations if ctx.iteration_limit is None else ctx.iteration_limit
        if counts.iterations >= limit:
            raise Failure("max-iterations", f"{opts.max_iterations} iterations in total"
                          if ctx.iteration_limit is None else "the load level's level_iterations are spent")
        counts.iterations += 1
        asm0, fac0, sol0 = model.seconds_assembly, lin.seconds_factorisation, lin.seconds_solve
        chord = lin.reusable and reuses < opts.max_reuse and iteration > 0 and contraction <= opts.reuse_below
        if chord:  # a solve with the factor of an earlier iterate (Shamanskii / chord step)
            kind = "chord"
            reuses += 1
        else:
            kind = lin.factor(point)
            reuses = 0
        r_f = point.residual[free]
        p_f = -lin.step(r_f, ctx.max_step)
        slope = dot(r_f, p_f)
        if not np.all(np.isfinite(p_f)) or not slope < 0:
            if chord:
                lin.invalidate()
                contraction = np.inf
                continue
            raise Failure("singular-tangent", "the Newton step is not a descent direction")
        step = np.zeros(model.problem.n_dofs)
        step[free] = p_f
        cap = cap_factor(step, ctx.max_step)
        # a mechanism's shifted tangent has a diagonal shift of its own: its steps are clipped (a second
        # shift on it left the quick plan's lin settlement design under weak material unsettled)
        trust = opts.trust_steps and cap < 1.0 and not chord and kind != "shifted"
        trusted = _trust_step(ctx, point, r_f) if trust else None
        if trusted is not None:
            step, slope, cap = trusted, dot(r_f, trusted[free]), 1.0
        predicted = -cap * slope * (1.0 - 0.5 * cap)  # decrease of the quadratic model at α = 1
        if cap < 1.0 and opts.clip_particles:
            clipped = clip_particles(step, ctx.max_step)
            clipped_slope = dot(r_f, clipped[free])
            if clipped_slope < 0:
                step, slope, cap, predicted = clipped, clipped_slope, 1.0, 0.0
        # extend only true-tangent steps: with a projected (or nudged) tangent a bigger gain than predicted
        # means negative curvature, and running along it would buckle the structure, not walk down a
        # stiffening. Extended nudged steps slid settlement weak's grey material down a flat valley up to 16×
        # at a time: its OC step 8 took 387 s in a run with nudge_true_tangent, 76 s replayed unextended
        longest = ctx.max_step / max(largest_nodal(step), 1e-300) if cap == 1.0 and lin.kind == "true" else 1.0
        trial, alpha, backtracks = line_search(model, point, cap * step, cap * slope, opts, predicted,
                                               min(opts.max_expansion, longest))
        counts.backtracks += backtracks
        if trial is None and chord:
            lin.invalidate()
            contraction = np.inf
            continue
        if trial is None:
            raise Failure("line-search-failed", f"no sufficient decrease after {backtracks} backtracks")
        counts.chord_steps += chord
        counts.expansions += alpha > 1.0
        if alpha * cap < opts.raise_projection_below and not chord:
            lin.raise_projection()
        remaining = -0.5 * slope * max(0.0, 1.0 - alpha * cap) ** 2
        taken = trial.u - point.u
        point = trial
        if ctx.leash is not None and ctx.leash(point):
            raise Failure("left-branch", "an iterate left the predictor's neighbourhood (quasistatic.LEASH_RATIO)")
        r = model.residual(point)
        rnorm_new = float(np.max(np.abs(r[free])))
        scale_new = model.force_scale(point)
        record = IterationRecord(
            increment=attempt, iteration=iteration + 1, load_factor=lam,
            relative_residual=rnorm_new / scale_new if scale_new > 0 else np.inf, residual_norm=rnorm_new,
            step_norm=largest_nodal(taken), line_search=alpha, tangent=kind, projection=lin.tau_used,
            energy=point.energy, backtracks=backtracks, ms_assembly=1e3 * (model.seconds_assembly - asm0),
            ms_factorisation=1e3 * (lin.seconds_factorisation - fac0), ms_solve=1e3 * (lin.seconds_solve - sol0))
        if ctx.monitor.record(record):
            raise Failure("callback", "the callback asked to stop")
        previous = history[-1] if history else (rnorm / scale if scale > 0 else np.inf)
        contraction = record.relative_residual / previous if previous > 0 else np.inf
        history.append(record.relative_residual)
        energies.append(point.energy)
        acceptable_run = acceptable_run + 1 if rnorm_new <= _acceptable_tolerance(ctx, scale_new) else 0
        if (span and acceptable_run >= span and len(energies) > span
                and energies[-span - 1] - energies[-1] <= opts.etol * point.energy_scale):
            check_convergence(ctx, point, remaining or 0.0)
            ctx.convergence = replace(ctx.convergence, criterion="acceptable-residual")
            counts.accepted += 1
            ctx.monitor.note(f"load factor {lam:.4f}: accepted at relative residual "
                             f"{ctx.convergence.relative_residual:.2e} after {iteration + 1} iterations")
            return point, iteration + 1
        if (window and len(history) > window and min(history[-window:]) > 0.9 * history[-window - 1]
                and energies[-window - 1] - energies[-1] < opts.stall_energy * point.energy_scale):
            raise Failure("stalled", f"in {window} iterations the residual did not drop 10 % nor the energy "
                                     f"{opts.stall_energy:g} of its scale")
    raise Failure("max-increment-iterations", f"no convergence in {budget} iterations")


def _rtol(ctx: Context) -> float:
    """The residual tolerance in force, relative to the force scale (``ctx.rtol`` or options.rtol)."""
    return ctx.options.rtol if ctx.rtol is None else ctx.rtol


def _acceptable_tolerance(ctx: Context, scale: float) -> float:
    """The residual (kN) at which a crawling solve is accepted: acceptable_rtol·scale + atol, never
    below the tolerance in force (a looser ``ctx.rtol``)."""
    return max(ctx.options.acceptable_rtol, _rtol(ctx)) * scale + ctx.atol


TRUST_TRIES = 4  # shifted re-solves of one capped step


def _trust_step(ctx: Context, point: Point, r_f: np.ndarray):
    """A step within the cap from K + σI (the held tangent's kind at ``point``), or None.

    A Newton step longer than the cap is long in near-null directions of the tangent (grey and
    void material on the force plateau); clipped to the cap and line-searched, it left the stiff
    DOFs crawling (tests/test_trust_step.py). Re-solved with the shift σ (a trust-region step):
    the stiff DOFs keep (almost) their Newton step and a near-null direction moves |r|/σ. σ starts
    at max|r_f| / cap and grows by the step's excess over the cap, at most TRUST_TRIES
    factorisations. Only with the option ``trust_steps`` (off by default: it also damps light-grey
    DOFs and crawls where clipping does not; benchmarks/README.md, bench_quasistatic.py trust).
    """
    lin, free = ctx.lin, ctx.model.free
    sigma = float(np.max(np.abs(r_f))) / ctx.max_step
    step = np.zeros(ctx.model.problem.n_dofs)
    for _ in range(TRUST_TRIES):
        if not (sigma > 0 and np.isfinite(sigma) and lin.refactor_shifted(point, sigma)):
            return None
        step[free] = -lin.solve(r_f)
        if not np.all(np.isfinite(step)):
            return None
        longest = largest_nodal(step)
        if longest <= ctx.max_step:
            return step if dot(r_f, step[free]) < 0 else None
        sigma *= 1.5 * longest / ctx.max_step
    return None
