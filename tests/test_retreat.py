"""An OC update whose design has no equilibrium is redone with half the move limit (optimize._retreat)."""
import importlib
from dataclasses import replace

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.filtering import SensitivityFilter
from deto_newton.oc import oc_update
from deto_newton.scene import equilibrium_problem
from deto_newton.sensitivity import sensitivities

optimize_module = importlib.import_module("deto_newton.optimize")  # the package exports the function too


def _scene(adapt_move=False):
    """The 24 × 9 cantilever; with fixed move limits unless ``adapt_move`` (the hand-made updates
    below then take one move limit for every particle)."""
    return dn.load_case("cantilever", nelx=24, nely=9, adapt_move=adapt_move)


def _filtered_sensitivities(scene, report):
    """ŝ of the design an OC step analysed (``report``: what ``callback`` received), as the loop makes them."""
    o, lattice = scene.optimization, scene.lattice
    problem = equilibrium_problem(scene, report.chi)
    s = sensitivities(report.chi, lattice.bonds, problem.potential.energy(report.equilibrium.elongations), o.p)
    return SensitivityFilter.from_lattice(lattice, o.r_min, o.beta)(report.chi, s) if o.filter else s


def _step_2_oscillates(monkeypatch):
    """Step 2's update is taken for an oscillation (_reverses true on it), whatever it is."""
    real_reverses = optimize_module._reverses
    monkeypatch.setattr(optimize_module, "_reverses",
                        lambda change, state, move: state.step == 1 or real_reverses(change, state, move))


def _failing_designs(monkeypatch, fail_calls):
    """analyze_problem fails (as Newton and its fallback giving up) on the calls numbered in ``fail_calls``."""
    real = optimize_module.analyze_problem
    calls = {"n": 0}

    def analyze_problem(problem, *args, **kwargs):
        calls["n"] += 1
        result = real(problem, *args, **kwargs)
        if calls["n"] in fail_calls:
            return replace(result, converged=False, reason="max-iterations (fallback failed)")
        return result

    monkeypatch.setattr(optimize_module, "analyze_problem", analyze_problem)
    return calls


def test_a_failed_design_is_replaced_by_a_half_move_update_and_the_run_goes_on(monkeypatch, tmp_path):
    scene = _scene()
    opt_settings = scene.optimization
    steps = []
    _failing_designs(monkeypatch, {3})  # the design made by step 2's update
    opt = dn.optimize(scene, progress=False, max_steps=5, checkpoint=tmp_path / "checkpoint.npz",
                      callback=lambda report: steps.append((report.chi.copy(), report)))
    assert opt.reason == "max-steps" and len(opt.history) == 5
    moves = [row["move"] for row in opt.history]
    retreats = [row["retreats"] for row in opt.history]
    assert moves == [opt_settings.move, opt_settings.move / 2, opt_settings.move, opt_settings.move,
                     opt_settings.move]
    assert retreats == [0, 1, 0, 0, 0]
    # step 3 analysed the retreated design: the update of step 2's design with half the move
    chi_2, chi_3 = steps[1][0], steps[2][0]
    largest_change = np.max(np.abs(chi_3 - chi_2))
    assert largest_change <= opt_settings.move / 2 + 1e-12
    assert opt.history[1]["max_change"] == pytest.approx(largest_change, rel=1e-12)
    n = scene.lattice.n_particles
    for chi, _ in steps:  # the volume constraint holds for the retreated design too
        assert abs(chi.sum() - opt_settings.f * n) < 1e-9 * n


def test_the_retreat_is_the_oc_update_with_half_the_move(monkeypatch):
    scene = _scene()
    _failing_designs(monkeypatch, {3})
    seen = []
    opt = dn.optimize(scene, progress=False, max_steps=3, callback=lambda report: seen.append(report))
    # redo step 2's update by hand from its analysed design and sensitivities
    o, lattice = scene.optimization, scene.lattice
    chi_2, s_hat = seen[1].chi, _filtered_sensitivities(scene, seen[1])
    expected, _ = oc_update(chi_2, s_hat, o.f * lattice.n_particles, alpha=o.alpha, move=o.move / 2,
                            chi_min=o.chi_min)
    np.testing.assert_array_equal(seen[2].chi, expected)
    assert opt.history[1]["retreats"] == 1


def test_a_retreat_halves_every_particle_s_adapted_limit(monkeypatch):
    """With adapt_move the retreat redoes step 2's update with half of each particle's own limit
    (step 2's update made to oscillate, so that its limits adapt, and its α halved with it)."""
    scene = _scene(adapt_move=True)
    _failing_designs(monkeypatch, {3})
    _step_2_oscillates(monkeypatch)
    scales = []
    real_scale = optimize_module._adapted_move_scale
    monkeypatch.setattr(optimize_module, "_adapted_move_scale",
                        lambda state, change: scales.append(real_scale(state, change)) or scales[-1])
    seen = []
    opt = dn.optimize(scene, progress=False, max_steps=3, callback=lambda report: seen.append(report))
    o, lattice = scene.optimization, scene.lattice
    scale_2 = scales[0]  # step 2's limits, the first: step 1 has no last change to turn back against
    assert np.any(scale_2 < 1.0) and opt.history[1]["alpha"] == o.alpha / 2
    chi_2, s_hat = seen[1].chi, _filtered_sensitivities(scene, seen[1])
    expected, _ = oc_update(chi_2, s_hat, o.f * lattice.n_particles, alpha=o.alpha / 2, move=0.5 * o.move * scale_2,
                            chi_min=o.chi_min)
    np.testing.assert_array_equal(seen[2].chi, expected)
    assert opt.history[1]["retreats"] == 1
    assert opt.history[1]["min_move"] == pytest.approx(0.5 * o.move * scale_2.min(), rel=1e-15)


def test_a_damped_update_is_redone_with_its_own_damping(monkeypatch):
    """Step 2's update was damped (α halved: the design oscillated); its retreat keeps that α and
    records the full-α update's change at the halved move limit as ``undamped_change``."""
    scene = _scene()
    _failing_designs(monkeypatch, {3})
    _step_2_oscillates(monkeypatch)
    seen = []
    opt = dn.optimize(scene, progress=False, max_steps=3, callback=lambda report: seen.append(report))
    o, n = scene.optimization, scene.lattice.n_particles
    step_2 = opt.history[1]
    assert step_2["alpha"] == o.alpha / 2 and step_2["retreats"] == 1 and step_2["move"] == o.move / 2
    chi_2, chi_3 = seen[1].chi, seen[2].chi
    s_hat = _filtered_sensitivities(scene, seen[1])
    damped, _ = oc_update(chi_2, s_hat, o.f * n, alpha=o.alpha / 2, move=o.move / 2, chi_min=o.chi_min)
    undamped, _ = oc_update(chi_2, s_hat, o.f * n, alpha=o.alpha, move=o.move / 2, chi_min=o.chi_min)
    np.testing.assert_array_equal(chi_3, damped)
    assert step_2["undamped_change"] == pytest.approx(np.max(np.abs(undamped - chi_2)), rel=1e-12)
    assert step_2["max_change"] == pytest.approx(np.max(np.abs(damped - chi_2)), rel=1e-12)
    assert abs(chi_3.sum() - o.f * n) < 1e-9 * n


def test_after_max_retreats_the_run_ends_in_equilibrium_failed(monkeypatch):
    scene = _scene()
    _failing_designs(monkeypatch, set(range(3, 3 + optimize_module.MAX_RETREATS + 1)))
    opt = dn.optimize(scene, progress=False, max_steps=5)
    assert opt.reason == "equilibrium-failed" and len(opt.history) == 2
    assert opt.history[-1]["retreats"] == optimize_module.MAX_RETREATS
    assert opt.history[-1]["move"] == scene.optimization.move / 2**optimize_module.MAX_RETREATS


def test_a_run_resumed_after_a_retreat_matches_an_uninterrupted_one(monkeypatch, tmp_path):
    scene = _scene()
    calls = _failing_designs(monkeypatch, {3})
    whole = dn.optimize(scene, progress=False, max_steps=4, checkpoint=tmp_path / "whole.npz")
    calls["n"] = 0
    part = dn.optimize(scene, progress=False, max_steps=2, checkpoint=tmp_path / "part.npz")
    calls["n"] = 2  # the resumed run's first analysis is the third, the one that fails
    resumed = dn.optimize(scene, progress=False, max_steps=4, checkpoint=tmp_path / "part.npz", resume=True)
    timing = {"seconds", "solver_seconds"}
    strip = lambda rows: [{k: v for k, v in r.items() if k not in timing} for r in rows]  # noqa: E731
    assert len(part.history) == 2
    assert strip(resumed.history) == strip(whole.history)
    np.testing.assert_array_equal(resumed.chi, whole.chi)


def test_a_retreat_is_announced_in_the_progress_lines(monkeypatch, capsys):
    _failing_designs(monkeypatch, {3})
    dn.optimize(_scene(), progress=True, max_steps=3)
    lines = capsys.readouterr().err.splitlines()
    note = "step 2: the updated design has no equilibrium (max-iterations (fallback failed)); update redone with move 0.05"
    assert note in lines and lines.index(note) == 2  # after steps 1 and 2, before step 3
