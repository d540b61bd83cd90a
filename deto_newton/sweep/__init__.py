"""Sweeps of independent runs (optimisations and cross-evaluations), on Dask or serially.

``load_spec`` reads a sweep file into :class:`Task` objects, ``run_sweep`` runs them (each
into its own folder, atomically and resumably) and returns their records.
"""
from .execute import DaskUnavailable, finished_records, run_sweep, write_table
from .runner import SweepConflict, run_task
from .tasks import SweepSpecError, Task, load_spec, selected, tasks_from_spec

__all__ = ["DaskUnavailable", "finished_records", "SweepConflict", "SweepSpecError", "Task", "load_spec", "run_sweep", "run_task", "selected", "tasks_from_spec", "write_table"]
