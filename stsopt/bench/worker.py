"""The bench's worker process: every run solves in a forked child that is stopped at the time limit.

Some solvers do not stop by themselves (CasADi's SQP methods take no time limit; a C solver cannot
be interrupted from Python), so `stsopt bench` runs each (problem, solver, settings, repeat) in a
worker process, as qpbenchmark does. The worker tells the parent when a solve starts and when it has
returned (`CHECKS`: checking its result and finding a warm start are not charged); a solve still
running `GRACE` seconds past the time limit is stopped (the worker is killed, by its pid) and the
run is charged the time limit with status `TIMED_OUT`. The next run starts a fresh worker.

The worker is forked (the parent's imports and patched functions carry over, nothing is pickled
but rows) and keeps its `BenchContext` (built NLPs, compiled solvers) from run to run.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Callable

from stsopt.processes import become_worker, workers_starting

#: Seconds past the time limit before a solve is stopped (solvers with a limit of their own stop first).
GRACE = 1.0
#: The phase between a run's cold and warm solves (checking the cold result, solving the neighbour
#: problem for the warm start): no solve of the benched solver runs, so no deadline.
CHECKS = "checks"
#: Status of a solve the worker process was stopped in.
TIMED_OUT = "time limit exceeded (worker stopped)"


def _serve(conn, parent: int, make_context: Callable, run: Callable) -> None:
    """The worker's loop: receive (problem, solver, settings, repeat), send ("solving", phase, row) and ("row", row)."""
    become_worker(parent)  # Ctrl-C, SIGTERM and SIGHUP are the parent's to handle
    ctx = make_context()
    while True:
        task = conn.recv()
        if task is None:
            return

        def solving(phase: str, row: dict) -> None:
            conn.send(("solving", phase, dict(row)))

        try:
            row = run(ctx, *task, on_solve=solving)
        except Exception as exc:  # noqa: BLE001 - reported as the run's result
            problem, solver, settings, repeat = task
            row = {"problem": problem, "solver": solver, "settings": settings, "repeat": repeat,
                   "status": "error", "solver_success": False, "reason": f"{type(exc).__name__}: {exc}"[:300]}
        conn.send(("row", row))


def timed_out_row(task: tuple, phase: str, partial: dict, time_limit: float) -> dict:
    """The row of a run whose `phase` ("cold" or "warm") solve was stopped: charged the time limit.

    Args:
        task: (problem, solver, settings, repeat).
        phase: which solve was stopped.
        partial: the row as it stood when that solve started (the cold result for a warm phase).
        time_limit: the limit [s] the solve is charged.
    """
    problem, solver, settings, repeat = task
    row = {"problem": problem, "solver": solver, "settings": settings, "repeat": repeat, **partial}
    if phase == "warm":
        row.update(warm_time=time_limit, warm_iterations=-1,
                   reason=f"warm solve stopped at the time limit of {time_limit:g} s")
        return row
    row.update(status=TIMED_OUT, solver_success=False, iterations=-1, solve_time=time_limit, function_time=0.0,
               solver_time=time_limit, objective=float("inf"), violation=float("inf"),
               reason=f"stopped at the time limit of {time_limit:g} s")
    return row


class RunWorker:
    """A worker process that runs bench runs one by one and is replaced when a solve overruns.

    Args:
        make_context: builds the worker's `BenchContext` (called in the child).
        run: `run(ctx, problem, solver, settings, repeat, on_solve=...) -> row` (called in the child).
        time_limit: seconds per solve.
    """

    def __init__(self, make_context: Callable, run: Callable, time_limit: float):
        self.make_context = make_context
        self.run = run
        self.time_limit = time_limit
        self.process = None
        self.conn = None
        self.restarts = 0

    def _start(self) -> None:
        ctx = multiprocessing.get_context("fork")
        parent, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, os.getpid(), self.make_context, self.run), daemon=True)
        with workers_starting():
            self.process.start()
        child.close()
        self.conn = parent

    def _stop(self) -> None:
        """End the worker by its pid (it may be inside a C solver that ignores everything but SIGKILL)."""
        if self.process is None:
            return
        if self.process.is_alive():
            os.kill(self.process.pid, signal.SIGKILL)
        self.process.join()
        self.conn.close()
        self.process = self.conn = None

    def close(self) -> None:
        """Ask the worker to finish, then make sure it has."""
        if self.process is not None and self.process.is_alive():
            try:
                self.conn.send(None)
                self.process.join(timeout=5.0)
            except (BrokenPipeError, OSError):
                pass
        self._stop()

    def do(self, task: tuple) -> dict:
        """Run one task and return its row; a solve past the limit is stopped and charged the limit."""
        if self.process is None:
            self._start()
        self.conn.send(task)
        deadline = None
        phase, partial = "", {}
        while True:
            wait = None if deadline is None else max(deadline - time.perf_counter(), 0.0)
            if self.conn.poll(wait):
                try:
                    message = self.conn.recv()
                except EOFError:
                    message = ("died", "", {})
                if message[0] == "solving":
                    _, phase, partial = message
                    deadline = None if phase == CHECKS else time.perf_counter() + self.time_limit + GRACE
                    continue
                if message[0] == "row":
                    return message[1]
                code = self.process.exitcode if self.process is not None else None
                self._stop()
                problem, solver, settings, repeat = task
                return {"problem": problem, "solver": solver, "settings": settings, "repeat": repeat, **partial,
                        "status": "error", "solver_success": False,
                        "reason": f"the worker process died during the {phase or 'set-up'} (exit code {code})"}
            self._stop()  # past the deadline
            self.restarts += 1
            return timed_out_row(task, phase, partial, self.time_limit)
