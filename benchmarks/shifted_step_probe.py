"""What a mechanism's shifted Newton step moves, at the crawling level of tests/test_crawling_level.py.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/shifted_step_probe.py [--exponent E] [--tau T]

Factors the tangent (projection τ) at the stored state plus the shift 10^E × mean K_ii, as
Newton's mechanism rule does (solvers/newton/tangent.py), and prints the DOFs the step
p = −(K + shift)⁻¹ r moves most, with their residual, K_ii and p·shift/r (1: the DOF moves by
r/shift, as a DOF in the tangent's near-null space does), then the relative residual after the
full step. A diagnosis tool, no timing claims.
"""
import argparse
from pathlib import Path

import numpy as np

import deto_newton as dn
from solvers.newton.options import NewtonOptions
from solvers.newton.stepping import Session

STATE = Path(__file__).parents[1] / "tests" / "data" / "settlement_weak_crawling_level.npz"
ROWS = 12


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--exponent", type=float, default=-10.0, help="shift = 10^E × mean K_ii (Newton's first: -10)")
    parser.add_argument("--tau", type=float, default=0.01, help="projection of the tangent (the level's: 0.01)")
    args = parser.parse_args()
    with np.load(STATE) as saved:
        chi, u = saved["chi"], saved["u"]
    problem = dn.equilibrium_problem(dn.load_case("three_support_settlement", material="weak"), chi)
    session = Session(problem, NewtonOptions(), None, False, None, None, None, False)
    model, backend, free = session.ctx.model, session.backend, session.ctx.model.free
    point = model.point(u)
    r = model.residual(point)[free]
    matrix, _, _ = model.tangent(point, args.tau)
    diagonal = matrix.diagonal()
    shift = float(np.mean(np.abs(diagonal))) * 10.0**args.exponent
    backend.factorize(matrix, shift)
    p = -backend.solve(r)
    print(f"shift {shift:.3e} kN/mm, atol {session.ctx.atol:.3e} kN, relative residual "
          f"{np.max(np.abs(r)) / model.force_scale(point):.3e}")
    for j in np.argsort(-np.abs(p))[:ROWS]:
        dof = int(free[j])
        i = dof // 2
        x, y = problem.positions[i]
        print(f"  particle {i:5d} ({'xy'[dof % 2]}) at ({x:5.1f}, {y:5.1f}) mm, χ {chi[i]:.3g}: p {p[j]:+.2e} mm, "
              f"r {r[j]:+.2e} kN, K_ii {diagonal[j]:.2e}, p·shift/r {-p[j] * shift / r[j]:.2f}")
    moved = u.copy()
    moved[free] += p
    after = model.point(moved)
    print(f"after the full step: relative residual "
          f"{np.max(np.abs(model.residual(after)[free])) / model.force_scale(after):.3e}, ΔΠ {after.energy - point.energy:.2e} kN·mm")


if __name__ == "__main__":
    main()
