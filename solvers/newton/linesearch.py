"""Globalisation: the backtracking line search on Π and the cap on each particle's step."""
from __future__ import annotations

import numpy as np

from .model import Model, Point
from .options import NewtonOptions


def line_search(model: Model, point: Point, step: np.ndarray, slope: float, opts: NewtonOptions,
                predicted: float, max_alpha: float):
    """Armijo line search on Π along ``step``: (point, α, backtracks), point None on failure.

    Backtracks by quadratic interpolation (α ← α/10 where Π is not finite) until
    Π(α) ≤ Π(0) + c·α·slope + slack, the slack being a few ulps of the energy so that steps
    below round-off are not rejected. A full step that gains more than ``expand_ratio`` × the
    quadratic model's ``predicted`` decrease (the tangent overestimates the curvature, as in
    exponential stiffening) is extended, α = 2, 4, ... ≤ ``max_alpha``, while Π decreases.
    """
    eps = np.finfo(float).eps
    slack = 16 * eps * (point.energy_scale + _force_length_scale(point))
    alpha = 1.0
    for backtracks in range(opts.max_backtracks + 1):
        trial = model.point(point.u + alpha * step)
        if trial.finite and trial.energy <= point.energy + opts.armijo * alpha * slope + slack:
            break
        if trial.finite:
            curvature = trial.energy - point.energy - slope * alpha
            guess = -slope * alpha * alpha / (2 * curvature) if curvature > 0 else 0.5 * alpha
            alpha = float(np.clip(guess, 0.1 * alpha, 0.5 * alpha))
        else:
            alpha *= 0.1
    else:
        return None, alpha, opts.max_backtracks
    if alpha == 1.0 and predicted > 0 and point.energy - trial.energy > opts.expand_ratio * predicted:
        while 2 * alpha <= max_alpha:
            longer = model.point(point.u + 2 * alpha * step)
            if not (longer.finite and longer.energy < trial.energy - slack):
                break
            trial, alpha = longer, 2 * alpha
    return trial, alpha, backtracks


def _force_length_scale(point: Point) -> float:
    """Σ|κF|·L (kN·mm): how much round-off in the bond lengths moves the energy."""
    if point.tension is None:
        return 0.0
    return float(np.sum(np.abs(point.tension) * point.state.length))


def clip_particles(step: np.ndarray, max_step: float) -> np.ndarray:
    """``step`` with each particle's move shortened to at most ``max_step``, the others untouched."""
    s = step.reshape(-1, 2)
    length = np.hypot(s[:, 0], s[:, 1])
    return (s * np.minimum(1.0, max_step / np.maximum(length, 1e-300))[:, None]).ravel()


def largest_nodal(step: np.ndarray) -> float:
    """Largest particle move of a (2N,) step, mm."""
    s = step.reshape(-1, 2)
    return float(np.max(np.hypot(s[:, 0], s[:, 1]))) if len(s) else 0.0


def cap_factor(step: np.ndarray, max_step: float) -> float:
    """Factor ≤ 1 that brings the largest nodal step of ``step`` (2N,) down to ``max_step``."""
    largest = largest_nodal(step)
    return 1.0 if largest <= max_step else max_step / largest
