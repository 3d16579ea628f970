"""CIC and its variants: the paper's Fig. 5, joint limits, border stationarity, corner stalls."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import POSITION_ATOL, STATIONARITY

import qpcom
from qpcom.methods import step_solver
from qpcom.methods.cic import CIC_VARIANTS, cic_step
from qpcom.methods.pseudoinverse import inverse_kinetics
from qpcom.optimality import stationarity
from qpcom.problem import StepProblem

TWO_LINK_TARGET = np.array([1.8, 0.3])
PAPER = {"finish": None, "safeguard": None}  # the paper's algorithm: no finish, no safeguard


def two_link_best(target: np.ndarray) -> np.ndarray:
    """Fig. 5b: with θ1 at its 90° limit the elbow is at (0, 1); the tip goes towards t."""
    elbow = np.array([0.0, 1.0])
    return elbow + (target - elbow) / np.linalg.norm(target - elbow)


@pytest.mark.parametrize("method", ["cic-clamp", "cic-active"])
def test_two_link_reaches_the_analytic_best_point(method):
    sc = qpcom.scenario("two-link")
    res = qpcom.solve(sc.model, sc.tasks, sc.q0, method=method, max_iters=2000, **PAPER)
    assert res.converged, res
    np.testing.assert_allclose(
        sc.model.effector(res.q), two_link_best(TWO_LINK_TARGET), atol=POSITION_ATOL
    )
    assert res.at_limits == {"q1": "Min"}


@pytest.mark.parametrize("method", ["cic-clamp", "cic-active"])
@pytest.mark.parametrize("seed", range(4))
def test_two_link_from_random_starts_in_the_basin(method, seed):
    """Random starts with the elbow bent the same way (θ2 < 0): the same local optimum."""
    rng = np.random.default_rng(seed)
    sc = qpcom.scenario("two-link")
    q0 = np.array([rng.uniform(np.radians(95), np.radians(170)), rng.uniform(-2.5, -0.3)])
    target = TWO_LINK_TARGET + rng.normal(0, 0.1, 2)
    res = qpcom.solve(sc.model, [qpcom.EffectorTask(target)], q0, method=method, max_iters=3000)
    assert res.converged, res
    np.testing.assert_allclose(sc.model.effector(res.q), two_link_best(target), atol=POSITION_ATOL)


def test_two_link_naive_ends_at_fig5c():
    """Naive clipping settles where the task error is collinear with the velocity joint 1
    would induce at the effector, far from the best point. Collinearity is exact for the
    undamped pseudo-inverse (damping shifts it by about λ²/σ²)."""
    sc = qpcom.scenario("two-link")
    res = qpcom.solve(
        sc.model, sc.tasks, sc.q0, method="naive", max_iters=3000, damping=0.0, **PAPER
    )
    tip = sc.model.effector(res.q)
    error = TWO_LINK_TARGET - tip
    v1 = sc.model.effector_jacobian(res.q)[:, 0]
    cross = (error[0] * v1[1] - error[1] * v1[0]) / (np.linalg.norm(error) * np.linalg.norm(v1))
    np.testing.assert_allclose(cross, 0.0, atol=POSITION_ATOL)
    best = np.linalg.norm(TWO_LINK_TARGET - two_link_best(TWO_LINK_TARGET))
    assert np.linalg.norm(error) > best + 0.1  # visibly worse, as in Fig. 5c
    assert res.q[0] == sc.model.lower[0]


def test_paper_cic_stops_short_of_the_limit_by_about_one_step():
    """The printed CIC freezes a violating joint where it stands: it ends short of the
    limit by less than the joint-1 step it refused, and the gap shrinks with the step."""
    sc = qpcom.scenario("two-link")
    gaps = []
    for max_step in (0.2, 0.05, 0.0125):
        res = qpcom.solve(
            sc.model, sc.tasks, sc.q0, method="cic", max_step=max_step, max_iters=4000, **PAPER
        )
        gap = res.q[0] - sc.model.lower[0]
        # the step CIC refused at the final posture
        J = sc.model.effector_jacobian(res.q)
        e = res.errors[0]
        refused = inverse_kinetics(J, e * min(1.0, max_step / np.linalg.norm(e)), damping=1e-3)
        assert 0.0 < gap <= abs(refused[0])
        gaps.append(gap)
    assert gaps[0] > gaps[1] > gaps[2]


@pytest.mark.parametrize("method", CIC_VARIANTS)
def test_every_step_keeps_every_joint_inside_its_limits(rng, method):
    model = random_tree(rng, 6, chain=bool(rng.integers(2)))
    q = random_posture(rng, model)
    goal = model.com(q) + rng.normal(0, 2.0, 2)
    for _ in range(40):
        res = qpcom.solve(model, [qpcom.CoMTask(goal)], q, method=method, max_iters=1, max_step=0.3)
        assert np.all(res.q >= model.lower) and np.all(res.q <= model.upper)
        q = res.q


def border_goals(name: str) -> np.ndarray:
    """Goals outside the region: a far ring off the symmetry axis, a ring just outside the
    outer border (the finished border points pushed out), and goals near the base, in the
    concave side of the crescent."""
    sc = qpcom.scenario(name)
    reach = sc.model.reach
    angles = np.linspace(0, 2 * np.pi, 10, endpoint=False) + 0.13
    far = 3 * reach * np.column_stack((np.cos(angles), np.sin(angles)))
    near_base = 0.2 * reach * np.column_stack((np.cos(angles), np.sin(angles)))
    just = []
    for g in far[::2]:
        res = qpcom.solve(sc.model, sc.with_com_goal(g), sc.q0)
        p = sc.model.com(res.q)
        just.append(p + 0.01 * reach * (g - p) / np.linalg.norm(g - p))
    return np.vstack((far, np.array(just), near_base))


@pytest.fixture(scope="module", params=["arm3", "arm20"])
def border_case(request):
    return request.param, border_goals(request.param)


def test_cic_active_with_finish_is_stationary_on_every_border_goal(border_case):
    name, goals = border_case
    sc = qpcom.scenario(name)
    for g in goals:
        res = qpcom.solve(sc.model, sc.with_com_goal(g), sc.q0, method="cic-active")
        assert res.converged, (g, res)
        assert stationarity(sc.model, sc.with_com_goal(g), res.q) <= STATIONARITY


def test_raw_corner_stall_is_exposed():
    """A finding of the comparison: on arm3 with a goal up and behind the arm, the printed
    CIC and cic-clamp end on a corner with joint 1 at Min, where it should be at Max: no
    step is accepted and the point is not stationary. cic-active (with the finish) reaches
    the stationary corner (Max1, Max2, Max3) closer to the goal."""
    sc = qpcom.scenario("arm3")
    goal = 5.0 * np.array([np.cos(5 * np.pi / 6), np.sin(5 * np.pi / 6)])
    tasks = sc.with_com_goal(goal)
    stalls = {}
    for method in ("cic", "cic-clamp"):
        res = qpcom.solve(sc.model, tasks, sc.q0, method=method, finish=None)
        stalls[method] = res
        assert res.status is qpcom.Status.STALLED
        assert stationarity(sc.model, tasks, res.q) > 1e3 * STATIONARITY
    assert stalls["cic-clamp"].at_limits["q1"] == "Min"
    good = qpcom.solve(sc.model, tasks, sc.q0, method="cic-active")
    assert good.converged
    assert good.at_limits == {"q1": "Max", "q2": "Max", "q3": "Max"}
    assert np.linalg.norm(good.errors[0]) < min(
        np.linalg.norm(r.errors[0]) for r in stalls.values()
    )


def test_cic_active_step_solves_the_box_constrained_least_squares(rng):
    """One level: cic-active's step satisfies the KKT conditions of
    min ½|JΔθ − Δx|² + ½λ²|Δθ|² on the step box."""
    model = random_tree(rng, 10, chain=True)
    q = random_posture(rng, model)
    J = model.com_jacobian(q)
    dx = rng.normal(0, 0.5, 2)
    lam = 0.01
    lo, hi = model.lower, model.upper
    problem = StepProblem(q, lo, hi, [J], [dx], [1.0], None, lam, 1e-12)
    sol = cic_step(problem, "cic-active")
    grad = J.T @ (J @ sol.dq - dx) + lam**2 * sol.dq
    at_lo = np.isclose(sol.dq, problem.lb, rtol=0, atol=1e-14)
    at_hi = np.isclose(sol.dq, problem.ub, rtol=0, atol=1e-14)
    free = ~(at_lo | at_hi)
    np.testing.assert_allclose(grad[free], 0.0, atol=1e-12)
    assert np.all(grad[at_lo] >= -1e-12) and np.all(grad[at_hi] <= 1e-12)
    assert np.all(sol.dq >= problem.lb) and np.all(sol.dq <= problem.ub)


@pytest.mark.parametrize("name", ["arm3", "arm20"])
def test_finish_leaves_a_maximum_instead_of_reporting_it(name):
    """The stretched arm pointing away from a goal straight behind it is first-order
    stationary (a maximum of the distance). The raw method stops there; the finish
    leaves along negative curvature and ends at a true local minimum."""
    from qpcom.methods.newton import negative_curvature_direction

    sc = qpcom.scenario(name)
    tasks = sc.with_com_goal([-3.0 * sc.model.reach, 0.0])
    raw = qpcom.solve(sc.model, tasks, sc.q0, finish=None)
    assert raw.iterations == 0 and raw.converged  # first-order test only
    res = qpcom.solve(sc.model, tasks, sc.q0)
    assert res.converged and res.max_stationarity <= STATIONARITY
    assert res.error_norms[0] < raw.error_norms[0]
    fr = sc.model.frames(res.q)
    e, J = tasks[0].evaluate(sc.model, fr)
    curvature = tasks[0].curvature(sc.model, fr, -e)
    assert (
        negative_curvature_direction(J, curvature, res.q, sc.model.lower, sc.model.upper, 1e-12)
        is None
    )


def test_a_cic_step_solver_handed_another_figure_starts_afresh():
    """The warm start is the previous step's clamped set of the same figure; a problem of
    another size starts from the joints on a bound, as a first step does."""
    solver = step_solver("cic-active")[0]
    for n in (8, 5):
        m = qpcom.PlanarChain(np.full(n, 1.0 / n), np.ones(n), np.full(n, -1.0), np.full(n, 1.0))
        q = np.zeros(n)
        fr = m.frames(q)
        task = qpcom.CoMTask(m.com(q) + 0.3)
        problem = StepProblem(
            q,
            m.lower,
            m.upper,
            [task.jacobian(m, fr)],
            [task.error(m, fr)],
            [1.0],
            None,
            0.01,
            1e-12,
        )
        np.testing.assert_array_equal(
            solver(problem).dq, cic_step(problem, "cic-active", True, "bounds").dq
        )
