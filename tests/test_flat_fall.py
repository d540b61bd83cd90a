"""A fall down a flat valley (issue 10): three_support_settlement weak at OC step 30 of a run at
commit 9ccbf10, where the path's branch ended near λ = 0.2183.

The stored state is the predictor at λ = 0.21875 past that fold: already within L-BFGS's
tolerance of an equilibrium (FALL_RTOL), so L-BFGS stops at once, while Newton slides grey
material on the force plateau about 0.34 mm down a valley too flat for ``snap_iterations``
(200) iterations; the run ended "equilibrium-failed" there. A fall now repeats L-BFGS and Newton
with twice the budget each round (quasistatic.FALL_ROUNDS) and settles in a certified stable
state. The test uses the option nudge_true_tangent, with which the fall takes about half the
Newton iterations it takes without (the issue-10 note of session 15).
"""
from pathlib import Path

import numpy as np

from solvers.newton import quasistatic
from solvers.newton.options import NewtonOptions
from solvers.newton.stepping import Session

STATE = Path(__file__).parent / "data" / "settlement_weak_flat_fall.npz"


def test_a_fall_down_a_flat_valley_settles_in_a_stable_state(case):
    with np.load(STATE) as saved:
        chi, u, load_factor = saved["chi"], saved["u"], float(saved["load_factor"])
    problem, _ = case("three_support_settlement", chi, material="weak")
    options = NewtonOptions(nudge_true_tangent=True)
    session = Session(problem, options, None, False, None, None, None, False)
    start = session.ctx.model.point(u)
    assert np.allclose(start.u[problem.prescribed_dofs], load_factor * problem.prescribed_mm)
    settled = quasistatic._fall(session, load_factor, start)
    assert session.ctx.counts.iterations > 2 * options.snap_iterations  # more than the one round it had before
    assert session.ctx.convergence.relative_residual <= options.acceptable_rtol  # converged or accepted
    assert session.certify_converged(settled).stable is True
    assert settled.energy < (1 - 1e-3) * start.energy  # a real fall: U drops 1.2 %
    move = np.hypot(*(settled.u - start.u).reshape(-1, 2).T)
    assert 0.2 < move[chi > 0.1].max() < 1.0  # mm: grey material slides (void particles drift farther)
