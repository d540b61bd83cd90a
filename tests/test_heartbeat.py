"""A long analysis reports while it runs (issue 13): a line every HEARTBEAT_SECONDS of wall time
from the solver's callback, which never changes the result."""
import numpy as np

import deto_newton as dn
from deto_newton import heartbeat
from deto_newton.cli import main
from deto_newton.heartbeat import Heartbeat
from solvers.dynamics import Progress
from solvers.newton.events import IterationRecord


def newton_record(load_factor: float, relative_residual: float) -> IterationRecord:
    return IterationRecord(increment=1, iteration=1, load_factor=load_factor, relative_residual=relative_residual,
                           residual_norm=0.0, step_norm=0.0, line_search=1.0, tangent="true", projection=0.0,
                           energy=0.0, backtracks=0, ms_assembly=0.0, ms_factorisation=0.0, ms_solve=0.0)


def test_a_line_each_time_the_interval_has_passed_and_the_solve_is_never_stopped():
    times = iter([0.0, 5.0, 16.0, 20.0, 32.0, 33.0])  # the first is the start
    lines = []
    beat = Heartbeat(lines.append, "step 7", every_s=15.0, clock=lambda: next(times))
    stops = [beat(newton_record(0.025 * k, 10.0 ** -k)) for k in range(1, 6)]
    assert stops == [False] * 5
    assert lines == ["step 7: 16 s in, λ 0.0500, Newton iteration 2, relative residual 1.0e-02",
                     "step 7: 32 s in, λ 0.1000, Newton iteration 4, relative residual 1.0e-04"]


def test_damped_dynamics_progress_is_described_by_its_own_fields():
    times = iter([0.0, 20.0])
    lines = []
    beat = Heartbeat(lines.append, "analysis", every_s=15.0, clock=lambda: next(times))
    beat(Progress(solver="fire", step=3000, time_us=60.0, load_factor=0.3, energy=np.nan, max_force=2.5e-3,
                  dt_us=0.02, relative_energy_change=np.nan))
    assert lines == ["analysis: 20 s in, λ 0.3000, fire step 3000, max |F| 2.50e-03 kN"]


def test_an_optimisation_reports_inside_its_analyses_and_ends_as_without(monkeypatch, capsys):
    """With the interval at 0 every Newton iteration writes a line: each OC step's analysis and the
    final design's path from rest report their load factor; the history is the same as without."""
    scene = dn.load_case("three_support_top", material="weak", nelx=20, nely=7)
    quiet = dn.optimize(scene, progress=False, max_steps=2)
    capsys.readouterr()
    monkeypatch.setattr(heartbeat, "HEARTBEAT_SECONDS", 0.0)
    loud = dn.optimize(scene, progress=True, max_steps=2)
    err = capsys.readouterr().err
    assert "step 1: " in err and "step 2: " in err and "the final design, from rest: " in err
    assert "λ 1.0000, Newton iteration" in err
    assert [r["objective"] for r in loud.history] == [r["objective"] for r in quiet.history]
    assert np.array_equal(loud.chi, quiet.chi) and loud.equilibrium.energy == quiet.equilibrium.energy


def test_cli_analyze_reports_on_stderr_only(monkeypatch, capsys):
    monkeypatch.setattr(heartbeat, "HEARTBEAT_SECONDS", 0.0)
    assert main(["analyze", "three_support_top", "--material", "weak", "--set", "lattice.nelx=20",
                 "--set", "lattice.nely=7"]) == 0
    out, err = capsys.readouterr()
    assert "deto: analysis: " in err and "Newton iteration" in err
    assert "Newton iteration" not in out
