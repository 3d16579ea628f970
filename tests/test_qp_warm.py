"""Warm-started QP steps equal the steps of the cold path they replaced (issue 11).

The step solver of one solve keeps each level's last answer (and workspace) and starts
the next step's solve of that level from it. The steps must not change: every route is
run over frozen sequences of step problems (border and approach steps of arm20, a stack
on arm20-fixed-end, a posture level, random trees with stacks), in order, through one
step solver per sequence as a solve runs them, and each step is compared with the cold
path's step (a new step solver per problem) for the same problem in the same run, to
1e-12. The cold steps are in turn compared with the cold steps frozen in
``tests/data/qp_steps_reference.npz``, to ``FROZEN_STEP_ATOL`` (another machine's
rounding, amplified by a level's condition, moves them by more than 1e-12).

The file was made by ``python tests/test_qp_warm.py --freeze tests/data/qp_steps_reference.npz``
run in a checkout of qpcom 0.2.0 (commit 7902a6c; ``git worktree add /tmp/qpcom-old
7902a6c``, then from ``/tmp/qpcom-old`` with ``PYTHONPATH=/tmp/qpcom-old``), its steps
recomputed with ``--keep-problems`` where a later release made a step exact: the problems
are frozen too, so that a later change of the driver or the kinematics does not move the
reference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import random_posture, random_tree
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import EXACT_ATOL, FROZEN_STEP_ATOL, KKT_SOLVE_RTOL

import qpcom
import qpcom.driver as driver
from qpcom.methods.qp import levels as levels_module
from qpcom.methods.qp import make_qp_solver
from qpcom.methods.qp.backends import PRESETS, installed_backends, make_backend
from qpcom.methods.qp.backends.base import Backend, LevelQP
from qpcom.methods.qp.formulations import QPStepSolver
from qpcom.methods.qp.levels import solve_level, warm_level
from qpcom.problem import StepProblem
from qpcom.region.border import radial_goals

REFERENCE = Path(__file__).parent / "data" / "qp_steps_reference.npz"

ROUTES = [
    ("daqp", "prioritized"),
    ("daqp", "weighted"),
    ("daqp", "hierarchical"),
    ("proxsuite", "prioritized"),
    ("proxsuite", "weighted"),
    ("osqp", "prioritized"),
    ("osqp", "weighted"),
    ("qpsolvers:proxqp", "prioritized"),
    ("qpsolvers:daqp", "prioritized"),
]
"""(back end, formulation) of every route compared."""

_FIELDS = ("q", "lower", "upper", "weights", "damping", "rank_tol", "max_joint_step")


# ------------------------------------------------------------------ the problems
def _captured(model, tasks, q0, steps: int, **options) -> list[StepProblem]:
    """The step problems a raw ``qp`` solve (DAQP) hands its step solver, in order."""

    real = driver.step_solver
    seen: list[StepProblem] = []

    def recording(method, qp=None):
        step, used = real(method, qp)

        def record(problem):
            seen.append(problem)
            return step(problem)

        return record, used

    driver.step_solver = recording
    try:
        qpcom.solve(model, tasks, q0, "qp", backend="daqp", finish=None, tol=0.0,
                    max_iters=steps, **options)  # fmt: skip
    finally:
        driver.step_solver = real
    return seen


def _random_stacks(count: int) -> list[StepProblem]:
    """Random trees with 1 to 3 task levels, a posture level or not, a joint step bound or not."""
    sys.path.insert(0, str(Path(__file__).parent))

    out = []
    for seed in range(count):
        rng = np.random.default_rng(1000 + seed)
        model = random_tree(rng, int(rng.integers(4, 12)), chain=bool(seed % 2))
        q = random_posture(rng, model)
        fr = model.frames(q)
        tasks = [qpcom.CoMTask(model.com(q) + rng.normal(0, 0.05, 2))]
        levels = 1 + seed % 3
        if levels >= 2:
            tasks.append(qpcom.EffectorTask(rng.normal(0, 1, 2), body=int(rng.integers(model.n))))
        if levels >= 3:
            tasks.append(
                qpcom.OrientationTask(float(rng.normal()), body=int(rng.integers(model.n)))
            )
        evals = [t.evaluate(model, fr) for t in tasks]
        scale = rng.uniform(1e-3, 0.3)
        out.append(
            StepProblem(
                q=q,
                lower=model.lower,
                upper=model.upper,
                jacobians=[J for _, J in evals],
                targets=[scale * e / max(np.linalg.norm(e), 1e-300) for e, _ in evals],
                weights=[1.0] * levels,
                posture=0.1 * -q if seed % 4 < 2 else None,
                damping=[1e-3, 1e-2, 0.1][seed % 3],
                rank_tol=1e-12,
                max_joint_step=0.2 if seed % 5 < 2 else np.inf,
            )
        )
    return out


def build_sequences() -> dict[str, list[StepProblem]]:
    """The frozen sequences: name -> step problems in the order a solve meets them."""

    arm20 = qpcom.scenario("arm20")
    goal = np.array([0.3, 0.9])
    com = [qpcom.CoMTask(goal)]
    border = qpcom.solve(arm20.model, com, arm20.q0).q
    fixed = qpcom.scenario("arm20-fixed-end")
    arm3 = qpcom.scenario("arm3")
    rest = qpcom.PostureTask(np.zeros(arm20.model.n))
    return {
        "arm20 border": _captured(arm20.model, com, border, 40),
        "arm20 approach": _captured(arm20.model, com, arm20.q0, 100),
        "arm20 posture": _captured(arm20.model, [*com, rest], arm20.q0, 60),
        "arm20-fixed-end stack": _captured(
            fixed.model,
            fixed.with_com_goal(radial_goals(fixed, 16)[3]),
            fixed.q0,
            60,
            **fixed.solve_options,
        ),  # fmt: skip
        "arm3 approach": _captured(
            arm3.model, arm3.with_com_goal(radial_goals(arm3, 8)[2]), arm3.q0, 40
        ),
    } | {f"random stack {i}": [p] for i, p in enumerate(_random_stacks(40))}


def _pack(sequences: dict[str, list[StepProblem]]) -> dict[str, np.ndarray]:
    """Stack each sequence's problems into named float arrays (no pickles in the file).

    Within a sequence every problem has the same model and stack, so each field is one
    array over the problems; an unrelated random problem is a sequence of its own.
    """
    out: dict[str, np.ndarray] = {"names": np.array(list(sequences))}
    for s, problems in enumerate(sequences.values()):
        key = f"s{s}/"
        for f in (*_FIELDS, "posture_weight"):
            out[key + f] = np.array([np.asarray(getattr(p, f), float) for p in problems])
        for k in range(len(problems[0].jacobians)):
            out[key + f"J{k}"] = np.array([np.asarray(p.jacobians[k], float) for p in problems])
            out[key + f"dx{k}"] = np.array([np.asarray(p.targets[k], float) for p in problems])
        if problems[0].posture is not None:
            out[key + "posture"] = np.array([np.asarray(p.posture, float) for p in problems])
    return out


def _unpack(data) -> dict[str, list[StepProblem]]:
    """The sequences of a file written by :func:`freeze`."""
    out = {}
    for s, name in enumerate(data["names"]):
        key = f"s{s}/"
        levels = sum(1 for k in data if k.startswith(key + "J"))
        posture = data[key + "posture"] if key + "posture" in data else None
        out[str(name)] = [
            StepProblem(
                q=data[key + "q"][i],
                lower=data[key + "lower"][i],
                upper=data[key + "upper"][i],
                jacobians=[data[key + f"J{k}"][i] for k in range(levels)],
                targets=[data[key + f"dx{k}"][i] for k in range(levels)],
                weights=list(data[key + "weights"][i]),
                posture=None if posture is None else posture[i],
                damping=float(data[key + "damping"][i]),
                rank_tol=float(data[key + "rank_tol"][i]),
                max_joint_step=float(data[key + "max_joint_step"][i]),
                posture_weight=float(data[key + "posture_weight"][i]),
            )
            for i in range(data[key + "q"].shape[0])
        ]
    return out


def _exact(info: dict) -> bool:
    """Whether every level of a step is certified at round-off (``Certificate.exact``)."""
    return all(
        max(lv["primal"], lv["dual"], lv["complementarity"]) <= 1e-15 * lv["scale"]
        for lv in info.get("levels", ())
    )


_ROUTE_KEYS = {b for b, _ in ROUTES}


def _run(
    backend: str, formulation: str, sequences: dict[str, list[StepProblem]], cold: bool = False
):
    """Steps (concatenated), verdicts and exactness of the route over every sequence.

    One step solver per sequence, run over its problems in order as a solve runs them;
    a failed step's joints are NaN; ``exact``: every level of the step certified at
    round-off (:func:`_exact`).
    """
    dq, ok, exact = [], [], []
    for problems in sequences.values():
        solver = make_qp_solver(backend, formulation)
        for p in problems:
            sol = (make_qp_solver(backend, formulation) if cold else solver)(p)
            dq.append(sol.dq if sol.ok else np.full(p.n, np.nan))
            ok.append(sol.ok)
            exact.append(sol.ok and _exact(sol.info))
    return np.concatenate(dq), np.array(ok), np.array(exact)


def freeze(path: Path, keep_problems: bool = False) -> None:
    """Write the sequences and every route's cold steps with the installed qpcom.

    ``keep_problems``: the problems of the file at ``path``, only the steps recomputed.
    """
    if keep_problems:
        with np.load(path) as old:
            data = {k: old[k] for k in old.files if k.split("/")[0] not in _ROUTE_KEYS}
    else:
        data = _pack(build_sequences())
    frozen = _unpack(data)
    for backend, formulation in ROUTES:
        key = f"{backend}/{formulation}/"
        data[key + "dq"], data[key + "ok"], data[key + "exact"] = _run(
            backend, formulation, frozen, cold=True
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)


# ------------------------------------------------------------------ the tests
@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE) as data:
        return {k: data[k] for k in data.files}


def _differing(dq, ref_dq, sequences) -> np.ndarray:
    """The steps (indices) where ``dq`` and ``ref_dq`` differ by more than ``EXACT_ATOL``."""
    n = [p.n for problems in sequences.values() for p in problems]
    step = np.repeat(np.arange(len(n)), n)  # the step of each joint entry
    same = np.abs(dq - ref_dq) <= EXACT_ATOL
    same |= np.isnan(dq) & np.isnan(ref_dq)
    return np.unique(step[~same])


@pytest.mark.parametrize(("backend", "formulation"), ROUTES, ids=[f"{b}-{f}" for b, f in ROUTES])
def test_warm_steps_equal_the_cold_steps(reference, backend, formulation):
    """Every warm step equals the cold path's (run here) to 1e-12, or improves on it.

    A step may differ only where the cold path kept a level whose certificate was not at
    round-off (a polished candidate merely within the acceptance thresholds) and the warm
    step's every level is certified at round-off: it is then the exact minimiser, which
    the cold step was not (docs/qp.md, "The steps did not change").
    """
    if backend not in installed_backends():
        pytest.skip(f"{backend} not installed")
    sequences = _unpack(reference)
    dq, ok, exact = _run(backend, formulation, sequences)
    cold_dq, cold_ok, cold_exact = _run(backend, formulation, sequences, cold=True)
    np.testing.assert_array_equal(ok, cold_ok)
    differs = _differing(dq, cold_dq, sequences)
    improved = exact & ~cold_exact
    assert improved[differs].all(), (
        f"steps {differs[~improved[differs]].tolist()} differ by more than {EXACT_ATOL} "
        "without being a certified improvement"
    )


@pytest.mark.parametrize(("backend", "formulation"), ROUTES, ids=[f"{b}-{f}" for b, f in ROUTES])
def test_cold_steps_equal_the_frozen_steps(reference, backend, formulation):
    """The cold path's steps equal the frozen ones to ``FROZEN_STEP_ATOL``, same ``ok`` flags.

    Not to 1e-12: a step's forward error is the machine's rounding times the condition of
    its level (up to ~1e6 at damping 1e-3), so another BLAS or numpy moves even a step
    certified at round-off (numpy 2.4 moved 48 of the frozen steps by 1e-12 to 3.8e-11).
    The 1e-12 claim is the warm path's against the cold path on one machine
    (:func:`test_warm_steps_equal_the_cold_steps`).
    """
    if backend not in installed_backends():
        pytest.skip(f"{backend} not installed")
    key = f"{backend}/{formulation}/"
    sequences = _unpack(reference)
    dq, ok, _ = _run(backend, formulation, sequences, cold=True)
    np.testing.assert_array_equal(ok, reference[key + "ok"])
    np.testing.assert_allclose(dq, reference[key + "dq"], rtol=0, atol=FROZEN_STEP_ATOL)


@pytest.mark.parametrize("backend", ["daqp", "proxsuite", "osqp"])
def test_a_border_step_calls_no_solver_and_equals_the_solvers_step(reference, backend):
    """At the border the previous step's active set is kept (no QP solved): the step is
    the one the back end's solve and polish give (``warm=False``) to 1e-12."""
    if backend not in installed_backends():
        pytest.skip(f"{backend} not installed")
    problems = _unpack(reference)["arm20 border"]
    warm = QPStepSolver(make_backend(backend), warm=True)
    cold = QPStepSolver(make_backend(backend), warm=False)
    for i, p in enumerate(problems):
        a, b = warm(p), cold(p)
        assert a.ok and b.ok
        assert b.passes == 1
        if i:
            assert a.passes == 0, i
            assert a.info["levels"][0]["accepted"] == "warm active set"
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=EXACT_ATOL)
        np.testing.assert_array_equal(a.clamped, b.clamped)


def test_a_stale_active_set_is_not_kept():
    """An active set that is no longer optimal (a joint to release, a bound crossed)
    fails the exact certificate: the level goes to the solver."""
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    level = LevelQP(H, np.array([-1.0, 1.0]), None, np.array([-1.0, -1.0]), np.ones(2))
    optimal = solve_level(make_backend("proxsuite"), level, PRESETS["default"])
    at_lo, at_hi = optimal.z < 0, optimal.z > 0
    kept = warm_level(level, at_lo, at_hi)
    assert kept is not None and kept.accepted == "warm active set"
    np.testing.assert_allclose(kept.y, optimal.y, rtol=0, atol=EXACT_ATOL)
    assert warm_level(level, ~at_lo & ~at_hi, at_lo | at_hi) is None  # wrong sides
    assert warm_level(level, np.ones(2, bool), np.zeros(2, bool)) is None  # all at lo
    memory: dict = {}
    counting = _Counting(make_backend("daqp" if "daqp" in installed_backends() else "osqp"))
    solve_level(counting, level, PRESETS["default"], 0, memory)
    solve_level(counting, level, PRESETS["default"], 0, memory)
    assert counting.calls == 1  # the second call kept the first one's active set
    memory[0, level.shape_key] = (np.ones(2, bool), np.zeros(2, bool))  # a stale set
    res = solve_level(counting, level, PRESETS["default"], 0, memory)
    assert counting.calls == 2 and res.accepted != "warm active set"
    np.testing.assert_allclose(res.y, optimal.y, rtol=0, atol=EXACT_ATOL)


@pytest.mark.parametrize("backend", ["daqp", "proxsuite", "osqp"])
def test_a_box_level_step_is_the_cic_step(reference, backend):
    """One task level, no posture: the QP step is the unique minimiser of the box-bounded
    damped least squares, which ``cic-active`` computes too; both solve it on its active
    set with the same damped pseudo-inverse, so the steps agree to round-off, at the
    singular border as well (a primal solve there was 2e-12 to 2e-11 off and its raw steps
    wandered along the border)."""
    if backend not in installed_backends():
        pytest.skip(f"{backend} not installed")
    checked = 0
    for problems in _unpack(reference).values():
        # one step solver per sequence of each kind, as a solve makes (both keep state)
        solver = make_qp_solver(backend)
        cic = driver.step_solver("cic-active", None)[0]
        for p in problems:
            sol = solver(p)
            if len(p.jacobians) != 1 or p.posture is not None:
                continue
            assert sol.ok
            np.testing.assert_allclose(sol.dq, cic(p).dq, rtol=0, atol=EXACT_ATOL)
            checked += 1
    assert checked >= 100


class _Counting(Backend):
    """A back end that counts the calls of another."""

    def __init__(self, inner):
        super().__init__({})
        self.inner, self.calls = inner, 0
        self.name, self.solver = inner.name, inner.solver
        self.exact_answers = inner.exact_answers

    def solve(self, level, slot=0):
        self.calls += 1
        return self.inner.solve(level, slot)


def test_a_rows_level_inside_its_box_is_kept_without_the_solver():
    """A level below the first whose minimiser stayed inside its rows (an empty active set)
    is solved at the next step by one Cholesky solve, certified at round-off: no solver
    call, the solver's step to 1e-12."""
    rng = np.random.default_rng(3)
    n = 12
    J = [rng.normal(size=(3, n)), rng.normal(size=(2, n))]
    problem = StepProblem(
        q=np.zeros(n),
        lower=-np.ones(n),
        upper=np.ones(n),
        jacobians=J,
        targets=[1e-3 * rng.normal(size=3), 1e-3 * rng.normal(size=2)],
        weights=[1.0, 1.0],
        posture=None,
        damping=0.01,
        rank_tol=1e-12,
        max_joint_step=np.inf,
    )
    for backend in installed_backends():
        if backend.startswith("qpsolvers:"):
            continue
        warm = make_qp_solver(backend)
        first, second = warm(problem), warm(problem)
        assert first.ok and second.ok and first.passes == 2
        assert second.passes == 0, backend
        assert [lv["accepted"] for lv in second.info["levels"]] == ["warm active set"] * 2
        np.testing.assert_allclose(second.dq, first.dq, rtol=0, atol=EXACT_ATOL)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([1e-2, 1e-8]))
def test_the_warm_rows_solve_keeps_only_the_minimiser(seed, lam2):
    """A general-rows level given its own optimal active set (from a cold solve): the
    range-space solve (Cholesky of H and of the active rows' Schur complement) is the KKT
    system's answer where H is well conditioned, and whatever ``warm_level`` keeps is
    certified at round-off and is the minimiser, also for an ill-conditioned H (λ² = 1e-8
    on a rank-5 JᵀJ)."""
    rng = np.random.default_rng(seed)
    p, r = 8, 12
    A = rng.normal(size=(5, p))
    H = A.T @ A + lam2 * np.eye(p)  # a damped level's H = JᵀJ + λ²I
    C = rng.normal(size=(r, p))
    level = LevelQP(H, rng.normal(size=p), C, -np.ones(r), np.ones(r))
    cold = solve_level(make_backend("proxsuite"), level, PRESETS["default"])
    assert cold.ok and cold.z is not None
    at_lo, at_hi = cold.z < 0, cold.z > 0
    ai = (at_lo | at_hi).nonzero()[0]
    kept = warm_level(level, at_lo, at_hi)
    scale = 1.0 + float(np.abs(cold.y).max())
    if kept is not None:
        assert kept.certificate.exact
        np.testing.assert_allclose(kept.y, cold.y, rtol=0, atol=KKT_SOLVE_RTOL * scale / lam2)
    if lam2 < 1e-4:
        return  # ill conditioned: only the certificate's verdict is claimed
    ours = levels_module._range_space(level, ai, np.where(at_lo, level.lo, level.hi)[ai])
    assert ours is not None
    m = ai.size
    K = np.block([[H, C[ai].T], [C[ai], np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate((-level.g, np.where(at_lo, -1.0, 1.0)[ai])))
    np.testing.assert_allclose(ours[0], sol[:p], rtol=0, atol=KKT_SOLVE_RTOL * scale)
    np.testing.assert_allclose(ours[1], sol[p:], rtol=0, atol=KKT_SOLVE_RTOL * scale)


def test_the_warm_rows_solve_declines_dependent_active_rows():
    """Dependent active rows (row 1 = 2 row 0, consistent bounds): the Schur complement is
    singular, the range-space solve declines and ``warm_level`` leaves the level to the
    solver; the least-squares KKT solve of the polish meets the rows."""
    rng = np.random.default_rng(5)
    p, r = 8, 12
    A = rng.normal(size=(5, p))
    C = rng.normal(size=(r, p))
    C[1] = 2.0 * C[0]
    lo, hi = -np.ones(r), np.ones(r)
    lo[1], hi[1] = -2.0, 2.0
    level = LevelQP(A.T @ A + 1e-2 * np.eye(p), rng.normal(size=p), C, lo, hi)
    act = np.zeros(r, bool)
    act[:3] = True
    assert levels_module._range_space(level, act.nonzero()[0], lo[:3]) is None
    assert warm_level(level, act, np.zeros(r, bool)) is None
    y, _ = levels_module._rows_polish(level, act, act)
    np.testing.assert_allclose(C[:3] @ y, lo[:3], rtol=0, atol=KKT_SOLVE_RTOL)


def test_an_identity_rows_level_is_kept_from_its_active_set():
    """A well-conditioned general-rows level (H = 2I, rows the identity) on its optimal
    set: ``warm_level`` keeps it, the clipped unconstrained minimiser."""
    p = 6
    g = np.array([-3.0, 1.0, -0.5, 4.0, 0.2, -2.5])
    level = LevelQP(2.0 * np.eye(p), g, np.eye(p), -np.ones(p), np.ones(p))
    best = np.clip(-g / 2.0, -1.0, 1.0)
    kept = warm_level(level, best <= -1.0, best >= 1.0)
    assert kept is not None and kept.certificate.exact
    np.testing.assert_allclose(kept.y, best, rtol=0, atol=EXACT_ATOL)


@pytest.mark.parametrize("rows", [False, True], ids=["box", "rows"])
def test_a_row_narrower_than_the_active_tolerance_is_not_certified_from_the_wrong_side(rows):
    """A row whose bounds lie 5e-8 apart (less than ``ACTIVE_ATOL``) held on its lower bound
    while the minimiser pushes it up: the multiplier points to the upper bound, whose slack
    is 5e-8, so the complementarity counts it and the set is not kept (it was, with the
    nearer slack of the two, 0); the solver then finds the minimiser on the upper bound."""
    H, g = np.eye(2), np.array([-1.0, 0.0])
    lo, hi = np.array([0.0, -1.0]), np.array([5e-8, 1.0])
    level = LevelQP(H, g, np.eye(2) if rows else None, lo, hi)
    assert warm_level(level, np.array([True, False]), np.zeros(2, bool)) is None
    res = solve_level(make_backend("proxsuite"), level, PRESETS["default"])
    assert res.ok
    np.testing.assert_allclose(res.y, [5e-8, 0.0], rtol=0, atol=EXACT_ATOL)


def test_an_exception_of_the_warm_solve_goes_to_the_solver(monkeypatch):
    """Whatever the exact solve on the previous set raises, the level goes to the solver
    (never an exception of the step); a NaN Cholesky pivot declines the range-space solve."""
    level = LevelQP(2.0 * np.eye(2), np.array([-1.0, 1.0]), None, -np.ones(2), np.ones(2))
    memory = {(0, level.shape_key): (np.zeros(2, bool), np.zeros(2, bool))}

    def broken(*args):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(levels_module, "warm_level", broken)
    res = solve_level(make_backend("proxsuite"), level, PRESETS["default"], 0, memory)
    assert res.ok and res.accepted != "warm active set"
    np.testing.assert_allclose(res.y, [0.5, -0.5], rtol=0, atol=EXACT_ATOL)
    assert levels_module._cholesky(np.array([[1.0, 0.0], [0.0, np.nan]])) is None


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freeze", type=Path, required=True, help="write the reference here")
    ap.add_argument("--keep-problems", action="store_true", help="recompute the steps only")
    args = ap.parse_args()
    freeze(args.freeze, args.keep_problems)
