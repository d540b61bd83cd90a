"""An OC update whose design's U_tot falls by more than ``optimization.max_drop`` below the last
step's (the structure snapped into a softer state) is redone with half the move, like a design
without equilibrium (optimize._retreat), at most MAX_RETREATS times in a row; then it is kept."""
import importlib
from dataclasses import replace

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.optimize import OBJECTIVE_WINDOW, _objective_fall, _objective_settled

optimize_module = importlib.import_module("deto_newton.optimize")  # the package exports the function too


def test_a_fall_is_measured_against_the_last_step_and_only_beyond_max_drop():
    history = [{"objective": 2.0}]
    assert _objective_fall(history, 1.9, 0.01) == pytest.approx(0.05)
    assert _objective_fall(history, 1.99, 0.01) is None  # 0.5 %: OC's own noise, kept
    assert _objective_fall(history, 2.5, 0.01) is None  # a rise
    assert _objective_fall(history, 1.0, 0.0) is None  # max_drop = 0: off
    assert _objective_fall([], 1.0, 0.01) is None  # the first design has nothing to fall from


def _softened_designs(monkeypatch, calls_to_soften, factor=0.5):
    """analyze_problem returns the bond energies × ``factor`` (a design that snapped into a softer
    state) on the calls numbered in ``calls_to_soften``."""
    real = optimize_module.analyze_problem
    calls = {"n": 0}

    def analyze_problem(problem, *args, **kwargs):
        calls["n"] += 1
        result = real(problem, *args, **kwargs)
        if calls["n"] in calls_to_soften:
            return replace(result, bond_energies=factor * result.bond_energies)
        return result

    monkeypatch.setattr(optimize_module, "analyze_problem", analyze_problem)


def _scene():
    return dn.load_case("cantilever", nelx=24, nely=9, adapt_move=False)


def test_an_update_whose_design_falls_is_redone_with_half_the_move(monkeypatch):
    scene = _scene()
    o = scene.optimization
    _softened_designs(monkeypatch, {3})  # the design made by step 2's update
    seen = []
    opt = dn.optimize(scene, progress=False, max_steps=4, callback=lambda report: seen.append(report.chi.copy()))
    assert [r["retreats"] for r in opt.history] == [0, 1, 0, 0]
    assert [r["drops"] for r in opt.history] == [0, 1, 0, 0]
    assert [r["move"] for r in opt.history] == [o.move, o.move / 2, o.move, o.move]
    assert np.max(np.abs(seen[2] - seen[1])) <= o.move / 2 + 1e-12  # step 3 analysed the half-move update
    plain = dn.optimize(scene, progress=False, max_steps=2)  # the same run without the fall, to step 2
    assert opt.history[0]["energy"] == plain.history[0]["energy"]
    n = scene.lattice.n_particles
    assert all(abs(chi.sum() - o.f * n) < 1e-9 * n for chi in seen)


def test_a_design_that_still_falls_after_max_retreats_is_kept(monkeypatch):
    scene = _scene()
    retreats = optimize_module.MAX_RETREATS
    _softened_designs(monkeypatch, set(range(3, 3 + retreats + 1)))
    opt = dn.optimize(scene, progress=False, max_steps=4)
    assert opt.reason == "max-steps" and len(opt.history) == 4  # not an equilibrium failure: the run goes on
    assert opt.history[1]["retreats"] == opt.history[1]["drops"] == retreats
    assert opt.history[2]["objective"] < 0.9 * opt.history[1]["objective"]  # the softened design, kept


def test_max_drop_zero_keeps_every_design(monkeypatch):
    scene = _scene().with_overrides(max_drop=0.0)
    _softened_designs(monkeypatch, {3})
    opt = dn.optimize(scene, progress=False, max_steps=3)
    assert [r["retreats"] for r in opt.history] == [0, 0, 0]


def test_a_fall_redone_does_not_break_the_objective_band_but_a_failed_equilibrium_does():
    rows = [{"step": i + 1, "objective": 2.92, "max_change": 0.05, "undamped_change": 0.05, "held": 2,
             "retreats": 0, "drops": 0, "snaps": 0, "narrowed": 30} for i in range(OBJECTIVE_WINDOW)]
    assert _objective_settled(rows[:-1] + [{**rows[-1], "retreats": 1, "drops": 1}], 1e-3)
    assert not _objective_settled(rows[:-1] + [{**rows[-1], "retreats": 2, "drops": 1}], 1e-3)


@pytest.fixture(scope="module")
def small_top_weak():
    """three_support_top weak 30 × 10: OC steps 2–4 solve the path's last level alone, from the
    previous design's state (history column ``levels`` = 1)."""
    return dn.load_case("three_support_top", material="weak", nelx=30, nely=10)


def test_after_a_warm_step_the_fall_is_checked_against_the_last_design_s_own_path(monkeypatch, small_top_weak):
    """Step 3's design falls; step 2 was warm-started, so its design is loaded from rest (call 4):
    its own path gives what step 2 recorded, so the fall is the new design's and the update is redone."""
    plain = dn.optimize(small_top_weak, progress=False, max_steps=3)
    assert plain.history[1]["levels"] == 1
    _softened_designs(monkeypatch, {3}, factor=0.2)  # U_tot grows ×2.4 a step here
    opt = dn.optimize(small_top_weak, progress=False, max_steps=3)
    assert opt.history[1]["retreats"] == opt.history[1]["drops"] == 1
    assert opt.history[2]["previous_own_objective"] is None


def test_a_fall_back_onto_the_own_path_keeps_the_design(monkeypatch, small_top_weak):
    """As above, but step 2's design from rest (call 4) is softer too: step 2's state was not its own
    path's, the fall is the step back onto it, and step 3's design is kept."""
    plain = dn.optimize(small_top_weak, progress=False, max_steps=3)
    _softened_designs(monkeypatch, {3, 4}, factor=0.2)
    opt = dn.optimize(small_top_weak, progress=False, max_steps=3)
    assert [r["retreats"] for r in opt.history] == [0, 0, 0]
    assert opt.history[2]["previous_own_objective"] == pytest.approx(0.2 * plain.history[1]["objective"], rel=1e-9)
    assert opt.history[2]["objective"] == pytest.approx(0.2 * plain.history[2]["objective"], rel=1e-9)
