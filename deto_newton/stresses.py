"""Per-particle virial stresses (paper Eq. 10) and von Mises (Eq. 11), tension positive, kN/mm²."""
from __future__ import annotations

import numpy as np


def particle_volume(nelx: int, nely: int, diameter_mm: float) -> float:
    """V_i = V_tot / N with V_tot = (nelx·D)(nely·D·cos 30°)·t_z and t_z = D (mm³)."""
    n = nelx * nely - nely // 2
    total = (nelx * diameter_mm) * (nely * diameter_mm * np.cos(np.pi / 6)) * diameter_mm
    return total / n


def virial_stress(positions_mm: np.ndarray, bonds: np.ndarray, tensions_kN: np.ndarray,
                  volume_mm3: float) -> np.ndarray:
    """(N, 3) [σxx, σyy, σxy]: σ_i = (1/(2V_i)) Σ_{b∋i} t_b L_b n_b n_bᵀ at the deformed positions."""
    d = positions_mm[bonds[:, 1]] - positions_mm[bonds[:, 0]]
    length = np.hypot(d[:, 0], d[:, 1])
    # t L n nᵀ = (t / L) d dᵀ
    w = tensions_kN / length
    per_bond = np.column_stack([w * d[:, 0] ** 2, w * d[:, 1] ** 2, w * d[:, 0] * d[:, 1]])
    n = len(positions_mm)
    out = np.empty((n, 3))
    for c in range(3):
        out[:, c] = np.bincount(bonds[:, 0], per_bond[:, c], n) + np.bincount(bonds[:, 1], per_bond[:, c], n)
    return out / (2.0 * volume_mm3)


def von_mises(stress: np.ndarray) -> np.ndarray:
    """(N,) sqrt(σxx² − σxx σyy + σyy² + 3σxy²)."""
    sxx, syy, sxy = stress[:, 0], stress[:, 1], stress[:, 2]
    return np.sqrt(sxx**2 - sxx * syy + syy**2 + 3 * sxy**2)
