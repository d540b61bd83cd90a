"""What the report measures on a finished sweep: the quantities the paper reports per curve
(initial stiffness, peak force, energy at the imposed displacement) and per design (where the
mass sits, how symmetric it is, the stress on the weak plateau)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..output import read_design_npz, read_history_csv, read_json
from ..scene import load_case
from ..sweep import Task
from ..sweep.runner import EVALUATION_FILE

SOLID_CHI = 0.9  # particles at least this solid count as solid material (the plateau-stress check)


@dataclass(frozen=True)
class Curve:
    """One evaluation: a design analysed with one material on the quasi-static path."""

    name: str
    case: str
    design_material: str  # the material the design was optimised for
    material: str  # the material it is evaluated with
    displacement_mm: np.ndarray
    reaction_kN: np.ndarray
    energy_kN_mm: float  # at the imposed displacement
    complete: bool  # converged at the full load, certified stable
    note: str

    @property
    def stiffness_kN_per_mm(self) -> float:
        """Secant stiffness at the curve's first load level (for lin: its initial stiffness)."""
        return float(self.reaction_kN[1] / self.displacement_mm[1]) if len(self.reaction_kN) > 1 else float("nan")

    @property
    def peak_kN(self) -> float:
        return float(np.max(self.reaction_kN))


@dataclass(frozen=True)
class Run:
    """One optimisation's outcome."""

    name: str
    case: str
    material: str
    variant: str
    record: dict
    history: list
    chi: np.ndarray
    von_mises: np.ndarray
    folder: Path

    @property
    def finished(self) -> bool:
        return self.record.get("status") == "done"

    @property
    def converged(self) -> bool:
        """Did the OC run converge (by any of its stop rules: optimize.py's _stop_reason)?"""
        return bool(self.record.get("converged", self.record.get("reason") == "converged"))


def load_curve(root: Path, task: Task, record: dict, design_material: str) -> Curve | None:
    """The evaluation's curve, or None when the task did not finish."""
    if record.get("status") != "done":
        return None
    data = read_json(root / task.name / EVALUATION_FILE)
    complete = bool(data["converged"]) and data["stable"] is True and data["load_factor"] >= 1.0
    note = "" if complete else (f"{data['reason']}, load factor {data['load_factor']:.3g}, "
                                f"stable {data['stable']}")
    return Curve(task.name, task.case, design_material, task.material,
                 np.asarray(data["curve"]["displacement_mm"], dtype=float),
                 np.asarray(data["curve"]["reaction_kN"], dtype=float), float(data["energy_kN_mm"]), complete, note)


def load_run(root: Path, task: Task, record: dict, variant: str) -> Run | None:
    if record.get("status") != "done":
        return None
    folder = root / task.name
    design = read_design_npz(folder / "design.npz")
    return Run(task.name, task.case, task.material, variant, record, read_history_csv(folder / "history.csv"),
               design["chi"], design["von_mises"], folder)


def scene_of(task: Task):
    return load_case(task.case, **task.scene_overrides())


def central_share(scene, chi: np.ndarray) -> float:
    """Share of the mass Σχ above the centre support (three_support_top's pillar): particles
    whose x lies within the span of the fixed bottom-row particles nearest the centre."""
    lat = scene.lattice
    x = lat.positions[:, 0]
    fixed = np.unique(scene.fixed_dofs[:, 0])
    bottom = fixed[lat.rows[fixed] == 0]
    middle = 0.5 * (x.min() + x.max())
    centre = bottom[np.abs(x[bottom] - middle) < 0.25 * (x.max() - x.min())]
    if not len(centre):
        return float("nan")
    inside = (x >= x[centre].min() - 1e-9) & (x <= x[centre].max() + 1e-9)
    return float(np.sum(chi[inside]) / np.sum(chi))


def outer_share(scene, chi: np.ndarray) -> float:
    """Share of the mass Σχ in the outer halves of the span (|x − x_centre| > span / 4): the
    branches that reach for the lateral supports, where the centre-support share saturates
    (the whole column above the centre support is solid in every three_support_top design)."""
    x = scene.lattice.positions[:, 0]
    outer = np.abs(x - 0.5 * (x.min() + x.max())) > 0.25 * (x.max() - x.min())
    return float(np.sum(chi[outer]) / np.sum(chi))


def mirror_asymmetry(scene, chi: np.ndarray) -> float:
    """Mean |χ_i − χ_i'| over particles, i' the mirror image of i about the vertical mid-line
    (0 for a left–right symmetric design; particles without a mirror image are skipped)."""
    image = scene.lattice.mirror_images()
    has_image = image >= 0
    return float(np.mean(np.abs(chi[has_image] - chi[image[has_image]])))


def solid_peak_stress(run: Run) -> float:
    """Largest von Mises stress among solid particles (χ ≥ SOLID_CHI), kN/mm² (GPa)."""
    solid = run.chi >= SOLID_CHI
    return float(np.max(run.von_mises[solid])) if np.any(solid) else float("nan")


def relative_change(new: float, old: float) -> float:
    """(new − old) / old."""
    return float((new - old) / old) if old else float("nan")
