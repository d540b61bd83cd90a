"""Run a sweep's tasks: through ``dask.distributed`` (a local cluster, or an existing one at
``--scheduler``) or one after another in this process.

Tasks are independent except that an evaluation waits for the optimisation whose design it
reads. A failed task is reported with its reason and the others go on. After every finished
task the sweep's table (``ROOT/sweep.json`` and ``ROOT/sweep.csv``) is rewritten atomically,
so an interrupted sweep keeps what it finished; rerunning it skips finished tasks.
With a remote scheduler the workers must see ``ROOT`` (a shared file system).
"""
from __future__ import annotations

import sys
import time
import uuid
from contextlib import suppress
from pathlib import Path

from ..output import write_history_csv, write_json
from .runner import STAGING, finished_record, run_task
from .tasks import Task, ordered

TABLE_COLUMNS = ("name", "kind", "status", "case", "material", "design", "reason", "steps", "energy_kN_mm",
                 "reaction_kN", "stable", "load_factor", "snaps", "seconds", "error")


class DaskUnavailable(RuntimeError):
    """The 'sweep' extra (dask.distributed) is not installed."""


class Progress:
    """One line per finished task: counts of done / running / failed / waiting, on a stream."""

    def __init__(self, total: int, log=sys.stderr):
        self.total, self.log = total, log
        self.started = time.perf_counter()

    def report(self, record: dict, counts: dict) -> None:
        if self.log is None:
            return
        what = record.get("reason") or record.get("error", "")
        if record.get("previously_finished"):
            what = f"finished before ({what})"
        print(f"sweep: [{counts['done']} done, {counts['running']} running, {counts['failed']} failed, "
              f"{counts['waiting']} waiting of {self.total}; {time.perf_counter() - self.started:.0f} s] "
              f"{record['name']}: {record['status']}, {what}", file=self.log, flush=True)


def run_sweep(tasks: list[Task], root: str | Path, *, serial: bool = False, scheduler: str | None = None,
              workers: int | None = None, log=sys.stderr) -> list[dict]:
    """Run every task into ``root``; their records in task order (see :func:`runner.run_task`)."""
    tasks = ordered(list(tasks))
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for task in tasks:  # a changed task under a finished name stops the sweep before it starts
        finished_record(root, task)
    progress = Progress(len(tasks), log)
    if serial:
        records = _run_serial(tasks, root, progress)
    else:
        records = _run_dask(tasks, root, progress, scheduler, workers)
    write_table(root, tasks, records)
    with suppress(OSError):  # the staging folder is empty once every task finished
        (root / STAGING).rmdir()
    return [records[t.name] for t in tasks]


def finished_records(tasks: list[Task], root: str | Path) -> list[dict]:
    """The records of the tasks finished in ``root`` ("not run" for the others), running nothing."""
    root = Path(root)
    ordered(list(tasks))  # the same checks as a sweep: unique names, known dependencies
    records = []
    for task in tasks:
        record = finished_record(root, task)
        records.append(record if record is not None else
                       {"name": task.name, "kind": task.kind, "status": "not run", "error": "not finished in " + str(root)})
    return records


def write_table(root: Path, tasks: list[Task], records: dict) -> None:
    """sweep.json (every record, in task order) and sweep.csv (the main columns), atomically."""
    rows = [records.get(t.name, {"name": t.name, "kind": t.kind, "status": "waiting"}) for t in tasks]
    write_json(root / "sweep.json", {"tasks": [t.to_dict() for t in tasks], "records": rows})
    write_history_csv(root / "sweep.csv", [{c: row.get(c) for c in TABLE_COLUMNS} for row in rows])


def _counts(records: dict, total: int, running: int) -> dict:
    done = sum(r["status"] == "done" for r in records.values())
    failed = len(records) - done
    return {"done": done, "failed": failed, "running": running, "waiting": total - len(records) - running}


def _run_serial(tasks: list[Task], root: Path, progress: Progress) -> dict:
    records = {}
    for task in tasks:
        record = run_task(task.to_dict(), str(root), *(records[d] for d in task.depends))
        records[task.name] = record
        write_table(root, tasks, records)
        progress.report(record, _counts(records, len(tasks), 0))
    return records


def _run_dask(tasks: list[Task], root: Path, progress: Progress, scheduler: str | None, workers: int | None) -> dict:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DaskUnavailable("sweeps on Dask need the 'sweep' extra: pip install 'deto-newton[sweep]' "
                           "(scripts/setup.sh installs it); or run serially (--serial)") from None
    if scheduler:
        cluster, client = None, Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                               dashboard_address=":0")  # any free port: never clashes with another cluster
        client = Client(cluster)
    try:
        futures, names, token = {}, {}, uuid.uuid4().hex[:8]  # keys unique on a shared scheduler
        for task in tasks:
            upstream = [futures[d] for d in task.depends]
            future = client.submit(run_task, task.to_dict(), str(root), *upstream, key=f"deto-{task.name}-{token}",
                                   pure=False)
            futures[task.name], names[future.key] = future, task.name
        records = {}
        for future in as_completed(list(futures.values())):
            record = future.result()
            records[names[future.key]] = record
            write_table(root, tasks, records)
            running = min(sum(len(keys) for keys in client.processing().values()),  # assigned ...
                          sum(client.nthreads().values()))  # ... of which at most one per thread runs
            progress.report(record, _counts(records, len(tasks), running))
        return records
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
