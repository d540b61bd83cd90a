"""A run whose move limits adapted (it oscillated) has also converged when U_tot stays within
``optimization.objective_tol`` over OBJECTIVE_WINDOW steps: a flat valley, where particles keep
moving without changing the objective (issue 12, item 4; doubly_fixed_beam weak_c)."""
import json
from types import SimpleNamespace

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.checkpoint import load_checkpoint
from deto_newton.cli import main
from deto_newton.optimize import OBJECTIVE_WINDOW, _fingerprint, _objective_settled, _stop_reason


def _flat(objectives, **columns) -> list[dict]:
    """History rows of a run with adapted limits, still moving (change 0.05, two particles held)."""
    return [{"step": i + 1, "objective": u, "max_change": 0.05, "undamped_change": 0.05, "held": 2, "retreats": 0,
             "snaps": 0, "narrowed": 30, **columns} for i, u in enumerate(objectives)]


def test_an_adapted_run_whose_objective_stays_in_its_band_has_settled():
    rtol = 1e-3
    flat = _flat(2.92 * (1 + 0.4 * rtol * np.sin(np.arange(OBJECTIVE_WINDOW))))
    assert _objective_settled(flat, rtol)
    assert not _objective_settled(flat[1:], rtol)  # fewer than OBJECTIVE_WINDOW steps
    assert not _objective_settled(flat, 0.0)  # objective_tol = 0: off
    assert not _objective_settled(_flat([2.92] * (OBJECTIVE_WINDOW - 1) + [2.93]), rtol)  # outside the band
    assert not _objective_settled(_flat([2.92] * OBJECTIVE_WINDOW, narrowed=0), rtol)  # limits never adapted: χ test only
    assert not _objective_settled(flat[:-1] + [{**flat[-1], "retreats": 1}], rtol)  # a design still to be analysed
    assert not _objective_settled(flat[:-1] + [{**flat[-1], "snaps": 1}], rtol)  # another branch in the window


def test_the_stop_reason_names_the_rule_that_ended_the_run():
    opt = SimpleNamespace(tol=0.004, objective_tol=1e-3)
    flat = _flat([2.92] * OBJECTIVE_WINDOW)
    assert _stop_reason(flat, opt) == "objective-settled"
    assert _stop_reason(flat[:-1] + [{**flat[-1], "undamped_change": 0.001, "held": 0}], opt) == "converged"
    assert _stop_reason(_flat([2.92] * (OBJECTIVE_WINDOW - 1) + [2.95]), opt) is None
    assert _stop_reason(flat, SimpleNamespace(tol=0.004, objective_tol=0.0)) is None


@pytest.fixture(scope="module")
def beam_weak_c():
    """doubly_fixed_beam weak_c 30 × 11: its limits adapt from step 39 on and U_tot creeps up by
    less than 0.03 % a step; the χ test alone ended it at step 147 (commit 8965a65), the objective
    rule at step 65 (U 1.4309 kN·mm, against 1.43365 at step 147). Warm-started steps, as measured
    (the case file loads every design from rest since e8b3d21)."""
    scene = dn.load_case("doubly_fixed_beam", material="weak_c", nelx=30, nely=11, warm_path=True)
    return scene, dn.optimize(scene, progress=False, max_steps=150)


def test_a_flat_valley_ends_by_the_objective_rule(beam_weak_c):
    scene, opt = beam_weak_c
    opt_settings = scene.optimization
    assert opt.converged and opt.reason == "objective-settled", opt.reason
    window = [r["objective"] for r in opt.history[-OBJECTIVE_WINDOW:]]
    assert max(window) - min(window) <= opt_settings.objective_tol * np.mean(window)
    last = opt.history[-1]
    assert last["undamped_change"] >= opt_settings.tol or last["held"]  # the χ test alone would go on
    assert all(abs(r["volume_fraction"] - opt_settings.f) < 1e-9 for r in opt.history)
    assert opt.equilibrium.stable
    # the plain χ test, run on, does not find a better design than the objective rule stopped at
    longer = dn.optimize(scene.with_overrides(**{"optimization.objective_tol": 0.0}), progress=False, max_steps=150)
    assert len(longer.history) > len(opt.history)
    assert opt.equilibrium.energy > 0.99 * longer.equilibrium.energy


def test_a_resumed_run_that_had_settled_in_its_objective_stays_settled(beam_weak_c, tmp_path):
    scene, opt = beam_weak_c
    checkpoint = tmp_path / "checkpoint.npz"
    steps = len(opt.history)
    dn.optimize(scene, progress=False, max_steps=steps - 1, checkpoint=checkpoint)
    resumed = dn.optimize(scene, progress=False, checkpoint=checkpoint, resume=True)
    assert resumed.reason == "objective-settled" and len(resumed.history) == steps
    assert np.array_equal(resumed.chi, opt.chi)
    again = dn.optimize(scene, progress=False, checkpoint=checkpoint, resume=True)  # nothing left to do
    assert again.reason == "objective-settled" and len(again.history) == steps
    assert load_checkpoint(checkpoint, _fingerprint(scene, "newton", {})).step == steps


def test_the_command_line_says_which_rule_ended_the_run(tmp_path, capsys):
    """The 30 × 11 cantilever (lin) oscillates from step 37 on and ends by the objective rule."""
    out = tmp_path / "run"
    assert main(["run", "cantilever", "--set", "lattice.nelx=30", "--set", "lattice.nely=11", "--out", str(out),
                 "--quiet"]) == 0
    assert "deto: converged (objective-settled) after" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True and summary["reason"] == "objective-settled"
