"""A load level where Newton crawled (issue 10): three_support_settlement weak at OC step 15.

The stored state is the last iterate of the level λ = 0.475 (``benchmarks/replay_step.py``): a
grey chain on the bottom edge (χ 0.13–0.21), bonded to the rest only through void particles, at
a relative residual of 1.1e-10 against the level's 1e-10, every iteration a shifted one. A
cluster of void particles in the tangent's near-null space moved rigidly by r/shift (1.3e-4 mm,
from residuals of 5e-13 kN, below the round-off floor ``atol``) every iteration, and the chain
bonded to it gained 0.5 % a step for 150 iterations. Shifted steps now hold soft DOFs whose
residual is at round-off (``solvers/newton/tangent._held_dofs``); without that this test fails.
"""
from pathlib import Path

import numpy as np

from solvers.newton import iteration, tangent
from solvers.newton.options import NewtonOptions
from solvers.newton.stepping import Session

STATE = Path(__file__).parent / "data" / "settlement_weak_crawling_level.npz"


def test_a_crawling_level_converges_in_a_few_iterations(case):
    with np.load(STATE) as saved:
        chi, u, load_factor = saved["chi"], saved["u"], float(saved["load_factor"])
    problem, _ = case("three_support_settlement", chi, material="weak")
    session = Session(problem, NewtonOptions(rtol=1e-11), None, False, None, None, None, False)
    ctx = session.ctx
    ctx.lin.tau, ctx.lin.mechanism = tangent.TAU_FIRST, True  # where the crawling level's Newton was
    start = ctx.model.point(u)
    assert np.allclose(start.u[problem.prescribed_dofs], load_factor * problem.prescribed_mm)
    iteration.iterate(ctx, start, load_factor, 1, 10)
    assert ctx.convergence.relative_residual < 1e-11 and ctx.lin.shifted_steps > 0


def test_a_shifted_step_holds_only_soft_dofs_at_round_off():
    residual = np.array([1e-13, 1e-13, 1e-9, 1e-13])
    diagonal = np.array([1e-12, 1.0, 1e-12, 1e-7])  # soft, stiff, soft but out of balance, soft
    held = tangent._held_dofs(residual, diagonal, base=1.0, round_off=1e-12)
    assert held.tolist() == [0, 3]
    assert tangent._held_dofs(residual, diagonal, base=1.0, round_off=0.0).size == 0
