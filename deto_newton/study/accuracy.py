"""The equilibrium level of the accuracy study: a reference state, every setting run against it.

The reference is the end of the quasi-static path (Newton, protocol "path") at the tightest
tolerance and a fine increment; every run is compared with it. A run's own convergence error
is measured against its state polished by Newton (full-load continuation at the reference's
rtol, started from the run's state), which is the exact equilibrium on the run's branch. The
run is on the reference's branch when that polished state has the reference's energy to
BRANCH_RTOL. A polish that does not converge from the run's state leaves its branch unknown
(Newton would restart from rest and report the continuation's state, not the run's).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from solvers.result import EquilibriumResult

from ..analysis import analyze, describe_equilibrium
from ..scene import Scene, validate_design
from .plans import Setting
from .progress import progress

BRANCH_RTOL = 1e-7  # polished energy within this (relative) of the reference's: same branch
POLISH_RTOL = 1e-10  # a polish's residual tolerance (tighter stalls on void-heavy states; U agrees to ~1e-15)
POLISH_ITERATIONS = 500  # Newton iterations a polish may take from the run's state


@dataclass
class Reference:
    """The reference equilibrium of one design, and how far a finer one moves it."""

    design: str  # "uniform", "optimised", ...
    chi: np.ndarray
    result: EquilibriumResult
    options: dict  # its Newton options
    check: EquilibriumResult | None = None  # the same at a finer increment, when asked

    @property
    def increment_change(self) -> float | None:
        """|U(finer) − U| / |U|: how converged the reference is in its increment (None: not checked)."""
        return None if self.check is None else relative(self.check.energy, self.result.energy)


def relative(value: float, reference: float) -> float:
    """|value − reference| / |reference| (absolute when the reference is 0)."""
    scale = abs(reference) if reference != 0 else 1.0
    return abs(value - reference) / scale


def reference_state(scene: Scene, design: str, chi, options: dict, check: dict | None = None,
                    log=sys.stderr) -> Reference:
    """The quasi-static path of design ``chi`` at the reference options (and at ``check``)."""
    chi = validate_design(scene, chi)
    settings = {"protocol": "path", "certify": True, "estimate_eigenvalue": True, **options}
    result = analyze(scene, chi, solver="newton", **settings)
    progress(log, f"reference {design}: U {result.energy:.12g} kN·mm, R {result.reaction:.9g} kN, "
                   f"{describe_equilibrium(result)}, {result.seconds:.1f} s")
    if not result.converged:
        raise RuntimeError(f"the reference of the {design} design did not converge ({result.reason}); "
                           f"no errors can be measured against it")
    finer = None
    if check is not None:
        finer = analyze(scene, chi, solver="newton", **{**settings, **check})
        progress(log, f"reference check {design} {check}: U {finer.energy:.12g} kN·mm, {describe_equilibrium(finer)}")
    return Reference(design, chi, result, settings, finer)


def polish(scene: Scene, chi: np.ndarray, result: EquilibriumResult) -> EquilibriumResult | None:
    """The exact equilibrium on ``result``'s branch: Newton at full load from its state (None when
    that warm start does not converge; Newton would restart from rest, on no branch of the run's)."""
    polished = analyze(scene, chi, solver="newton", protocol="continuation", warm_start=result.displacements,
                       rtol=POLISH_RTOL, fallback=None, certify=False, warm_iterations=POLISH_ITERATIONS,
                       max_iterations=POLISH_ITERATIONS, max_increment_iterations=POLISH_ITERATIONS)
    restarted = polished.stats.get("warm_start") == "failed, restarted cold"  # a linear solve takes none
    return polished if polished.converged and not restarted else None


def field_errors(displacements: np.ndarray, reference: np.ndarray, where=None) -> tuple[float, float]:
    """(max, RMS) over particles (those of mask ``where``) of the distance between two (N, 2)
    displacement fields, mm."""
    distance = np.hypot(*(displacements - reference).T)
    if where is not None:
        distance = distance[where]
    return float(distance.max()), float(np.sqrt(np.mean(distance ** 2)))


def load_carrying(chi: np.ndarray) -> np.ndarray:
    """Particles with χ ≥ half the largest χ: all of a uniform design, the solid ones of an optimised one."""
    return chi >= 0.5 * chi.max()


def compare(scene: Scene, ref: Reference, setting: Setting, result: EquilibriumResult) -> dict:
    """One CSV row: the setting, the run's cost and its errors against the reference."""
    exact = ref.result
    polished = polish(scene, ref.chi, result)
    max_mm, rms_mm = field_errors(result.displacements, exact.displacements)
    solid_max_mm, solid_rms_mm = field_errors(result.displacements, exact.displacements, load_carrying(ref.chi))
    own = polished is not None
    branch_mm = field_errors(polished.displacements, exact.displacements)[0] if own else None
    return {
        "section": "equilibrium", "design": ref.design, "n_particles": scene.n_particles,
        "solver": setting.solver, "setting": setting.label, **setting.kwargs,
        "seconds": result.seconds, "iterations": result.iterations,
        "force_evaluations": result.force_evaluations, "factorisations": result.factorisations,
        "certificate_factorisations": result.stats.get("certificate_factorisations"),
        "converged": result.converged, "reason": result.reason, "protocol": result.protocol,
        "stable": result.stable, "min_eigenvalue": result.min_eigenvalue, "snaps": len(result.events),
        "load_factor": float(result.stats.get("load_factor", 1.0)),
        "energy": result.energy, "reaction": result.reaction, "residual_kN": result.residual_norm,
        "energy_error": relative(result.energy, exact.energy),
        "reaction_error": relative(result.reaction, exact.reaction),
        "displacement_max_error_mm": max_mm, "displacement_rms_error_mm": rms_mm,
        "solid_max_error_mm": solid_max_mm, "solid_rms_error_mm": solid_rms_mm,
        "own_energy_error": relative(result.energy, polished.energy) if own else None,
        "polished_energy": polished.energy if own else None,
        "branch_distance_mm": branch_mm,
        "same_branch": bool(relative(polished.energy, exact.energy) < BRANCH_RTOL) if own else None,
    }


def sweep(scene: Scene, ref: Reference, settings, log=sys.stderr) -> list[dict]:
    """Run every setting on the reference's design and compare; one progress line per run."""
    rows = []
    for k, setting in enumerate(settings, start=1):
        result = analyze(scene, ref.chi, solver=setting.solver, **setting.kwargs)
        row = compare(scene, ref, setting, result)
        rows.append(row)
        branch = {True: "same branch", False: "OTHER branch", None: "branch unknown (polish failed)"}[row["same_branch"]]
        progress(log, f"[{ref.design} {k}/{len(settings)}] {setting.label}: {result.seconds:.3g} s, "
                       f"dU/U {row['energy_error']:.2e}, dR/R {row['reaction_error']:.2e}, {branch}, "
                       f"{describe_equilibrium(result)}")
    return rows


def reference_row(scene: Scene, ref: Reference) -> dict:
    """The reference itself as a CSV row (errors zero by definition)."""
    res = ref.result
    return {"section": "reference", "design": ref.design, "n_particles": scene.n_particles, "solver": "newton",
            "setting": Setting.of("newton", **{k: ref.options[k] for k in ("rtol", "path_increment")}).label,
            **ref.options, "seconds": res.seconds, "iterations": res.iterations,
            "force_evaluations": res.force_evaluations, "factorisations": res.factorisations,
            "certificate_factorisations": res.stats.get("certificate_factorisations"),
            "converged": res.converged, "reason": res.reason, "protocol": res.protocol, "stable": res.stable,
            "min_eigenvalue": res.min_eigenvalue, "snaps": len(res.events), "energy": res.energy,
            "reaction": res.reaction, "residual_kN": res.residual_norm,
            "increment_change": ref.increment_change}
