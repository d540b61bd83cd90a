"""The two studies end to end: run every section, collect rows, hand them to the report."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..optimize import optimize
from ..scene import Scene, validate_design
from .accuracy import Reference, reference_row, reference_state, sweep
from .effects import effect_rows, structural_facts
from .fronts import reaches_before
from .optimisation import optimisation_runs, small_scene
from .plans import AccuracyPlan
from .progress import progress
from .scaling import fitted_exponents, scaling_runs


@dataclass
class AccuracyStudy:
    """Everything the accuracy study measured, ready for :mod:`deto_newton.study.report`."""

    scene: Scene
    plan: AccuracyPlan
    design_source: str  # where the optimised design came from
    references: list  # of Reference
    equilibrium: list  # rows
    optimisation: list
    optimisation_scene: Scene
    scaling: list
    scaling_skipped: list  # a sentence per solver setting the scaling level stopped early
    exponents: dict
    seconds: float
    facts: dict = field(default_factory=dict)  # name -> (holds, statement)

    @property
    def rows(self) -> list[dict]:
        return ([reference_row(self.scene, ref) for ref in self.references] + self.equilibrium
                + self.optimisation + self.scaling)


def optimised_design(scene: Scene, plan: AccuracyPlan, design: np.ndarray | None, log) -> tuple[np.ndarray, str]:
    """The given design (checked against the scene), or a short full-load-continuation optimisation."""
    if design is not None:
        return validate_design(scene, design), "given with --design"
    t0 = time.perf_counter()
    opt = optimize(scene, solver="newton", protocol="continuation", max_steps=plan.design_steps, progress=False)
    progress(log, f"optimised design: {len(opt.history)} OC steps ({opt.reason}, protocol continuation) "
                  f"in {time.perf_counter() - t0:.1f} s")
    return opt.chi, (f"Newton OC run with the full-load continuation, {len(opt.history)} steps ({opt.reason}) "
                     f"from chi = f")


def accuracy_study(scene: Scene, plan: AccuracyPlan, design: np.ndarray | None = None,
                   log=sys.stderr) -> AccuracyStudy:
    """Equilibrium level (uniform and optimised design), optimisation level and scaling over N."""
    started = time.perf_counter()
    chi, source = optimised_design(scene, plan, design, log)
    references, rows = [], []
    for name, design_chi in (("uniform", scene.optimization.f), ("optimised", chi)):
        ref = reference_state(scene, name, design_chi, plan.reference, plan.reference_check, log)
        references.append(ref)
        rows += sweep(scene, ref, plan.newton + plan.damped, log)
    small = small_scene(scene, *plan.optimisation_lattice)
    optimisation = optimisation_runs(small, plan.optimisation, plan.optimisation_steps, plan.reference, log)
    scaling, skipped = scaling_runs(scene, plan.scaling_sizes, plan.scaling, log)
    study = AccuracyStudy(scene, plan, source, references, rows, optimisation, small, scaling, skipped,
                          fitted_exponents(scaling), time.perf_counter() - started)
    study.facts = accuracy_facts(references, rows)
    return study


def accuracy_facts(references: list[Reference], rows: list[dict]) -> dict:
    """The qualitative statements of the summary, each with whether it holds on these rows."""
    facts = {"references_stable": (all(ref.result.stable is True for ref in references),
                                   "every reference state is certified stable")}
    for ref in references:
        own = [r for r in rows if r["design"] == ref.design]
        facts[f"{ref.design}_newton_first"] = (
            reaches_before(own, "energy_error", 1e-10, 1e-6),
            f"{ref.design} design: Newton reaches a relative energy error of 1e-10 against the reference "
            f"before either damped solver reaches 1e-6")
        facts[f"{ref.design}_tighter_is_better"] = (
            _tighter_is_better(own),
            f"{ref.design} design: for every solver and step/rate, the tightest tolerance leaves a "
            f"residual and an own-branch energy error no larger than the loosest")
        facts[f"{ref.design}_states_described"] = (
            all(r["protocol"] and "stable" in r for r in own),
            f"{ref.design} design: every run states its protocol and its certificate")
    return facts


def _tighter_is_better(rows: list[dict]) -> bool:
    groups = {}
    for r in rows:
        tolerance = "rtol" if r["solver"] == "newton" else "etol"
        pace = r.get("path_increment") if r["solver"] == "newton" else r.get("rate")
        groups.setdefault((r["solver"], pace), []).append((r[tolerance], r))
    checks = []
    for runs in groups.values():
        if len(runs) < 2:
            continue
        loose, tight = max(runs, key=lambda t: t[0])[1], min(runs, key=lambda t: t[0])[1]
        checks.append(tight["residual_kN"] <= loose["residual_kN"])
        if tight["own_energy_error"] is not None and loose["own_energy_error"] is not None:
            checks.append(tight["own_energy_error"] <= max(loose["own_energy_error"], 1e-14))
    return all(checks)


@dataclass
class EffectsStudy:
    scene: Scene
    rows: list
    facts: dict
    seconds: float


def effects_study(scene: Scene, repeats: int, steps: int, log=sys.stderr) -> EffectsStudy:
    """The effects table and the structural counters on ``scene``."""
    started = time.perf_counter()
    rows = effect_rows(scene, repeats, steps, log)
    return EffectsStudy(scene, rows, structural_facts(scene), time.perf_counter() - started)
