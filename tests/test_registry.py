"""The solver registry, the options types and the counters every result carries."""
from __future__ import annotations

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.errors import SceneError
from solvers import registry
from solvers.dynamics import DampedOptions
from solvers.fire import FireOptions
from solvers.newton import NewtonOptions
from solvers.options import UnknownOption
from solvers.quickmin import QuickMinOptions


def test_unknown_solver_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"'fier' is unknown \(did you mean 'fire'\?\); allowed: newton, fire, quickmin"):
        registry.get_solver("fier")
    assert registry.get_solver("quick-min").name == "quickmin"
    scene = dn.load_case("cantilever", nelx=8, nely=3)
    with pytest.raises(SceneError, match="allowed: newton, fire, quickmin"):
        dn.analyze(scene, solver="gradient")


def test_each_solver_names_its_options_type_and_what_it_takes():
    assert registry.get_solver("newton").options_type is NewtonOptions
    assert registry.get_solver("fire").options_type is FireOptions
    assert registry.get_solver("quickmin").options_type is QuickMinOptions
    newton, fire = registry.get_solver("newton"), registry.get_solver("fire")
    assert newton.takes_warm_start and newton.takes_workspace and not newton.restarts_from_rest
    assert not fire.takes_warm_start and fire.restarts_from_rest


def test_the_papers_table_2_lives_once_in_the_damped_options():
    for options in (DampedOptions(), FireOptions(), QuickMinOptions()):
        assert (options.dt, options.dmax, options.etol, options.rate, options.average) == (0.02, 0.02, 1e-8, 1e-4, 10)


def test_unknown_option_names_the_closest_valid_one():
    with pytest.raises(UnknownOption) as err:
        registry.get_solver("newton").options(rtl=1e-6)
    assert err.value.closest == "rtol" and "did you mean 'rtol'" in str(err.value)


def test_a_number_is_a_uniform_design_and_every_solver_fills_the_same_counters():
    scene = dn.load_case("three_support_top", material="weak", nelx=12, nely=6)
    results = {name: dn.analyze(scene, chi=0.3, solver=name, rate=1e-3) if name != "newton"
               else dn.analyze(scene, chi=0.3) for name in registry.solver_names()}
    for name, res in results.items():
        assert res.converged, name
        assert res.iterations > 0 and res.force_evaluations >= res.iterations and res.seconds > 0, name
    assert results["newton"].factorisations > 0 and results["newton"].solves > 0
    assert results["fire"].factorisations == results["quickmin"].factorisations == 0
    with pytest.raises(SceneError, match="wrong shape"):
        dn.analyze(scene, chi=np.full(3, 0.3))
