"""Property-based fuzzing of the bad-input promise (issue 13): Hypothesis mutates a valid problem
file, a valid artifact and valid command lines.

Every run must exit 0, or exit 2 with one line `stsopt: error: ...` (exit 3 `infeasible` /
`not converged` and exit 1 for a failed dense check are also one line), never with a traceback
or CasADi chatter, never change its input file and never leave a partial output behind.

Bounded by `MAX_EXAMPLES` per test (300: about 21 s for the module on a quiet machine, about a
minute under load); the commands run in-process (`stsopt.cli.main`) on the small functional problem
(`SMALL`) without compiling. A time `BUDGET` (`$STSOPT_FUZZ_BUDGET` [s], off by default) can cut
each fuzz test to a third of it; examples past it are not run, and counted. It is off by default
because an example cut in the middle of a run makes Hypothesis's data generation inconsistent
(`FlakyStrategyDefinition`, seen on a loaded machine). `test_fuzz_ran_enough_examples` fails when a
fuzz test ran fewer than `MIN_EXAMPLES`, so a budget cannot turn the fuzzing into a pass that
checked nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import time
import tomllib
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

import stsopt  # noqa: E402
from stsopt.cli import main  # noqa: E402

from conftest import DEFAULT_PROBLEM, SMALL_FUNCTIONAL  # noqa: E402

SMALL = ["--no-compile", "--set", "basis.n=4", "--set", "sampling.manifold_samples=6",
         "--set", "sampling.constraint_samples=11", "--set", "sampling.force_samples=5",
         "--set", "solver.options.ipopt.max_iter=200"]
SMALL_OVERRIDES = SMALL_FUNCTIONAL
#: Seconds for the whole module (a third per fuzz test; off by default, see the module docstring).
BUDGET = float(os.environ.get("STSOPT_FUZZ_BUDGET", "inf"))
MAX_EXAMPLES = int(os.environ.get("STSOPT_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=MAX_EXAMPLES, deadline=None, database=None, derandomize=not os.environ.get("STSOPT_FUZZ_RANDOM"),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])
#: The fewest examples each fuzz test must run (measured here: 60-300 per test in the budget).
MIN_EXAMPLES = int(os.environ.get("STSOPT_FUZZ_MIN_EXAMPLES", "15"))
FUZZ_TESTS = ("problem_file", "artifact", "command_line")
RAN = {"examples": 0, "skipped": 0, "start": None}  # the clock starts at the first fuzz example
#: per fuzz test: examples run, examples skipped past its share of the budget, its clock
PER_TEST = {name: {"examples": 0, "skipped": 0, "start": None} for name in FUZZ_TESTS}
#: Set once an example failed: Hypothesis then replays and shrinks it, which must draw the same data,
#: so the budget no longer skips examples.
FAILING = {"any": False}


def over_budget(test: str) -> bool:
    """True when fuzz test `test`'s share of the module's time is spent (never while a failure is
    being shrunk); otherwise the example counts as run."""
    now = time.monotonic()
    mine = PER_TEST[test]
    if RAN["start"] is None:
        RAN["start"] = now
    if mine["start"] is None:
        mine["start"] = now
    if FAILING["any"] or now - mine["start"] <= BUDGET / len(FUZZ_TESTS):
        mine["examples"] += 1
        return False
    RAN["skipped"] += 1
    mine["skipped"] += 1
    return True


# Values that break things ------------------------------------------------------------------------
WEIRD = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0, -1, 0.0, 1e-300, 10**9, "", "nan", True]),
    st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(max_size=6), st.lists(st.integers(-3, 3), max_size=3), st.lists(st.text(max_size=3), max_size=2),
    st.dictionaries(st.text(min_size=1, max_size=4), st.integers(-2, 2), max_size=2),
)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(data: dict) -> str:
    lines = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{json.dumps(section)}]")
            lines += [f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def check_run(argv: list[str], capsys, inputs: list[Path], outputs: list[Path]) -> int:
    """Run stsopt in-process; check the exit code, the stderr lines, the inputs and the outputs."""
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs if p.is_file()}
    try:
        return _check_run(argv, capsys, before, outputs)
    except BaseException:
        FAILING["any"] = True
        raise


def _check_run(argv, capsys, before, outputs) -> int:
    code = main(argv)
    out, err = capsys.readouterr()
    RAN["examples"] += 1
    assert "Traceback" not in err and "WARNING" not in err, (argv, err)
    lines = [line for line in err.splitlines() if line.startswith("stsopt:")]
    expected = {0: None, 1: None, 2: "stsopt: error: ", 3: ("stsopt: infeasible: ", "stsopt: not converged: ")}
    assert code in expected, (argv, code, err)
    if code in (2, 3):
        assert len(lines) == 1 and lines[0].startswith(expected[code]), (argv, err)
        assert err.rstrip("\n").splitlines()[-1] == lines[0], (argv, err)
        for path in outputs:
            assert not path.exists(), (argv, path, "partial output of a refused command")
    else:
        assert lines == [], (argv, err)
    for path, digest in before.items():
        assert path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == digest, (argv, path, "input changed")
    return code


# A valid problem file, mutated -------------------------------------------------------------------
BASE_PROBLEM = tomllib.loads(DEFAULT_PROBLEM.read_text())
PROBLEM_KEYS = [(s, k) for s, t in BASE_PROBLEM.items() if isinstance(t, dict) for k in t] + \
               [(k, None) for k, v in BASE_PROBLEM.items() if not isinstance(v, dict)]

mutation = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(PROBLEM_KEYS), WEIRD),
    st.tuples(st.just("drop"), st.sampled_from(PROBLEM_KEYS), st.none()),
    st.tuples(st.just("drop_section"), st.sampled_from([s for s, _ in PROBLEM_KEYS]), st.none()),
    st.tuples(st.just("unknown"), st.sampled_from([s for s, _ in PROBLEM_KEYS]), st.text(min_size=1, max_size=5)),
    st.tuples(st.just("section_type"), st.sampled_from([s for s, _ in PROBLEM_KEYS]), WEIRD),
)


def mutate_problem(mutations, data: dict) -> dict:
    data = json.loads(json.dumps(data))
    for op, where, value in mutations:
        section, key = where if isinstance(where, tuple) else (where, None)
        if op == "set":
            if key is None:
                data[section] = value
            elif isinstance(data.get(section), dict):
                data[section][key] = value
        elif op == "drop":
            (data.get(section, {}) if key is not None and isinstance(data.get(section), dict) else data).pop(
                key if key is not None else section, None)
        elif op == "drop_section":
            data.pop(section, None)
        elif op == "unknown" and isinstance(data.get(section), dict):
            data[section][f"x{value}"] = 1
        elif op == "section_type":
            data[section] = value
    return data


@FUZZ
@given(mutations=st.lists(mutation, min_size=1, max_size=3),
       text_op=st.sampled_from(["none", "none", "truncate", "duplicate_line", "binary"]),
       cut=st.floats(0.0, 1.0))
def test_fuzz_problem_file(mutations, text_op, cut, capsys):
    if over_budget("problem_file"):
        return
    text = toml_text(mutate_problem(mutations, BASE_PROBLEM))
    lines = text.splitlines()
    if text_op == "truncate":
        text = text[: int(len(text) * cut)]
    elif text_op == "duplicate_line" and lines:
        i = int(cut * (len(lines) - 1))
        text = "\n".join(lines[: i + 1] + [lines[i]] + lines[i + 1:]) + "\n"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.toml"
        if text_op == "binary":
            path.write_bytes(b"\xff\xfe\x00" + text.encode()[: int(len(text) * cut)])
        else:
            path.write_text(text)
        # validation alone (the ranges of every value), then a small solve of the same file
        try:
            stsopt.load_problem(path)
        except stsopt.StsoptError:
            pass
        except BaseException:
            FAILING["any"] = True
            raise
        out = Path(tmp) / "m.json"
        check_run(["solve", str(path), "--variant", "functional", "--out", str(out), "--samples", "201", *SMALL],
                  capsys, inputs=[path], outputs=[out])


# A valid artifact, mutated -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def artifact(small_artifact):
    return small_artifact  # conftest: the small functional problem's artifact


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list) and node:
        for i in sorted({0, len(node) - 1}):
            yield from _paths(node[i], prefix + (i,))


def _resign(document: dict) -> str:
    from stsopt.manifold.manifold import canonical_json

    try:
        document["sha256"] = hashlib.sha256(canonical_json(document["payload"]).encode()).hexdigest()
    except (ValueError, TypeError, KeyError):  # NaN or a non-dict payload: leave the old checksum
        pass
    return json.dumps(document, indent=1, allow_nan=True)


@FUZZ
@given(data=st.data())
def test_fuzz_artifact(artifact, data, capsys):
    if over_budget("artifact"):
        return
    document = json.loads(artifact.read_text())
    paths = [p for p in _paths(document["payload"]) if p]
    ops = data.draw(st.lists(st.tuples(st.sampled_from(["set", "drop", "duplicate", "empty"]),
                                       st.sampled_from(paths), WEIRD), min_size=1, max_size=3))
    for op, path, value in ops:
        parent = document["payload"]
        try:
            for step in path[:-1]:
                parent = parent[step]
            last = path[-1]
            if op == "set":
                parent[last] = value
            elif op == "drop":
                del parent[last]
            elif op == "duplicate" and isinstance(parent, list):
                parent.insert(last, parent[last])
            elif op == "empty":
                parent[last] = type(parent[last])() if isinstance(parent[last], (list, dict, str)) else 0
        except (KeyError, IndexError, TypeError):
            continue
    text = _resign(document) if data.draw(st.booleans()) else json.dumps(document, indent=1, allow_nan=True)
    if data.draw(st.integers(0, 4)) == 0:
        text = text[: data.draw(st.integers(0, len(text)))]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.json"
        path.write_text(text)
        check_run(["verify", str(path), "--samples", "101"], capsys, inputs=[path], outputs=[])


# Valid command lines, mutated --------------------------------------------------------------------
TOKENS = ["nan", "inf", "-inf", "-1", "0", "1e308", "", "=", "--set", "--out", "--samples", "x=1,1", "a=5,",
          "zmp.delta=nan", "zmp.delta=0.03,0.03", "basis.n=1e9", "force.f_max=1e300", "solver.name=foo",
          "sampling.manifold_samples=10001", "robot.posture.arm_left_7_joint=9", "joints.highlight=nope",
          "solver.tolerance=-1", "--variant", "robust", "--no-compile", "--compile", "talos_sts", "romeo_sts",
          "nofile.toml", "--from", "--variants", "pointwise,nope", "--time-limit", "--repeats", "--list",
          "0.5", "100000000", "--help"]


def _base_commands(artifact: Path, out: Path) -> list[list[str]]:
    return [
        ["solve", "--variant", "functional", "--out", str(out / "m.json"), "--samples", "201", *SMALL],
        ["verify", str(artifact), "--samples", "101"],
        ["sweep", "--variant", "functional", "--set", "zmp.delta=0.04,0.05", "--out", str(out / "sweep"),
         "--samples", "101", *SMALL],
        ["bench", "--list"],
        ["compare", "--from", str(artifact), "--variants", "functional", "--out", str(out / "cmp"), "--no-render",
         *SMALL[1:], "--set", "solver.compile=false"],
    ]


@FUZZ
@given(data=st.data())
def test_fuzz_command_line(artifact, data, capsys):
    if over_budget("command_line"):
        return
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)  # relative paths a mutation makes up land in the temporary folder
        try:
            out = Path(tmp) / "out"
            argv = list(data.draw(st.sampled_from(_base_commands(artifact, out))))
            for _ in range(data.draw(st.integers(1, 3))):
                op = data.draw(st.sampled_from(["replace", "insert", "drop", "duplicate", "truncate"]))
                i = data.draw(st.integers(0, max(len(argv) - 1, 0)))
                token = data.draw(st.one_of(st.sampled_from(TOKENS), st.text(max_size=5),
                                            st.floats().map(repr)))
                if op == "replace" and argv:
                    argv[i] = token
                elif op == "insert":
                    argv.insert(i, token)
                elif op == "drop" and argv:
                    del argv[i]
                elif op == "duplicate" and argv:
                    argv.insert(i, argv[i])
                elif op == "truncate":
                    argv = argv[: i + 1]
            if argv and argv[0] == "compare" and "--out" not in argv:
                return  # `compare` without --out is refused by argparse; with a made-up --out it would solve all
            if "--from" not in argv and argv and argv[0] == "compare":
                return  # a full comparison solves three variants: not a fuzz example
            if argv and argv[0] == "bench" and "--list" not in argv:
                return  # a benchmark run takes minutes by design
            if argv and argv[0] in ("sweep", "compare") and "--no-compile" not in argv and \
                    "solver.compile=false" not in argv:
                argv.append("--set=solver.compile=false")
            check_run(argv, capsys, inputs=[artifact], outputs=[out / "m.json", out / "sweep", out / "cmp"])
        finally:
            os.chdir(cwd)


def test_fuzz_ran_enough_examples(capsys):
    """Each fuzz test ran at least `MIN_EXAMPLES` examples (and the counts are printed)."""
    with capsys.disabled():
        print(f"\nfuzz: {RAN['examples']} runs in {time.monotonic() - (RAN['start'] or time.monotonic()):.1f} s "
              f"(budget {BUDGET:g} s, {RAN['skipped']} examples skipped past it; at most {MAX_EXAMPLES} per test): "
              + ", ".join(f"{name} {c['examples']} run / {c['skipped']} skipped" for name, c in PER_TEST.items()))
    if all(c["start"] is None for c in PER_TEST.values()):
        pytest.skip("no fuzz test ran in this session (deselected)")
    short = {name: c["examples"] for name, c in PER_TEST.items() if c["start"] is not None and c["examples"] < MIN_EXAMPLES}
    assert not short, (f"fuzz tests ran fewer than {MIN_EXAMPLES} examples in their share of the "
                       f"{BUDGET:g} s budget: {short}; raise STSOPT_FUZZ_BUDGET on a slow machine")
