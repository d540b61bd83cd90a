"""Bond penalisation κ_b = χ_i^p χ_j^p and the sensitivity s_i = ∂U_tot/∂χ_i."""
from __future__ import annotations

import numpy as np


def bond_penalty(chi: np.ndarray, bonds: np.ndarray, p: float) -> np.ndarray:
    """(M,) κ_b = χ_i^p χ_j^p for bond b = (i, j)."""
    chi_p = np.asarray(chi, dtype=float) ** p
    return chi_p[bonds[:, 0]] * chi_p[bonds[:, 1]]


def sensitivities(chi: np.ndarray, bonds: np.ndarray, unit_energies: np.ndarray, p: float) -> np.ndarray:
    """(N,) s_i = Σ_{b∋i} p χ_i^{p−1} χ_j^p U(δ_b) ≥ 0, kN·mm.

    ``unit_energies`` are the unpenalised bond energies U(δ_b) at the converged equilibrium.
    """
    chi = np.asarray(chi, dtype=float)
    i, j = bonds[:, 0], bonds[:, 1]
    chi_p = chi**p
    dchi_p = p * chi ** (p - 1)
    n = len(chi)
    return np.bincount(i, weights=dchi_p[i] * chi_p[j] * unit_energies, minlength=n) + np.bincount(
        j, weights=dchi_p[j] * chi_p[i] * unit_energies, minlength=n
    )
