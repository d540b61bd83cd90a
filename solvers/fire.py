"""FIRE (Bitzek et al. 2006) with the FIRE 2.0 refinements (Guénolé et al. 2020).

Follows LAMMPS ``min_style fire`` (its defaults, its order of operations). Per step, with
P = F·v and F zero on fixed and prescribed DOFs:
    P > 0:  mixing v ← (1 − α) v + α |v| F/|F| (applied after the velocity update);
            after more than ``delay`` steps since the last P ≤ 0: dt ← min(dt·dt_grow, dt_max),
            α ← α·alpha_shrink.
    P ≤ 0:  α ← alpha0 and dt ← dt·dt_shrink (not below dt_min; neither during the first
            ``delay`` steps when ``initial_delay``); half step back x ← x − ½ dt_last v;
            v ← 0 (a velocity reset).
    dt' = min(dt, dmax / max|v|)   (v estimated as dt F/m right after a reset)
    semi-implicit Euler: v ← v + dt' F/m, mix, x ← x + dt' v.
Ramp, d_max cap and convergence are those of :mod:`solvers.dynamics`, as for quick-min.
Units: mm, kN, mg, µs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dynamics import RESET_DELAY, ForceField, StepReport, capped_step, check_positive, dot, reject_unknown, run
from .problem import EquilibriumProblem
from .result import EquilibriumResult

INTEGRATORS = ("semi-implicit", "explicit")


@dataclass
class FireState:
    velocity: np.ndarray  # (2N,) mm/µs
    work: np.ndarray  # (2N,) scratch
    dt: float  # current time step, µs (before the d_max cap)
    alpha: float  # current mixing coefficient
    steps: int = 0
    last_negative: int = 0  # step index of the last P <= 0
    uphill_streak: int = 0  # consecutive steps with P <= 0
    last_dt: float = 0.0  # length of the previous step, µs (for the half step back)
    extra_force_evaluations: int = 0  # force re-evaluations after a half step back


@dataclass(frozen=True)
class Fire:
    """The FIRE 2.0 integrator: ``init`` and ``step`` over a :class:`FireState`. LAMMPS defaults."""

    dt: float = 0.02  # initial time step, µs
    dmax: float = 0.02  # mm
    mass: float = 1.0  # mg
    dt_max: float = 0.2  # µs (LAMMPS tmax = 10 × dt)
    dt_min: float = 0.0004  # µs (LAMMPS tmin = 0.02 × dt)
    alpha0: float = 0.25
    alpha_shrink: float = 0.99
    dt_grow: float = 1.1
    dt_shrink: float = 0.5
    delay: int = 20  # N_delay
    half_step_back: bool = True
    initial_delay: bool = True
    integrator: str = "semi-implicit"
    max_uphill: int | None = 2000  # stop after this many consecutive P <= 0 steps (LAMMPS vdfmax)
    name: str = "fire"

    def init(self, n_dofs: int) -> FireState:
        return FireState(velocity=np.zeros(n_dofs), work=np.empty(n_dofs), dt=self.dt, alpha=self.alpha0)

    def step(self, state: FireState, u: np.ndarray, force: np.ndarray, force_sq: float,
             field: ForceField) -> StepReport:
        """Advance u (in place) by one FIRE step from the force at u."""
        v, work = state.velocity, state.work
        power = dot(v, force)
        v_sq = dot(v, v)
        mixing = None
        reset, stop = False, None
        if power > 0.0:
            state.uphill_streak = 0
            mixing = (1.0 - state.alpha, state.alpha * math.sqrt(v_sq / force_sq) if force_sq > 0 else 0.0)
            if state.steps - state.last_negative > self.delay:
                state.dt = min(state.dt * self.dt_grow, self.dt_max)
                state.alpha *= self.alpha_shrink
        else:
            state.last_negative = state.steps
            state.uphill_streak += 1
            if not (self.initial_delay and state.steps < self.delay):
                state.alpha = self.alpha0
                if state.dt * self.dt_shrink >= self.dt_min:
                    state.dt *= self.dt_shrink
            reset = v_sq > 0.0
            if reset and self.half_step_back and state.last_dt > 0.0:
                u -= np.multiply(v, 0.5 * state.last_dt, out=work)
                force, _ = field.evaluate(u)
                state.extra_force_evaluations += 1
            v[:] = 0.0
            if self.max_uphill is not None and state.uphill_streak > self.max_uphill:
                stop = "max-uphill"
        largest = float(np.max(np.abs(force if mixing is None else v, out=work))) if len(v) else 0.0
        # right after a reset v = 0: cap with the velocity this step is about to produce
        max_speed = state.dt * largest / self.mass if mixing is None else largest
        dt = capped_step(state.dt, max_speed, self.dmax)
        if self.integrator == "semi-implicit":
            v += np.multiply(force, dt / self.mass, out=work)
            if mixing is not None:
                v *= mixing[0]
                v += np.multiply(force, mixing[1], out=work)
            u += np.multiply(v, dt, out=work)
        else:
            if mixing is not None:
                v *= mixing[0]
                v += np.multiply(force, mixing[1], out=work)
            u += np.multiply(v, dt, out=work)
            v += np.multiply(force, dt / self.mass, out=work)
        state.last_dt = dt
        state.steps += 1
        return StepReport(dt_us=dt, velocity_reset=reset, stop=stop)


OPTIONS = ("dt", "dmax", "mass", "etol", "ftol", "rate", "average", "reset_delay", "max_steps", "callback",
           "callback_every", "trace_path", "initial_displacements", "initial_load_factor", "accumulate",
           "dt_max", "dt_min", "alpha0", "alpha_shrink", "dt_grow", "dt_shrink", "delay", "half_step_back",
           "initial_delay", "integrator", "max_uphill")


def solve(problem: EquilibriumProblem, *, dt: float = 0.02, dmax: float = 0.02, mass: float | None = None,
          etol: float | None = 1e-8, ftol: float | None = None, rate: float = 1e-4, average: int = 10,
          reset_delay: int = RESET_DELAY, max_steps: int | None = None, callback=None,
          callback_every: int = 1000, trace_path: bool = False, initial_displacements=None,
          initial_load_factor: float = 0.0, accumulate: str = "sparse",
          dt_max: float | None = None, dt_min: float | None = None, alpha0: float = 0.25,
          alpha_shrink: float = 0.99, dt_grow: float = 1.1, dt_shrink: float = 0.5, delay: int = 20,
          half_step_back: bool = True, initial_delay: bool = True, integrator: str = "semi-implicit",
          max_uphill: int | None = 2000, **unknown) -> EquilibriumResult:
    """Static equilibrium by FIRE 2.0 under the paper's ramp-and-relax protocol.

    ``dt`` is the initial step; ``dt_max`` and ``dt_min`` default to 10·dt and 0.02·dt
    (LAMMPS tmax, tmin). Ramp, d_max cap, energy criterion (``etol``, ``average``,
    ``reset_delay``), the optional force criterion ``ftol`` (kN, max |F| over free DOFs),
    ``max_steps``, ``callback`` and the initial state are as in :func:`solvers.quickmin.solve`.
    Extra stop reason "max-uphill": more than ``max_uphill`` consecutive steps with F·v ≤ 0.
    """
    reject_unknown("fire", unknown, OPTIONS)
    mass = problem.mass_mg if mass is None else mass
    dt_max = 10.0 * dt if dt_max is None else dt_max
    dt_min = 0.02 * dt if dt_min is None else dt_min
    check_positive("fire", dt=dt, dmax=dmax, mass=mass, rate=rate, dt_max=dt_max, dt_min=dt_min,
                   dt_grow=dt_grow, dt_shrink=dt_shrink, callback_every=callback_every)
    if integrator not in INTEGRATORS:
        raise ValueError(f"fire.solve: integrator={integrator!r}; allowed: {', '.join(INTEGRATORS)}")
    if not (dt_min <= dt <= dt_max and 0 < alpha0 < 1 and 0 < alpha_shrink <= 1 and dt_shrink < 1 <= dt_grow):
        raise ValueError("fire.solve: need dt_min <= dt <= dt_max, 0 < alpha0 < 1, 0 < alpha_shrink <= 1, "
                         "dt_shrink < 1 <= dt_grow")
    fire = Fire(dt=dt, dmax=dmax, mass=mass, dt_max=dt_max, dt_min=dt_min, alpha0=alpha0,
                alpha_shrink=alpha_shrink, dt_grow=dt_grow, dt_shrink=dt_shrink, delay=delay,
                half_step_back=half_step_back, initial_delay=initial_delay, integrator=integrator,
                max_uphill=max_uphill)
    return run(problem, fire, rate=rate, etol=etol, ftol=ftol, average=average, reset_delay=reset_delay,
               max_steps=max_steps, callback=callback, callback_every=callback_every, trace_path=trace_path,
               initial_displacements=initial_displacements, initial_load_factor=initial_load_factor,
               accumulate=accumulate)
