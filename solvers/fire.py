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

from .dynamics import DampedOptions, StepReport, capped_step, run
from .forcefield import ForceField
from .linalg import dot
from .options import is_number, require, require_bool, require_count, require_optional_positive, require_positive, resolve
from .problem import EquilibriumProblem
from .result import EquilibriumResult

INTEGRATORS = ("semi-implicit", "explicit")


@dataclass(frozen=True)
class FireOptions(DampedOptions):
    """The shared damped-dynamics options (Table 2) plus FIRE 2.0's own, LAMMPS defaults."""

    dt_max: float | None = None  # µs (None: 10 × dt, LAMMPS tmax)
    dt_min: float | None = None  # µs (None: 0.02 × dt, LAMMPS tmin)
    alpha0: float = 0.25
    alpha_shrink: float = 0.99
    dt_grow: float = 1.1
    dt_shrink: float = 0.5
    delay: int = 20  # N_delay
    half_step_back: bool = True
    initial_delay: bool = True
    integrator: str = "semi-implicit"
    max_uphill: int | None = 2000  # stop after this many consecutive P <= 0 steps (LAMMPS vdfmax)

    def __post_init__(self):
        super().__post_init__()
        require_positive(self, "dt_grow", "dt_shrink")
        require_optional_positive(self, "dt_max", "dt_min")
        require_count(self, "delay", minimum=0)
        require_bool(self, "half_step_back", "initial_delay")
        require(self, "integrator", self.integrator in INTEGRATORS, f"is unknown; allowed: {', '.join(INTEGRATORS)}")
        require(self, "max_uphill", self.max_uphill is None or (isinstance(self.max_uphill, int)
                                                                and self.max_uphill >= 0), "must be None or >= 0")
        dt_max, dt_min = self.time_step_bounds()
        require(self, "dt", dt_min <= self.dt <= dt_max, f"must lie in [dt_min, dt_max] = [{dt_min}, {dt_max}]")
        require(self, "alpha0", is_number(self.alpha0) and 0 < self.alpha0 < 1, "must lie in (0, 1)")
        require(self, "alpha_shrink", is_number(self.alpha_shrink) and 0 < self.alpha_shrink <= 1,
                "must lie in (0, 1]")
        require(self, "dt_shrink", self.dt_shrink < 1 <= self.dt_grow, "must be < 1 <= dt_grow")

    def time_step_bounds(self) -> tuple[float, float]:
        """(dt_max, dt_min) in µs, the LAMMPS defaults 10·dt and 0.02·dt where not set."""
        return (10.0 * self.dt if self.dt_max is None else self.dt_max,
                0.02 * self.dt if self.dt_min is None else self.dt_min)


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
    """The FIRE 2.0 integrator: ``init`` and ``step`` over a :class:`FireState`."""

    options: FireOptions
    mass: float  # mg
    dt_max: float  # µs
    dt_min: float  # µs
    name: str = "fire"

    @classmethod
    def from_options(cls, options: FireOptions, mass: float) -> "Fire":
        dt_max, dt_min = options.time_step_bounds()
        return cls(options=options, mass=mass, dt_max=dt_max, dt_min=dt_min)

    @property
    def dt(self) -> float:
        return self.options.dt

    def init(self, n_dofs: int) -> FireState:
        return FireState(velocity=np.zeros(n_dofs), work=np.empty(n_dofs), dt=self.options.dt,
                         alpha=self.options.alpha0)
    def step(self, state: FireState, u: np.ndarray, force: np.ndarray, force_sq: float,
             field: ForceField) -> StepReport:
        """Advance u (in place) by one FIRE step from the force at u."""
        o = self.options
        v, work = state.velocity, state.work
        power = dot(v, force)
        v_sq = dot(v, v)
        mixing = None
        reset, stop = False, None
        if power > 0.0:
            state.uphill_streak = 0
            mixing = (1.0 - state.alpha, state.alpha * math.sqrt(v_sq / force_sq) if force_sq > 0 else 0.0)
            if state.steps - state.last_negative > o.delay:
                state.dt = min(state.dt * o.dt_grow, self.dt_max)
                state.alpha *= o.alpha_shrink
        else:
            state.last_negative = state.steps
            state.uphill_streak += 1
            if not (o.initial_delay and state.steps < o.delay):
                state.alpha = o.alpha0
                if state.dt * o.dt_shrink >= self.dt_min:
                    state.dt *= o.dt_shrink
            reset = v_sq > 0.0
            if reset and o.half_step_back and state.last_dt > 0.0:
                u -= np.multiply(v, 0.5 * state.last_dt, out=work)
                force, _ = field.evaluate(u)
                state.extra_force_evaluations += 1
            v[:] = 0.0
            if o.max_uphill is not None and state.uphill_streak > o.max_uphill:
                stop = "max-uphill"
        largest = float(np.max(np.abs(force if mixing is None else v, out=work))) if len(v) else 0.0
        # right after a reset v = 0: cap with the velocity this step is about to produce
        max_speed = state.dt * largest / self.mass if mixing is None else largest
        dt = capped_step(state.dt, max_speed, o.dmax)
        if o.integrator == "semi-implicit":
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


def solve(problem: EquilibriumProblem, options: FireOptions | None = None, *, callback=None,
          trace_path: bool = False, initial_displacements=None, initial_load_factor: float = 0.0,
          **overrides) -> EquilibriumResult:
    """Static equilibrium by FIRE 2.0 under the paper's ramp-and-relax protocol.

    ``options`` (:class:`FireOptions`) with ``overrides``. Ramp, d_max cap, energy criterion,
    the optional force criterion ``ftol`` and the per-call arguments are as in
    :func:`solvers.quickmin.solve`. Extra stop reason "max-uphill": more than ``max_uphill``
    consecutive steps with F·v ≤ 0.
    """
    opts = resolve(FireOptions, "fire", options, overrides)
    mass = problem.mass_mg if opts.mass is None else opts.mass
    return run(problem, Fire.from_options(opts, mass), opts, callback=callback, trace_path=trace_path,
               initial_displacements=initial_displacements, initial_load_factor=initial_load_factor)
