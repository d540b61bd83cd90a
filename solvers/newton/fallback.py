"""The Newton → nudged Newton → FIRE → Newton chain: when Newton gives up, the same solve is
retried with ``nudge_true_tangent`` (``retry_nudged``); when that gives up too, damped dynamics
continue from the last converged state, then Newton polishes (DESIGN.md: "optionally hand the
last converged state to FIRE")."""
from __future__ import annotations

import time
from dataclasses import replace

from ..assembly import Workspace
from ..problem import EquilibriumProblem
from ..result import EquilibriumResult
from .options import NewtonOptions
from .path import extend_path
from .stepping import default_atol, newton_solve

FALLBACK_FTOL = 1e-4  # FIRE runs until max|r_f| ≤ this × Newton's force scale, then Newton polishes


def solve_with_fallback(problem: EquilibriumProblem, opts: NewtonOptions, *, workspace: Workspace | None,
                        fallback_options: dict | None, trace_path: bool, **call) -> EquilibriumResult:
    """Newton; if it stops without converging and ``opts.fallback == "fire"``, FIRE then Newton.

    The result then reads ``reason="converged-after-fallback"`` with ``stats["fallback"]`` (the
    FIRE run's reason, steps and seconds, Newton's reason, and ``nudged_retry``: the first solve's
    record where the nudged retry gave up too, else None), or the first reason followed
    by "(fallback failed)". Its counters add up all three solves (iterations: Newton's only).
    """
    first = newton_solve(problem, opts, workspace=workspace, trace_path=trace_path, **call)
    # a linear problem either solves in one factorisation or is singular (a mechanism):
    # neither a retry nor dynamics can help there; a callback that stopped Newton meant it
    if first.converged or first.reason == "callback" or problem.is_linear:
        return first
    if opts.retry_nudged and not opts.nudge_true_tangent:
        first = _retry_nudged(problem, opts, first, workspace=workspace, trace_path=trace_path, **call)
        if first.converged or first.reason == "callback":
            return first
    if opts.fallback is None:
        return first
    from .. import fire  # only needed on this rare path

    t0 = time.perf_counter()
    scale = max(first.stats.get("force_scale", 0.0), default_atol(problem))
    fire_options = {"ftol": FALLBACK_FTOL * scale, "etol": None, **(fallback_options or {})}
    dynamics = fire.solve(problem, initial_displacements=first.displacements.ravel(),
                          initial_load_factor=float(first.stats.get("load_factor", 0.0)), **fire_options)
    # the polish keeps the caller's tolerances and backend, not the budgets that just ran out
    defaults = NewtonOptions()
    polish = replace(opts, **{name: getattr(defaults, name) for name in (
        "max_iterations", "max_increment_iterations", "warm_iterations", "initial_increment", "min_increment",
        "max_increment", "adaptive_increments")}, protocol="continuation")
    polished = newton_solve(problem, polish, workspace=workspace, warm_start=dynamics.displacements,
                            callback=call.get("callback"), log=call.get("log", False))
    record = {"newton_reason": first.reason, "newton_iterations": first.iterations,
              "newton_load_factor": first.stats.get("load_factor", 0.0), "fire_reason": dynamics.reason,
              "fire_steps": dynamics.iterations, "fire_seconds": dynamics.seconds,
              "polish_reason": polished.reason, "seconds": time.perf_counter() - t0,
              "nudged_retry": first.stats.get("nudged_retry")}  # the first solve, where a nudged retry came between
    if not polished.converged:
        first.reason = f"{first.reason} (fallback failed)"
        chosen = first
    else:
        polished.reason = "converged-after-fallback"
        if first.path is not None:  # Newton's traced part of the curve, then the final equilibrium
            polished.path = extend_path(first.path, problem, polished)
        chosen = polished
    chosen.stats = {**chosen.stats, "fallback": record}
    if chosen is polished:  # FIRE's ramp, then a full-load Newton polish: not the quasi-static path
        chosen.protocol = f"{first.protocol} + fire fallback"
        chosen.events = first.events  # the snaps the path met before it gave up
    chosen.iterations = first.iterations + polished.iterations  # Newton's; FIRE's steps are in the record
    for name in ("force_evaluations", "factorisations", "solves"):
        setattr(chosen, name, sum(getattr(r, name) for r in (first, dynamics, polished)))
    chosen.seconds = first.seconds + record["seconds"]
    return chosen


def _retry_nudged(problem: EquilibriumProblem, opts: NewtonOptions, first: EquilibriumResult, *,
                  workspace: Workspace | None, trace_path: bool, **call) -> EquilibriumResult:
    """The same solve with ``nudge_true_tangent``, where ``first`` (without it) gave up: the retry's
    result, with ``stats["nudged_retry"]`` (the first solve's reason, iterations, load factor and
    seconds) and the work of both solves, whether the retry converged or not.

    A level of grey material on the plateau whose true tangent round-off makes indefinite can
    crawl on projected and shifted tangents where the nudged true tangent converges it in a few
    iterations (tests/test_crawling_level.py: the OC step that ended three_support_settlement
    weak's run converges in 53). The option is not the default because it changes outcomes of
    solves that converge without it (README, "nudge_true_tangent"); a retry changes none of them."""
    retried = newton_solve(problem, replace(opts, nudge_true_tangent=True), workspace=workspace,
                           trace_path=trace_path, **call)
    retried.stats = {**retried.stats, "nudged_retry": {
        "first_reason": first.reason, "first_iterations": first.iterations,
        "first_load_factor": first.stats.get("load_factor", 0.0), "first_seconds": first.seconds}}
    for name in ("iterations", "force_evaluations", "factorisations", "solves", "seconds"):
        setattr(retried, name, getattr(first, name) + getattr(retried, name))
    return retried
