"""The robustness grid: every (M, h) cell for every manifold, over worker processes, with a progress line."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.processes import become_worker, workers_starting
from stsopt.sim.controllers import DEFAULT_CONTROLLER, controller_factory
from stsopt.sim.human import SimulationError
from stsopt.sim.reference import exported_posture, kind_of, reference_of
from stsopt.sim.rollout import RolloutResult, rollout
from stsopt.sim.settings import SimSettings


@dataclass
class GridResult:
    """Results of a grid over (M, h) for several manifolds.

    Attributes:
        labels: manifold labels, in order.
        peaks: grid values of M [N].
        rise_times: grid values of h [s].
        results: label -> list of `RolloutResult` (M-major: index i_M * len(h) + i_h).
        wall_time: total wall time [s].
        jobs: worker processes used.
    """

    labels: list[str]
    peaks: np.ndarray
    rise_times: np.ndarray
    results: dict[str, list[RolloutResult]]
    wall_time: float
    jobs: int

    def success_matrix(self, label: str) -> np.ndarray:
        """Success (len(h) x len(M), rows = h) of one manifold."""
        out = np.zeros((len(self.rise_times), len(self.peaks)), dtype=bool)
        for r in self.results[label]:
            i = int(np.argmin(np.abs(self.peaks - r.peak)))
            j = int(np.argmin(np.abs(self.rise_times - r.rise_time)))
            out[j, i] = r.success
        return out

    def counts(self) -> dict[str, int]:
        """Number of successful cells per manifold."""
        return {label: int(sum(r.success for r in self.results[label])) for label in self.labels}

    def unstable_counts(self) -> dict[str, int]:
        """Number of cells per manifold whose simulation was numerically unstable (`RolloutResult.unstable`)."""
        return {label: int(sum(r.unstable for r in self.results[label])) for label in self.labels}

    def upright_counts(self) -> dict[str, int]:
        """Number of cells per manifold where the robot did not fall (checks 1-3 held) in a stable simulation."""
        return {label: int(sum(not (r.fell or r.unstable) for r in self.results[label])) for label in self.labels}


# the references of this process (set once per worker by _worker_init)
_WORKER: dict = {}


def _worker_init(references: list[tuple[str, str, dict, str | None]], settings: SimSettings | list[SimSettings],
                 controller=DEFAULT_CONTROLLER, hook=None) -> None:
    refs = []
    for label, kind, payload, export in references:
        manifold = reference_of(kind, payload)
        refs.append((label, manifold, exported_posture(export, manifold) if export else None))
    _WORKER["refs"] = refs
    _WORKER["settings"] = settings if isinstance(settings, list) else [settings]
    _WORKER["controller"] = controller
    _WORKER["hook"] = hook


def _pool_worker_init(parent: int, *initargs) -> None:
    """Initializer of a local pool worker: it dies with its parent `parent` (the pid; kill -9
    included, no orphans writing into a closed pipe), leaves Ctrl-C to the parent (which stops the
    pool) and ends quietly on SIGTERM/SIGHUP (`stsopt.processes.become_worker`); then `_worker_init(*initargs)`."""
    become_worker(parent)
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread per worker (here only: not the caller's process)
    _worker_init(*initargs)


def _run_task(task: tuple) -> tuple[int, RolloutResult]:
    """(index, manifold index, M, h[, settings index]) -> (index, result)."""
    index, ref_index, peak, rise = task[:4]
    settings = _WORKER["settings"][task[4] if len(task) > 4 else 0]
    label, manifold, posture = _WORKER["refs"][ref_index]
    result = rollout(manifold, peak, rise, settings, posture=posture, record=False, label=label,
                     controller=_WORKER["controller"], hook=_WORKER["hook"])
    return index, result


class _Progress:
    """A progress line on a stream: redrawn in place on a terminal, every few seconds elsewhere."""

    def __init__(self, total: int, stream=None, every: float = 0.5):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.every = every
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += not ok
        now = time.perf_counter()
        if self.done < self.total and now - self.last < (self.every if self.tty else 10 * self.every):
            return
        self.last = now
        elapsed = now - self.t0
        left = elapsed / self.done * (self.total - self.done)
        width = 30
        bar = "#" * int(width * self.done / self.total)
        line = (f"[simulate] [{bar:<{width}}] {self.done}/{self.total} rollouts, {self.failed} failed, "
                f"{elapsed:.1f} s elapsed, ~{left:.0f} s left")
        end = "\r" if self.tty and self.done < self.total else "\n"
        print(line, end=end, file=self.stream, flush=True)


def run_grid(manifolds: Sequence[Manifold], peaks: Sequence[float], rise_times: Sequence[float],
             settings: SimSettings | None = None, jobs: int = 1, labels: Sequence[str] | None = None,
             progress: bool = True, stream=None, exports: Sequence[str | None] | None = None,
             controller=DEFAULT_CONTROLLER, hook=None, scheduler=None) -> GridResult:
    """Run every (M, h) cell for every manifold, over `jobs` processes.

    Results do not depend on `jobs` (every rollout starts from a fresh state).

    Args:
        manifolds: manifolds (and `frozen_default` references).
        peaks: grid values of M [N].
        rise_times: grid values of h [s].
        settings: simulation settings.
        jobs: worker processes (1: run in this process).
        labels: names of the manifolds (default: their variants).
        progress: print a progress line on `stream`.
        stream: where the progress line goes (default stderr).
        exports: per manifold, an export folder (`stsopt export`) whose compiled
            `active_of_s` the controller calls instead of `Manifold.active`, or None.
        controller: a name in `stsopt.sim.controllers.CONTROLLERS` or a factory
            `(manifold, posture, settings) -> Controller` (one controller per rollout).
        hook: per-step hook of every rollout (see `rollout`); with `jobs` > 1 it runs in the workers.
        scheduler: a Dask distributed scheduler address (or `distributed.Client`): run the rollouts
            on that cluster instead of `jobs` local processes (same results).
    """
    settings = settings or SimSettings()
    controller_factory(controller)  # refuse an unknown name before any work
    if not isinstance(jobs, int) or jobs < 1:
        raise SimulationError(f"jobs = {jobs!r}: expected an integer >= 1")
    labels = list(labels) if labels is not None else [m.variant for m in manifolds]
    if len(set(labels)) != len(labels):
        raise SimulationError(f"manifold labels {labels} are not unique")
    peaks = np.asarray(peaks, dtype=float)
    rise_times = np.asarray(rise_times, dtype=float)
    tasks = []
    for r, _ in enumerate(manifolds):
        for peak in peaks:
            for rise in rise_times:
                tasks.append((len(tasks), r, float(peak), float(rise)))
    references = references_of(manifolds, labels, exports)
    out, wall = run_tasks(tasks, references, settings, jobs, controller, hook, progress, stream, scheduler)
    results = {label: [] for label in labels}
    for task, result in zip(tasks, out):
        results[labels[task[1]]].append(result)
    return GridResult(labels=labels, peaks=peaks, rise_times=rise_times, results=results,
                      wall_time=wall, jobs=max(1, min(jobs, len(tasks))))


def references_of(manifolds: Sequence[Manifold], labels: Sequence[str],
                  exports: Sequence[str | None] | None) -> list[tuple[str, str, dict, str | None]]:
    """What a worker needs to rebuild each manifold: (label, kind, payload, export folder)."""
    exports = list(exports) if exports is not None else [None] * len(manifolds)
    if len(exports) != len(manifolds):
        raise SimulationError(f"exports: {len(exports)} entries for {len(manifolds)} manifolds")
    return [(label, kind_of(m), m.payload, None if e is None else str(e))
            for label, m, e in zip(labels, manifolds, exports)]


#: how long to try to reach a Dask scheduler [s]
SCHEDULER_TIMEOUT = 30.0


def _dask_task(task: tuple, key: str, init: tuple) -> tuple[int, RolloutResult]:
    """A task on a Dask worker: set the worker up for this run (once per worker and run), then roll out."""
    if _WORKER.get("key") != key:
        _worker_init(*init)
        _WORKER["key"] = key
    return _run_task(task)


def _run_dask(order: list[tuple], init: tuple, scheduler, out: list, bar) -> None:
    """The tasks on a Dask distributed cluster: `scheduler` is an address or a `distributed.Client`."""
    import uuid

    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SimulationError("--scheduler needs the Dask distributed package: pip install 'stsopt[dask]'") from None
    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, timeout=SCHEDULER_TIMEOUT) if own else scheduler
    except (OSError, TimeoutError, ValueError) as exc:
        raise SimulationError(f"scheduler {scheduler!r}: cannot connect ({exc})") from None
    try:
        key = uuid.uuid4().hex
        [shared] = client.scatter([init], broadcast=True)
        futures = [client.submit(_dask_task, task, key, shared, key=f"stsopt-rollout-{key}-{task[0]}", pure=False)
                   for task in order]
        for future in as_completed(futures):
            index, result = future.result()
            out[index] = result
            if bar:
                bar.update(result.success)
    finally:
        if own:
            client.close()


def run_tasks(tasks: list[tuple], references: list, settings: SimSettings | list[SimSettings], jobs: int,
              controller=DEFAULT_CONTROLLER, hook=None, progress: bool = True, stream=None,
              scheduler=None) -> tuple[list[RolloutResult], float]:
    """Run rollout tasks `(index, manifold index, M, h[, settings index])` over `jobs` processes.

    With `scheduler` (a Dask distributed scheduler address such as `tcp://host:8786`, or a
    `distributed.Client`) the tasks run on that cluster instead and `jobs` is ignored.
    Returns the results in task order (independent of `jobs` and of the cluster) and the wall time [s].
    """
    import multiprocessing

    bar = _Progress(len(tasks), stream) if progress else None
    out: list[RolloutResult | None] = [None] * len(tasks)
    t0 = time.perf_counter()
    # longest rollouts first: better load balance, same results
    order = sorted(tasks, key=lambda task: -task[3])
    jobs = max(1, min(jobs, len(tasks)))  # no idle workers: one rollout runs in this process
    if scheduler is not None:
        _run_dask(order, (references, settings, controller, hook), scheduler, out, bar)
    elif jobs == 1:
        _worker_init(references, settings, controller, hook)
        for task in order:
            index, result = _run_task(task)
            out[index] = result
            if bar:
                bar.update(result.success)
    else:
        # fork (Linux): workers inherit the loaded modules and need no __main__ guard
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        initargs = (os.getpid(), references, settings, controller, hook)
        with contextlib.ExitStack() as stack:
            with workers_starting():  # a Ctrl-C meanwhile is raised here, and the pool terminated
                pool = stack.enter_context(ctx.Pool(processes=jobs, initializer=_pool_worker_init, initargs=initargs))
            for index, result in pool.imap_unordered(_run_task, order, chunksize=1):
                out[index] = result
                if bar:
                    bar.update(result.success)
    return out, time.perf_counter() - t0
