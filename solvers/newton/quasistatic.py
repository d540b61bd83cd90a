"""The quasi-static path: the load applied from rest in levels, every level certified stable,
a loss of stability located by bisection on λ and the snap taken along the unstable mode.

This is the project's definition of a scene's equilibrium (DESIGN.md, "Which equilibrium"):
the limit of path-following Newton as the increment goes to zero. Between grid levels
λ_k = k·path_increment a level that does not converge is approached in halved sub-increments.
A level whose converged state is unstable (the true tangent has an eigenvalue below
−tolerance) is bisected against the last stable state down to ``locate_tolerance``; at the
first unstable load factor the structure leaves its branch along the mode of the smallest
eigenvalue (the direction that lowers Π; + on a tie, so a symmetric scene chooses
deterministically) and is minimised at fixed load into the stable state it falls into,
recorded as a :class:`~solvers.result.SnapEvent`. A warm path (the states of a neighbouring
design at the same levels) starts each level close to its answer, but where the designs snap
differently it can converge into another stable state than the path from rest;
after WARM_FAILURES levels in a row whose warm start failed, the rest loads from its own states.
Since a warm level's answer does not depend on the levels below it, the last level is tried first
(``warm_final_first``, :func:`_final_from_warm`): where it converges and is certified stable it is
the answer, at the cost of one level instead of every level. Where it fails, the whole path's
last level loads from the path's own states (the same warm start would fail again).
Levels before the last converge to ``level_rtol`` (by default ``rtol``, as the last). A fall
(after a snap, or where the branch ends) that Newton cannot settle in ``snap_iterations``
(grey and void material on the force plateau: the projected model calls it flat and the line
search cuts every step to a few percent) is minimised by L-BFGS (scipy) down to FALL_RTOL and
Newton converges from there (benchmarks/README.md, "settings"), in up to FALL_ROUNDS rounds
with Newton's budget doubling. A level at which Newton runs
out of ``max_increment_iterations`` the same way is converged by L-BFGS and Newton from its
predictor (:func:`_rescue`). Every converged level is checked for having left the branch
(:func:`_jumped`: Newton's or L-BFGS's correction larger than the predictor's step, or the
reaction dropping): such an increment is retried in halves down to ``locate_tolerance``, so a
descent cannot carry the path through a loss of stability unseen. An increment larger than that
is stopped as soon as an iterate is LEASH_RATIO predictor steps from the predictor
("left-branch"), rather than converged into the state it would be discarded for: 19–32 % fewer
iterations on the main job's cold paths, the same states (``bench_quasistatic.py leash``). With
``leash_iterations`` such an increment is also stopped once it has taken that many iterations
unconverged: Newton crawling from the predictor, cut in half like one that left the branch; each
such cut doubles the allowance for the rest of the path (:class:`_CrawlAllowance`).
Where the branch is left within that tolerance the structure falls along the unstable mode at
the predictor (:func:`_leave`), which makes the outcome at a symmetric bifurcation independent
of round-off.
"""
from __future__ import annotations

import math

import numpy as np

from ..result import SnapEvent, reaction_along_imposed
from .events import Failure
from .iteration import iterate
from .linesearch import largest_nodal
from .model import Point
from .stepping import Session, predict, warm_point

MAX_SNAPS_PER_EVENT = 8  # re-snaps while the state reached is still unstable
FALL_ITERATIONS = 20_000  # L-BFGS iterations of one fall
FALL_EVALUATIONS = 15_000  # ... and energy evaluations (scipy's default maxfun; it usually ends a long fall first)
FALL_ROUNDS = 4  # a fall's L-BFGS then Newton, repeated from L-BFGS's point while Newton does not converge
FALL_RTOL = 1e-6  # L-BFGS stops at max|r_f| ≤ this × the force scale; Newton converges from there
JUMP_RTOL = 0.05  # a converged reaction this far (relative) below the predictor's: the branch was left
JUMP_RATIO = 1.0  # Newton's correction larger than the predictor's step (κ-weighted Δδ): the branch was left
LEASH_RATIO = 4.0  # an iterate this many predictor steps from the predictor: stop the increment (_solve_at)
TIE_RTOL = 1e-6  # the two sides of a mode lower Π alike to this (relative): a symmetric bifurcation
MOVED_PARTICLES = 10  # particles listed per snap event
WARM_FAILURES = 2  # warm levels failing in a row after which the rest of the path loads from its own states


def path_levels(path_increment: float) -> np.ndarray:
    """The load levels λ_k = k/n, n = ceil(1/path_increment), of the path's grid."""
    n = max(1, math.ceil(1.0 / path_increment - 1e-9))
    return np.arange(1, n + 1) / n


def follow_path(session: Session, warm_path=None):
    """The end of the quasi-static path of the session's problem, as an EquilibriumResult.

    ``warm_path``: (n_levels, 2N) displacements of a neighbouring design at the same levels (a
    NaN row: that level is not known, and loads from the path's own states).
    ``result.stats["path_states"]`` holds this solve's (n_levels, 2N) states for the next one.
    """
    ctx, problem, opts = session.ctx, session.problem, session.opts
    model = ctx.model
    levels = path_levels(opts.path_increment)
    warm = _check_warm_path(warm_path, levels, problem.n_dofs)
    weights = _bond_weights(problem)
    events, states = [], []
    lam, point = 0.0, model.point(problem.imposed_displacements(0.0))
    history = [(0.0, point.u)]
    certificate = None
    warm_failures = 0  # consecutive levels whose warm start failed
    warm_levels = 0  # levels started from the warm path
    allowance = _CrawlAllowance(opts.leash_iterations)
    if warm is not None and opts.warm_final_first and not session.path:
        final, outcome = _final_from_warm(session, levels, warm)
        if final is not None:
            return final
        if outcome == "failed":  # the same warm start would fail again at the whole path's last level
            warm = warm.copy()
            warm[-1] = np.nan
        if not np.isfinite(warm[:-1]).any():  # only the last level was known, and it did not hold: from rest
            warm = None
            session.extras["warm_start"] = f"path, last level {outcome}: from rest"
    if session.path:
        session.path.start()
    for k, target in enumerate(levels):
        ctx.rtol = None if k == len(levels) - 1 else max(opts.level_rtol, opts.rtol)  # the answer: rtol
        try:
            warm_u = warm[k] if warm is not None and np.isfinite(warm[k]).all() else None  # NaN: not known
            warm_levels += warm_u is not None
            lam, point, certificate, history, warm_failed = _advance(session, lam, point, history, float(target),
                                                                     warm_u, events, weights, allowance)
        except Failure as failure:
            reason = "min-increment" if failure.reason not in ("max-iterations", "callback") else failure.reason
            return session.finish(point.u, False, reason, lam, certificate=certificate, protocol="path",
                                  events=events, last_increment_failure=failure.reason, warm_levels=warm_levels,
                                  levels_solved=k, path_states=np.array(states) if states else None)
        warm_failures = warm_failures + 1 if warm_failed else 0
        if warm is not None and warm_failures == WARM_FAILURES:
            warm = None
            session.extras["warm_start"] = f"path, dropped after load factor {lam:.4f}"
            ctx.monitor.note(f"{WARM_FAILURES} warm levels in a row failed: the rest of the path loads from its own")
        states.append(point.u.copy())
        if session.path:
            session.path.add(model, lam, point)
    final = _with_eigenvalue(session, point, certificate)
    return session.finish(point.u, True, "converged", 1.0, certificate=final, protocol="path", events=events,
                          warm_levels=warm_levels, levels_solved=len(states), path_states=np.array(states))


def _final_from_warm(session: Session, levels: np.ndarray, warm: np.ndarray):
    """(the path's answer from the neighbour's state at the last level alone, None), or (None,
    "failed" / "unstable") where that warm start did not converge / is not certified stable.

    A warm level starts from the neighbour's state at that level whatever the levels below it
    gave, so where the last level's warm start converges and is certified stable the full warm
    path ends in that same state (unless warm levels below fail in a row, WARM_FAILURES, and the
    path drops the warm start). The attempt has ``warm_final_iterations`` Newton iterations (60,
    as a warm level's ``warm_iterations``): more make large beams cheaper but let the optimiser sit
    on states its designs' own paths never reach (benchmarks/README.md, "warm_final_iterations").
    The levels below are returned as NaN (not solved for this
    design): a later design that needs its whole path loads them from its own states rather than
    from a design several steps old.
    """
    ctx, problem, opts = session.ctx, session.problem, session.opts
    ctx.rtol = None
    start = warm_point(problem, ctx.model, warm[-1], float(levels[-1]))
    nudge, ctx.lin.nudge = ctx.lin.nudge, ctx.lin.nudge or opts.nudge_warm_final
    try:
        _, point = _solve_at(session, [(float(levels[-1]), start.u)], float(levels[-1]), start,
                             ctx.counts.iterations + opts.level_iterations, opts.warm_final_iterations)
    except Failure as failure:
        ctx.lin.invalidate()
        if failure.reason == "callback":
            raise
        ctx.counts.failed(failure.reason)
        ctx.monitor.note(f"the last level's warm start failed ({failure.reason}): the whole path")
        return None, "failed"
    finally:
        ctx.lin.nudge = nudge
    certificate = session.certify_converged(point)
    if certificate.stable is not True:
        ctx.monitor.note("the last level's warm start is not certified stable: the whole warm path")
        return None, "unstable"
    ctx.counts.increments += 1
    session.extras["warm_start"] = "path, last level only"
    certificate = _with_eigenvalue(session, point, certificate)
    states = np.full_like(warm, np.nan)  # the levels below were not solved for this design
    states[-1] = point.u
    return session.finish(point.u, True, "converged", 1.0, certificate=certificate, protocol="path", events=[],
                          warm_levels=1, levels_solved=1, path_states=states), None


def _with_eigenvalue(session: Session, point: Point, certificate):
    """The answer's certificate, with its smallest eigenpair where ``estimate_eigenvalue`` asks for it
    (a level's own certificate has none)."""
    if session.opts.estimate_eigenvalue and certificate is not None and certificate.min_eigenvalue is None:
        return session.certify(point.u, estimate_eigenvalue=True, final=True)
    return certificate


def _check_warm_path(warm_path, levels: np.ndarray, n_dofs: int):
    if warm_path is None:
        return None
    warm = np.asarray(warm_path, dtype=float)
    if warm.shape != (len(levels), n_dofs):
        raise ValueError(f"warm_path must be ({len(levels)}, {n_dofs}) displacements at the path's levels, "
                         f"got {warm.shape}")
    return warm


def _solve_at(session: Session, history, lam: float, start: Point | None, budget_end: int,
              iterations: int | None = None, leash=None) -> Point:
    """Newton at load factor ``lam`` from ``start`` (or the predictor from ``history``), at most
    ``iterations`` (default max_increment_iterations). ``leash``: (κ weights, the last converged
    point, iteration allowance or 0) to stop with Failure("left-branch") as soon as an iterate is
    farther from the predictor than LEASH_RATIO times the predictor's own step, in the measure of
    :func:`_jumped`'s first test, which the converged point would then fail, and with
    Failure("crawled") once it has taken the allowance's iterations unconverged."""
    ctx = session.ctx
    ctx.counts.increment_attempts += 1
    if start is None:
        start = predict(ctx, history, lam)
    ctx.iteration_limit = budget_end
    iterations = iterations or session.opts.max_increment_iterations
    short = None  # a leashed increment's own iteration allowance, if it is the tighter
    if leash is not None:
        weights, previous, allowance = leash
        reach = LEASH_RATIO * _weighted_move(weights, start, previous)
        ctx.leash = lambda point: _weighted_move(weights, point, start) > reach
        if 0 < allowance < iterations:
            short = iterations = allowance
    try:
        point, _ = iterate(ctx, start, lam, ctx.counts.increment_attempts, iterations)
    except Failure as failure:
        if short is not None and failure.reason == "max-increment-iterations":
            raise Failure("crawled", f"not converged in {short} iterations (leash_iterations)") from None
        raise
    finally:
        ctx.leash = None
    return start, point


class _CrawlAllowance:
    """The iterations a leashed increment may take unconverged (``leash_iterations``; 0: no
    limit), doubled at each increment cut for it, for the rest of the path: where the path crawls
    on its branch (every increment slow to converge) it is cut a few times, not at every level."""

    def __init__(self, iterations: int):
        self.iterations = iterations


def _advance(session: Session, lam: float, point: Point, history, target: float, warm_u, events, weights,
             allowance: _CrawlAllowance):
    """From the stable state ``point`` at ``lam`` to the load level ``target``:
    (target, stable point there, its certificate, predictor history, did the warm start fail?).

    The level has ``level_iterations`` Newton iterations, renewed after a snap. An increment
    after which Newton has left the branch (:func:`_jumped`) is retried at half the size down to
    ``locate_tolerance``; there the structure leaves it as from an unstable state
    (:func:`_leave`)."""
    ctx, opts = session.ctx, session.opts
    budget_end = ctx.counts.iterations + opts.level_iterations
    step = target - lam
    certificate, warm_failed = None, False
    while lam < target - 1e-15:
        trial_lam = min(target, lam + step)
        if target - trial_lam < 1e-12:
            trial_lam = target
        start, fell = None, False
        if warm_u is not None and trial_lam == target:
            start = warm_point(session.problem, ctx.model, warm_u, trial_lam)
            session.extras["warm_start"] = "path"
        leashed = opts.abort_off_branch and start is None and step > opts.locate_tolerance
        leash = (weights, point, allowance.iterations) if leashed else None
        try:
            predicted, trial = _solve_at(session, history, trial_lam, start, budget_end,
                                         opts.warm_iterations if start is not None else None, leash)
        except Failure as failure:
            ctx.lin.invalidate()
            if failure.reason in ("max-iterations", "callback"):
                raise
            ctx.counts.failed(failure.reason)
            if failure.reason in ("left-branch", "crawled"):  # what _jumped would find once it converged: halve
                if failure.reason == "crawled":
                    allowance.iterations *= 2
                step *= 0.5
                continue
            ctx.monitor.note(f"load factor {trial_lam:.4f} from {lam:.4f} failed ({failure})")
            if start is not None:
                warm_u, warm_failed = None, True  # the neighbour's state did not lead here: load from our own
                continue
            rescued = _rescue(session, history, trial_lam) if failure.reason == "max-increment-iterations" else None
            if rescued is not None:
                predicted, trial = rescued
            elif step > opts.locate_tolerance:
                step *= 0.5
                continue
            else:  # located to locate_tolerance: the branch ends here (a fold); let the structure fall
                predicted, trial = _settle(session, history, trial_lam, failure)
                events.append(_event(lo=lam, hi=trial_lam, before=predicted, after=trial, min_eigenvalue=None,
                                     kind="fold"))
                ctx.monitor.note(f"no equilibrium near the branch past load factor {lam:.4f}: settled at {trial_lam:.4f}")
                budget_end = ctx.counts.iterations + opts.level_iterations
                fell = True
        if start is None and not fell and _jumped(session, weights, point, predicted, trial):
            if step > opts.locate_tolerance:  # approach the end of the branch in smaller increments
                step *= 0.5
                continue
            trial, min_eigenvalue = _leave(session, trial_lam, predicted, trial)
            events.append(_event(lo=lam, hi=trial_lam, before=predicted, after=trial, min_eigenvalue=min_eigenvalue,
                                 kind="fold"))
            ctx.monitor.note(f"the branch ends near load factor {trial_lam:.4f}: jumped to another state")
            budget_end = ctx.counts.iterations + opts.level_iterations
        certificate = session.certify_converged(trial)
        if certificate.stable is False:
            trial_lam, trial, certificate = _locate_and_snap(session, lam, history, trial_lam, trial,
                                                             events, budget_end)
            budget_end = ctx.counts.iterations + opts.level_iterations
        ctx.counts.increments += 1
        history = (history + [(trial_lam, trial.u)])[-2:]
        step = min(target - trial_lam, 2.0 * (trial_lam - lam))  # after a cut, grow back gradually
        lam, point = trial_lam, trial
    return lam, point, certificate, history, warm_failed


def _settle(session: Session, history, lam: float, failure: Failure):
    """The stable state the structure falls into at ``lam`` from the predictor, where its branch
    has ended: (predictor point, settled point), or the failure."""
    start = predict(session.ctx, history, lam)
    session.ctx.lin.invalidate()
    try:
        return start, _fall(session, lam, start)
    except Failure as settling:
        if settling.reason == "callback":
            raise
        raise Failure(failure.reason, f"no equilibrium at load factor {lam:.4f} after the fall "
                                      f"({settling.reason})") from None


def _rescue(session: Session, history, lam: float):
    """(predictor, converged point) at ``lam`` where Newton from the predictor crawled out of
    iterations: L-BFGS from the predictor, then Newton; None if that fails too."""
    start = predict(session.ctx, history, lam)
    try:
        point = _minimise_and_converge(session, lam, start)
    except Failure as failure:
        if failure.reason == "callback":
            raise
        session.ctx.lin.invalidate()
        return None
    session.ctx.monitor.note(f"load factor {lam:.4f}: converged by L-BFGS and Newton")
    return start, point


def _fall(session: Session, lam: float, start: Point) -> Point:
    """Settle at fixed load ``lam`` from ``start``, off its branch: Newton with
    ``snap_iterations``; a fall too long for that (grey and void material on the plateau carried
    far: projected Newton crawls at a few percent of its step) is minimised by L-BFGS (scipy) to
    FALL_RTOL and Newton converges from there within ``snap_iterations`` more."""
    ctx, opts = session.ctx, session.opts
    ctx.iteration_limit = ctx.counts.iterations + 2 * opts.snap_iterations  # settling has a budget of its own
    try:
        point, _ = iterate(ctx, start, lam, ctx.counts.increment_attempts, opts.snap_iterations)
        return point
    except Failure as failure:
        if failure.reason == "callback":
            raise
        ctx.monitor.note(f"Newton did not settle at load factor {lam:.4f} ({failure.reason}): L-BFGS")
    return _minimise_and_converge(session, lam, start, FALL_ROUNDS)


def _minimise_and_converge(session: Session, lam: float, start: Point, rounds: int = 1) -> Point:
    """L-BFGS from ``start``, then Newton at ``lam`` within ``snap_iterations`` (a budget of its own),
    a shifted factor preconditioning CG on the unshifted tangent (tangent.Linearisation.step):
    what L-BFGS leaves is mostly soft modes, which Newton on the shifted factor alone crawls along.

    ``rounds`` > 1 (a fall: :func:`_fall`): where Newton does not converge, L-BFGS again from its
    own last point and Newton with twice the budget, up to ``rounds`` times. A fall can start
    within FALL_RTOL of equilibrium, so that L-BFGS stops at once, and still slide grey material on
    the plateau a third of a millimetre down a valley too flat for ``snap_iterations`` Newton
    iterations (tests/test_flat_fall.py: 3 rounds). A solve that converged in the first round is
    unchanged."""
    ctx, opts = session.ctx, session.opts
    fallen = start
    for round_ in range(rounds):
        fallen = _minimise(session, fallen)
        ctx.lin.invalidate()
        budget = opts.snap_iterations * 2**round_
        ctx.iteration_limit = ctx.counts.iterations + budget
        everywhere, ctx.lin.shift_cg = ctx.lin.shift_cg, True  # past L-BFGS what is left is soft modes
        try:
            point, _ = iterate(ctx, fallen, lam, ctx.counts.increment_attempts, budget)
            return point
        except Failure as failure:
            if failure.reason == "callback" or round_ == rounds - 1:
                raise
            ctx.monitor.note(f"Newton did not converge the fall at load factor {lam:.4f} ({failure.reason}): "
                             f"L-BFGS again (round {round_ + 2} of {rounds})")
        finally:
            ctx.lin.shift_cg = everywhere


def _minimise(session: Session, start: Point) -> Point:
    """L-BFGS on Π over the free DOFs from ``start`` (constrained DOFs held), down to
    max|r_f| ≤ FALL_RTOL × the force scale or FALL_ITERATIONS iterations."""
    from scipy.optimize import minimize
    from threadpoolctl import threadpool_limits

    ctx = session.ctx
    model, free = ctx.model, ctx.model.free
    tolerance = FALL_RTOL * max(model.force_scale(start), ctx.atol)

    def energy_and_gradient(x):
        u = start.u.copy()
        u[free] = x
        point = model.point(u)
        if not point.finite:
            return np.inf, np.zeros_like(x)
        return point.energy, model.residual(point)[free].copy()

    with threadpool_limits(limits=1, user_api="blas"):  # threaded BLAS on its tiny vectors: 30× slower
        found = minimize(energy_and_gradient, start.u[free], jac=True, method="L-BFGS-B",
                         options={"maxiter": FALL_ITERATIONS, "maxfun": FALL_EVALUATIONS, "gtol": tolerance,
                                  "ftol": 0.0, "maxcor": 10})
    session.extras["lbfgs_iterations"] = session.extras.get("lbfgs_iterations", 0) + int(found.nit)
    u = start.u.copy()
    u[free] = found.x
    point = model.point(u)
    return point if point.finite and point.energy <= start.energy else start


def _locate_and_snap(session: Session, lo: float, history, hi: float, unstable: Point, events, budget_end):
    """Bisect λ in (lo, hi] to the first unstable state, snap there; (λ, settled point, certificate)."""
    opts = session.opts
    while hi - lo > opts.locate_tolerance:
        mid = 0.5 * (lo + hi)
        try:
            _, p_mid = _solve_at(session, history, mid, None, budget_end)
        except Failure as failure:
            if failure.reason in ("max-iterations", "callback"):
                raise
            session.ctx.lin.invalidate()
            hi = mid  # no equilibrium near the branch: the loss of stability lies below
            continue
        if session.certify_converged(p_mid).stable is False:
            hi, unstable = mid, p_mid
        else:
            lo = mid
            history = (history + [(mid, p_mid.u)])[-2:]
    settled, certificate, min_eigenvalue = _snap(session, hi, unstable)
    event = _event(lo=lo, hi=hi, before=unstable, after=settled, min_eigenvalue=min_eigenvalue)
    events.append(event)
    session.ctx.monitor.note(f"snap at load factor {hi:.4f} (stable up to {lo:.4f}): released "
                             f"{event.energy_released:.3e} kN·mm, largest move {event.largest_move_mm:.3e} mm")
    return hi, settled, certificate


def _event(lo: float, hi: float, before: Point, after: Point, min_eigenvalue, kind="unstable-branch") -> SnapEvent:
    move = (after.u - before.u).reshape(-1, 2)
    lengths = np.hypot(move[:, 0], move[:, 1])
    order = np.argsort(-lengths, kind="stable")[:MOVED_PARTICLES]
    return SnapEvent(load_factor=hi, stable_load_factor=lo, energy_before=before.energy, energy_after=after.energy,
                     min_eigenvalue=min_eigenvalue, moved_particles=tuple(int(i) for i in order),
                     largest_move_mm=float(lengths[order[0]]) if len(order) else 0.0, kind=kind)


def _bond_weights(problem) -> np.ndarray:
    """(M,) κ / max κ: how much a bond's change of elongation counts in :func:`_jumped` (void
    bonds, κ ≈ 1e-12, and a solid island's rigid motion in the void, which strains none of its
    bonds, count for nothing)."""
    largest = float(np.max(problem.kappa)) if len(problem.kappa) else 0.0
    return problem.kappa / largest if largest > 0 else np.ones(len(problem.kappa))


def _jumped(session: Session, weights: np.ndarray, previous: Point, predicted: Point, converged: Point) -> bool:
    """Did Newton leave the branch between ``previous`` and ``converged``?

    Either test says so: (1) Newton's correction to the predictor is larger than the
    predictor's own step, each measured as the largest change of a bond's elongation weighted
    by its κ (on a smooth branch the ratio shrinks with the increment; where the branch was
    left it grows);
    (2) under displacement control, the end of a branch (a fold) drops the reaction: the
    converged one far below the predictor's, which follows the branch (a stiffening material's
    reaction rises above a tangent prediction: no drop).
    """
    if _weighted_move(weights, converged, predicted) > JUMP_RATIO * _weighted_move(weights, predicted, previous):
        return True
    problem, model = session.problem, session.ctx.model
    if not len(problem.prescribed_dofs) or not np.any(problem.prescribed_mm != 0):
        return False
    reactions = [reaction_along_imposed(problem, model.residual(p) + problem.applied_forces)
                 for p in (previous, predicted, converged)]
    scale = max(abs(r) for r in reactions)
    return scale > 0 and reactions[1] - reactions[2] > JUMP_RTOL * scale


def _weighted_move(weights: np.ndarray, a: Point, b: Point) -> float:
    """The largest change of a bond's elongation between ``a`` and ``b``, weighted by κ (mm)."""
    return float(np.max(weights * np.abs(a.state.delta - b.state.delta), initial=0.0))


def _leave(session: Session, lam: float, predicted: Point, landed: Point):
    """Where the branch was left within ``locate_tolerance``: the state the structure falls into
    at ``lam``, and the smallest eigenvalue at the predictor (None if not estimated).

    Where the tangent at the predictor (next to the branch's end) has a negative eigenvalue, the
    fall starts along that mode, the side that lowers Π (a tie, as at a symmetric bifurcation,
    goes the mode's canonical way): the outcome then does not hang on which way round-off tipped
    Newton. Otherwise the state Newton landed in is kept.
    """
    certificate = session.certify(predicted.u, estimate_eigenvalue=True)
    if certificate.stable is not False:
        return landed, certificate.min_eigenvalue
    session.ctx.lin.invalidate()
    return _fall(session, lam, _along_mode(session.ctx, predicted, certificate.mode)), certificate.min_eigenvalue


def _snap(session: Session, lam: float, unstable: Point):
    """Leave the unstable state along its mode and settle at fixed load: (point, certificate, λ_min)."""
    ctx, opts = session.ctx, session.opts
    point, first_value = unstable, None
    for _ in range(MAX_SNAPS_PER_EVENT):
        certificate = session.certify(point.u, estimate_eigenvalue=True)
        if certificate.stable is not False:
            return point, certificate, first_value
        if first_value is None:
            first_value = certificate.min_eigenvalue
        start = _along_mode(ctx, point, certificate.mode)
        ctx.lin.invalidate()
        ctx.lin.tau = max(ctx.lin.tau, 1e-2)  # leave the branch with a positive-definite tangent
        point = _fall(session, lam, start)
    certificate = session.certify(point.u, estimate_eigenvalue=True)
    if certificate.stable is False:
        raise Failure("unstable", f"still unstable after {MAX_SNAPS_PER_EVENT} snaps at load factor {lam:.4f}")
    return point, certificate, first_value


def _along_mode(ctx, point: Point, mode) -> Point:
    """The lowest-Π point on ±β·mode from ``point`` (β doubling from 1e-3 × the step cap).

    The − side is taken only when it lowers Π by more than TIE_RTOL (relative) beyond the +
    side: at a symmetric bifurcation both sides lower it alike and the mode's canonical
    orientation (stability._normalised_mode) decides, not round-off."""
    model = ctx.model
    if mode is None:
        raise Failure("unstable", "no unstable mode to leave the branch along")
    direction = np.asarray(mode, dtype=float) / max(largest_nodal(mode), 1e-300)
    sides = []
    for sign in (1.0, -1.0):
        beta, candidate = 1e-3 * ctx.max_step, None
        while beta <= ctx.max_step:
            trial = model.point(point.u + sign * beta * direction)
            if not trial.finite or (candidate is not None and trial.energy >= candidate.energy):
                break
            candidate, beta = trial, 2.0 * beta
        sides.append(candidate)
    plus, minus = sides
    if plus is None and minus is None:
        return model.point(point.u + 1e-3 * ctx.max_step * direction)
    if plus is None or minus is None:
        return plus if minus is None else minus
    drop_plus, drop_minus = point.energy - plus.energy, point.energy - minus.energy
    margin = TIE_RTOL * max(abs(drop_plus), abs(drop_minus)) + 1e-13 * abs(point.energy)
    return minus if drop_minus > drop_plus + margin else plus
