"""The QP formulation: where it equals the pseudo-inverse cascade, and where not."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import (
    POSITION_ATOL,
    QP_BORDER_ATOL,
    QP_BOX_ATOL,
    QP_DAQP_HIERARCHY_ATOL,
    QP_DAQP_HIERARCHY_RAW_ATOL,
    QP_OSQP_ATOL,
    QP_PROXSUITE_ATOL,
    QP_RESIDUAL_SLACK,
    STATIONARITY,
)

import qpcom
import qpcom.settings
from qpcom.methods.cic import cic_step
from qpcom.methods.pseudoinverse import cascade_optimal
from qpcom.methods.qp import FORMULATIONS, formulations, make_qp_solver
from qpcom.methods.qp.backends import PRESETS, installed_backends, make_backend
from qpcom.methods.qp.backends.base import LevelQP
from qpcom.methods.qp.levels import ACCEPTED, certify, solve_level
from qpcom.problem import AT_LOWER, AT_UPPER, StepProblem

HAVE_DAQP = "daqp" in installed_backends()
FAST = ["proxsuite", "osqp"] + (["daqp"] if HAVE_DAQP else [])
# every back end that is installed: fast paths and the generic qpsolvers path
ALL = FAST + [b for b in installed_backends() if b.startswith("qpsolvers:")]


def _stack(model, q, rng, levels: int, posture: bool):
    """Task stack at ``q``: CoM, then effectors / orientation of random bodies."""
    fr = model.frames(q)
    tasks = [qpcom.CoMTask(model.com(q) + rng.normal(0, 0.05, 2))]
    bodies = rng.permutation(model.n)
    if levels >= 2:
        tasks.append(qpcom.EffectorTask(rng.normal(0, 1, 2), body=int(bodies[0])))
    if levels >= 3:
        tasks.append(qpcom.OrientationTask(float(rng.normal()), body=int(bodies[1])))
    evals = [t.evaluate(model, fr) for t in tasks]
    dz = 0.1 * (np.zeros(model.n) - q) if posture else None
    return tasks, evals, dz


def _problem(
    model, q, evals, dz, scale, damping=1e-3, lower=None, upper=None, max_joint_step=np.inf
):
    targets = [scale * e / max(np.linalg.norm(e), 1e-300) for e, _ in evals]
    return StepProblem(
        q=q,
        lower=model.lower if lower is None else lower,
        upper=model.upper if upper is None else upper,
        jacobians=[J for _, J in evals],
        targets=targets,
        weights=[1.0] * len(evals),
        posture=dz,
        damping=damping,
        rank_tol=1e-12,
        max_joint_step=max_joint_step,
    )


def _free_problem(seed: int, levels: int, chain: bool):
    """A random problem whose cascade step is strictly inside the box."""
    rng = np.random.default_rng(100 + seed)
    model = random_tree(rng, 9, chain=chain)
    q = random_posture(rng, model)
    _, evals, dz = _stack(model, q, rng, levels, True)
    p = _problem(model, q, evals, dz, 1e-3)
    ref = cascade_optimal(p.jacobians, p.targets, dz, p.damping, p.rank_tol)
    # widen the limits so that no bound is active (the cascade step strictly inside)
    margin = 10 * np.abs(ref) + 0.1
    lower = np.minimum(model.lower, q - margin)
    upper = np.maximum(model.upper, q + margin)
    return _problem(model, q, evals, dz, 1e-3, lower=lower, upper=upper), ref


CASES = [(s, lv, ch) for s in range(2) for lv in (1, 2, 3) for ch in (True, False)]


@pytest.mark.parametrize("seed,levels,chain", CASES)
def test_no_limit_prioritized_equals_optimal_cascade(seed, levels, chain):
    p, ref = _free_problem(seed, levels, chain)
    for backend, tol, atol in (
        ("proxsuite", "default", QP_PROXSUITE_ATOL),
        ("osqp", "high", QP_OSQP_ATOL),
    ):
        sol = make_qp_solver(backend, tolerance=tol)(p)
        assert sol.ok, sol.info
        assert sol.passes == levels + 1
        np.testing.assert_allclose(sol.dq, ref, rtol=0, atol=atol)
        assert not sol.clamped.any()


@pytest.mark.parametrize("chain", [True, False])
def test_raw_driver_step_qp_equals_cic_active_without_limits(chain):
    """One raw driver step (finish=None, max_iters=1): qp == cic-active == the cascade."""
    rng = np.random.default_rng(7)
    model = random_tree(rng, 8, chain=chain)
    model = qpcom.PlanarTree(
        model.parents,
        model.lengths,
        model.masses,
        np.full(model.n, -np.inf),
        np.full(model.n, np.inf),
    )
    q0 = rng.uniform(-1, 1, model.n)
    tasks = [
        qpcom.CoMTask(model.com(q0) + [0.3, -0.2]),
        qpcom.EffectorTask(model.effector(q0) + [0.1, 0.1], body=model.n - 1),
        qpcom.PostureTask(np.zeros(model.n), 0.1),
    ]
    kw = {"finish": None, "max_iters": 1, "safeguard": None, "tol": 0.0}
    r_qp = qpcom.solve(model, tasks, q0, "qp", backend="proxsuite", **kw)
    r_ci = qpcom.solve(model, tasks, q0, "cic-active", **kw)
    assert r_qp.passes.tolist() == [3]
    np.testing.assert_allclose(r_qp.q, r_ci.q, rtol=0, atol=QP_PROXSUITE_ATOL)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_osqp_and_proxsuite_same_step_with_limits(seed):
    rng = np.random.default_rng(200 + seed)
    model = random_tree(rng, 10, chain=seed % 2 == 0)
    q = random_posture(rng, model)
    _, evals, dz = _stack(model, q, rng, 2, True)
    p = _problem(model, q, evals, dz, 0.3)
    a = make_qp_solver("proxsuite", tolerance="high")(p)
    b = make_qp_solver("osqp", tolerance="high")(p)
    assert a.ok and b.ok, (a.info, b.info)
    np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=QP_OSQP_ATOL)
    np.testing.assert_array_equal(a.clamped, b.clamped)


def _limited_problems():
    """Random problems with large steps: many bounds active."""
    out = []
    for seed in range(3):
        rng = np.random.default_rng(300 + seed)
        model = random_tree(rng, 8, chain=seed != 1)
        q = random_posture(rng, model)
        for levels, posture in ((1, False), (2, True)):
            _, evals, dz = _stack(model, q, rng, levels, posture)
            out.append(_problem(model, q, evals, dz, 0.5, max_joint_step=0.2))
    return out


LIMITED = _limited_problems()


@pytest.mark.parametrize("backend", ALL)
def test_limits_active_every_step_inside_box(backend):
    step = make_qp_solver(backend)
    active = 0
    for p in LIMITED:
        sol = step(p)
        assert sol.ok, sol.info
        assert np.all(sol.dq >= p.lb - QP_BOX_ATOL) and np.all(sol.dq <= p.ub + QP_BOX_ATOL)
        # clamped joints sit exactly on their bound
        lo, hi = sol.clamped == AT_LOWER, sol.clamped == AT_UPPER
        np.testing.assert_array_equal(sol.dq[lo], p.lb[lo])
        np.testing.assert_array_equal(sol.dq[hi], p.ub[hi])
        active += int(lo.sum() + hi.sum())
        assert sol.info["bound_violation_before_projection"] >= 0.0
    assert active > 0  # the problems do exercise the bounds


@pytest.mark.parametrize("backend", FAST)
def test_first_level_residual_never_worse_than_cic_active(backend):
    step = make_qp_solver(backend)
    for p in LIMITED:
        sol = step(p)
        ref = cic_step(p, "cic-active")
        J, dx = p.jacobians[0], p.targets[0]

        def f(dq, J=J, dx=dx, lam=p.damping):
            return 0.5 * float(np.sum((J @ dq - dx) ** 2)) + 0.5 * lam**2 * float(dq @ dq)

        assert f(sol.dq) <= f(ref.dq) + QP_RESIDUAL_SLACK


@pytest.fixture(scope="module")
def border_goals():
    return {
        "arm3": [np.array([2.6, 1.2]), np.array([0.5, 2.9])],
        "arm20": [np.array([0.3, 0.8]), np.array([0.9, -0.5])],
    }


@pytest.mark.parametrize("name", ["arm3", "arm20"])
def test_qp_and_cic_active_settle_at_same_border_point(name, border_goals):
    sc = qpcom.scenario(name)
    for goal in border_goals[name]:
        tasks = sc.with_com_goal(goal)
        r_qp = qpcom.solve(sc.model, tasks, sc.q0, "qp", backend="proxsuite")
        r_ci = qpcom.solve(sc.model, tasks, sc.q0, "cic-active")
        assert r_qp.converged and r_ci.converged, (r_qp, r_ci)
        assert r_qp.max_stationarity <= STATIONARITY
        assert r_ci.max_stationarity <= STATIONARITY
        np.testing.assert_allclose(
            sc.model.com(r_qp.q), sc.model.com(r_ci.q), rtol=0, atol=QP_BORDER_ATOL
        )
        assert r_qp.error_norms[0] > 0.1  # the goal was outside: a border point
        assert r_qp.settings["qp"]["backend"] == "proxsuite"


def test_two_link_reaches_analytic_best_point():
    sc = qpcom.scenario("two-link")
    t = np.array([1.8, 0.3])
    best = np.array([0.0, 1.0]) + (t - [0.0, 1.0]) / np.linalg.norm(t - [0.0, 1.0])
    for backend in FAST:
        r = qpcom.solve(sc.model, sc.tasks, sc.q0, "qp", backend=backend, max_iters=2000)
        assert r.converged, r
        np.testing.assert_allclose(sc.model.effector(r.q), best, rtol=0, atol=POSITION_ATOL)
        assert r.at_limits == {"q1": "Min"}


@pytest.fixture(scope="module")
def fixed_end():
    sc = qpcom.scenario("arm20-fixed-end")
    goal = np.array([0.9, 0.25])  # CoM far: conflicts with holding the tip
    fr = sc.model.frames(sc.q0)
    tasks = sc.with_com_goal(goal)
    evals = [t.evaluate(sc.model, fr) for t in tasks]
    targets = [e * min(1.0, 0.05 / max(np.linalg.norm(e), 1e-300)) for e, _ in evals]
    # the tip's own error is zero at the start: ask it to move a little, to conflict
    targets[0] = np.array([0.0, 0.02])
    return sc, evals, targets


def test_weighted_approaches_prioritized_and_differs_when_tasks_conflict(fixed_end):
    sc, evals, targets = fixed_end

    def problem(w):
        return StepProblem(
            q=sc.q0,
            lower=sc.model.lower,
            upper=sc.model.upper,
            jacobians=[J for _, J in evals],
            targets=targets,
            weights=w,
            posture=None,
            damping=1e-3,
            rank_tol=1e-12,
        )

    prio = make_qp_solver("proxsuite", "prioritized")(problem([1.0, 1.0]))
    assert prio.ok
    gaps = []
    for ratio in (1.0, 1e1, 1e2, 1e3, 1e4):
        w = make_qp_solver("proxsuite", "weighted")(problem([ratio, 1.0]))
        assert w.ok and w.passes == 1
        gaps.append(float(np.linalg.norm(w.dq - prio.dq)))
    # differs measurably with equal weights (the tasks conflict) ...
    assert gaps[0] > 1e3 * QP_OSQP_ATOL
    # ... and approaches the prioritized step monotonically as the ratio grows
    assert all(b < a for a, b in zip(gaps, gaps[1:]))
    assert gaps[-1] < 1e-2 * gaps[0]
    # the first task is better served by the prioritized step than by equal weights
    J1 = evals[0][1]
    w1 = make_qp_solver("proxsuite", "weighted")(problem([1.0, 1.0]))
    assert np.linalg.norm(J1 @ prio.dq - targets[0]) < np.linalg.norm(J1 @ w1.dq - targets[0])


@pytest.mark.parametrize("seed,levels,chain", CASES[::3])
def test_weighted_posture_term_uses_the_posture_weight(seed, levels, chain):
    """No bound active: the weighted step is the closed-form minimiser of
    ½Σw_k|J_k Δθ - Δx_k|² + ½λ²|Δθ|² + ½w_z|Δθ - Δz|², w_z the posture task's weight."""
    p, _ = _free_problem(seed, levels, chain)
    p.weights = [2.0**k for k in range(levels)]
    p.posture_weight = wz = 0.25
    H = sum(w * J.T @ J for J, w in zip(p.jacobians, p.weights))
    H = H + (p.damping**2 + wz) * np.eye(p.n)
    rhs = sum(w * J.T @ dx for J, dx, w in zip(p.jacobians, p.targets, p.weights))
    ref = np.linalg.solve(H, rhs + wz * p.posture)
    sol = make_qp_solver("proxsuite", "weighted")(p)
    assert sol.ok and sol.passes == 1, sol.info
    np.testing.assert_allclose(sol.dq, ref, rtol=0, atol=QP_PROXSUITE_ATOL)
    assert not sol.clamped.any()


def test_formulations_defined_once():
    assert FORMULATIONS is qpcom.settings.FORMULATIONS
    assert tuple(formulations._ROUTES) == FORMULATIONS


def test_step_info_is_plain_data_from_the_typed_results():
    """``info`` holds plain dictionaries (no arrays, no dataclasses); each level's entry
    is its LevelResult, and the step's residuals are the largest over the levels."""
    p = LIMITED[1]
    sol = make_qp_solver("daqp" if HAVE_DAQP else "osqp")(p)
    assert sol.ok, sol.info
    levels = sol.info["levels"]
    assert len(levels) == sol.passes
    for d in levels:
        assert d["accepted"] in ACCEPTED
        assert all(not isinstance(v, np.ndarray) for v in d.values())
    for key, level_key in (
        ("primal_residual", "primal"),
        ("dual_residual", "dual"),
        ("complementarity", "complementarity"),
        ("bound_violation_before_projection", "projected_away"),
    ):
        assert sol.info[key] == max(d[level_key] for d in levels)


def test_certificate_recomputed_from_problem_and_answer():
    """certify(level, y, z) is the one certificate: the level's own, and a step moved off
    the optimum or a multiplier of the wrong sign shows in it."""
    rng = np.random.default_rng(11)
    A = rng.normal(size=(6, 4))
    level = LevelQP(
        A.T @ A + 1e-2 * np.eye(4),
        -A.T @ rng.normal(size=6),
        None,
        -0.1 * np.ones(4),
        0.1 * np.ones(4),
    )
    res = solve_level(make_backend("osqp", "high"), level, PRESETS["high"])
    assert res.ok
    cert = certify(level, res.y, res.z)
    assert cert == res.certificate and cert.within(PRESETS["high"])
    assert not certify(level, res.y + 1e-3, res.z).within(PRESETS["high"])
    if np.count_nonzero(res.z):
        assert not certify(level, res.y, -res.z).within(PRESETS["high"])


@pytest.mark.skipif(not HAVE_DAQP, reason="daqp (optional extra) not installed")
def test_daqp_checked_against_the_other_two():
    """DAQP through its fast path (prioritized, one QP per level) and through its native
    hierarchy (formulation="hierarchical", one call) both give the prioritized step of
    ProxSuite and OSQP, with no bound active and with many bounds active."""
    problems = [_free_problem(s, lv, ch)[0] for s, lv, ch in CASES[::2]] + LIMITED
    for p in problems:
        d = make_qp_solver("daqp")(p)
        h = make_qp_solver("daqp", "hierarchical")(p)
        a = make_qp_solver("proxsuite", tolerance="high")(p)
        b = make_qp_solver("osqp", tolerance="high")(p)
        assert a.ok and b.ok and d.ok, (a.info, b.info, d.info)
        assert h.ok, h.info
        assert h.passes == 1
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=QP_OSQP_ATOL)
        np.testing.assert_allclose(d.dq, a.dq, rtol=0, atol=QP_PROXSUITE_ATOL)
        np.testing.assert_allclose(h.dq, a.dq, rtol=0, atol=QP_DAQP_HIERARCHY_ATOL)
        np.testing.assert_array_equal(h.clamped, a.clamped)
        assert np.all(h.dq >= p.lb) and np.all(h.dq <= p.ub)
        # DAQP's own numbers, not polished on their active set
        r = make_qp_solver("daqp", "hierarchical", tolerance="raw")(p)
        assert r.ok, r.info
        np.testing.assert_allclose(r.dq, a.dq, rtol=0, atol=QP_DAQP_HIERARCHY_RAW_ATOL)


@pytest.mark.skipif(not HAVE_DAQP, reason="daqp (optional extra) not installed")
@pytest.mark.parametrize("damping", [0.0, 1e-2])
def test_daqp_hierarchy_equals_optimal_cascade_without_limits(damping):
    """No bound active: the hierarchy's step is the optimal cascade's, undamped (where the
    step is unique: posture level last) and with a damping other than the default."""
    for s, lv, ch in CASES[1::2]:
        p, _ = _free_problem(s, lv, ch)
        p.damping = damping
        ref = cascade_optimal(p.jacobians, p.targets, p.posture, damping, p.rank_tol)
        h = make_qp_solver("daqp", "hierarchical")(p)
        assert h.ok, h.info
        np.testing.assert_allclose(h.dq, ref, rtol=0, atol=QP_DAQP_HIERARCHY_ATOL)
        assert not h.clamped.any()


@pytest.mark.skipif(not HAVE_DAQP, reason="daqp (optional extra) not installed")
def test_daqp_hierarchy_in_normalised_units_fails_visibly(monkeypatch):
    """Without the per-row soft weights DAQP weighs each level's rows after normalising
    them (the damping rows λ·v then count with weight 1, not λ²): that is a different
    problem, and the level-by-level certificate must reject DAQP's answer, not hand it
    back ("raw" preset: with polish, the exact solve on the active set DAQP found, empty
    here, would give the right step whatever DAQP's numbers)."""
    from qpcom.methods.qp.backends.daqp import DAQPBackend

    real = DAQPBackend.solve_hierarchy

    def uniform(self, A, lo, hi, break_points, rho):
        return real(self, A, lo, hi, break_points, np.zeros_like(rho))

    monkeypatch.setattr(DAQPBackend, "solve_hierarchy", uniform)
    p, _ = _free_problem(0, 2, True)
    h = make_qp_solver("daqp", "hierarchical", tolerance="raw")(p)
    assert not h.ok
    assert "level 1" in h.info["reason"]
    np.testing.assert_array_equal(h.dq, 0.0)


@pytest.mark.skipif(not HAVE_DAQP, reason="daqp (optional extra) not installed")
def test_daqp_hierarchy_settles_at_the_same_border_point():
    for name in ("arm3", "arm20"):
        sc = qpcom.scenario(name)
        tasks = sc.with_com_goal(np.array([2.6, 1.2]) if name == "arm3" else np.array([0.3, 0.8]))
        r_h = qpcom.solve(sc.model, tasks, sc.q0, "qp", backend="daqp", formulation="hierarchical")
        r_p = qpcom.solve(sc.model, tasks, sc.q0, "qp", backend="proxsuite")
        assert r_h.converged and r_p.converged, (r_h, r_p)
        assert r_h.max_stationarity <= STATIONARITY
        np.testing.assert_allclose(
            sc.model.com(r_h.q), sc.model.com(r_p.q), rtol=0, atol=QP_BORDER_ATOL
        )
        assert r_h.error_norms[0] > 0.1  # the goal was outside: a border point


@pytest.mark.skipif(not HAVE_DAQP, reason="daqp (optional extra) not installed")
def test_daqp_hierarchy_needs_soft_weights(monkeypatch):
    from qpcom.methods.qp.backends.daqp import DAQPBackend

    monkeypatch.setattr(DAQPBackend, "has_hierarchy", property(lambda self: False))
    with pytest.raises(qpcom.SolverNotInstalledError, match="pip install -U daqp"):
        make_qp_solver("daqp", "hierarchical")


def test_failure_is_visible_not_silent(monkeypatch):
    """A solver stopped after one iteration: the step fails with the residuals, and the
    driver returns Status.FAILED instead of numbers that look fine."""
    rng = np.random.default_rng(5)
    model = random_tree(rng, 8, chain=True)
    q = random_posture(rng, model)
    _, evals, dz = _stack(model, q, rng, 1, False)
    p = _problem(model, q, evals, dz, 0.5)
    monkeypatch.setitem(PRESETS["raw"]["osqp"], "max_iter", 1)
    sol = make_qp_solver("osqp", tolerance="raw")(p)
    assert not sol.ok
    assert sol.info["status"] == "failed" and "level 1" in sol.info["reason"]
    np.testing.assert_array_equal(sol.dq, 0.0)
    r = qpcom.solve(
        model, [qpcom.CoMTask(model.com(q) + 1.0)], q, "qp", backend="osqp", tolerance="raw"
    )
    assert r.status is qpcom.Status.FAILED
    assert r.info["reason"]


def test_unknown_names_and_missing_solvers():
    with pytest.raises(qpcom.UnknownNameError, match="prioritized"):
        make_qp_solver("proxsuite", formulation="lexi")
    with pytest.raises(qpcom.UnknownNameError, match="default"):
        make_qp_solver("proxsuite", tolerance="tight")
    with pytest.raises(qpcom.UnknownNameError, match="proxsuite"):
        make_qp_solver("no-such-solver")
    with pytest.raises(qpcom.InvalidInputError, match="daqp"):
        make_qp_solver("proxsuite", formulation="hierarchical")
    sc = qpcom.scenario("arm3")
    with pytest.raises(qpcom.UnknownNameError):
        qpcom.solve(sc.model, sc.tasks, sc.q0, "qp", formulation="nope")
