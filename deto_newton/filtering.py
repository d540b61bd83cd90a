"""Sensitivity filter (paper Eq. 7 with exponent β): ŝ_i = Σ_k H_ik χ_k^β s_k / (χ_i^β Σ_k H_ik)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class SensitivityFilter:
    """The weight matrix H (built once per lattice) and its row sums."""

    weights: sp.csr_matrix
    row_sums: np.ndarray
    beta: float = 1.0

    @classmethod
    def from_lattice(cls, lattice, r_min_mm: float, beta: float = 1.0) -> "SensitivityFilter":
        H = lattice.filter_matrix(r_min_mm)
        return cls(weights=H, row_sums=np.asarray(H.sum(axis=1)).ravel(), beta=float(beta))

    def __call__(self, chi: np.ndarray, s: np.ndarray) -> np.ndarray:
        chi_beta = np.asarray(chi, dtype=float) ** self.beta
        return (self.weights @ (chi_beta * s)) / (chi_beta * self.row_sums)
