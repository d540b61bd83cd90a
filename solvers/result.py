"""The result type every equilibrium solver returns (Newton, FIRE, quick-min)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bonds import bond_energies, bond_forces, bond_state, grounding_energy, internal_forces
from .problem import EquilibriumProblem
from .stability import NOT_CHECKED, StabilityCertificate


@dataclass
class LoadPath:
    """Equilibrium force–displacement curve, one entry per converged load increment."""

    load_factor: np.ndarray  # (n,) fraction of the target load
    displacement_mm: np.ndarray  # (n,) imposed displacement magnitude (max |target| × load factor)
    reaction_kN: np.ndarray  # (n,) total reaction along the imposed direction
    energy: np.ndarray  # (n,) strain energy, kN·mm


@dataclass(frozen=True)
class SnapEvent:
    """A loss of stability on the quasi-static path and where the structure fell."""

    load_factor: float  # λ where the branch was found unstable (located by bisection)
    stable_load_factor: float  # the largest λ below it still certified stable
    energy_before: float  # Π on the unstable branch, kN·mm
    energy_after: float  # Π of the stable state it fell into, kN·mm
    min_eigenvalue: float | None  # of the true tangent on the unstable branch, kN/mm
    moved_particles: tuple  # ids of the particles that moved most in the snap, largest first
    largest_move_mm: float
    kind: str = "unstable-branch"  # the branch turned unstable ("unstable-branch") or ended ("fold": it jumped)

    @property
    def energy_released(self) -> float:
        return self.energy_before - self.energy_after

    def to_dict(self) -> dict:
        return {"load_factor": self.load_factor, "stable_load_factor": self.stable_load_factor,
                "energy_before": self.energy_before, "energy_after": self.energy_after,
                "energy_released": self.energy_released, "min_eigenvalue": self.min_eigenvalue,
                "moved_particles": [int(i) for i in self.moved_particles], "largest_move_mm": self.largest_move_mm,
                "kind": self.kind}


@dataclass
class EquilibriumResult:
    """Read like scipy.optimize's results: the answer, a flag, a reason, counters."""

    positions: np.ndarray  # (N, 2) deformed, mm
    displacements: np.ndarray  # (N, 2) mm
    elongations: np.ndarray  # (M,) δ, mm
    bond_forces: np.ndarray  # (M,) κ F(δ), kN, tension positive
    bond_energies: np.ndarray  # (M,) κ U(δ), kN·mm
    energy: float  # strain energy Σ κ U (+ grounding springs), kN·mm
    reaction: float  # kN, see reaction_along_imposed
    reactions: np.ndarray  # (2N,) internal force g(u) − f_ext: zero on free DOFs at equilibrium
    converged: bool
    reason: str  # "converged", "max-iterations", "min-increment", "non-finite", "max-steps", ...
    residual_norm: float  # max |g − f_ext| over free DOFs, kN
    path: LoadPath | None = None
    stats: dict = field(default_factory=dict)  # solver-specific extras, documented by each solver
    # counters, the same for every solver
    iterations: int = 0  # Newton iterations, or damped-dynamics steps
    force_evaluations: int = 0  # evaluations of the internal forces
    factorisations: int = 0  # numeric factorisations of a tangent (0 for damped dynamics)
    solves: int = 0  # triangular solves with a factor
    seconds: float = 0.0  # wall time of the solve
    # which equilibrium this is: its stability, and how it was reached
    certificate: StabilityCertificate = NOT_CHECKED  # inertia of the true tangent at this state
    protocol: str = ""  # "path" (quasi-static path), "continuation", "ramp" (damped dynamics), "linear"
    events: tuple = ()  # SnapEvent of every loss of stability met on the way

    @property
    def stable(self) -> bool | None:
        """True / False: certified (un)stable; None: not checked."""
        return self.certificate.stable

    @property
    def min_eigenvalue(self) -> float | None:
        """Estimate of the smallest eigenvalue of the true tangent, kN/mm (None: not estimated)."""
        return self.certificate.min_eigenvalue

    @property
    def success(self) -> bool:
        return self.converged


def reaction_along_imposed(problem: EquilibriumProblem, g: np.ndarray) -> float:
    """Total reaction on the prescribed DOFs along the imposed direction (kN).

    Positive when the structure resists the imposed motion. Under force control (no
    prescribed DOF) it is the total applied load Σ|f|.
    """
    targets = problem.prescribed_mm
    if len(targets) and np.any(targets != 0):
        return float(np.sum(g[problem.prescribed_dofs] * np.sign(targets)))
    return float(np.sum(np.abs(problem.applied_forces)))


def make_result(problem: EquilibriumProblem, u: np.ndarray, converged: bool, reason: str,
                stats: dict, path: LoadPath | None = None, **counters) -> EquilibriumResult:
    """Evaluate every output field of a solver at the final displacement u (2N,).

    ``counters``: iterations, force_evaluations, factorisations, solves, seconds, and
    certificate, protocol, events.
    """
    state = bond_state(problem, u)
    energies = bond_energies(problem, state)
    tensions = bond_forces(problem, state)
    g = internal_forces(problem, u)
    r = g - problem.applied_forces
    free = problem.free_dofs
    energy = float(np.sum(energies)) + grounding_energy(problem, u)
    finite = np.all(np.isfinite(u)) and np.isfinite(energy)
    if not finite and converged:
        converged, reason = False, "non-finite"
    return EquilibriumResult(
        positions=problem.positions + u.reshape(-1, 2),
        displacements=u.reshape(-1, 2).copy(),
        elongations=state.delta,
        bond_forces=tensions,
        bond_energies=energies,
        energy=energy,
        reaction=reaction_along_imposed(problem, g),
        reactions=r,
        converged=bool(converged),
        reason=reason,
        residual_norm=float(np.max(np.abs(r[free]))) if len(free) else 0.0,
        path=path,
        stats=dict(stats),
        **counters,
    )
