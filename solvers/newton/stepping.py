"""Incremental loading: the load factor λ from 0 to 1, a predictor and a Newton solve per increment.

An increment that converges in at most ``easy_iterations`` makes the next ``grow`` times
larger; one that fails is undone and retried at half the size, down to ``min_increment``. A
warm start begins at λ = 1 from a neighbouring design's displacements and restarts cold if
it has not converged in ``warm_iterations``. Linear problems (linear potential, geometric
nonlinearity off) are one factorisation and one solve.
"""
from __future__ import annotations

import time

import numpy as np

from ..assembly import Workspace, tangent_product
from ..linalg import Cholmod, get_linear_solver
from ..problem import EquilibriumProblem
from ..result import make_result
from ..stability import LDLT_BACKEND, LLT_BACKEND, NOT_CHECKED, StabilityCertificate, certify
from .events import Failure, Monitor
from .iteration import Context, check_convergence, iterate
from .linesearch import cap_factor, largest_nodal
from .model import Model, Point
from .options import NewtonOptions
from .path import PATH_INCREMENT, PathRecorder
from .tangent import Linearisation

CERTIFICATE_BACKENDS = (LLT_BACKEND, LDLT_BACKEND)


def default_atol(problem: EquilibriumProblem) -> float:
    """Absolute residual floor (kN): 1e-14 × max κ × k(0) × max rest length (round-off level)."""
    if not len(problem.kappa):
        return 0.0
    with np.errstate(all="ignore"):
        k0 = float(np.abs(problem.potential.stiffness(np.zeros(1)))[0])
    value = 1e-14 * float(np.max(problem.kappa)) * k0 * float(np.max(problem.rest_lengths))
    return value if np.isfinite(value) else 0.0


def _backend_and_assembler(problem: EquilibriumProblem, linear_solver, workspace: Workspace):
    """Backend object and assembler of ``workspace`` (checked against the problem's pattern)."""
    workspace.check(problem)
    if isinstance(linear_solver, str):
        return workspace.backend(linear_solver, get_linear_solver), workspace.assembler
    return get_linear_solver(linear_solver), workspace.assembler


class Session:
    """One Newton solve's pieces (model, tangent, monitor, counters) and how it ends (finish)."""

    def __init__(self, problem: EquilibriumProblem, opts: NewtonOptions, workspace: Workspace | None,
                 trace_path: bool, path_points, callback, log, warm: bool):
        self.t_start = time.perf_counter()
        self.problem, self.opts = problem, opts
        self.workspace = workspace if workspace is not None else Workspace(problem)
        self.backend, assembler = _backend_and_assembler(problem, opts.linear_solver, self.workspace)
        self.counters0 = dict(self.backend.counters())
        self.certificate_counters0 = {name: self.workspace.backend_counters(name) for name in CERTIFICATE_BACKENDS}
        model = Model(problem, assembler, self.backend.triangle)
        monitor = Monitor(callback, log)
        lin = Linearisation(model, self.backend, monitor)
        lin.tau = 0.0 if warm else float(opts.initial_projection)
        lin.shift_cg = bool(opts.shift_cg)
        lin.nudge = bool(opts.nudge_true_tangent)
        max_step = opts.max_step_mm
        if max_step is None:
            max_step = 0.5 * float(np.min(problem.rest_lengths)) if len(problem.rest_lengths) else np.inf
        self.ctx = Context(model=model, lin=lin, monitor=monitor, options=opts, max_step=max_step,
                           atol=default_atol(problem) if opts.atol is None else float(opts.atol))
        self.path = PathRecorder(problem, path_points) if trace_path else None
        self.extras = {"warm_start": "none"}
        # the work of final certificates made on Newton's backend (see certify)
        self.shared_certificate_work = {"factorisations": 0, "solves": 0, "failed_factorisations": 0}

    def certify(self, u, estimate_eigenvalue: bool | None = None, final: bool = False) -> StabilityCertificate:
        """Stability certificate of state ``u`` (the workspace keeps its symbolic analyses).

        ``final``: Newton is done, so Newton's CHOLMOD backend factors it (one factor held
        instead of two); its work is counted as the certificate's."""
        estimate = self.opts.estimate_eigenvalue if estimate_eigenvalue is None else estimate_eigenvalue
        self.ctx.counts.stability_checks += 1
        shared = final and isinstance(self.backend, Cholmod)
        before = dict(self.backend.counters())
        certificate = certify(self.problem, u, workspace=self.workspace, estimate_eigenvalue=estimate,
                              relative_tolerance=self.opts.certificate_tolerance,
                              llt=self.backend if shared else None)
        if shared:
            self.ctx.lin.invalidate()  # Newton's factor is gone
            for key in self.shared_certificate_work:
                self.shared_certificate_work[key] += self.backend.counters()[key] - before[key]
        return certificate

    def certify_converged(self, point: Point) -> StabilityCertificate:
        """The inertia certificate of a converged point (no eigenpair), on the certificate's own
        backends: Newton's factor stays for the next increment's predictor."""
        return self.certify(point.u, estimate_eigenvalue=False)

    def finish(self, u, converged, reason, load_factor, *, certificate: StabilityCertificate | None = None,
               protocol: str = "continuation", events: tuple = (), **extra):
        """The EquilibriumResult at displacements ``u``, with the counters of this solve.

        The state is certified here unless ``certificate`` is given or ``opts.certify`` is off.
        """
        if certificate is None:
            certificate = (self.certify(u, final=True) if self.opts.certify and np.all(np.isfinite(u))
                           else NOT_CHECKED)
        ctx, backend = self.ctx, self.backend
        model, lin = ctx.model, ctx.lin
        counters = backend.counters()
        shared = self.shared_certificate_work
        done = {name: counters[name] - self.counters0.get(name, 0) - shared.get(name, 0) for name in counters}
        counts, last = ctx.counts, ctx.convergence
        stats = {**self.extras, **extra, "load_factor": load_factor, "increments": counts.increments,
                 "increment_attempts": counts.increment_attempts, "increment_failures": counts.increment_failures,
                 "backtracks": counts.backtracks, "expansions": counts.expansions,
                 "chord_steps": counts.chord_steps, "saddle_escapes": counts.saddle_escapes,
                 "accepted_solves": counts.accepted,
                 "stability_checks": counts.stability_checks,
                 "failed_factorisations": done["failed_factorisations"], "analyses": done["analyses"],
                 "final_tangent": lin.kind, "projected_steps": lin.projected_steps,
                 "partial_steps": lin.modified_steps - lin.projected_steps, "shifted_steps": lin.shifted_steps,
                 "nudged_steps": lin.nudged_steps,
                 "trust_factorisations": lin.trust_factorisations, "shift_cg_iterations": lin.shift_cg_iterations,
                 "failed_true_tangents": lin.failed_true, "last_failed_dof": lin.last_failed_dof,
                 "linear_solver": getattr(backend, "name", type(backend).__name__),
                 "seconds_assembly": model.seconds_assembly, "seconds_evaluation": model.seconds_evaluation,
                 "seconds_factorisation": lin.seconds_factorisation, "seconds_solve": lin.seconds_solve}
        if last is not None:
            stats.update(criterion=stats.get("criterion", last.criterion), residual_norm=last.residual_norm,
                         force_scale=last.force_scale, tolerance=last.tolerance,
                         relative_residual=last.relative_residual, energy_decrement=last.energy_decrement)
        work = self._certificate_counters()
        stats.update(certificate_factorisations=work["factorisations"] + shared["factorisations"],
                     certificate_solves=work["solves"] + shared["solves"])
        return make_result(self.problem, u, converged, reason, stats, self.path.result() if self.path else None,
                           iterations=counts.iterations, force_evaluations=model.force_evaluations,
                           factorisations=done["factorisations"], solves=done["solves"],
                           seconds=time.perf_counter() - self.t_start, certificate=certificate, protocol=protocol,
                           events=tuple(events))

    def _certificate_counters(self) -> dict:
        """Factorisations and solves of the certificate's backends during this solve."""
        total = {"factorisations": 0, "solves": 0}
        for name, start in self.certificate_counters0.items():
            now = self.workspace.backend_counters(name)
            for key in total:
                total[key] += now.get(key, 0) - start.get(key, 0)
        return total


def newton_solve(problem: EquilibriumProblem, opts: NewtonOptions, *, workspace: Workspace | None = None,
                 warm_start=None, warm_path=None, trace_path: bool = False, path_points=None, callback=None,
                 log=False):
    """Static equilibrium of ``problem`` by incremental (projected) Newton, without fallback:
    the quasi-static path (``opts.protocol == "path"``) or plain continuation."""
    if opts.protocol == "path" and warm_start is not None:
        raise ValueError("warm_start is a full-load continuation from a neighbouring design: use "
                         "protocol='continuation', or warm_path= (its states at the path's load levels)")
    if opts.protocol != "path" and warm_path is not None:
        raise ValueError("warm_path belongs to protocol='path'")
    session = Session(problem, opts, workspace, trace_path, path_points, callback, log,
                      warm_start is not None or warm_path is not None)
    ctx, path, finish = session.ctx, session.path, session.finish
    model, lin, monitor = ctx.model, ctx.lin, ctx.monitor
    extras = session.extras

    u0 = problem.imposed_displacements(0.0)
    if len(model.free) == 0:  # nothing to solve for
        u = problem.imposed_displacements(1.0)
        if path:
            path.scaled(model, u)
        return finish(u, True, "converged", 1.0, criterion="no-free-dofs")
    if problem.is_linear:
        return _solve_linear(ctx, path, finish)
    has_load = bool(np.any(problem.prescribed_mm != 0)) or problem.has_applied_forces
    if opts.protocol == "path" and has_load:
        from .quasistatic import follow_path  # quasistatic.py builds on this module's Session

        return follow_path(session, warm_path)

    max_increment = float(opts.max_increment)
    if trace_path and path_points is None:  # a curve: every increment, at most PATH_INCREMENT
        max_increment = min(max_increment, PATH_INCREMENT)
    first = min(float(opts.initial_increment), max_increment) if has_load else 1.0
    history = [(0.0, u0)]  # the last two converged (load factor, displacements)
    lam, dlam = 0.0, first
    warm = warm_start
    attempt = 0
    counts = ctx.counts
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
        counts.increment_attempts = attempt
        try:
            if warm_now:
                start = warm_point(problem, model, warm)
                extras["warm_start"] = "used"
            else:
                start = predict(ctx, history, target)
            budget = opts.warm_iterations if warm_now else opts.max_increment_iterations
            point, iterations = iterate(ctx, start, target, attempt, int(budget))
        except Failure as failure:
            lin.invalidate()
            if failure.reason in ("max-iterations", "callback"):
                return finish(history[-1][1], False, failure.reason, history[-1][0])
            counts.failed(failure.reason)
            monitor.note(f"increment {attempt} to lambda {target:.4f} failed ({failure})")
            if warm_now:
                warm = None  # restart cold
                extras["warm_start"] = "failed, restarted cold"
                continue
            if not opts.adaptive_increments or not has_load:
                return finish(history[-1][1], False, failure.reason, history[-1][0])
            dlam = 0.5 * (target - lam)
            if dlam < opts.min_increment:
                return finish(history[-1][1], False, "min-increment", history[-1][0],
                              last_increment_failure=failure.reason)
            continue
        warm = None
        counts.increments += 1
        step = target - lam
        lam = target
        history = (history + [(lam, point.u)])[-2:]
        if path:
            path.add(model, lam, point)
        if lam >= 1.0:
            return finish(point.u, True, "converged", 1.0)
        dlam = step * (opts.grow if iterations <= opts.easy_iterations else 1.0)
        dlam = min(dlam, max_increment, 1.0 - lam)


def _solve_linear(ctx: Context, path: PathRecorder | None, finish):
    """Linear potential, geometric nonlinearity off: one factorisation, one solve."""
    model, lin = ctx.model, ctx.lin
    problem = model.problem
    u0 = problem.imposed_displacements(0.0)
    try:
        lin.factor(model.point(u0), allow_shift=False)
    except Failure as failure:
        return finish(u0, False, failure.reason, 0.0, criterion=failure.detail)
    u = problem.imposed_displacements(1.0)
    load = tangent_product(problem, lin.factor_coefficients, u)
    u[model.free] = lin.solve(problem.applied_forces[model.free] - load[model.free])
    if not np.all(np.isfinite(u)):
        return finish(u0, False, "non-finite", 0.0)
    check_convergence(ctx, model.point(u), decrement=0.0)
    if path:
        path.scaled(model, u)
    ctx.counts.increments = 1
    # the tangent is constant and its LLᵀ just succeeded: positive definite, every state stable
    proven = StabilityCertificate(stable=True, negative_eigenvalues=0, min_eigenvalue=None, mode=None,
                                  method="factorisation")
    return finish(u, True, "converged", 1.0, criterion="linear-solve", protocol="linear", certificate=proven)


def warm_point(problem: EquilibriumProblem, model: Model, warm, load_factor: float = 1.0) -> Point:
    """The start at ``load_factor`` from warm displacements: free DOFs from ``warm``, the rest imposed."""
    warm = np.asarray(warm, dtype=float).ravel()
    if warm.shape != (problem.n_dofs,):
        raise ValueError(f"warm_start must have {problem.n_dofs} entries (2N displacements), got {warm.shape}")
    u = problem.imposed_displacements(load_factor)
    u[model.free] = np.where(np.isfinite(warm[model.free]), warm[model.free], 0.0)
    point = model.point(u)
    return point if point.finite else model.point(problem.imposed_displacements(load_factor))


def predict(ctx: Context, history, target: float) -> Point:
    """Start of an increment: the lowest-Π of tangent predictor, secant extrapolation, plain state.

    The tangent predictor solves K_ff Δu_f = −K_fp Δu_p + Δλ f_f with the tangent of the last
    converged state, reusing the factor of the increment's last iteration.
    """
    model, lin = ctx.model, ctx.lin
    problem = model.problem
    lam, u_k = history[-1]
    dlam = target - lam
    plain = u_k + problem.imposed_displacements(dlam)
    candidates = [model.point(plain)]
    if lin.factor_at is None:  # no factor left by the last increment: factor at u_k
        try:
            lin.factor(model.point(u_k))
        except Failure:
            pass
    # the free particles may follow the imposed motion: cap the predictor at twice its largest step
    max_step = max(ctx.max_step, 2.0 * largest_nodal(problem.imposed_displacements(dlam)))
    if lin.factor_at is not None:
        load = tangent_product(problem, lin.factor_coefficients, problem.imposed_displacements(dlam))
        du_f = lin.solve(dlam * problem.applied_forces[model.free] - load[model.free])
        if np.all(np.isfinite(du_f)):
            step = np.zeros(problem.n_dofs)
            step[model.free] = du_f
            step *= cap_factor(step, max_step)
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
        candidates.append(model.point(plain + cap_factor(step, max_step) * step))
    finite = [c for c in candidates if c.finite]
    if not finite:
        raise Failure("non-finite", "no predictor has a finite energy")
    return min(finite, key=lambda c: c.energy)
