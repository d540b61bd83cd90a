"""Per-step recorded quantities ("thermo" in the original DETO2D code): positions and net bond forces."""
from __future__ import annotations

import numpy as np

QUANTITIES = ("x", "y", "Fx", "Fy")


def thermo_columns(thermo, positions_mm: np.ndarray, internal_forces_kN: np.ndarray) -> dict:
    """{"x_12": ..., "Fy_40": ...} for each (quantity, particle) in ``thermo``.

    x, y: deformed position (mm); Fx, Fy: net force the bonds exert on the particle (kN),
    i.e. minus the internal-force gradient ∂U/∂u of that particle.
    """
    out = {}
    for quantity, particle in thermo:
        if quantity in ("x", "y"):
            value = positions_mm[particle, "xy".index(quantity)]
        else:
            value = -internal_forces_kN[2 * particle + "xy".index(quantity[1])]
        out[f"{quantity}_{particle}"] = float(value)
    return out
