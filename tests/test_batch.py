"""The batched kernel against the step driver, goal by goal; the closed-form 2x2
pseudo-inverse and the CIC kernel's two-row path against the SVD reference; warm starts."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import (
    BATCH_ATOL,
    CIC_KERNEL_ATOL,
    CLOSED_FORM_EPS_FACTOR,
    EXACT_ATOL,
    FAST_PATH_ATOL,
    RAW_STEPS_ATOL,
    STATIONARITY,
)

import qpcom
from qpcom.batch import solve_batch
from qpcom.methods.cic import CIC_VARIANTS, cic_step
from qpcom.methods.pseudoinverse import dls_pinv, dls_solve_2row
from qpcom.optimality import stationarity
from qpcom.problem import StepProblem
from qpcom.region.border import radial_goals, trace

EPS = np.finfo(float).eps


def goal_by_goal(model, goals, q0, **options):
    return [qpcom.solve(model, [qpcom.CoMTask(g)], q0, **options) for g in goals]


@pytest.fixture(scope="module", params=["arm20", "arm3"])
def radial(request):
    sc = qpcom.scenario(request.param)
    goals = radial_goals(sc, 24)
    return sc, goals, goal_by_goal(sc.model, goals, sc.q0), solve_batch(sc.model, goals, sc.q0)


def test_batched_border_points_equal_goal_by_goal(radial):
    sc, goals, ref, batch = radial
    np.testing.assert_allclose(batch.com, [sc.model.com(r.q) for r in ref], atol=BATCH_ATOL)
    np.testing.assert_allclose(batch.q, [r.q for r in ref], atol=BATCH_ATOL)
    assert [r.status for r in ref] == batch.status
    np.testing.assert_array_equal(batch.iterations, [r.iterations for r in ref])
    np.testing.assert_array_equal(batch.newton_steps, [r.newton_steps for r in ref])


def test_batched_border_points_are_converged_and_stationary(radial):
    sc, goals, _, batch = radial
    assert batch.converged.all()
    assert batch.stationarity.max() <= STATIONARITY
    for k in (0, len(goals) // 2):
        assert stationarity(sc.model, [qpcom.CoMTask(goals[k])], batch.q[k]) <= STATIONARITY


def test_batch_result_per_goal_view(radial):
    sc, goals, ref, batch = radial
    k = 3
    res = batch.result(k, sc.model.names)
    assert res.status is ref[k].status
    np.testing.assert_array_equal(res.passes, ref[k].passes)
    np.testing.assert_array_equal(res.limits, ref[k].limits)
    np.testing.assert_allclose(res.errors[0], ref[k].errors[0], atol=BATCH_ATOL)


@pytest.mark.parametrize("method", CIC_VARIANTS)
def test_batched_raw_steps_equal_goal_by_goal(method):
    sc = qpcom.scenario("arm3")
    goals = radial_goals(sc, 12)
    options = {"method": method, "finish": None, "max_iters": 4}
    ref = goal_by_goal(sc.model, goals, sc.q0, **options)
    batch = solve_batch(sc.model, goals, sc.q0, **options)
    np.testing.assert_allclose(batch.q, [r.q for r in ref], atol=RAW_STEPS_ATOL)
    for r, p in zip(ref, batch.passes):
        np.testing.assert_array_equal(p, r.passes)


def test_batched_tree_with_point_masses_equals_goal_by_goal():
    rng = np.random.default_rng(7)
    model = random_tree(rng, 6)
    q0 = np.clip(random_posture(rng, model), model.lower, model.upper)
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    goals = model.com(q0) + 2 * model.reach * np.column_stack((np.cos(angles), np.sin(angles)))
    ref = goal_by_goal(model, goals, q0)
    batch = solve_batch(model, goals, q0)
    np.testing.assert_allclose(batch.q, [r.q for r in ref], atol=BATCH_ATOL)
    assert [r.status for r in ref] == batch.status


def test_batched_per_goal_start_postures():
    sc = qpcom.scenario("arm20")
    rng = np.random.default_rng(3)
    q0 = rng.uniform(sc.model.lower, sc.model.upper, (4, sc.model.n))
    goals = radial_goals(sc, 4)
    batch = solve_batch(sc.model, goals, q0)
    for k in range(4):
        ref = qpcom.solve(sc.model, [qpcom.CoMTask(goals[k])], q0[k])
        np.testing.assert_allclose(batch.q[k], ref.q, atol=BATCH_ATOL)


def test_batched_bad_input():
    sc = qpcom.scenario("arm3")
    with pytest.raises(qpcom.UnknownNameError, match="qp"):
        solve_batch(sc.model, [[5.0, 0.0]], sc.q0, method="qp")
    with pytest.raises(qpcom.InvalidInputError, match="goals"):
        solve_batch(sc.model, [5.0, 0.0], sc.q0)
    with pytest.raises(qpcom.InvalidInputError, match="goals"):
        solve_batch(sc.model, [[np.nan, 0.0]], sc.q0)
    with pytest.raises(qpcom.InvalidInputError, match="q0"):
        solve_batch(sc.model, [[5.0, 0.0]], np.zeros(4))
    with pytest.raises(qpcom.InvalidInputError, match=r"q0\[0\]"):
        solve_batch(sc.model, [[5.0, 0.0]], np.full(3, 2.0))
    with pytest.raises(qpcom.InvalidInputError, match="max_step"):
        solve_batch(sc.model, [[5.0, 0.0]], sc.q0, max_step=-1.0)
    with pytest.raises(qpcom.InvalidInputError, match="backend"):
        solve_batch(sc.model, [[5.0, 0.0]], sc.q0, backend="osqp")
    with pytest.raises(qpcom.InvalidInputError, match="goals"):
        solve_batch(sc.model, [["a", 0.0]], sc.q0)
    with pytest.raises(qpcom.InvalidInputError, match="goals"):
        solve_batch(sc.model, [[1.0, 0.0], [1.0]], sc.q0)
    with pytest.raises(qpcom.InvalidInputError, match="q0"):
        solve_batch(sc.model, [[5.0, 0.0]], ["a", 0.0, 0.0])


# --- the closed-form 2x2 damped pseudo-inverse against the SVD ------------------------


def random_two_row(rng, kind: int) -> np.ndarray:
    n = int(rng.integers(1, 25))
    J = rng.normal(size=(2, n)) * 10 ** rng.uniform(-3, 1)
    if kind == 1:  # nearly parallel rows, down to rounding
        J[1] = J[0] * rng.normal() + 10 ** rng.uniform(-16, -3) * rng.normal(size=n)
    elif kind == 2:  # dropped columns (how CIC removes a joint)
        J[:, rng.random(n) < 0.5] = 0.0
    elif kind == 3:  # exactly rank one
        J[1] = J[0] * rng.normal()
    elif kind == 4:
        J[:] = 0.0
    return J


@pytest.mark.parametrize("damping", [0.0, 1e-6, 1e-2])
def test_closed_form_two_row_pinv_equals_svd(damping):
    rng = np.random.default_rng(11)
    for trial in range(600):
        J = random_two_row(rng, trial % 5)
        dx = rng.normal(size=2)
        ref = dls_pinv(J, damping) @ dx
        s = np.linalg.svd(J, compute_uv=False)
        if s[0] > 0 and 1e-13 < s[-1] / s[0] < 1e-11:
            continue  # within rounding of the rank threshold: either decision is right
        kappa = s[0] / s[-1] if s[0] > 0 and s[-1] > 1e-12 * s[0] else 1.0
        scale = max(np.abs(ref).max(), np.finfo(float).tiny)
        np.testing.assert_allclose(
            dls_solve_2row(J, dx, damping),
            ref,
            rtol=0,
            atol=CLOSED_FORM_EPS_FACTOR * EPS * kappa * scale,
        )


def random_step(rng, model, damping):
    q = random_posture(rng, model)
    fr = model.frames(q)
    e, J = qpcom.CoMTask(model.com(q) + rng.normal(size=2)).evaluate(model, fr)
    e = e * min(1.0, 0.3 / np.linalg.norm(e))
    return StepProblem(q, model.lower, model.upper, [J], [e], [1.0], None, damping, 1e-12)


@pytest.mark.parametrize("variant", CIC_VARIANTS)
def test_single_level_kernel_equals_svd_reference(variant):
    rng = np.random.default_rng(5)
    for trial in range(40):
        model = random_tree(rng, int(rng.integers(2, 9)), chain=trial % 2 == 0)
        problem = random_step(rng, model, [0.0, 1e-2][trial % 2])
        ref = cic_step(problem, variant, closed_form=False)
        got = cic_step(problem, variant)
        np.testing.assert_array_equal(got.clamped, ref.clamped)
        np.testing.assert_allclose(got.dq, ref.dq, atol=CIC_KERNEL_ATOL)
        assert got.passes == ref.passes


def test_warm_start_changes_only_the_pass_count():
    rng = np.random.default_rng(9)
    for _ in range(40):
        model = random_tree(rng, int(rng.integers(2, 9)), chain=True)
        problem = random_step(rng, model, 1e-2)
        cold = cic_step(problem, "cic-active")
        # Put the clamped joints on their limits so the hint applies, and re-solve.
        q = problem.q.copy()
        q[cold.clamped == -1] = model.lower[cold.clamped == -1]
        q[cold.clamped == 1] = model.upper[cold.clamped == 1]
        p2 = StepProblem(q, model.lower, model.upper, problem.jacobians, problem.targets,
                         [1.0], None, 1e-2, 1e-12)  # fmt: skip
        ref = cic_step(p2, "cic-active")
        hint = rng.choice([-1, 0, 1], size=model.n)  # any hint, right or wrong
        for warm in (cold.clamped, hint):
            got = cic_step(p2, "cic-active", warm_start=warm)
            np.testing.assert_allclose(got.dq, ref.dq, atol=CIC_KERNEL_ATOL)


def literal_violation(g, q, lower, upper):
    """SPEC section 5, joint by joint: free joints keep g; at a lower limit only g < 0
    violates, at an upper limit only g > 0; a locked joint never does."""
    out = []
    for gi, qi, lo, hi in zip(g, q, lower, upper):
        at_lo, at_hi = qi <= lo + 1e-12, qi >= hi - 1e-12
        if at_lo and at_hi:
            out.append(0.0)
        elif at_lo:
            out.append(min(gi, 0.0))
        elif at_hi:
            out.append(max(gi, 0.0))
        else:
            out.append(gi)
    return np.array(out)


def test_stationarity_is_the_projected_gradient_of_spec_section_5():
    from qpcom.optimality import (
        gradient_stationarity,
        limit_masks,
        projected_gradient_violation,
        stationarity_levels,
    )

    rng = np.random.default_rng(2)
    stack_q, stack_g, masks = [], [], []
    for trial in range(30):
        model = random_tree(rng, 5, chain=trial % 2 == 0)
        q = random_posture(rng, model)
        at = rng.random(model.n)
        q = np.where(at < 0.3, model.lower, np.where(at > 0.7, model.upper, q))
        q = np.clip(q, np.where(np.isfinite(model.lower), model.lower, -3), 3)
        e, J = qpcom.CoMTask(rng.normal(size=2)).evaluate(model, model.frames(q))
        g = -(J.T @ e)
        want = literal_violation(g, q, model.lower, model.upper)
        lo, hi = limit_masks(q, model.lower, model.upper)
        np.testing.assert_array_equal(projected_gradient_violation(g, lo, hi), want)
        assert gradient_stationarity(g, lo, hi) == pytest.approx(
            np.linalg.norm(want), abs=EXACT_ATOL
        )
        assert stationarity_levels([J], [e], q, model.lower, model.upper)[0] == pytest.approx(
            np.linalg.norm(want), abs=EXACT_ATOL
        )
        stack_q.append(want)
        stack_g.append(g)
        masks.append((lo, hi))
    # The same function on a stack of gradients (the batched kernel's use).
    n = 5
    G = np.array([g for g in stack_g if g.size == n])
    W = np.array([w for w in stack_q if w.size == n])
    LO = np.array([m[0] for m, g in zip(masks, stack_g) if g.size == n])
    HI = np.array([m[1] for m, g in zip(masks, stack_g) if g.size == n])
    np.testing.assert_array_equal(projected_gradient_violation(G, LO, HI), W)


def test_border_trace_batched_equals_goal_by_goal():
    sc = qpcom.scenario("arm3")
    seq = trace(sc, goals=6)
    bat = trace(sc, goals=6, batched=True)
    np.testing.assert_allclose(
        [p.point for p in bat.points], [p.point for p in seq.points], atol=BATCH_ATOL
    )
    assert [p.status for p in bat.points] == [p.status for p in seq.points]
    assert max(p.stationarity for p in bat.points) <= STATIONARITY
    with pytest.raises(qpcom.InvalidInputError, match="batched"):
        trace(sc, protocol="continuation", goal_points=[[5.0, 0.0]], batched=True)
    with pytest.raises(qpcom.InvalidInputError, match="batched"):
        trace(qpcom.scenario("arm20-fixed-end"), goals=2, batched=True)


# --- the batched kernel against the driver over the driver's options ----------------

DRIVER_OPTIONS = [
    {},
    {"finish": None, "max_iters": 80},
    {"method": "cic", "finish": None, "safeguard": None, "max_iters": 80},
    {"method": "cic-clamp"},
    {"method": "naive", "finish": None},
    {"damping": 0.0},
    {"max_joint_step": 0.05},
    {"tol": 0.0, "max_iters": 25},
]


@pytest.mark.parametrize("options", DRIVER_OPTIONS, ids=lambda o: str(o) or "defaults")
def test_batched_kernel_takes_the_driver_steps_on_random_figures(options):
    rng = np.random.default_rng(13)
    for trial in range(12):
        model = random_tree(rng, int(rng.integers(1, 10)), chain=trial % 2 == 0)
        q0 = random_posture(rng, model)
        goals = model.com(q0) + rng.normal(size=(3, 2)) * model.reach
        ref = goal_by_goal(model, goals, q0, **options)
        batch = solve_batch(model, goals, q0, **options)
        for k, r in enumerate(ref):
            if not r.converged:
                continue  # off converged runs rounding differences may grow (see batch docs)
            np.testing.assert_allclose(batch.q[k], r.q, rtol=0, atol=FAST_PATH_ATOL)
            assert batch.status[k] == r.status
            assert batch.iterations[k] == r.iterations
            assert batch.newton_steps[k] == r.newton_steps
            np.testing.assert_array_equal(batch.passes[k], r.passes)


def test_joint_step_bound_on_unlimited_joints_is_not_snapped_to_infinity():
    # A joint without limits clamped by max_joint_step used to be "snapped" to its
    # infinite limit (|q - inf| <= 1e-12 (1 + inf)), which turned the posture into NaNs.
    model = qpcom.PlanarChain([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [-np.inf, -0.5, -np.inf],
                              [np.inf, 0.5, np.inf])  # fmt: skip
    goals = [[-3.0, 1.0], [0.5, -3.0]]
    batch = solve_batch(model, goals, np.zeros(3), max_joint_step=0.05)
    for k, goal in enumerate(goals):
        res = qpcom.solve(model, [qpcom.CoMTask(goal)], np.zeros(3), max_joint_step=0.05)
        assert np.all(np.isfinite(res.q))
        assert res.converged
        assert res.stationarity[0] <= STATIONARITY
        np.testing.assert_allclose(batch.q[k], res.q, atol=BATCH_ATOL)
