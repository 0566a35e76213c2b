"""The `stsopt` command: the parser, the dispatch and the exit codes.

Every command lives in its own module of `stsopt.cli` and registers its sub-parser with an
`add_<command>_parser(subparsers)` function that sets `func` to the command's `cmd_<command>(args)`.

Exit codes: 0 success; 1 a manifold failed verification, or `simulate` had numerically unstable
rollouts; 2 bad input (the message names the
field, the value and what was expected); 3 the problem is infeasible or the solver did not
converge (the worst constraints are listed, no artifact is written unless `--save-infeasible`
is given); 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import sys

from stsopt.cli.bench import add_bench_parser
from stsopt.cli.compare import add_compare_parser, add_run_parser
from stsopt.cli.export import add_export_parser
from stsopt.cli.simulate import add_simulate_parser
from stsopt.cli.solve import add_solve_parser
from stsopt.cli.sweep import add_sweep_parser
from stsopt.cli.verify import add_verify_parser
from stsopt.cli.view import add_view_parser
from stsopt.errors import InfeasibleError, SolverError, StsoptError, close_matches
from stsopt.processes import terminate_on_signals
from stsopt.version import __version__

#: The commands in the order `stsopt --help` lists them.
COMMANDS = [add_solve_parser, add_verify_parser, add_compare_parser, add_bench_parser, add_export_parser,
            add_simulate_parser, add_view_parser, add_sweep_parser, add_run_parser]
EXIT_INTERRUPTED = 130
EXIT_BAD_INPUT = 2


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, `stsopt: error: ...` (exit 2), like every
    other bad input; `--help` shows the usage."""

    def error(self, message: str):
        command = self.prog.removeprefix("stsopt").strip()  # a sub-command's prog is "stsopt solve"
        print(f"stsopt: error: {command + ': ' if command else ''}{message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def _refuse_unknown(parser: argparse.ArgumentParser, args, extras: list[str]) -> None:
    """Unrecognised arguments, refused by the command's own parser (its --help is the one to read),
    with the command's closest options for a misspelt one."""
    sub = parser._subparsers._group_actions[0].choices.get(getattr(args, "command", None) or "")
    target = sub or parser
    options = [o for a in target._actions for o in a.option_strings if o.startswith("--")]
    hints = [close_matches(e, options) for e in extras if e.startswith("-")]
    hint = next((h for h in hints if h != "no close match"), "")
    target.error(f"unrecognized arguments: {' '.join(extras)}" + (f" ({hint})" if hint else ""))


def build_parser() -> argparse.ArgumentParser:
    """The `stsopt` parser with every command of `COMMANDS`."""
    parser = OneLineParser(
        prog="stsopt",
        description="Formulate, solve and verify joint-space reference manifolds q(s) for "
                    "humanoids that assist people (sit-to-stand).",
        epilog="Exit codes: 0 ok, 1 verification failed or unstable simulation, 2 bad input, 3 infeasible "
               "or not converged.")
    parser.add_argument("--version", action="version", version=f"stsopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in COMMANDS:
        add(sub)
    return parser


def _command_line(argv: list[str] | None) -> str:
    return "stsopt " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))


def _one_line(exc: BaseException) -> str:
    """The message of `exc` on one line (a TOML parser's or CasADi's message may span several)."""
    return " ".join(str(exc).split())


class _QuietWhenClosed:
    """A standard stream that goes quiet when its reader has left (`stsopt solve ... | head`): the
    command still finishes, writes its files and returns its own exit code, without "Broken pipe".

    The first `BrokenPipeError` points the file descriptor at /dev/null (`os.dup2`, as the Python
    documentation recommends for SIGPIPE) so that later writes and the flush at exit are discarded.
    """

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._silence()
            return len(text)

    def flush(self):
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._silence()

    def _silence(self) -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, self._stream.fileno())
        finally:
            os.close(devnull)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def _quiet_broken_pipes():
    """`_QuietWhenClosed` around the process's own stdout and stderr (not around a test's capture)."""
    saved = sys.stdout, sys.stderr
    if sys.stdout is sys.__stdout__ and sys.stdout is not None:
        sys.stdout = _QuietWhenClosed(sys.stdout)
    if sys.stderr is sys.__stderr__ and sys.stderr is not None:
        sys.stderr = _QuietWhenClosed(sys.stderr)
    try:
        yield
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        sys.stdout, sys.stderr = saved


def main(argv: list[str] | None = None) -> int:
    """Run `stsopt` with `argv` (default: the process's arguments) and return the exit code.

    A closed stdout or stderr (`stsopt solve ... | head`) does not change the exit code.
    """
    with _quiet_broken_pipes():
        return _main(argv)


def _main(argv: list[str] | None = None) -> int:
    """Run `stsopt` with `argv` (default: the process's arguments) and return the exit code.

    Errors of the toolkit (`StsoptError` and its subclasses), usage errors and file-system errors
    (`OSError`: permission denied, disk full) are printed as one line on stderr, without a
    traceback, and give their exit code (2 for bad input). `--help` and `--version` return 0.
    """
    parser = build_parser()
    if "_ARGCOMPLETE" in os.environ:  # the shell asks for completions (argcomplete; docs/cli.md): print, exit
        import argcomplete

        argcomplete.autocomplete(parser)
    try:
        args, extras = parser.parse_known_args(argv)
        if extras:
            _refuse_unknown(parser, args, extras)
    except SystemExit as exc:  # --help, --version (0) or a usage error (2, already printed)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    args.command_line = _command_line(argv)
    if not getattr(args, "command", None):
        commands = ", ".join(parser._subparsers._group_actions[0].choices)
        print(f"stsopt: error: no command given; expected one of {commands} (see stsopt --help)", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        terminate_on_signals()  # SIGTERM/SIGHUP clean up like Ctrl-C (compiler killed, staging removed)
        return args.func(args)
    except InfeasibleError as exc:
        print(f"stsopt: infeasible: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except SolverError as exc:
        print(f"stsopt: not converged: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except StsoptError as exc:
        print(f"stsopt: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"stsopt: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print("stsopt: error: out of memory (lower the sample counts or basis.n)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("stsopt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
