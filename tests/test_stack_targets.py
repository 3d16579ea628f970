"""Issue 10's targets through the driver (``qpcom.driver.solve``, default settings).

Three-level stacks (effector, CoM, posture) and random trees with two held points, over
hypothesis-drawn trees, goals and methods: every solve converges, is stationary (SPEC
section 7 and the lexicographic measure of ``qpcom.methods.sqp``), keeps the joint limits,
and never lets a higher level rise above ``max(its start error, HELD_RTOL × reach)`` — at
the end and after every step (``SolveResult.level_errors``); intermediate postures stay
inside the limits (the driver is deterministic, so ``max_iters=k`` stops the same run
after ``k`` steps). Also the arm20-fixed-end goals where the raw
``cic-active`` let the tip drift by up to 1e-3, replayed with the default finish.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import random_posture, random_tree
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import HELD_RTOL, LIMIT_SLACK, POSITION_ATOL, STATIONARITY

from qpcom.driver import solve
from qpcom.harness import tables
from qpcom.harness.compare import compare
from qpcom.harness.records import Comparison
from qpcom.methods.sqp import stack_stationarity
from qpcom.optimality import stationarity_levels
from qpcom.scenarios import SPEC_FIXED_END_Q0_DEG, Scenario, arm20_fixed_end, scenario
from qpcom.tasks import CoMTask, EffectorTask, PostureTask, Task, check_tasks

SEEDS = st.integers(0, 2**32 - 1)
ROUTES = st.sampled_from(
    [("cic-active", {}), ("qp", {"backend": "proxsuite"}), ("qp", {"backend": "daqp"})]
    + [("qp", {"backend": "osqp"})]
)
TARGETS = settings(max_examples=30, deadline=None, derandomize=True)
PREFIXES = (1, 2, 3, 5, 8, 13)
"""Step counts at which the intermediate postures are checked against the limits."""

# arm20-fixed-end goals (scenario start: the first four; SPEC start: the last three) where
# ``cic-active`` with ``finish=None`` ended ``stalled`` with the tip 1e-4 to 1.1e-3 away
# (the far, near and concave goals of comparisons/bench_stacks.py).
DRIFTED = {
    "scenario": [
        (-0.4421188753221751, 0.5308339857108478),
        (-0.560781663154849, -0.2656771467718684),
        (-0.38548673359555286, -0.6369104481666621),
        (0.4165739684253381, -0.12313596104134433),
    ],
    "spec": [
        (-0.5575883848305792, -0.24154291910243395),
        (-0.38373356467662567, -0.6097264085588041),
        (-0.08221493322263784, -0.8833522393663994),
    ],
}


def _fixed_end(which: str) -> Scenario:
    return (
        scenario("arm20-fixed-end")
        if which == "scenario"
        else arm20_fixed_end(SPEC_FIXED_END_Q0_DEG)
    )


def _held(model, tasks: list[Task], q) -> list[float]:
    """``|e_h|`` of every level above the last task level (posture excluded)."""
    levels, _ = check_tasks(model, tasks)
    fr = model.frames(q)
    return [float(np.linalg.norm(t.error(model, fr))) for t in levels[:-1]]


def _check_targets(model, tasks: list[Task], q0, method: str, options: dict) -> None:
    """Converged, stationary, inside the limits, no held level ever above its bound."""
    bound = [max(h, HELD_RTOL * model.reach) for h in _held(model, tasks, q0)]
    res = solve(model, tasks, q0, method, **options)
    assert res.converged, (res.status, res.max_stationarity, res.iterations)
    q = res.q
    assert np.all(q >= model.lower - LIMIT_SLACK) and np.all(q <= model.upper + LIMIT_SLACK)
    levels, _ = check_tasks(model, tasks)
    fr = model.frames(q)
    spec = stationarity_levels(
        [t.jacobian(model, fr) for t in levels],
        [t.error(model, fr) for t in levels],
        q,
        model.lower,
        model.upper,
    )
    assert max(spec) <= STATIONARITY, spec
    assert max(stack_stationarity(model, levels, q, STATIONARITY)) <= STATIONARITY
    for now, b in zip(_held(model, tasks, q), bound):
        assert now <= b, (now, b)
    # every step: the driver's record of each level's error norm (start, then each step)
    history = res.level_errors
    assert history.shape == (res.iterations + 1, len(levels))
    np.testing.assert_allclose(history[0, :-1], _held(model, tasks, q0), rtol=0, atol=0)
    assert np.all(history[:, :-1] <= np.asarray(bound)), history[:, :-1].max(axis=0)
    for k in PREFIXES:  # intermediate postures inside the limits
        if k >= res.iterations:
            break
        qk = solve(model, tasks, q0, method, **{**options, "max_iters": k}).q
        assert np.all(qk >= model.lower - LIMIT_SLACK) and np.all(qk <= model.upper + LIMIT_SLACK)


def _leaves(model) -> list[int]:
    children = {int(p) for p in model.parents if p >= 0}
    return [i for i in range(model.n) if i not in children]


@TARGETS
@given(SEEDS, st.integers(5, 14), st.floats(0.05, 1.0), ROUTES)
def test_random_trees_two_held_points(seed, n, reach_share, route):
    rng = np.random.default_rng(seed)
    model = random_tree(rng, n)
    q0 = np.clip(0.3 * random_posture(rng, model), model.lower, model.upper)
    leaves = _leaves(model)
    b1 = leaves[-1]
    b2 = leaves[0] if len(leaves) > 1 else n // 2
    step = rng.normal(size=2)
    step *= reach_share * float(model.reach) / np.linalg.norm(step)
    tasks: list[Task] = [
        EffectorTask(model.effector(q0, b1), body=b1),
        EffectorTask(model.effector(q0, b2), body=b2),
        CoMTask(model.com(q0) + step),
    ]
    method, options = route
    _check_targets(model, tasks, q0, method, options)


@TARGETS
@given(SEEDS, st.sampled_from(["scenario", "spec"]), st.floats(0.0, 1.0), ROUTES)
def test_fixed_end_effector_com_posture(seed, which, reach_share, route):
    """arm20-fixed-end with a posture level: CoM goals from near (reachable) to far."""
    sc = _fixed_end(which)
    m = sc.model
    rng = np.random.default_rng(seed)
    step = rng.normal(size=2)
    step *= reach_share * float(m.reach) / np.linalg.norm(step)
    tasks = sc.with_com_goal(m.com(sc.q0) + step) + [PostureTask(rng.uniform(m.lower, m.upper))]
    method, options = route
    _check_targets(m, tasks, sc.q0, method, {**sc.solve_options, **options})


@TARGETS
@given(SEEDS, st.integers(5, 14), st.floats(0.0, 1.0), ROUTES)
def test_random_trees_effector_com_posture(seed, n, reach_share, route):
    rng = np.random.default_rng(seed)
    model = random_tree(rng, n)
    q0 = np.clip(0.3 * random_posture(rng, model), model.lower, model.upper)
    b = _leaves(model)[-1]
    step = rng.normal(size=2)
    step *= reach_share * float(model.reach) / np.linalg.norm(step)
    rest = np.clip(random_posture(rng, model), model.lower, model.upper)
    tasks: list[Task] = [
        EffectorTask(model.effector(q0, b), body=b),
        CoMTask(model.com(q0) + step),
        PostureTask(rest),
    ]
    method, options = route
    _check_targets(model, tasks, q0, method, options)


def test_posture_level_is_minimised_where_the_com_goal_is_reached():
    """The finish takes the posture level as the stack's last level: with the CoM goal
    reached, the solve goes on until the posture is stationary on the held manifold."""
    sc = scenario("arm20-fixed-end")
    m = sc.model
    rng = np.random.default_rng(0)
    goal = m.com(sc.q0) + np.array([0.006, -0.008])  # reachable: the CoM level ends at 0
    tasks = sc.with_com_goal(goal) + [PostureTask(rng.uniform(m.lower, m.upper))]
    res = solve(m, tasks, sc.q0, **sc.solve_options)
    assert res.converged and np.linalg.norm(res.errors[1]) <= POSITION_ATOL
    assert max(stack_stationarity(m, tasks, res.q, STATIONARITY)) <= STATIONARITY


@pytest.mark.parametrize(("which", "goal"), [(w, g) for w, goals in DRIFTED.items() for g in goals])
def test_goals_where_cic_active_drifted_hold_the_tip(which, goal):
    sc = _fixed_end(which)
    m = sc.model
    tasks = sc.with_com_goal(np.array(goal))
    res = solve(m, tasks, sc.q0, "cic-active", **sc.solve_options)
    assert res.converged and res.finish == "newton"
    assert np.linalg.norm(res.errors[0]) <= HELD_RTOL * m.reach
    assert res.max_stationarity <= STATIONARITY
    _check_targets(m, tasks, sc.q0, "cic-active", dict(sc.solve_options))


def test_compare_reports_the_held_levels():
    cmp = compare(
        scenarios=["arm20-fixed-end"], methods=["cic-active"], goals=4, finishes=["newton"]
    )
    reach = float(cmp.scenarios["arm20-fixed-end"].model.reach)
    for r in cmp.points:
        assert r.held_error == r.level_errors[0] <= HELD_RTOL * reach
    (o,) = cmp.outlines
    assert o.held_error_worst == max(r.held_error for r in cmp.points)
    loaded = Comparison.from_dict(json.loads(tables.json_text(tables.json_doc(cmp))))
    assert [r.held_error for r in loaded.points] == [r.held_error for r in cmp.points]
    assert "Held levels" in tables.tables_markdown(cmp)
    single = compare(scenarios=["arm3"], methods=["cic-active"], goals=3, finishes=["newton"])
    assert all(r.held_error == 0.0 for r in single.points)
    assert "Held levels" not in tables.tables_markdown(single)


@pytest.mark.parametrize("name", ["arm3", "arm20", "arm20-fixed-end"])
@pytest.mark.parametrize("method", ["cic-active", "qp"])
def test_a_posture_level_ends_stationary_near_and_far(name, method):
    """Random rest postures, CoM goals from reachable to far out: every solve converges
    with every level stationary, the posture level included (the finish minimises it on
    the manifold the task levels hold, or finds it stationary where they leave no room)."""
    sc = scenario(name)
    m = sc.model
    rng = np.random.default_rng(len(name))
    c0 = m.com(sc.q0)
    for radius in (0.05, 0.3, 2.0):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        goal = c0 + radius * m.reach * np.array([np.cos(angle), np.sin(angle)])
        tasks = sc.with_com_goal(goal) + [PostureTask(rng.uniform(m.lower, m.upper))]
        res = solve(m, tasks, sc.q0, method, **sc.solve_options)
        assert res.converged, (radius, res.status)
        assert max(stack_stationarity(m, tasks, res.q, STATIONARITY)) <= STATIONARITY


def test_a_posture_level_on_a_figure_without_second_derivatives_converges():
    """No analytic curvature (a SphericalZYX joint): the finish takes no step, so the
    posture level stays out of its convergence test and the CoM level converges."""
    pin = pytest.importorskip("pinocchio")
    from test_robot_hessians import joint_chain

    robot = joint_chain(
        [pin.JointModelRX(), pin.JointModelSphericalZYX(), pin.JointModelRY(), pin.JointModelRZ()],
        seed=3,
    )
    assert not robot.analytic_curvature
    x0 = np.full(robot.nv, 0.2)
    rest = np.full(robot.nv, -0.3)
    res = solve(robot, [CoMTask(robot.com(x0) + 0.05), PostureTask(rest)], x0)
    assert res.converged, res.status
    assert np.linalg.norm(res.errors[0]) <= POSITION_ATOL


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, 1e-6, 1e-3, 1e3]))
def test_the_convergence_test_stops_at_the_first_level_above_tol(seed, stop):
    """``stop_above`` ends the list at the first level above it; the values are the full
    list's (the driver's test reads only whether some level is above ``tol``)."""
    rng = np.random.default_rng(seed)
    model = random_tree(rng, int(rng.integers(3, 9)))
    q = random_posture(rng, model)
    fr = model.frames(q)
    tasks = [CoMTask(model.com(q) + rng.normal(0, 0.1, 2)),
             EffectorTask(rng.normal(0, 1, 2), body=int(rng.integers(model.n))),
             EffectorTask(rng.normal(0, 1, 2), body=int(rng.integers(model.n)))]  # fmt: skip
    evals = [t.evaluate(model, fr) for t in tasks]
    args = ([J for _, J in evals], [e for e, _ in evals], q, model.lower, model.upper)
    full = stationarity_levels(*args)
    part = stationarity_levels(*args, stop_above=stop)
    assert part == full[: len(part)]
    above = [k for k, v in enumerate(full) if v > stop]
    assert len(part) == (above[0] + 1 if above else len(full))
