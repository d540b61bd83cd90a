"""Potentials: derivatives by finite differences, closed-form values, safety at extreme δ."""
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deto_newton.potentials import get_potential, potential_names

NAMES = potential_names()
K0, A = 100.0, 400.0
# δ in mm: |aδ| up to 8 keeps every exponential well conditioned for finite differences
deltas = st.floats(min_value=-0.02, max_value=0.02, allow_nan=False)


def central_difference(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


def test_names_are_the_design_table():
    assert NAMES == ["lin", "weak", "weak_t", "weak_c", "stiff"]


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(delta=deltas)
def test_force_is_energy_derivative(name, delta):
    pot = get_potential(name, k0=K0, a=A)
    h = 1e-7
    fd = central_difference(pot.energy, delta, h)
    scale = abs(pot.force(delta)) + pot.stiffness(delta) * h + 1e-12
    assert abs(fd - pot.force(delta)) <= 1e-5 * scale


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(delta=deltas)
def test_stiffness_is_force_derivative(name, delta):
    pot = get_potential(name, k0=K0, a=A)
    h = 1e-7
    fd = central_difference(pot.force, delta, h)
    assert abs(fd - pot.stiffness(delta)) <= 1e-5 * pot.stiffness(delta)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(delta=deltas)
def test_energy_nonnegative_and_stiffness_positive(name, delta):
    pot = get_potential(name, k0=K0, a=A)
    assert pot.energy(delta) >= 0
    assert pot.stiffness(delta) > 0
    assert np.sign(pot.force(delta)) == np.sign(delta)


@pytest.mark.parametrize("name", NAMES)
def test_zero_at_rest_and_k0_slope(name):
    pot = get_potential(name, k0=K0, a=A)
    assert pot.energy(0.0) == 0.0
    assert pot.force(0.0) == 0.0
    assert pot.stiffness(0.0) == pytest.approx(K0, rel=1e-15)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("x", [1e-8, 1e-6, 1e-4, 1e-2, 0.3])
def test_small_strain_accuracy(name, x):
    """Energy near δ = 0 against the Taylor series of each closed form (no cancellation)."""
    pot = get_potential(name, k0=K0, a=A)
    delta = x / A
    series = {
        "lin": x**2 / 2,
        "weak": x**2 / 2 - x**4 / 12 + x**6 / 45 - 17 * x**8 / 2520,
        "weak_t": x**2 / 2 - x**3 / 6 + x**4 / 24 - x**5 / 120 + x**6 / 720 - x**7 / 5040,
        "weak_c": x**2 / 2 + x**3 / 6 + x**4 / 24 + x**5 / 120 + x**6 / 720 + x**7 / 5040,
        "stiff": x**2 / 2 + x**4 / 24 + x**6 / 720 + x**8 / 40320,
    }[name] * K0 / A**2
    assert pot.energy(delta) == pytest.approx(series, rel=1e-12 if x < 0.1 else 1e-6)


def test_weak_plateau_force():
    pot = get_potential("weak", k0=K0, a=A)
    assert pot.force(0.05) == pytest.approx(K0 / A, rel=1e-12)
    assert pot.force(-0.05) == pytest.approx(-K0 / A, rel=1e-12)
    assert pot.force(1.0 / A) == pytest.approx(K0 / A * np.tanh(1.0))


def test_one_sided_plateaus():
    assert get_potential("weak_t").force(0.1) == pytest.approx(0.25)
    assert get_potential("weak_c").force(-0.1) == pytest.approx(-0.25)


@pytest.mark.parametrize("name", NAMES)
def test_no_nan_no_warning_at_large_delta(name):
    pot = get_potential(name, k0=K0, a=A)
    delta = np.array([-10.0, -2.0, -1e-3, 0.0, 1e-3, 2.0, 10.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u, f, k = pot.energy(delta), pot.force(delta), pot.stiffness(delta)
    for values in (u, f, k):
        assert not np.any(np.isnan(values))
    assert np.all(u >= 0)
    assert np.all(k >= 0)
    # where an exponential overflows the energy is +inf, never a finite wrong number
    expect_inf = {"lin": [], "weak": [], "weak_t": [-10.0, -2.0], "weak_c": [2.0, 10.0], "stiff": [-10.0, -2.0, 2.0, 10.0]}[name]
    assert set(delta[np.isinf(u)]) == set(expect_inf)


def test_unknown_potential_and_bad_parameters():
    with pytest.raises(ValueError, match="'soft'.*allowed: lin, weak"):
        get_potential("soft")
    with pytest.raises(ValueError, match="k0"):
        get_potential("weak", k0=-1.0)
    with pytest.raises(ValueError, match="a = nan"):
        get_potential("weak", a=float("nan"))
