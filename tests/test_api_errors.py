"""Bad arguments to the Python API and to `stsopt verify` (issue 19, "Python API and CLI values").

Every case must raise a `StsoptError` subclass (an `InputError`, also a `ValueError`; a wrong type
an `InputTypeError`, also a `TypeError`) with one line that starts with the argument's name; the
CLI cases must exit 2 with one line on stderr. One small functional problem (solved in about a
second) serves every case; nothing here solves the default problem.
"""

from __future__ import annotations

import dataclasses

import copy

import numpy as np
import pytest

import stsopt
from stsopt.cli import main as cli_main
from stsopt.errors import InputError, InputTypeError, StsoptError
from stsopt.manifold.manifold import Manifold

from conftest import SMALL_FUNCTIONAL


class Context:
    """The small functional problem solved once, a 2-D manifold made from it, a Romeo NLP of the same sizes."""

    def __init__(self, problem):
        self.problem = problem.with_overrides(SMALL_FUNCTIONAL)
        self.nlp = stsopt.build(self.problem)
        self.solution = stsopt.solve(self.nlp)
        assert self.solution.success, self.solution.status
        self.manifold = Manifold.from_solution(self.nlp, self.solution)
        # Romeo with the same settings has the same sizes (x: 105, weights 7 x 4): only the cost tells
        self.romeo_nlp = stsopt.build(stsopt.load_problem("romeo_sts").with_overrides(SMALL_FUNCTIONAL))
        self.other_size_nlp = stsopt.build(self.problem.with_overrides({"basis.n": 5}))
        self.surface = _two_dimensional(self.manifold)


def _two_dimensional(manifold: Manifold) -> Manifold:
    """A valid 2-D manifold (tensor basis 4 x 2) made from a 1-D one without a solve (for s checks only)."""
    payload = copy.deepcopy(manifold.payload)
    payload["basis"]["n_vertical"] = 2
    payload["weights"] = np.repeat(np.asarray(payload["weights"]), 2, axis=1).tolist()
    payload["vertical_range"] = [-100.0, 100.0]
    payload["problem"]["force"]["vertical"] = [-100.0, 100.0]
    payload["problem"]["zmp"]["model"] = "full"
    return Manifold(payload)


@pytest.fixture(scope="module")
def ctx(problem):
    return Context(problem)


#: (id, call, the start of the message (the argument's name and value), Python error it must also be)
CASES = [
    # Manifold: s outside [0, 1], wrong shapes, axis, f_v on a 1-D manifold (all through `_phi`)
    ("configuration(-0.5)", lambda c: c.manifold.configuration(-0.5), "s = -0.5: expected a value in [0, 1]",
     ValueError),
    ("configuration(1.5)", lambda c: c.manifold.configuration(1.5), "s = 1.5: expected a value in [0, 1]", ValueError),
    ("configuration((3, 1))", lambda c: c.manifold.configuration(np.full((3, 1), 0.5)), "s: expected a number or a "
     "1-D array", ValueError),
    ("configuration([0, 0.5, 2])", lambda c: c.manifold.configuration([0.0, 0.5, 2.0]), "s[2] = 2: expected",
     ValueError),
    ("active(1.5)", lambda c: c.manifold.active(1.5), "s = 1.5", ValueError),
    ("coordinates(-1e-3)", lambda c: c.manifold.coordinates(-1e-3), "s = -0.001", ValueError),
    ("active_derivative(1 + 1e-9)", lambda c: c.manifold.active_derivative(1.0 + 1e-9), "s = 1", ValueError),
    ("active_derivative(axis=1) 1-D", lambda c: c.manifold.active_derivative(0.5, axis=1), "axis = 1: expected 0",
     ValueError),
    ("2-D coordinates((0.5, 1.5))", lambda c: c.surface.coordinates((0.5, 1.5)), "s = (0.5, 1.5): expected a point",
     ValueError),
    ("2-D active(points)", lambda c: c.surface.active(np.array([[0.0, 0.0], [-0.2, 0.5]])), "s[1] = (-0.2, 0.5)",
     ValueError),
    ("2-D active((3,))", lambda c: c.surface.active(np.full(3, 0.5)), "s: expected an (s_h, s_v) pair", ValueError),
    ("2-D active_derivative(axis=2)", lambda c: c.surface.active_derivative((0.5, 0.5), axis=2), "axis = 2",
     ValueError),
    ("s_of_force(100, 5) 1-D", lambda c: c.manifold.s_of_force(100.0, 5), "f_v = 5: expected 0 for a 1-D manifold",
     ValueError),
    ("s_of_force(forces, [0, 5]) 1-D", lambda c: c.manifold.s_of_force(np.array([1.0, 2.0]), np.array([0.0, 5.0])),
     "f_v = array([0., 5.])", ValueError),
    ("from_solution(romeo_nlp, talos_solution)", lambda c: Manifold.from_solution(c.romeo_nlp, c.solution),
     "solution: solved for another NLP", ValueError),
    ("from_solution(romeo_nlp, talos_solution without its NLP identity)",
     lambda c: Manifold.from_solution(c.romeo_nlp, dataclasses.replace(c.solution, stats={})),
     "solution: objective", ValueError),
    ("from_solution(other sizes)", lambda c: Manifold.from_solution(c.other_size_nlp, c.solution),
     "solution.weights: shape (7, 4), expected (7, 5)", ValueError),
    ("from_solution(problem, solution)", lambda c: Manifold.from_solution(c.problem, c.solution), "nlp = ",
     TypeError),
    ("from_solution(nlp, 'x')", lambda c: Manifold.from_solution(c.nlp, "x"), "solution = 'x'", TypeError),
    # load_problem, with_overrides
    ("load_problem({})", lambda c: stsopt.load_problem({}), "problem = {}: expected the path", TypeError),
    ("load_problem(None)", lambda c: stsopt.load_problem(None), "problem = None", TypeError),
    ("load_problem(123)", lambda c: stsopt.load_problem(123), "problem = 123", TypeError),
    ("with_overrides(None)", lambda c: c.problem.with_overrides(None), "overrides = None: expected a dict", TypeError),
    ("with_overrides(list)", lambda c: c.problem.with_overrides(["zmp.delta=0.04"]), "overrides = ['zmp.delta=0.04']",
     TypeError),
    ("with_overrides({1: 2})", lambda c: c.problem.with_overrides({1: 2}), "overrides key 1", TypeError),
    # sweep: refused before any build or solve
    ("sweep(single value)", lambda c: stsopt.sweep(c.problem, {"zmp.delta": 0.04}),
     "sweep grid['zmp.delta'] = 0.04: expected a list of values", TypeError),
    ("sweep(string value)", lambda c: stsopt.sweep(c.problem, {"zmp.delta": "0.04"}), "sweep grid['zmp.delta']",
     TypeError),
    ("sweep(grid None)", lambda c: stsopt.sweep(c.problem, None), "sweep grid = None", TypeError),
    ("sweep(nlp)", lambda c: stsopt.sweep(c.nlp, {"zmp.delta": [0.04]}), "problem = ", TypeError),
    ("sweep(verify_samples=1)", lambda c: stsopt.sweep(c.problem, {"zmp.delta": [0.04]}, verify_samples=1),
     "verify_samples = 1: expected an integer in [2, 200001]", ValueError),
    # solve
    ("solve(problem)", lambda c: stsopt.solve(c.problem), "nlp = Problem(", TypeError),
    ("solve(warm_start='x')", lambda c: stsopt.solve(c.nlp, warm_start="x"), "warm_start = 'x'", TypeError),
    ("solve(x0 too short)", lambda c: stsopt.solve(c.nlp, x0=np.zeros(3)), "x0: shape (3,), expected (105,)",
     ValueError),
    ("solve(x0 NaN)", lambda c: stsopt.solve(c.nlp, x0=np.full(105, np.nan)), "x0: expected finite", ValueError),
    ("solve(x0 string)", lambda c: stsopt.solve(c.nlp, x0="zeros"), "x0 = 'zeros'", TypeError),
    ("solve(options list)", lambda c: stsopt.solve(c.nlp, options=["ipopt.max_iter=5"]), "options = ", TypeError),
    ("solve(progress 5)", lambda c: stsopt.solve(c.nlp, progress=5), "progress = 5", TypeError),
    # verify
    ("verify(samples=-5)", lambda c: stsopt.verify(c.manifold, samples=-5), "samples = -5: expected an integer",
     ValueError),
    ("verify(samples=2.5)", lambda c: stsopt.verify(c.manifold, samples=2.5), "samples = 2.5", TypeError),
    ("verify(vertical_samples=0)", lambda c: stsopt.verify(c.manifold, vertical_samples=0), "vertical_samples = 0",
     ValueError),
    ("verify(tolerance -1)", lambda c: stsopt.verify(c.manifold, tolerances={"zmp": -1.0}),
     "tolerances['zmp'] = -1.0: expected a number in [0, inf)", ValueError),
    ("verify(tolerance nan)", lambda c: stsopt.verify(c.manifold, tolerances={"hand": float("nan")}),
     "tolerances['hand'] = nan: expected a finite number", ValueError),
    ("verify(tolerance key)", lambda c: stsopt.verify(c.manifold, tolerances={"zpm": 1e-3}),
     "tolerances key 'zpm': expected one of zmp", ValueError),
    ("verify(2-D grid too large)", lambda c: stsopt.verify(c.surface, samples=2001, vertical_samples=101),
     "samples x vertical_samples = 2001 x 101 = 202101 points", ValueError),
    ("verify(method)", lambda c: stsopt.verify(c.manifold, method="numeric"), "method = 'numeric'", ValueError),
    ("verify(123)", lambda c: stsopt.verify(123), "manifold = 123: expected a Manifold or the path", TypeError),
]


@pytest.mark.parametrize("call,start,python_error", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_argument_is_one_line_naming_it(ctx, call, start, python_error):
    with pytest.raises(StsoptError) as info:
        call(ctx)
    error = info.value
    message = str(error)
    assert isinstance(error, InputError) and isinstance(error, python_error), type(error).__mro__
    assert message.startswith(start), message
    assert "\n" not in message and len(message) < 400, message


def test_wrong_types_are_input_type_errors(ctx):
    """A wrong type is an `InputTypeError`: `except TypeError` callers of the old errors keep working."""
    for call in (lambda: stsopt.load_problem(None), lambda: ctx.problem.with_overrides(None),
                 lambda: stsopt.solve(ctx.problem)):
        with pytest.raises(InputTypeError):
            call()


def test_valid_arguments_are_still_accepted(ctx, tmp_path):
    m = ctx.manifold
    np.testing.assert_array_equal(m.configuration(1.0 + 1e-13), m.configuration(1.0))  # rounding of f / f_max
    assert m.configuration(np.linspace(0.0, 1.0, 5)).shape == (5, m.load_robot().model.nq)
    assert m.active_derivative(0.5, axis=np.int64(0)).shape == (len(m.joint_names),)
    assert m.s_of_force(100.0, 0.0) == pytest.approx(0.5)
    np.testing.assert_allclose(m.s_of_force(np.array([0.0, 100.0]), np.zeros(2)), [0.0, 0.5])
    assert ctx.surface.active(np.array([[0.0, 1.0], [1.0, 0.0]])).shape == (2, len(m.joint_names))
    assert ctx.problem.with_overrides({}).to_dict() == ctx.problem.to_dict()


def test_verify_accepts_the_path_of_an_artifact(ctx, tmp_path):
    path = ctx.manifold.save(tmp_path / "m.json")
    by_path, by_name = stsopt.verify(path, samples=101), stsopt.verify(str(path), samples=101)
    by_object = stsopt.verify(ctx.manifold, samples=101)
    assert by_path.to_dict() == by_name.to_dict() == by_object.to_dict()
    with pytest.raises(stsopt.ArtifactError, match="no such manifold file"):
        stsopt.verify(tmp_path / "missing.json")


def test_solve_accepts_x0_as_a_list(ctx):
    solution = stsopt.solve(ctx.nlp, x0=list(ctx.nlp.x0))
    # the same start as an array: the same solve (ctx.solution may have started from the solution memory)
    as_array = stsopt.solve(ctx.nlp, x0=np.asarray(ctx.nlp.x0))
    assert solution.success and solution.objective == pytest.approx(as_array.objective, rel=1e-12, abs=1e-15)
    np.testing.assert_array_equal(solution.x, as_array.x)


@pytest.mark.parametrize("option,value,message", [
    ("--zmp-tol", "nan", "--zmp-tol = nan: expected a finite number in [0, inf) mm"),
    ("--zmp-tol", "-1", "--zmp-tol = -1.0: expected a number in [0, inf) mm"),
    ("--zmp-tol", "inf", "--zmp-tol = inf: expected a finite number"),
    ("--hand-tol", "-0.5", "--hand-tol = -0.5: expected a number in [0, inf) mm"),
    ("--hand-tol", "nan", "--hand-tol = nan"),
    ("--limit-tol", "-1e-9", "--limit-tol = -1e-09: expected a number in [0, inf) rad"),
    ("--limit-tol", "nan", "--limit-tol = nan"),
    ("--samples", "1", "--samples 1: expected an integer in [2, 200001]"),
    ("--vertical-samples", "0", "--vertical-samples 0: expected an integer in [2, 200001]"),
])
def test_verify_cli_refuses_bad_numbers(small_artifact, capsys, option, value, message):
    code = cli_main(["verify", str(small_artifact), f"{option}={value}"])  # "=": argparse takes "-1e-9" for an option
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"stsopt: error: {message}"), err
    assert out == ""


def test_verify_cli_takes_zero_tolerances(small_artifact, capsys):
    """0 is a valid tolerance (the strictest): the exit code is the dense check's verdict, not 2."""
    code = cli_main(["verify", str(small_artifact), "--zmp-tol", "0", "--hand-tol", "0", "--limit-tol", "0",
                     "--samples", "11"])
    report = stsopt.verify(small_artifact, samples=11, tolerances={"zmp": 0.0, "hand": 0.0, "limits": 0.0})
    out, err = capsys.readouterr()
    assert code == (0 if report.passed else 1), (out, err)
    assert out.strip().splitlines()[-1] == ("verified" if report.passed else
                                            "NOT verified: a constraint is violated beyond its tolerance")
