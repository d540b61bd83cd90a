"""One equilibrium analysis of a scene and a design, with the solver chosen by name."""
from __future__ import annotations

import numpy as np

from solvers import fire, newton, quickmin
from solvers.assembly import Workspace
from solvers.problem import EquilibriumProblem
from solvers.result import EquilibriumResult

from .errors import SceneError
from .scene import Scene, equilibrium_problem

SOLVERS = {"newton": newton.solve, "fire": fire.solve, "quickmin": quickmin.solve}


def validate_design(scene: Scene, chi) -> np.ndarray:
    """χ as a float array of one value per particle in [χ_min, 1]; f everywhere when None."""
    n = scene.lattice.n_particles
    if chi is None:
        return scene.initial_design()
    chi = np.asarray(chi, dtype=float)
    if chi.shape != (n,):
        raise SceneError("chi", chi.shape, f"is the wrong shape: one value per particle, ({n},), is needed")
    chi_min = scene.optimization.chi_min
    bad = ~np.isfinite(chi) | (chi < chi_min * (1 - 1e-12)) | (chi > 1.0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise SceneError("chi", float(chi[i]), f"(particle {i}) is outside [chi_min, 1] = [{chi_min}, 1]")
    return chi


def solver_function(name: str):
    if name not in SOLVERS:
        raise SceneError("solver", name, f"is unknown; allowed: {', '.join(SOLVERS)}")
    return SOLVERS[name]


def analyze_problem(problem: EquilibriumProblem, scene: Scene, solver: str = "newton",
                    warm_start: np.ndarray | None = None, workspace: Workspace | None = None,
                    **options) -> EquilibriumResult:
    """Solve ``problem`` with the scene's settings for ``solver``, overridden by ``options``.

    Newton only: ``warm_start`` displacements, and a ``workspace`` shared by the solves of one
    scene (pattern and symbolic factorisation computed once)."""
    solve = solver_function(solver)
    settings = {**scene.solver_options(solver), **options}
    if solver == "newton":
        settings.update(warm_start=warm_start, workspace=workspace)
    return solve(problem, **settings)


def analyze(scene: Scene, chi=None, solver: str = "newton", trace_path: bool = False, **options) -> EquilibriumResult:
    """The equilibrium of ``scene`` for design ``chi`` (f everywhere by default).

    ``options`` go to the solver (see ``solvers.newton.solve``, ``solvers.fire.solve``,
    ``solvers.quickmin.solve``); ``trace_path=True`` records the force–displacement curve.
    """
    chi = validate_design(scene, chi)
    return analyze_problem(equilibrium_problem(scene, chi), scene, solver=solver, trace_path=trace_path, **options)
