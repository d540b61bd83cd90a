"""The paper's conclusions of Section 3, each checked against a finished sweep.

Each check states its rule (written before any run, never tuned to agree) and returns a
:class:`Finding`: "reproduced", "not reproduced" or "cannot tell" (a run or curve it needs did
not finish, or a curve did not reach the full load certified stable), with the numbers.
Rules: a relative change the paper quotes is reproduced when ours has its sign and lies within
a factor CHANGE_FACTOR of it; "similar" means within SIMILAR (relative spread); "significantly"
means by more than SIGNIFICANT.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import Curve, central_share, outer_share, relative_change, solid_peak_stress
from .plan import BEAM, GRID_MATERIALS, SETTLEMENT, TOP, run_name

CHANGE_FACTOR = 2.0
SIMILAR = 0.10
SIGNIFICANT = 0.20
BRANCH_SHIFT = 0.05  # the weak design's outer-half share this far above lin's: mass moved to the branches
PLATEAU_STRESS_GPA = 0.477  # the paper's estimate of the weak plateau stress (Sec. 2)


@dataclass(frozen=True)
class Finding:
    source: str  # where the paper says it
    claim: str
    verdict: str  # "reproduced", "not reproduced", "cannot tell"
    evidence: str


class Results:
    """A finished paper sweep: runs by name, curves by (case, design material, material), scenes
    by case, and the geometry sweeps' curves by (parameter, design material or None, material,
    value) (plan.GeometryPoint)."""

    def __init__(self, runs: dict, curves: dict, scenes: dict, geometry: dict | None = None):
        self.runs, self.curves, self.scenes, self.geometry = runs, curves, scenes, geometry or {}

    def curve(self, case, design, material) -> Curve | None:
        return self.curves.get((case, design, material))

    def run(self, case, material, variant="base"):
        return self.runs.get(run_name(case, material, variant))


def _missing(*items) -> str | None:
    """Why a check cannot tell (a needed item absent or incomplete), or None."""
    for item in items:
        if item is None:
            return "a run or evaluation it needs did not finish"
        if isinstance(item, Curve) and not item.complete:
            return f"{item.name} did not reach the full load certified stable ({item.note})"
    return None


def _steps_caveat(results: Results, case: str) -> str:
    """" (not converged: ...)" naming the case's OC runs that stopped before converging."""
    capped = [run for run in results.runs.values() if run.case == case and not run.converged]
    if not capped:
        return ""
    reasons = sorted({run.record.get("reason") for run in capped})
    return f" (designs not converged: {len(capped)} of the case's runs stopped by {', '.join(reasons)})"


def _change(source, claim, ours: float, paper: float, text: str) -> Finding:
    agrees = np.sign(ours) == np.sign(paper) and 1 / CHANGE_FACTOR <= ours / paper <= CHANGE_FACTOR
    return Finding(source, claim, "reproduced" if agrees else "not reproduced",
                   f"{text}: {ours:+.1%} here, {paper:+.1%} in the paper")


def _holds(source, claim, holds: bool, evidence: str) -> Finding:
    return Finding(source, claim, "reproduced" if holds else "not reproduced", evidence)


def _cannot(source, claim, why: str) -> Finding:
    return Finding(source, claim, "cannot tell", why)


def top_findings(r: Results) -> list[Finding]:
    out = []
    lin, weak = r.run(TOP, "lin"), r.run(TOP, "weak")
    source, claim = "Sec. 3.1, Fig. 4c", "the weak design ends with a significantly lower U_tot than the lin design"
    if _missing(lin, weak):
        out.append(_cannot(source, claim, _missing(lin, weak)))
    else:
        ratio = weak.record["energy_kN_mm"] / lin.record["energy_kN_mm"]
        out.append(_holds(source, claim, ratio < 1 - SIGNIFICANT,
                          f"U_tot {weak.record['energy_kN_mm']:.4g} (weak) against {lin.record['energy_kN_mm']:.4g} "
                          f"kN·mm (lin): ratio {ratio:.3f}{_steps_caveat(r, TOP)}"))
    source, claim = "Sec. 3.1, Fig. 4a–b", "for weak, mass moves from the central pillar into the diagonal branches"
    if _missing(lin, weak):
        out.append(_cannot(source, claim, _missing(lin, weak)))
    else:
        scene = r.scenes[TOP]
        share_lin, share_weak = outer_share(scene, lin.chi), outer_share(scene, weak.chi)
        out.append(_holds(source, claim, share_weak > share_lin + BRANCH_SHIFT,
                          f"share of the mass in the outer halves of the span {share_weak:.1%} (weak) against "
                          f"{share_lin:.1%} (lin); rule: at least {BRANCH_SHIFT:.0%} (points) higher; above the "
                          f"centre support {central_share(scene, weak.chi):.1%} against "
                          f"{central_share(scene, lin.chi):.1%}"))
    for material in ("lin", "weak"):
        base = r.run(TOP, material)
        for variant, claim, rule in (
                ("nofilter", f"{material}: no filter " + ("gives the same U_tot" if material == "lin"
                                                          else "reaches a lower U_tot (stuck in a local minimum)"),
                 "same" if material == "lin" else "lower"),
                ("ramp", f"{material}: the paper's damped-dynamics ramp and the slow limit (here the quasi-static "
                         f"path) reach the same U_tot", "same")):
            other = r.run(TOP, material, variant)
            source = "Sec. 3.1, Fig. 4c"
            if _missing(base, other):
                out.append(_cannot(source, claim, _missing(base, other)))
                continue
            change = relative_change(other.record["energy_kN_mm"], base.record["energy_kN_mm"])
            holds = abs(change) < 0.01 if rule == "same" else change < 0
            out.append(_holds(source, claim, holds,
                              f"U_tot {other.record['energy_kN_mm']:.5g} ({variant}) against "
                              f"{base.record['energy_kN_mm']:.5g} kN·mm (base): {change:+.2%}; rule: "
                              + ("within 1 %" if rule == "same" else "lower")))
    lin_lin, weak_lin = r.curve(TOP, "lin", "lin"), r.curve(TOP, "weak", "lin")
    lin_weak, weak_weak = r.curve(TOP, "lin", "weak"), r.curve(TOP, "weak", "weak")
    for claim, a, b, quantity, paper, unit in (
            ("Lin from Weak: the weak design is 11 % less stiff with lin material (53.5 → 47.75 kN/mm)",
             weak_lin, lin_lin, "stiffness_kN_per_mm", 47.75 / 53.5 - 1, "kN/mm"),
            ("Weak from Lin: the lin design's peak force with weak material is 22 % lower (7.83 → 6.12 kN)",
             lin_weak, weak_weak, "peak_kN", 6.12 / 7.83 - 1, "kN"),
            ("Weak from Lin: its energy at u = 0.4 mm is 10 % lower (2.34 → 2.11 kN·mm)",
             lin_weak, weak_weak, "energy_kN_mm", 2.11 / 2.34 - 1, "kN·mm")):
        source = "Sec. 3.1, Fig. 5"
        if _missing(a, b):
            out.append(_cannot(source, claim, _missing(a, b)))
            continue
        va, vb = getattr(a, quantity), getattr(b, quantity)
        out.append(_change(source, claim, relative_change(va, vb), paper,
                           f"{vb:.4g} → {va:.4g} {unit}{_steps_caveat(r, TOP)}"))
    source, claim = "Sec. 2 and 3.1", "solid weak material on its plateau carries about 477 MPa (von Mises)"
    if _missing(weak):
        out.append(_cannot(source, claim, _missing(weak)))
    else:
        stress = solid_peak_stress(weak)
        ratio = stress / PLATEAU_STRESS_GPA
        out.append(_holds(source, claim, 1 / CHANGE_FACTOR <= ratio <= CHANGE_FACTOR,
                          f"largest von Mises among particles with χ ≥ 0.9: {stress * 1e3:.0f} MPa "
                          f"(the paper: 477 MPa); rule: within a factor {CHANGE_FACTOR:g}"))
    return out


def grid_findings(r: Results, case: str) -> list[Finding]:
    """The robustness grid of one case (Fig. 8–9 for the settlement, 12–13 for the beam)."""
    figures = {SETTLEMENT: ("Sec. 3.2, Fig. 8", "Sec. 3.2, Fig. 9"), BEAM: ("Sec. 3.3, Fig. 12", "Sec. 3.3, Fig. 13")}
    own_fig, grid_fig = figures[case]
    curves = {(d, m): r.curve(case, d, m) for d in GRID_MATERIALS for m in GRID_MATERIALS}
    out = []
    lin_curves = [curves[(d, "lin")] for d in GRID_MATERIALS]
    claim = "every design has a similar stiffness with lin material (service performance is robust)"
    if _missing(*lin_curves):
        out.append(_cannot(grid_fig, claim, _missing(*lin_curves)))
    else:
        values = np.array([c.stiffness_kN_per_mm for c in lin_curves])
        spread = (values.max() - values.min()) / values.mean()
        out.append(_holds(grid_fig, claim, spread < SIMILAR,
                          "lin stiffness " + ", ".join(f"{d} design {v:.3g}" for d, v in zip(GRID_MATERIALS, values))
                          + f" kN/mm: spread {spread:.1%}; rule: below {SIMILAR:.0%}"))
    peaks = {key: (None if c is None or not c.complete else c.peak_kN) for key, c in curves.items()}

    claim = "for every material, the design optimised for it is the strongest"
    if any(v is None for v in peaks.values()):
        out.append(_cannot(grid_fig, claim, _missing(*curves.values())))
    else:
        wrong = [m for m in GRID_MATERIALS if max(GRID_MATERIALS, key=lambda d: peaks[(d, m)]) != m]
        out.append(_holds(grid_fig, claim, not wrong,
                          "strongest design per material: " + ", ".join(
                              f"{m}: {max(GRID_MATERIALS, key=lambda d: peaks[(d, m)])} design" for m in GRID_MATERIALS)
                          + _steps_caveat(r, case)))
    own = {m: peaks[(m, m)] for m in GRID_MATERIALS}
    if case == SETTLEMENT:
        out += _settlement_specifics(peaks, own, own_fig, grid_fig, curves)
    else:
        out += _beam_specifics(peaks, own, own_fig, grid_fig, curves, r)
    return out


def _loss(peaks, design, material) -> float:
    """The strength the design loses when the material is ``material`` instead of its own."""
    return 1 - peaks[(design, material)] / peaks[(design, design)]


def _worst_losses(peaks) -> dict:
    """Per design, the largest strength loss over the materials other than its own."""
    return {d: max(_loss(peaks, d, m) for m in GRID_MATERIALS if m != d) for d in GRID_MATERIALS}


def _settlement_specifics(peaks, own, own_fig, grid_fig, curves) -> list[Finding]:
    out = []
    needed = list(curves.values())
    claim = "the weak_t design loses about 80 % of its strength when the material is weak (ca. 5 → 1 kN)"
    if _missing(curves[("weak_t", "weak_t")], curves[("weak_t", "weak")]):
        out.append(_cannot(grid_fig, claim, _missing(curves[("weak_t", "weak_t")], curves[("weak_t", "weak")])))
    else:
        out.append(_change(grid_fig, claim, -_loss(peaks, "weak_t", "weak"), -0.8,
                           f"peak {peaks[('weak_t', 'weak_t')]:.3g} → {peaks[('weak_t', 'weak')]:.3g} kN"))
    claim = "only the weak design loses no strength when the material behaves otherwise"
    if _missing(*needed):
        out.append(_cannot(grid_fig, claim, _missing(*needed)))
    else:
        worst = _worst_losses(peaks)
        holds = worst["weak"] <= 0.0 and all(worst[d] > 0 for d in GRID_MATERIALS if d != "weak")
        out.append(_holds(grid_fig, claim, holds, "largest strength loss per design: "
                          + ", ".join(f"{d} {v:+.1%}" for d, v in worst.items())))
    claim = "own-material strength: weak lowest, weak_c only marginally better, weak_t significantly stronger"
    if _missing(*(curves[(m, m)] for m in GRID_MATERIALS)):
        out.append(_cannot(own_fig, claim, _missing(*(curves[(m, m)] for m in GRID_MATERIALS))))
    else:
        holds = (own["weak"] == min(own.values()) and own["weak_c"] < (1 + SIGNIFICANT) * own["weak"]
                 and own["weak_t"] > (1 + SIGNIFICANT) * own["weak_c"])
        out.append(_holds(own_fig, claim, holds, "peaks " + ", ".join(f"{m} {v:.3g}" for m, v in own.items())
                          + f" kN; rule: weak lowest, weak_c within {SIGNIFICANT:.0%} of it, weak_t more than "
                            f"{SIGNIFICANT:.0%} above weak_c"))
    return out


def _beam_specifics(peaks, own, own_fig, grid_fig, curves, r: Results) -> list[Finding]:
    out = []
    needed = list(curves.values())
    claim = "own-material strength: weak lowest; weak_c and weak_t very similar"
    own_curves = [curves[(m, m)] for m in GRID_MATERIALS]
    if _missing(*own_curves):
        out.append(_cannot(own_fig, claim, _missing(*own_curves)))
    else:
        similar = abs(own["weak_c"] - own["weak_t"]) / max(own["weak_c"], own["weak_t"]) < SIMILAR
        out.append(_holds(own_fig, claim, own["weak"] == min(own.values()) and similar,
                          "peaks " + ", ".join(f"{m} {v:.3g}" for m, v in own.items()) + " kN"))
        claim = "weak_c and weak_t overshoot the lin curve at u < 0.9 mm (strain stiffening)"
        lin = curves[("lin", "lin")]
        over = {}
        for m in ("weak_c", "weak_t"):
            c = curves[(m, m)]
            small = c.displacement_mm < 0.9
            over[m] = bool(np.any(c.reaction_kN[small] > np.interp(c.displacement_mm[small], lin.displacement_mm,
                                                                    lin.reaction_kN)))
        out.append(_holds(own_fig, claim, all(over.values()),
                          ", ".join(f"{m} {'above' if v else 'never above'} lin" for m, v in over.items())))
    claim = "only the weak design keeps a similar strength; weak_c and weak_t designs lose up to half of theirs"
    if _missing(*needed):
        out.append(_cannot(grid_fig, claim, _missing(*needed)))
    else:
        worst = _worst_losses(peaks)
        holds = worst["weak"] < SIMILAR and worst["weak_c"] > 0.3 and worst["weak_t"] > 0.3
        out.append(_holds(grid_fig, claim, holds, "largest strength loss per design: "
                          + ", ".join(f"{d} {v:+.1%}" for d, v in worst.items())
                          + f"; rule: weak below {SIMILAR:.0%}, weak_c and weak_t above 30 %"))
    lin = r.run(BEAM, "lin")
    claim = "the lin design is asymmetric about the horizontal axis, its mass concentrated in the lower half"
    if _missing(lin):
        out.append(_cannot("Sec. 3.3, Fig. 11a", claim, _missing(lin)))
    else:
        y = r.scenes[BEAM].lattice.positions[:, 1]
        lower = float(np.sum(lin.chi[y < 0.5 * (y.min() + y.max())]) / np.sum(lin.chi))
        out.append(_holds("Sec. 3.3, Fig. 11a", claim, lower > 0.5 + 0.5 * SIMILAR,
                          f"share of the mass in the lower half {lower:.1%}; rule: above {50 + 50 * SIMILAR:.0f} %"))
    return out


def all_findings(r: Results) -> list[Finding]:
    return top_findings(r) + grid_findings(r, SETTLEMENT) + grid_findings(r, BEAM)
