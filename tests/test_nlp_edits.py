"""Edited NLPs never re-solve to their old answer (issue 19, item 2).

After `nlp.f = ...` or `dataclasses.replace(nlp, f=...)` the cached function
(x, p) -> (f, g) and the cached `nlpsol` used to stay in place: the re-solve
returned the old optimum with `Solve_Succeeded`, and `nlp.evaluate` the old
objective. What is derived from the symbols now lives in a store of those
exact symbols (`stsopt.nlp.derived`).
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import stsopt
from stsopt.solver import compiled
from stsopt.solver.compiled import CompiledMismatchError

SMALL = {"variant": "robust", "basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "sampling.force_samples": 5, "solver.compile": False}


@pytest.fixture(scope="module")
def small(problem):
    return problem.with_overrides(SMALL)


def _pull_knee(nlp, target=0.3, weight=0.5):
    """A cost term that moves the optimum: the left knee at s = 1 towards `target` [rad]."""
    knee = nlp.coordination.joint_names.index("leg_left_4_joint")
    return weight * ca.sumsqr(nlp.active_at(1.0)[knee] - target)


def _fresh_with_term(problem):
    """The independent answer: a new build with the term added through the API."""
    nlp = stsopt.build(problem)
    nlp.add_cost(_pull_knee(nlp))
    return nlp, stsopt.solve(nlp)


@pytest.mark.parametrize("how", ["assign", "replace"])
def test_an_edited_objective_is_solved_not_the_old_one(small, how):
    nlp = stsopt.build(small)
    old = stsopt.solve(nlp)
    f_old_at_old = nlp.evaluate(old.x)[0]
    new_f = nlp.f + _pull_knee(nlp)
    if how == "assign":
        nlp.f = new_f
        edited = nlp
    else:
        edited = dataclasses.replace(nlp, f=new_f)
    # evaluate sees the new expression at once
    assert edited.evaluate(old.x)[0] > f_old_at_old + 1e-3
    new = stsopt.solve(edited)
    _, reference = _fresh_with_term(small)
    assert new.success and reference.success
    np.testing.assert_allclose(new.weights, reference.weights, atol=1e-6)
    assert np.abs(new.weights - old.weights).max() > 1e-2  # it did move
    if how == "replace":  # the original NLP keeps its own answer
        again = stsopt.solve(nlp)
        np.testing.assert_allclose(again.weights, old.weights, atol=1e-8)
        assert nlp.evaluate(old.x)[0] == pytest.approx(f_old_at_old, rel=1e-12)


def test_edited_constraints_are_used(small):
    nlp = stsopt.build(small)
    old = stsopt.solve(nlp)
    knee = nlp.coordination.joint_names.index("leg_left_4_joint")
    extra = nlp.active_at(0.5)[knee]
    q_half = float(np.asarray(nlp.coordination.matrix @ old.weights @ nlp.basis(0.5).ravel())[knee])
    edited = dataclasses.replace(nlp, g=ca.vertcat(nlp.g, extra), lbg=np.append(nlp.lbg, q_half + 0.05),
                                 ubg=np.append(nlp.ubg, np.inf), labels=nlp.labels + ["knee_at_half"])
    new = stsopt.solve(edited)
    assert new.success
    q_new = float(np.asarray(edited.coordination.matrix @ new.weights @ edited.basis(0.5).ravel())[knee])
    assert q_new >= q_half + 0.05 - 1e-6


def test_derived_store_follows_the_symbols(small):
    nlp = stsopt.build(small)
    first = nlp.function()
    assert nlp.function() is first  # cached while the symbols stay
    same_values = nlp.with_values({"zmp.delta": 0.045})
    assert same_values.function() is first  # a value change shares the symbols and the store
    nlp.f = nlp.f * 2
    assert nlp.function() is not first


@pytest.mark.slow
def test_the_compiled_check_compares_against_the_current_expressions(small, compile_cache):
    """A library of the old expressions must fail the post-check of the edited NLP (f, g, gradient)."""
    nlp = stsopt.build(small.with_overrides({"solver.compile": True}))
    sol = stsopt.solve(nlp)
    assert sol.stats["compiled"]
    library = compiled.compile_nlp(nlp)
    compiled.check_compiled(nlp, library, sol.x)  # its own NLP passes
    # same f and g values at sol.x would fool a check of f and g only: a term that is 0 there
    # but has a gradient (the knee pulled towards where it already is, plus a linear tilt)
    knee = nlp.coordination.joint_names.index("leg_left_4_joint")
    q1 = nlp.active_at(1.0)[knee]
    q1_value = float(ca.Function("q1", [nlp.x], [q1])(sol.x))
    tilted = dataclasses.replace(nlp, f=nlp.f + 0.1 * (q1 - q1_value))
    assert tilted.evaluate(sol.x)[0] == pytest.approx(nlp.evaluate(sol.x)[0], rel=1e-12)
    with pytest.raises(CompiledMismatchError, match="gradient"):
        compiled.check_compiled(tilted, library, sol.x)
    # and a solve of the edited NLP compiles its own library (another structure hash)
    assert compiled.nlp_hash(tilted) != compiled.nlp_hash(nlp)


def test_a_manifold_is_made_only_from_the_nlp_the_solution_solves(small):
    """`Solution.stats["nlp_identity"]` (functions, values, bounds): a solution of other values (a bound
    only: the cost cannot tell) or of the NLP before an edit is refused by `Manifold.from_solution`."""
    from stsopt.errors import StsoptError

    nlp = stsopt.build(small)
    sol = stsopt.solve(nlp)
    assert sol.stats["nlp_identity"] == nlp.identity() == stsopt.build(small).identity()
    stsopt.Manifold.from_solution(nlp, sol)
    stsopt.Manifold.from_solution(stsopt.build(small), sol)  # the same NLP built again
    for other in (nlp.with_values({"hands.radius": 0.07}), dataclasses.replace(nlp, f=nlp.f + _pull_knee(nlp))):
        with pytest.raises(StsoptError, match="solved for another NLP"):
            stsopt.Manifold.from_solution(other, sol)
