"""Sparse tangent assembly (solvers.assembly) and the linear-algebra backends (solvers.linalg)."""
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from deto_newton.lattice import build_lattice
from deto_newton.potentials import get_potential, potential_names
from solvers import newton
from solvers.assembly import TangentAssembler, Workspace, block_coefficients, tangent_product
from solvers.bonds import bond_state, internal_forces
from solvers.linalg import Cholmod, NotPositiveDefinite, SuperLU, describe_dof, get_linear_solver
from solvers.problem import EquilibriumProblem


def small_problem(potential="weak", geometric_nonlinearity=True, seed=0, nelx=6, nely=5, grounding=0.0):
    """A small lattice with random κ, the bottom row pinned and one top particle prescribed in y."""
    rng = np.random.default_rng(seed)
    lat = build_lattice(nelx, nely)
    bottom = lat.in_rows(0)
    top = lat.in_rows(-1)
    fixed = np.concatenate([2 * bottom, 2 * bottom + 1])
    return EquilibriumProblem(
        positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths,
        kappa=rng.uniform(0.2, 1.0, lat.n_bonds), potential=get_potential(potential),
        fixed_dofs=fixed, prescribed_dofs=[2 * top[1] + 1], prescribed_mm=[-0.002],
        geometric_nonlinearity=geometric_nonlinearity, grounding_stiffness=grounding,
    )


def random_state(problem, seed, scale=0.004):
    """Displacements of order a few 1/a: deep in the nonlinear range of every potential."""
    rng = np.random.default_rng(seed + 1000)
    u = scale * rng.standard_normal(problem.n_dofs)
    u[problem.fixed_dofs] = 0.0
    return u


def dense_tangent(problem, u, projected=False):
    asm = TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    return asm.matrix(problem, bond_state(problem, u), projected=projected, triangle="full").toarray()


def fd_tangent(problem, u, h=1e-7):
    """Central differences of the internal forces on the free DOFs."""
    free = problem.free_dofs
    out = np.empty((len(free), len(free)))
    for c, dof in enumerate(free):
        up, down = u.copy(), u.copy()
        up[dof] += h
        down[dof] -= h
        out[:, c] = (internal_forces(problem, up)[free] - internal_forces(problem, down)[free]) / (2 * h)
    return out


@pytest.mark.parametrize("geometric_nonlinearity", [True, False])
@pytest.mark.parametrize("name", potential_names())
def test_tangent_matches_finite_differences(name, geometric_nonlinearity):
    problem = small_problem(name, geometric_nonlinearity, seed=3, grounding=0.05)
    for seed in range(2):
        u = random_state(problem, seed)
        exact = dense_tangent(problem, u)
        fd = fd_tangent(problem, u)
        scale = np.max(np.abs(exact))
        assert np.max(np.abs(exact - fd)) <= 1e-5 * scale, name
        assert np.allclose(exact, exact.T, rtol=0, atol=1e-14 * scale)


@given(seed=st.integers(0, 10_000), name=st.sampled_from(potential_names()), geometric=st.booleans())
@settings(max_examples=25, deadline=None)
def test_tangent_directional_derivative(seed, name, geometric):
    """K v equals the directional derivative of the internal forces, on ALL DOFs (matrix-free product)."""
    problem = small_problem(name, geometric, seed=seed % 7, nelx=4, nely=3)
    u = random_state(problem, seed, scale=0.003)
    v = np.random.default_rng(seed).standard_normal(problem.n_dofs)
    h = 1e-7
    fd = (internal_forces(problem, u + h * v) - internal_forces(problem, u - h * v)) / (2 * h)
    coefficients = block_coefficients(problem, bond_state(problem, u))
    kv = tangent_product(problem, coefficients, v)
    scale = np.max(np.abs(fd)) + 1e-30
    assert np.max(np.abs(kv - fd)) <= 1e-5 * scale


@pytest.mark.parametrize("name", potential_names())
def test_projected_tangent_is_psd_and_equal_where_nothing_is_indefinite(name):
    problem = small_problem(name, True, seed=5)
    u = random_state(problem, 7, scale=0.02)  # big enough to compress some bonds well past the plateau
    true = dense_tangent(problem, u)
    projected = dense_tangent(problem, u, projected=True)
    scale = np.max(np.abs(true))
    assert np.min(np.linalg.eigvalsh(projected)) >= -1e-12 * scale
    # geometric nonlinearity on, some bond in compression: the true tangent has a negative transverse
    # term, so projection must change something ...
    assert np.max(np.abs(true - projected)) > 0
    # ... and a partial projection lies in between, entry by entry along the clip fraction
    asm = TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    half = asm.matrix(problem, bond_state(problem, u), projected=0.5, triangle="full").toarray()
    assert np.allclose(half, 0.5 * (true + projected), rtol=0, atol=1e-12 * scale)
    # without geometric nonlinearity every block is k n0 n0ᵀ with k > 0: nothing to project
    off = small_problem(name, False, seed=5)
    assert np.array_equal(dense_tangent(off, u), dense_tangent(off, u, projected=True))


def test_lower_triangle_is_the_lower_part_of_the_full_matrix():
    problem = small_problem("weak", True, seed=2, grounding=0.3)
    u = random_state(problem, 1)
    asm = TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    state = bond_state(problem, u)
    full = asm.matrix(problem, state, triangle="full").toarray()
    lower = asm.matrix(problem, state, triangle="lower")
    assert np.array_equal(np.tril(full), lower.toarray())
    # every free DOF has a diagonal entry, grounding springs included
    assert np.allclose(np.diag(full), np.diag(dense_tangent(problem, u)))


def test_pattern_is_built_once_and_refilled():
    problem = small_problem("weak", True, seed=1)
    asm = TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    u = random_state(problem, 2)
    first = asm.matrix(problem, bond_state(problem, u))
    indices, indptr = first.indices, first.indptr
    other = problem.with_kappa(2.0 * problem.kappa)
    second = asm.matrix(other, bond_state(other, u))
    assert second is first and second.indices is indices and second.indptr is indptr
    assert np.allclose(second.toarray(), np.tril(2.0 * dense_tangent(problem, u)))


def test_workspace_is_shared_across_designs_and_not_across_supports():
    problem = small_problem("weak", True, seed=1)
    workspace = Workspace(problem)
    first = newton.solve(problem, workspace=workspace, fallback=None)
    other_design = newton.solve(problem.with_kappa(0.5 * problem.kappa), workspace=workspace, fallback=None)
    assert first.stats["analyses"] == 1 and other_design.stats["analyses"] == 0
    other_supports = EquilibriumProblem(
        positions=problem.positions, bonds=problem.bonds, rest_lengths=problem.rest_lengths,
        kappa=problem.kappa, potential=problem.potential, fixed_dofs=problem.fixed_dofs[:-1])
    with pytest.raises(ValueError):
        newton.solve(other_supports, workspace=workspace)


# --- linear algebra -----------------------------------------------------------------------------

def spd_with_negative_pivot(n=60, bad=17, seed=0):
    rng = np.random.default_rng(seed)
    a = sp.random(n, n, density=0.05, random_state=seed)
    a = (a + a.T) + sp.identity(n) * (n * 0.5)
    a = a.tolil()
    a[bad, bad] = -5.0 * n
    return sp.csc_matrix(a), rng


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_backends_solve_and_count(backend):
    a, rng = spd_with_negative_pivot()
    a = a.tolil()
    a[17, 17] = 40.0
    a = sp.csc_matrix(a)
    solver = get_linear_solver(backend)
    matrix = sp.tril(a, format="csc") if solver.triangle == "lower" else a
    b = rng.standard_normal(a.shape[0])
    solver.factorize(matrix)
    x = solver.solve(b)
    assert np.allclose(a @ x, b, atol=1e-10)
    solver.factorize(matrix, shift=1.0)
    assert np.allclose((a + sp.identity(a.shape[0])) @ solver.solve(b), b, atol=1e-10)
    assert solver.counters() == {"factorisations": 2, "failed_factorisations": 0, "solves": 2, "analyses": 1}


BACKEND_MAKERS = {"cholmod-supernodal": lambda: Cholmod(mode="supernodal"),
                  "cholmod-simplicial": lambda: Cholmod(mode="simplicial"), "superlu": SuperLU}


@pytest.mark.parametrize("backend", BACKEND_MAKERS)
def test_backends_name_the_column_that_lost_its_stiffness(backend):
    a, _ = spd_with_negative_pivot(bad=17)
    solver = BACKEND_MAKERS[backend]()
    matrix = sp.tril(a, format="csc") if solver.triangle == "lower" else a
    with pytest.raises(NotPositiveDefinite) as info:
        solver.factorize(matrix)
    assert info.value.column == 17
    assert solver.failed_factorisations == 1 and not solver.ready
    free = np.array([0, 1, 4, 5, 6, 7] + list(range(8, 8 + 60)))
    assert describe_dof(free, 3) == {"column": 3, "dof": 5, "particle": 2, "direction": "y"}


def test_cholmod_auto_mode_is_simplicial_up_to_the_size_limit_and_both_modes_solve_alike(monkeypatch):
    import solvers.linalg as linalg

    a, rng = spd_with_negative_pivot()
    a = a.tolil()
    a[17, 17] = 40.0
    lower = sp.tril(sp.csc_matrix(a), format="csc")
    b = rng.standard_normal(a.shape[0])
    solutions = {}
    for limit, expected in ((a.shape[0], "simplicial"), (a.shape[0] - 1, "supernodal")):
        monkeypatch.setattr(linalg, "SIMPLICIAL_MAX_DOFS", limit)
        solver = Cholmod()
        solver.factorize(lower)
        assert solver.factor_mode == expected
        solutions[expected] = solver.solve(b)
    assert np.allclose(solutions["simplicial"], solutions["supernodal"], rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="mode 'llt' is unknown; allowed: auto, supernodal, simplicial"):
        Cholmod(mode="llt")


def test_simplicial_pivots_count_the_negative_eigenvalues_after_a_failure():
    a, _ = spd_with_negative_pivot(bad=17)
    a = a.tolil()
    a[40, 40] = -7.0 * a.shape[0]  # a second direction of negative curvature
    a = sp.csc_matrix(a)
    shift = 0.5
    expected = int(np.count_nonzero(np.linalg.eigvalsh(a.toarray()) < -shift))
    assert expected == 2
    solver = Cholmod(mode="simplicial")
    with pytest.raises(NotPositiveDefinite):
        solver.factorize(sp.tril(a, format="csc"), shift=shift)
    assert solver.negative_pivots() == expected
    supernodal = Cholmod(mode="supernodal")
    with pytest.raises(NotPositiveDefinite):
        supernodal.factorize(sp.tril(a, format="csc"), shift=shift)
    assert supernodal.negative_pivots() is None


def test_unknown_backend_is_an_error():
    with pytest.raises(ValueError, match="cholmod"):
        get_linear_solver("mumps")
