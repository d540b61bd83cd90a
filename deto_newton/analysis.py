"""One equilibrium analysis of a scene and a design, with the solver chosen by name."""
from __future__ import annotations

import numpy as np

from solvers.assembly import Workspace
from solvers.problem import EquilibriumProblem
from solvers.registry import SolverSpec, UnknownSolver, get_solver
from solvers.result import EquilibriumResult

from .errors import SceneError
from .scene import Scene, equilibrium_problem


def solver_spec(name: str) -> SolverSpec:
    """The registered solver ``name``; a SceneError listing the valid ones otherwise."""
    try:
        return get_solver(name)
    except UnknownSolver as error:
        raise SceneError("solver", name, error.reason) from None


def solver_settings(scene: Scene, solver: str, **options):
    """The options object ``solver`` runs with: the scene's [solver.NAME] table, then ``options``."""
    spec = solver_spec(solver)
    return spec.options(**{**scene.solver_options(spec.name), **options})


def analyze_problem(problem: EquilibriumProblem, scene: Scene, solver: str = "newton",
                    warm_start: np.ndarray | None = None, workspace: Workspace | None = None,
                    warm_path: np.ndarray | None = None, **options) -> EquilibriumResult:
    """Solve ``problem`` with the scene's settings for ``solver``, overridden by ``options``.

    ``warm_start`` / ``warm_path`` displacements and a ``workspace`` shared by the solves of
    one scene go to the solvers that take them (the registry says which) and are ignored by
    the others."""
    spec = solver_spec(solver)
    settings = {**scene.solver_options(spec.name), **options}
    if spec.takes_warm_start and warm_start is not None:
        settings["warm_start"] = warm_start
    if spec.takes_warm_path and warm_path is not None:
        settings["warm_path"] = warm_path
    if spec.takes_workspace:
        settings["workspace"] = workspace
    return spec.solve(problem, **settings)


def analyze(scene: Scene, chi=None, solver: str = "newton", trace_path: bool = False, **options) -> EquilibriumResult:
    """The equilibrium of ``scene`` for design ``chi`` (a number or one value per particle;
    the scene's initial design by default).

    ``options`` go to the solver (see ``solvers.newton.solve``, ``solvers.fire.solve``,
    ``solvers.quickmin.solve``); ``trace_path=True`` records the force–displacement curve.
    """
    return analyze_problem(equilibrium_problem(scene, chi), scene, solver=solver, trace_path=trace_path, **options)


def stability_label(stable: bool | None) -> str:
    """What a stability verdict says: "certified stable", "UNSTABLE" or "stability not checked"."""
    return {True: "certified stable", False: "UNSTABLE", None: "stability not checked"}[stable]


def describe_equilibrium(result: EquilibriumResult) -> str:
    """Which state this is: protocol, stability, snaps, and how it ended when not converged at the full load."""
    text = f"{result.protocol or 'unknown protocol'}, {stability_label(result.stable)}, {len(result.events)} snap(s)"
    load = float(result.stats.get("load_factor", 1.0))
    if load < 1.0:
        text += f"; NOT at the full load: load factor {load:.4g} ({result.reason})"
    elif not result.converged:
        text += f"; not converged ({result.reason})"
    elif result.stats.get("criterion") == "acceptable-residual":
        text += f"; accepted at relative residual {result.stats['relative_residual']:.1e} (crawling above rtol)"
    return text
