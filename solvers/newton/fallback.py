"""The Newton → FIRE → Newton chain: when Newton gives up, damped dynamics continue from the
last converged state, then Newton polishes (DESIGN.md: "optionally hand the last converged
state to FIRE")."""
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
    FIRE run's reason, steps and seconds, Newton's first reason), or the first reason followed
    by "(fallback failed)". Its counters add up all three solves (iterations: Newton's only).
    """
    first = newton_solve(problem, opts, workspace=workspace, trace_path=trace_path, **call)
    # a linear problem either solves in one factorisation or is singular (a mechanism):
    # dynamics cannot help there; a callback that stopped Newton meant it
    if first.converged or opts.fallback is None or first.reason == "callback" or problem.is_linear:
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
              "polish_reason": polished.reason, "seconds": time.perf_counter() - t0}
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
