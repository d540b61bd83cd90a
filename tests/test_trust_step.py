"""``trust_steps``: a Newton step longer than the cap re-solved on K + σI (solvers/newton/iteration.py).

The stored state is the warm start of load level λ = 0.25 of the main job's OC step 8 (the previous
design's state there, benchmarks/replay_step.py on the checkpoint after step 7): grey particles on
the bottom edge (χ 0.1–0.2) whose bonds sit on the weak plateau, so the tangent has near-null
directions and a residual of 1e-10 of the force scale asks for moves beyond the cap (half the
shortest bond). Clipping such a step and line-searching it left the level crawling at a relative
residual of ~1e-9 for 150 iterations (the replayed step took 4,645 iterations, 93 s); the shifted
re-solve keeps the stiff DOFs' Newton step and moves the near-null ones at most the cap. It is an
option, off by default: on other designs it damps light-grey DOFs and crawls where clipping does not
(benchmarks/README.md).
"""
from pathlib import Path

import numpy as np

from solvers.linalg import dot
from solvers.newton import iteration
from solvers.newton.events import Failure
from solvers.newton.linesearch import largest_nodal
from solvers.newton.options import NewtonOptions
from solvers.newton.stepping import Session, warm_point

STATE = Path(__file__).parent / "data" / "main_job_step8_capped_level.npz"


def _level(case, trust_steps=True, **options):
    with np.load(STATE) as saved:
        chi, u, load_factor = saved["chi"], saved["u"], float(saved["load_factor"])
    problem, _ = case("three_support_top", chi, material="weak")
    session = Session(problem, NewtonOptions(trust_steps=trust_steps, **options), None, False, None, None, None, True)
    return session.ctx, warm_point(problem, session.ctx.model, u, load_factor), load_factor


def test_a_level_whose_newton_steps_exceed_the_cap_converges_with_trust_steps(case):
    ctx, start, load_factor = _level(case)
    point, iterations = iteration.iterate(ctx, start, load_factor, 1, 25)
    assert ctx.convergence.relative_residual <= 1e-10 and iterations <= 25
    assert ctx.lin.trust_factorisations > 0  # the level did need the shifted re-solve
    assert point.energy <= start.energy


def test_clipped_the_same_level_crawls(case):
    """Clipped steps (the default) on the same level, without the acceptable-residual rule, need
    several times the iterations: 93 with OpenBLAS's two threads, 155 with one (round-off decides
    how long the crawl lasts), against 16. With the rule (the default) the crawl is accepted once
    it has stayed within acceptable_rtol for acceptable_iterations."""
    ctx, start, load_factor = _level(case, acceptable_iterations=0)
    _, trusted = iteration.iterate(ctx, start, load_factor, 1, 400)
    ctx, start, load_factor = _level(case, trust_steps=False, acceptable_iterations=0)
    try:
        _, clipped = iteration.iterate(ctx, start, load_factor, 1, 400)
    except Failure:
        clipped = np.inf
    assert clipped >= 3 * trusted and ctx.lin.trust_factorisations == 0
    ctx, start, load_factor = _level(case, trust_steps=False)
    _, accepted = iteration.iterate(ctx, start, load_factor, 1, 400)
    assert accepted < clipped and ctx.convergence.criterion == "acceptable-residual"
    assert ctx.convergence.relative_residual <= ctx.options.acceptable_rtol


def test_the_shifted_step_stays_within_the_cap_and_descends(case):
    ctx, start, _ = _level(case)
    ctx.lin.factor(start)
    r_f = ctx.model.residual(start)[ctx.model.free]
    newton = np.zeros(start.u.shape)
    newton[ctx.model.free] = -ctx.lin.solve(r_f)
    ctx.max_step = 0.1 * largest_nodal(newton)  # a cap the Newton step exceeds tenfold
    step = iteration._trust_step(ctx, start, r_f)
    assert largest_nodal(step) <= ctx.max_step * (1 + 1e-12)
    assert dot(r_f, step[ctx.model.free]) < 0
    assert ctx.model.point(start.u + step).energy < start.energy
