"""A load level where Newton crawls (issue 10): three_support_settlement weak at OC step 15.

The stored state is the last iterate of the level λ = 0.475 (``benchmarks/replay_step.py``): a
grey chain on the bottom edge (χ 0.13–0.21), bonded to the rest only through void particles, at
a relative residual of 1.1e-10 against the level's 1e-10, every iteration a shifted one, void
particles drifting by r/shift (1.3e-4 mm) each iteration. Holding the converged soft DOFs
converges it in one step (tried at commit 4746bf3 and reverted: benchmarks/README.md); by
default Newton gains 0.5 % a step, and such a level is accepted at the acceptable residual
(``acceptable_rtol``, ``acceptable_iterations``: solvers.newton.iteration), which the second test
checks. With the option ``nudge_true_tangent`` (the true tangent shifted by 1e-10 of its largest
diagonal entry instead of projected: solvers.newton.tangent) the level converges in a few
iterations, which the first test checks.

The same run's OC step 30 (a run at commit 9ccbf10, session 14) ended it "equilibrium-failed":
its last level's warm start and then its whole path from rest crawled out of their iterations
at λ = 0.2 (about 70 s). With the option the last level's warm start converges in about 50
iterations, which the last test checks.
"""
from pathlib import Path

import numpy as np
import pytest

from solvers.newton import iteration, tangent
from solvers.newton.events import Failure
from solvers.newton.options import NewtonOptions
from solvers.newton.stepping import Session

STATE = Path(__file__).parent / "data" / "settlement_weak_crawling_level.npz"


def test_a_nudged_true_tangent_converges_the_crawling_level_in_a_few_iterations(case):
    options = NewtonOptions(rtol=1e-11, acceptable_iterations=0, nudge_true_tangent=True)
    ctx, start, load_factor = _crawling_level(case, options)
    point, iterations = iteration.iterate(ctx, start, load_factor, 1, 10)
    assert ctx.convergence.relative_residual < 1e-11
    assert ctx.lin.modified_steps == 0 and ctx.lin.tau_used == 0.0 and iterations <= 3  # no projection: the true tangent's curvature
    assert 0 <= start.energy - point.energy <= options.etol * point.energy_scale  # the same state, converged


def test_a_crawling_level_is_accepted_at_the_acceptable_residual(case):
    options = NewtonOptions(rtol=1e-11)  # the level's residual crawls at 1.1e-10
    ctx, start, load_factor = _crawling_level(case, options)
    point, iterations = iteration.iterate(ctx, start, load_factor, 1, options.max_increment_iterations)
    done = ctx.convergence
    assert done.criterion == "acceptable-residual" and ctx.counts.accepted == 1
    assert iterations <= options.acceptable_iterations + 5
    assert done.residual_norm <= options.acceptable_rtol * done.force_scale + ctx.atol
    assert done.relative_residual > options.rtol  # not converged to rtol: accepted, and it says so
    assert 0 <= start.energy - point.energy <= options.etol * point.energy_scale  # the crawl gains nothing
    # without the rule the same level runs out of iterations
    ctx, start, load_factor = _crawling_level(case, NewtonOptions(rtol=1e-11, acceptable_iterations=0))
    with pytest.raises(Failure, match="no convergence in 30 iterations"):
        iteration.iterate(ctx, start, load_factor, 1, 30)


def _crawling_level(case, options):
    """(Newton context, the stored iterate as a point, its load factor), the tangent where it was."""
    with np.load(STATE) as saved:
        chi, u, load_factor = saved["chi"], saved["u"], float(saved["load_factor"])
    problem, _ = case("three_support_settlement", chi, material="weak")
    session = Session(problem, options, None, False, None, None, None, False)
    ctx = session.ctx
    ctx.lin.tau, ctx.lin.mechanism = tangent.TAU_FIRST, True  # where the crawling level's Newton was
    start = ctx.model.point(u)
    assert np.allclose(start.u[problem.prescribed_dofs], load_factor * problem.prescribed_mm)
    return ctx, start, load_factor


def test_a_nudged_true_tangent_converges_the_step_whose_run_failed(settlement_weak_step30):
    from deto_newton.analysis import analyze_problem

    problem, scene, warm = settlement_weak_step30
    result = analyze_problem(problem, scene, warm_path=warm, fallback=None, nudge_true_tangent=True)
    assert result.converged and result.stable is True and result.stats["load_factor"] == 1.0
    assert result.stats["warm_start"] == "path, last level only" and result.iterations <= 100
    assert result.stats["relative_residual"] <= NewtonOptions().acceptable_rtol
    assert result.stats["nudged_steps"] > 0
