"""Shared fixtures: scenes and equilibrium problems built from the TOML cases in ``cases/``.

Tests that need one of the paper's cases load it the way the library and the benchmarks do
(``deto_newton.load_case`` + ``deto_newton.equilibrium_problem``) instead of rebuilding its
supports by hand, so a test and the case file cannot drift apart.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import deto_newton as dn


def case_problem(name, chi=None, **overrides):
    """(problem, scene) of the built-in case ``name`` for design ``chi`` (a number or (N,); None:
    the scene's initial design, χ = f). ``overrides`` go to ``load_case`` (``material``, ``nelx``,
    ``nely``, ``geometric_nonlinearity``, ``grounding``, dotted TOML keys, ...)."""
    scene = dn.load_case(name, **overrides)
    return dn.equilibrium_problem(scene, chi), scene


def three_support_top_problem(nelx=90, nely=30, material="weak", chi=None, imposed_mm=None, **overrides):
    """(problem, scene) of case 1 (``cases/three_support_top.toml``: bottom row pinned at 0-9,
    40-49 and 80-89 mm of the 89 mm span, scaled with nelx; the top-row plate over 40-49 mm held
    in x and moved in y by ``imposed_mm``, the file's −0.4 mm when None)."""
    if imposed_mm is not None:
        overrides["imposed.1.value"] = imposed_mm
    return case_problem("three_support_top", chi, material=material, nelx=nelx, nely=nely, **overrides)


@pytest.fixture(scope="session")
def case():
    """Factory ``case(name, chi=None, **overrides) -> (problem, scene)``; see :func:`case_problem`."""
    return case_problem


@pytest.fixture(scope="session")
def three_support_top():
    """Factory ``three_support_top(nelx=90, nely=30, material="weak", chi=None, imposed_mm=None,
    **overrides) -> (problem, scene)``; see :func:`three_support_top_problem`."""
    return three_support_top_problem


def _stored_warm_step(case_name: str, file: str, last_level_key: str):
    """(problem, scene, warm path) of a stored OC step under weak material: its design and the previous
    design's state at the path's last level (the warm path's 40 levels, the ones below not known: NaN)."""
    with np.load(Path(__file__).parent / "data" / file) as saved:
        chi, last_level = saved["chi"], saved[last_level_key]
    problem, scene = case_problem(case_name, chi, material="weak")
    warm = np.full((40, problem.n_dofs), np.nan)
    warm[-1] = last_level
    return problem, scene, warm


@pytest.fixture(scope="session")
def settlement_weak_step30():
    """The OC step that ended three_support_settlement weak's run at commit 9ccbf10
    (equilibrium-failed; ``tests/data/settlement_weak_step30.npz``): see :func:`_stored_warm_step`."""
    return _stored_warm_step("three_support_settlement", "settlement_weak_step30.npz", "warm_last_level")


@pytest.fixture(scope="session")
def main_job_step8():
    """The main job's OC step 8 and step 7's full-load state (``tests/data/main_job_step8_warm_final.npz``,
    tests/test_warm_final_nudge.py): see :func:`_stored_warm_step`."""
    return _stored_warm_step("three_support_top", "main_job_step8_warm_final.npz", "warm_final")
