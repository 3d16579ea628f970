"""cic-active's exact kernel (Newton passes on the task-space dual) against the release phase.

Where ``cic-active``'s step is the unique minimiser of the damped box-constrained least
squares (one task level, no posture level, damping > 0), :func:`cic_step` solves it by
the dual kernel; ``dual=False`` forces the CIC loop and its release phase. Both must give
the same step to rounding, over random trees, goals, limits and warm starts, and in the
degenerate cases: rank loss, every joint clamped, ties (a joint on its bound with a zero
multiplier), zero columns, unlimited joints, zero targets, three task rows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import random_posture, random_tree
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from tolerances import CIC_KERNEL_ATOL, CLOSED_FORM_EPS_FACTOR, EXACT_ATOL

import qpcom
import qpcom.driver
import qpcom.methods.cic as cic_module
from qpcom.batch import _cic_batch
from qpcom.methods import step_solver
from qpcom.methods.cic import LOOP_CROSSINGS, MULTIPLIER_RTOL, CICStepSolver, cic_step
from qpcom.problem import StepProblem

EPS = np.finfo(float).eps


def problem_for(model, q, J, dx, damping, max_joint_step=math.inf):
    """The one-level step problem of ``J``, ``dx`` at ``q`` (the driver's clamp done)."""
    return StepProblem(
        q, model.lower, model.upper, [J], [dx], [1.0], None, damping, 1e-12, max_joint_step
    )


def assert_same_step(problem, warm_start="bounds", closed_form=True, atol=EXACT_ATOL):
    """The dual kernel's step equals the release phase's, inside the box.

    The two-row passes of both kernels are the same closed form on the same masked
    Jacobian, so they agree to rounding (``EXACT_ATOL``); the SVD passes factor the
    masked (dual) and the extracted (loop) columns, which differ by rounding amplified
    by the conditioning (``CIC_KERNEL_ATOL``). The one other difference allowed: the
    release phase keeps a joint clamped whose multiplier is positive but under its
    threshold (``MULTIPLIER_RTOL``), a near tie that the dual kernel resolves; then the
    dual step is no worse and the two are within the strong-convexity bound
    ``|Δ|² <= 2 (f_old - f_new) / λ²``.
    """
    new = cic_step(problem, "cic-active", closed_form, warm_start)
    old = cic_step(problem, "cic-active", closed_form, warm_start, dual=False)
    assert not old.info.get("pass_limit")
    assert np.all(new.dq >= problem.lb) and np.all(new.dq <= problem.ub)
    J, dx, lam = problem.jacobians[0], problem.targets[0], problem.damping

    def f(d):
        r = J @ d - dx
        return 0.5 * float(r @ r) + 0.5 * lam**2 * float(d @ d)

    def gradient(d):
        return J.T @ (J @ d - dx) + lam**2 * d

    scale = max(1.0, float(np.abs(J).max()) * float(np.abs(dx).max()))
    diff = float(np.abs(new.dq - old.dq).max())
    if diff > atol:
        helps = gradient(old.dq) * np.where(np.abs(old.clamped) == 1, old.clamped, 0)
        assert np.any((helps > 0.0) & (helps <= MULTIPLIER_RTOL * scale)), diff
        gap = f(old.dq) - f(new.dq)
        assert gap >= -1e-15 * max(f(old.dq), 1e-300)
        assert diff <= math.sqrt(2.0 * max(gap, 0.0)) / lam + atol
        return new, old
    # Where a clamped joint's multiplier is not a tie, both kernels hold it alike.
    clear = np.abs(gradient(new.dq)) > 1e-9 * scale
    np.testing.assert_array_equal(new.clamped[clear], old.clamped[clear])
    return new, old


def random_problem(seed, n, chain, task, damping, step_bound, pull):
    rng = np.random.default_rng(seed)
    model = random_tree(rng, n, chain=chain)
    q = random_posture(rng, model)
    # Some joints exactly on a limit (the warm start's case, and ties with zero columns).
    on = rng.random(n) < 0.3
    q[on] = np.where(rng.random(n) < 0.5, model.lower, model.upper)[on]
    q = np.clip(q, np.where(np.isfinite(model.lower), model.lower, -np.pi), np.inf)
    q = np.clip(q, -np.inf, np.where(np.isfinite(model.upper), model.upper, np.pi))
    fr = model.frames(q)
    if task == "com":
        e, J = qpcom.CoMTask(model.com(q) + rng.normal(0, pull, 2)).evaluate(model, fr)
    else:
        body = int(rng.integers(n))
        e, J = qpcom.EffectorTask(rng.normal(0, pull, 2), body=body).evaluate(model, fr)
    e = e * min(1.0, 0.3 / max(np.linalg.norm(e), 1e-300))
    return problem_for(model, q, J, e, damping, step_bound), rng


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 14),
    chain=st.booleans(),
    task=st.sampled_from(["com", "effector"]),
    damping=st.sampled_from([1e-4, 1e-2, 0.3]),
    step_bound=st.sampled_from([math.inf, 0.05, 0.0]),
    pull=st.sampled_from([0.1, 1.0, 10.0]),
    warm=st.sampled_from(["bounds", None, "random"]),
)
def test_dual_kernel_equals_the_release_phase(seed, n, chain, task, damping, step_bound, pull,
                                              warm):  # fmt: skip
    problem, rng = random_problem(seed, n, chain, task, damping, step_bound, pull)
    warm_start = rng.choice([-1, 0, 1], size=n) if warm == "random" else warm
    assume(not cic_step(problem, "cic-active", True, warm_start, dual=False).info)
    assert_same_step(problem, warm_start)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 10), rows=st.sampled_from([1, 3]))
def test_dual_kernel_with_other_row_counts_uses_the_svd(seed, n, rows):
    """One or three task rows (a planar orientation, a spatial point): the SVD path."""
    rng = np.random.default_rng(seed)
    model = random_tree(rng, n, chain=True)
    q = random_posture(rng, model)
    J = rng.normal(size=(rows, n))
    if rows == 3 and n > 1:
        J[2] = J[0] + 1e-3 * rng.normal(size=n)  # nearly dependent rows
    dx = rng.normal(0, 1.0, rows)
    # Both kernels are backward stable: they differ by rounding amplified by the condition
    # number of the damped normal matrix J Jᵀ + λ² I.
    problem = problem_for(model, q, J, dx, 1e-2)
    sv = np.linalg.svd(J, compute_uv=False)
    kappa = (sv[0] ** 2 + 1e-4) / ((sv[-1] ** 2 if sv.size == rows else 0.0) + 1e-4)
    size = max(float(np.abs(cic_step(problem, dual=False).dq).max()), 1.0)
    atol = max(CIC_KERNEL_ATOL, CLOSED_FORM_EPS_FACTOR * EPS * kappa * size)
    assert_same_step(problem, atol=atol)


@pytest.mark.parametrize("closed_form", [True, False])
def test_rank_loss_stretched_chain(closed_form):
    """A straight chain: every CoM column is parallel (rank 1), the goal pulls sideways
    and along the arm; with one joint free the free columns have rank 1 as well."""
    sc = qpcom.scenario("arm20")
    m = sc.model
    q = np.zeros(m.n)
    for goal in ([0.3, 0.9], [2.0 * m.reach, 0.0], [0.0, -0.5]):
        e, J = qpcom.CoMTask(np.array(goal)).evaluate(m, m.frames(q))
        e = e * min(1.0, 0.05 / np.linalg.norm(e))
        atol = EXACT_ATOL if closed_form else CIC_KERNEL_ATOL
        # Every joint guessed on its upper bound, off it at the zero posture: the dual
        # kernel goes first.
        for warm in ("bounds", np.ones(m.n, dtype=int)):
            problem = problem_for(m, q, J, e, 1e-2)
            assert_same_step(problem, warm, closed_form=closed_form, atol=atol)
            only = np.zeros_like(J)
            only[:, 5] = J[:, 5]  # one joint left: rank 1 whatever the posture
            problem = problem_for(m, q, only, e, 1e-2)
            assert_same_step(problem, warm, closed_form=closed_form, atol=atol)


def test_every_joint_clamped():
    """A zero joint step bound (lb = ub = 0) and a box the goal pushes every joint out of."""
    rng = np.random.default_rng(3)
    model = random_tree(rng, 8, chain=True)
    q = random_posture(rng, model)
    e, J = qpcom.CoMTask(model.com(q) + np.array([5.0, 5.0])).evaluate(model, model.frames(q))
    e = 0.3 * e / np.linalg.norm(e)
    new, _ = assert_same_step(problem_for(model, q, J, e, 1e-2, 0.0))
    np.testing.assert_array_equal(new.dq, 0.0)
    tiny = problem_for(model, q, J, e, 1e-2, 1e-9)
    new, _ = assert_same_step(tiny)
    assert np.count_nonzero(new.clamped) == model.n
    for warm in (new.clamped, -new.clamped, np.ones(model.n, dtype=int)):  # off the bound
        again, _ = assert_same_step(tiny, warm)
        np.testing.assert_array_equal(again.clamped, new.clamped)


def test_ties_zero_columns_on_a_limit():
    """An effector on one branch of a tree: the other branches' columns are exactly zero,
    so a joint of theirs sitting on a limit has ``Jᵀy = 0 = lb``, a tie, in every pass."""
    parents = np.array([-1, 0, 0, 1, 2, 3])
    n = parents.size
    model = qpcom.PlanarTree(
        parents, np.full(n, 0.5), np.ones(n), np.full(n, -0.4), np.full(n, 0.4)
    )
    q = np.array([0.4, 0.4, -0.4, 0.4, 0.4, -0.4])  # every joint on a limit
    for target in ([2.0, 1.0], [-1.0, 0.5], [0.2, -2.0]):
        task = qpcom.EffectorTask(np.array(target), body=5)
        e, J = task.evaluate(model, model.frames(q))
        assert np.count_nonzero(np.all(J == 0.0, axis=0)) >= 2
        e = e * min(1.0, 0.1 / np.linalg.norm(e))
        off = np.array([1, -1, 1, -1, 1, 1])  # some of them guessed at the other bound
        for warm in ("bounds", None, np.zeros(n, dtype=int), off):
            assert_same_step(problem_for(model, q, J, e, 1e-2), warm)


def test_zero_jacobian_zero_target_and_unlimited_joints():
    rng = np.random.default_rng(4)
    model = random_tree(rng, 6, chain=True)
    q = random_posture(rng, model)
    e, J = qpcom.CoMTask(model.com(q) + 1.0).evaluate(model, model.frames(q))
    new, _ = assert_same_step(problem_for(model, q, np.zeros_like(J), e, 1e-2))
    np.testing.assert_array_equal(new.dq, 0.0)
    new, _ = assert_same_step(problem_for(model, q, J, np.zeros(2), 1e-2))
    np.testing.assert_array_equal(new.dq, 0.0)
    free = qpcom.PlanarChain(np.full(6, 0.3), np.ones(6), np.full(6, -np.inf), np.full(6, np.inf))
    e, J = qpcom.CoMTask(np.array([0.5, 0.5])).evaluate(free, free.frames(np.zeros(6)))
    assert_same_step(problem_for(free, np.zeros(6), J, 0.05 * e / np.linalg.norm(e), 1e-2))


@pytest.fixture(scope="module")
def approach():
    return approach_problems(200)


def approach_problems(steps):
    """The raw ``cic-active`` approach of ``arm20`` to (0.3, 0.9) from the zero posture, as
    the driver takes it (its clamp, commit and backtracking): the step problem of each step."""
    sc = qpcom.scenario("arm20")
    m = sc.model
    task = qpcom.CoMTask(np.array([0.3, 0.9]))
    q = np.zeros(m.n)
    out = []
    for _ in range(steps):
        e, J = task.evaluate(m, m.frames(q))
        out.append(problem_for(m, q, J, e * min(1.0, 0.05 / np.linalg.norm(e)), 1e-2))
        q = qpcom.solve(m, [task], q, finish=None, tol=0.0, max_iters=1).q
    return out


def test_passes_do_not_grow_with_the_joints_that_cross(approach):
    """On the approach the loop releases and clamps joints one pass at a time (10 passes
    a step and more); where a cascade shows at the loop's second pass, the dual kernel
    moves every joint that changes side in each of its passes (the few steps without
    one keep the loop's passes)."""
    new, old = np.array([[s.passes for s in assert_same_step(p)] for p in approach]).T
    assert old.mean() >= 10.0
    assert np.percentile(new, 95) <= 8 and new.mean() <= 0.35 * old.mean()


def test_step_solver_warm_start_from_the_previous_step(approach):
    """Along the approach, the stateful solver (the previous step's clamped set as the
    guess) takes every step of the stateless one to rounding, in fewer passes."""
    solver = CICStepSolver("cic-active")
    warm, cold = [], []
    for problem in approach:
        sol = solver(problem)
        ref = cic_step(problem, "cic-active", True, "bounds")
        np.testing.assert_allclose(sol.dq, ref.dq, rtol=0, atol=EXACT_ATOL)
        warm.append(sol.passes)
        cold.append(ref.passes)
    assert np.mean(warm) < 0.8 * np.mean(cold)


def test_fall_back_to_the_loop(monkeypatch, approach):
    """Where the dual kernel gives up, the loop goes on from its second pass, the kernel's
    passes added (an approach step: more than LOOP_CROSSINGS joints to change side); where
    the kernel went first (a guess held off its bound), the loop takes the step from its
    start, the kernel's passes added."""
    problem = approach[100]
    ref = cic_step(problem, "cic-active", True, "bounds", dual=False)
    assert cic_step(problem, "cic-active", True, "bounds").passes < ref.passes
    # A previous step's set held off its bound: the kernel goes first, the loop after it.
    previous = cic_step(approach[99], "cic-active", True, "bounds").clamped
    held = previous != 0
    assert np.any(np.where(previous < 0, problem.lb, problem.ub)[held] != 0.0)
    ref_warm = cic_step(problem, "cic-active", True, previous, dual=False)
    monkeypatch.setattr(cic_module, "_dual_active_set", lambda *args: (None, 3))
    got = cic_step(problem, "cic-active", True, "bounds")
    np.testing.assert_array_equal(got.dq, ref.dq)
    assert got.passes == ref.passes + 3
    got = cic_step(problem, "cic-active", True, previous)
    np.testing.assert_array_equal(got.dq, ref_warm.dq)
    assert got.passes == ref_warm.passes + 3


def _problem_batch(rng, model, step_bound, on_limits):
    """Thirty CoM step problems at random postures (``on_limits``: some joints put on their
    lower limit), and their stacked ``J`` (30, 2, n), ``dx`` (30, 2), ``lb``, ``ub`` (30, n)."""
    problems = []
    for _ in range(30):
        q = random_posture(rng, model)
        if on_limits:
            on = rng.random(model.n) < 0.3
            q[on] = np.where(np.isfinite(model.lower), model.lower, q)[on]
        fr = model.frames(q)
        e, J = qpcom.CoMTask(model.com(q) + rng.normal(0, 2.0, 2)).evaluate(model, fr)
        problems.append(problem_for(model, q, J, e * min(1.0, 0.3 / np.linalg.norm(e)),
                                    1e-2, step_bound))  # fmt: skip
    J = np.array([p.jacobians[0] for p in problems])
    dx = np.array([p.targets[0] for p in problems])
    lb = np.array([p.lb for p in problems])
    ub = np.array([p.ub for p in problems])
    return problems, J, dx, lb, ub


@pytest.mark.parametrize("step_bound", [math.inf, 0.05])
def test_batched_dual_kernel_equals_cic_step_row_by_row(step_bound):
    """The vectorised twin in :mod:`qpcom.batch`: the same steps, clamped sets and passes."""
    rng = np.random.default_rng(12)
    for _ in range(6):
        model = random_tree(rng, int(rng.integers(2, 12)), chain=bool(rng.integers(2)))
        problems, J, dx, lb, ub = _problem_batch(rng, model, step_bound, on_limits=True)
        warm = np.where(lb == 0.0, -1, np.where(ub == 0.0, 1, 0))
        dq, passes, clamped = _cic_batch(J[:, 0], J[:, 1], dx, lb, ub, 1e-2, 1e-12,
                                         "cic-active", warm)  # fmt: skip
        for k, p in enumerate(problems):
            ref = cic_step(p, "cic-active", True, "bounds")
            np.testing.assert_allclose(dq[k], ref.dq, rtol=0, atol=EXACT_ATOL)
            np.testing.assert_array_equal(clamped[k], ref.clamped)
            assert passes[k] == ref.passes


def test_few_crossings_take_the_loop_and_its_passes():
    """With at most LOOP_CROSSINGS joints (arm3) every joint that changes side is one of
    few: the loop takes the step, going on from the kernel's first pass, in its passes."""
    sc = qpcom.scenario("arm3")
    m = sc.model
    rng = np.random.default_rng(8)
    assert m.n <= LOOP_CROSSINGS
    for _ in range(100):
        q = random_posture(rng, m)
        e, J = qpcom.CoMTask(m.com(q) + rng.normal(0, 3.0, 2)).evaluate(m, m.frames(q))
        problem = problem_for(m, q, J, e * min(1.0, 0.3 / np.linalg.norm(e)), 1e-2)
        new, old = assert_same_step(problem)
        assert new.passes == old.passes


def test_batched_kernel_from_previous_sets_equals_cic_step(approach):
    """Previous steps' sets as the guess (the stateful solver's), on the approach where the
    driver's backtracking leaves them off their bound: the batched twin starts those goals
    with the dual kernel as :func:`cic_step` does, the same steps, clamped sets and passes."""
    problems = approach[1:]
    previous = np.array([cic_step(p, "cic-active", True, "bounds").clamped for p in approach[:-1]])
    J = np.array([p.jacobians[0] for p in problems])
    dx = np.array([p.targets[0] for p in problems])
    lb = np.array([p.lb for p in problems])
    ub = np.array([p.ub for p in problems])
    guess = np.ones(len(problems), dtype=bool)
    dq, passes, clamped = _cic_batch(J[:, 0], J[:, 1], dx, lb, ub, 1e-2, 1e-12, "cic-active",
                                     previous, guess=guess)  # fmt: skip
    off = 0
    for k, p in enumerate(problems):
        ref = cic_step(p, "cic-active", True, previous[k])
        np.testing.assert_allclose(dq[k], ref.dq, rtol=0, atol=EXACT_ATOL)
        np.testing.assert_array_equal(clamped[k], ref.clamped)
        assert passes[k] == ref.passes
        held = previous[k] != 0
        off += bool(np.any(np.where(previous[k] < 0, p.lb, p.ub)[held] != 0.0))
    assert off >= 100  # most approach steps start from a set held off its bound
    # The stateless guess (the joints on a bound): the loop, its switches at the second
    # pass and after LOOP_CROSSINGS releases.
    warm = np.where(lb == 0.0, -1, np.where(ub == 0.0, 1, 0))
    dq, passes, clamped = _cic_batch(J[:, 0], J[:, 1], dx, lb, ub, 1e-2, 1e-12, "cic-active",
                                     warm)  # fmt: skip
    for k, p in enumerate(problems):
        ref = cic_step(p, "cic-active", True, "bounds")
        np.testing.assert_allclose(dq[k], ref.dq, rtol=0, atol=EXACT_ATOL)
        np.testing.assert_array_equal(clamped[k], ref.clamped)
        assert passes[k] == ref.passes


@pytest.mark.parametrize("step_bound", [math.inf, 0.05])
def test_batched_kernel_with_random_guesses_equals_cic_step(step_bound):
    """Random guesses (some of unlimited joints, some off their bound) on half of the goals,
    the joints on a bound on the others: row by row the batched twin is :func:`cic_step`."""
    rng = np.random.default_rng(21)
    for _ in range(6):
        model = random_tree(rng, int(rng.integers(2, 12)), chain=bool(rng.integers(2)))
        model.lower[rng.random(model.n) < 0.2] = -np.inf
        problems, J, dx, lb, ub = _problem_batch(rng, model, step_bound, on_limits=False)
        guess = rng.random(len(problems)) < 0.5
        random_sets = rng.choice([-1, 0, 1], size=lb.shape)
        on_bounds = np.where(lb == 0.0, -1, np.where(ub == 0.0, 1, 0))
        warm = np.where(guess[:, None], random_sets, on_bounds)
        dq, passes, clamped = _cic_batch(J[:, 0], J[:, 1], dx, lb, ub, 1e-2, 1e-12,
                                         "cic-active", warm, guess=guess)  # fmt: skip
        for k, p in enumerate(problems):
            ref = cic_step(p, "cic-active", True, warm[k] if guess[k] else "bounds")
            np.testing.assert_allclose(dq[k], ref.dq, rtol=0, atol=EXACT_ATOL)
            np.testing.assert_array_equal(clamped[k], ref.clamped)
            assert passes[k] == ref.passes


def test_driver_warm_starts_from_the_previous_step(monkeypatch):
    """``qpcom.solve`` takes :class:`CICStepSolver` (one per solve): on the raw arm20 approach
    it takes the stateless solver's steps to rounding, in fewer passes."""
    assert isinstance(step_solver("cic-active")[0], CICStepSolver)
    sc = qpcom.scenario("arm20")
    m = sc.model
    tasks = [qpcom.CoMTask(np.array([0.3, 0.9]))]
    options = {"finish": None, "tol": 0.0, "max_iters": 120}
    warm = qpcom.solve(m, tasks, np.zeros(m.n), **options)
    monkeypatch.setattr(
        qpcom.driver,
        "step_solver",
        lambda method, qp=None: ((lambda p: cic_step(p, method, True, "bounds")), None),
    )
    cold = qpcom.solve(m, tasks, np.zeros(m.n), **options)
    np.testing.assert_allclose(warm.q, cold.q, rtol=0, atol=EXACT_ATOL)
    assert warm.passes.mean() < 0.5 * cold.passes.mean()


def test_a_long_release_phase_hands_over_to_the_dual_kernel(approach, monkeypatch):
    """An approach step whose loop flags few joints at its second pass but then releases
    them one pass at a time (28 passes): after LOOP_CROSSINGS releases the dual kernel
    takes the step from the clamped set, the same step in far fewer passes."""
    problem = approach[9]
    loop = cic_step(problem, "cic-active", True, "bounds", dual=False)
    assert loop.passes > 20
    calls = []
    kernel = cic_module._dual_active_set

    def spy(*args):
        out = kernel(*args)
        calls.append(out[1])
        return out

    monkeypatch.setattr(cic_module, "_dual_active_set", spy)
    new, _ = assert_same_step(problem)
    assert len(calls) == 1 and new.passes <= 12
