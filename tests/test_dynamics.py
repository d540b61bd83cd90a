"""Damped-dynamics solvers (quick-min, FIRE): step rules, protocol, stop reasons, accuracy.

Reference equilibria come from the sparse Newton solver at rtol = 1e-12 (it agrees with an
L-BFGS + finite-difference-Newton minimiser to ~1e-13 in energy on these cases).

Observed relative energy error |U − U_newton| / U_newton against etol (paper's dt = 0.02,
dmax = 0.02, m = 1, rate = 1e-4, average = 10), on the 12 × 6 lattices built below:

    case                          solver     etol 1e-6   1e-8      1e-10
    weak, imposed y = −0.004 mm   quick-min  4.0e-5      2.3e-7    7.5e-9
                                  FIRE       2.8e-7      2.8e-7    2.3e-9
    weak, imposed y = −0.02 mm    quick-min  1.1e-4      7.0e-7    6.3e-9
                                  FIRE       4.1e-7      1.4e-8    1.8e-11
    lin, force 0.05 kN            quick-min  1.2e-3      1.0e-5    1.0e-7
                                  FIRE       5.2e-6      6.7e-9    9.6e-9
    weak, force 0.02 kN           quick-min  1.3e-3      1.3e-5    1.2e-7
                                  FIRE       3.5e-6      3.5e-6    6.5e-9

So quick-min's energy error is ≈ 20–110 × etol under imposed displacements and ≈ 1000 × etol
under force control (the criterion measures per-step change; quick-min creeps toward the
minimum over ~10^3–10^4 steps, so the remaining error is that many per-step changes).
FIRE's error is smaller but not monotone in etol: it can stop at the first eligible block
(the same step for etol 1e-6 and 1e-8 above), because its per-step energy change is tiny
right after the ramp. The bounds asserted below are these observations with a margin of ~3.

Under imposed displacements U is stationary at the equilibrium, so displacements and the
reaction are only as good as sqrt(energy error): at the paper's etol = 1e-8, quick-min's
energy is within 7e-7 but its reaction within 1.8e-3 (2.2 × sqrt) on the weak case.
"""
from __future__ import annotations

import numpy as np
import pytest

from deto_newton.lattice import build_lattice
from deto_newton.potentials import get_potential
from deto_newton.sensitivity import bond_penalty
from solvers import fire, newton, quickmin
from solvers.bonds import residual, strain_energy
from solvers.dynamics import EnergyMonitor, Progress, Ramp, capped_step
from solvers.forcefield import ForceField
from solvers.fire import Fire, FireOptions
from solvers.problem import EquilibriumProblem
from solvers.quickmin import QuickMin

SOLVERS = {"quickmin": quickmin, "fire": fire}
CHI, P = 0.5, 2.0  # uniform design and penalty exponent: κ = χ⁴ on every bond


def uniform_kappa(lat):
    return bond_penalty(np.full(lat.n_particles, CHI), lat.bonds, P)


def weak_displacement_case(target_mm=0.02, nelx=12, nely=6, material="weak", targets=None):
    """Bottom corners pinned; top-row particles within 1 mm of the centre: x fixed, y imposed −target."""
    lat = build_lattice(nelx, nely)
    top = lat.in_rows(-1)
    xs = lat.positions[top, 0]
    plate = top[np.abs(xs - xs.mean()) <= 1.0]
    bottom = lat.in_rows(0)
    corners = np.array([bottom[0], bottom[-1]])
    fixed = np.sort(np.r_[2 * corners, 2 * corners + 1, 2 * plate])
    prescribed = np.full(len(plate), -target_mm) if targets is None else np.asarray(targets, float)
    return EquilibriumProblem(
        lat.positions, lat.bonds, lat.rest_lengths, uniform_kappa(lat), get_potential(material),
        fixed_dofs=fixed, prescribed_dofs=2 * plate + 1, prescribed_mm=prescribed,
    )


def force_case(load_kN=0.05, material="lin", nelx=12, nely=6, geometric_nonlinearity=True):
    """Bottom-left pinned, bottom-right y fixed, a downward load on the top-middle particle."""
    lat = build_lattice(nelx, nely)
    top = lat.in_rows(-1)
    xs = lat.positions[top, 0]
    loaded = top[np.argmin(np.abs(xs - xs.mean()))]
    bottom = lat.in_rows(0)
    forces = np.zeros(2 * lat.n_particles)
    forces[2 * loaded + 1] = -load_kN
    return EquilibriumProblem(
        lat.positions, lat.bonds, lat.rest_lengths, uniform_kappa(lat), get_potential(material),
        fixed_dofs=[2 * bottom[0], 2 * bottom[0] + 1, 2 * bottom[-1] + 1], applied_forces=forces,
        geometric_nonlinearity=geometric_nonlinearity,
    )


def single_bond(force_kN=0.1, k0=100.0):
    """Particle 0 pinned, particle 1 free along the bond (x) and pulled by force_kN."""
    return EquilibriumProblem(
        np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0, 1]]), np.array([1.0]), np.array([1.0]),
        get_potential("lin", k0=k0), fixed_dofs=[0, 1, 3], applied_forces=np.array([0.0, 0.0, force_kN, 0.0]),
    )


_REFERENCES = {}


def reference(key, problem):
    if key not in _REFERENCES:
        res = newton.solve(problem, rtol=1e-12)
        assert res.converged, res.reason
        _REFERENCES[key] = res
    return _REFERENCES[key]


def relative_energy_error(res, ref):
    return abs(res.energy - ref.energy) / ref.energy


# --- shared pieces ------------------------------------------------------------------------


@pytest.mark.parametrize("accumulate", ["sparse", "bincount"])
@pytest.mark.parametrize("geometric_nonlinearity", [True, False])
def test_force_field_matches_bonds_module(accumulate, geometric_nonlinearity):
    base = weak_displacement_case()
    problem = EquilibriumProblem(
        base.positions, base.bonds, base.rest_lengths, base.kappa, base.potential, fixed_dofs=base.fixed_dofs,
        prescribed_dofs=base.prescribed_dofs, prescribed_mm=base.prescribed_mm,
        applied_forces=np.random.default_rng(2).normal(size=base.n_dofs) * 1e-3,
        geometric_nonlinearity=geometric_nonlinearity, grounding_stiffness=0.3,
    )
    u = np.random.default_rng(1).normal(size=problem.n_dofs) * 2e-3
    force, energy = ForceField.build(problem, accumulate).evaluate(u, with_energy=True)
    expected = -residual(problem, u)
    expected[problem.constrained_dofs] = 0.0
    np.testing.assert_allclose(force, expected, rtol=0, atol=1e-13)
    assert energy == pytest.approx(strain_energy(problem, u), rel=1e-13)
    assert np.isnan(ForceField.build(problem, accumulate).evaluate(u)[1])  # energy only on request


def test_ramp_moves_each_dof_at_rate_and_lands_on_its_target():
    ramp = Ramp(np.array([1, 3]), np.array([-0.004, 0.002]), rate=1e-4)
    u = np.zeros(4)
    ramp.start(u, 0.0)
    for _ in range(1000):  # 1000 × 0.02 µs × 1e-4 mm/µs = 0.002 mm
        ramp.advance(u, 0.02)
    assert u[3] == 0.002 and not ramp.reached  # the smaller target is reached first, exactly
    assert u[1] == pytest.approx(-0.002, rel=1e-12)
    for _ in range(1001):
        ramp.advance(u, 0.02)
    assert ramp.reached and u[1] == -0.004 and u[3] == 0.002
    assert u[0] == 0.0 and u[2] == 0.0


def test_capped_step_and_energy_monitor():
    assert capped_step(0.02, 0.5, 0.02) == 0.02
    assert capped_step(0.02, 2.0, 0.02) == pytest.approx(0.01)
    assert capped_step(0.02, 0.0, 0.02) == 0.02
    monitor = EnergyMonitor(average=3)
    assert monitor.add(1.0) is None  # the first energy only sets U_prev
    assert monitor.add(1.1) is None and monitor.add(1.1) is None
    assert monitor.add(1.21) == pytest.approx((0.1 + 0.0 + 0.1) / 3)
    zero = EnergyMonitor(average=1)
    zero.add(0.0)
    assert zero.add(0.0) == 0.0  # nothing loaded: no change


# --- step rules on tiny systems ----------------------------------------------------------


def test_quickmin_step_rules():
    qm = QuickMin(dt=0.1, dmax=1.0, mass=2.0)
    # v·F < 0: velocity reset, no move, then v = dt F / m
    state = qm.init(2)
    state.velocity[:] = [1.0, 0.0]
    u, f = np.zeros(2), np.array([-1.0, 0.5])
    report = qm.step(state, u, f, float(f @ f))
    assert report.velocity_reset and report.dt_us == 0.1
    np.testing.assert_array_equal(u, [0.0, 0.0])
    np.testing.assert_allclose(state.velocity, 0.1 * f / 2.0)
    # v·F > 0: v projected on F, x += dt v, v += dt F / m
    state.velocity[:] = [1.0, 1.0]
    f = np.array([2.0, 0.0])
    report = qm.step(state, u, f, float(f @ f))
    assert not report.velocity_reset
    np.testing.assert_allclose(u, [0.1, 0.0])
    np.testing.assert_allclose(state.velocity, [1.0 + 0.1, 0.0])
    # the d_max cap shortens the step: max|v| = 10 → dt' = 0.05 and the move is exactly dmax
    capped = QuickMin(dt=0.1, dmax=0.5, mass=1.0)
    state = capped.init(2)
    state.velocity[:] = [10.0, 0.0]
    u, f = np.zeros(2), np.array([1.0, 0.0])
    assert capped.step(state, u, f, 1.0).dt_us == pytest.approx(0.05)
    np.testing.assert_allclose(u, [0.5, 0.0])
    np.testing.assert_allclose(state.velocity, [10.05, 0.0])


def test_fire_step_rules():
    problem = single_bond()
    field = ForceField.build(problem)
    integrator = Fire.from_options(FireOptions(dt=0.02, dt_max=0.2, dt_min=0.0004, delay=2, dmax=1.0), mass=1.0)
    state = integrator.init(4)
    u = np.zeros(4)
    u[2] = 2e-3  # stretched to twice the equilibrium elongation: force −0.1 kN along x
    # uphill (P < 0) after the initial delay: half step back, v = 0, dt halved, alpha reset
    state.steps, state.last_dt, state.dt, state.alpha = 10, 0.02, 0.04, 0.1
    state.velocity[2] = 1.0
    force, _ = field.evaluate(u)
    report = integrator.step(state, u, force, float(force @ force), field)
    assert report.velocity_reset and state.dt == pytest.approx(0.02) and state.alpha == 0.25
    back = 2e-3 - 0.5 * 0.02 * 1.0  # now compressed: the force pushes back out
    force_back = -100.0 * (back - 1e-3)
    assert state.velocity[2] == pytest.approx(0.02 * force_back)  # restart from rest with F at x − ½dt v
    assert u[2] == pytest.approx(back + 0.02 * 0.02 * force_back)
    assert state.extra_force_evaluations == 1
    # downhill (P > 0) more than `delay` steps after the last uphill one: dt grows, alpha shrinks, v mixed
    state.steps, state.last_negative, state.dt, state.alpha = 20, 10, 0.19, 0.2
    v = np.array([0.0, 0.0, -0.3, 0.0])
    state.velocity[:] = v
    u[:] = [0.0, 0.0, 2e-3, 0.0]  # force −0.1 kN: P = F·v > 0
    force, _ = field.evaluate(u)
    x0 = u[2]
    integrator.step(state, u, force, float(force @ force), field)
    assert state.dt == 0.2 and state.alpha == pytest.approx(0.2 * 0.99)  # capped at dt_max
    v_new = v[2] + 0.2 * force[2]  # semi-implicit: velocity first, then mixing, then position
    v_new = (1 - 0.2) * v_new + 0.2 * abs(v[2]) * np.sign(force[2])
    assert state.velocity[2] == pytest.approx(v_new)
    assert u[2] == pytest.approx(x0 + 0.2 * v_new)


# --- single bond: δ = f / k0 -------------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_single_lin_bond_under_force_converges_to_f_over_k0(name):
    # With one DOF, quick-min's velocity resets recur every 8 steps (then every 2–3 at
    # round-off), so the energy criterion's 10-step wait after a reset never ends: the
    # force criterion stops it.
    res = SOLVERS[name].solve(single_bond(0.1, k0=100.0), etol=None, ftol=1e-12)
    assert res.converged and res.reason == "converged" and res.stats["criterion"] == "ftol"
    assert res.elongations[0] == pytest.approx(0.1 / 100.0, rel=1e-9)
    assert res.stats["velocity_resets"] > 0


def test_quickmin_energy_criterion_never_fires_on_one_dof():
    res = quickmin.solve(single_bond(), max_steps=2000)
    assert res.reason == "max-steps" and not res.converged
    assert res.elongations[0] == pytest.approx(1e-3, rel=1e-12)  # there all the same


# --- accuracy against Newton -------------------------------------------------------------

# (solver, case, etol) -> bound on the relative energy error: ~3 × the observed errors above
ENERGY_BOUNDS = {
    ("quickmin", "weak-disp", 1e-6): 3e-4, ("quickmin", "weak-disp", 1e-8): 2e-6,
    ("quickmin", "weak-disp", 1e-10): 2e-8,
    ("fire", "weak-disp", 1e-6): 1.5e-6, ("fire", "weak-disp", 1e-8): 5e-8, ("fire", "weak-disp", 1e-10): 1e-9,
    ("quickmin", "lin-force", 1e-6): 4e-3, ("quickmin", "lin-force", 1e-8): 3e-5,
    ("quickmin", "lin-force", 1e-10): 3e-7,
    ("fire", "lin-force", 1e-6): 2e-5, ("fire", "lin-force", 1e-8): 3e-8, ("fire", "lin-force", 1e-10): 3e-8,
}
CASES = {"weak-disp": weak_displacement_case, "lin-force": force_case}


@pytest.mark.parametrize("solver, case, etol", list(ENERGY_BOUNDS))
def test_energy_error_against_newton_at_the_paper_parameters(solver, case, etol):
    problem = CASES[case]()
    ref = reference(case, problem)
    res = SOLVERS[solver].solve(problem, etol=etol)
    assert res.converged and res.reason == "converged" and res.stats["criterion"] == "etol"
    error = relative_energy_error(res, ref)
    assert error < ENERGY_BOUNDS[(solver, case, etol)]
    # Under imposed displacements U is stationary at equilibrium, so the energy error is
    # quadratic in the displacement error: displacements and reactions are only good to
    # ~sqrt(energy error): observed max |Δu| / max |u| ≈ 0.7–0.85 × sqrt and reaction
    # error ≈ 2.2–2.7 × sqrt. Under force control they are better (|Δu|/|u| ≈ 0.6 × error).
    scale = np.max(np.abs(ref.displacements))
    assert np.max(np.abs(res.displacements - ref.displacements)) < 3 * np.sqrt(error) * scale
    assert res.reaction == pytest.approx(ref.reaction, rel=6 * np.sqrt(error))


def test_quickmin_with_the_paper_parameters_converges_on_a_weak_case():
    problem = weak_displacement_case(0.02)  # deep in the weak range: aδ up to ~2
    res = quickmin.solve(problem)  # dt 0.02, dmax 0.02, m 1, etol 1e-8, rate 1e-4, average 10
    ref = reference("weak-disp", problem)
    assert res.converged and res.reason == "converged"
    error = relative_energy_error(res, ref)
    assert error < 2e-6  # observed 7e-7
    assert res.reaction == pytest.approx(ref.reaction, rel=6 * np.sqrt(error))  # observed 1.8e-3
    stats = res.stats
    assert stats["ramp_steps"] == 10_000  # 0.02 mm / (1e-4 mm/µs × 0.02 µs)
    assert res.iterations > stats["ramp_steps"] and stats["simulated_time_us"] == pytest.approx(0.02 * res.iterations)
    assert res.seconds > 0 and stats["velocity_resets"] >= 0 and stats["solver"] == "quickmin"
    assert res.force_evaluations == res.iterations + 1 and res.factorisations == 0  # one evaluation per step
    u = res.displacements.ravel()
    assert np.all(u[problem.fixed_dofs] == 0.0)  # fixed DOFs never move
    assert np.array_equal(u[problem.prescribed_dofs], problem.prescribed_mm)  # exactly at target
    assert np.max(np.abs(u[problem.free_dofs])) > 0


@pytest.mark.parametrize("name", SOLVERS)
def test_prescribed_dofs_with_different_targets_end_exactly_on_them(name):
    base = weak_displacement_case()
    targets = -np.linspace(0.004, 0.008, len(base.prescribed_dofs))
    problem = weak_displacement_case(targets=targets)
    res = SOLVERS[name].solve(problem, rate=1e-3)
    assert res.converged
    u = res.displacements.ravel()
    assert np.array_equal(u[problem.prescribed_dofs], targets)
    assert np.all(u[problem.fixed_dofs] == 0.0)
    assert res.energy == pytest.approx(newton.solve(problem, rtol=1e-12).energy, rel=1e-5)


def test_fire_needs_fewer_steps_than_quickmin_for_the_same_accuracy_under_force_control():
    problem = force_case()
    ref = reference("lin-force", problem)
    runs = {name: solver.solve(problem, etol=None, ftol=1e-9) for name, solver in SOLVERS.items()}
    assert all(r.converged and r.stats["criterion"] == "ftol" for r in runs.values())
    errors = {name: relative_energy_error(r, ref) for name, r in runs.items()}
    assert errors["fire"] <= errors["quickmin"] < 1e-5  # observed 3e-7 and 1.7e-6
    assert runs["fire"].iterations * 5 < runs["quickmin"].iterations  # observed 513 vs 11,097


def test_fire_agrees_with_newton_without_geometric_nonlinearity():
    problem = force_case(material="weak", load_kN=0.02, geometric_nonlinearity=False)
    ref = newton.solve(problem, rtol=1e-12)
    res = fire.solve(problem, etol=1e-10)
    assert res.converged and relative_energy_error(res, ref) < 1e-6


# --- stop reasons ------------------------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_a_ramp_that_cannot_reach_its_target_stops_with_max_steps(name):
    problem = weak_displacement_case(0.02)
    res = SOLVERS[name].solve(problem, rate=1e-6, max_steps=500)
    assert not res.converged and res.reason == "max-steps" and res.iterations == 500
    assert res.stats["ramp_steps"] is None and 0 < res.stats["load_factor"] < 1
    imposed = res.displacements.ravel()[problem.prescribed_dofs]
    assert np.all(np.abs(imposed) < 0.02) and np.all(imposed < 0)


@pytest.mark.parametrize("name", SOLVERS)
def test_blow_up_stops_with_non_finite_and_returns_the_last_finite_state(name):
    problem = weak_displacement_case(0.02, material="stiff")
    res = SOLVERS[name].solve(problem, dt=5.0, dmax=10.0, rate=1e-2, max_steps=10_000)
    assert not res.converged and res.reason == "non-finite"
    assert np.all(np.isfinite(res.displacements)) and np.isfinite(res.energy)


def test_unknown_options_are_rejected_by_name():
    with pytest.raises(TypeError, match=r"'dtt'.*'foo'"):
        quickmin.solve(single_bond(), dtt=0.1, foo=1)
    with pytest.raises(TypeError, match="'alpha'"):
        fire.solve(single_bond(), alpha=0.1)


@pytest.mark.parametrize("bad", [dict(dt=0.0), dict(dmax=-1.0), dict(rate=0.0), dict(initial_load_factor=1.5),
                                 dict(average=0)])
def test_invalid_parameters_raise(bad):
    with pytest.raises(ValueError):
        quickmin.solve(single_bond(), **bad)


def test_zero_load_converges_at_zero_energy():
    problem = single_bond(0.0)
    for solver in SOLVERS.values():
        res = solver.solve(problem)
        assert res.converged and res.energy == 0.0 and res.iterations <= 20


# --- monitor, path, continuation --------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_callback_reports_progress(name):
    seen = []
    res = SOLVERS[name].solve(weak_displacement_case(0.004), rate=1e-3, callback=seen.append, callback_every=50)
    assert res.converged
    assert all(isinstance(p, Progress) for p in seen)
    assert [p.step for p in seen[:3]] == [0, 50, 100] and seen[-1].step == res.iterations
    assert seen[-1].load_factor == 1.0 and np.isfinite(seen[-1].energy) and isinstance(seen[-1].line(), str)


def test_trace_path_records_the_ramp():
    problem = weak_displacement_case(0.004)
    res = fire.solve(problem, rate=1e-3, trace_path=True)
    path = res.path
    assert path is not None and len(path.load_factor) >= 10
    assert np.all(np.diff(path.displacement_mm) >= 0) and path.displacement_mm[0] == 0.0
    assert path.displacement_mm[-1] == pytest.approx(0.004) and path.load_factor[-1] == 1.0
    assert path.energy[-1] == pytest.approx(res.energy) and path.reaction_kN[-1] == pytest.approx(res.reaction)
    assert np.all(path.reaction_kN[1:] > 0)  # the structure resists the imposed motion


def test_fire_continues_from_a_given_state_and_load():
    problem = weak_displacement_case(0.02)
    ref = reference("weak-disp", problem)
    # from the equilibrium itself: stops after the first blocks, where it was
    res = fire.solve(problem, initial_displacements=ref.displacements, initial_load_factor=1.0)
    assert res.converged and res.iterations <= 50 and res.stats["ramp_steps"] == 0
    assert relative_energy_error(res, ref) < 1e-9
    # from the half-load equilibrium: ramps only the remaining half
    half = EquilibriumProblem(problem.positions, problem.bonds, problem.rest_lengths, problem.kappa,
                              problem.potential, fixed_dofs=problem.fixed_dofs,
                              prescribed_dofs=problem.prescribed_dofs, prescribed_mm=0.5 * problem.prescribed_mm)
    u_half = newton.solve(half, rtol=1e-12).displacements
    res = fire.solve(problem, etol=1e-10, initial_displacements=u_half, initial_load_factor=0.5)
    full = fire.solve(problem, etol=1e-10)
    assert res.converged and relative_energy_error(res, ref) < 1e-8
    assert res.stats["simulated_time_us"] < full.stats["simulated_time_us"]


def test_bincount_and_sparse_accumulation_give_the_same_run():
    problem = weak_displacement_case(0.004)
    a = quickmin.solve(problem, accumulate="sparse")
    b = quickmin.solve(problem, accumulate="bincount")
    # the sums differ in the last bit, which can shift the stop by a few blocks of 10 steps
    assert abs(a.iterations - b.iterations) <= 0.05 * a.iterations
    assert a.energy == pytest.approx(b.energy, rel=1e-6)


def test_fire_stops_after_too_many_consecutive_uphill_steps():
    # the very first step has v = 0, so F·v = 0 counts as uphill (as in LAMMPS)
    res = fire.solve(weak_displacement_case(0.004), max_uphill=0)
    assert not res.converged and res.reason == "max-uphill" and res.iterations == 1
