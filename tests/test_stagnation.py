"""A run whose move limits adapted and whose objective has stopped improving has stagnated: its
move limit halves (history column ``move_cap``), and once it is below ``optimization.tol`` the
run stops, "stagnated" (issue 12, item 4: designs on a snap boundary wander for ever)."""
from types import SimpleNamespace

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.optimize import _move_cap, _stagnated, _stop_reason


def _rows(objectives, cap=0.1, **columns) -> list[dict]:
    """History rows of a run with adapted limits moving at its cap (two particles held)."""
    return [{"step": i + 1, "objective": u, "max_change": cap, "undamped_change": cap, "held": 2, "retreats": 0,
             "snaps": 0, "narrowed": 30, "move_cap": cap, **columns} for i, u in enumerate(objectives)]


def test_a_run_whose_best_objective_stopped_rising_has_stagnated():
    window, rtol = 10, 1e-3
    objectives = 0.9 + 0.1 * np.random.default_rng(1).uniform(-1, 1, 2 * window)  # a band without a trend
    objectives[3] = 1.05  # the best of the earlier window
    wander = _rows(objectives)
    assert _stagnated(wander, window, rtol, maximise=True)
    climbing = _rows(np.linspace(0.5, 0.9, 2 * window))
    assert not _stagnated(climbing, window, rtol, maximise=True)
    assert _stagnated(climbing, window, rtol, maximise=False)  # under forces lower is better: it got worse
    assert not _stagnated(wander[1:], window, rtol, maximise=True)  # fewer than two windows
    assert not _stagnated(_rows(objectives, narrowed=0), window, rtol, maximise=True)  # limits never adapted
    halved = wander[:window + 1] + _rows(objectives[window + 1:], cap=0.05)
    assert not _stagnated(halved, window, rtol, maximise=True)  # not a whole window at the present cap
    redone = wander[:-1] + [{**wander[-1], "retreats": 1}]
    assert not _stagnated(redone, window, rtol, maximise=True)  # a design still to be analysed


def test_the_cap_halves_on_stagnation_and_the_run_stops_below_tol():
    opt = SimpleNamespace(move=0.1, tol=0.004, objective_tol=1e-3, stagnation_window=10)
    flat = _rows([1.0] * 20)
    assert _move_cap([], opt, True) == 0.1
    assert _move_cap(flat, opt, True) == 0.05
    assert _move_cap(flat, SimpleNamespace(**{**vars(opt), "stagnation_window": 0}), True) == 0.1  # off
    assert _move_cap(_rows(np.linspace(0.5, 0.9, 20)), opt, True) == 0.1
    wander = _rows(1.0 + 0.05 * np.sin(np.arange(20)))  # outside objective_tol's band
    assert _stop_reason(wander, opt) is None  # still moving at its cap, two particles held
    below = _rows(1.0 + 0.05 * np.sin(np.arange(20)), cap=0.1 / 32)
    assert _stop_reason(below, opt) == "stagnated"
    assert _stop_reason(below[:-1] + [{**below[-1], "retreats": 1}], opt) is None


def test_a_wandering_run_halves_its_move_limit_and_stops_stagnated():
    """doubly_fixed_beam weak_t 20 × 7: its designs reach a snap boundary and wander; without the
    rule (stagnation_window = 0) it moves at up to the full limit to max_steps 200 (U_tot 0.364–0.427
    kN·mm over its last 30 steps). With it the limit halves five times and the run stops,
    stagnated, after about 90 steps (benchmarks/README.md has the commands for both runs). Warm-started
    steps, as measured (the case file loads every design from rest since e8b3d21)."""
    scene = dn.load_case("doubly_fixed_beam", material="weak_t", nelx=20, nely=7, warm_path=True)
    opt = scene.optimization
    result = dn.optimize(scene, progress=False, max_steps=150)
    assert result.converged and result.reason == "stagnated", result.reason
    caps = [r["move_cap"] for r in result.history]
    halvings = [i for i in range(1, len(caps)) if caps[i] != caps[i - 1]]
    assert [caps[i] for i in halvings] == [opt.move / 2**k for k in range(1, len(halvings) + 1)]
    assert caps[-1] < opt.tol <= caps[-1] * 2
    first = halvings[0]
    assert max(r["max_change"] for r in result.history[first - 10:first]) > 0.5 * opt.move  # wandering at the limit
    assert all(a - b >= opt.stagnation_window for a, b in zip(halvings[1:], halvings))
    assert result.history[-1]["max_change"] < opt.tol
    assert all(abs(r["volume_fraction"] - opt.f) < 1e-9 for r in result.history)
    assert result.equilibrium.converged and result.equilibrium.stable is True


def test_a_bad_stagnation_window_is_named():
    with pytest.raises(ValueError, match=r"stagnation_window = -1 .* must be an integer >= 0"):
        dn.load_case("cantilever", stagnation_window=-1)
