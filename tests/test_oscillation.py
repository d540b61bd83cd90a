"""The OC loop damps a 2-cycle (issue 12): an update at its move limit that points back against
the last one halves the damping exponent α while the design oscillates, and α doubles back after;
with ``optimization.adapt_move`` (the default) each particle's move limit also shrinks where its
χ turns back and grows back where it keeps its direction (MMA's rule)."""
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
    (U alternating 0.0094083 / 0.0094761 kN·mm, max change 0.1 to step 200). With the move limits
    fixed and the sensitivities not averaged, so that the α damping is what acts (with adapt_move it
    converges without it)."""
    scene = dn.load_case("cantilever", nelx=20, nely=7, adapt_move=False, average_sensitivities=False)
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
    """Neither α nor the move limits change in a run that never oscillates (with adapt_move on)."""
    scene = dn.load_case("cantilever", nelx=45, nely=15)
    opt = dn.optimize(scene, progress=False, max_steps=25)
    assert not any(r["oscillating"] for r in opt.history)
    assert {r["alpha"] for r in opt.history} == {scene.optimization.alpha}
    assert {(r["narrowed"], r["held"], r["min_move"]) for r in opt.history} == {(0, 0, scene.optimization.move)}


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


def test_a_move_limit_shrinks_where_chi_turns_back_and_grows_back_where_it_keeps_on():
    """MMA's rule on each particle's move limit: × MOVE_SHRINK on a turn, × MOVE_GROW when the
    direction holds, unchanged where either change is zero, within [MIN_MOVE_SCALE, 1]."""
    from deto_newton.optimize import MIN_MOVE_SCALE, MOVE_GROW, MOVE_SHRINK, _adapted_move_scale

    chi = np.full(5, 0.5)
    last = np.array([0.1, -0.1, 0.05, 0.0, 0.02])
    scale = np.array([0.5, 0.5, 0.9, 0.5, MIN_MOVE_SCALE])
    state = OptimizationState(step=3, chi=chi, displacements=None, history=[], analysed_chi=chi - last,
                              move_scale=scale)
    trial = np.array([-0.05, -0.02, 0.01, 0.1, -0.001])
    expected = [0.5 * MOVE_SHRINK, 0.5 * MOVE_GROW, 1.0, 0.5, MIN_MOVE_SCALE]
    assert np.allclose(_adapted_move_scale(state, trial), expected)
    first = OptimizationState(step=3, chi=chi, displacements=None, history=[], analysed_chi=chi - last)
    assert np.allclose(_adapted_move_scale(first, trial), [MOVE_SHRINK, 1, 1, 1, MOVE_SHRINK])  # from the full limit
    assert _adapted_move_scale(OptimizationState(step=0, chi=chi, displacements=None, history=[]), trial) is None


def test_a_particle_held_at_its_narrowed_limit_is_not_settled():
    """A particle moving its whole narrowed limit the way it moved last time is creeping back up
    (its limit grows by MOVE_GROW a step), so the run is not converged however small that move."""
    from deto_newton.optimize import _held

    chi = np.full(3, 0.5)
    last = np.array([0.002, 0.002, -0.002])
    state = OptimizationState(step=3, chi=chi, displacements=None, history=[], analysed_chi=chi - last)
    limits = 0.1 * np.array([0.02, 0.02, 1.0])
    assert _held(np.array([0.002, -0.002, -0.002]), state, limits, 0.1) == 1  # only the first: same way, at its limit
    assert _held(np.array([0.001, 0.001, -0.1]), state, limits, 0.1) == 0  # inside the limit / not narrowed
    assert _held(np.array([0.002, 0.002, 0.0]), state, 0.1, 0.1) == 0  # the full limit
    assert _held(np.array([0.002, 0.002, -0.002]), state, 0.002, 0.1) == 3  # a retreat's halvings narrow every limit
    assert _held(np.array([0.002, 0.002, -0.002]), OptimizationState(step=0, chi=chi, displacements=None, history=[]),
                 0.002, 0.1) == 0  # the first update has no last change


@pytest.fixture(scope="module")
def cycling_weak_c():
    """three_support_settlement, weak_c, 24 × 8: with fixed move limits and α damping alone (the
    sensitivities not averaged) the run is still at max_steps 150 with max changes 0.03-0.06 (U 0.17914 kN·mm); its objective jumps as designs
    snap into other states. With adapt_move it converged in 64 steps (U 0.179236 kN·mm) when the
    limits adapted from the first update on, in 81 steps from the first oscillation on (the rule: U 0.179239),
    in 66 with the sensitivities averaged from then on too (U 0.179263, bench_oscillation.py). Shown
    without the stagnation rule, which halves the move limit at step 33 and so ends the run sooner,
    objective-settled at step 38 (U 0.180758; tests/test_stagnation.py). Warm-started steps, as measured
    (the case file loads every design from rest since e8b3d21)."""
    scene = dn.load_case("three_support_settlement", material="weak_c", nelx=24, nely=8, stagnation_window=0,
                         warm_path=True)
    return scene, dn.optimize(scene, progress=False, max_steps=150)


def test_adapted_move_limits_settle_a_weak_c_run_that_cycles_with_fixed_ones(cycling_weak_c):
    scene, opt = cycling_weak_c
    opt_settings = scene.optimization
    assert opt.converged, [round(r["max_change"], 3) for r in opt.history[-10:]]
    last = opt.history[-1]
    assert last["undamped_change"] < opt_settings.tol and last["held"] == 0
    assert last["narrowed"] > 0 and last["min_move"] < opt_settings.move  # the limits did the settling
    assert all(abs(r["volume_fraction"] - opt_settings.f) < 1e-9 for r in opt.history)
    assert all(r["stable"] for r in opt.history) and opt.equilibrium.stable
    best = max(r["energy"] for r in opt.history)
    # OC is no descent method (it follows filtered sensitivities): U plateaus near 0.1807-0.1810 kN·mm
    # from step 22 to 58 and then drifts down 1 % before the run settles, so "near the best", not "the best"
    assert last["energy"] > 0.98 * best


def test_a_resumed_run_with_adapted_limits_ends_as_the_uninterrupted_one(tmp_path):
    scene = dn.load_case("cantilever", nelx=20, nely=7)
    whole = dn.optimize(scene, progress=False)
    assert any(r["narrowed"] for r in whole.history[:10]) and not whole.history[0]["narrowed"]
    checkpoint = tmp_path / "checkpoint.npz"
    dn.optimize(scene, progress=False, max_steps=10, checkpoint=checkpoint)
    resumed = dn.optimize(scene, progress=False, checkpoint=checkpoint, resume=True)
    assert np.array_equal(resumed.chi, whole.chi)
    columns = ("energy", "max_change", "narrowed", "held", "min_move", "alpha")
    assert [[r[c] for c in columns] for r in resumed.history] == [[r[c] for c in columns] for r in whole.history]


def test_a_resumed_run_whose_last_step_was_held_back_goes_on(tmp_path):
    """A step whose change was below tol only because particles were held at narrowed limits is not
    convergence after a resume either."""
    import json

    from deto_newton.checkpoint import load_checkpoint, save_checkpoint
    from deto_newton.optimize import _fingerprint

    scene = dn.load_case("cantilever", nelx=20, nely=7)
    checkpoint = tmp_path / "checkpoint.npz"
    dn.optimize(scene, progress=False, max_steps=10, checkpoint=checkpoint)
    fingerprint = str(np.load(checkpoint)["fingerprint"])
    assert fingerprint == _fingerprint(scene, "newton", {})
    state = load_checkpoint(checkpoint, fingerprint)
    state.history[-1] = {**state.history[-1], "undamped_change": 0.0, "max_change": 0.0, "held": 3}
    save_checkpoint(checkpoint, state, fingerprint)
    resumed = dn.optimize(scene, progress=False, max_steps=11, checkpoint=checkpoint, resume=True)
    assert len(resumed.history) == 11 and not resumed.converged
    assert json.loads(str(np.load(checkpoint)["history"]))[-1]["step"] == 11


def test_a_step_is_settled_only_with_a_small_full_alpha_update_nothing_held_and_no_retreat():
    from deto_newton.optimize import _settled

    small = {"max_change": 0.001, "undamped_change": 0.002, "held": 0, "retreats": 0}
    assert _settled(small, 0.004)
    assert not _settled({**small, "undamped_change": 0.005}, 0.004)  # small only because α was halved
    assert not _settled({**small, "held": 2}, 0.004)  # particles held back at narrowed limits
    assert not _settled({**small, "retreats": 1}, 0.004)  # redone: its design is still to be analysed
    assert _settled({"max_change": 0.001}, 0.004)  # a history written before these columns existed


def test_a_run_that_does_not_oscillate_ignores_the_sensitivity_average():
    """optimization.average_sensitivities acts only from the first oscillation on: a run that never
    oscillates (the 45 × 15 cantilever) gives the same designs bit for bit with it off."""
    scene = dn.load_case("cantilever", nelx=45, nely=15)
    on = dn.optimize(scene, progress=False, max_steps=12)
    off = dn.optimize(scene.with_overrides(average_sensitivities=False), progress=False, max_steps=12)
    assert not any(r["oscillating"] or r["narrowed"] or r["averaged"] for r in on.history)
    assert np.array_equal(on.chi, off.chi)
    assert [r["energy"] for r in on.history] == [r["energy"] for r in off.history]


def test_averaged_sensitivities_settle_a_weak_t_run_across_its_snaps():
    """three_support_settlement weak_t 24 × 8, every design from rest: its limits adapt from step 4
    on while designs snap differently from step to step. With the update's sensitivities averaged
    with the last update's (Huang & Xie 2007) it converges by the χ test (38 steps, U 0.0628768
    kN·mm when this was written; 57 steps, U 0.0628757, with 9ccbf10's move limits); without, the
    χ test never ends it (objective-settled at step 62, U 0.0628728; since 9ccbf10 still moving
    0.03–0.05 at step 100)."""
    scene = dn.load_case("three_support_settlement", material="weak_t", nelx=24, nely=8, warm_path=False)
    averaged = dn.optimize(scene, progress=False, max_steps=100)
    assert averaged.reason == "converged", averaged.reason
    last = averaged.history[-1]
    assert last["undamped_change"] < scene.optimization.tol and last["held"] == 0 and last["narrowed"] > 0
    assert last["averaged"] and not averaged.history[0]["averaged"]
    assert all(abs(r["volume_fraction"] - scene.optimization.f) < 1e-9 for r in averaged.history)
    assert averaged.equilibrium.stable
    plain = dn.optimize(scene.with_overrides(average_sensitivities=False), progress=False, max_steps=100)
    assert plain.reason != "converged" or len(plain.history) > len(averaged.history)
    assert averaged.equilibrium.energy > 0.999 * plain.equilibrium.energy


def test_a_limit_grows_back_only_on_the_second_update_in_a_row_that_keeps_its_direction():
    """The first update after a turn keeps the limit, the second grows it: a particle that turns
    back every third update (doubly_fixed_beam weak's grey particles) has its limit shrink by
    MOVE_SHRINK × MOVE_GROW (0.84) a half-cycle, where growing at every kept update gave
    MOVE_SHRINK × MOVE_GROW² ≈ 1.008 (no damping)."""
    from deto_newton.optimize import MOVE_GROW, MOVE_SHRINK, _adapted_move_scale, _direction_kept

    chi = np.full(3, 0.5)
    last = np.array([0.1, 0.1, -0.1])
    state = OptimizationState(step=3, chi=chi, displacements=None, history=[], analysed_chi=chi - last,
                              move_scale=np.full(3, 0.5), kept=np.array([-1.0, 1.0, 0.0]))
    trial = np.array([0.05, 0.05, -0.05])  # every particle keeps its direction
    assert np.allclose(_adapted_move_scale(state, trial), [0.5, 0.5 * MOVE_GROW, 0.5])

    def followed(remember_turns: bool) -> float:
        """The limit of a particle cycling with half-period 3 (+ + + − − − ...) after six cycles."""
        design, previous, scale, kept = 0.5, 0.49, None, None
        for sign in np.tile([1.0, 1.0, 1.0, -1.0, -1.0, -1.0], 6):
            step = OptimizationState(step=1, chi=np.array([design]), displacements=None, history=[],
                                     analysed_chi=np.array([previous]), move_scale=scale,
                                     kept=kept if remember_turns else None)
            scale = _adapted_move_scale(step, np.array([0.01 * sign]))
            kept = _direction_kept(np.array([0.01 * sign]), step)
            previous, design = design, design + 0.01 * sign
        return float(scale[0])

    assert followed(True) == pytest.approx((MOVE_SHRINK * MOVE_GROW) ** 11, rel=1e-12)  # 11 turns, damped
    assert followed(False) > 0.95  # growing at every kept update: ×1.008 a half-cycle, back at the full limit
