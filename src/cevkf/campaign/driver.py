"""Run a campaign's unfinished runs on dask.distributed and store each as it finishes.

The client plans every run (:func:`cevkf.campaign.plan.plan_run`), skips those
whose file is already in the campaign directory, submits the others to the
cluster (a :class:`distributed.LocalCluster` of worker processes, or the
scheduler at an address), and collects them with
:func:`distributed.as_completed`, writing each run's file the moment its
result arrives (:meth:`cevkf.campaign.store.Campaign.write_run`). So a client
killed at any moment loses no finished run, and started again redoes none.
"""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from cevkf.campaign.plan import plan_run
from cevkf.campaign.shot_run import execute_run
from cevkf.campaign.store import Campaign
from cevkf.progress import NULL_TASK, Task


@dataclass
class CampaignOutcome:
    """What one session of a campaign did.

    Attributes
    ----------
    runs : int
        Runs of the campaign.
    already_finished : int
        Runs found finished when the session started (not run again).
    executed : int
        Runs this session ran and stored.
    failed : list of (int, str)
        Runs whose task raised (a bug): index and message; not stored, so a
        restart runs them again.
    wall_s : float
        Wall time from the first submission to the last result (s).
    startup_s : float
        Time to start the cluster or connect to the scheduler (s).
    workers : int
        Workers of the cluster when the runs were submitted.
    """

    runs: int
    already_finished: int
    executed: int = 0
    failed: list[tuple[int, str]] = field(default_factory=list)
    wall_s: float = 0.0
    startup_s: float = 0.0
    workers: int = 0


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2) -> Iterator[Any]:
    """A dask client: of a new LocalCluster (``workers`` processes, one thread each, no
    dashboard), or of the existing scheduler at ``scheduler`` (``tcp://host:8786``).

    The LocalCluster and its worker processes are closed when the block ends, on an
    exception too.
    """
    import distributed

    dist: Any = distributed  # untyped API
    Client, LocalCluster = dist.Client, dist.LocalCluster

    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            worker_dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_campaign(
    campaign: Campaign,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    progress: Task | None = None,
) -> CampaignOutcome:
    """Run every unfinished run of ``campaign`` (see the module docstring).

    Parameters
    ----------
    campaign : Campaign
        The open campaign directory (:func:`cevkf.campaign.store.open_campaign`).
    scheduler : str, optional
        Address of an existing dask scheduler; default: a LocalCluster.
    workers : int
        Worker processes of the LocalCluster (ignored with ``scheduler``).
    progress : Task, optional
        Advanced by one for every run stored (total: every run of the campaign).
    """
    import distributed

    as_completed: Any = distributed.as_completed  # untyped API

    task = NULL_TASK if progress is None else progress
    done = campaign.finished()
    specs = [plan_run(campaign.settings, i) for i in range(campaign.runs) if i not in done]
    outcome = CampaignOutcome(campaign.runs, len(done & set(range(campaign.runs))))
    task.update(total=campaign.runs, completed=outcome.already_finished)
    session = uuid.uuid4().hex[:12]
    campaign.log("session", session=session, runs=campaign.runs, finished=sorted(done),
                 pending=[s.index for s in specs], scheduler=scheduler or "local",
                 workers=workers)  # fmt: skip
    if not specs:
        return outcome
    t0 = time.perf_counter()
    with dask_client(scheduler, workers) as client:
        outcome.startup_s = time.perf_counter() - t0
        outcome.workers = len(client.scheduler_info().get("workers", {}))
        t1 = time.perf_counter()
        futures = []
        for spec in specs:
            key = f"cevkf-run-{session}-{spec.index:06d}"
            futures.append(client.submit(execute_run, spec, key=key, pure=False))
            campaign.log("submit", session=session, run=spec.index, seed=spec.seed)
        for fut in as_completed(futures):
            index = int(str(fut.key).rsplit("-", 1)[1])
            if fut.status != "finished":
                try:
                    exc = fut.exception()
                    msg = f"{type(exc).__name__}: {exc}"
                except Exception as cancelled:  # a cancelled future has no exception
                    msg = f"{fut.status}: {type(cancelled).__name__}"
                outcome.failed.append((index, msg))
                campaign.log("failed", session=session, run=index, error=msg)
            else:
                record = fut.result()
                campaign.write_run(record)
                outcome.executed += 1
                campaign.log("finished", session=session, run=index,
                             worker_pid=record["worker"]["pid"])  # fmt: skip
                task.update(advance=1, description=f"montecarlo: run {index} done")
            fut.release()
        outcome.wall_s = time.perf_counter() - t1
    return outcome


__all__ = ["CampaignOutcome", "dask_client", "run_campaign"]
