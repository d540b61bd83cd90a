"""The optimisation level of the accuracy study: whole OC runs with each solver, designs compared.

The runs use a small copy of the scene (``small_scene``) where damped dynamics finish in
minutes: the lattice shrunk to the plan's size and every imposed displacement scaled by the
same factor as the width, so the nominal strain is the scene's. Each run's final design is
compared with the first setting's (the Newton quasi-static path) and analysed again on the
quasi-static path at the reference options, so every design's U is measured the same way.
"""
from __future__ import annotations

import sys

import numpy as np

from ..analysis import analyze, describe_equilibrium
from ..optimize import optimize
from ..scene import Scene
from .progress import progress

SOLID = 0.5  # χ above this: solid; below: void (for the fraction of particles that flip)


def small_scene(scene: Scene, nelx: int, nely: int) -> Scene:
    """The scene on a lattice of at most nelx × nely, imposed displacements scaled with the width."""
    lat = scene.lattice
    if lat.nelx <= nelx and lat.nely <= nely:
        return scene
    factor = nelx / lat.nelx
    scaled = {f"imposed.{bc.number}.value": (list(np.multiply(bc.value, factor)) if len(bc.value) > 1
                                             else bc.value[0] * factor)
              for bc in scene.boundary if bc.kind == "imposed"}
    return scene.with_overrides(nelx=nelx, nely=min(nely, lat.nely), **scaled)


def design_difference(chi: np.ndarray, other: np.ndarray) -> tuple[float, float]:
    """(mean |Δχ|, fraction of particles solid in one design and void in the other)."""
    return float(np.mean(np.abs(chi - other))), float(np.mean((chi > SOLID) != (other > SOLID)))


def optimisation_runs(scene: Scene, settings, max_steps: int, reference_options: dict,
                      log=sys.stderr) -> list[dict]:
    """One row per setting: a whole OC run (at most ``max_steps``), its design against the first's."""
    rows, baseline = [], None
    for k, setting in enumerate(settings, start=1):
        opt = optimize(scene, solver=setting.solver, max_steps=max_steps, progress=False, **setting.kwargs)
        eq = opt.equilibrium
        baseline = opt.chi if baseline is None else baseline
        mean_change, flipped = design_difference(opt.chi, baseline)
        again = analyze(scene, opt.chi, solver="newton", protocol="path", **reference_options)
        rows.append({
            "section": "optimisation", "design": "optimised", "n_particles": scene.n_particles,
            "solver": setting.solver, "setting": setting.label, **setting.kwargs,
            "seconds": opt.seconds, "steps": len(opt.history), "reason": opt.reason, "converged": opt.converged,
            "energy": eq.energy, "reaction": eq.reaction, "protocol": eq.protocol, "stable": eq.stable,
            "snaps": len(eq.events), "mean_design_change": mean_change, "flipped_fraction": flipped,
            "reference_energy": again.energy, "reference_stable": again.stable,
            "reference_protocol": again.protocol,
        })
        progress(log, f"[optimisation {k}/{len(settings)}] {setting.label}: {len(opt.history)} steps "
                      f"({opt.reason}) in {opt.seconds:.1f} s, U {eq.energy:.6g} kN·mm ({describe_equilibrium(eq)}), "
                      f"mean |dchi| {mean_change:.3g}, flipped {flipped:.3f}, U on the reference path "
                      f"{again.energy:.6g} ({describe_equilibrium(again)})")
    return rows
