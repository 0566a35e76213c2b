"""Problem builder: assembles basis, coordination, kinematics, ZMP, costs and
constraints into one NLP (paper eq. 8) that CasADi's `nlpsol` can solve.

Decision variables: the coordinated control points W (r x n), stacked as
x = vec(W) = [w_1; ...; w_n], so that q(s) = (phi(s) kron C) x = C W phi(s)^T
(with `joints.synergies`, C = P B and B is a variable too: `stsopt.nlp.synergies`).

Compact structure (facts.md: the naive form is 40x slower): the kinematics
are evaluated once per manifold sample; the ZMP for every force sample is then
a cheap (affine, for the simplified model) function of the CoM and hand
positions at that sample.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from stsopt.nlp import constraints as cons
from stsopt.nlp import parameters as params
from stsopt.nlp import samples as samples_mod
from stsopt.nlp import surface
from stsopt.nlp import terms as terms_mod
from stsopt.nlp import synergies
from stsopt.nlp.derived import DerivedFunctions
from stsopt.manifold.basis import Basis, basis_derivative, uniform_samples
from stsopt.model.coordination import Coordination, build_coordination
from stsopt.errors import ProblemError
from stsopt.model.kinematics import SymbolicKinematics
from stsopt.nlp.parameters import ParameterLayout
from stsopt.problem.settings import Problem
from stsopt.model.feet import resolve_feet
from stsopt.model.robot import Robot, load_robot
from stsopt.model.zmp import GRAVITY


@dataclass
class ManifoldNLP:
    """An inspectable NLP: `min f(x, p) s.t. lbg <= g(x, p) <= ubg, lbx <= x <= ubx`.

    Attributes:
        problem: the validated problem it was built from.
        robot: the model pieces.
        coordination: the model pieces.
        basis: the model pieces.
        kinematics: the model pieces.
        x: CasADi MX decision vector, parameter vector, cost and constraints.
        p: CasADi MX decision vector, parameter vector, cost and constraints.
        f: CasADi MX decision vector, parameter vector, cost and constraints.
        g: CasADi MX decision vector, parameter vector, cost and constraints.
        p_value: numeric value of `p` for `problem` (see `stsopt.nlp.parameters`).
        layout: names and sizes of the blocks of `p`.
        lbx: numeric bounds and initial guess.
        ubx: numeric bounds and initial guess.
        lbg: numeric bounds and initial guess.
        ubg: numeric bounds and initial guess.
        x0: numeric bounds and initial guess.
        labels: one label per row of g (e.g. `zmp_band[s=0.5000]`).
        rows: row range of each named constraint block in g (`zmp_band`, ...).
        lift_extra: for the conditional cost (lifted): the values of its extra
            variables (q' and x_com at the cost samples) from the control points.
        expressions: named MX expressions for inspection (`value_of`).
        cost_samples: s and force grids
            (forces [N]); sample_s: every manifold sample of the NLP.
        constraint_samples: s and force grids
            (forces [N]); sample_s: every manifold sample of the NLP.
        force_samples: s and force grids
            (forces [N]); sample_s: every manifold sample of the NLP.
        hand_defaults: default hand positions (3 x n_hands) [m].
        structure: the settings that shape the NLP (`stsopt.nlp.parameters.structure_key`).
        label: a name for a user-made variant (stored in the artifact; default: the variant).
        user_variables: variables added with `add_variable` (name, size, bounds, x0, offset);
            with learned synergies B comes first (`variable_slice("synergies")`).
        user_constraints: constraints added with `add_constraint_along_s` (serialized functions).
        synergy: learned coordination (`joints.synergies`, `stsopt.nlp.synergies`), else None.
        build_time: wall time to build [s].
    """

    problem: Problem
    robot: Robot
    coordination: Coordination
    basis: Basis
    kinematics: SymbolicKinematics
    x: ca.MX
    f: ca.MX
    g: ca.MX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x0: np.ndarray
    labels: list[str]
    cost_samples: np.ndarray
    constraint_samples: np.ndarray
    force_samples: np.ndarray
    force_weights: np.ndarray
    hand_defaults: np.ndarray
    p: ca.MX
    layout: ParameterLayout
    p_value: np.ndarray
    sample_s: np.ndarray
    rows: dict
    x_default: np.ndarray
    structure: dict
    lift_basis: np.ndarray | None = None
    lift_extra: ca.Function | None = None
    expressions: dict = field(default_factory=dict)
    f_base: ca.MX | None = None
    w_sym: ca.MX | None = None
    build_time: float = 0.0
    extra_terms: list[str] = field(default_factory=list)
    label: str = ""
    user_variables: list = field(default_factory=list)
    user_constraints: list = field(default_factory=list)
    synergy: synergies.Synergy | None = None
    _user_terms: object = 0
    _functions: DerivedFunctions = field(default_factory=DerivedFunctions, repr=False, compare=False)

    @property
    def shape(self) -> tuple[int, int]:
        """(number of columns of W: coordinates, number of control points)."""
        return self.coordination.matrix.shape[1], self.basis.n

    def weights(self, x) -> np.ndarray:
        """Control points W (r x n) from a decision vector."""
        r, n = self.shape
        return np.asarray(x, dtype=float)[: r * n].reshape((n, r)).T

    def complete(self, weights: np.ndarray, user=None) -> np.ndarray:
        """Decision vector for control points W (r x n), lifted part made consistent.

        Args:
            user: values of the variables added with `add_variable`, either a
                decision vector of this NLP (their values are taken from its
                tail) or None (their initial guesses).
        """
        weights = np.asarray(weights, dtype=float)
        x = weights.T.ravel()
        n_user = sum(v["size"] for v in self.user_variables)
        if user is not None and len(user) == self.x.numel():
            tail = np.asarray(user, dtype=float)[len(user) - n_user:]
        else:
            tail = np.concatenate([np.zeros(0)] + [v["x0"] for v in self.user_variables])
        if self.lift_basis is not None:
            x = np.concatenate([x, (weights @ self.lift_basis.T).T.ravel()])
        if self.lift_extra is not None:  # the conditional cost's lifted derivatives (B first in the tail)
            b = [tail[:self.synergy.size]] if self.synergy is not None else []
            x = np.concatenate([x, np.array(self.lift_extra(weights.T.ravel(), *b)).ravel()])
        return np.concatenate([x, tail])

    def coordination_at(self, x) -> Coordination:
        """C at the decision vector `x`: the fixed pairs, or the learned synergies' P B."""
        if self.synergy is None:
            return self.coordination
        return self.synergy.learned(np.asarray(x, dtype=float)[self.variable_slice(synergies.VARIABLE)])

    def derived(self) -> dict:
        """The cache of what is derived from this NLP's current symbols (functions, solvers, hashes).

        Keyed by the symbol objects themselves (`stsopt.nlp.derived`): after `nlp.f = ...`,
        `add_cost` or `dataclasses.replace(nlp, f=...)` it is a new, empty store, so nothing derived
        from the old expressions is used again.
        """
        return self._functions.store((self.x, self.p, self.f, self.g, self.f_base, self._user_terms))

    def identity(self) -> str:
        """A fingerprint of exactly this NLP: its functions (the serialized (x, p) -> (f, g)), its parameter
        values and its bounds. `solve` records it in `Solution.stats["nlp_identity"]`, and
        `Manifold.from_solution` refuses a solution of another NLP (or of this one before an edit)."""
        digest = hashlib.sha256(self.function_digest().encode())
        for values in (self.p_value, self.lbx, self.ubx, self.lbg, self.ubg):
            digest.update(np.ascontiguousarray(values, dtype=float).tobytes())
        return digest.hexdigest()[:24]

    def function_digest(self) -> str:
        """SHA-256 of the serialized `function()`: the NLP's structure, serialized once per symbol set
        (the compiled library's name and `identity` both come from it)."""
        store = self.derived()
        if "function_digest" not in store:
            store["function_digest"] = hashlib.sha256(self.function().serialize().encode()).hexdigest()
        return store["function_digest"]

    def nlp_dict(self) -> dict:
        """`{"x", "p", "f", "g"}` for `casadi.nlpsol`."""
        return {"x": self.x, "p": self.p, "f": self.f, "g": self.g}

    def function(self) -> ca.Function:
        """The NLP as one `casadi.Function` (x, p) -> (f, g); its serialization is the structure."""
        store = self.derived()
        if "nlp" not in store:
            store["nlp"] = ca.Function("nlp", [self.x, self.p], [self.f, self.g], ["x", "p"], ["f", "g"])
        return store["nlp"]

    def evaluate(self, x, p=None) -> tuple[float, np.ndarray]:
        """NLP objective (with regularization and user terms) and constraints at `x`
        (parameters `p`, default the problem's own values)."""
        f, g = self.function()(np.asarray(x, dtype=float), self.p_value if p is None else p)
        return float(f), np.array(g).ravel()

    def cost(self, x) -> float:
        """The problem's own cost at `x`: the paper's standard or robust cost [m^2],
        without the regularization (user cost terms are included)."""
        store = self.derived()
        if "cost" not in store:
            base = self.f_base if self.f_base is not None else self.f
            store["cost"] = ca.Function("cost_eval", [self.x, self.p], [base + self._user_terms])
        return float(store["cost"](np.asarray(x, dtype=float), self.p_value))

    def violations(self, x, g=None) -> np.ndarray:
        """Per-row violation of the constraints at `x` (0 when satisfied); `g`: their values at `x`
        when already evaluated."""
        g = self.evaluate(x)[1] if g is None else g
        return np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)

    def max_violation(self, x, g=None) -> float:
        """Largest violation of g and of the variable bounds at `x`."""
        x = np.asarray(x, dtype=float)
        v = self.violations(x, g)
        vx = np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0)
        return float(max(v.max(initial=0.0), vx.max(initial=0.0)))

    def worst_constraints(self, x, count: int = 5, g=None) -> list[tuple[str, float]]:
        v = self.violations(x, g)
        order = np.argsort(-v)[:count]
        return [(self.labels[i], float(v[i])) for i in order if v[i] > 0]

    def assess(self, x) -> tuple[float, float, float, list[tuple[str, float]]]:
        """(NLP objective, the problem's cost [m^2], largest violation, worst constraints) at `x`, from
        one evaluation of the NLP's current expressions (what `evaluate`, `cost`, `max_violation` and
        `worst_constraints` give one by one)."""
        store = self.derived()
        if "assess" not in store:
            base = self.f_base if self.f_base is not None else self.f
            store["assess"] = ca.Function("assess", [self.x, self.p], [self.f, base + self._user_terms, self.g])
        x = np.asarray(x, dtype=float)
        f, cost, g = store["assess"](x, self.p_value)
        g = np.array(g).ravel()
        return float(f), float(cost), self.max_violation(x, g), self.worst_constraints(x, g=g)

    def add_cost(self, term: ca.MX, name: str = "user_cost") -> None:
        """Add a user cost term (an MX expression of `self.x` and `self.p`)."""
        self.f = self.f + term
        self._user_terms = self._user_terms + term
        self.extra_terms.append(name)

    def add_constraint(self, expr: ca.MX, lower, upper, name: str = "user") -> None:
        """Add user constraint rows `lower <= expr <= upper` (MX of `self.x` and `self.p`)."""
        expr = ca.vec(expr)
        n = expr.numel()
        lower = np.broadcast_to(np.asarray(lower, float), (n,))
        upper = np.broadcast_to(np.asarray(upper, float), (n,))
        _check_bounds(f"add_constraint {name!r}", lower, upper)
        self.rows[name] = slice(self.g.numel(), self.g.numel() + n)
        self.g = ca.vertcat(self.g, expr)
        self.lbg = np.concatenate([self.lbg, np.broadcast_to(np.asarray(lower, float), (n,))])
        self.ubg = np.concatenate([self.ubg, np.broadcast_to(np.asarray(upper, float), (n,))])
        self.labels += [f"{name}[{i}]" for i in range(n)]
        self.extra_terms.append(name)

    def with_values(self, problem: Problem | dict) -> "ManifoldNLP":
        """The same NLP for another problem that differs only in values.

        Args:
            problem: a `Problem`, or `{"section.key": value}` overrides
                of this NLP's problem.

        Returns:
            a new ManifoldNLP sharing x, p, f and g (so a compiled library is
            reused) with the new parameter values, bounds and initial guess.

        Raises:
            ProblemError: `problem` changes the structure (e.g. `basis.n`);
                build it instead.
        """
        if isinstance(problem, dict):
            problem = self.problem.with_overrides(problem)
        problem = resolve_feet(problem, self.robot)
        key = params.structure_key(problem)
        if key != self.structure:
            diff = sorted(f"{sec}.{k}" for sec in key if isinstance(key[sec], dict)
                          for k in key[sec] if key[sec].get(k) != self.structure.get(sec, {}).get(k))
            diff += sorted(k for k in key if not isinstance(key[k], dict) and key[k] != self.structure.get(k))
            raise ProblemError(f"{', '.join(diff) or 'the structure'}: changes the NLP's structure; "
                               f"with_values only changes values ({', '.join(params.VALUE_FIELDS[1:])}); "
                               f"build the problem instead")
        _check_values(problem, self.kinematics.mass)
        r, n = self.shape
        # the start of learned synergies depends on joints.synergy_seed: drawn again for the new value
        synergy = self.synergy
        if synergy is not None and problem.joints.synergy_seed != self.problem.joints.synergy_seed:
            synergy = synergy.with_seed(problem.joints.synergy_seed)
        coordination = synergy.coordination if synergy is not None else self.coordination
        user_variables, x_default = list(self.user_variables), self.x_default
        if synergy is not None:  # B is the first of the variables; the default posture in C0's coordinates
            user_variables[0] = synergy.variable(self.user_variables[0]["offset"])
            x_default = _default_coordinates(self.robot, coordination, n)
        bounds = _bounds(problem, coordination, n, len(self.constraint_samples))
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        for name, (lower, upper) in bounds.items():  # every value-dependent row block `_bounds` gives
            if name in self.rows:
                lbg[self.rows[name]], ubg[self.rows[name]] = lower, upper
        lbx, ubx = bounds["x"]
        b0 = [user_variables[0]["x0"]] if synergy is not None else []
        x0 = _initial_guess(x_default, lbx, ubx, self.lift_basis, n, r, self.lift_extra, b0)
        n_user = sum(v["size"] for v in user_variables)
        n_lift = self.x.numel() - r * n - n_user
        lbx = np.concatenate([lbx, np.full(n_lift, -np.inf), *[v["lower"] for v in user_variables]])
        ubx = np.concatenate([ubx, np.full(n_lift, np.inf), *[v["upper"] for v in user_variables]])
        x0 = np.concatenate([x0, *[v["x0"] for v in user_variables]])
        values = params.parameter_values(problem, self.sample_s)
        return dataclasses.replace(
            self, problem=problem, p_value=self.layout.vector(values), lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx,
            x0=x0, force_samples=np.linspace(0.0, 1.0, len(self.force_samples)) * problem.force.f_max,
            force_weights=values["cost.force_weights"], rows=dict(self.rows), labels=list(self.labels),
            extra_terms=list(self.extra_terms), user_variables=user_variables, synergy=synergy,
            coordination=coordination, x_default=x_default,
            user_constraints=list(self.user_constraints), build_time=0.0, _functions=self._functions)

    def value_of(self, name: str, x) -> np.ndarray:
        """Value at `x` of a named expression of the NLP (see `expressions`), e.g. the
        conditional cost's `com_x_velocity` and `com_x_acceleration` at the cost samples."""
        if name not in self.expressions:
            raise KeyError(f"no expression {name!r} in this NLP (expressions: {', '.join(self.expressions) or 'none'})")
        store, expr = self.derived().setdefault("expressions", {}), self.expressions[name]
        known = store.get(name)
        if known is None or known[0] is not expr:  # the expression itself may have been replaced
            known = store[name] = (expr, ca.Function(name, [self.x, self.p], [expr]))
        return np.array(known[1](np.asarray(x, dtype=float), self.p_value)).ravel()

    # Symbolic helpers for research terms ----------------------------------
    def active_at(self, s: float, derivative: int = 0) -> ca.MX:
        """Active joint values q(s), or their derivative along s, as an MX expression.

        Args:
            s: where on the manifold, in [0, 1].
            derivative: 0 for q(s) [rad], 1 for q'(s), 2 for q''(s) [rad per unit
                s, squared]; exact (linear in the control points) for every basis
                but the table's second derivative, which is 0 between its nodes.
        """
        r, n = self.shape
        w = ca.reshape(self.w_sym, r, n)
        phi = basis_derivative(self.basis, float(s), derivative)
        c = ca.DM(self.coordination.matrix) if self.synergy is None else self.synergy.c_expr
        return ca.mtimes(ca.mtimes(c, w), ca.DM(phi.reshape(-1, 1)))

    def com_at(self, s: float) -> ca.MX:
        """World CoM position at s (3 x 1 MX) [m], from the symbolic kinematics."""
        return self.kinematics.function(self.active_at(s))[0]

    def hands_at(self, s: float) -> ca.MX:
        """World hand positions at s (3 x n_hands MX) [m]."""
        return self.kinematics.function(self.active_at(s))[1]

    def add_variable(self, size: int, lower=-np.inf, upper=np.inf, x0=0.0, name: str = "slack") -> ca.MX:
        """Add decision variables (e.g. slacks) to the NLP and return their MX symbol.

        They are appended to `x` with their bounds and initial guess, survive
        `complete` (and so every solve), and their values are in
        `Solution.x[nlp.variable_slice(name)]`.
        """
        if not (isinstance(size, (int, np.integer)) and size > 0):
            raise ProblemError(f"add_variable size = {size!r}: expected an integer > 0")
        if any(v["name"] == name for v in self.user_variables):
            raise ProblemError(f"add_variable name = {name!r}: already used; give each variable its own name")
        sym = ca.MX.sym(name, int(size))
        lower = np.broadcast_to(np.asarray(lower, dtype=float), (size,)).copy()
        upper = np.broadcast_to(np.asarray(upper, dtype=float), (size,)).copy()
        _check_bounds(f"add_variable {name!r}", lower, upper)
        start = np.clip(np.broadcast_to(np.asarray(x0, dtype=float), (size,)), lower, upper)
        self.user_variables.append({"name": name, "size": int(size), "x0": start, "lower": lower, "upper": upper,
                                    "offset": self.x.numel()})
        self.x = ca.vertcat(self.x, sym)
        self.lbx = np.concatenate([self.lbx, lower])
        self.ubx = np.concatenate([self.ubx, upper])
        self.x0 = np.concatenate([self.x0, start])
        self.extra_terms.append(f"variable:{name}")
        return sym

    def variable_slice(self, name: str) -> slice:
        """Where the variables `name` (from `add_variable`) sit in the decision vector."""
        for v in self.user_variables:
            if v["name"] == name:
                return slice(v["offset"], v["offset"] + v["size"])
        raise KeyError(f"no variable {name!r} (variables: {', '.join(v['name'] for v in self.user_variables)})")

    def add_constraint_along_s(self, term, lower, upper, name: str = "user_along_s") -> None:
        """Add a constraint that holds along the manifold, checked densely by `verify`.

        `term(q, com, hands, s)` gets CasADi symbols of the active joints q [rad],
        the world CoM (3 x 1) [m], the hand positions (3 x n_hands) [m] and s, and
        returns an expression (any shape). It is imposed at the constraint
        samples; the artifact stores it (as a serialized CasADi function) with
        its bounds, so `stsopt verify` evaluates it at every s of the dense grid.
        """
        d = len(self.coordination.joints)
        q, s_sym = ca.MX.sym("q", d), ca.MX.sym("s")
        com, hands = self.kinematics.function(q)
        fn = ca.Function(f"user_{name}", [q, s_sym], [ca.vec(term(q, com, hands, s_sym))], ["q", "s"], [name])
        if fn.sparsity_out(0).nnz() == 0:
            raise ProblemError(f"add_constraint_along_s {name!r}: the term has no entries")
        rows = [fn(self.active_at(float(si)), float(si)) for si in self.constraint_samples]
        n = fn.size1_out(0)
        lo = np.broadcast_to(np.asarray(lower, dtype=float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(upper, dtype=float), (n,)).copy()
        _check_bounds(f"add_constraint_along_s {name!r}", lo, hi)  # so null can only mean an open bound
        self.add_constraint(ca.vertcat(*rows), np.tile(lo, len(rows)), np.tile(hi, len(rows)), name=name)
        def finite_or_none(values):  # JSON has no infinity: an open bound is stored as null
            return [float(v) if np.isfinite(v) else None for v in values]

        self.user_constraints.append({"name": name, "function": fn.serialize(), "lower": finite_or_none(lo),
                                      "upper": finite_or_none(hi)})


def _check_bounds(what: str, lower: np.ndarray, upper: np.ndarray) -> None:
    """Refuse NaN bounds, lower > upper, and bounds that exclude everything (lower = +inf, upper = -inf)."""
    if np.isnan(lower).any() or np.isnan(upper).any():
        raise ProblemError(f"{what}: a bound is NaN; expected numbers or +-inf")
    if np.any(lower > upper) or np.any(lower == np.inf) or np.any(upper == -np.inf):
        i = int(np.argmax((lower > upper) | (lower == np.inf) | (upper == -np.inf)))
        raise ProblemError(f"{what}: bounds [{lower[i]}, {upper[i]}] (row {i}) leave nothing; expected lower <= upper")


def _bounds(problem: Problem, coordination: Coordination, n: int, n_con: int) -> dict[str, tuple]:
    """Numeric bounds of the value-dependent rows and of the control points.

    Returns a dict: `zmp_band`, `hand_radius` (per constraint sample and
    hand), `joint_limit` (only when the limits are constraint rows) and
    `x` (control-point bounds), each a (lower, upper) pair of arrays.
    """
    lo_band, hi_band = problem.zmp.band
    n_hands = len(problem.robot.hands)
    out = {
        "zmp_band": (np.full(n_con, lo_band), np.full(n_con, hi_band)),
        "hand_radius": (np.full(n_con * n_hands, -np.inf), np.full(n_con * n_hands, problem.hands.radius**2)),
    }
    if problem.zmp.release_margin > 0:  # the zero-force ZMP (x_com) in front of the heels by the margin
        out["zmp_release"] = (np.full(n_con, problem.zmp.foot_edges[0] + problem.zmp.release_margin),
                              np.full(n_con, np.inf))
    r = coordination.matrix.shape[1]
    lbx, ubx = np.full(r * n, -np.inf), np.full(r * n, np.inf)
    margin = problem.limits.margin
    if problem.limits.mode == "control_points":
        bounds = cons.coordinate_bounds(coordination, margin)
        if bounds is not None:
            lbx, ubx = np.tile(bounds[0], n), np.tile(bounds[1], n)
        else:
            lo_q, hi_q = cons.joint_limits(coordination, margin)
            out["joint_limit"] = (np.tile(lo_q, n), np.tile(hi_q, n))
    else:
        lo_q, hi_q = cons.joint_limits(coordination, margin)
        out["joint_limit"] = (np.tile(lo_q, n_con), np.tile(hi_q, n_con))
    out["x"] = (lbx, ubx)
    return out


def _check_values(problem: Problem, mass: float) -> None:
    """Value checks that need the robot (the vertical force must not cancel the weight)."""
    f_max = problem.force.f_max
    weight = mass * GRAVITY
    if problem.force.vertical and max(abs(v) for v in problem.force.vertical) >= 0.9 * weight:
        raise ProblemError(f"force.vertical = {problem.force.vertical}: a vertical force of "
                           f"{max(abs(v) for v in problem.force.vertical):.0f} N nearly cancels the weight "
                           f"{weight:.0f} N; expected |f_v| < 0.9 m g")
    if problem.zmp.model == "full" and abs(problem.force.vertical_ratio) * f_max >= 0.9 * mass * GRAVITY:
        raise ProblemError(f"force.vertical_ratio = {problem.force.vertical_ratio}: the vertical force "
                           f"{abs(problem.force.vertical_ratio) * f_max:.0f} N at f_max nearly cancels the weight "
                           f"{mass * GRAVITY:.0f} N; expected |ratio| * f_max < 0.9 m g")


def build(problem: Problem, samples: np.ndarray | None = None) -> ManifoldNLP:
    """Build the NLP of `problem` (its variant picks basis and cost).

    The NLP is a loop over the problem's terms (`stsopt.nlp.terms.problem_terms`)
    on its sample grid, 1-D or the unit square of a 2-D manifold
    (`stsopt.nlp.terms.Samples1D`, `SamplesSurface`). The problem's values
    (band, f_max, force weights, regularization, smoothing width) are NLP
    parameters and bounds (see `stsopt.nlp.parameters`);
    `ManifoldNLP.with_values` changes them without rebuilding.

    Args:
        problem: validated problem.
        samples: for the pointwise variant only: build the table for these
            values of s instead of `sampling.manifold_samples` (one posture
            per value; a single value gives a one-posture NLP).
    """
    start = time.perf_counter()
    robot = load_robot(problem.robot)
    problem = resolve_feet(problem, robot)  # zmp.foot_edges / foot_width from the robot's feet where not given
    coordination = build_coordination(robot, problem.joints)
    q_default = np.array([robot.q_default[j.idx_q] for j in coordination.joints])
    synergy = synergies.setup(coordination, problem, q_default)
    coordination = coordination if synergy is None else synergy.coordination  # C0 = P B0, learned
    if samples is not None and problem.variant != "pointwise":
        raise ValueError("samples= is only meaningful for the pointwise variant")
    hands = list(problem.robot.hands)
    kin = SymbolicKinematics(robot, coordination.joints, hands)
    _check_values(problem, kin.mass)

    surface_nlp = problem.dims == 2
    if surface_nlp:
        basis = surface.surface_basis(problem)
        cost_s, constraint_s = surface.surface_samples(problem)
    else:
        n_basis = problem.basis_size if samples is None else len(samples)
        basis = Basis(problem.basis_kind, n_basis, problem.basis.rbf_width)
        cost_s = uniform_samples(problem.manifold_samples) if samples is None else np.asarray(samples, dtype=float)
        # the lookup table: constraints at its own entries only
        constraint_s = cost_s if problem.variant == "pointwise" else uniform_samples(problem.sampling.constraint_samples)
    grid = samples_mod.gather(cost_s, constraint_s)
    all_s = grid.points

    r, n = coordination.matrix.shape[1], basis.n
    weights_sym = ca.MX.sym("w", r * n)
    w = ca.reshape(weights_sym, r, n)
    if surface_nlp:
        lifted = problem.solver.lifted
        lift = samples_mod.lift_tensor(w, basis, all_s, list(coordination.coordinates), lifted)
    else:
        lifted = problem.solver.lifted and not (basis.kind == "table" and n == len(all_s))
        lift = samples_mod.lift_direct(w, basis(all_s), all_s, list(coordination.coordinates), lifted)
    cm = ca.DM(coordination.matrix) if synergy is None else synergy.c_expr  # C = P B is an expression of B
    q_samples = ca.mtimes(cm, lift.coordinates)  # d x N

    # Parameters: the problem's numbers, passed at solve time ----------------
    n_force = problem.force_samples
    profiles = params.uses_profile_weights(problem)
    if profiles and not np.allclose(cost_s, np.linspace(0.0, 1.0, problem.manifold_samples)):
        raise ValueError("the profiles force model needs the conditional cost's uniform s samples")
    layout = params.layout(n_force, len(all_s), len(cost_s) * n_force if profiles else 0, surface=surface_nlp)
    p_sym = ca.MX.sym("p", layout.size)

    x_default = _default_coordinates(robot, coordination, n)
    grid_kind = terms_mod.SamplesSurface if surface_nlp else terms_mod.Samples1D
    nlp = grid_kind(
        problem=problem, kinematics=kin, coordination=coordination, basis=basis, grid=grid, cost_points=cost_s,
        constraint_points=constraint_s, w_sym=weights_sym, w=w, cm=cm, q=q_samples,
        at=samples_mod.kinematics_at(kin, q_samples, len(hands)), lift=lift.block, layout=layout, p=p_sym,
        lifted=lifted, fill_inputs=[weights_sym] + ([synergy.b] if synergy else []), synergy=synergy,
        x_default=x_default, bounds=_bounds(problem, coordination, n, len(grid.con_idx)),
        # the robot's own default posture (not its projection onto the range of C)
        hand_defaults=kin.frame_position(q_default))

    # The terms: variables, cost and constraint rows in their order -------------
    x = weights_sym if lift.variables is None else ca.vertcat(weights_sym, lift.variables)
    f_base = f_solver = None
    named = []
    for term in terms_mod.problem_terms(problem):
        extra = term.variables(nlp)
        if extra is not None:
            x = ca.vertcat(x, extra)
        cost = term.cost(nlp)
        if cost is not None and term.objective:
            f_base = cost if f_base is None else f_base + cost
        elif cost is not None:
            f_solver = cost if f_solver is None else f_solver + cost
        named.extend(term.constraints(nlp))
    f = f_base if f_solver is None else f_base + f_solver  # f_base: the paper's cost, without solver-side terms
    rows_of = samples_mod.assemble(named)
    motion = nlp.motion() if "motion" in nlp._cache else None

    lbx, ubx = nlp.bounds["x"]
    n_lift = x.numel() - r * n
    lift_extra = motion["fill"] if motion is not None else None
    b0 = [synergy.b0.ravel(order="F")] if synergy is not None else []
    x0 = _initial_guess(x_default, lbx, ubx, lift.basis_rows, n, r, lift_extra, b0)
    lbx = np.concatenate([lbx, np.full(n_lift, -np.inf)])
    ubx = np.concatenate([ubx, np.full(n_lift, np.inf)])
    variables = [synergy.variable(x.numel())] if synergy is not None else []
    if variables:  # B: after the lifted variables, the first of the user variables
        x = ca.vertcat(x, synergy.b)
        lbx, ubx, x0 = (np.concatenate([a, variables[0][k]]) for a, k in ((lbx, "lower"), (ubx, "upper"), (x0, "x0")))
    values = params.parameter_values(problem, all_s)
    return ManifoldNLP(
        problem=problem, robot=robot, coordination=coordination, basis=basis, kinematics=kin,
        x=x, f=f, **rows_of, lbx=lbx, ubx=ubx, x0=x0,
        cost_samples=cost_s, constraint_samples=constraint_s, force_samples=nlp.force_fraction * problem.force.f_max,
        force_weights=values["cost.force_weights"], hand_defaults=nlp.hand_defaults, lift_basis=lift.basis_rows,
        lift_extra=lift_extra,
        expressions={k: motion[k] for k in ("com_x_velocity", "com_x_acceleration")} if motion else {},
        w_sym=weights_sym, f_base=f_base, p=p_sym, layout=layout, sample_s=all_s, p_value=layout.vector(values),
        x_default=x_default, structure=params.structure_key(problem), synergy=synergy, user_variables=variables,
        build_time=time.perf_counter() - start)


def _default_coordinates(robot: Robot, coordination: Coordination, n: int) -> np.ndarray:
    """The robot's default posture in the coordinates of C, at each of the `n` control points."""
    q_active = np.array([robot.q_default[j.idx_q] for j in coordination.joints])
    return np.tile(coordination.coordinate_values(q_active), n)


def _initial_guess(x_default, lbx, ubx, phi, n: int, r: int, lift_extra=None, b0=()) -> np.ndarray:
    """The default posture at every control point (clipped to the bounds), lifted part consistent
    (b0: the initial B of learned synergies, which the conditional cost's lifted part depends on)."""
    w0 = np.clip(x_default, lbx, ubx)
    parts = [w0]
    if phi is not None:
        parts.append((w0.reshape(n, r).T @ phi.T).T.ravel())
    if lift_extra is not None:
        parts.append(np.array(lift_extra(w0, *b0)).ravel())
    return np.concatenate(parts)
