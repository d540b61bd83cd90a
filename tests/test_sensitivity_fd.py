"""Sensitivities against central finite differences of the equilibrium energy.

Under imposed displacements the equilibrium condition removes the displacement term,
so dU_tot/dχ_i equals the explicit s_i = Σ_b ∂κ_b/∂χ_i U(δ_b) (DESIGN.md).
"""
import numpy as np
import pytest

from deto_newton.lattice import build_lattice
from deto_newton.potentials import get_potential, potential_names
from deto_newton.sensitivity import bond_penalty, sensitivities
from solvers import EquilibriumProblem, newton

P = 2.0


def _problem(lattice, chi, potential, imposed_mm):
    bottom = lattice.in_rows(0)
    top = lattice.in_rows(-1)
    plate = top[len(top) // 3: 2 * len(top) // 3]
    fixed = np.concatenate([2 * bottom, 2 * bottom + 1, 2 * plate])
    return EquilibriumProblem(
        positions=lattice.positions, bonds=lattice.bonds, rest_lengths=lattice.rest_lengths,
        kappa=bond_penalty(chi, lattice.bonds, P), potential=potential,
        fixed_dofs=fixed, prescribed_dofs=2 * plate + 1, prescribed_mm=np.full(len(plate), imposed_mm),
        geometric_nonlinearity=True,
    )


def _energy(lattice, chi, potential, imposed_mm):
    res = newton.solve(_problem(lattice, chi, potential, imposed_mm), rtol=1e-13)
    assert res.converged, res.reason
    return res


@pytest.mark.parametrize("name", potential_names())
def test_sensitivity_matches_finite_difference_of_equilibrium_energy(name):
    lattice = build_lattice(8, 6)
    rng = np.random.default_rng(7)
    chi = rng.uniform(0.2, 1.0, lattice.n_particles)
    potential = get_potential(name)
    # compression of the plate by several plateau widths 1/a: deep in the nonlinear range
    imposed = -0.01
    base = _energy(lattice, chi, potential, imposed)
    s = sensitivities(chi, lattice.bonds, potential.energy(base.elongations), P)
    # finite differences resolve s_i only where the energy change 2·h·χ_i·s_i stands well above
    # the round-off of U (~1e-14 U): test particles carrying at least 1 % of the largest s
    h = 1e-4
    carrying = np.flatnonzero(s > 1e-2 * s.max())
    assert len(carrying) >= 6
    for i in rng.choice(carrying, 6, replace=False):
        e = np.zeros_like(chi)
        e[i] = h * chi[i]
        up = _energy(lattice, chi + e, potential, imposed).energy
        down = _energy(lattice, chi - e, potential, imposed).energy
        fd = (up - down) / (2 * e[i])
        assert s[i] == pytest.approx(fd, rel=1e-5)
