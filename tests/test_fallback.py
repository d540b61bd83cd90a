"""Newton's FIRE fallback: a Newton run that gives up is finished by FIRE and polished by Newton."""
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
