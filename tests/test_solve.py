"""The step driver: keyword semantics, convergence, results, stacks, scenarios."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import (
    EXACT_ATOL,
    FAR_GOAL_STEPS,
    FINISH_RAW_ANGLE_ATOL,
    HELD_RTOL,
    POSITION_ATOL,
    STATIONARITY,
)

import qpcom
from qpcom.methods.cic import CIC_VARIANTS
from qpcom.optimality import stationarity_floor
from qpcom.scenarios import custom_scenario
from qpcom.validation import MAX_COORDINATE


@pytest.fixture
def arm20():
    return qpcom.scenario("arm20")


def test_max_iters_one_performs_exactly_one_step(arm20):
    res = qpcom.solve(arm20.model, arm20.with_com_goal([0.2, 0.3]), arm20.q0, max_iters=1)
    assert res.iterations == 1
    assert res.passes.shape == (1,) and res.step_seconds.shape == (1,)
    assert not np.array_equal(res.q, arm20.q0)


def test_undamped_first_step_is_eq8(arm20):
    """damping=0: one raw step from a bent posture is J⁺ clamp(Δx) with the undamped J⁺."""
    q0 = np.full(20, np.radians(2.0))
    goal = arm20.model.com(q0) + np.array([0.0, 0.01])
    res = qpcom.solve(
        arm20.model,
        [qpcom.CoMTask(goal)],
        q0,
        damping=0.0,
        max_iters=1,
        finish=None,
        safeguard=None,
    )
    J = arm20.model.com_jacobian(q0)
    np.testing.assert_allclose(
        res.q - q0, np.linalg.pinv(J) @ (goal - arm20.model.com(q0)), atol=EXACT_ATOL
    )


def test_tol_zero_runs_every_step(arm20):
    res = qpcom.solve(arm20.model, arm20.with_com_goal([0.3, 0.1]), arm20.q0, tol=0.0, max_iters=25)
    assert res.iterations == 25
    assert res.status is qpcom.Status.MAX_ITERS


@pytest.mark.parametrize("method", CIC_VARIANTS)
def test_reachable_goals_are_reached_and_the_error_falls(method):
    """Fig. 2: the CoM of chain16 reaches each successive goal, the error never rising."""
    sc = qpcom.scenario("chain16")
    q = sc.q0
    for goal in sc.goals:
        errors = []
        for _ in range(200):
            res = qpcom.solve(sc.model, sc.with_com_goal(goal), q, method=method, max_iters=1)
            errors.append(np.linalg.norm(res.errors[0]))
            q = res.q
            if res.max_stationarity <= STATIONARITY and errors[-1] <= POSITION_ATOL:
                break
        assert errors[-1] <= POSITION_ATOL
        assert np.all(np.diff(errors) <= 0.0)


def test_result_reports_limits_errors_and_timings(arm20):
    goal = np.array([0.1, 0.45])
    res = qpcom.solve(arm20.model, arm20.with_com_goal(goal), arm20.q0)
    np.testing.assert_array_equal(res.limits, arm20.model.limit_state(res.q))
    np.testing.assert_allclose(res.errors[0], goal - arm20.model.com(res.q), atol=EXACT_ATOL)
    assert res.converged and res.max_stationarity <= STATIONARITY
    assert res.passes.shape == (res.iterations,) and res.step_seconds.shape == (res.iterations,)
    assert 0 <= res.newton_steps <= res.iterations
    assert res.seconds >= res.step_seconds.sum()
    assert set(res.at_limits.values()) <= {"Min", "Max"}
    assert res.settings["finish"] == "newton"


def test_fixed_end_keeps_the_effector_while_the_com_moves():
    """First priority holds the tip; the CoM moves towards its goal in the null space. The
    tip drifts only by the second-order effect of the steps, which the next steps correct."""
    sc = qpcom.scenario("arm20-fixed-end")
    tip0 = sc.model.effector(sc.q0)
    com0 = sc.model.com(sc.q0)
    goal = com0 + np.array([0.0, 0.3])
    res = qpcom.solve(
        sc.model,
        sc.with_com_goal(goal),
        sc.q0,
        method="cic-active",
        max_iters=300,
        **sc.solve_options,
    )
    assert res.finish == "newton" and res.newton_steps > 0  # the stack's SQP finish
    assert res.converged and res.max_stationarity <= STATIONARITY
    # The held level holds to rounding at the end (issue 10: <= 1e-12 x reach).
    assert np.linalg.norm(sc.model.effector(res.q) - tip0) <= HELD_RTOL * sc.model.reach
    assert np.linalg.norm(sc.model.com(res.q) - goal) < np.linalg.norm(com0 - goal) - 0.05
    raw = qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0, method="cic-active",
                      max_iters=300, **{**sc.solve_options, "finish": None})  # fmt: skip
    step = sc.solve_options["max_step"]
    assert np.linalg.norm(sc.model.effector(raw.q) - tip0) < step**2


def test_posture_task_moves_only_in_the_null_space(arm20):
    q0 = np.full(20, np.radians(3.0))
    goal = arm20.model.com(q0)  # already there: the posture task may move, the CoM may not
    # (the posture level is not part of the convergence test, hence tol=0: take the step)
    rest = np.zeros(20)
    res = qpcom.solve(
        arm20.model,
        [qpcom.CoMTask(goal), qpcom.PostureTask(rest, gain=0.5)],
        q0,
        max_iters=1,
        finish=None,
        damping=0.0,
        tol=0.0,
    )
    J = arm20.model.com_jacobian(q0)
    dq = res.q - q0
    np.testing.assert_allclose(J @ dq, 0.0, atol=EXACT_ATOL)
    assert np.linalg.norm(res.q - rest) < np.linalg.norm(q0 - rest)


def test_printed_and_optimal_cascades_agree_on_a_single_level(arm20):
    tasks = arm20.with_com_goal([0.2, 0.35])
    a = qpcom.solve(arm20.model, tasks, arm20.q0, cascade="printed", max_iters=3, finish=None)
    b = qpcom.solve(arm20.model, tasks, arm20.q0, cascade="optimal", max_iters=3, finish=None)
    np.testing.assert_allclose(a.q, b.q, atol=EXACT_ATOL)


def test_user_built_chain_and_tree_solve():
    model = qpcom.PlanarTree(
        [-1, 0, 0, 1],
        [1.0, 0.6, 0.6, 0.4],
        [2.0, 1.0, 1.0, 0.5],
        np.radians([-45, -60, -60, -90]),
        np.radians([45, 60, 60, 90]),
        point_masses=[(3, (0.4, 0.0), 0.7)],
    )
    sc = custom_scenario(model)
    res = qpcom.solve(sc.model, sc.with_com_goal([3.0, 2.0]), sc.q0)
    assert res.converged and res.max_stationarity <= STATIONARITY


def test_the_finish_steps_aside_on_very_large_figures():
    from qpcom.methods.newton import MAX_JOINTS

    n = MAX_JOINTS + 1
    L = np.full(n, 1.0 / n)
    lim = np.full(n, np.radians(5.0))
    model = qpcom.PlanarChain(L, L.copy(), -lim, lim)
    goal = [0.2, 0.6]
    with pytest.warns(qpcom.errors.QpcomWarning, match="newton not applied"):
        res = qpcom.solve(model, [qpcom.CoMTask(goal)], np.zeros(n), max_iters=5)
    assert res.newton_steps == 0
    assert res.finish.startswith(f"newton not applied: {n} joints")
    with pytest.warns(qpcom.errors.QpcomWarning, match="newton not applied"):
        out = qpcom.solve_batch(model, [goal], np.zeros(n), max_iters=5)
    assert out.newton_steps[0] == 0
    assert out.result(0).finish == res.finish
    np.testing.assert_allclose(out.q[0], res.q, atol=1e-12)


def test_a_qp_result_names_the_back_end_it_used():
    sc = qpcom.scenario("arm3")
    res = qpcom.solve(sc.model, [qpcom.CoMTask([1.0, 2.5])], sc.q0, method="qp")
    assert res.backend == "proxsuite"
    assert res.settings["qp"] == {"backend": "proxsuite", "formulation": "prioritized",
                                  "tolerance": "default"}  # fmt: skip
    raw = qpcom.solve(sc.model, [qpcom.CoMTask([1.0, 2.5])], sc.q0)
    assert raw.backend is None and "qp" not in raw.settings


def _steps(model, tasks, q0, count, **options):
    """The postures after 1, 2, …, ``count`` steps (solves with that step budget)."""
    return [qpcom.solve(model, tasks, q0, max_iters=k, **options) for k in range(1, count + 1)]


@pytest.mark.parametrize("scenario", ["arm20", "arm20-fixed-end"])
def test_the_finish_keeps_the_joint_step_bound(scenario):
    """``max_joint_step`` bounds every step, the finish's too: the Newton and SQP steps
    moved joints by up to 0.37 rad with a bound of 1e-3 (a Talos probe); here 0.02 rad,
    and the finish still takes its steps (and the solve converges)."""
    sc = qpcom.scenario(scenario)
    tasks = sc.with_com_goal(np.array([0.3, 0.9]))
    bound = 0.02
    runs = _steps(sc.model, tasks, sc.q0, 40, max_joint_step=bound)
    postures = [sc.q0] + [r.q for r in runs]
    moves = [float(np.abs(b - a).max()) for a, b in zip(postures, postures[1:])]
    assert max(moves) <= bound * (1 + EXACT_ATOL)
    assert runs[-1].newton_steps > 0
    assert qpcom.solve(sc.model, tasks, sc.q0, max_joint_step=bound).converged


def _at_the_floor(model, task, result) -> bool:
    """Whether the stationarity is at most the rounding floor of the result's posture."""
    fr = model.frames(result.q)
    e, J = task.evaluate(model, fr)
    return max(result.stationarity) <= stationarity_floor([J], [e])


@pytest.mark.parametrize("distance", [1e6, 1e10])
def test_far_goals_converge_at_the_rounding_of_their_stationarity(distance):
    """A goal kilometres away: the steps reach the border, but ``|Jᵀe|`` carries a
    rounding of ``ε |J| |e|`` above ``tol``, and the solve ran to ``max_iters``; the
    test now counts that rounding floor (the batched mode too)."""
    sc = qpcom.scenario("arm20")
    goal = np.array([1.0, 0.3]) * distance
    far = qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0)
    assert far.converged and far.iterations < FAR_GOAL_STEPS
    assert _at_the_floor(sc.model, qpcom.CoMTask(goal), far)
    batch = qpcom.solve_batch(sc.model, [goal], sc.q0)
    assert batch.status[0] == "converged"
    np.testing.assert_allclose(batch.q[0], far.q, rtol=0, atol=POSITION_ATOL)


def test_a_far_goal_on_a_stack_converges():
    """The same on arm20 with its end held (the stack's finish)."""
    sc = qpcom.scenario("arm20-fixed-end")
    far = qpcom.solve(sc.model, sc.with_com_goal(np.array([0.3, 1.0]) * 1e7), sc.q0)
    assert far.converged and far.iterations < FAR_GOAL_STEPS
    assert max(far.level_errors[-1][:-1]) <= HELD_RTOL * sc.model.reach


def test_the_rounding_floor_of_a_large_figure_at_the_largest_goal_is_finite():
    """20 links of 500 m and a goal at MAX_COORDINATE: the floor was built from the
    product of the squares of |J| and |e|, which overflowed to inf, and the solve (and
    the batch) "converged" at its start without a step."""
    n = 20
    model = qpcom.PlanarChain(np.full(n, 500.0), np.full(n, 1.0 / n), np.full(n, -1.5),
                              np.full(n, 1.5))  # fmt: skip
    q0 = np.full(n, 0.1)
    goal = np.full(2, MAX_COORDINATE)
    r = qpcom.solve(model, [qpcom.CoMTask(goal)], q0, max_iters=5)
    assert r.status is qpcom.Status.MAX_ITERS and np.abs(r.q - q0).max() > 0.0
    batch = qpcom.solve_batch(model, [goal], q0, max_iters=5)
    assert batch.status[0] == "max_iters"


def test_a_stack_far_goal_reports_finite_stationarity_at_every_level():
    """A CoM goal out of reach above an effector level: the reported stationarity of
    the level below was classified with tol, not with the test's floor, and came out
    inf for a solve reported converged."""
    sc = qpcom.scenario("arm20")
    for distance in (1e6, 1e8):
        tasks = [qpcom.CoMTask(np.array([1.0, 0.3]) * distance),
                 qpcom.EffectorTask(np.array([0.2, 0.5]), body=10)]  # fmt: skip
        r = qpcom.solve(sc.model, tasks, sc.q0, max_iters=300)
        assert r.converged and np.all(np.isfinite(r.stationarity))


def test_the_finish_never_turns_a_joint_by_more_than_half_a_turn():
    """two-link, its elbow unlimited: one Newton step turned it by 44 rad (seven turns)
    to the angle the raw steps reach at -1.94 rad; a finish step is at most π a joint."""
    sc = qpcom.scenario("two-link")
    runs = _steps(sc.model, sc.tasks, sc.q0, 21)
    postures = [sc.q0] + [r.q for r in runs]
    assert max(float(np.abs(b - a).max()) for a, b in zip(postures, postures[1:])) <= np.pi
    finished, raw = runs[-1], qpcom.solve(sc.model, sc.tasks, sc.q0, finish=None)
    assert finished.converged and finished.newton_steps > 0 and raw.converged
    np.testing.assert_allclose(finished.q, raw.q, rtol=0, atol=FINISH_RAW_ANGLE_ATOL)


def test_the_finish_bound_leaves_joints_the_box_stops_alone():
    """The finish's joint step bound scales a direction only by the joints with more room
    than the bound: a Newton step whose large components the box clips anyway (arm20's
    ±10° joints) is the unbounded one, so the solve takes the same steps as without it."""
    sc = qpcom.scenario("arm20")
    tasks = sc.with_com_goal(np.array([0.3, 0.9]))
    bound = float(np.max(sc.model.upper - sc.model.lower))  # more than any joint's room
    a = qpcom.solve(sc.model, tasks, sc.q0)
    b = qpcom.solve(sc.model, tasks, sc.q0, max_joint_step=bound)
    assert a.iterations == b.iterations and a.newton_steps == b.newton_steps > 0
    np.testing.assert_array_equal(a.q, b.q)
