"""The optimiser's pieces in isolation: penalty, sensitivity assembly, filter, OC update, stresses."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deto_newton.filtering import SensitivityFilter
from deto_newton.lattice import build_lattice
from deto_newton.oc import OptimalityCriteriaError, oc_update
from deto_newton.sensitivity import bond_penalty, sensitivities
from deto_newton.stresses import particle_volume, virial_stress, von_mises


@pytest.fixture(scope="module")
def lattice():
    return build_lattice(14, 9)


def test_sensitivity_is_derivative_of_penalised_energy(lattice):
    """At fixed bond energies, s_i = ∂/∂χ_i Σ_b κ_b(χ) U_b (central differences)."""
    rng = np.random.default_rng(1)
    chi = rng.uniform(0.05, 1.0, lattice.n_particles)
    unit_energy = rng.uniform(0, 1, lattice.n_bonds)
    p = 2.0
    s = sensitivities(chi, lattice.bonds, unit_energy, p)
    h = 1e-6
    for i in rng.choice(lattice.n_particles, 10, replace=False):
        e = np.zeros_like(chi)
        e[i] = h
        fd = (bond_penalty(chi + e, lattice.bonds, p) @ unit_energy - bond_penalty(chi - e, lattice.bonds, p) @ unit_energy) / (2 * h)
        assert s[i] == pytest.approx(fd, rel=1e-7)
    assert np.all(s >= 0)


def test_filter_below_spacing_is_identity(lattice):
    rng = np.random.default_rng(2)
    chi = rng.uniform(0.01, 1, lattice.n_particles)
    s = rng.uniform(0, 5, lattice.n_particles)
    for beta in (1.0, 2.0):
        f = SensitivityFilter.from_lattice(lattice, r_min_mm=0.9, beta=beta)
        assert np.allclose(f(chi, s), s, rtol=1e-14)


def test_filter_preserves_uniform_field_and_averages(lattice):
    f = SensitivityFilter.from_lattice(lattice, r_min_mm=1.1, beta=1.0)
    chi = np.full(lattice.n_particles, 0.4)
    assert np.allclose(f(chi, np.full(lattice.n_particles, 3.0)), 3.0)
    spike = np.zeros(lattice.n_particles)
    centre = np.flatnonzero(lattice.coordination() == 6)[0]
    spike[centre] = 1.0
    out = f(chi, spike)
    # the spike spreads to its six neighbours with weight (r_min − D) relative to r_min
    assert out[centre] == pytest.approx(1.1 / (1.1 + 6 * 0.1))
    assert np.count_nonzero(out) == 7


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), f=st.floats(0.1, 0.9), move=st.floats(0.02, 0.3))
def test_oc_volume_move_and_bounds(seed, f, move):
    rng = np.random.default_rng(seed)
    n = 300
    chi_min = 1e-3
    chi = np.clip(rng.uniform(f - 0.3, f + 0.3, n), chi_min, 1.0)
    chi *= f * n / chi.sum()  # a feasible start with Σχ = f N
    chi = np.clip(chi, chi_min, 1.0)
    volume = chi.sum()
    s = rng.exponential(1.0, n) * (rng.uniform(size=n) > 0.1)
    new, lam = oc_update(chi, s, volume, move=move, chi_min=chi_min)
    assert abs(new.sum() - volume) <= 1e-9 * n
    assert np.all(new >= chi_min) and np.all(new <= 1.0)
    assert np.all(np.abs(new - chi) <= move + 1e-12)
    assert lam > 0
    limits = move * rng.uniform(0.01, 1.0, n)  # one limit per particle (optimization.adapt_move)
    new, _ = oc_update(chi, s, volume, move=limits, chi_min=chi_min)
    assert abs(new.sum() - volume) <= 1e-9 * n
    assert np.all(new >= chi_min) and np.all(new <= 1.0)
    assert np.all(np.abs(new - chi) <= limits + 1e-12)


def test_oc_moves_material_toward_high_sensitivity():
    chi = np.full(4, 0.5)
    new, _ = oc_update(chi, np.array([4.0, 1.0, 1.0, 0.25]), volume=2.0, move=0.5, chi_min=1e-3)
    assert new[0] > new[1] > new[3]
    assert new[1] == pytest.approx(new[2])


def test_oc_rejects_zero_and_nan_sensitivities():
    chi = np.full(5, 0.3)
    with pytest.raises(OptimalityCriteriaError, match="no load reaches"):
        oc_update(chi, np.zeros(5), 1.5)
    with pytest.raises(OptimalityCriteriaError, match="NaN"):
        oc_update(chi, np.array([1, 2, np.nan, 1, 1.0]), 1.5)


def test_virial_stress_of_uniform_strain():
    """Uniaxial strain ε_xx of a linear triangular lattice: σxx = 9/8 k0 D² ε / V, σyy = σxx / 3."""
    lat = build_lattice(30, 30)
    k0, eps = 100.0, 1e-6
    deformed = lat.positions * np.array([1 + eps, 1.0])
    d = deformed[lat.bonds[:, 1]] - deformed[lat.bonds[:, 0]]
    tension = k0 * (np.linalg.norm(d, axis=1) - lat.rest_lengths)
    volume = particle_volume(30, 30, 1.0)
    sigma = virial_stress(deformed, lat.bonds, tension, volume)
    interior = lat.coordination() == 6
    expect_xx = 9 / 8 * k0 * eps / volume
    assert np.allclose(sigma[interior, 0], expect_xx, rtol=1e-5)
    assert np.allclose(sigma[interior, 1], expect_xx / 3, rtol=1e-5)
    assert np.allclose(sigma[interior, 2], 0, atol=1e-8 * expect_xx)
    vm = von_mises(sigma)
    assert np.allclose(vm[interior], expect_xx * np.sqrt(1 - 1 / 3 + 1 / 9), rtol=1e-5)
    # compression flips the sign (tension positive)
    assert np.allclose(virial_stress(deformed, lat.bonds, -tension, volume), -sigma)


def test_particle_volume_default_case():
    assert particle_volume(90, 30, 1.0) == pytest.approx(90 * 30 * np.sqrt(3) / 2 / 2685)


def test_solid_weak_bonds_on_their_plateau_give_the_papers_stress_order():
    """The paper caps the stress of solid weak regions at (k0/a)·6/(πD²) = 0.477 kN/mm²; the
    virial stress of a solid block with every bond on its compressive plateau is of that order:
    |σxx| = |σyy| = (k0/a)·3/(2V) ≈ 0.433 kN/mm² for V = √3/2 D³."""
    from deto_newton.potentials import get_potential

    lat = build_lattice(30, 30)
    weak = get_potential("weak", k0=100.0, a=400.0)
    deformed = lat.positions * np.array([1 - 0.05, 1 - 0.05])  # δ = −0.05 mm ≫ 1/a on every bond
    d = deformed[lat.bonds[:, 1]] - deformed[lat.bonds[:, 0]]
    tension = weak.force(np.linalg.norm(d, axis=1) - lat.rest_lengths)
    assert np.allclose(tension, -0.25, rtol=1e-12)
    sigma = virial_stress(deformed, lat.bonds, tension, volume_mm3=np.sqrt(3) / 2)
    interior = lat.coordination() == 6
    expect = -0.25 * 3 / (2 * np.sqrt(3) / 2) * 0.95  # deformed lengths are 0.95 D
    assert np.allclose(sigma[interior, :2], expect, rtol=1e-9)
    paper_cap = 0.25 * 6 / np.pi
    assert 0.5 * paper_cap < abs(expect) < 1.5 * paper_cap
