"""The DETO optimality-criteria loop: analysis, sensitivities, filter, OC update, repeated."""
from __future__ import annotations

import hashlib
import json
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from solvers.assembly import Workspace
from solvers.result import EquilibriumResult

from .analysis import analyze_problem, solver_settings, solver_spec
from .checkpoint import OptimizationState, load_checkpoint, save_checkpoint
from .filtering import SensitivityFilter
from .heartbeat import Heartbeat
from .oc import oc_update
from .scene import Scene, equilibrium_problem, validate_design
from .sensitivity import sensitivities
from .thermo import thermo_columns


MAX_RETREATS = 3  # an OC update whose design has no equilibrium is redone with half the move, at most this often
OSCILLATION_COSINE = -0.5  # an update at its move limit this opposed to the last one (cosine of the Δχ): oscillation
MIN_ALPHA_FRACTION = 1 / 16  # the damping exponent is not halved below this fraction of optimization.alpha
# optimization.adapt_move (MMA's asymptote rule, Svanberg 1987, applied to the move limits), from the
# first oscillating update on: a particle whose update turns back against its last change has its
# move limit multiplied by MOVE_SHRINK, one that keeps its direction for the second update in a row
# by MOVE_GROW, within [MIN_MOVE_SCALE, 1] x optimization.move
MOVE_SHRINK, MOVE_GROW, MIN_MOVE_SCALE = 0.7, 1.2, 0.01
OBJECTIVE_WINDOW = 10  # optimization.objective_tol: the steps over which U_tot must stay within the band


class OptimizationStep(dict):
    """What ``callback`` receives after each step: the history record (a dict), plus the
    design that was analysed (``chi``) and its equilibrium (``equilibrium``)."""

    def __init__(self, record: dict, chi: np.ndarray, equilibrium: EquilibriumResult):
        super().__init__(record)
        self.chi = chi
        self.equilibrium = equilibrium


@dataclass
class OptimizationResult:
    """Final design, per-step history, the final design's equilibrium and why the loop stopped."""

    chi: np.ndarray
    history: list[dict]
    equilibrium: EquilibriumResult | None
    converged: bool
    # "converged" (max |Δχ| < tol) or "objective-settled" (_objective_settled); "max-steps",
    # "equilibrium-failed" (no retreat left: _retreat)
    reason: str
    seconds: float = 0.0
    stats: dict = field(default_factory=dict)


def _fingerprint(scene: Scene, solver: str, options: dict) -> str:
    described = {k: v for k, v in scene.to_dict().items() if k != "source"}  # a moved checkout may resume
    text = json.dumps({"scene": described, "solver": solver, "options": options}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _step_record(scene: Scene, applied_forces: np.ndarray, step: int, result: EquilibriumResult,
                 chi: np.ndarray, change: float, seconds: float) -> dict:
    internal = result.reactions + applied_forces
    return {
        "step": step,
        "energy": result.energy,
        "objective": float(np.sum(result.bond_energies)),
        "reaction": result.reaction,
        "volume_fraction": float(np.mean(chi)),
        "max_change": change,
        "solver_reason": result.reason,
        "load_factor": float(result.stats.get("load_factor", 1.0 if result.converged else 0.0)),
        "protocol": result.protocol,
        "stable": result.stable,
        "snaps": len(result.events),
        "levels": int(result.stats.get("levels_solved", 0)),  # path levels solved (1: the warm last level alone)
        "accepted": int(result.stats.get("accepted_solves", 0)),  # solves ended at Newton's acceptable residual
        "retried": "nudged_retry" in result.stats,  # Newton gave up and its nudged retry made this state
        "iterations": result.iterations,
        "factorisations": result.factorisations,
        "solver_seconds": result.seconds,
        "seconds": seconds,
        **thermo_columns(scene.thermo, result.positions, internal),
    }


def optimize(scene: Scene, solver: str = "newton", callback: Callable[[dict], None] | None = None,
             checkpoint: str | Path | None = None, resume: bool = False, progress: bool = True,
             warm_start: bool = True, max_steps: int | None = None, **solver_options) -> OptimizationResult:
    """Optimise the scene's design by the OC method of the paper (Eq. 5–7).

    Each step solves the equilibrium of the current design with ``solver``, computes
    sensitivities, filters them and updates χ. Newton follows the quasi-static path (protocol
    "path"): with ``optimization.warm_path`` (the default) each step's load levels start from
    the previous design's states at the same levels, and the final design, the one reported,
    is loaded from rest (its own path: the definition; a warm path can end elsewhere where
    designs snap differently); without it every design is loaded from rest. With protocol
    "continuation" Newton starts at full load from the previous design's state.
    ``warm_start=False`` solves every design from rest whatever the protocol; damped dynamics
    always restart from the undeformed state, as in the paper. ``callback(report)`` is called after every step with a
    :class:`OptimizationStep` (the history record, the analysed design and its equilibrium). With
    ``checkpoint`` the state is saved atomically after every step; with ``progress`` a line per step,
    and inside an analysis that runs long a line every HEARTBEAT_SECONDS (:mod:`.heartbeat`); ``resume=True``
    continues from it and ends with exactly the history of an uninterrupted run
    (the timing columns aside).

    A design whose equilibrium fails (Newton and its fallback gave up) is not the end of the
    run while it can be avoided: the update that produced it is redone from the last analysed
    design with half the move limit (:func:`_retreat`), at most MAX_RETREATS times in a row;
    the move limit then doubles back after each step, up to ``optimization.move``. The
    history's ``move`` column is the limit each update used, ``retreats`` how often it was halved.

    An update that reaches its move limit pointing back against the last one (:func:`_reverses`)
    is redone with half the damping exponent α (down to MIN_ALPHA_FRACTION × ``optimization.alpha``),
    which stays halved while the design oscillates and doubles back after each step that does not
    (history columns ``alpha``, ``oscillating``). With ``optimization.adapt_move`` (the default) the
    first oscillating update also starts per-particle move limits (:func:`_adapted_move_scale`),
    kept for the rest of the run (columns ``narrowed``: particles below the full limit, ``min_move``,
    ``held``). From then on too, with ``optimization.average_sensitivities`` (the default), each
    update uses the mean of its filtered sensitivities and the last update's (the history averaging
    of BESO, Huang & Xie 2007): where a design change makes the structure snap differently the
    sensitivities jump, and the update from either side of that boundary points across it (history
    column ``averaged``). A run that never oscillates is plain OC. The run has converged when the
    update with the full α would change χ by less than ``optimization.tol`` (``undamped_change``; a
    damped update is small because α is) and no particle is held at a narrowed limit (:func:`_held`):
    :func:`_settled` (reason "converged"). A run whose limits adapted has also converged when U_tot
    stays within ``optimization.objective_tol`` over OBJECTIVE_WINDOW steps (reason
    "objective-settled": :func:`_objective_settled`). :func:`_stop_reason` is the one test, after a
    step and on resume.
    """
    opt = scene.optimization
    spec = solver_spec(solver)
    settings = solver_settings(scene, spec.name, **solver_options)
    protocol = getattr(settings, "protocol", "ramp")
    steps_cap = opt.max_steps if max_steps is None else int(max_steps)
    lattice = scene.lattice
    target_volume = opt.f * lattice.n_particles
    maximise = len(scene.forces) == 0  # imposed displacements: the stiffest design stores the most energy
    design_filter = SensitivityFilter.from_lattice(lattice, opt.r_min, opt.beta) if opt.filter else None
    fingerprint = _fingerprint(scene, spec.name, solver_options)
    checkpoint = Path(checkpoint) if checkpoint is not None else None
    if checkpoint is not None:
        checkpoint.parent.mkdir(parents=True, exist_ok=True)  # a new run folder, as deto run makes one
    reporter = _progress_reporter(progress, steps_cap)

    def beat(label: str) -> dict:  # a line every HEARTBEAT_SECONDS inside a long analysis
        return {"callback": Heartbeat(reporter, label)} if progress else {}

    if resume and checkpoint is not None and checkpoint.exists():
        state = load_checkpoint(checkpoint, fingerprint)
    else:
        state = OptimizationState(step=0, chi=validate_design(scene, None), displacements=None, history=[])
    settled = _stop_reason(state.history, opt) if state.history else None  # a resumed run may be done
    converged, reason = settled is not None, settled or "max-steps"
    started = time.perf_counter()
    result = None
    workspace = Workspace(equilibrium_problem(scene, state.chi)) if spec.takes_workspace else None
    while not converged and state.step < steps_cap:
        t0 = time.perf_counter()
        analysed_chi = state.chi
        problem = equilibrium_problem(scene, analysed_chi)
        result = analyze_problem(problem, scene, solver=spec.name, workspace=workspace,
                                 **_warm(state, warm_start, protocol, opt.warm_path), **_step_options(solver_options),
                                 **beat(f"step {state.step + 1}"))
        if not result.converged:
            retreated = _retreat(state, target_volume, opt, time.perf_counter() - t0)
            if retreated is None:
                reason = "equilibrium-failed"
                break
            state = retreated
            last = state.history[-1]
            reporter(f"step {last['step']}: the updated design has no equilibrium ({result.reason}); "
                     f"update redone with move {last['move']:g}")
            if checkpoint is not None:
                save_checkpoint(checkpoint, state, fingerprint)
            continue
        unit_energies = problem.potential.energy(result.elongations)
        s = sensitivities(state.chi, lattice.bonds, unit_energies, opt.p)
        s_hat = design_filter(state.chi, s) if design_filter is not None else s
        averaged = opt.average_sensitivities and _has_oscillated(state)
        if averaged:
            s_hat = 0.5 * (s_hat + state.s_hat)
        cap = _move_cap(state.history, opt, maximise)
        move = _next_move(state.history, cap)
        alpha = _next_alpha(state.history, opt.alpha)
        new_chi, _ = oc_update(state.chi, s_hat, target_volume, alpha=alpha, move=move, chi_min=opt.chi_min)
        oscillating = _reverses(new_chi - state.chi, state, move)
        move_scale, limits = None, move
        if opt.adapt_move and (state.move_scale is not None or oscillating):
            move_scale = _adapted_move_scale(state, new_chi - state.chi)  # a reversal has a last change
            limits = move * move_scale
            new_chi, _ = oc_update(state.chi, s_hat, target_volume, alpha=alpha, move=limits, chi_min=opt.chi_min)
            oscillating = _reverses(new_chi - state.chi, state, limits)
        if oscillating and 0.5 * alpha >= MIN_ALPHA_FRACTION * opt.alpha:
            alpha *= 0.5
            new_chi, _ = oc_update(state.chi, s_hat, target_volume, alpha=alpha, move=limits, chi_min=opt.chi_min)
        change = float(np.max(np.abs(new_chi - state.chi)))
        undamped = _undamped_change(state.chi, s_hat, target_volume, opt, limits, alpha, change)
        record = _step_record(scene, problem.applied_forces, state.step + 1, result, new_chi, change, time.perf_counter() - t0)
        held = _held(new_chi - state.chi, state, limits, cap)
        record.update(move=move, move_cap=cap, alpha=alpha, retreats=0, oscillating=oscillating,
                      undamped_change=undamped, averaged=averaged,
                      narrowed=0 if move_scale is None else int(np.count_nonzero(move_scale < 1.0)),
                      held=held, min_move=float(np.min(limits)))
        kept = None if state.analysed_chi is None else _direction_kept(new_chi - state.chi, state)
        state = OptimizationState(step=state.step + 1, chi=new_chi, displacements=result.displacements.ravel().copy(),
                                  history=state.history + [record],
                                  path_states=result.stats.get("path_states") if opt.warm_path else None,
                                  analysed_chi=analysed_chi, s_hat=s_hat, move_scale=move_scale, kept=kept)
        if checkpoint is not None:
            save_checkpoint(checkpoint, state, fingerprint)
        reporter(record)
        if callback is not None:
            callback(OptimizationStep(record, analysed_chi, result))
        settled = _stop_reason(state.history, opt)
        if settled is not None:
            converged, reason = True, settled
    reporter(None)
    final = None
    if reason != "equilibrium-failed":
        # the final design's equilibrium: damped dynamics ramp from rest and record their path on
        # the way; Newton's path loads it from rest whatever warm_path (its own quasi-static path),
        # the continuation starts from the last step's state (the curve is traced in run_output)
        final = analyze_problem(equilibrium_problem(scene, state.chi), scene, solver=spec.name, workspace=workspace,
                                trace_path=protocol != "continuation",
                                **_warm(state, warm_start, protocol, warm_path=False),
                                **solver_options, **beat("the final design, from rest"))
    return OptimizationResult(
        chi=state.chi, history=state.history, equilibrium=final if final is not None else result,
        converged=converged, reason=reason,
        seconds=time.perf_counter() - started,
        stats={"steps": state.step, "protocol": protocol,
               # a linear scene's steps are one linear solve each (history protocol "linear"): nothing warm
               "warm_path": bool(warm_start and protocol == "path" and opt.warm_path
                                 and any(str(r.get("protocol", "")).startswith("path") for r in state.history))},
    )


def _has_oscillated(state: OptimizationState) -> bool:
    """Has an update of the run oscillated (:func:`_reverses`; with adapt_move its limits adapted),
    with the last update's sensitivities kept (the average's other half)?"""
    oscillated = state.move_scale is not None or any(r.get("oscillating") for r in state.history)
    return oscillated and state.s_hat is not None


def _stop_reason(history: list[dict], opt) -> str | None:
    """Why the run has converged with the last step of ``history`` ("converged": :func:`_settled`,
    "objective-settled": :func:`_objective_settled`), or None while it goes on."""
    last = history[-1]
    if _settled(last, opt.tol):
        return "converged"
    if _objective_settled(history, opt.objective_tol):
        return "objective-settled"
    if last.get("move_cap", np.inf) < opt.tol and not last.get("retreats"):
        return "stagnated"
    return None


def _move_cap(history: list[dict], opt, maximise: bool) -> float:
    """The run's move limit for the next update: ``optimization.move``, halved each time the
    objective has stagnated (:func:`_stagnated`) over ``optimization.stagnation_window`` steps."""
    cap = float(history[-1].get("move_cap", opt.move)) if history else float(opt.move)
    window = int(opt.stagnation_window)
    return 0.5 * cap if window and _stagnated(history, window, opt.objective_tol, maximise) else cap


def _stagnated(history: list[dict], window: int, rtol: float, maximise: bool) -> bool:
    """Has a run whose move limits adapted stopped improving: is the best U_tot of its last
    ``window`` steps, all at the present move cap and none redone by a retreat, no better than
    the best of the ``window`` before by more than ``rtol`` of it (higher is better under imposed
    displacements, ``maximise``; lower under forces)?

    Where designs sit on a snap boundary the objective jumps with the branch the structure
    settles on, and the sensitivities with it; such a run climbs, then wanders in a band for as
    long as it runs (three_support_settlement weak_c: U_tot 0.79–1.03 kN·mm from step 280 to 425
    with every update at the move limit; benchmarks/README.md). Halving the move limit there and
    again after each further ``window`` without progress ends it: once the cap is below
    ``optimization.tol`` every particle moves less than the paper's convergence test allows
    (:func:`_stop_reason`, "stagnated")."""
    if len(history) < 2 * window:
        return False
    recent, before = history[-window:], history[-2 * window:-window]
    cap = recent[-1].get("move_cap")
    if any(r.get("move_cap") != cap or r.get("retreats") for r in recent):
        return False
    if not all(r.get("narrowed") for r in recent + before):
        return False
    best_recent, best_before = (_best([r["objective"] for r in rows], maximise) for rows in (recent, before))
    margin = rtol * abs(best_before)
    return best_recent <= best_before + margin if maximise else best_recent >= best_before - margin


def _best(objectives: list[float], maximise: bool) -> float:
    return max(objectives) if maximise else min(objectives)


def _objective_settled(history: list[dict], rtol: float) -> bool:
    """Has a run whose move limits adapted (it oscillated: ``narrowed`` particles) settled in its
    objective: U_tot within ``rtol`` (relative to its mean) over the last OBJECTIVE_WINDOW steps,
    none of them redone by a retreat and all with the same number of snaps?

    Such a run can wander in a flat valley: on doubly_fixed_beam weak_c U_tot stayed within 0.05 %
    for 30 steps while particles still moved 0.02–0.09 (README); the χ test alone never ends it."""
    window = history[-OBJECTIVE_WINDOW:]
    if rtol <= 0 or len(window) < OBJECTIVE_WINDOW or not all(r.get("narrowed") for r in window):
        return False
    if any(r.get("retreats") for r in window) or len({r.get("snaps") for r in window}) > 1:
        return False
    objectives = np.array([r["objective"] for r in window])
    return float(np.ptp(objectives)) <= rtol * abs(float(np.mean(objectives)))


def _settled(record: dict, tol: float) -> bool:
    """Has the run converged with the step ``record``: the update with the full α changes χ by less
    than ``tol`` (a damped update is small because α is), no particle is held back at a narrowed
    limit (:func:`_held`), and the update was not redone by a retreat (its design is still to be
    analysed)?"""
    return (record.get("undamped_change", record["max_change"]) < tol and not record.get("held")
            and not record.get("retreats"))


def _next_move(history: list[dict], full_move: float) -> float:
    """The move limit of the next update: twice the last one's (after a retreat), at most ``full_move``."""
    last = history[-1].get("move") if history else None
    return full_move if last is None else min(full_move, 2.0 * float(last))


def _next_alpha(history: list[dict], full_alpha: float) -> float:
    """The damping exponent of the next update: the last one's while the design oscillates,
    otherwise twice the last one's, at most ``full_alpha``."""
    last = history[-1] if history else {}
    if last.get("alpha") is None:
        return full_alpha
    return float(last["alpha"]) if last.get("oscillating") else min(full_alpha, 2.0 * float(last["alpha"]))


def _adapted_move_scale(state: OptimizationState, trial_change: np.ndarray) -> np.ndarray | None:
    """Each particle's move limit for this update, as a fraction of the step's move limit: the
    last update's fraction (1 when there was none) × MOVE_SHRINK where the trial update
    ``trial_change`` points back against the last change of χ, × MOVE_GROW where it keeps its
    direction and the last update kept its own too (``state.kept``; none known: kept), unchanged
    otherwise; within [MIN_MOVE_SCALE, 1]. None on the first update (no last change).

    The rule is MMA's for its asymptotes (Svanberg 1987). Halving α alone (:func:`_reverses`) leaves
    small weak_c cases of the paper moving at the limit to max_steps (README): their objective
    jumps where a design change makes the structure snap into another state, and the sensitivities
    with it, so the update keeps turning back; a limit that shrinks geometrically each time it does
    damps such a cycle, and one that grows back frees a particle that keeps its direction.

    Growing only on the second update in a row that keeps its direction damps longer cycles too.
    doubly_fixed_beam weak's grey particles turn back every third update or so (χ 0.51 → 0.61 →
    0.71 → 0.65 → 0.56 → 0.46 → ...); growing at every kept update, their limit changed by
    0.7 × 1.2² ≈ 1.008 a half-cycle and the run moved at the full limit to max_steps 200 (U_tot
    1.496 kN·mm); growing on the second kept update it changes by 0.7 × 1.2 = 0.84 and the run
    settles (benchmarks/README.md, "Move limits grow on the second update in a row")."""
    if state.analysed_chi is None:
        return None
    scale = np.ones_like(trial_change) if state.move_scale is None else state.move_scale
    turn = _direction_kept(trial_change, state)
    kept_before = np.ones_like(trial_change) if state.kept is None else state.kept
    grow = (turn > 0) & (kept_before > 0)
    scale = np.where(turn < 0, MOVE_SHRINK * scale, np.where(grow, MOVE_GROW * scale, scale))
    return np.clip(scale, MIN_MOVE_SCALE, 1.0)


def _direction_kept(change: np.ndarray, state: OptimizationState) -> np.ndarray:
    """Per particle, +1 where ``change`` keeps the direction of the last change of χ
    (``state.chi − state.analysed_chi``), −1 where it turns back, 0 where either is zero."""
    return np.sign(change) * np.sign(state.chi - state.analysed_chi)


def _held(change: np.ndarray, state: OptimizationState, limits: float | np.ndarray, full_move: float) -> int:
    """How many particles the update ``change`` moves by their whole limit, where that limit is
    narrowed below ``full_move`` (by :func:`_adapted_move_scale` or by a retreat), in the direction of
    their last change: they are held back, not settled, so the run has not converged however small
    their move (their limits grow back by MOVE_GROW, and a retreat's doubles back, a step)."""
    if state.analysed_chi is None:
        return 0
    at_narrowed_limit = (np.abs(change) >= 0.999 * limits) & (limits < full_move)
    return int(np.count_nonzero(at_narrowed_limit & (_direction_kept(change, state) > 0)))


def _undamped_change(chi: np.ndarray, s_hat: np.ndarray, target_volume: float, opt, move: float | np.ndarray,
                     alpha: float, change: float) -> float:
    """max |Δχ| of the update with the full damping exponent (the convergence test of a damped
    step); ``change``, the update's own, when it used the full α."""
    if alpha == opt.alpha:
        return change
    undamped, _ = oc_update(chi, s_hat, target_volume, alpha=opt.alpha, move=move, chi_min=opt.chi_min)
    return float(np.max(np.abs(undamped - chi)))


def _reverses(change: np.ndarray, state: OptimizationState, move: float | np.ndarray) -> bool:
    """Does the update ``change`` (Δχ at move limit ``move``, one or per particle) oscillate: does
    it reach its move limit (some particle at its own) while pointing back against the last update
    (cosine below OSCILLATION_COSINE)?

    The OC update can 2-cycle at the move limit for ever (the 20 × 7 cantilever, lin: U
    alternating between 0.0094083 and 0.0094761 kN·mm from step ~30 to 200). Linearised about
    its fixed point the update multiplies a perturbation by 1 + α·J; a cycle means 1 + α·J < −1.
    Halving the move limit only shrinks the cycle to the limit (measured: it went on at 0.0125);
    halving α while the design oscillates, and doubling it back after, damps it (tests/test_oscillation.py)."""
    if state.analysed_chi is None or np.all(np.abs(change) < 0.999 * move):
        return False
    previous = state.chi - state.analysed_chi
    norms = float(np.linalg.norm(change) * np.linalg.norm(previous))
    return norms > 0 and float(np.dot(change, previous)) / norms < OSCILLATION_COSINE


def _retreat(state: OptimizationState, target_volume: float, opt, failed_seconds: float) -> OptimizationState | None:
    """The last OC update redone with half its move limit (and the damping exponent α it used),
    from the last analysed design and its sensitivities, because the design it produced has no
    equilibrium; None when that is not possible (the first design, no sensitivities kept, or
    MAX_RETREATS retreats already). The failed analysis's ``failed_seconds`` count in that
    step's ``seconds``; ``undamped_change`` is the full-α update's at the halved limit."""
    if not state.history or state.analysed_chi is None or state.s_hat is None:
        return None
    last = state.history[-1]
    if int(last.get("retreats", 0)) >= MAX_RETREATS:
        return None
    move = 0.5 * float(last.get("move", opt.move))
    alpha = float(last.get("alpha", opt.alpha))
    limits = move if state.move_scale is None else move * state.move_scale
    chi, _ = oc_update(state.analysed_chi, state.s_hat, target_volume, alpha=alpha, move=limits, chi_min=opt.chi_min)
    change = float(np.max(np.abs(chi - state.analysed_chi)))
    undamped = _undamped_change(state.analysed_chi, state.s_hat, target_volume, opt, limits, alpha, change)
    amended = {**last, "max_change": change, "move": move, "undamped_change": undamped,
               "min_move": float(np.min(limits)),
               "retreats": int(last.get("retreats", 0)) + 1, "seconds": float(last["seconds"]) + failed_seconds}
    return replace(state, chi=chi, history=state.history[:-1] + [amended])  # kept: as the update at its full move


def _warm(state: OptimizationState, enabled: bool, protocol: str, warm_path: bool) -> dict:
    """The warm start the protocol takes from the previous step's equilibrium (none for damped
    dynamics; for the path, the previous design's level states only if ``warm_path``)."""
    if not enabled:
        return {}
    if protocol == "path":
        return {"warm_path": state.path_states} if warm_path else {}
    if protocol == "continuation":
        return {"warm_start": state.displacements}
    return {}


def _step_options(solver_options: dict) -> dict:
    """A step's solver options: the certificate's eigenvalue estimate only where it was asked for
    (every options type has ``estimate_eigenvalue``; the final analysis keeps its default)."""
    return {"estimate_eigenvalue": False, **solver_options}


def _progress_reporter(enabled: bool, total: int) -> Callable[[dict | str | None], None]:
    """One line per step: a self-overwriting line on a terminal, plain lines otherwise; a string
    is a note on a line of its own (after the live line, which goes on below it)."""
    stream = sys.stderr
    live = enabled and stream.isatty()

    def report(record):
        if not enabled:
            return
        if record is None:
            if live:
                stream.write("\n")
            return
        if isinstance(record, str):
            stream.write(("\n" if live else "") + record + "\n")
            stream.flush()
            return
        line = (f"step {record['step']:4d}/{total}  U_tot {record['energy']:.6e} kN·mm  "
                f"reaction {record['reaction']:.4g} kN  change {record['max_change']:.4f}  "
                f"{record['seconds']:.2f} s")
        if live:
            filled = int(20 * record["step"] / max(total, 1))
            stream.write(f"\r[{'#' * filled}{'.' * (20 - filled)}] {line}")
        else:
            stream.write(line + "\n")
        stream.flush()

    return report
