"""Everything a finished run leaves in its output folder: data files and figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .optimize import OptimizationResult
from .output import package_versions, write_design_npz, write_dump, write_history_csv, write_json
from .plots import plot_design, plot_force_displacement, plot_history
from .scene import Scene
from .stresses import particle_volume, virial_stress, von_mises


def design_stresses(scene: Scene, result) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) virial stress [σxx, σyy, σxy] and (N,) von Mises of an equilibrium, kN/mm²."""
    lat = scene.lattice
    volume = particle_volume(lat.nelx, lat.nely, lat.diameter_mm)
    stress = virial_stress(result.positions, lat.bonds, result.bond_forces, volume)
    return stress, von_mises(stress)


def force_displacement(result) -> tuple[np.ndarray, np.ndarray]:
    """The equilibrium path of a result, starting at the origin."""
    if result.path is None:
        return np.array([0.0]), np.array([0.0])
    return np.r_[0.0, result.path.displacement_mm], np.r_[0.0, result.path.reaction_kN]


def write_run(out_dir: Path, scene: Scene, opt: OptimizationResult, solver: str, options: dict) -> dict:
    """Write summary.json, history.csv, design.npz, dump.final.txt and PNG figures; return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lat = scene.lattice
    eq = opt.equilibrium
    stress, svm = design_stresses(scene, eq)
    disp_mm, reaction_kN = force_displacement(eq)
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
        "final": {
            "energy_kN_mm": eq.energy,
            "reaction_kN": eq.reaction,
            "volume_fraction": float(np.mean(opt.chi)),
            "max_von_mises_kN_per_mm2": float(np.max(svm)),
            "equilibrium_reason": eq.reason,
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
