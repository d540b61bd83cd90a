"""`deto study`: the quick plans on a tiny lattice, and the facts their summaries state (no timings)."""
import io
import math

import pytest

import deto_newton as dn
from deto_newton.cli import main
from deto_newton.output import read_history_csv, write_design_npz
from deto_newton.study.effects import effects_of, structural_facts
from deto_newton.study.fronts import pareto_front, reaches_before, time_to_reach

TINY = ["--set", "nelx=24", "--set", "nely=8", "--set", "imposed.1.value=-0.05"]


@pytest.fixture(scope="module")
def accuracy(tmp_path_factory):
    out = tmp_path_factory.mktemp("accuracy")
    assert main(["study", "accuracy", "three_support_top", "--quick", *TINY, "--out", str(out)]) == 0
    return read_history_csv(out / "runs.csv"), (out / "summary.md").read_text(encoding="utf-8"), out


@pytest.fixture(scope="module")
def effects(tmp_path_factory):
    out = tmp_path_factory.mktemp("effects")
    assert main(["study", "effects", "three_support_top", "--quick", *TINY, "--out", str(out)]) == 0
    return read_history_csv(out / "effects.csv"), (out / "summary.md").read_text(encoding="utf-8")


def section(rows, name, design=None):
    return [r for r in rows if r["section"] == name and (design is None or r["design"] == design)]


def test_accuracy_writes_every_file_and_the_command_heads_the_summary(accuracy):
    rows, summary, out = accuracy
    for name in ("runs.csv", "error_vs_time.png", "scaling.png", "summary.md"):
        assert (out / name).stat().st_size > 0
    assert summary.splitlines()[3].startswith("deto study accuracy three_support_top --set=nelx=24")
    assert {r["section"] for r in rows} == {"reference", "equilibrium", "optimisation", "scaling"}
    assert not list(out.glob(".*.tmp"))


def test_the_references_are_certified_stable_quasi_static_paths(accuracy):
    references = section(accuracy[0], "reference")
    assert [r["design"] for r in references] == ["uniform", "optimised"]
    assert all(r["stable"] is True and r["protocol"] == "path" and r["converged"] for r in references)


@pytest.mark.parametrize("design", ["uniform", "optimised"])
def test_newton_reaches_1e_10_before_either_damped_solver_reaches_1e_6(accuracy, design):
    rows = section(accuracy[0], "equilibrium", design)
    assert reaches_before(rows, "energy_error", 1e-10, 1e-6)
    assert f"holds: {design} design: Newton reaches a relative energy error of 1e-10" in accuracy[1]


@pytest.mark.parametrize("design", ["uniform", "optimised"])
def test_tighter_tolerances_leave_smaller_residuals_and_errors(accuracy, design):
    rows = section(accuracy[0], "equilibrium", design)
    newton = sorted((r for r in rows if r["solver"] == "newton"), key=lambda r: -r["rtol"])
    assert newton[-1]["residual_kN"] < newton[0]["residual_kN"]
    assert newton[-1]["own_energy_error"] < max(newton[0]["own_energy_error"], 1e-14)
    assert all(r["energy_error"] < 1e-9 for r in newton if r["rtol"] <= 1e-10 and r["same_branch"])
    fire = sorted((r for r in rows if r["solver"] == "fire" and r["rate"] == 1e-4), key=lambda r: -r["etol"])
    assert fire[-1]["residual_kN"] <= fire[0]["residual_kN"]
    assert "DOES NOT HOLD" not in accuracy[1]


def test_every_run_states_its_protocol_and_certificate(accuracy):
    rows = section(accuracy[0], "equilibrium")
    assert {r["protocol"] for r in rows if r["solver"] == "newton"} == {"path"}
    assert {r["protocol"] for r in rows if r["solver"] != "newton"} == {"ramp"}
    assert all(isinstance(r["stable"], bool) for r in rows)
    assert all(isinstance(r["same_branch"], bool) for r in rows if r["solver"] == "newton")
    assert all((r["same_branch"] is None) == (r["polished_energy"] is None) for r in rows)


def test_optimisation_level_and_scaling_rows(accuracy):
    rows = accuracy[0]
    optimisation = section(rows, "optimisation")
    assert {r["solver"] for r in optimisation} == {"newton", "fire", "quickmin"}
    assert optimisation[0]["mean_design_change"] == 0.0 and optimisation[0]["flipped_fraction"] == 0.0
    assert all(0 <= r["flipped_fraction"] <= 1 and r["steps"] >= 1 for r in optimisation)
    assert all(r["reference_protocol"] == "path" for r in optimisation)
    scaling = section(rows, "scaling")
    assert len({r["n_particles"] for r in scaling}) == 2
    assert "Fitted exponents (time ∝ N^b): newton: b = " in accuracy[1]


def test_scaling_stops_a_solver_whose_next_size_is_predicted_over_the_budget():
    """FIRE's first analysis (thousands of steps) predicts more than 0.05 s at the next size: it stops
    after one size, saying why; Newton (linear, small strain: one factorisation, milliseconds), with a
    budget of 30 s that no machine's wall time nears, goes on."""
    from deto_newton.study.plans import FIRE_TABLE2, NEWTON_DEFAULT
    from deto_newton.study.scaling import scaling_runs

    scene = dn.load_case("cantilever")
    rows, skipped = scaling_runs(scene, ((12, 4), (18, 6)),
                                 ((NEWTON_DEFAULT, 30.0), (FIRE_TABLE2, 0.05)), log=io.StringIO())
    assert [(r["solver"], r["n_particles"]) for r in rows] == [("newton", 46), ("fire", 46), ("newton", 105)]
    assert skipped == [f"fire etol=1e-08 rate=0.0001: stopped before N = 105 ({rows[1]['seconds']:.0f} s at "
                       f"N = 46 predicts more than its budget, 0.05 s)"]


def test_pareto_front_and_time_to_reach():
    rows = [{"seconds": 1.0, "energy_error": 1e-3, "converged": True},
            {"seconds": 2.0, "energy_error": 1e-2, "converged": True},
            {"seconds": 3.0, "energy_error": 1e-8, "converged": True},
            {"seconds": 0.5, "energy_error": 1e-12, "converged": False}]
    assert [r["seconds"] for r in pareto_front(rows, "energy_error")] == [0.5]
    assert [r["seconds"] for r in pareto_front(rows[:3], "energy_error")] == [1.0, 3.0]
    assert time_to_reach(rows, "energy_error", 1e-6) == 3.0
    assert time_to_reach(rows, "energy_error", 1e-14) is None


def test_a_linear_small_strain_scene_is_one_factorisation_and_nothing_unasked_is_done():
    scene = dn.load_case("three_support_top", nelx=24, nely=8)
    facts = structural_facts(scene)
    assert facts["linear_small_strain_factorisations"] == 1
    assert facts["linear_small_strain_solves"] == 1
    assert facts["linear_small_strain_protocol"] == "linear"
    assert facts["linear_small_strain_certificate_factorisations"] == 0
    assert not facts["linear_small_strain_path_traced"] and not facts["untraced_path_traced"]
    assert facts["traced_path_traced"]
    assert facts["uncertified_certificate_factorisations"] == 0 and facts["uncertified_stable"] is None
    assert not facts["fallback_ran"]


def test_effects_table_has_every_effect_with_its_state(effects):
    rows, summary = effects
    names = [e.name for e in effects_of(dn.load_case("three_support_top"))]
    assert [r["effect"] for r in rows][:len(names)] == names
    assert len(rows) == len(names) + 2  # stresses, figures
    assert all(math.isfinite(r["share_of_analysis"]) and r["seconds_with"] > 0 for r in rows)
    linear = next(r for r in rows if "lin bonds" in r["effect"])
    assert linear["factorisations_without"] == 1 and linear["protocol_without"] == "linear"
    assert "`linear_small_strain_factorisations`: 1" in summary


def test_a_design_of_the_wrong_shape_is_refused_naming_the_shapes(tmp_path, capsys):
    design = tmp_path / "design.npz"
    write_design_npz(design, chi=[0.5, 0.5, 0.5])
    code = main(["study", "accuracy", "--quick", *TINY, "--design", str(design), "--out", str(tmp_path)])
    message = capsys.readouterr().err
    assert code == 2 and "chi has shape (3,)" in message and "(188,)" in message


def test_an_unknown_case_is_refused(tmp_path, capsys):
    assert main(["study", "effects", "no_such_case", "--out", str(tmp_path)]) == 2
    assert "three_support_top" in capsys.readouterr().err
