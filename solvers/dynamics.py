"""Shared machinery of the damped-dynamics solvers (quick-min, FIRE).

The protocol is the paper's (DESIGN.md, "Damped dynamics"): start from the undeformed
state, ramp each prescribed DOF toward its target at ``rate`` mm/µs of simulated time,
cap each step so that no coordinate moves more than ``dmax`` mm, and stop once every
target is reached and the relative strain-energy change |U − U_prev| / U_prev, averaged
over blocks of ``average`` steps, is below ``etol``.

An integrator (:class:`solvers.quickmin.QuickMin`, :class:`solvers.fire.Fire`) only says
how one step moves the state; :func:`run` holds the loop, the convergence test, the
monitor and the bookkeeping, in one place, for both.

``stats`` (extras of both): solver, simulated_time_us, velocity_resets, energy_evaluations,
ramp_steps (steps when every target was reached), criterion ("etol" or "ftol"),
relative_energy_change (last block mean), load_factor, dt_final_us. Steps are the result's
``iterations``.

Units: mm, kN, mg, µs (F/m in kN/mg is an acceleration in mm/µs²).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .forcefield import ACCUMULATE, ForceField
from .linalg import dot
from .options import is_number, require, require_count, require_optional_positive, require_positive
from .problem import EquilibriumProblem
from .result import EquilibriumResult, LoadPath, make_result, reaction_along_imposed
from .stability import DEFAULT_RELATIVE_TOLERANCE, NOT_CHECKED, certify

PATH_POINTS = 50  # load-path samples along the ramp when trace_path=True


# --- options: the paper's Table 2, written once -------------------------------------------


@dataclass(frozen=True)
class DampedOptions:
    """What quick-min and FIRE share. Defaults: the paper's Table 2."""

    dt: float = 0.02  # time step, µs (FIRE: the initial one)
    dmax: float = 0.02  # largest move of a coordinate per step, mm
    mass: float | None = None  # particle mass, mg (None: problem.mass_mg, 1 mg)
    etol: float | None = 1e-8  # averaged relative energy change to stop at (None: off)
    ftol: float | None = None  # max |F| over free DOFs to stop at, kN (None: off)
    rate: float = 1e-4  # ramp rate of the imposed displacements, mm/µs
    average: int = 10  # steps per block of the energy criterion
    reset_delay: int = 10  # steps after a velocity reset before the energy criterion is checked
    max_steps: int | None = None  # None: 10^6 plus twice the nominal ramp length
    callback_every: int = 1000  # steps between callback calls
    accumulate: str = "sparse"  # force accumulation: "sparse" incidence product or "bincount"
    certify: bool = True  # stability certificate of the final state (solvers.stability)
    estimate_eigenvalue: bool = True  # ... with its smallest eigenvalue and mode
    certificate_tolerance: float = DEFAULT_RELATIVE_TOLERANCE  # eigenvalues below −this × max K_ii: unstable

    def __post_init__(self):
        require_positive(self, "dt", "dmax", "rate")
        require_optional_positive(self, "mass", "ftol")
        require(self, "etol", self.etol is None or (is_number(self.etol) and self.etol >= 0),
                "must be None or a number >= 0")
        require_count(self, "average", "callback_every")
        require_count(self, "reset_delay", minimum=0)
        require(self, "max_steps", self.max_steps is None or (isinstance(self.max_steps, int)
                                                              and self.max_steps >= 0), "must be None or >= 0")
        require(self, "accumulate", self.accumulate in ACCUMULATE, f"is unknown; allowed: {', '.join(ACCUMULATE)}")
        require_positive(self, "certificate_tolerance")


# --- the imposed-displacement ramp ------------------------------------------------------


@dataclass
class Ramp:
    """Prescribed DOFs moving toward their targets at ``rate`` mm/µs, each clamped at its own
    target (a DOF with a smaller target gets there earlier)."""

    dofs: np.ndarray
    targets: np.ndarray  # mm
    rate: float  # mm/µs
    reached: bool = False

    def start(self, u: np.ndarray, load_factor: float) -> None:
        u[self.dofs] = load_factor * self.targets
        self.reached = bool(np.all(u[self.dofs] == self.targets))

    def advance(self, u: np.ndarray, dt_us: float) -> None:
        """Move every prescribed DOF of u by rate·dt toward its target, landing exactly on it."""
        if self.reached:
            return
        current = u[self.dofs]
        gap = self.targets - current
        move = self.rate * dt_us
        arrived = np.abs(gap) <= move * (1.0 + 1e-9)  # no sliver step from round-off in the sum
        u[self.dofs] = np.where(arrived, self.targets, current + np.sign(gap) * move)
        self.reached = bool(np.all(arrived))

    def magnitude(self, u: np.ndarray) -> float:
        """Current imposed displacement magnitude max |u_p|, mm."""
        return float(np.max(np.abs(u[self.dofs]))) if len(self.dofs) else 0.0

    def load_factor(self, u: np.ndarray) -> float:
        scale = float(np.max(np.abs(self.targets))) if len(self.targets) else 0.0
        return self.magnitude(u) / scale if scale > 0 else 1.0

    def nominal_time_us(self, u: np.ndarray) -> float:
        """Simulated time the ramp still needs, µs."""
        if self.reached or not len(self.dofs):
            return 0.0
        return float(np.max(np.abs(self.targets - u[self.dofs]))) / self.rate


# --- the step cap and the convergence monitor -------------------------------------------


def capped_step(dt_us: float, max_speed: float, dmax_mm: float) -> float:
    """dt' = min(dt, dmax / max|v|): no coordinate moves more than dmax in one step.

    ``max_speed`` is the largest velocity component (the LAMMPS convention, which the
    original code follows), so a particle moves at most √2·dmax.
    """
    if max_speed * dt_us > dmax_mm:
        return dmax_mm / max_speed
    return dt_us


def relative_change(energy: float, previous: float) -> float:
    """|U − U_prev| / |U_prev|; 0 when both are 0, inf when only U_prev is."""
    if previous == 0.0:
        return 0.0 if energy == 0.0 else math.inf
    return abs(energy - previous) / abs(previous)


@dataclass
class EnergyMonitor:
    """The paper's averaged relative-energy criterion, fed one strain energy per step."""

    average: int = 10  # steps per block
    previous: float = math.nan
    block_sum: float = 0.0
    block_count: int = 0
    last_average: float = math.nan  # mean relative change of the last complete block

    def add(self, energy: float) -> float | None:
        """Record U of this step; return the block mean when a block completes."""
        previous, self.previous = self.previous, energy
        if math.isnan(previous):
            return None
        self.block_sum += relative_change(energy, previous)
        self.block_count += 1
        if self.block_count < self.average:
            return None
        self.last_average = self.block_sum / self.block_count
        self.block_sum, self.block_count = 0.0, 0
        return self.last_average


# --- integrators and progress reports ---------------------------------------------------


@dataclass(frozen=True)
class StepReport:
    """What one integrator step tells the driver."""

    dt_us: float  # step length actually used (after the d_max cap)
    velocity_reset: bool  # velocities were zeroed this step
    stop: str | None = None  # an integrator's own stop reason (FIRE: "max-uphill")


class Integrator(Protocol):
    name: str

    def init(self, n_dofs: int): ...

    def step(self, state, u: np.ndarray, force: np.ndarray, force_sq: float,
             field: ForceField) -> StepReport: ...


@dataclass(frozen=True)
class Progress:
    """Handed to ``callback`` every ``callback_every`` steps (one log line's worth)."""

    solver: str
    step: int
    time_us: float
    load_factor: float
    energy: float  # strain energy, kN·mm (nan while ramping: not evaluated then)
    max_force: float  # max |F| over free DOFs, kN
    dt_us: float  # last step length
    relative_energy_change: float  # last block average (nan before the first block)

    def line(self) -> str:
        return (f"{self.solver:8s} step {self.step:8d}  t {self.time_us:10.3f} us  "
                f"load {self.load_factor:6.4f}  U {self.energy:.9e}  fmax {self.max_force:.3e}  "
                f"dt {self.dt_us:.3e}  dU/U {self.relative_energy_change:.2e}")


def initial_state(problem: EquilibriumProblem, initial_displacements) -> np.ndarray:
    """Flat (2N,) starting displacement: zero (undeformed) unless given; fixed DOFs at zero."""
    u = np.zeros(problem.n_dofs)
    if initial_displacements is not None:
        given = np.asarray(initial_displacements, dtype=float).ravel()
        if given.shape != u.shape or not np.all(np.isfinite(given)):
            raise ValueError(f"initial_displacements must be {problem.n_dofs} finite values (2N or (N, 2))")
        u[:] = given
    u[problem.fixed_dofs] = 0.0
    return u


# --- the driver -------------------------------------------------------------------------


@dataclass
class _Counters:
    steps: int = 0
    time_us: float = 0.0
    velocity_resets: int = 0
    last_reset: int = 0  # step count right after the last velocity reset (0 = the start)
    force_evaluations: int = 0
    energy_evaluations: int = 0
    ramp_steps: int | None = None  # steps taken when every target was reached
    path: list = field(default_factory=list)


def run(problem: EquilibriumProblem, integrator: Integrator, opts: DampedOptions, *,
        callback: Callable[[Progress], object] | None, trace_path: bool, initial_displacements,
        initial_load_factor: float) -> EquilibriumResult:
    """Drive ``integrator`` under the paper's ramp-and-relax protocol; see the module docstring.

    Each step: evaluate F (and U once the targets are reached) at the current state; test
    convergence; let the integrator move free DOFs; advance the ramp by the step length used.
    The energy criterion waits ``reset_delay`` steps after a velocity reset; the force
    criterion (a property of the state alone) only waits for the targets.
    Stops with reason "converged" (stats["criterion"] "etol" or "ftol"), "max-steps",
    "non-finite" (returning the last finite state) or an integrator's own reason.
    """
    if not 0.0 <= initial_load_factor <= 1.0:
        raise ValueError(f"initial_load_factor={initial_load_factor!r} must lie in [0, 1]")
    etol, ftol, reset_delay, max_steps = opts.etol, opts.ftol, opts.reset_delay, opts.max_steps
    force_field = ForceField.build(problem, opts.accumulate)
    u = initial_state(problem, initial_displacements)
    ramp = Ramp(problem.prescribed_dofs, problem.prescribed_mm, opts.rate)
    ramp.start(u, initial_load_factor)
    if max_steps is None:  # generous: twice the nominal ramp at the initial dt, plus 10^6
        max_steps = 1_000_000 + 2 * int(ramp.nominal_time_us(u) / integrator.dt)
    use_etol = bool(etol) and etol > 0
    state = integrator.init(problem.n_dofs)
    monitor = EnergyMonitor(opts.average)
    count = _Counters()
    last_finite = u.copy()
    next_path_point = initial_load_factor
    reason, criterion, dt_used = None, None, 0.0
    started = time.perf_counter()

    def record_path_point():
        g = force_field.internal_forces(u)
        count.path.append((ramp.load_factor(u), ramp.magnitude(u), reaction_along_imposed(problem, g),
                           force_field.strain_energy(u)))

    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        while True:
            settled = ramp.reached
            if settled and count.ramp_steps is None:
                count.ramp_steps = count.steps
            need_energy = settled and use_etol
            force, energy = force_field.evaluate(u, need_energy)
            count.force_evaluations += 1
            count.energy_evaluations += need_energy
            force_sq = dot(force, force)
            if not math.isfinite(force_sq) or (need_energy and not math.isfinite(energy)):
                reason, u = "non-finite", last_finite
                break
            block_mean = monitor.add(energy) if need_energy else None
            eligible = settled and count.steps - count.last_reset >= reset_delay
            if eligible and block_mean is not None and block_mean < etol:
                reason, criterion = "converged", "etol"
            elif settled and ftol is not None and np.max(np.abs(force)) < ftol:
                reason, criterion = "converged", "ftol"
            if callback is not None and (count.steps % opts.callback_every == 0 or reason):
                callback(Progress(integrator.name, count.steps, count.time_us, ramp.load_factor(u), energy,
                                  float(np.max(np.abs(force))), dt_used, monitor.last_average))
            if trace_path and not settled and ramp.load_factor(u) >= next_path_point:
                record_path_point()
                next_path_point += 1.0 / PATH_POINTS
            if reason:
                break
            if count.steps >= max_steps:
                reason = "max-steps"
                break
            np.copyto(last_finite, u)
            report = integrator.step(state, u, force, force_sq, force_field)
            dt_used = report.dt_us
            ramp.advance(u, dt_used)
            count.steps += 1
            count.time_us += dt_used
            if report.velocity_reset:
                count.velocity_resets += 1
                count.last_reset = count.steps
            if report.stop:
                reason = report.stop
                break
        if trace_path and reason != "non-finite":
            record_path_point()
        path = None
        if trace_path and count.path:
            cols = np.array(count.path, dtype=float).T
            path = LoadPath(load_factor=cols[0], displacement_mm=cols[1], reaction_kN=cols[2], energy=cols[3])
        stats = {
            "solver": integrator.name,
            "simulated_time_us": count.time_us,
            "velocity_resets": count.velocity_resets,
            "energy_evaluations": count.energy_evaluations,
            "ramp_steps": count.ramp_steps,
            "criterion": criterion,
            "relative_energy_change": monitor.last_average,
            "load_factor": ramp.load_factor(u),
            "dt_final_us": getattr(state, "dt", dt_used),
        }
        force_evaluations = count.force_evaluations + getattr(state, "extra_force_evaluations", 0)
        certificate = NOT_CHECKED
        if opts.certify and reason != "non-finite":
            certificate = certify(problem, u, estimate_eigenvalue=opts.estimate_eigenvalue,
                                  relative_tolerance=opts.certificate_tolerance)
        result = make_result(problem, u, reason == "converged", reason, stats, path, iterations=count.steps,
                             force_evaluations=force_evaluations, certificate=certificate, protocol="ramp")
    result.seconds = time.perf_counter() - started
    return result
