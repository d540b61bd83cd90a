"""The one bond-kinematics evaluator (solvers.bonds.BondGeometry), the damped dynamics' ForceField
built on it, and the grounding springs: against a direct per-bond computation and finite
differences of the strain energy."""
import math

import numpy as np
import pytest

from deto_newton.lattice import build_lattice
from deto_newton.potentials import get_potential
from solvers.assembly import block_coefficients, tangent_product
from solvers.bonds import (BondGeometry, add_grounding_force, bond_state, grounding_energy, internal_forces,
                           scatter_ends, strain_energy)
from solvers.forcefield import ForceField
from solvers.problem import EquilibriumProblem


def lattice_problem(geometric_nonlinearity=True, grounding=0.0, potential="weak", seed=0):
    """A 7 × 6 lattice with random κ: bottom row pinned, one top particle prescribed in y, and
    small random applied forces."""
    rng = np.random.default_rng(seed)
    lat = build_lattice(7, 6)
    bottom, top = lat.in_rows(0), lat.in_rows(-1)
    return EquilibriumProblem(
        positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths,
        kappa=rng.uniform(0.2, 1.0, lat.n_bonds), potential=get_potential(potential),
        fixed_dofs=np.concatenate([2 * bottom, 2 * bottom + 1]), prescribed_dofs=[2 * top[2] + 1],
        prescribed_mm=[-0.003], applied_forces=1e-3 * rng.standard_normal(2 * lat.n_particles),
        geometric_nonlinearity=geometric_nonlinearity, grounding_stiffness=grounding,
    )


def random_u(problem, seed, scale=0.004):
    """Displacements of a few 1/a (deep in the weak potential's nonlinear range)."""
    return scale * np.random.default_rng(seed + 100).standard_normal(problem.n_dofs)


def per_bond(problem, u):
    """(δ, L, n) bond by bond in plain Python: the definitions of DESIGN.md, nothing vectorised."""
    x, uu = problem.positions, u.reshape(-1, 2)
    deltas, lengths, directions = [], [], []
    for (i, j), r0 in zip(problem.bonds, problem.rest_lengths):
        d0 = x[j] - x[i]
        du = uu[j] - uu[i]
        if problem.geometric_nonlinearity:
            d = d0 + du
            length = math.hypot(d[0], d[1])
            deltas.append(length - r0)
            lengths.append(length)
            directions.append(d / length)
        else:
            n0 = d0 / r0
            deltas.append(float(n0 @ du))
            lengths.append(r0)
            directions.append(n0)
    return np.array(deltas), np.array(lengths), np.array(directions)


@pytest.mark.parametrize("incidence", [False, True])
@pytest.mark.parametrize("geometric_nonlinearity", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_evaluator_matches_a_per_bond_computation(geometric_nonlinearity, incidence, seed):
    problem = lattice_problem(geometric_nonlinearity)
    u = random_u(problem, seed)
    delta, length, direction = per_bond(problem, u)
    geometry = BondGeometry(problem, incidence=incidence)
    for state in (geometry.state(u), bond_state(problem, u)):
        np.testing.assert_allclose(state.delta, delta, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(state.length, length, rtol=1e-14)
        np.testing.assert_allclose(state.direction, direction, rtol=0, atol=1e-14)
    m = len(problem.bonds)
    k = geometry.kinematics(u.copy(), (np.empty(m), np.empty(m)))  # the dynamics' in-place path
    np.testing.assert_allclose(k.delta, delta, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(k.length, length, rtol=1e-14)


def test_gather_and_scatter_agree_between_incidence_and_take():
    """Sparse incidence products and take / bincount: the same differences bit for bit, the same
    scattered forces up to summation order."""
    problem = lattice_problem()
    u = random_u(problem, 3)
    sparse, plain = BondGeometry(problem, incidence=True), BondGeometry(problem)
    assert np.array_equal(sparse.state(u).delta, plain.state(u).delta)
    assert np.array_equal(sparse.differences(u), plain.differences(u))
    i, j = problem.bonds[:, 0], problem.bonds[:, 1]
    m = len(i)
    np.testing.assert_array_equal(plain.differences(u)[:m], u[2 * j] - u[2 * i])  # stacked [x; y]
    np.testing.assert_array_equal(plain.differences(u)[m:], u[2 * j + 1] - u[2 * i + 1])
    fx, fy = np.random.default_rng(4).standard_normal((2, m))
    np.testing.assert_allclose(sparse.scatter(np.r_[fx, fy]), plain.scatter(np.r_[fx, fy]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(plain.scatter(np.r_[fx, fy]),  # +f at j, −f at i, by component
                               scatter_ends(i, j, problem.n_particles, fx, fy), rtol=0, atol=0)


@pytest.mark.parametrize("accumulate", ["sparse", "bincount"])
@pytest.mark.parametrize("geometric_nonlinearity", [True, False])
def test_force_field_matches_internal_forces_and_energy_gradient(accumulate, geometric_nonlinearity):
    problem = lattice_problem(geometric_nonlinearity, grounding=0.3)
    u = random_u(problem, 5)
    field = ForceField.build(problem, accumulate)
    g = field.internal_forces(u)
    np.testing.assert_allclose(g, internal_forces(problem, u), rtol=0, atol=1e-13)
    assert field.strain_energy(u) == pytest.approx(strain_energy(problem, u), rel=1e-13)
    force, _ = field.evaluate(u)
    np.testing.assert_array_equal(force[problem.free_dofs], (problem.applied_forces - g)[problem.free_dofs])
    assert not np.any(force[problem.constrained_dofs])
    rng, h = np.random.default_rng(6), 1e-8
    for _ in range(4):  # directional derivatives of U against central differences
        v = rng.standard_normal(problem.n_dofs)
        fd = (field.strain_energy(u + h * v) - field.strain_energy(u - h * v)) / (2 * h)
        assert g @ v == pytest.approx(fd, rel=1e-6)


def test_grounding_force_is_the_gradient_of_its_energy_on_free_dofs_only():
    problem = lattice_problem(grounding=0.7)
    u = random_u(problem, 7)
    g = add_grounding_force(problem, u, np.zeros(problem.n_dofs))
    assert not np.any(g[problem.constrained_dofs])
    mask = np.zeros(problem.n_dofs)
    mask[problem.free_dofs] = 1.0
    np.testing.assert_array_equal(add_grounding_force(problem, u, np.zeros(problem.n_dofs), mask), g)
    assert grounding_energy(problem, u, mask) == pytest.approx(grounding_energy(problem, u), rel=1e-15)
    h = 1e-6
    for dof in [*problem.free_dofs[:5], *problem.constrained_dofs[:2]]:
        e = np.zeros(problem.n_dofs)
        e[dof] = h
        fd = (grounding_energy(problem, u + e) - grounding_energy(problem, u - e)) / (2 * h)
        assert g[dof] == pytest.approx(fd, rel=1e-8, abs=1e-15)
    without = lattice_problem(grounding=0.0)
    assert grounding_energy(without, u) == 0.0
    assert not np.any(add_grounding_force(without, u, np.zeros(problem.n_dofs)))


def test_tangent_product_includes_the_grounding_spring():
    """K v from the bond blocks plus k_g v on the free DOFs, matching the internal forces' derivative."""
    problem = lattice_problem(grounding=0.3)
    u, v = random_u(problem, 8), np.random.default_rng(9).standard_normal(problem.n_dofs)
    kv = tangent_product(problem, block_coefficients(problem, bond_state(problem, u)), v)
    h = 1e-8
    fd = (internal_forces(problem, u + h * v) - internal_forces(problem, u - h * v)) / (2 * h)
    np.testing.assert_allclose(kv, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
