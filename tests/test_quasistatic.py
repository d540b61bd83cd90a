"""The quasi-static path (DESIGN.md, "Which equilibrium"): snaps located where the analysis says,
the state after them certified stable, and the same answer however the path is refined."""
from __future__ import annotations

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.potentials import get_potential
from solvers import newton
from solvers.problem import EquilibriumProblem

K0, A = 100.0, 400.0


def von_mises_truss(half_span=1.0, rise=0.2, spring_ratio=0.01, loader_mm=0.6):
    """Two lin bonds from supports at (±half_span, 0) to an apex at (0, rise), the apex pulled down
    through a soft vertical spring (κ = spring_ratio) whose top end is moved by loader_mm: one free
    DOF (the apex's y), Π(w) = k0 (L(w) − L0)² + ½ k_s (w − d)², L(w) = √(a² + (h − w)²)."""
    rest = np.hypot(half_span, rise)
    return EquilibriumProblem(
        positions=[[-half_span, 0.0], [half_span, 0.0], [0.0, rise], [0.0, rise + 1.0]],
        bonds=[[0, 2], [1, 2], [2, 3]], rest_lengths=[rest, rest, 1.0], kappa=[1.0, 1.0, spring_ratio],
        potential=get_potential("lin", K0, A), fixed_dofs=[0, 1, 2, 3, 4, 6], prescribed_dofs=[7],
        prescribed_mm=[-loader_mm])


def truss_limit_point(half_span=1.0, rise=0.2, spring_ratio=0.01):
    """(deflection w_c, loader displacement d_c) where d²Π/dw² first vanishes: the snap-through."""
    ks = spring_ratio * K0
    rest = np.hypot(half_span, rise)
    w = np.linspace(0.0, 2 * rise, 2_000_001)
    length = np.hypot(half_span, rise - w)
    slope, curvature = -(rise - w) / length, half_span**2 / length**3
    stiffness = 2 * K0 * (slope**2 + (length - rest) * curvature) + ks
    k = int(np.argmax(stiffness < 0))
    return w[k], w[k] + 2 * K0 * (length[k] - rest) * slope[k] / ks


def test_von_mises_truss_snaps_through_at_its_analytic_limit_point():
    problem = von_mises_truss()
    result = newton.solve(problem)
    assert result.converged and result.protocol == "path" and result.stable is True
    _, d_c = truss_limit_point()
    [event] = result.events
    assert event.kind == "fold"  # the near branch ends: Newton lands on the inverted one
    assert event.stable_load_factor < d_c / 0.6 <= event.load_factor
    assert event.load_factor - event.stable_load_factor <= 1e-3  # located to locate_tolerance
    assert event.energy_released > 0 and event.moved_particles[0] == 2
    # after the snap the apex is past the supports' line, on the far stable branch, in equilibrium
    w = -result.displacements[2, 1]
    assert w > 0.2
    length = np.hypot(1.0, 0.2 - w)
    force = 2 * K0 * (length - np.hypot(1.0, 0.2)) * (-(0.2 - w) / length) + 1.0 * (w - 0.6)
    assert abs(force) < 1e-9


def test_a_stiff_spring_has_no_snap():
    """k_s above the truss's most negative stiffness (3.96 kN/mm): the path is smooth."""
    result = newton.solve(von_mises_truss(spring_ratio=0.1))
    assert result.converged and result.stable is True and result.events == ()


def weak_column(shortening_mm, rows=31):
    """A three-particle-wide solid column of weak bonds, bottom row pinned, top row held in x and
    pushed down by ``shortening_mm``."""
    lat = dn.build_lattice(3, rows, 1.0)
    y = lat.positions[:, 1]
    bottom, top = np.flatnonzero(y < 1e-9), np.flatnonzero(y > y.max() - 1e-9)
    return EquilibriumProblem(
        positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths, kappa=np.ones(lat.n_bonds),
        potential=get_potential("weak", K0, A), fixed_dofs=np.r_[2 * bottom, 2 * bottom + 1, 2 * top],
        prescribed_dofs=2 * top + 1, prescribed_mm=np.full(len(top), -shortening_mm))


def test_slender_column_buckles_at_a_bifurcation_and_the_buckled_state_is_stable():
    problem = weak_column(0.2)
    path = newton.solve(problem)
    assert path.converged and path.stable is True
    # it buckles at λ ≈ 0.671; the bowed column loses stability once more at λ ≈ 0.734
    assert [e.kind for e in path.events] == ["unstable-branch", "unstable-branch"]
    assert all(e.min_eigenvalue < 0 and e.energy_released > 0 for e in path.events)
    assert 0.66 < path.events[0].load_factor < 0.68 and 0.72 < path.events[1].load_factor < 0.75
    assert np.max(np.abs(path.displacements[:, 0])) > 0.3  # bowed sideways, mm
    # loading in one increment stays straight: an equilibrium, but a saddle of higher energy
    straight = newton.solve(problem, protocol="continuation")
    assert straight.converged and straight.stable is False
    assert np.max(np.abs(straight.displacements[:, 0])) < 0.01
    assert path.energy < straight.energy


def test_a_short_shortening_stays_straight_and_stable():
    path = newton.solve(weak_column(0.05))
    assert path.converged and path.stable is True and path.events == ()
    assert np.max(np.abs(path.displacements[:, 0])) < 0.01


def test_weak_c_under_the_settlement_is_converged_in_the_increment():
    """The issue's hard small case: three_support_settlement at 30 × 12, weak_c, χ = 0.3: the path
    gives one stable state, the same (to 1e-9) when its increment is halved."""
    scene = dn.load_case("three_support_settlement", material="weak_c", nelx=30, nely=12)
    coarse = dn.analyze(scene, chi=0.3)
    fine = dn.analyze(scene, chi=0.3, path_increment=0.0125)
    assert coarse.converged and fine.converged and coarse.stable is True and fine.stable is True
    assert fine.energy == pytest.approx(coarse.energy, rel=1e-9)
    assert fine.reaction == pytest.approx(coarse.reaction, rel=1e-9)


def test_a_branch_left_between_levels_is_found_and_every_increment_ends_in_one_state():
    """Uniform χ = 0.3 on a 45 × 15 three_support_top, weak: the branch loses stability at
    λ ≈ 0.590. At increment 0.025 Newton used to converge past it into the snapped state without
    a word (no event); a correction larger than the predictor's step now sends the increment back
    to be approached in halves, so every increment locates the snap and ends in the same state."""
    scene = dn.load_case("three_support_top", material="weak", nelx=45, nely=15)
    results = [dn.analyze(scene, chi=0.3, path_increment=h, estimate_eigenvalue=False) for h in (0.05, 0.025, 0.0125)]
    for res in results:
        assert res.converged and res.stable is True
        assert res.events and res.events[0].kind == "unstable-branch"
        assert abs(res.events[0].load_factor - 0.5898) < 2e-3
        np.testing.assert_allclose(res.displacements, results[0].displacements, rtol=0, atol=1e-7)


def test_an_increment_off_the_branch_is_stopped_before_it_converges_to_the_same_state():
    """abort_off_branch (the default): an increment whose iterate has moved LEASH_RATIO predictor
    steps from the predictor is halved at once instead of converged and then found to have jumped.
    On the 45 × 15 scene above: the same first snap, as many snaps and the same state, in fewer
    iterations (592 against 683). Where the second snap is located depends on the path's history
    (λ 0.6008 at increment 0.05, 0.6062 at 0.025 with the option off, 0.6031 with it on)."""
    scene = dn.load_case("three_support_top", material="weak", nelx=45, nely=15)
    off = dn.analyze(scene, chi=0.3, estimate_eigenvalue=False, abort_off_branch=False)
    on = dn.analyze(scene, chi=0.3, estimate_eigenvalue=False)
    assert on.converged and off.converged and on.stable is True and off.stable is True
    assert on.stats["increment_failures"].get("left-branch", 0) > 0
    assert "left-branch" not in off.stats["increment_failures"]
    np.testing.assert_allclose(on.displacements, off.displacements, rtol=0, atol=1e-7)
    assert [e.kind for e in on.events] == [e.kind for e in off.events]
    assert abs(on.events[0].load_factor - off.events[0].load_factor) <= 1e-3
    assert on.iterations < off.iterations


def test_a_long_fall_over_the_plateau_is_settled_by_cg_on_the_unshifted_tangent():
    """The quick paper plan's three_support_settlement lin design (tests/data/
    settlement_lin_quick_design.npz: its χ after 8 OC steps at 30 × 10) under weak material. Past
    the fold at λ ≈ 0.243 it falls a long way over grey material on the plateau, where Newton on
    the shifted (mechanism) tangent crawled and L-BFGS ran out of evaluations: on an AMD EPYC
    machine at commit 14d3b9e the path stopped there (min-increment at 0.225, after 213 s in the
    quick plan). With the shifted factor preconditioning CG on the unshifted tangent
    (tangent.Linearisation.step) it reaches the full load, certified stable: shown without
    leash_iterations and with acceptable_rtol 1e-9 (the default 1e-8 accepts the crawl before any
    shifted step, as the leash cuts it: both end in the same state)."""
    from pathlib import Path

    chi = np.load(Path(__file__).parent / "data" / "settlement_lin_quick_design.npz")["chi"]
    scene = dn.load_case("three_support_settlement", material="weak", nelx=30, nely=10)
    res = dn.analyze(scene, chi=chi, fallback=None, estimate_eigenvalue=False, leash_iterations=0,
                     acceptable_rtol=1e-9)
    assert res.converged and res.stats["load_factor"] == 1.0 and res.stable is True
    assert res.stats["shift_cg_iterations"] > 0 and res.stats["shifted_steps"] > 0
    assert abs(res.events[0].load_factor - 0.243) <= 2e-3 and res.events[0].energy_released > 0
    cut = dn.analyze(scene, chi=chi, fallback=None, estimate_eigenvalue=False, acceptable_rtol=1e-9)
    assert cut.converged and cut.stable is True and cut.stats["increment_failures"].get("crawled", 0) > 0
    default = dn.analyze(scene, chi=chi, fallback=None, estimate_eigenvalue=False)
    assert default.converged and default.stable is True and default.stats["shift_cg_iterations"] == 0
    for other in (cut, default):
        assert other.energy == pytest.approx(res.energy, rel=1e-9)
        assert other.reaction == pytest.approx(res.reaction, rel=1e-9)


def test_a_path_solve_is_repeatable_and_its_warm_path_reproduces_it():
    scene = dn.load_case("three_support_top", material="weak_t", nelx=30, nely=12)
    first = dn.analyze(scene, chi=0.3)
    again = dn.analyze(scene, chi=0.3)
    assert first.converged and first.stable is True
    assert again.energy == first.energy and np.array_equal(again.displacements, first.displacements)
    states = first.stats["path_states"]
    assert states.shape == (40, first.displacements.size)  # one state per load level of 0.025
    warm = dn.analyze(scene, chi=0.3, warm_path=states)  # the same design: every level already solved
    assert warm.energy == pytest.approx(first.energy, rel=1e-10) and warm.iterations < first.iterations


def test_a_warm_path_that_keeps_failing_is_dropped():
    """Warm states that lead nowhere (noise): after WARM_FAILURES levels in a row whose warm start
    failed, the rest of the path loads from its own states, to the cold answer."""
    from solvers.newton.quasistatic import WARM_FAILURES

    scene = dn.load_case("three_support_top", material="weak_t", nelx=30, nely=12)
    cold = dn.analyze(scene, chi=0.3)
    noise = np.random.default_rng(1).normal(0.0, 0.3, cold.stats["path_states"].shape)
    warm = dn.analyze(scene, chi=0.3, warm_path=noise, warm_iterations=5)
    assert warm.converged and warm.stats["warm_start"].startswith("path, dropped after load factor")
    assert warm.energy == pytest.approx(cold.energy, rel=1e-10)
    assert warm.stats["warm_levels"] == WARM_FAILURES  # no warm attempts after the drop
    assert cold.stats["warm_levels"] == 0


def test_a_warm_path_whose_last_level_holds_solves_that_level_alone():
    """Each warm level starts from the neighbour's state at that level, whatever the levels below
    gave: where the last level's warm start converges and is certified stable, the whole warm path
    ends in that state, bit for bit, so it is the answer at the cost of one level; the levels
    below, not solved for this design, come back as NaN."""
    scene = dn.load_case("three_support_top", material="weak_t", nelx=30, nely=12)
    states = dn.analyze(scene, chi=0.3).stats["path_states"]
    chi = 0.3 + 0.02 * np.sin(np.linspace(0.0, 3 * np.pi, scene.lattice.n_particles))  # a neighbouring design
    every = dn.analyze(scene, chi=chi, warm_path=states, warm_final_first=False)
    last = dn.analyze(scene, chi=chi, warm_path=states)
    assert last.stats["warm_start"] == "path, last level only" and every.stats["warm_start"] == "path"
    assert last.stable is every.stable is True and not every.events
    assert last.energy == every.energy and np.array_equal(last.displacements, every.displacements)
    kept = last.stats["path_states"]
    assert np.isnan(kept[:-1]).all() and np.array_equal(kept[-1], last.displacements.ravel())
    assert last.stats["certificate_factorisations"] <= 2 < len(states) <= every.stats["certificate_factorisations"]


def test_a_warm_last_level_that_fails_is_not_retried_warm():
    """Where the last level's warm start fails, the whole warm path loads its last level from its
    own states (the same warm start would fail again): the step equals the warm path whose last
    row is unknown, bit for bit; with nothing below known it is the design's path from rest."""
    scene = dn.load_case("three_support_top", material="weak_t", nelx=30, nely=12)
    states = dn.analyze(scene, chi=0.3).stats["path_states"]
    chi = 0.3 + 0.02 * np.sin(np.linspace(0.0, 3 * np.pi, scene.lattice.n_particles))
    hostile = states.copy()
    hostile[-1] += 0.3 * np.random.default_rng(1).standard_normal(states.shape[1])  # 0.3 mm off: fails
    step = dn.analyze(scene, chi=chi, warm_path=hostile)
    unknown = states.copy()
    unknown[-1] = np.nan
    whole = dn.analyze(scene, chi=chi, warm_path=unknown, warm_final_first=False)
    assert step.stats["warm_levels"] == whole.stats["warm_levels"] == len(states) - 1
    assert step.stats["levels_solved"] == len(states) and step.stable is True
    assert np.array_equal(step.displacements, whole.displacements)
    assert step.stats["increment_failures"]  # the last level's warm attempt did fail
    only_last = np.full_like(states, np.nan)
    only_last[-1] = hostile[-1]
    alone = dn.analyze(scene, chi=chi, warm_path=only_last)
    assert alone.stats["warm_start"] == "path, last level failed: from rest" and alone.stats["warm_levels"] == 0
    assert np.array_equal(alone.displacements, dn.analyze(scene, chi=chi).displacements)


def test_a_warm_last_level_that_is_unstable_takes_the_whole_path():
    """The weak column's warm path along its straight (unstable past λ ≈ 0.67) states: the last
    level converges straight and is not certified, so every level is solved, the snaps located,
    into the buckled state of the path from rest."""
    from solvers.newton.quasistatic import path_levels

    problem = weak_column(0.2)
    cold = newton.solve(problem)
    straight = newton.solve(problem, protocol="continuation")
    assert straight.stable is False
    warm = newton.solve(problem, warm_path=np.outer(path_levels(0.025), straight.displacements.ravel()))
    assert warm.stats["warm_start"] == "path" and warm.stats["warm_levels"] == 40
    assert warm.stable is True and warm.events and warm.energy == pytest.approx(cold.energy, rel=1e-9)


@pytest.mark.parametrize("every_level", [
    False,
    pytest.param(True, marks=pytest.mark.xfail(strict=True, reason="known limitation (README): on a warm path "
                                               "whose every level is known the side a symmetric design buckles "
                                               "to is decided by round-off in the neighbour's states")),
])
def test_a_design_that_snaps_sideways_ends_where_its_own_path_does_however_round_off_tips_the_warm_path(
        tmp_path, every_level):
    """The quick paper plan's doubly_fixed_beam lin design of OC step 6 is mirror-symmetric and
    buckles sideways at λ ≈ 0.94 on its path; the previous design's (warm) states do not.
    With the optimiser's default its warm steps solve their last level alone, so only the last
    level is known: from the neighbour's symmetric state it is not certified stable, the levels
    below are unknown, and the whole path loads from rest: the design's own path, whichever way
    round-off tilts the neighbour's state. With every level known (``warm_final_first = false``)
    Newton from the neighbour's symmetric states falls to either side as round-off tips it,
    straight into a stable buckled state, so no snap is recorded (the quick plan's design came
    out mirrored between two factorisation modes). Checking every warm level against the
    design's own predictor and redoing the off-branch ones from it fixes that case, but made
    the main job's steps ~9 s instead of ~1 s: not adopted."""
    scene = dn.load_case("doubly_fixed_beam", material="lin", nelx=30, nely=11, warm_path=True)  # its file: from rest
    checkpoint = tmp_path / "checkpoint.npz"
    dn.optimize(scene, max_steps=5, checkpoint=checkpoint, progress=False, warm_final_first=not every_level)
    with np.load(checkpoint) as saved:
        chi, warm = saved["chi"].copy(), saved["path_states"].copy()
    positions = scene.lattice.positions
    mirror = scene.lattice.mirror_images()
    assert np.all(mirror >= 0) and np.max(np.abs(chi - chi[mirror])) < 1e-12  # a symmetric design

    def sway(u):  # (k, 2N) -> the part of each state that is not mirror-symmetric, (u − Mu)/2
        u = u.reshape(u.shape[0], len(positions), 2)
        mirrored = np.stack([-u[:, mirror, 0], u[:, mirror, 1]], axis=-1)
        return (0.5 * (u - mirrored)).reshape(u.shape[0], -1)

    cold = dn.analyze(scene, chi=chi)
    assert cold.events and np.max(np.abs(sway(cold.displacements.ravel()[None]))) > 0.1  # it buckles sideways
    tilt = 1e-12 * sway(np.random.default_rng(0).standard_normal(warm.shape))
    for sign in (1.0, -1.0):
        tilted = dn.analyze(scene, chi=chi, warm_path=warm + sign * tilt)
        assert tilted.converged and tilted.stable
        if not every_level:  # the last level alone was not the answer, and no level below is known: from rest
            assert np.isnan(warm[:-1]).all() and tilted.stats["warm_levels"] == 0
        assert np.max(np.abs(tilted.displacements - cold.displacements)) < 1e-8, sign


def test_the_loose_level_tolerance_changes_nothing_but_the_cost():
    """level_rtol = 1e-6 at the levels before the last, rtol at the last: on the weak column the
    same snaps, the same answer to rtol, converged to rtol, and fewer iterations than the
    default (every level at rtol)."""
    problem = weak_column(0.2)
    loose = newton.solve(problem, level_rtol=1e-6)
    tight = newton.solve(problem)
    assert loose.converged and tight.converged and loose.stable is True
    assert [e.kind for e in loose.events] == [e.kind for e in tight.events] == ["unstable-branch"] * 2
    assert all(abs(a.load_factor - b.load_factor) <= 1e-3 for a, b in zip(loose.events, tight.events))
    assert loose.energy == pytest.approx(tight.energy, rel=1e-9)
    assert loose.reaction == pytest.approx(tight.reaction, rel=1e-9)
    # the column may bow to either side (a symmetric bifurcation), as far either way
    assert np.max(np.abs(loose.displacements[:, 0])) == pytest.approx(np.max(np.abs(tight.displacements[:, 0])), rel=1e-6)
    assert loose.stats["relative_residual"] <= newton.NewtonOptions().rtol
    assert loose.iterations < tight.iterations


def test_a_fall_newton_cannot_settle_is_minimised_by_lbfgs_to_the_same_state():
    """snap_iterations = 8: the fall after the buckling snap leaves Newton to L-BFGS and Newton
    again, and ends in the same state."""
    problem = weak_column(0.2)
    default = newton.solve(problem)
    rescued = newton.solve(problem, snap_iterations=8, fallback=None)
    assert rescued.converged and rescued.protocol == "path" and rescued.stable is True
    assert rescued.stats["lbfgs_iterations"] > 0 and "lbfgs_iterations" not in default.stats
    assert [e.kind for e in rescued.events] == [e.kind for e in default.events]
    assert rescued.energy == pytest.approx(default.energy, rel=1e-9)
    assert rescued.reaction == pytest.approx(default.reaction, rel=1e-9)


def test_every_level_certificate_agrees_with_the_independent_one():
    """The path certifies every level it keeps: an independent certify of each kept state agrees."""
    from solvers.stability import certify

    problem = weak_column(0.2)
    result = newton.solve(problem)
    states = result.stats["path_states"]
    verdicts = [certify(problem, u, estimate_eigenvalue=False).stable for u in states]
    assert all(verdicts)  # every level's state, snapped where it had to, is stable
    # the unstable straight state at full load is called unstable by both routes
    straight = newton.solve(problem, protocol="continuation")
    assert straight.stable is False and certify(problem, straight.displacements).stable is False
    assert result.stats["certificate_factorisations"] >= len(states)  # one certificate per level at least


def test_damped_dynamics_results_carry_a_certificate_too():
    scene = dn.load_case("three_support_top", material="weak", nelx=12, nely=6)
    res = dn.analyze(scene, chi=0.3, solver="fire", rate=1e-3)
    assert res.converged and res.stable is True and res.protocol == "ramp"
    assert res.certificate.method in ("cholesky-shift", "ldlt")


@pytest.fixture(scope="module")
def uncut_45x15():
    """(scene, path) of the 45 × 15 scene above, uniform χ = 0.3, without leash_iterations."""
    scene = dn.load_case("three_support_top", material="weak", nelx=45, nely=15)
    return scene, dn.analyze(scene, chi=0.3, estimate_eigenvalue=False, leash_iterations=0)


def test_a_crawling_increment_cut_by_leash_iterations_ends_in_the_same_state(uncut_45x15):
    """leash_iterations: a leashed increment that has not converged in that many iterations is cut
    in half, like one that left the branch. On the 45 × 15 scene above Newton crawls from the
    predictor for up to tens of iterations before the leash stops it; cut after 8, the path ends in
    the same state with the same snaps, in fewer iterations (512 against 588; 474 with the allowance
    fixed at 8, before it doubled at each cut; 505 against 552 at acceptable_rtol 1e-8). The snaps
    are located to locate_tolerance from differently split increments, so the same loss of
    stability can end in neighbouring brackets (the second at λ 0.601562 against 0.603125 at
    acceptable_rtol 1e-8): within twice the tolerance."""
    scene, plain = uncut_45x15
    cut = dn.analyze(scene, chi=0.3, estimate_eigenvalue=False, leash_iterations=8)
    assert cut.converged and cut.stable is True
    np.testing.assert_allclose(cut.displacements, plain.displacements, rtol=0, atol=1e-9)
    assert [e.kind for e in cut.events] == [e.kind for e in plain.events]
    tolerance = newton.NewtonOptions().locate_tolerance
    assert all(abs(c.load_factor - p.load_factor) <= 2 * tolerance for c, p in zip(cut.events, plain.events))
    assert cut.stats["increment_failures"]["crawled"] > 0 and cut.iterations < 0.95 * plain.iterations


def test_each_cut_for_leash_iterations_doubles_the_allowance_for_the_rest_of_the_path(uncut_45x15):
    """Where increments converge slowly on their branch a fixed allowance would cut every one of
    them in half down to locate_tolerance (doubly_fixed_beam weak, OC step 10: 113 s and still
    at λ 0.55 against 36.5 s without the cuts; benchmarks/README.md). Doubled at each cut, an
    allowance of 1 iteration is cut at most 8 times (1, 2, ..., 128 < max_increment_iterations)
    and the path ends in the same state."""
    scene, plain = uncut_45x15
    cut = dn.analyze(scene, chi=0.3, estimate_eigenvalue=False, leash_iterations=1)
    assert cut.converged and cut.stable is True
    assert 1 <= cut.stats["increment_failures"]["crawled"] <= 8
    np.testing.assert_allclose(cut.displacements, plain.displacements, rtol=0, atol=1e-9)


def test_bad_path_options_are_named():
    problem = von_mises_truss()
    with pytest.raises(ValueError, match="protocol = 'quasi'"):
        newton.solve(problem, protocol="quasi")
    with pytest.raises(ValueError, match="level_rtol"):
        newton.solve(problem, level_rtol=0.0)
    with pytest.raises(ValueError, match="warm_start is a full-load continuation"):
        newton.solve(problem, warm_start=np.zeros(problem.n_dofs))
    with pytest.raises(ValueError, match=r"warm_path must be \(40, 8\)"):
        newton.solve(problem, warm_path=np.zeros((3, 8)))
    with pytest.raises(ValueError, match="abort_off_branch"):
        newton.solve(problem, abort_off_branch="yes")
    with pytest.raises(ValueError, match="warm_final_first"):
        newton.solve(problem, warm_final_first="yes")
    with pytest.raises(ValueError, match="shift_cg"):
        newton.solve(problem, shift_cg=1)
    with pytest.raises(ValueError, match="leash_iterations = -1"):
        newton.solve(problem, leash_iterations=-1)


@pytest.mark.parametrize("case, material", [("three_support_top", "weak"), ("three_support_settlement", "weak")])
def test_the_optimisers_reported_state_is_its_final_designs_path_from_rest(case, material):
    """Whether the OC steps are warm-started level by level (``warm_path``, the default) or loaded
    from rest, the reported final state is loaded from rest: the final design's own quasi-static
    path, bit for bit; only the warm run's steps start from the previous design's states."""
    scene = dn.load_case(case, material=material, nelx=30, nely=12)
    for warm_path in (True, False):
        step_warm_levels = []
        opt = dn.optimize(scene.with_overrides(warm_path=warm_path), progress=False, max_steps=6,
                          callback=lambda step: step_warm_levels.append(step.equilibrium.stats["warm_levels"]))
        cold = dn.analyze(scene, chi=opt.chi)
        assert (max(step_warm_levels) > 0) is warm_path and step_warm_levels[0] == 0
        assert opt.equilibrium.stats["warm_levels"] == 0 and opt.equilibrium.stable is True
        assert opt.equilibrium.energy == cold.energy and len(opt.equilibrium.events) == len(cold.events)


def test_the_optimisers_last_level_first_changes_the_cost_not_the_states():
    """three_support_top weak at 30 × 12, four OC steps: after the first (from rest, every level)
    each step's last level alone is certified stable (history column ``levels`` = 1), and every
    step's objective is the whole warm path's (``warm_final_first = false``), bit for bit: on these
    steps the whole path keeps its warm start to the last level."""
    scene = dn.load_case("three_support_top", material="weak", nelx=30, nely=12)
    first = dn.optimize(scene, progress=False, max_steps=4)
    every = dn.optimize(scene, progress=False, max_steps=4, warm_final_first=False)
    assert [r["levels"] for r in first.history] == [40, 1, 1, 1]
    assert [r["levels"] for r in every.history] == [40] * 4
    assert [r["objective"] for r in first.history] == [r["objective"] for r in every.history]
    assert np.array_equal(first.chi, every.chi)
    assert sum(r["factorisations"] for r in first.history[1:]) < sum(r["factorisations"] for r in every.history[1:]) / 5


@pytest.mark.xfail(strict=True, reason="issue 10: a warm path can settle off the design's own path (README, "
                                       "'Which equilibrium')")
def test_a_warm_path_ends_where_the_designs_own_path_does():
    """doubly_fixed_beam weak_t at 30 × 11: the design after 3 OC steps whose analyses solved every
    level (``warm_final_first = false``; with the last level first the optimiser's second step ends
    in another state, and its third design has no such gap) analysed on the path warm-started from
    the third step's level states (as a fourth OC step would be) and from rest. From rest the path
    gives U 0.0776812 kN·mm at increments 0.025, 0.0125 and 0.00625 alike; the warm path (its last
    level alone gives no certified state, then two warm levels fail at λ 0.725, the rest loaded from the warm
    branch's states) ends 0.4 % higher, 0.48 mm away, without a snap on either: another stable state."""
    scene = dn.load_case("doubly_fixed_beam", material="weak_t", nelx=30, nely=11, warm_path=True)  # its file: from rest
    steps = []
    opt = dn.optimize(scene, progress=False, max_steps=3, callback=steps.append, warm_final_first=False)
    warm = dn.analyze(scene, chi=opt.chi, warm_path=steps[-1].equilibrium.stats["path_states"])
    cold = dn.analyze(scene, chi=opt.chi)
    assert warm.stats["warm_levels"] > 0 and warm.stable is cold.stable is True
    assert cold.energy == pytest.approx(0.0776812, rel=1e-6)
    assert warm.energy == pytest.approx(cold.energy, rel=1e-10)
