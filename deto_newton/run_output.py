"""Everything a finished run leaves in its output folder: data files and figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis import analyze
from .optimize import OptimizationResult
from .output import package_versions, step_dump_path, write_design_npz, write_dump, write_history_csv, write_json
from .plots import plot_design, plot_force_displacement, plot_history
from .scene import Scene
from .stresses import particle_volume, virial_stress, von_mises


PATH_POINTS = 21  # load factors 0, 0.05, ..., 1 of a traced force–displacement curve
LAST_STEP_GAP_NOTE = 0.01  # |last OC step's U_tot − the final U| / |final U| above which the CLI says so


def design_stresses(scene: Scene, result) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) virial stress [σxx, σyy, σxy] and (N,) von Mises of an equilibrium, kN/mm²."""
    lat = scene.lattice
    volume = particle_volume(lat.nelx, lat.nely, lat.diameter_mm)
    stress = virial_stress(result.positions, lat.bonds, result.bond_forces, volume)
    return stress, von_mises(stress)


def write_step_dump(out_dir: Path, scene: Scene, step: int, chi: np.ndarray, result) -> Path:
    """dump.{step}.txt of one optimisation step (design χ and its equilibrium)."""
    stress, svm = design_stresses(scene, result)
    return write_dump(step_dump_path(out_dir, step), step=step, positions_mm=result.positions,
                      radius_mm=0.5 * scene.lattice.diameter_mm, chi=chi, stress=stress, von_mises=svm)


def force_displacement(result) -> tuple[np.ndarray, np.ndarray]:
    """The equilibrium path of a result, starting at the origin."""
    if result.path is None:
        return np.array([0.0]), np.array([0.0])
    start = 0 if result.path.load_factor[0] > 0 else 1
    return np.r_[0.0, result.path.displacement_mm[start:]], np.r_[0.0, result.path.reaction_kN[start:]]


def traced_curve(scene: Scene, chi: np.ndarray, equilibrium):
    """The equilibrium carrying the force–displacement curve of design χ.

    The quasi-static path and damped dynamics record theirs on the way: the curve ends in the
    reported state. A full-load continuation has no path of its own; its design is loaded again
    from rest with the same protocol through PATH_POINTS load factors, which may end on another
    branch (summary.json reports both energies).
    """
    if equilibrium.path is not None and len(equilibrium.path.load_factor) > 1:
        return equilibrium
    return analyze(scene, chi, solver="newton", trace_path=True, path_points=np.linspace(0.0, 1.0, PATH_POINTS),
                   protocol="continuation")


def fallback_steps(history) -> list[int]:
    """The OC steps whose analysis Newton gave up on and the FIRE fallback finished: those
    states are not on the run's protocol (history's ``protocol`` column says "... + fire fallback")."""
    return [int(row["step"]) for row in history if "fallback" in str(row.get("protocol") or "")]


def retried_steps(history) -> list[int]:
    """The OC steps whose analysis Newton gave up on and its nudged retry made (history's ``retried``
    column; solvers.newton.fallback): on the run's protocol, by another tangent policy."""
    return [int(row["step"]) for row in history if row.get("retried") in (True, "True")]


def last_level_steps(history) -> int:
    """How many OC steps' analyses solved their warm path's last level alone (history ``levels`` = 1:
    the previous design's full-load state continued and certified stable, solvers.newton
    ``warm_final_first``)."""
    return sum(int(row.get("levels") or 0) == 1 for row in history)


def last_step_gap(opt: OptimizationResult) -> dict | None:
    """The last OC step's U_tot against the final design's equilibrium: {"energy_kN_mm",
    "relative_to_final"}, None without a step or a final energy.

    The step's state is the one the optimiser's sensitivities came from (warm-started, of the
    design one update before the final one); the final design is loaded from rest. Far apart,
    the steps tracked states their designs' own paths do not reach (README, "The optimiser's warm
    path")."""
    if not opt.history or opt.equilibrium is None:
        return None
    last, final = float(opt.history[-1]["energy"]), float(opt.equilibrium.energy)
    return {"energy_kN_mm": last, "relative_to_final": (last - final) / abs(final) if final else None}


def write_run(out_dir: Path, scene: Scene, opt: OptimizationResult, solver: str, options: dict) -> dict:
    """Write summary.json, history.csv, design.npz, dump.final.txt and PNG figures; return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lat = scene.lattice
    eq = opt.equilibrium
    stress, svm = design_stresses(scene, eq)
    curve = traced_curve(scene, opt.chi, eq)
    disp_mm, reaction_kN = force_displacement(curve)
    radius = 0.5 * lat.diameter_mm
    files = {name: out_dir / fname for name, fname in (
        ("history", "history.csv"), ("design", "design.npz"), ("dump", "dump.final.txt"),
        ("design_png", "design.png"), ("history_png", "energy_history.png"),
        ("force_displacement_png", "force_displacement.png"), ("summary", "summary.json"))}
    write_history_csv(files["history"], opt.history)
    write_design_npz(files["design"], chi=opt.chi, positions=eq.positions, displacements=eq.displacements,
                     stress=stress, von_mises=svm, path_displacement_mm=disp_mm, path_reaction_kN=reaction_kN)
    write_dump(files["dump"], step=len(opt.history), positions_mm=eq.positions, radius_mm=radius,
               chi=opt.chi, stress=stress, von_mises=svm)
    plot_design(files["design_png"], eq.positions, radius, opt.chi, svm,
                title=f"{scene.name}: {scene.material.potential}, step {len(opt.history)}")
    plot_history(files["history_png"], [r["step"] for r in opt.history], [r["energy"] for r in opt.history])
    plot_force_displacement(files["force_displacement_png"],
                            [(f"final design, {scene.material.potential}", disp_mm, reaction_kN)])
    summary = {
        "scene": scene.to_dict(),
        "solver": solver,
        "options": options,
        "versions": package_versions(),
        "converged": opt.converged,
        "reason": opt.reason,
        "steps": len(opt.history),
        "protocol": opt.stats.get("protocol"),
        "steps_warm_path": opt.stats.get("warm_path", False),
        "steps_last_level_only": last_level_steps(opt.history),
        "fallback_steps": fallback_steps(opt.history),
        "retried_steps": retried_steps(opt.history),
        "last_step": last_step_gap(opt),
        "final": {
            "energy_kN_mm": eq.energy,
            "reaction_kN": eq.reaction,
            "volume_fraction": float(np.mean(opt.chi)),
            "max_von_mises_kN_per_mm2": float(np.max(svm)),
            "equilibrium_reason": eq.reason,
            "equilibrium_protocol": eq.protocol,
            "load_factor": float(eq.stats.get("load_factor", 1.0 if eq.converged else 0.0)),
            "stable": eq.stable,
            "residual_criterion": eq.stats.get("criterion"),
            "relative_residual": eq.stats.get("relative_residual"),
            "certificate": eq.certificate.to_dict(),
            "snaps": [event.to_dict() for event in eq.events],
            "curve_end_energy_kN_mm": curve.energy,
            "curve_end_reaction_kN": curve.reaction,
        },
        "timings": {
            "total_seconds": opt.seconds,
            "seconds_per_step": opt.seconds / max(1, len(opt.history)),
            "solver_seconds": float(sum(r["solver_seconds"] for r in opt.history)),
        },
        "files": {k: Path(v).name for k, v in files.items()},
    }
    write_json(files["summary"], summary)
    return files
