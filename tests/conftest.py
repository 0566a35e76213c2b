"""Shared fixtures: the default Talos problem, its model pieces and solved manifolds.

Solved manifolds are session-scoped: each variant is solved once per test run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import stsopt
from stsopt.model.coordination import build_coordination
from stsopt.model.kinematics import SymbolicKinematics
from stsopt.model.robot import load_robot

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PROBLEM = ROOT / "problems" / "talos_sts.toml"


@pytest.fixture(scope="session", autouse=True)
def session_compile_cache(tmp_path_factory):
    """Compiled NLP libraries go to per-run folders, not the user's cache; no background
    compiles (they would compete for the CI machine's two cores) unless a test asks."""
    import os

    path = tmp_path_factory.mktemp("stsopt-cache")
    saved = {k: os.environ.get(k) for k in ("STSOPT_CACHE", "STSOPT_BACKGROUND_COMPILE")}
    os.environ["STSOPT_CACHE"] = str(path)
    os.environ["STSOPT_BACKGROUND_COMPILE"] = "0"
    yield path
    for key, old in saved.items():
        if old is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = old


@pytest.fixture(autouse=True)
def isolated_compile_cache(tmp_path_factory, monkeypatch):
    """Each test starts with an empty compile cache of its own, so whether a `solver.compile = "auto"`
    solve runs compiled never depends on which tests ran before (it does not: nothing is cached).
    Tests that share compiled libraries ask for `compile_cache`."""
    monkeypatch.setenv("STSOPT_CACHE", str(tmp_path_factory.mktemp("cache-")))


@pytest.fixture
def compile_cache(session_compile_cache, monkeypatch):
    """The run's shared compile cache (libraries compiled once per run), for the tests that compile."""
    monkeypatch.setenv("STSOPT_CACHE", str(session_compile_cache))
    return session_compile_cache


@pytest.fixture(scope="session")
def problem():
    """The paper's problem: the bundled Talos settings with the paper's robust variant (the
    file's default variant is `conditional`; tests choose their variant explicitly)."""
    return stsopt.load_problem(DEFAULT_PROBLEM).with_overrides({"variant": "robust"})


@pytest.fixture(scope="session")
def robot(problem):
    return load_robot(problem.robot)


@pytest.fixture(scope="session")
def coordination(robot, problem):
    return build_coordination(robot, problem.joints)


@pytest.fixture(scope="session")
def kinematics(robot, coordination, problem):
    frames = list(problem.robot.hands) + list(problem.robot.soles)
    return SymbolicKinematics(robot, coordination.joints, frames)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def _solve(problem, variant):
    # uncompiled, whatever the cache holds when the session fixture first runs: the same numbers
    # in every test order
    nlp = stsopt.build(problem.with_variant(variant).with_overrides({"solver.compile": False}))
    solution = stsopt.solve(nlp)
    return nlp, solution, stsopt.Manifold.from_solution(nlp, solution)


@pytest.fixture(scope="session")
def robust_solved(problem):
    return _solve(problem, "robust")


@pytest.fixture(scope="session")
def functional_solved(problem):
    return _solve(problem, "functional")


@pytest.fixture(scope="session")
def conditional(problem):
    """The solved conditional manifold of the paper's problem (the default variant)."""
    return _solve(problem, "conditional")[2]


@pytest.fixture(scope="session")
def robust(robust_solved):
    """The solved robust manifold of the paper's problem."""
    return robust_solved[2]


@pytest.fixture(scope="session")
def functional(functional_solved):
    """The solved functional manifold of the paper's problem."""
    return functional_solved[2]


#: A small functional problem (solves in well under a second), for tests that need any valid artifact.
SMALL_FUNCTIONAL = {"basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
                    "sampling.force_samples": 5, "solver.compile": False, "variant": "functional"}


@pytest.fixture(scope="session")
def small_artifact(tmp_path_factory):
    """The artifact of the small functional problem (tests copy it before changing it)."""
    nlp = stsopt.build(stsopt.load_problem(DEFAULT_PROBLEM).with_overrides(SMALL_FUNCTIONAL))
    path = tmp_path_factory.mktemp("artifact") / "small_functional.json"
    stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp)).save(path)
    return path


def run_simulate_cli(argv):
    """`stsopt simulate ...` in-process through its own parser (argv starts with "simulate"); its exit code."""
    import argparse

    from stsopt.cli.simulate import add_simulate_parser

    parser = argparse.ArgumentParser(prog="stsopt")
    add_simulate_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    args.command_line = "stsopt " + " ".join(argv)
    return args.func(args)


def ctrl_c_when_a_worker_starts(monkeypatch, flag: Path) -> None:
    """The first worker process that starts (forked after this) sends itself SIGINT right after
    `die_with_parent`, before its handlers are set: a Ctrl-C to the process group at that instant.
    `flag` is created then (once only: a pool replaces a worker that died)."""
    import os
    import signal

    import stsopt.processes as processes

    die_with_parent = processes.die_with_parent

    def die_with_parent_then_ctrl_c(parent):
        die_with_parent(parent)
        if not flag.exists():
            flag.write_text("")
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(processes, "die_with_parent", die_with_parent_then_ctrl_c)


def drawn_figure(draw, dpi: float = 100):
    """The Matplotlib figure that `draw()` saves (and closes), drawn again on an Agg canvas at `dpi`:
    (figure, renderer), for checks of where its labels and legends ended up."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    captured = {}
    original = Figure.savefig

    def keep(fig, *args, **kwargs):
        captured["fig"] = fig
        return original(fig, *args, **kwargs)

    Figure.savefig = keep
    try:
        draw()
    finally:
        Figure.savefig = original
    fig = captured["fig"]
    canvas = FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    canvas.draw()
    return fig, canvas.get_renderer()


def shipped_entries(nlp) -> list:
    """The shipped store's entries of `nlp`'s structure (`stsopt.solver.memory.SHIPPED`); skips the test
    when this CasADi serializes the NLP differently from the one that made the store (no entry matches)."""
    from stsopt.solver import memory

    found = [e for e in memory.entries(nlp) if memory.SHIPPED in e.source.parents]
    if not found:
        pytest.skip(f"no shipped entry for this CasADi's serialization ({memory.SHIPPED})")
    return found


def shipped_entry_at_own_values(nlp):
    """The shipped entry at exactly `nlp`'s values (the store also holds `ship_memory.GRID`'s)."""
    from stsopt.solver import memory

    (own,) = [e for e in shipped_entries(nlp) if np.array_equal(e.values, memory.value_vector(nlp))]
    return own
