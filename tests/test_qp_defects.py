"""QP layer defects of issue 12 (items 2 and 3): infinite bounds in the polish, back ends
that raise or answer garbage, NaN residuals, a failing posture level."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import random_posture, random_tree
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import EXACT_ATOL

import qpcom
from qpcom.methods import step_solver
from qpcom.methods.qp import make_qp_solver
from qpcom.methods.qp.backends import PRESETS, installed_backends, make_backend
from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer
from qpcom.methods.qp.formulations import QPStepSolver
from qpcom.methods.qp.levels import Certificate, accept, certify, refine_active_set, solve_level
from qpcom.problem import StepProblem

HAVE_DAQP = "daqp" in installed_backends()


def _routes():
    """(backend, formulation) for every installed back end and formulation it has."""
    out = [(b, f) for b in installed_backends() for f in ("prioritized", "weighted")]
    if HAVE_DAQP:
        out.append(("daqp", "hierarchical"))
    return out


# ---------------------------------------------------------------- item 2: infinite bounds


def _infinite_bound_chain():
    inf = np.inf
    model = qpcom.PlanarChain([0, 1, 0.05244783366812932], [0, 0, 1], [0, 0, -inf], [0, inf, 0])
    tasks = [qpcom.CoMTask([1.10524478, -0.02622392]), qpcom.PostureTask([0, 0, 0])]
    return model, tasks, np.array([0.0, 0.0, -np.pi / 2])


@pytest.mark.parametrize(("backend", "formulation"), _routes())
def test_infinite_bounds_never_crash_the_qp_path(backend, formulation):
    """Issue 12 item 2: the reproducer raised scipy's ValueError (ProxSuite, the default)."""
    model, tasks, q0 = _infinite_bound_chain()
    r = qpcom.solve(model, tasks, q0, "qp", backend=backend, formulation=formulation)
    assert isinstance(r.status, qpcom.Status)
    assert np.all(np.isfinite(r.q))
    if r.status is qpcom.Status.FAILED:
        assert r.info["reason"]
    else:
        # the CoM of this chain can reach the goal: every route that does not fail does
        ref = qpcom.solve(model, tasks, q0, "cic-active")
        np.testing.assert_allclose(r.q, ref.q, atol=1e-6)


@pytest.mark.parametrize("box", [True, False])
def test_polish_never_takes_an_infinite_bound_as_active(box):
    """A first-order solver stopped short of the optimum ``y = (1, 3)`` (row 0 on its upper
    bound) with both multipliers pointing clearly outward, one of them on a row whose upper
    bound is infinite: the polish's last candidate set takes row 0 only, and is kept (an
    infinite bound taken as active gave NaN, or scipy's ValueError on general rows)."""
    C = None if box else np.array([[1.0, 0.0], [1.0, 1.0]])
    level = LevelQP(np.eye(2), -np.array([2.0, 3.0]), C, -np.ones(2), np.array([1.0, np.inf]))
    answer = QPAnswer(np.array([0.999, 2.9]), np.array([1.0, 1.0]), False, "stopped early")
    res = accept(level, answer, PRESETS["default"], exact_answers=False)
    assert res.ok and res.accepted == "active set"
    np.testing.assert_allclose(res.y, [1.0, 3.0], atol=1e-15)


# ------------------------------------------------------- item 3: back ends that misbehave


class _Fake(Backend):
    """A back end whose answer is ``make(level)`` (or raises what ``make`` raises)."""

    name = solver = "fake"
    exact_answers = False

    def __init__(self, make):
        super().__init__({})
        self.make = make
        self.calls = 0

    def solve(self, level, slot=0):
        self.calls += 1
        return self.make(level)


def _step_problem(posture: bool = True):
    rng = np.random.default_rng(3)
    model = random_tree(rng, 6, chain=True)
    q = random_posture(rng, model)
    fr = model.frames(q)
    e, J = qpcom.CoMTask(model.com(q) + np.array([0.05, -0.02])).evaluate(model, fr)
    return StepProblem(
        q=q,
        lower=model.lower,
        upper=model.upper,
        jacobians=[J],
        targets=[e],
        weights=[1.0],
        posture=0.1 * -q if posture else None,
        damping=1e-2,
        rank_tol=1e-12,
        max_joint_step=0.05,
    )


def _raise(level):
    raise RuntimeError("solver exploded")


BAD_ANSWERS = {
    "raises": (_raise, "RuntimeError: solver exploded"),
    "None": (lambda level: None, "NoneType"),
    "wrong y shape": (
        lambda level: QPAnswer(np.zeros(level.p + 1), None, True, "ok"),
        "shape",
    ),
    "wrong z shape": (
        lambda level: QPAnswer(np.zeros(level.p), np.zeros(level.rows + 2), True, "ok"),
        "shape",
    ),
    "y not an array": (lambda level: QPAnswer("nonsense", None, True, "ok"), "y"),
}


@pytest.mark.parametrize("bad", list(BAD_ANSWERS))
def test_a_misbehaving_back_end_is_a_failed_level_with_a_reason(bad):
    make, says = BAD_ANSWERS[bad]
    level = LevelQP(np.eye(3), -np.ones(3), None, -np.ones(3), np.ones(3))
    res = solve_level(_Fake(make), level, PRESETS["default"])
    assert not res.ok and not res.solver_solved
    assert says in res.status
    for formulation in ("prioritized", "weighted"):
        sol = QPStepSolver(_Fake(make), formulation)(_step_problem())
        assert not sol.ok
        assert "level 1" in sol.info["reason"] and says in sol.info["reason"]
        np.testing.assert_array_equal(sol.dq, 0.0)


def _direct_routes():
    """(back end, attribute to break) of the direct routes."""
    out = [("proxsuite", "_run"), ("osqp", None)]
    if HAVE_DAQP:
        out.append(("daqp", None))
    return out


@pytest.mark.parametrize(("name", "attr"), _direct_routes())
def test_a_direct_route_that_raises_is_a_failed_solve(monkeypatch, name, attr):
    """Issue 12 item 3: the ProxSuite / OSQP / DAQP fast paths let exceptions escape."""
    import importlib

    module = importlib.import_module(f"qpcom.methods.qp.backends.{name}")
    if name == "proxsuite":
        monkeypatch.setattr(module.ProxSuiteBackend, attr, lambda *a, **k: _raise(None))
    elif name == "osqp":
        monkeypatch.setattr(module.osqp.OSQP, "solve", lambda *a, **k: _raise(None))
    else:
        monkeypatch.setattr(module.daqp, "solve", lambda *a, **k: _raise(None))
    sc = qpcom.scenario("arm3")
    tasks = sc.with_com_goal(sc.model.com(sc.q0) + np.array([0.1, -0.1]))
    r = qpcom.solve(sc.model, tasks, sc.q0, "qp", backend=name)
    assert r.status is qpcom.Status.FAILED
    assert "solver exploded" in r.info["reason"]


@pytest.mark.skipif(not HAVE_DAQP, reason="daqp (optional extra) not installed")
def test_daqp_hierarchy_that_raises_is_a_failed_solve(monkeypatch):
    from qpcom.methods.qp.backends import daqp as daqp_route

    monkeypatch.setattr(daqp_route.DAQPBackend, "solve_hierarchy", lambda *a, **k: _raise(None))
    sc = qpcom.scenario("arm3")
    tasks = sc.with_com_goal(sc.model.com(sc.q0) + np.array([0.1, -0.1]))
    r = qpcom.solve(sc.model, tasks, sc.q0, "qp", backend="daqp", formulation="hierarchical")
    assert r.status is qpcom.Status.FAILED
    assert "solver exploded" in r.info["reason"]


def test_a_nan_residual_is_never_exact():
    assert not Certificate(0.0, np.nan, 0.0, 1.0).exact
    assert not Certificate(np.nan, 0.0, 0.0, 1.0).exact
    assert not Certificate(0.0, 0.0, np.nan, 1.0).exact
    assert not Certificate(0.0, np.nan, 0.0, 1.0).within(PRESETS["raw"])
    level = LevelQP(np.eye(2), -np.ones(2), None, -np.full(2, 2.0), np.full(2, 2.0))
    cert = certify(level, np.ones(2), np.array([np.nan, 0.0]))
    assert not cert.exact and not cert.within(PRESETS["raw"])


@pytest.mark.parametrize("where", ["y", "z"])
def test_a_nan_answer_marked_solved_is_a_failure_that_the_polish_may_repair(where):
    """An active-set solver's NaN answer said "solved": not exact, not kept; the polish
    runs (its certified candidate is kept), and without the polish the level fails."""
    level = LevelQP(np.eye(3), -np.array([2.0, 0.5, -3.0]), None, -np.ones(3), np.ones(3))
    y = np.array([1.0, 0.5, -1.0])
    z = np.array([1.5, 0.0, -2.0])
    if where == "y":
        y[1] = np.nan
    else:
        z[0] = np.nan
    fake = _Fake(lambda level: QPAnswer(y.copy(), z.copy(), True, "exitflag 1"))
    fake.exact_answers = True
    res = solve_level(fake, level, PRESETS["default"])
    assert res.ok and res.polished and not res.solver_solved
    assert "non-finite" in res.status
    np.testing.assert_allclose(res.y, [1.0, 0.5, -1.0], atol=1e-15)
    raw = solve_level(fake, level, PRESETS["raw"])
    assert not raw.ok and "non-finite" in raw.status


@pytest.mark.parametrize("fails", ["raises", "None", "nan"])
def test_a_failing_posture_level_falls_back_to_the_task_step(fails):
    """The posture level is a regulariser: when it fails the step is the task levels'
    step, and the step info says so (issue 12 item 3)."""
    problem = _step_problem()
    real = make_backend("daqp" if HAVE_DAQP else "proxsuite")

    def make(level):
        if level.C is None:  # level 1, the task (box level)
            return real.solve(level)
        if fails == "raises":
            raise RuntimeError("posture exploded")
        if fails == "None":
            return None
        return QPAnswer(np.full(level.p, np.nan), None, True, "exitflag 1")

    fake = _Fake(make)
    sol = QPStepSolver(fake, tolerance="raw")(problem)
    assert sol.ok
    assert "level 2" in sol.info["posture_fallback"]
    assert sol.info["status"] == "solved"
    assert not sol.info["levels"][-1]["ok"]
    no_posture = _step_problem(posture=False)
    ref = make_qp_solver("daqp" if HAVE_DAQP else "proxsuite", tolerance="raw")(no_posture)
    np.testing.assert_allclose(sol.dq, ref.dq, atol=1e-12)


def test_a_failing_task_level_still_fails_the_step():
    problem = _step_problem()
    sol = QPStepSolver(_Fake(_raise))(problem)
    assert not sol.ok and "posture_fallback" not in sol.info


@pytest.mark.parametrize("name", ["proxsuite", "osqp"])
def test_a_call_that_raises_leaves_no_stale_workspace(monkeypatch, name):
    """After a call that raised, the next level of the same shape is solved afresh."""
    be = make_backend(name)
    level = LevelQP(np.eye(3), -np.array([2.0, 0.5, -3.0]), None, -np.ones(3), np.ones(3))
    assert solve_level(be, level, PRESETS["default"]).ok  # the workspace exists
    if name == "proxsuite":
        monkeypatch.setattr(type(be), "_run", lambda *a, **k: _raise(None))
    else:
        monkeypatch.setattr(be._work[0, level.shape_key][0], "solve", lambda *a, **k: _raise(None))
    assert not solve_level(be, level, PRESETS["default"]).ok
    assert (0, level.shape_key) not in be._work
    monkeypatch.undo()
    res = solve_level(be, level, PRESETS["default"])
    assert res.ok
    np.testing.assert_allclose(res.y, [1.0, 0.5, -1.0], atol=1e-12)


def test_a_nan_answer_not_marked_solved_says_non_finite():
    level = LevelQP(np.eye(2), -np.ones(2), None, -np.full(2, 2.0), np.full(2, 2.0))
    answer = QPAnswer(np.array([np.nan, 1.0]), None, False, "max iterations")
    res = accept(level, answer, PRESETS["raw"])
    assert not res.ok and res.status == "max iterations (non-finite answer)"


def test_raw_weighted_stack_steps_are_judged_by_the_weighted_sum():
    """Soft priorities trade the levels: the exact penalty used to refuse the first step."""
    import qpcom

    sc = qpcom.scenario("arm20-fixed-end")
    res = qpcom.solve(sc.model, sc.with_com_goal([0.5, 0.3]), sc.q0, "qp",
                      formulation="weighted", finish=None, **sc.solve_options)  # fmt: skip
    assert res.iterations > 1
    h = res.level_errors
    weighted = 0.5 * (h[:, 0] ** 2 + h[:, 1] ** 2)  # both weights 1
    assert weighted[-1] < weighted[0]
    assert np.all(np.diff(weighted) <= 1e-15 * weighted[:-1])  # the safeguard's merit never rises


# ------------------------------------------------------- undamped levels (λ = 0, H singular)


def _undamped_two_row_level():
    """A box level ``min ½|J y - r|²`` (λ = 0: ``H = JᵀJ`` of rank 2 in 7 unknowns)."""
    rng = np.random.default_rng(4)
    J = rng.normal(size=(2, 7))
    r = np.array([0.3, -0.2])
    H = J.T @ J
    return J, r, LevelQP(H, -(J.T @ r), None, -np.full(7, 0.5), np.full(7, 0.5), (J, r, 0.0, 1e-12))


def test_an_undamped_level_solves_to_the_minimum_norm_minimiser():
    """λ = 0: the exact solve on an empty active set is the pseudo-inverse step ``J⁺ r``,
    certified (an LU solve of the singular ``H`` gave a huge step that no certificate
    accepted, and DAQP's 1e-8-stationary answer then failed the level)."""
    J, r, level = _undamped_two_row_level()
    answer = QPAnswer(np.linalg.pinv(J) @ r + 1e-7, np.zeros(7), True, "slightly off")
    res = accept(level, answer, PRESETS["default"])
    assert res.ok and res.accepted == "active set"
    np.testing.assert_allclose(res.y, np.linalg.pinv(J) @ r, atol=EXACT_ATOL)
    weighted = LevelQP(level.H, level.g, None, level.lo, level.hi)  # no least-squares form
    res = accept(weighted, answer, PRESETS["default"])
    assert res.ok and res.accepted == "active set"
    np.testing.assert_allclose(res.y, np.linalg.pinv(J) @ r, atol=EXACT_ATOL)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 30))
def test_the_active_set_refinement_finds_an_undamped_minimiser(seed, n):
    """λ = 0 with bounds that bind: the primal active-set method's KKT systems are singular
    (an LU solve returned meaningless steps, and no KKT point on 52 of 120 such levels);
    it ends at a certified minimiser."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(2, n))
    r = 3.0 * rng.normal(size=2)  # far: bounds bind
    level = LevelQP(J.T @ J, -(J.T @ r), None, -np.full(n, 0.5), np.full(n, 0.5))
    points = list(refine_active_set(level, np.zeros(n)))
    assert len(points) == 1
    assert certify(level, *points[0]).within(PRESETS["default"])


@pytest.mark.parametrize("formulation", ["prioritized", "weighted"])
def test_undamped_daqp_solves_converge_on_chain16(formulation):
    """damping = 0 on the 16-link chain: DAQP failed 8 of 9 of these goals at the first
    level (its answer's stationarity 3e-8 to 1e-6, and no polished candidate accepted)."""
    if not HAVE_DAQP:
        pytest.skip("daqp not installed")
    sc = qpcom.scenario("chain16")
    for goal in list(sc.goals)[:4]:
        tasks = sc.with_com_goal(goal)
        r = qpcom.solve(sc.model, tasks, sc.q0, "qp", backend="daqp", formulation=formulation,
                        damping=0.0)  # fmt: skip
        assert r.status is qpcom.Status.CONVERGED, r.info.get("reason")


def test_a_step_solver_reused_on_another_figure_forgets_its_warm_sets():
    """A warm active set of one figure tried on another whose bounds there are infinite
    put ±inf in the candidate (numpy's "invalid value" warning; the solver then ran):
    the memory is of one figure, and a problem of another starts without it."""
    rng = np.random.default_rng(0)
    model = random_tree(rng, 6, chain=True)
    q = random_posture(rng, model)
    goal = model.com(q) + rng.normal(0, 3, 2)
    e, J = qpcom.CoMTask(goal).evaluate(model, model.frames(q))
    target = [0.3 * e / np.linalg.norm(e)]
    box = StepProblem(q, model.lower, model.upper, [J], target, [1.0], None, 1e-2, 1e-12,
                      max_joint_step=0.01)  # fmt: skip
    inf = np.full(model.n, np.inf)
    free = StepProblem(q, -inf, inf, [J], target, [1.0], None, 1e-2, 1e-12)
    backend = "daqp" if HAVE_DAQP else "proxsuite"
    step = make_qp_solver(backend)
    clamped = step(box).clamped
    assert np.count_nonzero(clamped < 0) and np.count_nonzero(clamped > 0)  # both sides
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = step(free)
    assert not caught, [str(w.message) for w in caught]
    fresh = make_qp_solver(backend)(free)
    assert got.ok
    np.testing.assert_allclose(got.dq, fresh.dq, rtol=0, atol=EXACT_ATOL)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("route", ["qp", "cic-active"])
def test_a_non_finite_jacobian_in_a_stack_is_a_typed_error(bad, route):
    """A NaN in a level's Jacobian raised numpy's LinAlgError from the null-space SVD; an
    inf made LAPACK's SVD of a 3x7 level never return (the step hung)."""
    n = 7
    q = np.zeros(n)
    J1 = np.ones((3, n))
    J1[0, 0] = bad
    p = StepProblem(q, q - 1, q + 1, [J1, np.ones((1, n))], [np.full(3, 0.1), np.array([0.1])],
                    [1.0, 1.0], None, 1e-2, 1e-12)  # fmt: skip
    step = make_qp_solver() if route == "qp" else step_solver(route)[0]
    with pytest.raises(qpcom.InvalidInputError, match=r"J: expected finite values"):
        step(p)


@pytest.mark.parametrize(("backend", "formulation"), _routes())
def test_non_finite_level_data_fails_the_step_without_calling_the_solver(backend, formulation):
    """A NaN in a one-level problem's Jacobian: ProxSuite ran its whole iteration budget
    (15 s a step, 142 s with the high preset), with numpy's warnings, and the failure
    reported the level's scale as 1. The level now fails at once, scale NaN."""
    n = 4
    q = np.zeros(n)
    J = np.ones((2, n))
    J[0, 1] = np.nan
    p = StepProblem(q, q - 1, q + 1, [J], [np.array([0.1, 0.0])], [1.0], None, 1e-2, 1e-12)
    step = make_qp_solver(backend, formulation)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if formulation == "hierarchical":  # (its damping rows need an SVD of J first)
            with pytest.raises(qpcom.InvalidInputError, match=r"J: expected finite values"):
                step(p)
        else:
            sol = step(p)
            assert not sol.ok and "non-finite" in sol.info["reason"]
    assert not caught, [str(w.message) for w in caught]


@pytest.mark.parametrize(("backend", "formulation"), _routes())
def test_a_problem_without_levels_is_the_zero_step(backend, formulation):
    """No task level and no posture: the prioritized route solved a posture level built
    from posture=None (NaN), for 15 million ProxSuite iterations."""
    q = np.zeros(3)
    p = StepProblem(q, q - 1, q + 1, [], [], [], None, 1e-2, 1e-12)
    sol = make_qp_solver(backend, formulation)(p)
    assert sol.ok
    np.testing.assert_array_equal(sol.dq, np.zeros(3))
