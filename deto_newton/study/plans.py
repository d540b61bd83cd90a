"""What a study runs: solver settings, and the full and quick plans of the accuracy study."""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product


@dataclass(frozen=True)
class Setting:
    """One solver with a few options that differ from the scene's (the rest are the scene's)."""

    solver: str  # a registered solver name
    options: tuple = ()  # ((name, value), ...), in the order they are shown

    @classmethod
    def of(cls, solver: str, **options) -> "Setting":
        return cls(solver, tuple(options.items()))

    @property
    def kwargs(self) -> dict:
        return dict(self.options)

    @property
    def label(self) -> str:
        shown = " ".join(f"{name}={value:g}" if isinstance(value, float) else f"{name}={value}"
                         for name, value in self.options)
        return f"{self.solver} {shown}".strip()


TABLE2 = {"etol": 1e-8, "rate": 1e-4}  # paper Table 2 (dt, dmax and average are the scenes' defaults)


def newton_grid(rtols, increments) -> tuple[Setting, ...]:
    """Newton on the quasi-static path at every (rtol, path_increment) pair."""
    return tuple(Setting.of("newton", rtol=r, path_increment=h) for h, r in product(increments, rtols))


def damped_grid(etols, slow_rates, solvers=("fire", "quickmin")) -> tuple[Setting, ...]:
    """Each damped solver over ``etols`` at the paper's rate, and at Table 2's etol over ``slow_rates``."""
    return tuple([Setting.of(s, etol=e, rate=TABLE2["rate"]) for s in solvers for e in etols]
                 + [Setting.of(s, etol=TABLE2["etol"], rate=r) for s in solvers for r in slow_rates])


@dataclass(frozen=True)
class AccuracyPlan:
    """Every setting of one accuracy study (``FULL`` or ``QUICK``)."""

    name: str
    newton: tuple  # Settings swept at the equilibrium level
    damped: tuple
    reference: dict  # Newton options of the reference (protocol path)
    reference_check: dict | None  # a second, finer reference: shows the first is converged
    design_steps: int  # OC steps of the built-in optimised design (full-load continuation)
    optimisation_lattice: tuple  # (nelx, nely) of the optimisation-level runs (at most the scene's)
    optimisation_steps: int  # OC step cap of every optimisation-level run
    optimisation: tuple  # Settings of the optimisation level; the first is the reference design
    scaling_sizes: tuple  # ((nelx, nely), ...)
    scaling: tuple  # ((Setting, budget s: it stops where its last time × the N ratio predicts more), ...)
    note: str = ""  # what the plan leaves out to fit its time, for the summary


NEWTON_DEFAULT = Setting.of("newton")
FIRE_TABLE2 = Setting.of("fire", **TABLE2)
QUICKMIN_TABLE2 = Setting.of("quickmin", **TABLE2)

FULL = AccuracyPlan(
    name="full",
    newton=newton_grid((1e-2, 1e-4, 1e-6, 1e-8, 1e-10, 1e-12), (0.05, 0.025, 0.0125)),
    damped=(*damped_grid((1e-4, 1e-8, 1e-10), (5e-5, 2.5e-5), solvers=("fire",)),
            *damped_grid((1e-8,), (5e-5,), solvers=("quickmin",))),
    reference={"rtol": 1e-12, "path_increment": 0.00625},
    reference_check={"rtol": 1e-12, "path_increment": 0.003125},
    design_steps=200,
    optimisation_lattice=(30, 10),
    optimisation_steps=10,
    optimisation=(NEWTON_DEFAULT, Setting.of("newton", protocol="continuation"),
                  FIRE_TABLE2, Setting.of("fire", etol=1e-8, rate=4e-4),
                  QUICKMIN_TABLE2, Setting.of("quickmin", etol=1e-8, rate=4e-4)),
    scaling_sizes=((45, 15), (90, 30), (180, 60), (300, 100), (520, 173), (900, 300)),
    scaling=((NEWTON_DEFAULT, math.inf), (FIRE_TABLE2, 300.0), (QUICKMIN_TABLE2, 300.0)),
    note=("Sized to take about an hour on 2 cores: quick-min (about 40 s per analysis at 2,685 "
          "particles, whatever its etol: the ramp is 200,000 steps) runs at Table 2 and at half its rate only; "
          "FIRE's etol sweep is 1e-4, 1e-8, 1e-10; the optimisation level stops at 10 OC steps on a 30 × 10 "
          "copy of the scene (a damped-dynamics OC step there takes 2–7 s); the scaling level runs Newton up to "
          "269,850 particles and stops a damped solver at the first size where its last analysis, scaled by the "
          "ratio of particle counts, predicts more than 5 minutes."),
)

QUICK = AccuracyPlan(
    name="quick",
    newton=newton_grid((1e-2, 1e-6, 1e-10, 1e-12), (0.025,)),
    damped=(Setting.of("fire", etol=1e-4, rate=1e-4), FIRE_TABLE2, QUICKMIN_TABLE2),
    reference={"rtol": 1e-12, "path_increment": 0.0125},
    reference_check=None,
    design_steps=10,
    optimisation_lattice=(24, 8),
    optimisation_steps=4,
    optimisation=(NEWTON_DEFAULT, FIRE_TABLE2, QUICKMIN_TABLE2),
    scaling_sizes=((24, 8), (45, 15)),
    scaling=((NEWTON_DEFAULT, math.inf), (FIRE_TABLE2, 60.0)),
    note="The quick plan: a few settings per solver, no finer-increment check of the reference, small sizes.",
)

PLANS = {"full": FULL, "quick": QUICK}

EFFECTS_PLANS = {"full": {"repeats": 3, "steps": 3}, "quick": {"repeats": 1, "steps": 2}}  # effects_study kwargs
