"""A run folder reports one and the same equilibrium everywhere, and says which one it is."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from deto_newton.cli import _gap_text, main
from deto_newton.run_output import last_step_gap
from deto_newton.output import read_design_npz, read_history_csv


def _run(tmp_path, capsys, material: str, nelx: int, nely: int, steps: int, *sets: str,
         case: str = "three_support_top"):
    """``deto run CASE`` on a small lattice: (run folder, the CLI's result line)."""
    out = tmp_path / "run"
    options = [f"{k}={v}" for k, v in (("lattice.nelx", nelx), ("lattice.nely", nely))] + list(sets)
    status = main(["run", case, "--material", material, *[a for o in options for a in ("--set", o)],
                   "--max-steps", str(steps), "--out", str(out), "--quiet"])
    assert status == 0
    return out, capsys.readouterr().out.strip().splitlines()[-2]


def test_summary_curve_and_design_report_the_same_certified_path_state(tmp_path, capsys):
    out, last_line = _run(tmp_path, capsys, "weak", 30, 12, 3)
    assert "path, certified stable" in last_line and "NOT at the full load" not in last_line
    summary = json.loads((out / "summary.json").read_text())
    final = summary["final"]
    assert summary["protocol"] == "path" and final["equilibrium_protocol"] == "path"
    assert summary["fallback_steps"] == [] and "FIRE fallback" not in last_line and summary["retried_steps"] == []
    assert summary["steps_warm_path"] is True and "OC steps warm-started" in last_line
    assert summary["steps_last_level_only"] == 2 and "(2 of 3 by their last level alone)" in last_line
    assert final["stable"] is True and final["certificate"]["negative_eigenvalues"] == 0
    assert final["load_factor"] == 1.0
    # the force–displacement curve is the reported state's own quasi-static path: it ends there
    assert final["curve_end_energy_kN_mm"] == final["energy_kN_mm"]
    assert final["curve_end_reaction_kN"] == final["reaction_kN"]
    design = read_design_npz(out / "design.npz")
    assert np.isclose(design["path_reaction_kN"][-1], final["reaction_kN"], rtol=1e-12)
    history = read_history_csv(out / "history.csv")
    assert [row["protocol"] for row in history] == ["path"] * 3
    assert all(row["stable"] in (True, "True") and float(row["load_factor"]) == 1.0 for row in history)
    assert final["residual_criterion"] == "relative-residual" and final["relative_residual"] <= 1e-10
    assert [int(row["accepted"]) for row in history] == [0] * 3 and "accepted at" not in last_line
    # the state the last step's sensitivities came from, against the reported one
    gap = summary["last_step"]
    assert gap["energy_kN_mm"] == float(history[-1]["energy"])
    assert gap["relative_to_final"] == pytest.approx((gap["energy_kN_mm"] - final["energy_kN_mm"]) / final["energy_kN_mm"])
    assert ("the last OC step's state had U_tot" in last_line) == (abs(gap["relative_to_final"]) > 0.01)


def test_a_last_step_far_from_the_final_state_is_named_in_the_last_line():
    """three_support_settlement weak_c with warm_final_iterations 400 settled at a last warm U_tot
    of 1.507 kN·mm on a design whose own path gives 0.234 (benchmarks/README.md)."""
    def result(last, final):
        return SimpleNamespace(history=[{"energy": 0.1}, {"energy": last}], equilibrium=SimpleNamespace(energy=final))

    assert _gap_text(result(1.50714, 0.234172)) == ("; the last OC step's state had U_tot 1.507140e+00 kN·mm, "
                                                    "+543.6% against the final design's (summary.json: last_step)")
    assert _gap_text(result(1.3722476740779188, 1.3722480604798508)) == ""  # the main job: 3e-7
    assert last_step_gap(result(0.99, 1.0))["relative_to_final"] == pytest.approx(-0.01)
    assert last_step_gap(SimpleNamespace(history=[], equilibrium=None)) is None


def test_a_step_the_fire_fallback_finished_is_named_in_the_last_line_and_summary(tmp_path, capsys):
    """A level budget of one Newton iteration makes every path give up; FIRE finishes each step."""
    out, last_line = _run(tmp_path, capsys, "weak", 20, 8, 2, "solver.newton.level_iterations=1")
    assert "2 of 2 steps finished by the FIRE fallback, not on the path (step 1, 2: history.csv)" in last_line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fallback_steps"] == [1, 2] and summary["retried_steps"] == []  # the retry gave up too
    history = read_history_csv(out / "history.csv")
    assert [row["protocol"] for row in history] == ["path + fire fallback"] * 2


def test_a_run_with_every_design_from_rest_does_not_say_its_steps_were_warm(tmp_path, capsys):
    out, last_line = _run(tmp_path, capsys, "lin", 20, 8, 2, "optimization.warm_path=false")
    assert "warm-started" not in last_line and "path, certified stable" in last_line
    assert json.loads((out / "summary.json").read_text())["steps_warm_path"] is False


def test_a_state_short_of_the_load_or_unconverged_says_so_in_its_description():
    """A damped run stopped by its step cap after its ramp is not converged, but at the full load; one
    stopped halfway up the ramp is short of the load; an unchecked state says it was not checked, while a
    linear solve is certified by its own successful Cholesky factorisation even with certify=False."""
    from deto_newton.analysis import analyze, describe_equilibrium
    from deto_newton.scene import load_case

    scene = load_case("cantilever", nelx=12, nely=4)
    ramped = analyze(scene, None, solver="fire")
    capped = analyze(scene, None, solver="fire", max_steps=ramped.stats["ramp_steps"] + 20)
    assert capped.reason == "max-steps" and capped.stats["load_factor"] == 1.0
    text = describe_equilibrium(capped)
    assert "not converged (max-steps)" in text and "NOT at the full load" not in text
    short = analyze(scene, None, solver="fire", max_steps=ramped.stats["ramp_steps"] // 2, certify=False)
    assert describe_equilibrium(short) == (f"ramp, stability not checked, 0 snap(s); NOT at the full load: "
                                           f"load factor {short.stats['load_factor']:.4g} (max-steps)")
    full = analyze(scene, None, solver="newton", certify=False)  # lin, small strain: one LLᵀ proves it
    assert describe_equilibrium(full).startswith("linear, certified stable, 0 snap(s)")


def test_a_state_accepted_at_the_acceptable_residual_says_so_everywhere(tmp_path, capsys):
    """A tolerance below round-off (rtol 1e-20, no absolute floor) is never met: each solve ends at
    Newton's acceptable residual, and the run says so in history.csv, summary.json and its last line."""
    out, last_line = _run(tmp_path, capsys, "weak", 16, 6, 2, "solver.newton.rtol=1e-20",
                          "solver.newton.atol=1e-30")
    final = json.loads((out / "summary.json").read_text())["final"]
    assert final["equilibrium_reason"] == "converged" and final["residual_criterion"] == "acceptable-residual"
    assert final["relative_residual"] <= 1e-9 and "accepted at relative residual" in last_line
    assert all(int(row["accepted"]) >= 1 for row in read_history_csv(out / "history.csv"))


def test_a_linear_run_does_not_say_its_steps_were_warm(tmp_path, capsys):
    """The cantilever's lin steps are one linear solve each: no path, nothing warm-started."""
    out, last_line = _run(tmp_path, capsys, "lin", 20, 7, 2, case="cantilever")
    assert "warm-started" not in last_line and "linear" in last_line
    assert json.loads((out / "summary.json").read_text())["steps_warm_path"] is False
    assert [row["protocol"] for row in read_history_csv(out / "history.csv")] == ["linear"] * 2


@pytest.mark.parametrize("case", ["three_support_settlement", "doubly_fixed_beam"])
def test_the_settlement_and_beam_cases_load_every_design_from_rest(tmp_path, capsys, case):
    """Their case files set warm_path = false: every OC step solves its design's whole path from rest
    (warm, a step's last level alone would be its one level; README, "The optimiser's warm path")."""
    out, last_line = _run(tmp_path, capsys, "weak_c", 20, 8, 2, case=case)
    assert "warm-started" not in last_line and "path, certified stable" in last_line
    assert json.loads((out / "summary.json").read_text())["steps_warm_path"] is False
    levels = [int(row["levels"]) for row in read_history_csv(out / "history.csv")]
    assert len(levels) == 2 and min(levels) > 1
