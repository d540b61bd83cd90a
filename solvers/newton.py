"""Sparse Newton–Raphson for the static equilibrium of a bonded particle network.

``solve(problem, **options)`` minimises Π(u) = Σ_b κ_b U(δ_b(u)) + ½ k_g |u_f|² − f_ext·u over
the free DOFs, the prescribed DOFs held at their imposed displacements, and returns an
:class:`~solvers.result.EquilibriumResult`. Options and defaults: :data:`DEFAULTS`.

Algorithm (DESIGN.md, "Sparse Newton"):

* **Only what the problem needs.** Linear potential with geometric nonlinearity off: one
  assembly, ONE factorisation, ONE solve; no increments, no iterations.
* **Incremental loading.** Imposed displacements and applied forces are scaled by a load
  factor λ that goes from 0 to 1 in increments Δλ (first ``initial_increment``). An increment
  that converges in at most ``easy_iterations`` iterations makes the next ``grow`` times
  larger. An increment that fails — no convergence in ``max_increment_iterations``, a
  residual that has not dropped 10 % in ``stall_iterations`` while Π hardly moved
  (``stall_energy``), a failed line search, no
  positive-definite tangent — is undone and retried at half the size; below
  ``min_increment`` the solve stops with reason "min-increment".
* **Predictor.** An increment starts from the lowest-Π of: the tangent predictor (solve
  K_ff Δu_f = −K_fp Δu_p + Δλ f_f with the tangent of the last converged state, reusing the
  factor of the increment's last iteration), the secant extrapolation of the last two
  converged states, and the plain state (free DOFs where they were).
* **Projected Newton.** In compression with geometric nonlinearity the transverse term
  F/L < 0 can make the true tangent indefinite; CHOLMOD then reports the column (particle,
  direction) where it failed and the bond blocks are clipped towards PSD: the negative parts
  of k and F/L are scaled by 1 − τ (τ = 1 is the full projection, k ≥ 0 and F/L ≥ 0), τ raised
  0 → 0.01 → 0.1 → 1 until the tangent factors, so every step is a descent direction. After a
  success at the first try τ is divided by 4 and below 1e-3 it is 0: the true tangent, for
  quadratic convergence. The least modification that factors converges fast where a full
  projection everywhere is only linear (weak at 300×100, increments of 0.1: 75 iterations
  when every step far from equilibrium was fully projected, 30 with the true tangent). A
  cold solve starts at τ = 1 (``initial_projection``): the first, far-from-equilibrium steps
  of the paper's cases are better projected (default case: 7 iterations instead of 10); a
  warm start at τ = 0. A step the line search cut below ``raise_projection_below`` raises τ for the
  next iteration. If even τ = 1 does not factor (a mechanism: particles with no stiffness),
  a diagonal shift is added. With ``escape_saddles`` > 0, a point that converged with a
  modified tangent is checked: if its true tangent does not factor, Newton leaves it along
  the direction of negative curvature (LOBPCG on (K_true, K_PD), or dense for small
  problems) when that lowers Π by more than ``etol`` × the energy scale (off by default:
  in void-heavy designs the "instability" is a slender strut whose collapse takes long).
* **Chord steps.** After a step that cut the residual below ``reuse_below`` × its previous
  value, the next step reuses the factorisation (a solve instead of a factorisation), at most
  ``max_reuse`` times in a row. A solve never starts from a factor left by an earlier solve:
  the result depends only on the problem and the warm start, so a resumed optimisation
  repeats an uninterrupted one exactly.
* **Globalisation.** Backtracking Armijo line search on Π (quadratic interpolation; a slack
  of a few ulps of the energy so steps below round-off are not rejected); a true-tangent step
  that gains clearly more than the quadratic model predicts (exponential stiffening) is
  extended α = 2, 4, ... while Π decreases (never after a projected step: there it would mean
  running along negative curvature). Each particle's step is capped at ``max_step_mm``
  (``clip_particles``; else the whole step is scaled), so one nearly free particle (void,
  plateau) does not throttle the step of all the others.
* **Convergence** (reported in ``stats["criterion"]``): ``max|r_f| ≤ rtol·scale + atol``,
  r_f the free-DOF residual (kN), ``scale = max(max|reaction on a fixed/prescribed DOF|,
  max|f_ext|)`` (kN); ``atol`` defaults to 1e-14 × max κ × k(0) × max rest length (the force
  of the stiffest bond stretched by 1e-14 of its length: round-off level, so the relative
  criterion governs whenever anything is loaded); AND the energy the last Newton step left
  to gain, ½ r·K⁻¹r·(1 − α)², is ≤ ``etol`` × the energy scale (Σ|κU| + |f·u|).
* **Warm start** (``warm_start=u_prev``: (2N,) or (N, 2) displacements of a neighbouring
  design at full load): Newton starts at λ = 1 from u_prev with the prescribed DOFs at their
  targets; if that fails or takes more than ``warm_iterations`` iterations (a design change
  that makes part of the structure snap), the solve restarts cold.

Performance note: vector dot products avoid numpy's BLAS (``_dot``). numpy's bundled OpenBLAS
and the system OpenBLAS that CHOLMOD links each keep a thread pool; on 2 cores their spinning
threads made factorisations 2–3× and solves 6–10× slower.

Reason codes: "converged", "max-iterations" (``max_iterations`` in total), "min-increment",
"callback" (the callback returned True), "singular-tangent" (linear problem whose tangent
does not factor), and with ``adaptive_increments=False`` the failure of the increment
itself ("max-increment-iterations", "stalled", "line-search-failed", "singular-tangent",
"non-finite"). A solve that gives up returns its last converged state (never NaN), with
``stats["load_factor"]`` < 1. With the default ``fallback="fire"`` such a stop is followed
by FIRE from that state and a Newton polish: "converged-after-fallback", or the Newton
reason followed by "(fallback failed)".
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from .assembly import TangentAssembler, Workspace, block_coefficients, needs_projection, tangent_product
from .bonds import BondState, bond_state, scatter_bond_forces
from .linalg import NotPositiveDefinite, describe_dof, get_linear_solver
from .problem import EquilibriumProblem
from .result import LoadPath, make_result

DEFAULTS = dict(
    rtol=1e-10,  # residual tolerance relative to the force scale (see module docstring)
    atol=None,  # absolute residual floor, kN (None: 1e-14 × max κ × k(0) × max rest length)
    etol=1e-8,  # energy the last step left to gain, relative to the energy scale
    max_iterations=500,  # Newton iterations in total, over all increments
    warm_iterations=60,  # a warm start that has not converged in this many iterations restarts cold
    max_increment_iterations=150,  # Newton iterations per increment before it is cut (void-heavy
                                   # weak designs need ~100: void on the plateau flows before it settles)
    stall_iterations=0,  # > 0: cut an increment whose residual has not dropped 10 % in this many ...
    stall_energy=1e-3,  # ... while Π dropped less than this fraction of the energy scale (a collapse is progress)
    linear_solver="cholmod",  # "cholmod", "superlu" or a backend object (solvers.linalg)
    initial_increment=1.0,  # first load increment Δλ
    min_increment=1e-3,  # stop with "min-increment" below this Δλ
    max_increment=1.0,
    grow=2.0,  # Δλ ← grow·Δλ after an easy increment ...
    easy_iterations=4,  # ... one that converged in at most this many iterations
    adaptive_increments=True,  # False: a failed increment ends the solve with its own reason
    clip_particles=True,  # cap each particle's step separately (False: scale the whole step)
    max_step_mm=None,  # cap on the largest nodal step per iteration (None: half the shortest bond)
    armijo=1e-4,  # sufficient-decrease constant of the line search
    max_backtracks=40,
    reuse_below=0.1,  # reuse the factor (chord step) after a step that cut the residual below this ratio
    max_reuse=4,  # ... at most this many times in a row
    escape_saddles=0,  # > 0: a converged point reached with a modified tangent is tested for a saddle and
                       # left along negative curvature, at most this many times per increment
    initial_projection=1.0,  # τ of the first indefinite tangent of a cold solve (warm starts: 0)
    raise_projection_below=0.25,  # a step cut below this fraction raises τ for the next iteration
    expand_ratio=1.2,  # extend a full step that gains this many times the quadratic prediction
    max_expansion=16.0,  # ... up to this multiple of the Newton step
    trace_path=False,  # record the load path (LoadPath) in result.path
    path_points=None,  # load factors in [0, 1] to record it at (None: every converged increment,
                       # increments then at most PATH_INCREMENT = 0.1)
    warm_start=None,  # (2N,) displacements of a previous solution at full load
    callback=None,  # callback(IterationRecord) after each iteration; returning True stops
    log=False,  # True: print one line per iteration; a callable: called with the line
)

PATH_INCREMENT = 0.1  # largest load increment when a path is traced without path_points
TAU_FIRST, TAU_MIN = 1e-2, 1e-3  # first partial projection after a failure; below this, true tangent


@dataclass(frozen=True)
class IterationRecord:
    """What the monitor sees after each Newton iteration."""

    increment: int  # 1-based increment attempt
    iteration: int  # iteration within the increment
    load_factor: float
    relative_residual: float  # max|r_f| / force scale, after the step
    residual_norm: float  # max|r_f|, kN, after the step
    step_norm: float  # largest nodal step actually taken, mm
    line_search: float  # step fraction α of the (capped) Newton step
    tangent: str  # "true", "partial", "projected" or "shifted"
    projection: float  # τ of the tangent (0: true, 1: fully projected)
    energy: float  # Π after the step, kN·mm
    backtracks: int
    ms_assembly: float
    ms_factorisation: float
    ms_solve: float

    def line(self) -> str:
        return (f"newton inc {self.increment:3d} it {self.iteration:3d} lambda {self.load_factor:.4f} "
                f"rres {self.relative_residual:9.3e} step {self.step_norm:9.3e} ls {self.line_search:6.3f} "
                f"{self.tangent:9s} tau {self.projection:7.1e} asm {self.ms_assembly:7.2f} "
                f"fac {self.ms_factorisation:8.2f} sol {self.ms_solve:7.2f} ms")


class _Failure(Exception):
    """An increment (or the solve) could not go on; ``reason`` is a result reason code."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


@dataclass
class _Point:
    """One evaluated displacement state: bond kinematics and energy; forces on demand."""

    u: np.ndarray  # (2N,) mm
    state: BondState
    energy: float  # Π, kN·mm (+inf where not finite)
    energy_scale: float  # Σ|κU| + |f·u| + grounding energy, kN·mm
    tension: np.ndarray | None = None  # κF, kN
    residual: np.ndarray | None = None  # (2N,) g − f_ext, kN

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.energy))


class _Model:
    """Energy, residual and tangent of one problem at displacement states (one solve)."""

    def __init__(self, problem: EquilibriumProblem, assembler: TangentAssembler, triangle: str):
        self.problem = problem
        self.assembler = assembler
        self.triangle = triangle
        self.free = problem.free_dofs
        self.constrained = problem.constrained_dofs
        self.f_ext = problem.applied_forces
        self.kg = float(problem.grounding_stiffness)
        self.seconds_evaluation = 0.0
        self.seconds_assembly = 0.0

    def point(self, u: np.ndarray) -> _Point:
        """Kinematics (solvers.bonds) and Π at u."""
        t0 = time.perf_counter()
        p = self.problem
        with np.errstate(all="ignore"):  # a collapsed bond (L = 0) gives Π = inf below, not a warning
            state = bond_state(p, u)
            energies = p.kappa * p.potential.energy(state.delta)
            strain = float(np.sum(energies))
            uf = u[self.free]
            grounding = 0.5 * self.kg * _dot(uf, uf) if self.kg else 0.0
            work = _dot(self.f_ext, u)
            energy = strain + grounding - work
            scale = float(np.sum(np.abs(energies))) + abs(work) + grounding
        if not np.isfinite(energy) or (p.geometric_nonlinearity and not np.all(state.length > 0)):
            energy = np.inf
        self.seconds_evaluation += time.perf_counter() - t0
        return _Point(u=u, state=state, energy=energy, energy_scale=scale)

    def residual(self, point: _Point) -> np.ndarray:
        if point.residual is None:
            t0 = time.perf_counter()
            p = self.problem
            with np.errstate(all="ignore"):
                point.tension = p.kappa * p.potential.force(point.state.delta)
                g = scatter_bond_forces(p, point.state, point.tension)
            if self.kg:
                g[self.free] += self.kg * point.u[self.free]
            point.residual = g - self.f_ext
            self.seconds_evaluation += time.perf_counter() - t0
        return point.residual

    def force_scale(self, point: _Point) -> float:
        """max(max|reaction on a constrained DOF|, max|f_ext|), kN."""
        r = self.residual(point)
        reactions = float(np.max(np.abs(r[self.constrained]))) if len(self.constrained) else 0.0
        applied = float(np.max(np.abs(self.f_ext))) if len(self.f_ext) else 0.0
        return max(reactions, applied)

    def tangent(self, point: _Point, tau: float):
        """(CSC tangent in the backend's triangle, block coefficients, any block indefinite?)."""
        t0 = time.perf_counter()
        self.residual(point)
        with np.errstate(all="ignore"):
            k = self.problem.potential.stiffness(point.state.delta)
        indefinite = needs_projection(self.problem, point.state, point.tension, k)
        coefficients = block_coefficients(self.problem, point.state, point.tension, k, tau if indefinite else 0.0)
        matrix = self.assembler.fill(coefficients, self.kg, self.triangle)
        self.seconds_assembly += time.perf_counter() - t0
        return matrix, coefficients, indefinite


class _Linearisation:
    """Assembles and factors a positive-definite tangent (true, partially/fully projected, shifted)."""

    def __init__(self, model: _Model, backend, monitor: "_Monitor"):
        self.model = model
        self.backend = backend
        self.monitor = monitor
        self.seconds_factorisation = 0.0
        self.seconds_solve = 0.0
        self.tau = 0.0  # projection to start the next factorisation with
        self.modified_steps = 0  # factorisations with τ > 0 ...
        self.projected_steps = 0  # ... of which τ = 1
        self.shifted_steps = 0
        self.failed_true = 0
        self.last_failed_dof = None
        self.factor_at = None  # point whose tangent is factored (None: no valid factor)
        self.factor_coefficients = None  # its bond blocks, for K·v products
        self.kind, self.tau_used = "true", 0.0
        self.indefinite = False

    def _factor(self, matrix, shift=0.0):
        t0 = time.perf_counter()
        try:
            self.backend.factorize(matrix, shift)
        finally:
            self.seconds_factorisation += time.perf_counter() - t0

    def factor(self, point: _Point, allow_shift: bool = True) -> str:
        """Factor the least-projected tangent at ``point`` that is positive definite."""
        model = self.model
        self.factor_at = None
        tau = self.tau
        failed = False
        while True:
            matrix, coefficients, indefinite = model.tangent(point, tau)
            try:
                self._factor(matrix)
            except NotPositiveDefinite as error:
                failed = True
                self.last_failed_dof = describe_dof(model.free, error.column)
                if tau == 0.0:
                    self.failed_true += 1
                if not indefinite or tau >= 1.0:
                    self.monitor.note(f"tangent (tau = {tau:g}) not positive definite: "
                                      f"{_dof_text(self.last_failed_dof)} has no stiffness; shifting")
                    break
                self.monitor.note(f"tangent (tau = {tau:g}) not positive definite: "
                                  f"{_dof_text(self.last_failed_dof)} lost its stiffness")
                tau = TAU_FIRST if tau == 0.0 else min(1.0, 10.0 * tau)
                continue
            self.indefinite = indefinite
            if indefinite:  # relax towards the true tangent, but not straight back to a level that just failed
                self.tau = tau if failed else (0.25 * tau if 0.25 * tau >= TAU_MIN else 0.0)
            else:
                tau = 0.0  # nothing to project; keep self.tau for the next indefinite tangent
            kind = "true" if tau == 0.0 else ("projected" if tau >= 1.0 else "partial")
            self.modified_steps += tau > 0.0
            self.projected_steps += tau >= 1.0
            return self._done(point, kind, tau, coefficients)
        if not allow_shift:
            raise _Failure("singular-tangent", f"the tangent is not positive definite: "
                                               f"{_dof_text(self.last_failed_dof)} has no stiffness")
        # a mechanism (particles without stiffness, e.g. void on a plateau): add a small diagonal shift
        diagonal = matrix.data[model.assembler.pattern(model.triangle)[3]]
        base = float(np.mean(np.abs(diagonal))) if len(diagonal) else 1.0
        base = base if base > 0 and np.isfinite(base) else 1.0
        for exponent in (-10, -8, -6, -4, -2):
            try:
                self._factor(matrix, shift=base * 10.0**exponent)
            except NotPositiveDefinite as error:
                self.last_failed_dof = describe_dof(model.free, error.column)
                continue
            self.shifted_steps += 1
            self.tau = 1.0
            return self._done(point, "shifted", tau, coefficients)
        raise _Failure("singular-tangent", f"no positive-definite tangent: {_dof_text(self.last_failed_dof)} "
                                           f"has no stiffness")

    def raise_projection(self):
        """The last step had to be cut hard: project more at the next factorisation."""
        if self.indefinite:
            self.tau = max(self.tau, TAU_FIRST if self.tau_used == 0.0 else min(1.0, 10.0 * self.tau_used))

    @property
    def reusable(self) -> bool:
        """A factorisation is held that a chord step may use."""
        return self.factor_at is not None

    def invalidate(self):
        self.factor_at = None

    def _done(self, point, kind, tau, coefficients):
        self.factor_at, self.factor_coefficients = point, coefficients
        self.kind, self.tau_used = kind, tau
        return kind

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            return self.backend.solve(rhs)
        finally:
            self.seconds_solve += time.perf_counter() - t0


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """a·b without BLAS: numpy's OpenBLAS threads would otherwise spin against CHOLMOD's on 2 cores."""
    return float(np.einsum("i,i->", a, b))


def _dof_text(dof: dict | None) -> str:
    if not dof or dof.get("particle") is None:
        return "an unidentified DOF"
    return f"particle {dof['particle']} ({dof['direction']})"


class _Monitor:
    """Callback and one log line per iteration (ASE-style observers)."""

    def __init__(self, callback, log):
        self.callback = callback
        if log is True:
            self.write = lambda line: print(line, file=sys.stdout, flush=True)
        elif callable(log):
            self.write = log
        else:
            self.write = None

    def record(self, record: IterationRecord) -> bool:
        if self.write is not None:
            self.write(record.line())
        return bool(self.callback(record)) if self.callback is not None else False

    def note(self, text: str):
        if self.write is not None:
            self.write(f"newton: {text}")


def _options(options: dict) -> dict:
    unknown = set(options) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"solve() got unknown options {sorted(unknown)}; allowed: {sorted(DEFAULTS)}")
    merged = dict(DEFAULTS)
    merged.update(options)
    return merged


def _backend_and_assembler(problem: EquilibriumProblem, linear_solver, workspace: Workspace | None):
    """Backend object and assembler: the workspace's (a new one when None) for a backend name."""
    if workspace is None:
        workspace = Workspace(problem)
    else:
        workspace.check(problem)
    if isinstance(linear_solver, str):
        return workspace.backend(linear_solver, get_linear_solver), workspace.assembler
    return get_linear_solver(linear_solver), workspace.assembler


def default_atol(problem: EquilibriumProblem) -> float:
    """Absolute residual floor (kN): 1e-14 × max κ × k(0) × max rest length."""
    if not len(problem.kappa):
        return 0.0
    with np.errstate(all="ignore"):
        k0 = float(np.abs(problem.potential.stiffness(np.zeros(1)))[0])
    value = 1e-14 * float(np.max(problem.kappa)) * k0 * float(np.max(problem.rest_lengths))
    return value if np.isfinite(value) else 0.0


FALLBACKS = ("fire", None)
FALLBACK_FTOL = 1e-4  # FIRE runs until max|r_f| ≤ this × Newton's force scale, then Newton polishes
_NOT_FOR_POLISH = {"warm_start", "trace_path", "path_points", "max_iterations", "max_increment_iterations",
                   "warm_iterations",
                   "initial_increment", "min_increment", "max_increment", "adaptive_increments"}


def solve(problem: EquilibriumProblem, *, fallback: str | None = "fire", fallback_options: dict | None = None,
          workspace: Workspace | None = None, **options):
    """Static equilibrium of ``problem`` by sparse (projected) Newton–Raphson, see :func:`newton_solve`.

    When Newton stops without converging (minimum increment, iteration cap, a failed line
    search...), ``fallback="fire"`` (the default) continues with FIRE from the last converged
    state and the remaining load (``fallback_options`` go to ``solvers.fire.solve``), then
    hands back to Newton, warm-started, for the final polish. The result then says
    ``reason="converged-after-fallback"`` and ``stats["fallback"]`` holds the FIRE run's
    reason, steps and seconds and Newton's first reason. ``fallback=None`` turns it off.
    """
    if fallback not in FALLBACKS:
        raise ValueError(f"fallback = {fallback!r} is unknown; allowed: 'fire' or None")
    first = newton_solve(problem, workspace=workspace, **options)
    # a linear problem either solves in one factorisation or is singular (a mechanism):
    # dynamics cannot help there; a callback that stopped Newton meant it
    if first.converged or fallback is None or first.reason == "callback" or problem.is_linear:
        return first
    from . import fire  # only needed on this rare path

    t0 = time.perf_counter()
    scale = max(first.stats.get("force_scale", 0.0), default_atol(problem))
    fire_options = {"ftol": FALLBACK_FTOL * scale, "etol": None, **(fallback_options or {})}
    dynamics = fire.solve(problem, initial_displacements=first.displacements.ravel(),
                          initial_load_factor=float(first.stats.get("load_factor", 0.0)), **fire_options)
    # the polish keeps the caller's tolerances and backend, not the budgets that just ran out
    polish_options = {k: v for k, v in options.items() if k not in _NOT_FOR_POLISH}
    polished = newton_solve(problem, workspace=workspace, warm_start=dynamics.displacements, **polish_options)
    record = {"newton_reason": first.reason, "newton_iterations": first.stats.get("iterations", 0),
              "newton_load_factor": first.stats.get("load_factor", 0.0), "fire_reason": dynamics.reason,
              "fire_steps": dynamics.stats.get("steps", 0), "fire_seconds": dynamics.stats.get("seconds", 0.0),
              "polish_reason": polished.reason, "seconds": time.perf_counter() - t0}
    if not polished.converged:
        first.reason = f"{first.reason} (fallback failed)"
        first.stats = {**first.stats, "fallback": record}
        return first
    polished.reason = "converged-after-fallback"
    polished.stats = {**polished.stats, "fallback": record}
    if first.path is not None:  # Newton's traced part of the curve, then the final equilibrium
        polished.path = _extend_path(first.path, problem, polished)
    return polished


def _extend_path(path: LoadPath, problem: EquilibriumProblem, final) -> LoadPath:
    targets, f = problem.prescribed_mm, problem.applied_forces
    if len(targets) and np.any(targets != 0):
        displacement = float(np.max(np.abs(targets)))
    else:  # force control, as _PathRecorder: displacement along the load
        displacement = _dot(f, final.displacements.ravel()) / float(np.sum(np.abs(f)))
    return LoadPath(load_factor=np.r_[path.load_factor, 1.0], displacement_mm=np.r_[path.displacement_mm, displacement],
                    reaction_kN=np.r_[path.reaction_kN, final.reaction], energy=np.r_[path.energy, final.energy])


def newton_solve(problem: EquilibriumProblem, *, workspace: Workspace | None = None, **options):
    """Static equilibrium of ``problem`` by sparse (projected) Newton–Raphson, without fallback.

    Options, with their defaults and meaning in :data:`DEFAULTS`: rtol, atol, etol,
    max_iterations, warm_iterations, max_increment_iterations, stall_iterations, linear_solver ("cholmod" |
    "superlu" | a backend object from solvers.linalg), initial_increment, min_increment,
    max_increment, grow, easy_iterations, adaptive_increments, clip_particles, max_step_mm,
    armijo, max_backtracks, reuse_below, max_reuse, initial_projection,
    raise_projection_below, escape_saddles, expand_ratio, max_expansion, trace_path,
    path_points, warm_start, callback, log.
    ``workspace`` (a :class:`solvers.assembly.Workspace` of the problem's pattern) lets repeated
    solves share one assembler and, when ``linear_solver`` is a name, one backend with its
    symbolic analysis; without it every solve builds its own.

    Returns an EquilibriumResult. ``stats``: iterations, increments, increment_attempts,
    factorisations, failed_factorisations, solves, analyses, backtracks, expansions,
    chord_steps, projected_steps (τ = 1), partial_steps (0 < τ < 1), shifted_steps,
    failed_true_tangents, last_failed_dof (particle and direction of the last failed
    factorisation), final_tangent ("true": the state is a verified local minimum),
    saddle_escapes, seconds_{assembly, evaluation, factorisation, solve, total}, criterion,
    relative_residual, residual_norm, force_scale, tolerance, energy_decrement, load_factor,
    warm_start, linear_solver, increment_failures.
    """
    t_start = time.perf_counter()
    opts = _options(options)
    backend, assembler = _backend_and_assembler(problem, opts["linear_solver"], workspace)
    counters0 = dict(backend.counters())
    model = _Model(problem, assembler, backend.triangle)
    monitor = _Monitor(opts["callback"], opts["log"])
    lin = _Linearisation(model, backend, monitor)
    lin.tau = float(opts["initial_projection"]) if opts["warm_start"] is None else 0.0
    atol = default_atol(problem) if opts["atol"] is None else float(opts["atol"])
    stats = {"iterations": 0, "increments": 0, "increment_attempts": 0, "backtracks": 0, "expansions": 0,
             "linear_solver": getattr(backend, "name", type(backend).__name__), "warm_start": "none",
             "increment_failures": {}}
    path = _PathRecorder(problem, opts["path_points"]) if opts["trace_path"] else None

    def finish(u, converged, reason, **extra):
        stats.update(extra)
        counters = backend.counters()
        for name in ("factorisations", "failed_factorisations", "solves", "analyses"):
            stats[name] = counters[name] - counters0.get(name, 0)
        stats.update(final_tangent=lin.kind, projected_steps=lin.projected_steps,
                     partial_steps=lin.modified_steps - lin.projected_steps,
                     shifted_steps=lin.shifted_steps, failed_true_tangents=lin.failed_true,
                     last_failed_dof=lin.last_failed_dof, seconds_assembly=model.seconds_assembly,
                     seconds_evaluation=model.seconds_evaluation,
                     seconds_factorisation=lin.seconds_factorisation, seconds_solve=lin.seconds_solve,
                     seconds_total=time.perf_counter() - t_start)
        return make_result(problem, u, converged, reason, stats, path.result() if path else None)

    u0 = problem.imposed_displacements(0.0)
    if len(model.free) == 0:  # nothing to solve for
        u = problem.imposed_displacements(1.0)
        if path:
            path.scaled(model, u)
        return finish(u, True, "converged", criterion="no-free-dofs", load_factor=1.0)

    if problem.is_linear:  # one factorisation, one solve
        try:
            lin.factor(model.point(u0), allow_shift=False)
        except _Failure as failure:
            return finish(u0, False, failure.reason, criterion=failure.detail, load_factor=0.0)
        u = problem.imposed_displacements(1.0)
        load = tangent_product(problem, lin.factor_coefficients, u)
        u[model.free] = lin.solve(problem.applied_forces[model.free] - load[model.free])
        if not np.all(np.isfinite(u)):
            return finish(u0, False, "non-finite", load_factor=0.0)
        _convergence(model, model.point(u), atol, opts, stats, decrement=0.0)
        if path:
            path.scaled(model, u)
        return finish(u, True, "converged", criterion="linear-solve", load_factor=1.0, increments=1)

    # --- nonlinear: incremental loading, a Newton solve per increment ------------------------
    has_load = bool(np.any(problem.prescribed_mm != 0)) or problem.has_applied_forces
    max_step = opts["max_step_mm"]
    if max_step is None:
        max_step = 0.5 * float(np.min(problem.rest_lengths)) if len(problem.rest_lengths) else np.inf
    if opts["trace_path"] and opts["path_points"] is None:  # a curve: every increment, at most 0.1
        opts["max_increment"] = min(float(opts["max_increment"]), PATH_INCREMENT)
    first = min(float(opts["initial_increment"]), float(opts["max_increment"])) if has_load else 1.0
    history = [(0.0, u0)]  # the last two converged (load factor, displacements)
    lam, dlam = 0.0, first
    warm = opts["warm_start"]
    attempt = 0
    if path:
        path.start()

    while True:
        warm_now = warm is not None and lam == 0.0
        target = 1.0 if (warm_now or not has_load) else min(1.0, lam + dlam)
        if target > 1.0 - 1e-12:  # no sliver of an increment from round-off in Σ Δλ
            target = 1.0
        if path and not warm_now:
            target = path.clip(lam, target)
        attempt += 1
        stats["increment_attempts"] = attempt
        try:
            if warm_now:
                start = _warm_point(problem, model, warm)
                stats["warm_start"] = "used"
            else:
                start = _predict(model, lin, history, target, max_step)
            budget = opts["warm_iterations" if warm_now else "max_increment_iterations"]
            point, iterations = _newton(model, lin, monitor, start, target, attempt, atol, opts, stats, max_step,
                                        int(budget))
        except _Failure as failure:
            lin.invalidate()
            if failure.reason in ("max-iterations", "callback"):
                lam_c, u_c = history[-1]
                return finish(u_c, False, failure.reason, load_factor=lam_c)
            failures = stats["increment_failures"]
            failures[failure.reason] = failures.get(failure.reason, 0) + 1
            monitor.note(f"increment {attempt} to lambda {target:.4f} failed ({failure})")
            if warm_now:
                warm = None  # restart cold
                stats["warm_start"] = "failed, restarted cold"
                continue
            if not opts["adaptive_increments"] or not has_load:
                lam_c, u_c = history[-1]
                return finish(u_c, False, failure.reason, load_factor=lam_c)
            dlam = 0.5 * (target - lam)
            if dlam < opts["min_increment"]:
                lam_c, u_c = history[-1]
                return finish(u_c, False, "min-increment", load_factor=lam_c, increment_failure=failure.reason)
            continue
        warm = None
        stats["increments"] += 1
        step = target - lam
        lam = target
        history = (history + [(lam, point.u)])[-2:]
        if path:
            path.add(model, lam, point)
        if lam >= 1.0:
            return finish(point.u, True, "converged", load_factor=1.0)
        dlam = step * (opts["grow"] if iterations <= opts["easy_iterations"] else 1.0)
        dlam = min(dlam, float(opts["max_increment"]), 1.0 - lam)


def _warm_point(problem: EquilibriumProblem, model: _Model, warm) -> _Point:
    warm = np.asarray(warm, dtype=float).ravel()
    if warm.shape != (problem.n_dofs,):
        raise ValueError(f"warm_start must have {problem.n_dofs} entries (2N displacements), got {warm.shape}")
    u = problem.imposed_displacements(1.0)
    u[model.free] = np.where(np.isfinite(warm[model.free]), warm[model.free], 0.0)
    point = model.point(u)
    return point if point.finite else model.point(problem.imposed_displacements(1.0))


def _predict(model: _Model, lin: _Linearisation, history, target: float, max_step: float) -> _Point:
    """Start of an increment: the lowest-Π of tangent predictor, secant extrapolation, plain state."""
    problem = model.problem
    lam, u_k = history[-1]
    dlam = target - lam
    plain = u_k + problem.imposed_displacements(dlam)
    candidates = [model.point(plain)]
    if lin.factor_at is None:  # no factor left by the last increment: factor at u_k
        try:
            lin.factor(model.point(u_k))
        except _Failure:
            pass
    # the free particles may follow the imposed motion: cap the predictor at twice its largest step
    max_step = max(max_step, 2.0 * _largest_nodal(problem.imposed_displacements(dlam)))
    if lin.factor_at is not None:
        load = tangent_product(problem, lin.factor_coefficients, problem.imposed_displacements(dlam))
        du_f = lin.solve(dlam * problem.applied_forces[model.free] - load[model.free])
        if np.all(np.isfinite(du_f)):
            step = np.zeros(problem.n_dofs)
            step[model.free] = du_f
            step *= _cap_factor(step, max_step)
            alpha = 1.0
            for _ in range(6):
                trial = model.point(plain + alpha * step)
                if trial.finite and trial.energy <= candidates[0].energy:
                    candidates.append(trial)
                    break
                alpha *= 0.5
    if len(history) == 2 and history[1][0] > history[0][0]:
        (lam_0, u_0), (lam_1, u_1) = history
        step = (dlam / (lam_1 - lam_0)) * (u_1 - u_0)
        step[problem.constrained_dofs] = 0.0
        candidates.append(model.point(plain + _cap_factor(step, max_step) * step))
    finite = [c for c in candidates if c.finite]
    if not finite:
        raise _Failure("non-finite", "no predictor has a finite energy")
    return min(finite, key=lambda c: c.energy)


def _clip_particles(step: np.ndarray, max_step: float) -> np.ndarray:
    """``step`` with each particle's move shortened to at most ``max_step``, the others untouched."""
    s = step.reshape(-1, 2)
    length = np.hypot(s[:, 0], s[:, 1])
    return (s * np.minimum(1.0, max_step / np.maximum(length, 1e-300))[:, None]).ravel()


def _largest_nodal(step: np.ndarray) -> float:
    s = step.reshape(-1, 2)
    return float(np.max(np.hypot(s[:, 0], s[:, 1]))) if len(s) else 0.0


def _cap_factor(step: np.ndarray, max_step: float) -> float:
    """Factor ≤ 1 that brings the largest nodal step of ``step`` (2N,) down to ``max_step``."""
    largest = _largest_nodal(step)
    return 1.0 if largest <= max_step else max_step / largest


def _convergence(model: _Model, point: _Point, atol: float, opts: dict, stats: dict, decrement: float):
    """(max|r_f|, force scale, tolerance) at ``point``; records them in ``stats``."""
    r = model.residual(point)
    rnorm = float(np.max(np.abs(r[model.free])))
    scale = model.force_scale(point)
    relative_part = opts["rtol"] * scale
    tol = relative_part + atol
    stats.update(residual_norm=rnorm, force_scale=scale, tolerance=tol, energy_decrement=decrement,
                 relative_residual=rnorm / scale if scale > 0 else (0.0 if rnorm == 0 else np.inf),
                 criterion="relative-residual" if relative_part >= atol else "absolute-residual")
    return rnorm, scale, tol


def _newton(model: _Model, lin: _Linearisation, monitor: _Monitor, point: _Point, lam: float, attempt: int,
            atol: float, opts: dict, stats: dict, max_step: float, budget: int):
    """At most ``budget`` Newton iterations at load factor ``lam`` from ``point``:
    (converged point, iterations) or _Failure."""
    free = model.free
    remaining = None  # energy the last step left to gain (None: no step yet)
    history = []  # relative residual after each iteration, for the stall test
    energies = []  # ... and Π
    window = int(opts["stall_iterations"])
    reuses, contraction, escapes = 0, np.inf, 0
    for iteration in range(budget + 1):
        rnorm, scale, tol = _convergence(model, point, atol, opts, stats, remaining or 0.0)
        if not np.isfinite(rnorm):
            raise _Failure("non-finite", "the residual is not finite")
        if rnorm <= tol and (remaining is None or remaining <= opts["etol"] * point.energy_scale):
            if escapes >= opts["escape_saddles"] or lin.kind == "true":
                return point, iteration
            escaped = _escape_saddle(model, lin, point, max_step, stats, opts["etol"] * point.energy_scale)
            if escaped is None:
                return point, iteration
            point, remaining, escapes, contraction = escaped, None, escapes + 1, np.inf
            history.clear()
            energies.clear()
            continue
        if iteration == budget:
            break
        if stats["iterations"] >= opts["max_iterations"]:
            raise _Failure("max-iterations", f"{opts['max_iterations']} iterations in total")
        stats["iterations"] += 1
        asm0, fac0, sol0 = model.seconds_assembly, lin.seconds_factorisation, lin.seconds_solve
        chord = lin.reusable and reuses < opts["max_reuse"] and iteration > 0 and contraction <= opts["reuse_below"]
        if chord:  # a solve with the factor of an earlier iterate (Shamanskii / chord step)
            kind = "chord"
            reuses += 1
        else:
            kind = lin.factor(point)
            reuses = 0
        r_f = point.residual[free]
        p_f = -lin.solve(r_f)
        slope = _dot(r_f, p_f)
        if not np.all(np.isfinite(p_f)) or not slope < 0:
            if chord:
                lin.invalidate()
                contraction = np.inf
                continue
            raise _Failure("singular-tangent", "the Newton step is not a descent direction")
        step = np.zeros(model.problem.n_dofs)
        step[free] = p_f
        cap = _cap_factor(step, max_step)
        predicted = -cap * slope * (1.0 - 0.5 * cap)  # decrease of the quadratic model at α = 1
        if cap < 1.0 and opts["clip_particles"]:
            clipped = _clip_particles(step, max_step)
            clipped_slope = _dot(r_f, clipped[free])
            if clipped_slope < 0:
                step, slope, cap, predicted = clipped, clipped_slope, 1.0, 0.0
        # extend only true-tangent steps: with a projected tangent a bigger gain than predicted means
        # negative curvature, and running along it would buckle the structure, not walk down a stiffening
        longest = max_step / max(_largest_nodal(step), 1e-300) if cap == 1.0 and lin.tau_used == 0.0 else 1.0
        trial, alpha, backtracks = _line_search(model, point, cap * step, cap * slope, opts, predicted,
                                                min(opts["max_expansion"], longest))
        stats["backtracks"] += backtracks
        if trial is None and chord:
            lin.invalidate()
            contraction = np.inf
            continue
        if trial is None:
            raise _Failure("line-search-failed", f"no sufficient decrease after {backtracks} backtracks")
        stats["chord_steps"] = stats.get("chord_steps", 0) + chord
        stats["expansions"] += alpha > 1.0
        if alpha * cap < opts["raise_projection_below"] and not chord:
            lin.raise_projection()
        remaining = -0.5 * slope * max(0.0, 1.0 - alpha * cap) ** 2
        taken = trial.u - point.u
        point = trial
        r = model.residual(point)
        rnorm_new = float(np.max(np.abs(r[free])))
        scale_new = model.force_scale(point)
        record = IterationRecord(
            increment=attempt, iteration=iteration + 1, load_factor=lam,
            relative_residual=rnorm_new / scale_new if scale_new > 0 else np.inf, residual_norm=rnorm_new,
            step_norm=_largest_nodal(taken), line_search=alpha, tangent=kind, projection=lin.tau_used,
            energy=point.energy, backtracks=backtracks, ms_assembly=1e3 * (model.seconds_assembly - asm0),
            ms_factorisation=1e3 * (lin.seconds_factorisation - fac0), ms_solve=1e3 * (lin.seconds_solve - sol0))
        if monitor.record(record):
            raise _Failure("callback", "the callback asked to stop")
        previous = history[-1] if history else (rnorm / scale if scale > 0 else np.inf)
        contraction = record.relative_residual / previous if previous > 0 else np.inf
        history.append(record.relative_residual)
        energies.append(point.energy)
        if (window and len(history) > window and min(history[-window:]) > 0.9 * history[-window - 1]
                and energies[-window - 1] - energies[-1] < opts["stall_energy"] * point.energy_scale):
            raise _Failure("stalled", f"in {window} iterations the residual did not drop 10 % nor the energy "
                                      f"{opts['stall_energy']:g} of its scale")
    raise _Failure("max-increment-iterations", f"no convergence in {budget} iterations")


def _escape_saddle(model: _Model, lin: _Linearisation, point: _Point, max_step: float, stats: dict,
                   negligible: float):
    """At a converged point whose true tangent is not known to be positive definite: is it a minimum?

    Factors the true tangent there; if that fails, the point is a saddle (or a maximum) of Π:
    find a direction of negative curvature (smallest generalised eigenvector of
    (K_true, K_PD) by LOBPCG, preconditioned with the positive-definite factor) and move
    along it while Π decreases. Returns the new point, or None when the point is a minimum, or
    no descent was found, or the descent is below ``negligible`` (kN·mm; e.g. void particles
    of κ = 1e-12 buckling: an instability of no consequence).
    """
    matrix, true_coefficients, indefinite = model.tangent(point, 0.0)
    stats["stability_checks"] = stats.get("stability_checks", 0) + 1
    if not indefinite:
        return None
    try:
        lin._factor(matrix)
    except NotPositiveDefinite as error:
        lin.last_failed_dof = describe_dof(model.free, error.column)
    else:
        lin._done(point, "true", 0.0, true_coefficients)
        return None
    saved_tau = lin.tau
    lin.tau = max(lin.tau, TAU_FIRST)
    lin.factor(point)  # a positive-definite tangent to precondition with (and for the next step)
    lin.tau = saved_tau
    direction, theta = _negative_curvature(model, lin, true_coefficients)
    if direction is None:
        return None
    best = point
    for sign in (1.0, -1.0):
        beta = 1e-3 * max_step
        candidate = point
        while beta <= max_step:
            trial = model.point(point.u + sign * beta * direction)
            if not (trial.finite and trial.energy < candidate.energy):
                break
            candidate, beta = trial, 2.0 * beta
        if candidate.energy < best.energy:
            best = candidate
    if best is point or point.energy - best.energy <= negligible:
        return None
    stats["saddle_escapes"] = stats.get("saddle_escapes", 0) + 1
    lin.monitor.note(f"converged point is a saddle (curvature ratio {theta:.2e} at "
                     f"{_dof_text(lin.last_failed_dof)}); moved along the negative-curvature direction")
    lin.tau = 0.0
    return best


def _negative_curvature(model: _Model, lin: _Linearisation, true_coefficients):
    """(unit-nodal-step direction d, θ) with dᵀK_true d = θ dᵀK_PD d < 0, or (None, θ)."""
    import warnings

    from scipy.sparse.linalg import LinearOperator, lobpcg

    problem, free = model.problem, model.free
    n = len(free)
    if n <= 64:  # small: dense generalised eigenproblem
        import scipy.linalg

        identity = np.eye(problem.n_dofs)[:, free]
        true = np.column_stack([tangent_product(problem, true_coefficients, e)[free] for e in identity.T])
        pd = np.column_stack([tangent_product(problem, lin.factor_coefficients, e)[free] for e in identity.T])
        try:
            values, vectors = scipy.linalg.eigh(true, pd + 1e-300 * np.eye(n))
        except (np.linalg.LinAlgError, ValueError):
            return None, 0.0
        theta = float(values[0])
        if not theta < 0:
            return None, theta
        d = np.zeros(problem.n_dofs)
        d[free] = vectors[:, 0]
        return d / max(_largest_nodal(d), 1e-300), theta

    def product(coefficients):
        def apply(x):
            x = np.asarray(x, dtype=float)
            cols = x.reshape(n, -1)
            out = np.empty_like(cols)
            full = np.zeros(problem.n_dofs)
            for c in range(cols.shape[1]):
                full[free] = cols[:, c]
                out[:, c] = tangent_product(problem, coefficients, full)[free]
            return out.reshape(x.shape)
        return LinearOperator((n, n), matvec=apply, matmat=apply, dtype=float)

    def precondition(x):
        x = np.asarray(x, dtype=float)
        cols = x.reshape(n, -1)
        return np.column_stack([lin.solve(cols[:, c]) for c in range(cols.shape[1])]).reshape(x.shape)

    x0 = np.random.default_rng(0).standard_normal((n, 1))
    column = (lin.last_failed_dof or {}).get("column")
    if column is not None:
        x0[column, 0] += 10.0 * np.sqrt(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            theta, vectors = lobpcg(product(true_coefficients), x0, B=product(lin.factor_coefficients),
                                    M=LinearOperator((n, n), matvec=precondition, matmat=precondition),
                                    largest=False, maxiter=40, tol=1e-4)
        except Exception:  # LOBPCG can break down; then we cannot tell
            return None, 0.0
    theta = float(np.ravel(theta)[0])
    if not theta < 0:
        return None, theta
    d = np.zeros(problem.n_dofs)
    d[free] = vectors[:, 0]
    return d / max(_largest_nodal(d), 1e-300), theta


def _line_search(model: _Model, point: _Point, step: np.ndarray, slope: float, opts: dict,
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
    for backtracks in range(opts["max_backtracks"] + 1):
        trial = model.point(point.u + alpha * step)
        if trial.finite and trial.energy <= point.energy + opts["armijo"] * alpha * slope + slack:
            break
        if trial.finite:
            curvature = trial.energy - point.energy - slope * alpha
            guess = -slope * alpha * alpha / (2 * curvature) if curvature > 0 else 0.5 * alpha
            alpha = float(np.clip(guess, 0.1 * alpha, 0.5 * alpha))
        else:
            alpha *= 0.1
    else:
        return None, alpha, opts["max_backtracks"]
    if alpha == 1.0 and predicted > 0 and point.energy - trial.energy > opts["expand_ratio"] * predicted:
        while 2 * alpha <= max_alpha:
            longer = model.point(point.u + 2 * alpha * step)
            if not (longer.finite and longer.energy < trial.energy - slack):
                break
            trial, alpha = longer, 2 * alpha
    return trial, alpha, backtracks


def _force_length_scale(point: _Point) -> float:
    """Σ|κF|·L (kN·mm): how much round-off in the bond lengths moves the energy."""
    if point.tension is None:
        return 0.0
    return float(np.sum(np.abs(point.tension) * point.state.length))


class _PathRecorder:
    """Load path at requested load factors (path_points) or at every converged increment."""

    def __init__(self, problem: EquilibriumProblem, path_points):
        self.problem = problem
        self.requested = None if path_points is None else np.unique(np.clip(np.asarray(path_points, float), 0, 1))
        self.rows = []
        targets = problem.prescribed_mm
        self.magnitude = float(np.max(np.abs(targets))) if len(targets) and np.any(targets != 0) else None

    def start(self):
        if self.requested is not None and len(self.requested) and self.requested[0] == 0.0:
            self.rows.append((0.0, 0.0, 0.0, 0.0))

    def clip(self, lam: float, target: float) -> float:
        """The target load factor, shortened so that no requested point is stepped over."""
        if self.requested is None:
            return target
        ahead = self.requested[(self.requested > lam + 1e-12) & (self.requested < target - 1e-12)]
        return float(ahead[0]) if len(ahead) else target

    def _row(self, model: _Model, lam: float, point: _Point):
        problem = self.problem
        g = model.residual(point) + problem.applied_forces
        if self.magnitude is not None:
            displacement = lam * self.magnitude
            reaction = float(np.sum(g[problem.prescribed_dofs] * np.sign(problem.prescribed_mm)))
        else:  # force control: displacement along the load, load applied so far
            f = problem.applied_forces
            total = float(np.sum(np.abs(f)))
            displacement = _dot(f, point.u) / total if total > 0 else 0.0
            reaction = lam * total
        return (lam, displacement, reaction, point.energy + _dot(problem.applied_forces, point.u))

    def add(self, model: _Model, lam: float, point: _Point):
        if self.requested is None or np.any(np.abs(self.requested - lam) <= 1e-12):
            self.rows.append(self._row(model, lam, point))

    def scaled(self, model: _Model, u: np.ndarray):
        """Linear problem: displacement and reaction ∝ λ, energy ∝ λ²; no extra solves."""
        _, displacement, reaction, energy = self._row(model, 1.0, model.point(u))
        factors = self.requested if self.requested is not None else np.array([1.0])
        self.rows = [(s, s * displacement, s * reaction, s * s * energy) for s in factors]

    def result(self) -> LoadPath:
        rows = np.array(self.rows, dtype=float).reshape(-1, 4)
        return LoadPath(load_factor=rows[:, 0], displacement_mm=rows[:, 1], reaction_kN=rows[:, 2],
                        energy=rows[:, 3])
