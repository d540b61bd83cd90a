"""Quick-min damped dynamics, the original DETO code's equilibrium solver.

Per step, with F = −∂Π/∂u zero on fixed and prescribed DOFs:
    if v·F < 0:  v = 0                        (velocity reset)
    else:        v = (v·F / F·F) F            (keep only the velocity along the force)
    dt' = min(dt, dmax / max|v|)
    x  ← x + dt' v
    v  ← v + dt' F / m                        (explicit Euler)
then the prescribed DOFs advance by rate·dt' toward their targets (:mod:`solvers.dynamics`).
Units: mm, kN, mg, µs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import RESET_DELAY, ForceField, StepReport, capped_step, check_positive, dot, reject_unknown, run
from .problem import EquilibriumProblem
from .result import EquilibriumResult


@dataclass
class QuickMinState:
    velocity: np.ndarray  # (2N,) mm/µs
    work: np.ndarray  # (2N,) scratch


@dataclass(frozen=True)
class QuickMin:
    """The quick-min integrator: ``init`` and ``step`` over a :class:`QuickMinState`."""

    dt: float = 0.02  # µs
    dmax: float = 0.02  # mm
    mass: float = 1.0  # mg
    name: str = "quickmin"

    def init(self, n_dofs: int) -> QuickMinState:
        return QuickMinState(velocity=np.zeros(n_dofs), work=np.empty(n_dofs))

    def step(self, state: QuickMinState, u: np.ndarray, force: np.ndarray, force_sq: float,
             field: ForceField | None = None) -> StepReport:
        """Advance u (in place) by one quick-min step from the force at u."""
        v, work = state.velocity, state.work
        v_dot_f = dot(v, force)
        reset = v_dot_f < 0.0
        if reset or force_sq == 0.0:
            v[:] = 0.0
        else:
            np.multiply(force, v_dot_f / force_sq, out=v)
        dt = capped_step(self.dt, float(np.max(np.abs(v, out=work))) if len(v) else 0.0, self.dmax)
        u += np.multiply(v, dt, out=work)
        v += np.multiply(force, dt / self.mass, out=work)
        return StepReport(dt_us=dt, velocity_reset=reset)


OPTIONS = ("dt", "dmax", "mass", "etol", "ftol", "rate", "average", "reset_delay", "max_steps", "callback",
           "callback_every", "trace_path", "initial_displacements", "initial_load_factor", "accumulate")


def solve(problem: EquilibriumProblem, *, dt: float = 0.02, dmax: float = 0.02, mass: float | None = None,
          etol: float | None = 1e-8, ftol: float | None = None, rate: float = 1e-4, average: int = 10,
          reset_delay: int = RESET_DELAY, max_steps: int | None = None, callback=None,
          callback_every: int = 1000, trace_path: bool = False, initial_displacements=None,
          initial_load_factor: float = 0.0, accumulate: str = "sparse", **unknown) -> EquilibriumResult:
    """Static equilibrium by quick-min under the paper's ramp-and-relax protocol.

    Defaults are the paper's Table 2: dt = 0.02 µs, dmax = 0.02 mm, etol = 1e-8,
    rate = 1e-4 mm/µs; ``mass`` defaults to ``problem.mass_mg`` (1 mg). Converged when every
    target is reached, at least ``reset_delay`` steps have passed since the last velocity
    reset, and the relative energy change averaged over ``average`` steps is below ``etol``
    (or, if given, the largest free-DOF force is below ``ftol`` kN). ``max_steps`` defaults
    to 10^6 plus twice the nominal ramp length. ``callback(progress)`` is called every
    ``callback_every`` steps with a :class:`solvers.dynamics.Progress`.
    ``initial_displacements`` (2N,) and ``initial_load_factor`` continue from a given state
    (fixed DOFs are set to zero, prescribed ones to initial_load_factor × target).
    ``trace_path=True`` records ~50 samples (load factor, imposed magnitude, reaction, strain
    energy) of the dynamic state along the ramp, plus the final state, in ``result.path``.
    ``accumulate`` picks the force accumulation ("sparse" incidence product or "bincount").
    Stop reasons: "converged" (``stats["criterion"]`` "etol" or "ftol"), "max-steps",
    "non-finite" (the last finite state is returned). Unknown options raise TypeError.
    """
    reject_unknown("quickmin", unknown, OPTIONS)
    mass = problem.mass_mg if mass is None else mass
    check_positive("quickmin", dt=dt, dmax=dmax, mass=mass, rate=rate, callback_every=callback_every)
    return run(problem, QuickMin(dt=dt, dmax=dmax, mass=mass), rate=rate, etol=etol, ftol=ftol,
               average=average, reset_delay=reset_delay, max_steps=max_steps, callback=callback,
               callback_every=callback_every, trace_path=trace_path,
               initial_displacements=initial_displacements, initial_load_factor=initial_load_factor,
               accumulate=accumulate)
