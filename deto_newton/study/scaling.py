"""Scaling over N: time per analysis of the uniform design at fixed settings, fitted exponents."""
from __future__ import annotations

import sys

import numpy as np

from ..analysis import analyze, describe_equilibrium
from ..scene import Scene
from .accuracy import relative
from .progress import progress


def scaling_runs(scene: Scene, sizes, settings, log=sys.stderr) -> tuple[list[dict], list[str]]:
    """One row per (size, setting) of ``settings`` ((Setting, budget in s), ...); χ = f, the
    scene's imposed load.

    A setting stops at the first size where its last time, scaled by the ratio of particle counts,
    predicts more than its budget; what was skipped is returned as a sentence each."""
    rows, skipped, stopped = [], [], set()
    last = {}  # setting label -> (particles, seconds) of its largest run so far
    for nelx, nely in sizes:
        sized = scene.with_overrides(nelx=nelx, nely=nely)
        n = sized.n_particles
        newton_energy = None
        for setting, budget_s in settings:
            if setting.label in stopped:
                continue
            previous_n, previous_s = last.get(setting.label, (n, 0.0))
            if previous_s * n / previous_n > budget_s:
                skipped.append(f"{setting.label}: stopped before N = {n} ({previous_s:.0f} s at N = {previous_n} "
                               f"predicts more than its budget, {budget_s:g} s)")
                stopped.add(setting.label)
                progress(log, f"[scaling N={n}] {skipped[-1]}")
                continue
            res = analyze(sized, None, solver=setting.solver, **setting.kwargs)
            last[setting.label] = (n, res.seconds)
            if setting.solver == "newton":
                newton_energy = res.energy
            rows.append({
                "section": "scaling", "design": "uniform", "n_particles": n, "nelx": nelx, "nely": nely,
                "solver": setting.solver, "setting": setting.label, **setting.kwargs, "seconds": res.seconds,
                "iterations": res.iterations, "force_evaluations": res.force_evaluations,
                "factorisations": res.factorisations, "converged": res.converged, "reason": res.reason,
                "protocol": res.protocol, "stable": res.stable, "snaps": len(res.events), "energy": res.energy,
                "energy_difference_to_newton": None if newton_energy is None else relative(res.energy, newton_energy),
            })
            progress(log, f"[scaling N={n}] {setting.label}: {res.seconds:.3g} s, U {res.energy:.9g} kN·mm, "
                          f"{describe_equilibrium(res)}")
    return rows, skipped


def fitted_exponents(rows: list[dict]) -> dict[str, float]:
    """Per setting, the slope b of log(seconds) = a + b·log(N) over its sizes (two or more)."""
    exponents = {}
    for label in dict.fromkeys(r["setting"] for r in rows):
        own = [r for r in rows if r["setting"] == label and r["converged"]]
        if len({r["n_particles"] for r in own}) >= 2:
            n = np.log([r["n_particles"] for r in own])
            t = np.log([r["seconds"] for r in own])
            exponents[label] = float(np.polyfit(n, t, 1)[0])
    return exponents
