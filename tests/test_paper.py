"""`deto paper`: the plan, the findings' rules, and the quick plan against its stored results.

The quick plan runs once (on a local Dask cluster, as the command does by default) and is
compared with ``tests/data/paper_quick.npz`` (regeneration: tests/paper_reference.py); the top
case's tasks are then run serially and must agree bit for bit.

Which design the quick plan's optimisations with a nonlinear material end in after their 8 OC
steps is decided by round-off: with the same numpy 2.4.6 and scipy 1.17.1, at the same commit,
two machines ended in designs differing by up to 0.6 in χ (up to 90 % in U_tot) in five of
them, and a solver change that left every analysis's state the same to round-off (CG on
shifted tangents) moved three_support_top weak's design by 0.35 in χ (U_tot by 0.3 %). For
those (``_decided_by_round_off``) and the evaluations of their designs only what round-off
cannot move is compared: the volume the design holds, and that every curve reaches the full
imposed displacement. The lin designs and the uniform one are compared in full, up to the
mirror: every paper case is mirror-symmetric, and a symmetric design that buckles sideways on
its warm path goes to the side round-off tips it to (doubly_fixed_beam lin came out mirrored
between CHOLMOD's supernodal and simplicial factorisations; README, "Known limitation").
"""
import numpy as np
import pytest

from deto_newton.cli import main
from deto_newton.output import read_history_csv
from deto_newton.paper import PLANS, paper_tasks
from deto_newton.paper.findings import Results, grid_findings, top_findings
from deto_newton.paper.metrics import Curve
from deto_newton.paper.plan import GRID_MATERIALS, SETTLEMENT, TOP
from deto_newton.sweep import run_sweep
from paper_reference import STORED, snapshot

DESIGN_ATOL = 1e-6  # χ
VALUE_RTOL = 1e-8  # U_tot, reaction
CURVE_RTOL = 1e-5  # × the curve's largest |reaction| (lin designs under weak: ≤ 2.5e-10 between factorisation modes)
# ...but the settlement lin design under weak falls a long way over the plateau after its snap
# (tests/test_quasistatic.py) into states round-off picks among: its tail moved 6e-6 between two
# machines and 1.3e-5 between CHOLMOD's supernodal and simplicial factorisations
LONG_FALL_CURVES = {"three_support_settlement-lin--as-weak/curve": 1e-4}
VOLUME_RTOL = 1e-9  # the mean χ of a design whose shape round-off decides
NONLINEAR = ("weak", "weak_c", "weak_t")  # materials whose quick designs round-off decides


def test_the_plan_has_every_run_and_cross_evaluation_of_section_3():
    for plan in PLANS.values():
        tasks = paper_tasks(plan)
        runs = [t for t in tasks if t.kind == "optimize"]
        evaluations = [t for t in tasks if t.kind == "evaluate"]
        # + the plate and support widths (3 designs × 2 materials each) and 3 lattices (uniform, 2 materials)
        assert len(runs) == 6 + 4 + 4 and len(evaluations) == 4 + 16 + 16 + 2 * 3 * 3 * 2 + 3 * 2
        top = {t.name: t for t in runs if t.case == TOP}
        assert dict(top["three_support_top-weak-nofilter"].overrides)["optimization.filter"] is False
        assert top["three_support_top-weak-ramp"].solver == "fire" and top["three_support_top-weak"].solver == "newton"
        assert {(t.design, t.material) for t in evaluations if t.case == SETTLEMENT} == {
            (f"{SETTLEMENT}-{d}", m) for d in GRID_MATERIALS for m in GRID_MATERIALS}
    assert PLANS["full"].overrides(TOP) == () and PLANS["quick"].capped(3).max_steps == 3
    lattices = {dict(t.overrides)["nelx"]: dict(t.overrides)["nely"] for t in paper_tasks(PLANS["full"])
                if "lattice=" in t.name}
    assert lattices == {60: 20, 90: 30, 180: 60}


def test_the_geometry_sweeps_change_only_their_dimension():
    """Each width sweep moves its regions and keeps them symmetric about mid-span; every task's
    scene builds, and at 9 mm the regions are the case file's own."""
    import deto_newton as dn
    from deto_newton.paper.plan import support_overrides

    plan = PLANS["quick"]
    tasks = [t for t in paper_tasks(plan) if "supports=" in t.name or "plate=" in t.name or "lattice=" in t.name]
    for task in tasks:
        scene = dn.load_case(task.case, material=task.material, **dict(task.overrides))
        span = scene.lattice.positions[:, 0].max()
        for particles in (scene.fixed_dofs[:, 0], scene.prescribed[:, 0].astype(int)):  # (particle, dof) rows
            x = scene.lattice.positions[particles, 0]
            assert np.allclose(np.sort(x), np.sort(span - x)), task.name  # mirror-symmetric
    default = dn.load_case(TOP, nelx=30, nely=10)
    nine = dn.load_case(TOP, nelx=30, nely=10, **dict(support_overrides(9.0)))
    np.testing.assert_array_equal(default.fixed_dofs, nine.fixed_dofs)
    wide = dn.load_case(TOP, nelx=30, nely=10, **dict(support_overrides(18.0)))
    assert len(wide.fixed_dofs) > len(default.fixed_dofs)


def _curve(case, design, material, peak, stiffness=50.0, complete=True):
    u = np.array([0.0, 0.01, 0.2, 0.4])
    reaction = np.array([0.0, stiffness * 0.01, peak, 0.9 * peak])
    return Curve(f"{case}-{design}--as-{material}", case, design, material, u, reaction, peak * 0.3, complete,
                 "" if complete else "min-increment, load factor 0.5, stable True")


def _verdicts(findings, word):
    return {f.verdict for f in findings if word in f.claim}


def test_findings_follow_their_rules_and_say_when_they_cannot_tell():
    # Fig. 5: the paper's −22 % peak loss; −15 % is within a factor 2, −5 % is not
    for peak_lin_design, verdict in ((7.83 * 0.85, "reproduced"), (7.83 * 0.95, "not reproduced")):
        curves = {(TOP, "weak", "weak"): _curve(TOP, "weak", "weak", 7.83),
                  (TOP, "lin", "weak"): _curve(TOP, "lin", "weak", peak_lin_design)}
        assert _verdicts(top_findings(Results({}, curves, {})), "peak force") == {verdict}
    curves[(TOP, "lin", "weak")] = _curve(TOP, "lin", "weak", 6.0, complete=False)
    found = [f for f in top_findings(Results({}, curves, {})) if "peak force" in f.claim]
    assert found[0].verdict == "cannot tell" and "load factor 0.5" in found[0].evidence
    # the grid: the design optimised for each material is the strongest with it
    peaks = {(d, m): (3.0 if d == m else 2.0) for d in GRID_MATERIALS for m in GRID_MATERIALS}
    grid = {(SETTLEMENT, d, m): _curve(SETTLEMENT, d, m, p) for (d, m), p in peaks.items()}
    assert _verdicts(grid_findings(Results({}, grid, {}), SETTLEMENT), "is the strongest") == {"reproduced"}
    grid[(SETTLEMENT, "lin", "weak")] = _curve(SETTLEMENT, "lin", "weak", 3.5)
    assert _verdicts(grid_findings(Results({}, grid, {}), SETTLEMENT), "is the strongest") == {"not reproduced"}
    del grid[(SETTLEMENT, "weak", "weak")]
    assert _verdicts(grid_findings(Results({}, grid, {}), SETTLEMENT), "is the strongest") == {"cannot tell"}


@pytest.fixture(scope="module")
def quick_paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--quick", "--out", str(out)]) == 0
    return out


def _decided_by_round_off(key: str) -> bool:
    """Is ``key`` (TASK/quantity) a design, or the evaluation of a design, optimised for a
    nonlinear material? Task names: CASE-MATERIAL[-VARIANT][--as-MATERIAL[-VARIANT]]."""
    design = key.split("/")[0].split("--as-")[0]
    return design.split("-")[1] in NONLINEAR


def _mirror_of(task_name: str) -> np.ndarray:
    """The particle at each particle's mirror image about mid-span, in the task's lattice."""
    import deto_newton as dn

    task = next(t for t in paper_tasks(PLANS["quick"]) if t.name == task_name)
    image = dn.load_case(task.case, **dict(task.overrides)).lattice.mirror_images()
    assert np.all(image >= 0), task_name
    return image


def test_quick_paper_matches_its_stored_results(quick_paper):
    ours = snapshot(quick_paper)
    with np.load(STORED) as stored:
        assert sorted(stored.files) == sorted(ours)
        for key in stored.files:
            expected, got = stored[key], ours[key]
            loose = _decided_by_round_off(key)
            if key.endswith("/chi") and loose:
                assert np.mean(got) == pytest.approx(np.mean(expected), rel=VOLUME_RTOL), key
                assert np.all((got > 0) & (got <= 1)), key
            elif key.endswith("/chi"):
                mirror = _mirror_of(key.split("/")[0])
                assert min(np.max(np.abs(got - expected)), np.max(np.abs(got[mirror] - expected))) <= DESIGN_ATOL, key
            elif key.endswith("/curve"):
                assert got.shape == expected.shape and got[0, -1] == expected[0, -1], key  # to the full load
                assert np.all(np.isfinite(got)), key
                if not loose:
                    rtol = LONG_FALL_CURVES.get(key, CURVE_RTOL)
                    assert np.max(np.abs(got - expected)) <= rtol * np.max(np.abs(expected[1])), key
            elif loose:
                assert np.all(np.isfinite(got) & (got > 0)), key
            else:
                np.testing.assert_allclose(got, expected, rtol=VALUE_RTOL, err_msg=key)


def test_quick_paper_report_states_every_finding_and_case(quick_paper):
    report = (quick_paper / "report" / "report.md").read_text()
    assert "92 of 92 tasks finished" in report and "## The geometry the paper's text leaves open" in report
    assert "| 18 |" in report and "| 60 × 20 |" in report
    seconds = sorted(float(row["seconds"]) for row in read_history_csv(quick_paper / "sweep.csv"))
    assert f"add up to {sum(seconds):,.0f} s of one core" in report  # the wall time a sweep needs, from its tasks
    assert f"at least {max(sum(seconds) / 2, seconds[-1]) / 60:.0f} min of wall" in report
    for section in ("## Findings", "## three_support_top", "## three_support_settlement", "## doubly_fixed_beam"):
        assert section in report
    assert "*paper 53.5*" in report and "*paper 7.83*" in report
    top, settlement = report.split("## three_support_settlement", 1)
    assert "(warm-started, the design one update before)" in top.split("## three_support_top")[1]
    assert "also from rest: this case's file sets warm_path = false" in settlement.split("## doubly_fixed_beam")[0]
    assert "nan" not in report  # the beam has no centre support, an 8-step design may have no solid particle: "–"
    rows = [line for line in report.splitlines() if line.startswith("| Sec.")]
    assert len(rows) == 21 and all(any(v in row for v in ("**reproduced**", "**not reproduced**",
                                                          "**cannot tell**")) for row in rows)
    run = next(line for line in report.splitlines() if line.startswith("| three_support_settlement-weak_c |"))
    last = read_history_csv(quick_paper / "three_support_settlement-weak_c" / "history.csv")[-1]["energy"]
    assert run.split(" | ")[4] == f"{float(last):.5g}"  # the last OC step's U_tot, beside the final design's
    for name in ("three_support_top-history.png", "doubly_fixed_beam-weak_t-design.png",
                 "designs/three_support_settlement-weak_c.png", "findings.csv", "three_support_top-grid.csv"):
        assert (quick_paper / "report" / name).is_file(), name


def test_quick_paper_tasks_run_serially_give_the_same_results(quick_paper, tmp_path):
    tasks = [t for t in paper_tasks(PLANS["quick"]) if t.case == TOP and t.solver == "newton"]
    run_sweep(tasks, tmp_path, serial=True, log=None)
    for task in tasks:
        if task.kind == "evaluate":
            assert (tmp_path / task.name / "curve.csv").read_text() == (quick_paper / task.name / "curve.csv").read_text()
            continue
        with np.load(tmp_path / task.name / "design.npz") as a, np.load(quick_paper / task.name / "design.npz") as b:
            assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files), task.name
