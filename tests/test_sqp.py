"""The SQP finish for task stacks (qpcom.methods.sqp): SPEC section 7, issue 10 item 1.

Stacks: arm20-fixed-end (tip held first, CoM second), random trees with two held points
and a CoM goal, and three-level stacks effector > CoM > posture. The finish is iterated
alone (``finish_loop``), with one raw step of ``qpcom.solve`` where it returns None.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import (
    FD_ATOL,
    FD_RTOL,
    FD_STEP,
    HELD_RTOL,
    LIMIT_SLACK,
    SQP_FAR_GOAL_STEPS,
    SQP_QUADRATIC_RATIO,
    STATIONARITY,
)

import qpcom
from qpcom.errors import InvalidInputError
from qpcom.methods.sqp import (
    HOLD_RTOL,
    finish_loop,
    higher_levels_satisfiable,
    lagrangian_hessian,
    stack_finish_step,
    stack_sqp_step,
    stack_stationarity,
)
from qpcom.optimality import stationarity_levels
from qpcom.region.border import radial_goals
from qpcom.robot import RobotModel
from qpcom.scenarios import (
    SPEC_FIXED_END_Q0_DEG,
    arm20_fixed_end,
    robot_data_dir,
    scenario_from_urdf,
)
from qpcom.tasks import CoMTask, FrameTask, check_tasks

MAX_ITERS = 300


def _fallback(model, tasks, options):
    def step(q):
        return qpcom.solve(model, tasks, q, "cic-active", finish=None, max_iters=1, **options).q

    return step


def _levels(model, tasks):
    levels, posture = check_tasks(model, tasks)
    return levels + ([posture] if posture is not None else [])


def _run(model, tasks, q0, options=None):
    levels = _levels(model, tasks)
    return finish_loop(
        model,
        levels,
        q0,
        _fallback(model, tasks, options or {}),
        tol=STATIONARITY,
        max_iters=MAX_ITERS,
    )


def _held_norms(model, levels, q):
    fr = model.frames(q)
    return [float(np.linalg.norm(t.error(model, fr))) for t in levels[:-1]]


def _check_solution(model, tasks, q, info, held_start):
    levels = _levels(model, tasks)
    assert info["converged"], info["history"][-5:]
    assert np.all(q >= model.lower - LIMIT_SLACK) and np.all(q <= model.upper + LIMIT_SLACK)
    fr = model.frames(q)
    task_levels, _ = check_tasks(model, tasks)
    stats = stationarity_levels(
        [t.jacobian(model, fr) for t in task_levels],
        [t.error(model, fr) for t in task_levels],
        q,
        model.lower,
        model.upper,
    )
    assert max(stats) <= STATIONARITY, stats
    assert max(stack_stationarity(model, levels, q, STATIONARITY)) <= STATIONARITY
    for start, now in zip(held_start, _held_norms(model, levels, q)):
        assert now <= max(start, HELD_RTOL * model.reach), (start, now)


# --- scenarios -------------------------------------------------------------------------


@pytest.fixture(scope="module", params=["scenario", "spec"])
def fixed_end(request):
    sc = qpcom.scenario("arm20-fixed-end")
    if request.param == "spec":
        sc = arm20_fixed_end(SPEC_FIXED_END_Q0_DEG)
    return sc


def _fixed_end_goals(sc, rng):
    far = radial_goals(sc, 6, seed=1)
    c0 = sc.model.com(sc.q0)
    near = c0 + rng.normal(0.0, 0.02, (3, 2))
    return np.vstack([far, near])


def _tree_stack(rng, n=12):
    model = random_tree(rng, n)
    q0 = np.clip(0.3 * random_posture(rng, model), model.lower, model.upper)
    children = set(int(p) for p in model.parents if p >= 0)
    leaves = [i for i in range(n) if i not in children]
    b1 = leaves[-1]
    b2 = leaves[0] if len(leaves) > 1 else n // 2
    tasks = [
        qpcom.EffectorTask(model.effector(q0, b1), body=b1),
        qpcom.EffectorTask(model.effector(q0, b2), body=b2),
        qpcom.CoMTask(model.com(q0) + rng.normal(0.0, 0.5, 2)),
    ]
    return model, q0, tasks


# --- the Hessian of the Lagrangian ----------------------------------------------------


def _lagrangian_gradient(model, levels, q, lam):
    """∇L = J_Kᵀ(x_K - x_K*) + Σ_h J_hᵀ λ_h: the gradient the Hessian differentiates."""
    fr = model.frames(q)
    J = levels[-1].jacobian(model, fr)
    g = -(J.T @ levels[-1].error(model, fr))
    i = 0
    for t in levels[:-1]:
        Jh = t.jacobian(model, fr)
        g = g + Jh.T @ lam[i : i + Jh.shape[0]]
        i += Jh.shape[0]
    return g


def _check_hessian(model, levels, q, rng):
    fr = model.frames(q)
    errors = [t.error(model, fr) for t in levels]
    jacobians = [t.jacobian(model, fr) for t in levels]
    lam = rng.normal(0.0, 1.0, sum(e.shape[0] for e in errors[:-1]))
    W = lagrangian_hessian(model, levels, fr, errors, jacobians, lam)
    fd = np.empty_like(W)
    for j in range(model.n):
        dq = np.zeros(model.n)
        dq[j] = FD_STEP
        fd[:, j] = (
            _lagrangian_gradient(model, levels, q + dq, lam)
            - _lagrangian_gradient(model, levels, q - dq, lam)
        ) / (2 * FD_STEP)
    np.testing.assert_allclose(W, fd, atol=FD_ATOL, rtol=FD_RTOL)
    np.testing.assert_allclose(W, W.T, atol=FD_ATOL)


def test_lagrangian_hessian_fixed_end(fixed_end):
    sc = fixed_end
    rng = np.random.default_rng(0)
    q = np.clip(sc.q0 + rng.normal(0.0, 0.1, sc.model.n), sc.model.lower, sc.model.upper)
    _check_hessian(sc.model, sc.with_com_goal(sc.model.com(q) + 0.3), q, rng)


def test_lagrangian_hessian_trees(rng):
    model, q0, tasks = _tree_stack(rng)
    _check_hessian(model, tasks, random_posture(rng, model), rng)


def test_lagrangian_hessian_three_levels_with_orientation(rng):
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    levels = [
        qpcom.EffectorTask(rng.normal(size=2)),
        qpcom.OrientationTask(0.3, body=3),
        qpcom.CoMTask(rng.normal(size=2)),
    ]
    _check_hessian(model, levels, q, rng)


# --- convergence ----------------------------------------------------------------------


def test_fixed_end_loop_converges_and_holds_the_tip(fixed_end):
    sc = fixed_end
    m = sc.model
    rng = np.random.default_rng(2)
    for goal in _fixed_end_goals(sc, rng):
        tasks = sc.with_com_goal(goal)
        held0 = _held_norms(m, tasks, sc.q0)
        q, info = _run(m, tasks, sc.q0, sc.solve_options)
        _check_solution(m, tasks, q, info, held0)


def test_random_trees_two_held_points(rng):
    model, q0, tasks = _tree_stack(rng)
    held0 = _held_norms(model, tasks, q0)
    q, info = _run(model, tasks, q0)
    _check_solution(model, tasks, q, info, held0)


def test_three_level_effector_com_posture(fixed_end):
    sc = fixed_end
    m = sc.model
    rng = np.random.default_rng(3)
    for _ in range(3):
        goal = m.com(sc.q0) + rng.normal(0.0, 0.005, 2)
        tasks = sc.with_com_goal(goal) + [qpcom.PostureTask(rng.uniform(m.lower, m.upper))]
        levels = _levels(m, tasks)
        held0 = _held_norms(m, levels, sc.q0)
        q, info = _run(m, tasks, sc.q0, sc.solve_options)
        _check_solution(m, tasks, q, info, held0)


def test_accepted_steps_never_degrade_a_higher_level(fixed_end):
    """Every accepted step keeps each held level at or below max(|e_h| before, hold)."""
    sc = fixed_end
    m = sc.model
    hold = HOLD_RTOL * m.reach
    rng = np.random.default_rng(4)
    goals = _fixed_end_goals(sc, rng)[:4]
    # A start where the tip has drifted (as a first-order method leaves it) too.
    drifted = np.clip(sc.q0 + rng.normal(0.0, 1e-3, m.n), m.lower, m.upper)
    for goal in goals:
        tasks = sc.with_com_goal(goal)
        for q in (sc.q0.copy(), drifted.copy()):
            for _ in range(60):
                fr = m.frames(q)
                errors = [t.error(m, fr) for t in tasks]
                jacobians = [t.jacobian(m, fr) for t in tasks]
                out = stack_sqp_step(m, tasks, q, fr, errors, jacobians, m.lower, m.upper)
                if out is None:
                    break
                before = np.linalg.norm(errors[0])
                after = np.linalg.norm(tasks[0].error(m, m.frames(out[0])))
                assert after <= max(before, hold), (before, after)
                assert np.all(out[0] >= m.lower) and np.all(out[0] <= m.upper)
                q = out[0]


def _converged(sc, goal):
    tasks = sc.with_com_goal(goal)
    q, info = _run(sc.model, tasks, sc.q0, sc.solve_options)
    assert info["converged"]
    return tasks, q


def test_one_step_from_near_optimal_is_quadratic(fixed_end):
    """|q1 - q*| <= C |q0 - q*|² for perturbations of the free joints of a solution."""
    sc = fixed_end
    m = sc.model
    rng = np.random.default_rng(5)
    for goal in radial_goals(sc, 4, seed=2):
        tasks, qstar = _converged(sc, goal)
        free = m.limit_state(qstar) == 0
        for size in (1e-3, 3e-4, 1e-4):
            dq = np.zeros(m.n)
            dq[free] = rng.normal(0.0, 1.0, np.count_nonzero(free))
            q0 = np.clip(qstar + size * dq / np.linalg.norm(dq), m.lower, m.upper)
            fr = m.frames(q0)
            errors = [t.error(m, fr) for t in tasks]
            jacobians = [t.jacobian(m, fr) for t in tasks]
            out = stack_sqp_step(m, tasks, q0, fr, errors, jacobians, m.lower, m.upper)
            assert out is not None
            e0 = np.linalg.norm(q0 - qstar)
            e1 = np.linalg.norm(out[0] - qstar)
            assert e1 <= SQP_QUADRATIC_RATIO * e0**2, (size, e0, e1)


# --- satisfiability and the lexicographic finish -------------------------------------


def test_satisfiability(fixed_end):
    sc = fixed_end
    m = sc.model
    fr = m.frames(sc.q0)
    tasks = sc.tasks
    errors = [t.error(m, fr) for t in tasks]
    jacobians = [t.jacobian(m, fr) for t in tasks]
    assert higher_levels_satisfiable(errors, jacobians, sc.q0, m.lower, m.upper, m.reach)
    far = [qpcom.EffectorTask(3.0 * m.effector(sc.q0)), tasks[1]]
    errors = [t.error(m, fr) for t in far]
    jacobians = [t.jacobian(m, fr) for t in far]
    assert not higher_levels_satisfiable(errors, jacobians, sc.q0, m.lower, m.upper, m.reach)


def test_unsatisfiable_first_level_is_finished_lexicographically(fixed_end):
    """Effector target out of reach: level 1 is minimised (SPEC stationarity), then the
    CoM level on its optimality; level 1 never rises."""
    sc = fixed_end
    m = sc.model
    rng = np.random.default_rng(6)
    for _ in range(3):
        target = rng.normal(size=2)
        target *= 1.3 * m.reach / np.linalg.norm(target)
        tasks = [qpcom.EffectorTask(target), qpcom.CoMTask(m.com(sc.q0) + rng.normal(0, 0.3, 2))]
        q, info = _run(m, tasks, sc.q0, sc.solve_options)
        assert info["converged"]
        assert max(stack_stationarity(m, tasks, q, STATIONARITY)) <= STATIONARITY
        fr = m.frames(q)
        level1 = stationarity_levels(
            [tasks[0].jacobian(m, fr)], [tasks[0].error(m, fr)], q, m.lower, m.upper
        )[0]
        assert level1 <= STATIONARITY
        # The first level's distance is that of level 1 minimised alone from there.
        alone = qpcom.solve(m, [tasks[0]], q, "cic-active", max_iters=MAX_ITERS)
        assert np.linalg.norm(tasks[0].error(m, fr)) <= np.linalg.norm(alone.errors[0]) + (
            HELD_RTOL * m.reach
        )
        assert np.all(q >= m.lower) and np.all(q <= m.upper)


def test_finish_step_reports_its_objective(fixed_end):
    sc = fixed_end
    m = sc.model
    tasks = sc.with_com_goal(radial_goals(sc, 3)[0])
    fr = m.frames(sc.q0)
    errors = [t.error(m, fr) for t in tasks]
    jacobians = [t.jacobian(m, fr) for t in tasks]
    out = stack_finish_step(m, tasks, sc.q0, fr, errors, jacobians, m.lower, m.upper, 1e-9)
    assert out is not None
    assert out[1]["objective"] == 1 and out[1]["optimal"] == [False]


def test_mismatched_inputs_are_refused():
    sc = qpcom.scenario("arm20-fixed-end")
    m = sc.model
    fr = m.frames(sc.q0)
    errors = [t.error(m, fr) for t in sc.tasks]
    with pytest.raises(InvalidInputError, match="levels, errors, jacobians"):
        stack_sqp_step(m, sc.tasks, sc.q0, fr, errors, [], m.lower, m.upper)


def test_escape_leaves_a_stationary_maximum():
    """A straight chain pointing away from a CoM goal behind it, its first link's tip
    held: first-order stationary, negative curvature on the held manifold."""
    m = qpcom.PlanarChain([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [-3.0] * 3, [3.0] * 3)
    q = np.zeros(3)
    tasks = [qpcom.EffectorTask(m.effector(q, 0), body=0), qpcom.CoMTask([-5.0, 0.0])]
    assert max(stack_stationarity(m, tasks, q, STATIONARITY)) <= STATIONARITY
    fr = m.frames(q)
    errors = [t.error(m, fr) for t in tasks]
    jacobians = [t.jacobian(m, fr) for t in tasks]
    out = stack_finish_step(
        m, tasks, q, fr, errors, jacobians, m.lower, m.upper, STATIONARITY, escape=True
    )
    assert out is not None and out[1]["min_curvature"] < 0
    assert out[1]["merit"][1] < out[1]["merit"][0]
    q, info = finish_loop(m, tasks, q, lambda x: x, tol=STATIONARITY, max_iters=MAX_ITERS)
    assert info["converged"] and info["fallback_steps"] == 0
    assert np.linalg.norm(tasks[0].error(m, m.frames(q))) <= HELD_RTOL * m.reach
    assert np.linalg.norm(tasks[1].error(m, m.frames(q))) < np.linalg.norm(errors[1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rank_deficient_held_jacobian(seed):
    """Two held points on one rigid body: 4 held rows of rank 3 (least-squares KKT)."""
    rng = np.random.default_rng(seed)
    if seed == 0:
        sc = qpcom.scenario("arm20-fixed-end")
        model, q0 = sc.model, sc.q0
    else:
        model = random_tree(rng, 10, chain=True)
        q0 = np.clip(0.3 * random_posture(rng, model), model.lower, model.upper)
    b = model.n - 1
    point = (0.5 * float(model.lengths[b]), 0.0)
    tasks = [
        qpcom.EffectorTask(model.effector(q0, b), body=b),
        qpcom.EffectorTask(model.effector(q0, b, point), body=b, point=point),
        qpcom.CoMTask(model.com(q0) + rng.normal(0.0, 0.3, 2)),
    ]
    fr = model.frames(q0)
    held = np.vstack([t.jacobian(model, fr) for t in tasks[:2]])
    assert np.linalg.matrix_rank(held) == 3
    held0 = _held_norms(model, tasks, q0)
    q, info = _run(model, tasks, q0)
    _check_solution(model, tasks, q, info, held0)


def _tiago_stretched():
    """Tiago (no hand) at its zero posture, the arm stretched, and its wrist held there."""
    pytest.importorskip("pinocchio")
    path = robot_data_dir() / "tiago_description" / "robots" / "tiago_no_hand.urdf"
    if not path.is_file():
        pytest.skip("example-robot-data without tiago_no_hand")
    robot = RobotModel.from_urdf(path)
    x0 = np.clip(np.zeros(robot.nv), robot.lower, robot.upper)
    q0 = robot.configuration(x0)
    held = FrameTask("arm_7_link", robot.frame_pose(q0, "arm_7_link")[:3, 3])
    return robot, q0, held


def test_a_nearly_singular_held_level_does_not_stall_the_search():
    """Tiago's arm held at its stretched zero posture: the held multipliers reach ~1e7, so
    the penalty weight times a round-off residual of the held level (2e-14) outweighed the
    objective's decrease and every search failed (500 steps, not converged). The penalty
    counts only what exceeds the band within which a level is held."""
    robot, q0, held = _tiago_stretched()
    tasks = [held, CoMTask(robot.com(q0)[:2] + [0.0, -1.0], axes="xy")]
    for method in ("cic-active", "qp"):
        res = qpcom.solve(robot, tasks, q0, method, max_step=0.02, max_iters=200)
        assert res.converged, (method, res.status, res.max_stationarity)
        assert res.max_stationarity <= STATIONARITY
        assert np.linalg.norm(res.errors[0]) <= HELD_RTOL * robot.reach


def test_a_held_level_restored_only_to_its_floor_takes_full_steps():
    """Tiago's wrist held at the stretched arm, the CoM asked (2, 1) cm away (the near
    goal of comparisons/bench_robots.py): the held multipliers reach ~1.6e9 and the
    restoration leaves the wrist about 1.7e-13 m off, above a band of 1e-13 × reach, so
    only tiny trials passed (267 steps); the band (``HOLD_RTOL``) is now half the held
    levels' 1e-12 × reach target (20 steps)."""
    robot, q0, held = _tiago_stretched()
    tasks = [held, CoMTask(robot.com(q0)[:2] + [0.02, 0.01], axes="xy")]
    for method in ("cic-active", "qp"):
        res = qpcom.solve(robot, tasks, q0, method, max_step=0.02, max_iters=500)
        assert res.converged and res.max_stationarity <= STATIONARITY, (method, res.status)
        assert res.iterations <= SQP_FAR_GOAL_STEPS, (method, res.iterations)
        assert np.linalg.norm(res.errors[0]) <= HELD_RTOL * robot.reach


def test_the_search_judges_the_restored_trial_by_the_step_before_restoration():
    """iCub, both soles held, CoM goal 1 m back-right: the restoration's second-order
    correction moves along the gradient's normal part (balanced by the multipliers), so an
    Armijo slope taken on the restored displacement turned positive for all but 1/32 of
    each Newton step (242 steps, linear convergence); on the projected step the full
    Newton step is taken and the solve converges quadratically."""
    pin = pytest.importorskip("pinocchio")
    root = robot_data_dir() / "icub_description"
    urdf, srdf = root / "robots" / "icub_reduced.urdf", root / "srdf" / "icub.srdf"
    if not (urdf.is_file() and srdf.is_file()):
        pytest.skip("example-robot-data without icub")
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    pin.loadReferenceConfigurations(model, str(srdf), False)
    q0 = np.array(model.referenceConfigurations["half_sitting"], dtype=float)
    sc = scenario_from_urdf(urdf, ["l_sole", "r_sole"], q0)
    goal = sc.model.com(sc.q0)[:2] + np.array([-0.51, -0.86])
    res = qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0, **sc.solve_options)
    assert res.converged and res.max_stationarity <= STATIONARITY
    assert res.iterations <= SQP_FAR_GOAL_STEPS, res.iterations
    assert max(np.linalg.norm(e) for e in res.errors[:2]) <= HELD_RTOL * sc.model.reach
