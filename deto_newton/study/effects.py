"""What each effect costs: one analysis with and without it, and the counters that prove a scene
that does not ask for an effect does not pay for it.

Every timing is the shortest of ``repeats`` cold analyses of the uniform design (χ = f) with
Newton; an effect's share is its extra time over the scene's default analysis and over the mean
step of a short optimisation (whose analyses are warm-started, so a share of a step is an upper
bound of what the effect adds there).
"""
from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ..analysis import analyze, describe_equilibrium
from ..optimize import optimize
from ..plots import plot_design, plot_force_displacement
from ..run_output import design_stresses, force_displacement
from ..scene import Scene
from .progress import progress


@dataclass(frozen=True)
class Effect:
    """An effect as two analyses: the scene (or a variant) with it, and without it."""

    name: str
    with_effect: tuple  # (scene overrides, analysis options)
    without: tuple


def effects_of(scene: Scene) -> tuple[Effect, ...]:
    """The effects measured on ``scene``, each as a (with, without) pair of variants."""
    material = scene.material.potential
    other = "weak" if material == "lin" else material
    return (
        Effect("geometric nonlinearity (on / off)", ({"geometric_nonlinearity": True}, {}),
               ({"geometric_nonlinearity": False}, {})),
        Effect(f"nonlinear potential ({other} / lin)", ({"material": other}, {}), ({"material": "lin"}, {})),
        Effect("geometric nonlinearity with lin bonds (on / off: one factorisation)",
               ({"material": "lin", "geometric_nonlinearity": True}, {}),
               ({"material": "lin", "geometric_nonlinearity": False}, {})),
        Effect("grounding springs (1e-6 k0 / none)", ({"grounding": True}, {}), ({"grounding": False}, {})),
        Effect("quasi-static path (path / full-load continuation)", ({}, {"protocol": "path"}),
               ({}, {"protocol": "continuation"})),
        Effect("force-displacement curve (traced / not)", ({}, {"trace_path": True}), ({}, {})),
        Effect("stability certificate (continuation: certified / not)",
               ({}, {"protocol": "continuation", "certify": True, "estimate_eigenvalue": False}),
               ({}, {"protocol": "continuation", "certify": False})),
        Effect("smallest-eigenvalue estimate (path: estimated / inertia only)",
               ({}, {"estimate_eigenvalue": True}), ({}, {"estimate_eigenvalue": False})),
        Effect("FIRE fallback, not triggered (on / off)", ({}, {"fallback": "fire"}), ({}, {"fallback": None})),
    )


def timed_analysis(scene: Scene, variant: tuple, repeats: int):
    """(shortest wall time of ``repeats`` analyses, the last result) of one variant."""
    overrides, options = variant
    sized = scene.with_overrides(**overrides) if overrides else scene
    best, result = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = analyze(sized, None, solver="newton", **options)
        best = min(best, time.perf_counter() - t0)
    return best, result


def output_seconds(scene: Scene, result, repeats: int) -> tuple[float, float]:
    """Shortest times of the stresses, and of the two figures a run draws, for one equilibrium."""
    stresses, figures = float("inf"), float("inf")
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(repeats):
            t0 = time.perf_counter()
            _, svm = design_stresses(scene, result)
            t1 = time.perf_counter()
            plot_design(Path(folder) / "design.png", result.positions, 0.5 * scene.lattice.diameter_mm,
                        scene.initial_design(), svm)
            plot_force_displacement(Path(folder) / "fd.png", [("", *force_displacement(result))])
            stresses, figures = min(stresses, t1 - t0), min(figures, time.perf_counter() - t1)
    return stresses, figures


def step_seconds(scene: Scene, steps: int) -> float:
    """Mean wall time of an optimisation step (Newton, the scene's settings) over ``steps`` steps."""
    opt = optimize(scene, solver="newton", max_steps=steps, progress=False)
    return sum(r["seconds"] for r in opt.history) / len(opt.history)


def effect_rows(scene: Scene, repeats: int = 3, steps: int = 3, log=sys.stderr) -> list[dict]:
    """One row per effect: time with and without, extra time, share of an analysis and of a step."""
    timed_analysis(scene, ({}, {}), 1)  # the first analysis of a process also pays for imports and caches
    base_seconds, base = timed_analysis(scene, ({}, {}), repeats)
    step = step_seconds(scene, steps)
    progress(log, f"effects: default analysis {base_seconds:.3f} s ({describe_equilibrium(base)}), "
                  f"optimisation step {step:.3f} s")
    rows = []
    for effect in effects_of(scene):
        with_s, with_res = timed_analysis(scene, effect.with_effect, repeats)
        without_s, without_res = timed_analysis(scene, effect.without, repeats)
        rows.append(_row(effect.name, with_s, without_s, base_seconds, step, with_res, without_res))
        progress(log, f"effects: {effect.name}: {with_s:.3f} s with ({describe_equilibrium(with_res)}), "
                      f"{without_s:.3f} s without ({describe_equilibrium(without_res)})")
    for name, extra in zip(("virial and von Mises stresses (computed / not)",
                            "figures: design and force-displacement (drawn / not)"),
                           output_seconds(scene, base, repeats)):
        rows.append(_row(name, base_seconds + extra, base_seconds, base_seconds, step, base, base))
        progress(log, f"effects: {name}: {extra:.3f} s")
    return rows


def _row(name, with_s, without_s, base_seconds, step, with_res, without_res) -> dict:
    extra = with_s - without_s
    return {"effect": name, "seconds_with": with_s, "seconds_without": without_s, "extra_seconds": extra,
            "share_of_analysis": extra / base_seconds, "share_of_step": extra / step,
            "factorisations_with": with_res.factorisations, "factorisations_without": without_res.factorisations,
            "protocol_with": with_res.protocol, "stable_with": with_res.stable,
            "protocol_without": without_res.protocol, "stable_without": without_res.stable}


def structural_facts(scene: Scene) -> dict:
    """Counters showing that what is not asked for is not done (asserted by tests/test_study.py)."""
    linear = analyze(scene.with_overrides(material="lin", geometric_nonlinearity=False), None)
    plain = analyze(scene, None, protocol="continuation", certify=False)
    traced = analyze(scene, None, protocol="continuation", certify=False, trace_path=True)
    return {
        "linear_small_strain_factorisations": linear.factorisations,
        "linear_small_strain_solves": linear.solves,
        "linear_small_strain_protocol": linear.protocol,
        "linear_small_strain_certificate_factorisations": linear.stats["certificate_factorisations"],
        "linear_small_strain_path_traced": linear.path is not None,
        "untraced_path_traced": plain.path is not None,
        "traced_path_traced": traced.path is not None,
        "uncertified_certificate_factorisations": plain.stats["certificate_factorisations"],
        "uncertified_stable": plain.stable,
        "fallback_ran": "fallback" in plain.stats,
    }
