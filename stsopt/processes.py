"""Child processes that end with their parent, and termination signals as exceptions.

- `terminate_on_signals()` (the CLI calls it): SIGTERM and SIGHUP raise
  `Terminated`, a `KeyboardInterrupt`, so every `finally`/`except BaseException`
  cleanup runs as for Ctrl-C (the compiler's process group is killed, staging
  folders are removed).
- `supervised(cmd)`: the command line that runs `cmd` under a small supervisor
  process. The supervisor leads a new process group (the compiler, cc1 and as
  are in it) and kills that whole group when its parent dies, kill -9 included
  (Linux: `PR_SET_PDEATHSIG`; elsewhere it polls its parent every 0.5 s).
- `die_with_parent()`: for worker processes (the simulate pool): killed
  when the process that started them dies.
- `workers_starting()` and `become_worker()`: worker processes are forked with
  Ctrl-C, SIGTERM and SIGHUP held off until they have set their own handlers
  (a Ctrl-C reaches the whole process group; a worker hit before it ignored
  it printed a KeyboardInterrupt traceback and died).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading

#: prctl(2) option: the signal this process gets when its parent thread dies (Linux).
PR_SET_PDEATHSIG = 1


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived (handled like Ctrl-C: cleanup runs, exit code 130)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_terminated(signum, frame):
    raise Terminated(signum)


def terminate_on_signals() -> None:
    """Make SIGTERM and SIGHUP raise `Terminated` in the main thread (a no-op in other threads)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None and signal.getsignal(sig) in (signal.SIG_DFL, None):
            signal.signal(sig, _raise_terminated)


def _libc():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    except OSError:  # pragma: no cover - no C library to load
        return None


_LIBC = _libc() if sys.platform.startswith("linux") else None


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send `sig` to this process when its parent dies (Linux); False elsewhere."""
    if _LIBC is None:
        return False
    return _LIBC.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0


def die_with_parent(parent: int) -> None:
    """For a worker process started by the process `parent` (its pid): SIGKILL when that process
    dies; exit now if it already has."""
    set_parent_death_signal(signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(1)


#: The signals a worker process leaves to its parent: Ctrl-C (sent to the whole process group), SIGTERM, SIGHUP.
WORKER_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)


@contextlib.contextmanager
def workers_starting():
    """Hold off `WORKER_SIGNALS` in this thread while it starts worker processes (and threads) in the block.

    A forked worker inherits this process's handlers, so until its `become_worker` ran, a Ctrl-C would
    raise KeyboardInterrupt in it; it inherits the held signals too, and `become_worker` lets them in once
    its own handlers are set. Here, a signal that arrived meanwhile is delivered when the block ends.
    """
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, WORKER_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def become_worker(parent: int) -> None:
    """First thing in a worker process started in `workers_starting` by the process `parent` (its pid):
    die with it, leave Ctrl-C to it (ignored), end quietly on SIGTERM/SIGHUP, then take signals again."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in WORKER_SIGNALS[1:]:
        signal.signal(sig, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, WORKER_SIGNALS)


#: The supervisor (run with `python -I -S -c`): argv = parent pid, then the command.
SUPERVISOR = r"""
import os, signal, subprocess, sys
parent = int(sys.argv[1])
def stop(*_):
    os.killpg(0, signal.SIGKILL)
for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
    signal.signal(s, stop)
if sys.platform.startswith("linux"):
    try:
        import ctypes
        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        pass
if os.getppid() != parent:
    stop()
try:
    child = subprocess.Popen(sys.argv[2:])
except OSError as exc:
    print(f"cannot run {sys.argv[2]}: {exc.strerror or exc}", file=sys.stderr)
    sys.exit(127)
while True:
    try:
        code = child.wait(timeout=0.5)
        break
    except subprocess.TimeoutExpired:
        if os.getppid() != parent:
            stop()
sys.exit(code if code >= 0 else 128 - code)
"""


def supervised(cmd: list[str]) -> list[str]:
    """`cmd` run by the supervisor: start it with `start_new_session=True`; killing the group (or the
    death of this process) ends the command and all its children."""
    return [sys.executable, "-I", "-S", "-c", SUPERVISOR, str(os.getpid()), *cmd]
