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

from .dynamics import DampedOptions, StepReport, capped_step, run
from .forcefield import ForceField
from .linalg import dot
from .options import resolve
from .problem import EquilibriumProblem
from .result import EquilibriumResult


@dataclass(frozen=True)
class QuickMinOptions(DampedOptions):
    """Quick-min has only the shared damped-dynamics options (the paper's Table 2)."""


@dataclass
class QuickMinState:
    velocity: np.ndarray  # (2N,) mm/µs
    work: np.ndarray  # (2N,) scratch


@dataclass(frozen=True)
class QuickMin:
    """The quick-min integrator: ``init`` and ``step`` over a :class:`QuickMinState`."""

    dt: float  # µs
    dmax: float  # mm
    mass: float  # mg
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


def solve(problem: EquilibriumProblem, options: QuickMinOptions | None = None, *, callback=None,
          trace_path: bool = False, initial_displacements=None, initial_load_factor: float = 0.0,
          **overrides) -> EquilibriumResult:
    """Static equilibrium by quick-min under the paper's ramp-and-relax protocol.

    ``options`` (:class:`QuickMinOptions`, defaults the paper's Table 2) with ``overrides``.
    Converged when every target is reached, at least ``reset_delay`` steps have passed since
    the last velocity reset, and the relative energy change averaged over ``average`` steps is
    below ``etol`` (or, if given, the largest free-DOF force is below ``ftol`` kN).
    ``callback(progress)`` is called every ``callback_every`` steps with a
    :class:`solvers.dynamics.Progress`. ``initial_displacements`` (2N,) and
    ``initial_load_factor`` continue from a given state (fixed DOFs are set to zero,
    prescribed ones to initial_load_factor × target). ``trace_path=True`` records ~50 samples
    (load factor, imposed magnitude, reaction, strain energy) of the dynamic state along the
    ramp, plus the final state, in ``result.path``. Stop reasons: "converged"
    (``stats["criterion"]`` "etol" or "ftol"), "max-steps", "non-finite" (the last finite
    state is returned). Unknown options raise TypeError.
    """
    opts = resolve(QuickMinOptions, "quickmin", options, overrides)
    mass = problem.mass_mg if opts.mass is None else opts.mass
    return run(problem, QuickMin(dt=opts.dt, dmax=opts.dmax, mass=mass), opts, callback=callback,
               trace_path=trace_path, initial_displacements=initial_displacements,
               initial_load_factor=initial_load_factor)
