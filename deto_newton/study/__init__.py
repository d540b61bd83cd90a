"""`deto study`: what accuracy costs in time (Newton against damped dynamics) and what each
effect costs.

Modules, one job each:
    plans.py         solver settings and the full / quick plans of the accuracy study
    accuracy.py      the reference (quasi-static path) and the equilibrium-level sweep against it
    optimisation.py  whole OC runs per solver on a small copy of the scene, designs compared
    scaling.py       time per analysis over N, fitted exponents
    fronts.py        Pareto fronts and the time each solver needs to reach an accuracy
    effects.py       the cost of each effect, and the counters of what is not done
    runner.py        both studies end to end
    report.py        runs.csv, figures and summary.md, written atomically
"""
from .plans import EFFECTS_PLANS, FULL, PLANS, QUICK, AccuracyPlan, Setting
from .report import write_accuracy, write_effects
from .runner import AccuracyStudy, EffectsStudy, accuracy_study, effects_study

__all__ = ["EFFECTS_PLANS", "FULL", "PLANS", "QUICK", "AccuracyPlan", "AccuracyStudy", "EffectsStudy", "Setting",
           "accuracy_study", "effects_study", "write_accuracy", "write_effects"]
