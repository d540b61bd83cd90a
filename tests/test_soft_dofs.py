"""Converged soft DOFs held in a shifted Newton step (solvers/newton/tangent.py, _held_dofs).

The stored state is a load level of three_support_settlement weak at OC step 15 where Newton
crawled (``benchmarks/replay_step.py``): a grey chain on the bottom edge (χ 0.13–0.21), bonded
to the rest only through void particles, at a relative residual of 1.1e-10 against the
tolerance of 1.0e-10, every iteration a shifted one, void particles drifting by r/shift.
"""
from pathlib import Path

import numpy as np
import pytest

from solvers.newton import iteration, tangent
from solvers.newton.events import Failure
from solvers.newton.options import NewtonOptions
from solvers.newton.stepping import Session

STATE = Path(__file__).parent / "data" / "settlement_weak_crawling_level.npz"


@pytest.fixture(scope="module")
def crawling_level(case):
    with np.load(STATE) as saved:
        chi, u, load_factor = saved["chi"], saved["u"], float(saved["load_factor"])
    problem, _ = case("three_support_settlement", chi, material="weak")
    return problem, u, load_factor


def newton_at(problem, u, load_factor, budget):
    """Newton at the stored state to rtol 1e-11 (the level needed 1e-10: crawling, Newton slipped
    under it after 22 more iterations, at 0.5 % a step)."""
    session = Session(problem, NewtonOptions(rtol=1e-11), None, False, None, None, None, False)
    ctx = session.ctx
    ctx.lin.tau, ctx.lin.mechanism = tangent.TAU_FIRST, True  # where the crawling level's Newton was
    start = ctx.model.point(u)
    assert np.allclose(start.u[problem.prescribed_dofs], load_factor * problem.prescribed_mm)
    point, iterations = iteration.iterate(ctx, start, load_factor, 1, budget)
    return ctx, point, iterations


def test_the_crawling_level_converges_once_the_void_is_held(crawling_level):
    problem, u, load_factor = crawling_level
    ctx, point, iterations = newton_at(problem, u, load_factor, budget=10)
    assert iterations <= 3
    assert ctx.convergence.residual_norm <= ctx.convergence.tolerance
    assert ctx.convergence.relative_residual < 1e-11


def test_without_holding_it_crawls(crawling_level, monkeypatch):
    problem, u, load_factor = crawling_level
    monkeypatch.setattr(iteration, "HOLD_NEAR", 0.0)
    with pytest.raises(Failure, match="max-increment-iterations"):
        newton_at(problem, u, load_factor, budget=30)


def test_held_dofs_are_soft_converged_and_hide_no_energy():
    base = 1.0
    residual = np.array([1e-13, 1e-13, 1e-9, 1e-13, 1e-11])
    diagonal = np.array([1e-9, 5.0, 1e-9, -1e-8, 1e-12])  # soft, stiff, soft, soft (negative), soft
    held = tangent._held_dofs(residual, diagonal, base, below=1e-12, energy=1.0)
    assert sorted(held.tolist()) == [0, 3]  # the stiff DOF and the two above the residual bound stay free
    # the energy a held DOF could still release, r²/2|K| (K floored at the smallest shift), is budgeted:
    release = {dof: residual[dof] ** 2 / (2 * max(abs(diagonal[dof]), 1e-10)) for dof in (0, 3)}
    least = min(release, key=release.get)
    assert tangent._held_dofs(residual, diagonal, base, below=1e-12, energy=release[least]).tolist() == [least]
    assert tangent._held_dofs(residual, diagonal, base, below=1e-12, energy=0.0).size == 0
