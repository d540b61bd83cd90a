"""Newton gives up: the same solve retried with nudge_true_tangent, then the FIRE fallback finishes it
and Newton polishes."""
import numpy as np
import pytest

from solvers import newton


@pytest.fixture(scope="module")
def problem(three_support_top):
    return three_support_top(20, 7, "weak")[0]


@pytest.fixture(scope="module")
def reference(problem):
    res = newton.solve(problem, protocol="continuation", fallback=None)
    assert res.converged and res.reason == "converged" and "fallback" not in res.stats
    return res


def test_forced_fallback_matches_plain_newton(problem, reference):
    res = newton.solve(problem, protocol="continuation", max_iterations=2, fallback_options={"rate": 1e-3})
    assert res.converged and res.reason == "converged-after-fallback"
    info = res.stats["fallback"]
    assert info["newton_reason"] == "max-iterations" and info["fire_steps"] > 0
    assert info["polish_reason"] == "converged"
    # the nudged retry came first and gave up at the same budget: its first solve is on record
    assert info["nudged_retry"]["first_reason"] == "max-iterations"
    assert newton.solve(problem, protocol="continuation", max_iterations=2, retry_nudged=False,
                        fallback_options={"rate": 1e-3}).stats["fallback"]["nudged_retry"] is None
    assert res.energy == pytest.approx(reference.energy, rel=1e-9)
    assert res.reaction == pytest.approx(reference.reaction, rel=1e-7)
    assert np.allclose(res.displacements, reference.displacements, atol=1e-9)
    assert res.residual_norm <= res.stats["tolerance"]


def test_fallback_continues_from_a_partly_loaded_state(problem, reference):
    """Newton's budget runs out after the first increment; FIRE takes the remaining load from there."""
    res = newton.solve(problem, protocol="continuation", initial_increment=0.1, max_increment=0.1, max_iterations=10,
                       fallback_options={"rate": 1e-3}, trace_path=True)
    info = res.stats["fallback"]
    assert info["newton_reason"] == "max-iterations"
    assert 0.0 < info["newton_load_factor"] < 1.0
    assert res.reason == "converged-after-fallback"
    assert res.energy == pytest.approx(reference.energy, rel=1e-9)
    # the traced curve: Newton's converged increments, then the final equilibrium at full load
    assert res.path.load_factor[0] == pytest.approx(info["newton_load_factor"])
    assert res.path.displacement_mm[-1] == pytest.approx(0.4)
    assert res.path.energy[-1] == pytest.approx(reference.energy, rel=1e-9)


def test_fallback_off_reports_newton_failure(problem):
    res = newton.solve(problem, protocol="continuation", max_iterations=2, fallback=None)
    assert not res.converged and res.reason == "max-iterations"
    assert np.all(np.isfinite(res.displacements))


def test_unknown_fallback_is_an_error(problem):
    with pytest.raises(ValueError, match="fallback = 'lbfgs'"):
        newton.solve(problem, protocol="continuation", fallback="lbfgs")


def test_a_solve_that_gives_up_is_retried_nudged_before_the_fallback(settlement_weak_step30, monkeypatch):
    """three_support_settlement weak's OC step 30 (tests/test_crawling_level.py): its solve gives
    up (here after 10 iterations a level, to be quick), the retry with nudge_true_tangent converges
    from the warm last level; the result says so and counts both solves' work."""
    from dataclasses import replace

    from deto_newton.analysis import analyze_problem
    from solvers.newton import fallback

    problem, scene, warm = settlement_weak_step30
    solve = fallback.newton_solve
    monkeypatch.setattr(fallback, "newton_solve", lambda p, opts, **call: solve(
        p, opts if opts.nudge_true_tangent else replace(opts, level_iterations=10), **call))
    res = analyze_problem(problem, scene, warm_path=warm, fallback=None)
    retry = res.stats["nudged_retry"]
    assert res.converged and res.stable is True and res.reason == "converged" and res.protocol == "path"
    assert retry["first_reason"] == "max-iterations" and retry["first_load_factor"] < 1.0
    assert res.iterations > retry["first_iterations"] > 0 and res.stats["nudged_steps"] > 0
    off = analyze_problem(problem, scene, warm_path=warm, fallback=None, retry_nudged=False)
    assert not off.converged and "nudged_retry" not in off.stats


def test_history_marks_the_steps_whose_analysis_was_retried(three_support_top, monkeypatch):
    """Every first solve made to give up at once (a level budget of one iteration): every OC step's
    state is the nudged retry's, and history says so; without the patch no step is."""
    from dataclasses import replace

    import deto_newton as dn
    from deto_newton.run_output import retried_steps
    from solvers.newton import fallback

    scene = three_support_top(20, 7, "weak")[1]
    plain = dn.optimize(scene, progress=False, max_steps=2)
    solve = fallback.newton_solve
    monkeypatch.setattr(fallback, "newton_solve", lambda p, opts, **call: solve(
        p, opts if opts.nudge_true_tangent else replace(opts, level_iterations=1), **call))
    retried = dn.optimize(scene, progress=False, max_steps=2)
    assert [r["retried"] for r in plain.history] == [False, False]
    assert [r["retried"] for r in retried.history] == [True, True]
    assert all(r["protocol"] == "path" and r["solver_reason"] == "converged" for r in retried.history)
    assert [r["energy"] for r in retried.history] == pytest.approx([r["energy"] for r in plain.history], rel=1e-8)
    assert retried_steps(retried.history) == [1, 2] and retried_steps(plain.history) == []
    assert retried_steps([{"step": 3, "retried": "True"}, {"step": 4}]) == [3]  # read back from history.csv, or older
