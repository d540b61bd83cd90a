"""Optimality-criteria update (paper Eq. 5) with move limit, bounds and a volume constraint."""
from __future__ import annotations

import numpy as np


class OptimalityCriteriaError(RuntimeError):
    """The OC update cannot proceed (no load reaches the structure, infeasible volume)."""


def oc_update(chi: np.ndarray, s_hat: np.ndarray, volume: float, *, alpha: float = 0.5,
              move: float | np.ndarray = 0.1, chi_min: float = 1e-3, rtol: float = 1e-14,
              max_bisections: int = 400) -> tuple[np.ndarray, float]:
    """New design χ and multiplier λ with Σχ = volume.

    χ_i ← clip(χ_i (ŝ_i/λ)^α, max(χ_min, χ_i − m_i), min(1, χ_i + m_i)), with one move limit m for
    every particle or one per particle; λ by bisection in log λ to relative precision ``rtol``.
    """
    chi = np.asarray(chi, dtype=float)
    s_hat = np.asarray(s_hat, dtype=float)
    if not np.all(np.isfinite(s_hat)):
        raise OptimalityCriteriaError("sensitivities contain NaN or inf; the equilibrium is not valid")
    if np.any(s_hat < 0):
        raise OptimalityCriteriaError(f"sensitivities must be >= 0, min is {s_hat.min():.3g}")
    positive = s_hat > 0
    if not np.any(positive):
        raise OptimalityCriteriaError("all sensitivities are zero: no load reaches the structure")
    lower = np.maximum(chi_min, chi - move)
    upper = np.minimum(1.0, chi + move)
    if not lower.sum() <= volume <= upper.sum():
        raise OptimalityCriteriaError(
            f"target volume {volume:.6g} outside the reachable range [{lower.sum():.6g}, {upper.sum():.6g}]"
        )

    def design(lam):
        return np.clip(chi * (s_hat / lam) ** alpha, lower, upper)

    # λ at which each particle hits its upper / lower bound brackets the root
    s_pos, chi_pos = s_hat[positive], chi[positive]
    log_lo = np.log(np.min(s_pos * (chi_pos / upper[positive]) ** (1 / alpha))) - 1.0
    log_hi = np.log(np.max(s_pos * (chi_pos / lower[positive]) ** (1 / alpha))) + 1.0
    for _ in range(max_bisections):
        if log_hi - log_lo < rtol:
            break
        mid = 0.5 * (log_lo + log_hi)
        if design(np.exp(mid)).sum() > volume:
            log_lo = mid
        else:
            log_hi = mid
    lam = np.exp(0.5 * (log_lo + log_hi))
    return design(lam), float(lam)
