"""The OC loop damps a 2-cycle (issue 12): an update at its move limit that points back against
the last one halves the damping exponent α while the design oscillates, and α doubles back after."""
import numpy as np
import pytest

import deto_newton as dn
from deto_newton.checkpoint import OptimizationState
from deto_newton.optimize import _reverses


def test_reversal_is_an_update_at_its_move_limit_pointing_back():
    chi = np.full(4, 0.5)
    previous = np.array([0.1, -0.1, 0.05, 0.0])
    state = OptimizationState(step=2, chi=chi, displacements=None, history=[], analysed_chi=chi - previous)
    assert _reverses(-previous, state, move=0.1)
    assert not _reverses(-0.5 * previous, state, move=0.1)  # not at the move limit: converging, not cycling
    assert not _reverses(np.array([0.1, 0.1, 0.0, 0.0]), state, move=0.1)  # orthogonal to the last update
    assert not _reverses(-previous, OptimizationState(step=0, chi=chi, displacements=None, history=[]), move=0.1)


@pytest.fixture(scope="module")
def small_cantilever():
    """The 20 × 7 cantilever (lin): plain OC 2-cycles at the move limit from step ~30 on
    (U alternating 0.0094083 / 0.0094761 kN·mm, max change 0.1 to step 200)."""
    scene = dn.load_case("cantilever", nelx=20, nely=7)
    return scene, dn.optimize(scene, progress=False)


def test_a_cycling_design_is_damped_until_it_converges(small_cantilever):
    scene, opt = small_cantilever
    assert opt.converged and len(opt.history) < 100
    damped = [r for r in opt.history if r["alpha"] < scene.optimization.alpha]
    assert damped and any(r["oscillating"] for r in opt.history)
    assert opt.history[-1]["max_change"] < scene.optimization.tol
    target = scene.optimization.f
    assert all(abs(r["volume_fraction"] - target) < 1e-9 for r in opt.history)
    # a damped cycle ends higher than either state of the cycle (maximum stiffness under imposed displacement)
    assert opt.history[-1]["energy"] > 0.0094761


def test_a_run_that_does_not_oscillate_is_plain_oc():
    scene = dn.load_case("cantilever", nelx=45, nely=15)
    opt = dn.optimize(scene, progress=False, max_steps=25)
    assert not any(r["oscillating"] for r in opt.history)
    assert {r["alpha"] for r in opt.history} == {scene.optimization.alpha}


def test_a_resumed_oscillating_run_ends_as_the_uninterrupted_one(small_cantilever, tmp_path):
    scene, opt = small_cantilever
    first = next(i for i, r in enumerate(opt.history) if r["oscillating"]) + 1  # stop inside the damped phase
    checkpoint = tmp_path / "checkpoint.npz"
    dn.optimize(scene, progress=False, max_steps=first, checkpoint=checkpoint)
    resumed = dn.optimize(scene, progress=False, checkpoint=checkpoint, resume=True)
    assert np.array_equal(resumed.chi, opt.chi)
    columns = ("energy", "max_change", "alpha", "oscillating", "move")
    assert [[r[c] for c in columns] for r in resumed.history] == [[r[c] for c in columns] for r in opt.history]


def test_a_damped_update_is_not_taken_for_convergence():
    """Convergence is judged on the update with the full α: a damped one is small because α is."""
    from deto_newton.oc import oc_update
    from deto_newton.optimize import MIN_ALPHA_FRACTION, _undamped_change

    opt = dn.load_case("cantilever").optimization
    chi, s_hat = np.full(10, 0.5), np.linspace(1.0, 1.5, 10)
    alpha = MIN_ALPHA_FRACTION * opt.alpha
    damped, _ = oc_update(chi, s_hat, 5.0, alpha=alpha, move=opt.move, chi_min=opt.chi_min)
    change = np.max(np.abs(damped - chi))
    assert change < opt.tol < _undamped_change(chi, s_hat, 5.0, opt, opt.move, alpha, change)
