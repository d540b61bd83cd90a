"""The static-equilibrium problem of a bonded particle network, independent of any optimiser.

DOFs are flat: particle i has DOFs 2i (x) and 2i + 1 (y). Units: mm, kN, mg.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np


@dataclass(frozen=True, eq=False)
class EquilibriumProblem:
    """Everything a solver needs: geometry, bonds, bond scales κ, a potential, constraints, loads.

    ``potential`` is any object with vectorised ``energy(delta)``, ``force(delta)`` and
    ``stiffness(delta)`` (δ in mm, tension positive). Bond energy is κ_b·U(δ_b).
    ``grounding_stiffness`` (kN/mm) adds a spring ½·k_g·u² on every free DOF, to remove
    rigid-body modes of an under-supported scene.
    """

    positions: np.ndarray  # (N, 2) undeformed, mm
    bonds: np.ndarray  # (M, 2) int
    rest_lengths: np.ndarray  # (M,) mm
    kappa: np.ndarray  # (M,) dimensionless bond scale
    potential: object
    fixed_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    prescribed_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    prescribed_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))  # target displacements
    applied_forces: np.ndarray | None = None  # (2N,) kN, None = no applied force
    geometric_nonlinearity: bool = True
    grounding_stiffness: float = 0.0  # kN/mm on every free DOF
    mass_mg: float = 1.0  # particle mass for damped dynamics

    def __post_init__(self):
        n = len(self.positions)
        object.__setattr__(self, "positions", np.asarray(self.positions, dtype=float).reshape(n, 2))
        object.__setattr__(self, "bonds", np.asarray(self.bonds, dtype=np.int64).reshape(-1, 2))
        for name in ("rest_lengths", "kappa", "prescribed_mm"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).ravel())
        for name in ("fixed_dofs", "prescribed_dofs"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.int64).ravel())
        forces = np.zeros(2 * n) if self.applied_forces is None else np.asarray(self.applied_forces, float)
        object.__setattr__(self, "applied_forces", forces.ravel())
        m = len(self.bonds)
        checks = [
            (len(self.rest_lengths) == m, "rest_lengths must have one entry per bond"),
            (len(self.kappa) == m, "kappa must have one entry per bond"),
            (len(self.prescribed_mm) == len(self.prescribed_dofs), "prescribed_mm must match prescribed_dofs"),
            (len(self.applied_forces) == 2 * n, "applied_forces must have 2N entries"),
            (len(np.intersect1d(self.fixed_dofs, self.prescribed_dofs)) == 0, "a DOF is both fixed and prescribed"),
            (np.all(self.kappa >= 0) and np.all(np.isfinite(self.kappa)), "kappa must be finite and >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"EquilibriumProblem: {message}")

    @property
    def n_particles(self) -> int:
        return len(self.positions)

    @property
    def n_dofs(self) -> int:
        return 2 * len(self.positions)

    @cached_property
    def free_dofs(self) -> np.ndarray:
        """Sorted DOFs that are neither fixed nor prescribed."""
        mask = np.ones(self.n_dofs, dtype=bool)
        mask[self.fixed_dofs] = False
        mask[self.prescribed_dofs] = False
        return np.flatnonzero(mask)

    @cached_property
    def constrained_dofs(self) -> np.ndarray:
        return np.concatenate([self.fixed_dofs, self.prescribed_dofs])

    @property
    def has_applied_forces(self) -> bool:
        return bool(np.any(self.applied_forces != 0))

    @property
    def is_linear(self) -> bool:
        """Linear potential with geometric nonlinearity off: one factorisation, one solve."""
        return bool(getattr(self.potential, "is_linear", False)) and not self.geometric_nonlinearity

    def imposed_displacements(self, load_factor: float) -> np.ndarray:
        """(2N,) displacement vector with prescribed DOFs at load_factor × target, zero elsewhere."""
        u = np.zeros(self.n_dofs)
        u[self.prescribed_dofs] = load_factor * self.prescribed_mm
        return u

    def with_kappa(self, kappa: np.ndarray) -> "EquilibriumProblem":
        """The same problem with other bond scales (a new design); its Workspace stays valid."""
        return replace(self, kappa=kappa)
