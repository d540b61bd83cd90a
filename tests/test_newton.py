"""Sparse Newton equilibrium (solvers.newton) against closed forms, and its hard cases."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deto_newton.analysis import describe_equilibrium
from deto_newton.lattice import build_lattice
from deto_newton.potentials import get_potential, potential_names
from deto_newton.sensitivity import bond_penalty
from solvers import assembly, newton
from solvers.bonds import residual
from solvers.problem import EquilibriumProblem

K0, A = 100.0, 400.0  # kN/mm, 1/mm
PLATEAU = K0 / A  # force scale of the bounded potentials, kN


def inverse_force(name, f):
    """δ with F(δ) = f for every potential (closed forms)."""
    x = f * A / K0
    return {"lin": f / K0, "weak": np.arctanh(x) / A, "weak_t": -np.log1p(-x) / A,
            "weak_c": np.log1p(x) / A, "stiff": np.arcsinh(x) / A}[name]


def chain(name, n_bonds, stretch_mm, geometric_nonlinearity=True, kappa=0.7):
    """Particles on the x axis 0..n·D, particle 0 pinned, the last one pulled to x + stretch, all y fixed."""
    x = np.arange(n_bonds + 1, dtype=float)
    positions = np.column_stack([x, np.zeros_like(x)])
    bonds = np.column_stack([np.arange(n_bonds), np.arange(1, n_bonds + 1)])
    fixed = np.r_[0, 2 * np.arange(n_bonds + 1) + 1]
    return EquilibriumProblem(
        positions=positions, bonds=bonds, rest_lengths=np.ones(n_bonds), kappa=np.full(n_bonds, kappa),
        potential=get_potential(name, K0, A), fixed_dofs=fixed, prescribed_dofs=[2 * n_bonds],
        prescribed_mm=[stretch_mm], geometric_nonlinearity=geometric_nonlinearity)


def assert_equilibrium(result, problem):
    """Converged, finite, and the free-DOF residual (recomputed independently) within tolerance."""
    assert result.converged, (result.reason, result.stats)
    assert result.reason == "converged"
    assert np.all(np.isfinite(result.displacements)) and np.isfinite(result.energy)
    r = residual(problem, result.displacements.ravel())[problem.free_dofs]
    s = result.stats
    assert np.max(np.abs(r)) <= s["tolerance"] * (1 + 1e-9)
    assert np.isclose(s["tolerance"], 1e-10 * s["force_scale"] + newton.default_atol(problem))


# --- closed forms --------------------------------------------------------------------------------

@pytest.mark.parametrize("geometric_nonlinearity", [True, False])
@pytest.mark.parametrize("stretch", [0.01, -0.01, 0.002, -0.002])
@pytest.mark.parametrize("name", potential_names())
def test_chain_under_imposed_stretch(name, stretch, geometric_nonlinearity):
    """n equal bonds in series share the imposed elongation: δ = Δ/n, E = n κ U(Δ/n), R = κ F(Δ/n)."""
    n, kappa = 4, 0.7
    problem = chain(name, n, stretch, geometric_nonlinearity, kappa)
    result = newton.solve(problem)
    assert_equilibrium(result, problem)
    pot = problem.potential
    assert np.allclose(result.elongations, stretch / n, rtol=1e-9, atol=1e-15)
    assert np.isclose(result.energy, n * kappa * pot.energy(stretch / n), rtol=1e-9)
    # reaction along the imposed motion: positive when resisting it
    assert np.isclose(result.reaction, np.sign(stretch) * kappa * pot.force(stretch / n), rtol=1e-8)
    assert np.allclose(result.displacements[:, 0], np.arange(n + 1) * stretch / n, rtol=1e-9, atol=1e-15)


@given(name=st.sampled_from(potential_names()), fraction=st.floats(-0.9, 0.9), kappa=st.floats(0.05, 1.0),
       geometric=st.booleans())
@settings(max_examples=60, deadline=None)
def test_single_bond_under_force_control(name, fraction, kappa, geometric):
    """Particle 1 pulled by f along the bond: δ = F⁻¹(f/κ); for the bounded sides |f| < κ k0/a."""
    f = fraction * kappa * PLATEAU
    problem = EquilibriumProblem(
        positions=[[0.0, 0.0], [1.0, 0.0]], bonds=[[0, 1]], rest_lengths=[1.0], kappa=[kappa],
        potential=get_potential(name, K0, A), fixed_dofs=[0, 1, 3], applied_forces=[0, 0, f, 0],
        geometric_nonlinearity=geometric)
    result = newton.solve(problem)
    assert_equilibrium(result, problem)
    expected = inverse_force(name, f / kappa)
    # tiny loads converge to the absolute floor (round-off of the forces), not to rtol
    force_tol = max(2e-10 * abs(f), 2 * result.stats["tolerance"])
    stiffness = kappa * problem.potential.stiffness(expected)
    assert abs(result.bond_forces[0] - f) <= force_tol
    assert abs(result.elongations[0] - expected) <= force_tol / stiffness + 1e-12 * abs(expected)


@pytest.mark.parametrize("name", ["lin", "weak"])
@pytest.mark.parametrize("geometric_nonlinearity", [True, False])
def test_uniaxial_stress_gives_the_triangular_lattice_modulus(name, geometric_nonlinearity):
    """Stretch a block in x by ε (u_x = ε x on the outermost particle of every row, y free): the
    horizontal bonds carry the load, E·t = 2 k0/√3, ν = 1/3, and the energy is ½ E t ε² per
    horizontal-bond cell of area (√3/2) D²."""
    eps = 1e-5  # aδ = 0.004: linear range of weak as well
    lat = build_lattice(20, 20)
    ends = np.concatenate([lat.outermost("left"), lat.outermost("right")])
    x = lat.positions[:, 0]
    problem = EquilibriumProblem(
        positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths, kappa=np.ones(lat.n_bonds),
        potential=get_potential(name, K0, A), fixed_dofs=[1], prescribed_dofs=2 * ends,
        prescribed_mm=eps * x[ends], geometric_nonlinearity=geometric_nonlinearity)
    result = newton.solve(problem)
    assert_equilibrium(result, problem)
    if name == "lin" and not geometric_nonlinearity:
        assert result.factorisations == 1
    e_t = 2 * K0 / np.sqrt(3)
    height = lat.nely * np.sqrt(3) / 2  # rows × row spacing (D = 1)
    right = lat.outermost("right")
    reaction = result.reactions.reshape(-1, 2)[right, 0].sum()
    rtol = 1e-3 if name == "weak" or geometric_nonlinearity else 1e-9
    assert np.isclose(reaction, e_t * eps * height, rtol=rtol)
    # Poisson contraction: u_y = −ν ε y everywhere (the affine field is exact for this lattice)
    uy = result.displacements[:, 1]
    y = lat.positions[:, 1]
    slope = np.polyfit(y, uy, 1)[0]
    assert np.isclose(slope, -eps / 3, rtol=rtol)
    n_horizontal = int(np.sum(np.abs(lat.unit_vectors[:, 1]) < 1e-9))
    assert np.isclose(result.energy, 0.5 * e_t * eps**2 * n_horizontal * np.sqrt(3) / 2, rtol=2 * rtol)


def boundary(lat):
    return np.unique(np.concatenate([lat.outermost("left"), lat.outermost("right"), lat.in_rows(0),
                                     lat.in_rows(-1)]))


def affine_problem(lat, gradient, name="lin", geometric_nonlinearity=True):
    """u = (F − I) x imposed on every boundary particle, interior free."""
    ids = boundary(lat)
    u = lat.positions[ids] @ (np.asarray(gradient) - np.eye(2)).T
    dofs = np.column_stack([2 * ids, 2 * ids + 1]).ravel()
    return EquilibriumProblem(
        positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths, kappa=np.ones(lat.n_bonds),
        potential=get_potential(name, K0, A), prescribed_dofs=dofs, prescribed_mm=u.ravel(),
        geometric_nonlinearity=geometric_nonlinearity)


@pytest.mark.parametrize("name", ["lin", "weak", "stiff"])
def test_homogeneous_strain_interior_is_affine(name):
    """Uniaxial strain u = ε x on all boundary particles: every interior particle follows it, every bond
    stretches by δ = D n·ε·n (ε along x: δ = ε cos²θ)."""
    eps = 2e-4
    lat = build_lattice(12, 11)
    problem = affine_problem(lat, [[1 + eps, 0], [0, 1]], name)
    result = newton.solve(problem)
    assert_equilibrium(result, problem)
    assert np.allclose(result.displacements[:, 0], eps * lat.positions[:, 0], rtol=0, atol=1e-6 * eps)
    n = lat.unit_vectors
    assert np.allclose(result.elongations, eps * n[:, 0] ** 2, rtol=0, atol=1e-3 * eps)


@pytest.mark.parametrize("name", ["lin", "weak"])
def test_large_rigid_rotation_costs_no_energy_only_with_geometric_nonlinearity(name):
    theta = np.radians(60)
    rotation = [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
    lat = build_lattice(8, 7)
    on = affine_problem(lat, rotation, name, geometric_nonlinearity=True)
    # one full-load increment: the quasi-static path would interpolate the rotation's displacements
    # linearly in λ, a strained (shrunk) body on the way, and a weak one buckles there
    result = newton.solve(on, protocol="continuation")
    assert_equilibrium(result, on)
    assert result.energy <= 1e-20 * K0
    assert np.allclose(result.elongations, 0.0, atol=1e-10)
    expected = lat.positions @ (np.asarray(rotation) - np.eye(2)).T
    assert np.allclose(result.displacements, expected, atol=1e-9)
    # small-displacement theory sees (R − I) as the strain −½ I: every bond shortened by D/2
    off = affine_problem(lat, rotation, name, geometric_nonlinearity=False)
    result_off = newton.solve(off, protocol="continuation")
    assert_equilibrium(result_off, off)
    assert np.allclose(result_off.elongations, -0.5, atol=1e-8)
    pot = off.potential
    assert np.isclose(result_off.energy, lat.n_bonds * pot.energy(-0.5), rtol=1e-8)


def test_compressed_pair_buckles_to_zero_energy_and_names_the_soft_dof():
    """Three particles in a row, the ends pushed together by 2c, the middle one free: the straight state
    is an equilibrium but a saddle (transverse stiffness 2F/L < 0). Newton reports which DOF lost its
    stiffness; with escape_saddles it leaves along the negative curvature to the buckled minimum."""
    c = 0.05
    problem = EquilibriumProblem(
        positions=[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], bonds=[[0, 1], [1, 2]], rest_lengths=[1.0, 1.0],
        kappa=[1.0, 1.0], potential=get_potential("lin", K0, A), fixed_dofs=[0, 1, 5], prescribed_dofs=[4],
        prescribed_mm=[-2 * c])
    straight = newton.solve(problem, protocol="continuation")
    assert_equilibrium(straight, problem)
    assert np.allclose(straight.elongations, -c) and straight.displacements[1, 1] == 0
    assert straight.stats["final_tangent"] != "true"
    assert straight.stats["last_failed_dof"]["particle"] == 1
    assert straight.stats["last_failed_dof"]["direction"] == "y"
    assert straight.stable is False and straight.certificate.negative_eigenvalues == 1
    assert abs(straight.certificate.mode[3]) == 1.0  # the unstable mode: the middle particle sideways
    buckled = newton.solve(problem, escape_saddles=3, protocol="continuation")
    assert_equilibrium(buckled, problem)
    assert buckled.energy <= 1e-18 and buckled.stats["saddle_escapes"] >= 1
    assert np.isclose(abs(buckled.displacements[1, 1]), np.sqrt(1 - (1 - c) ** 2), rtol=1e-8)
    assert buckled.stats["final_tangent"] == "true"


# --- effects only where needed -------------------------------------------------------------------

def test_linear_problem_is_one_factorisation_and_one_solve(three_support_top):
    problem, _ = three_support_top(30, 10, "lin", geometric_nonlinearity=False)
    result = newton.solve(problem, linear_solver="cholmod")
    assert_equilibrium(result, problem)
    s = result.stats
    assert (result.factorisations, result.solves, result.iterations, s["increments"]) == (1, 1, 0, 1)
    assert s["criterion"] == "linear-solve"


def dense_linear_solution(problem):
    from solvers.assembly import block_coefficients, tangent_product
    from solvers.bonds import bond_state

    n = problem.n_dofs
    coefficients = block_coefficients(problem, bond_state(problem, np.zeros(n)))
    k = np.column_stack([tangent_product(problem, coefficients, e) for e in np.eye(n)])
    free, pres = problem.free_dofs, problem.prescribed_dofs
    u = np.zeros(n)
    u[pres] = problem.prescribed_mm
    u[free] = np.linalg.solve(k[np.ix_(free, free)], problem.applied_forces[free] - k[np.ix_(free, pres)] @ u[pres])
    return u


def test_linear_problem_matches_a_dense_solve(three_support_top):
    problem, _ = three_support_top(12, 6, "lin", chi=0.6, geometric_nonlinearity=False)
    result = newton.solve(problem)
    assert np.allclose(result.displacements.ravel(), dense_linear_solution(problem), rtol=0, atol=1e-12)


def test_singular_linear_problem_names_the_floating_particle():
    problem = EquilibriumProblem(
        positions=[[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]], bonds=[[0, 1]], rest_lengths=[1.0], kappa=[1.0],
        potential=get_potential("lin"), fixed_dofs=[0, 1, 3], applied_forces=[0, 0, 0.1, 0, 0.2, 0],
        geometric_nonlinearity=False)
    result = newton.solve(problem)
    assert not result.converged and result.reason == "singular-tangent"
    assert result.stats["last_failed_dof"]["particle"] == 2
    assert np.all(np.isfinite(result.displacements))


def test_load_path_only_when_asked_and_at_the_requested_points(three_support_top):
    problem, _ = three_support_top(20, 8, "weak")
    plain = newton.solve(problem)
    assert plain.path is None
    traced = newton.solve(problem, trace_path=True, path_points=[0.0, 0.25, 0.5, 1.0])
    path = traced.path
    assert np.allclose(path.load_factor, [0.0, 0.25, 0.5, 1.0])
    assert np.allclose(path.displacement_mm, 0.4 * path.load_factor)
    assert path.reaction_kN[0] == 0 and np.all(np.diff(path.reaction_kN) > 0)
    assert np.isclose(path.energy[-1], traced.energy, rtol=1e-9)
    assert np.isclose(path.reaction_kN[-1], traced.reaction, rtol=1e-8)
    # the point at λ = 0.5 is the equilibrium of the half load
    half = newton.solve(three_support_top(20, 8, "weak", imposed_mm=-0.2)[0])
    assert np.isclose(path.energy[2], half.energy, rtol=1e-7)
    # without path_points: every converged increment, increments of at most 0.1
    every = newton.solve(problem, trace_path=True, initial_increment=0.25, grow=1.0, protocol="continuation")
    assert np.allclose(every.path.load_factor, np.linspace(0.1, 1.0, 10))
    assert np.isclose(every.energy, traced.energy, rtol=1e-8)
    # the quasi-static path records every load level of its grid
    levels = newton.solve(problem, trace_path=True, path_increment=0.125)
    assert np.allclose(levels.path.load_factor, np.linspace(0.125, 1.0, 8)) and levels.protocol == "path"


def test_linear_load_path_scales_without_extra_solves(three_support_top):
    problem, _ = three_support_top(20, 8, "lin", geometric_nonlinearity=False)
    result = newton.solve(problem, trace_path=True, path_points=[0.5, 1.0])
    assert result.factorisations == 1
    assert np.allclose(result.path.energy, [0.25 * result.energy, result.energy])
    assert np.allclose(result.path.reaction_kN, [0.5 * result.reaction, result.reaction])


# --- backends, warm starts, monitors, reasons ---------------------------------------------------

def test_cholmod_and_superlu_agree(three_support_top):
    problem, _ = three_support_top(30, 10, "weak")
    a = newton.solve(problem, linear_solver="cholmod")
    b = newton.solve(problem, linear_solver="superlu")
    assert_equilibrium(a, problem)
    assert_equilibrium(b, problem)
    assert b.stats["linear_solver"] == "superlu"
    assert np.allclose(a.displacements, b.displacements, rtol=0, atol=1e-9)
    assert np.isclose(a.energy, b.energy, rtol=1e-9)


def test_default_case_converges_to_1e_10_and_reuses_the_pattern(three_support_top):
    problem, scene = three_support_top()
    lat = scene.lattice
    workspace = assembly.Workspace(problem)
    result = newton.solve(problem, workspace=workspace, protocol="continuation")
    assert_equilibrium(result, problem)
    s = result.stats
    assert s["analyses"] == 1 and result.iterations <= 15
    assert result.reaction > 0 and result.energy > 0
    # weak bonds on their plateau under compression: some bonds are far past δ = 1/a
    assert np.min(result.elongations) < -5 / A
    # next design: same pattern, no new symbolic analysis; a warm start needs few factorisations
    chi = 0.3 + 0.01 * np.sin(lat.positions[:, 0] / 7.0)
    other = problem.with_kappa(bond_penalty(chi, lat.bonds, scene.optimization.p))
    warm = newton.solve(other, warm_start=result.displacements, workspace=workspace, protocol="continuation")
    cold = newton.solve(other, protocol="continuation")
    assert cold.stats["analyses"] == 1  # no workspace: its own pattern and symbolic analysis
    assert_equilibrium(warm, other)
    assert warm.stats["analyses"] == 0 and warm.stats["warm_start"] == "used"
    assert warm.factorisations < cold.factorisations
    assert np.isclose(warm.energy, cold.energy, rtol=1e-8)
    # re-solving the same design from its own solution: nothing to do
    again = newton.solve(problem, warm_start=result.displacements, workspace=workspace,
                         protocol="continuation")
    assert again.factorisations <= 1 and again.converged


def test_monitor_callback_and_log(capsys, three_support_top):
    problem, _ = three_support_top(20, 8, "weak")
    records = []
    result = newton.solve(problem, callback=records.append, log=True)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("newton inc")]
    assert len(records) == len(lines) == result.iterations > 0
    assert records[-1].relative_residual <= 1e-10
    for field in ("lambda", "rres", "step", "ls", "asm", "fac", "sol"):
        assert field in lines[0]
    stopped = newton.solve(problem, callback=lambda record: record.iteration >= 2)
    assert not stopped.converged and stopped.reason == "callback"


def test_reasons_when_giving_up_are_explicit_and_never_nan(three_support_top):
    problem, _ = three_support_top(20, 8, "weak_c", imposed_mm=-2.0)
    out = newton.solve(problem, max_iterations=3, fallback=None, protocol="continuation")
    assert not out.converged and out.reason == "max-iterations"
    assert out.stats["load_factor"] < 1 and np.all(np.isfinite(out.displacements))
    strict = newton.solve(problem, protocol="continuation", adaptive_increments=False, max_increment_iterations=2, stall_iterations=0,
                          fallback=None)
    assert not strict.converged and strict.reason == "max-increment-iterations"
    with pytest.raises(TypeError, match=r"unknown option.*'tolerance'"):
        newton.solve(problem, tolerance=1e-3)
    with pytest.raises(ValueError, match="rtol = -1"):
        newton.solve(problem, rtol=-1.0)


def test_an_unreachable_tolerance_is_accepted_at_round_off_and_says_so(three_support_top):
    problem, _ = three_support_top(16, 6, "weak")
    default = newton.solve(problem)
    assert default.stats["accepted_solves"] == 0 and default.stats["criterion"] == "relative-residual"
    below_round_off = dict(rtol=1e-20, atol=1e-30, fallback=None)
    accepted = newton.solve(problem, **below_round_off)
    assert accepted.converged and accepted.stats["criterion"] == "acceptable-residual"
    assert accepted.stats["accepted_solves"] >= 1
    assert accepted.stats["relative_residual"] <= 1e-8
    assert np.isclose(accepted.energy, default.energy, rtol=1e-12)
    assert np.isclose(accepted.reaction, default.reaction, rtol=1e-10)
    assert "; accepted at relative residual" in describe_equilibrium(accepted)
    assert "accepted" not in describe_equilibrium(default)
    strict = newton.solve(problem, acceptable_iterations=0, **below_round_off)
    assert not strict.converged and strict.stats["accepted_solves"] == 0
    with pytest.raises(ValueError, match="acceptable_rtol = 0.0 must be a finite number > 0"):
        newton.solve(problem, acceptable_rtol=0.0)
    with pytest.raises(ValueError, match="acceptable_iterations = -1 must be an integer >= 0"):
        newton.solve(problem, acceptable_iterations=-1)


# --- hard cases: each converges, or gives up with one named reason; never NaN ---------------------

@pytest.mark.parametrize("name", ["weak_c", "weak_t"])
def test_two_millimetre_imposed_displacement_converges(name, three_support_top):
    """Five times the case's imposed displacement, on the stiffening sides of weak_c and weak_t:
    Newton converges along the quasi-static path (weak_c in ~630 iterations, weak_t in ~1300,
    one snap each)."""
    problem, _ = three_support_top(30, 10, name, imposed_mm=-2.0)
    result = newton.solve(problem)
    assert np.all(np.isfinite(result.displacements)) and np.isfinite(result.energy)
    assert result.reason == "converged"
    assert_equilibrium(result, problem)
    assert result.reaction > 0


def test_void_everywhere_but_a_thin_solid_column(three_support_top):
    """χ = χ_min = 1e-3 (κ = 1e-12) everywhere except a column 4 particles wide from the plate to the
    centre support: the column carries the load (void particles have next to no stiffness)."""
    problem, scene = three_support_top(30, 10, "weak")
    lat = scene.lattice
    x = lat.positions[:, 0]
    centre = 0.5 * (x.min() + x.max())
    chi = np.where(np.abs(x - centre) <= 2.0, 1.0, 1e-3)
    solid = problem.with_kappa(bond_penalty(chi, lat.bonds, scene.optimization.p))
    result = newton.solve(solid)
    assert_equilibrium(result, solid)
    assert result.reaction > 0
    void = np.all(chi[lat.bonds] < 1, axis=1)
    assert np.sum(result.bond_energies[void]) < 1e-6 * result.energy


def island_problem(three_support_top, column_half_width, grounding):
    """χ_min everywhere but a solid column under the plate and a solid disc floating in the void,
    joined to the rest only by χ_min bonds (κ = 1e-6 to the void, 1e-12 inside it)."""
    problem, scene = three_support_top(40, 14, "weak", grounding=grounding)
    lat = scene.lattice
    x = lat.positions[:, 0]
    chi = np.where(np.linalg.norm(lat.positions - np.array([10.0, 5.0]), axis=1) <= 3.0, 1.0, 1e-3)
    chi[np.abs(x - 0.5 * x.max()) <= column_half_width] = 1.0
    return problem.with_kappa(bond_penalty(chi, lat.bonds, scene.optimization.p)), chi


@pytest.mark.parametrize("grounding", [0.0, 1e-6 * K0])
def test_solid_island_floating_in_void(grounding, three_support_top):
    island, chi = island_problem(three_support_top, 2.5, grounding)
    result = newton.solve(island)
    assert_equilibrium(result, island)
    assert result.reaction > 0


def test_slender_column_in_void_buckles_on_the_path_and_settles_stable(three_support_top):
    """Two particles wide, on the weak plateau in compression, braced only by κ = 1e-12 bonds: the
    quasi-static path finds the column's loss of stability, snaps it and settles into a certified
    stable buckled state (a full-load continuation gives up on it: max-iterations)."""
    island, _ = island_problem(three_support_top, 1.0, 0.0)
    result = newton.solve(island, fallback=None)
    assert result.converged and result.reason == "converged" and result.stable is True
    first, *later = result.events  # the buckling, then (at 0.2375) a fold of the buckled column
    assert first.kind == "unstable-branch" and 0.1 < first.load_factor < 0.4 and first.energy_released > 0
    assert all(e.kind == "fold" and e.load_factor > first.load_factor for e in later)
    continuation = newton.solve(island, protocol="continuation", max_iterations=150, fallback=None)
    assert not continuation.converged and continuation.reason == "max-iterations"
    assert np.all(np.isfinite(continuation.displacements)) and continuation.stats["load_factor"] < 1

@pytest.mark.parametrize("increment", [0.0125, 0.00625])
def test_slender_column_in_void_ends_in_one_state_at_every_increment(increment, three_support_top):
    """The same buckled column at finer increments. At 0.0125 a post-buckling level once crawled
    out of its Newton iterations (grey and void material on the plateau) and the path gave up
    (min-increment); such a level is now converged by L-BFGS and Newton from its predictor."""
    island, _ = island_problem(three_support_top, 1.0, 0.0)
    default = newton.solve(island, fallback=None)
    finer = newton.solve(island, fallback=None, path_increment=increment)
    assert finer.converged and finer.stable is True
    assert finer.energy == pytest.approx(default.energy, rel=1e-9)
    assert finer.reaction == pytest.approx(default.reaction, rel=1e-9)


def test_a_nudged_true_tangent_reaches_the_same_column_state_in_fewer_iterations(three_support_top):
    """The option nudge_true_tangent (solvers.newton.tangent._factor_nudged) on the buckling column:
    the same two events and end state as the projection ladder's at increment 0.0125, in about half
    the iterations. (At the default increment 0.025 it misses the column's small second fold and
    ends 9e-9 higher in U: one reason the option is off by default.) Both without leash_iterations,
    whose cuts of crawling increments take the ladder's spare iterations too (636 against 645)."""
    island, _ = island_problem(three_support_top, 1.0, 0.0)
    ladder = newton.solve(island, fallback=None, path_increment=0.0125, leash_iterations=0)
    nudged = newton.solve(island, fallback=None, path_increment=0.0125, nudge_true_tangent=True,
                          leash_iterations=0)
    assert ladder.converged and nudged.converged and nudged.stable is True
    assert len(nudged.events) == len(ladder.events) == 2
    assert nudged.energy == pytest.approx(ladder.energy, rel=1e-9)
    assert nudged.reaction == pytest.approx(ladder.reaction, rel=1e-9)
    assert nudged.stats["nudged_steps"] > 0 and ladder.stats["nudged_steps"] == 0
    assert nudged.iterations < 0.7 * ladder.iterations


def test_a_mechanism_is_shifted_at_a_partial_projection(three_support_top, monkeypatch):
    """Void particles on the plateau leave even the fully projected tangent singular: it is
    shifted. Shifting a partially projected one keeps the negative curvature of compressed grey
    material, and the path converges in far fewer iterations than with the full projection
    (``bench_quasistatic.py shifts``: 541 against 3,249 on this scene), to the same state."""
    from solvers.newton import tangent

    island, _ = island_problem(three_support_top, 1.0, 0.0)
    partial = newton.solve(island, fallback=None, path_increment=0.0125)
    monkeypatch.setattr(tangent, "SHIFT_TAUS", ())
    full = newton.solve(island, fallback=None, path_increment=0.0125)
    assert partial.converged and full.converged
    assert partial.energy == pytest.approx(full.energy, rel=1e-9)
    assert partial.stats["shifted_steps"] > 0 and partial.iterations < 0.6 * full.iterations


def test_trust_steps_reach_the_same_column_state(three_support_top):
    """With ``trust_steps`` (a step longer than the cap re-solved on K + σI, not clipped) the column
    in void reaches the same certified state. What it costs is round-off's call on this scene:
    555 against 1,675 iterations and no mechanism shift at commit 465ecdd on one machine
    (benchmarks/bench_quasistatic.py trust); 2,087 mechanism shifts in this test on an AMD EPYC
    machine at commit 14d3b9e (the same numpy 2.4.6 and scipy 1.17.1)."""
    island, _ = island_problem(three_support_top, 1.0, 0.0)
    trusted = newton.solve(island, fallback=None, trust_steps=True)
    clipped = newton.solve(island, fallback=None)
    assert trusted.converged and clipped.converged and trusted.stable and clipped.stable
    assert trusted.energy == pytest.approx(clipped.energy, rel=1e-9)
    assert trusted.reaction == pytest.approx(clipped.reaction, rel=1e-9)
    assert trusted.stats["trust_factorisations"] > 0 and clipped.stats["trust_factorisations"] == 0


def test_a_failing_warm_start_restarts_cold_after_warm_iterations(three_support_top):
    problem, _ = three_support_top(20, 8, "weak")
    cold = newton.solve(problem, fallback=None, protocol="continuation")
    far = np.random.default_rng(3).normal(0.0, 0.2, problem.n_dofs)  # nothing like the solution
    res = newton.solve(problem, warm_start=far, warm_iterations=2, fallback=None, protocol="continuation")
    assert res.converged and res.stats["warm_start"] == "failed, restarted cold"
    assert res.iterations <= cold.iterations + 3  # 2 wasted, then the cold solve
    assert res.energy == pytest.approx(cold.energy, rel=1e-10)
