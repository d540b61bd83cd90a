"""``nudge_warm_final``: a warm path's last-level attempt converged with the nudged true tangent.

The stored state is the main job's OC step 8 (tests/data/main_job_step8_warm_final.npz: the design
it analyses and step 7's state at the full load, the only level step 7 solved; made by
``dn.optimize(scene, max_steps=8, callback=steps.append)`` with ``steps[7].chi`` and
``steps[6].equilibrium.stats["path_states"][-1]``). Grey material on the plateau leaves the true
tangent's smallest eigenvalue at round-off, so its factorisation fails and the projection ladder
removes the curvature Newton converges with: at acceptable_rtol 1e-9 the last level took 50 of its
60 warm_iterations, and a change of round-off in the steps before tipped it over, into a whole path
of 40 levels and 12 snaps (README, "nudge_warm_final"); at the default 1e-8 the crawl is accepted
after 23 (at 1.2e-9 of the force scale). Nudged, the same state in 9 iterations, converged to rtol.
"""
import numpy as np
import pytest

from deto_newton.analysis import analyze_problem
from solvers.newton import NewtonOptions


def test_the_nudged_warm_last_level_reaches_the_same_state_in_a_few_iterations(main_job_step8):
    problem, scene, warm = main_job_step8
    weights = problem.kappa / problem.kappa.max()
    ladder, nudged = (analyze_problem(problem, scene, warm_path=warm, estimate_eigenvalue=False, nudge_warm_final=on)
                      for on in (False, True))
    for res in (ladder, nudged):
        assert res.converged and res.stable is True
        assert res.stats["levels_solved"] == 1 and res.stats["warm_start"] == "path, last level only"
    assert nudged.stats["nudged_steps"] > 0 and ladder.stats["nudged_steps"] == 0
    assert nudged.energy == pytest.approx(ladder.energy, rel=1e-10)
    assert nudged.reaction == pytest.approx(ladder.reaction, rel=1e-10)
    # the same state but for void and light-grey particles (χ ≤ 0.2) that float on the plateau at no
    # cost (up to 0.2 mm apart): every bond's elongation agrees once weighted by its κ
    assert np.max(weights * np.abs(nudged.elongations - ladder.elongations)) < 1e-10
    rtol = NewtonOptions().rtol  # the nudged level converges; the ladder's crawl is accepted above rtol
    assert nudged.stats["relative_residual"] <= rtol < ladder.stats["relative_residual"]
    assert ladder.iterations >= 2 * nudged.iterations and nudged.iterations <= 15


def test_the_last_level_attempt_has_its_own_budget(main_job_step8):
    """``warm_final_iterations`` (not ``warm_iterations``) bounds the last-level attempt: the ladder needs
    23 iterations there, so with warm_iterations 5 the last level alone still gives the answer, and with
    warm_final_iterations 5 the attempt fails and the whole path follows (from rest: the step's
    warm path knows only its last level)."""
    problem, scene, warm = main_job_step8
    options = dict(warm_path=warm, estimate_eigenvalue=False, nudge_warm_final=False)
    default = analyze_problem(problem, scene, **options)
    tight_warm = analyze_problem(problem, scene, warm_iterations=5, **options)
    assert default.iterations > 5 and default.stats["levels_solved"] == 1
    assert tight_warm.stats["warm_start"] == "path, last level only"
    assert tight_warm.energy == default.energy and tight_warm.iterations == default.iterations
    whole = analyze_problem(problem, scene, warm_final_iterations=5, **options)
    assert whole.converged and whole.stable is True
    assert whole.stats["levels_solved"] == 40 and whole.stats["warm_start"] == "path, last level failed: from rest"
    with pytest.raises(ValueError, match="warm_final_iterations = 0 must be an integer >= 1"):
        NewtonOptions(warm_final_iterations=0)
