"""Speed benchmark of issue 6 (and the step times issue 2 asks for).

Prints, with the versions, settings, tolerances and the machine:

1. one raw ``cic-active`` step (``finish=None``) and one finishing Newton step on
   ``arm20`` against a bare numpy damped-least-squares step written here (error, kinetic
   Jacobian, 2x2 solve), as ratios measured in the same run; the same for ``arm3``;
   the median CIC inner passes per step on the radial border runs;
2. the six rows of issue 11 at the ``arm20`` border (goal (0.3, 0.9), raw steps,
   ``finish=None``): the bare step, the raw ``cic-active`` step at the converged border
   posture and on the approach from the zero posture (200 steps), and the raw ``qp``
   step with DAQP, ProxSuite and OSQP at the border, as ratios measured in the same
   run, with the QP versions and settings (the QP step alone, without the driver, is
   ``comparisons/bench_qp.py``'s);
3. a 360-goal radial outline of ``arm20``, every point converged (stationarity at most
   1e-9), goal by goal and in the batched mode, and the largest distance between the two;
4. the per-step time for chains of 3 to 200 joints with the fitted growth exponent;
5. Pink (``solve_ik`` with a CoM task and a configuration limit) on the same goals, if
   the optional ``peers`` extra is installed (``pip install -e ".[peers]"``).

Usage::

    python comparisons/bench.py                    # prints the table
    python comparisons/bench.py --markdown comparisons/results/bench.md
    python comparisons/bench.py --border-only      # the issue 11 rows only

Times are medians over repeated runs (wall clock, ``time.perf_counter``); CPU time is
printed beside the outline times because the machine may be shared.
"""

from __future__ import annotations

import os

# One BLAS thread: on this shared two-core machine a threaded OpenBLAS made the 200 x 200
# Cholesky of the Newton step 15 times slower (11.7 ms against 0.78 ms). Set the variable
# before running to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import logging  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import qpcom  # noqa: E402
from qpcom.batch import solve_batch  # noqa: E402
from qpcom.methods.pseudoinverse import dls_pinv  # noqa: E402
from qpcom.methods.qp.backends import installed_backends, native_settings, versions  # noqa: E402
from qpcom.optimality import stationarity  # noqa: E402
from qpcom.region.border import radial_goals  # noqa: E402
from qpcom.scenarios import custom_scenario  # noqa: E402
from qpcom.settings import DriverSettings  # noqa: E402

DEFAULTS = DriverSettings().as_dict()

STATIONARITY_BOUND = 1e-9  # the issue's convergence bound [length²/rad]
LINES: list[str] = []


def out(line: str = "") -> None:
    print(line, flush=True)
    LINES.append(line)


def median_per_call(fn, number: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the mean time of ``number`` calls [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return float(np.median(times))


# ---------------------------------------------------------------- the bare numpy step
def make_bare_step(model: qpcom.PlanarChain, goal: np.ndarray, damping: float, max_step: float):
    """Build a plain numpy damped-least-squares CoM step, no limits: what a user writes.

    ``phi = cumsum(q)``; per-body CoM vectors ``u_k = R(phi_k) a_k``; the kinetic Jacobian
    ``J = z x suffix-sums(u)``; ``dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`` with ``e = g - G`` clamped.
    """
    ax, ay = model.com_lever.real.copy(), model.com_lever.imag.copy()
    lam2 = damping * damping
    eye = np.eye(2)

    def step(q):
        phi = np.cumsum(q)
        c, s = np.cos(phi), np.sin(phi)
        u = np.stack((c * ax - s * ay, s * ax + c * ay), axis=1)
        T = np.cumsum(u[::-1], axis=0)[::-1]
        com = np.array((model.com_origin.real, model.com_origin.imag)) + u.sum(axis=0)
        J = np.vstack((-T[:, 1], T[:, 0]))
        e = goal - com
        nrm = np.linalg.norm(e)
        if nrm > max_step:
            e = e * (max_step / nrm)
        y = np.linalg.solve(J @ J.T + lam2 * eye, e)
        return q + J.T @ y

    return step


def make_tuned_bare_step(model, goal: np.ndarray, damping: float, max_step: float):
    """Build the step of :func:`make_bare_step` hand-tuned for numpy's per-call costs.

    Complex rotations, ``ndarray`` methods instead of numpy's Python wrappers, the 2x2
    system solved in scalar arithmetic. Shown beside the target's baseline (which is the
    step as a user writes it, the issue's ~25 µs calibration) so the ratio can be read
    against both.
    """
    a_c = model.com_lever
    gc = complex(goal[0], goal[1]) - model.com_origin
    lam2 = damping * damping

    def step(q):
        u = a_c * np.exp(1j * q.cumsum())
        T = u[::-1].cumsum()[::-1]
        e = gc - complex(u.sum())
        nrm = abs(e)
        if nrm > max_step:
            e *= max_step / nrm
        jx, jy = -T.imag, T.real
        a, b, c = jx.dot(jx) + lam2, jx.dot(jy), jy.dot(jy) + lam2
        det = a * c - b * b
        y0 = (c * e.real - b * e.imag) / det
        y1 = (a * e.imag - b * e.real) / det
        return q + y0 * jx + y1 * jy

    return step


def per_step(model, goal, q, method_opts: dict, steps: int, repeat: int) -> tuple[float, object]:
    """Median wall time of one driver step: a ``steps``-step solve with ``tol=0``."""
    tasks = [qpcom.CoMTask(goal)]
    res = None

    def run():
        nonlocal res
        res = qpcom.solve(model, tasks, q, tol=0.0, max_iters=steps, **method_opts)

    t = median_per_call(run, 1, repeat) / steps
    return t, res


def interleaved(fns: dict, repeat: int) -> dict:
    """Time ``fns`` (name -> (callable, calls per block)): per-call wall and CPU times.

    The blocks are interleaved repeat by repeat so that a change of the machine's load
    between blocks hits every entry alike; medians over the repeats [s].
    """
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeat):
        for k, (fn, calls) in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall[k].append((time.perf_counter() - t0) / calls)
            cpu[k].append((time.process_time() - c0) / calls)
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k]))) for k in fns}


def bare_step_check(model, goal, q, bare) -> float:
    """Return the largest difference between the bare step and qpcom's ``J⁺ clamp(e)``.

    qpcom's own unconstrained damped least-squares step (SVD pseudo-inverse) at ``q``:
    the baseline computes the same step, no more and no less.
    """
    e, J = qpcom.CoMTask(goal).evaluate(model, model.frames(q))
    nrm = np.linalg.norm(e)
    e = e * (DEFAULTS["max_step"] / nrm) if nrm > DEFAULTS["max_step"] else e
    ref = dls_pinv(J, DEFAULTS["damping"]) @ e
    return float(np.abs((bare(q) - q) - ref).max())


def bench_steps(name: str, repeat: int) -> dict:
    sc = qpcom.scenario(name)
    m = sc.model
    goals = radial_goals(sc, 36)
    goal = goals[5]
    tasks = [qpcom.CoMTask(goal)]
    border = qpcom.solve(m, tasks, sc.q0)
    bare = make_bare_step(m, goal, DEFAULTS["damping"], DEFAULTS["max_step"])
    qb = border.q.copy()
    steps, calls = 300, 1000
    runs = {}

    def solve_with(key, **opts):
        def run():
            runs[key] = qpcom.solve(m, tasks, qb, tol=0.0, max_iters=steps, **opts)

        return run, steps

    tuned = make_tuned_bare_step(m, goal, DEFAULTS["damping"], DEFAULTS["max_step"])

    def bare_block():
        for _ in range(calls):
            bare(qb)

    def tuned_block():
        for _ in range(calls):
            tuned(qb)

    # Steps at the border (the steady state of tracking it: limits active, set known):
    # raw (finish=None) and finished (each step after the first a Newton step).
    t = interleaved(
        {
            "bare": (bare_block, calls),
            "tuned": (tuned_block, calls),
            "raw": solve_with("raw", finish=None),
            "newton": solve_with("newton", finish="newton"),
        },
        repeat,
    )
    t_bare, t_raw, t_newton = t["bare"][0], t["raw"][0], t["newton"][0]
    r_raw, r_newton = runs["raw"], runs["newton"]
    newton_share = r_newton.newton_steps / r_newton.iterations
    # Raw steps from the zero posture, radial goals (the approach, passes as they come).
    raw_runs = []
    t0 = time.perf_counter()
    for g in goals:
        raw_runs.append(qpcom.solve(m, [qpcom.CoMTask(g)], sc.q0, finish=None, max_iters=100))
    t_approach = (time.perf_counter() - t0) / sum(r.iterations for r in raw_runs)
    passes_raw = np.concatenate([r.passes for r in raw_runs])
    fin_runs = [qpcom.solve(m, [qpcom.CoMTask(g)], sc.q0) for g in goals]
    passes_fin = np.concatenate([r.passes for r in fin_runs])
    return {
        "name": name,
        "times": t,
        "bare_check": bare_step_check(m, goal, qb, bare),
        "tuned_check": bare_step_check(m, goal, qb, tuned),
        "bare": t_bare,
        "raw": t_raw,
        "raw_passes": float(np.median(r_raw.passes)),
        "newton": t_newton,
        "newton_share": newton_share,
        "approach": t_approach,
        "passes_raw_median": float(np.median(passes_raw)),
        "passes_raw_mean": float(np.mean(passes_raw)),
        "passes_fin_median": float(np.median(passes_fin)),
        "passes_fin_mean": float(np.mean(passes_fin)),
    }


# ---------------------------------------------------------------- issue 11: the border
BORDER_GOAL = np.array([0.3, 0.9])
"""Issue 11's goal for arm20: far outside the region; 8 joints on a limit at the border."""

QP_ROUTES = ("daqp", "proxsuite", "osqp")


def bench_border(repeat: int, steps: int = 100, approach_steps: int = 200) -> dict:
    """Issue 11's six rows in one run: per-step wall and CPU times of raw driver steps.

    The border posture is the finished ``cic-active`` solve's. Every row but the bare
    step is ``qpcom.solve(..., finish=None, tol=0, max_iters=steps)`` divided by its
    steps: from the border posture for ``cic-active`` and each QP back end (prioritized
    formulation, ``default`` tolerance preset), and from the zero posture
    (``approach_steps``) for the approach. The blocks are interleaved (:func:`interleaved`).
    """
    sc = qpcom.scenario("arm20")
    m = sc.model
    tasks = [qpcom.CoMTask(BORDER_GOAL)]
    border = qpcom.solve(m, tasks, sc.q0)
    qb = border.q.copy()
    bare = make_bare_step(m, BORDER_GOAL, DEFAULTS["damping"], DEFAULTS["max_step"])
    calls = 1000
    runs: dict = {}

    def bare_block():
        for _ in range(calls):
            bare(qb)

    def solve_with(key, q0, n, **opts):
        def run():
            runs[key] = qpcom.solve(m, tasks, q0, tol=0.0, max_iters=n, finish=None, **opts)

        return run, n

    fns = {
        "bare": (bare_block, calls),
        "cic-active border": solve_with("cic-active border", qb, steps),
        "cic-active approach": solve_with("cic-active approach", sc.q0, approach_steps),
    }
    routes = [r for r in QP_ROUTES if r in installed_backends()]
    for r in routes:
        fns[f"qp {r}"] = solve_with(f"qp {r}", qb, steps, method="qp", backend=r)
    t = interleaved(fns, repeat)
    return {
        "times": t,
        "runs": runs,
        "routes": routes,
        "at_limits": len(border.at_limits),
        "border_status": border.status.value,
        "bare_check": bare_step_check(m, BORDER_GOAL, qb, bare),
        "steps": steps,
        "approach_steps": approach_steps,
    }


def report_border(b: dict, repeat: int) -> None:
    """Print the issue 11 table of :func:`bench_border`."""
    t, runs = b["times"], b["runs"]
    bare, cic = t["bare"][0], t["cic-active border"][0]
    out(
        f"## Issue 11: raw steps at the arm20 border (goal ({BORDER_GOAL[0]:g}, "
        f"{BORDER_GOAL[1]:g}), finish=None; border posture: the finished cic-active solve, "
        f"{b['border_status']}, {b['at_limits']} joints on a limit)"
    )
    out(
        "| step | µs (wall) | × bare DLS step | × cic-active border step (target) | "
        "ratio to bare from CPU time | passes per step: median (max) |"
    )
    out("|---|---|---|---|---|---|")
    targets = {"qp daqp": "2", "qp proxsuite": "4"}
    rows = [
        ("bare numpy DLS step (error, kinetic Jacobian, 2×2 solve, error clamp)", "bare"),
        (f"cic-active, at the converged border posture ({b['steps']} steps)", "cic-active border"),
        (f"cic-active, approach from the zero posture ({b['approach_steps']} steps)",
         "cic-active approach"),
    ] + [(f"qp {r}, at the border ({b['steps']} steps)", f"qp {r}") for r in b["routes"]]  # fmt: skip
    for label, key in rows:
        wall, cpu = t[key]
        run = runs.get(key)
        passes = "1 (1)" if run is None else f"{np.median(run.passes):g} ({run.passes.max()})"
        vs_cic = "" if key == "bare" else f"{wall / cic:.2f}"
        if key in targets:
            vs_cic += f" (≤ {targets[key]})"
        out(
            f"| {label} | {us(wall)} | {wall / bare:.2f} | {vs_cic} | {cpu / t['bare'][1]:.2f} "
            f"| {passes} |"
        )
    qp = runs.get(f"qp {b['routes'][0]}") if b["routes"] else None
    drift = (
        ""
        if qp is None
        else f" Over the {b['steps']} raw qp steps the posture moves by "
        f"{np.abs(qp.q - runs['cic-active border'].q).max():.1e} rad (largest joint) from "
        "where the cic-active steps leave it: a box level's exact solve is the CIC "
        "kernel's damped pseudo-inverse, so at the border both take the same steps (a "
        "primal solve's rounding made raw QP steps wander along this singular border, "
        "SPEC 2, before qpcom 0.3.1). The QP step alone, on the same border problems, is "
        "comparisons/bench_qp.py's."
    )
    out(
        "Every row is a full driver step (kinematics, step, commit, safeguard) but the bare "
        "step; blocks interleaved, medians over "
        f"{repeat} repeats (wall clock; CPU time from process_time). bare step = qpcom's "
        f"unconstrained J⁺ clamp(e) to {b['bare_check']:.1e} at the border posture.{drift}"
    )
    for r in b["routes"]:
        settings = runs[f"qp {r}"].settings["qp"]
        out(
            f"qp {r}: formulation {settings['formulation']}, tolerance preset "
            f"{settings['tolerance']}, solver settings {native_settings(r, settings['tolerance'])}"
        )
    out("QP versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))


# ---------------------------------------------------------------- the outline
def bench_outline(K: int, repeat: int) -> dict:
    sc = qpcom.scenario("arm20")
    m = sc.model
    goals = radial_goals(sc, K)
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        seq = [qpcom.solve(m, [qpcom.CoMTask(g)], sc.q0) for g in goals]
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    bwalls, bcpus = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        batch = solve_batch(m, goals, sc.q0)
        bwalls.append(time.perf_counter() - t0)
        bcpus.append(time.process_time() - c0)
    stat_seq = np.array([stationarity(m, [qpcom.CoMTask(g)], r.q) for g, r in zip(goals, seq)])
    stat_batch = np.array([stationarity(m, [qpcom.CoMTask(g)], q) for g, q in zip(goals, batch.q)])
    p_seq = np.array([m.com(r.q) for r in seq])
    return {
        "K": K,
        "seq_wall": float(np.median(walls)),
        "seq_cpu": float(np.median(cpus)),
        "batch_wall": float(np.median(bwalls)),
        "batch_cpu": float(np.median(bcpus)),
        "seq_converged": int(sum(r.converged for r in seq)),
        "seq_max_stat": float(stat_seq.max()),
        "seq_ok": int(np.sum(stat_seq <= STATIONARITY_BOUND)),
        "batch_converged": int(batch.converged.sum()),
        "batch_max_stat": float(stat_batch.max()),
        "batch_ok": int(np.sum(stat_batch <= STATIONARITY_BOUND)),
        "max_point_diff": float(np.abs(p_seq - batch.com).max()),
        "steps_median": float(np.median([r.iterations for r in seq])),
        "batched_steps": int(batch.step_seconds.size),
    }


# ---------------------------------------------------------------- growth with n
def bench_growth(sizes, repeat: int) -> dict:
    rows = []
    for n in sizes:
        L = np.full(n, 1.0 / n)
        lim = np.full(n, np.radians(10.0))
        m = qpcom.PlanarChain(L, L.copy(), -lim, lim)
        sc = custom_scenario(m, name=f"chain{n}")
        goal = radial_goals(sc, 36)[5]
        border = qpcom.solve(m, [qpcom.CoMTask(goal)], sc.q0, max_iters=2000)
        bare = make_bare_step(m, goal, DEFAULTS["damping"], DEFAULTS["max_step"])
        qb = border.q.copy()
        t_bare = median_per_call(lambda qb=qb, bare=bare: bare(qb), 500, repeat)
        t_raw, _ = per_step(m, goal, border.q, {"finish": None}, 100, repeat)
        t_newton, r = per_step(m, goal, border.q, {"finish": "newton"}, 100, repeat)
        rows.append((n, t_bare, t_raw, t_newton, r.newton_steps >= r.iterations - 1))
    arr = np.array([r[:4] for r in rows])
    logn = np.log(arr[:, 0])
    fits = {
        key: float(np.polyfit(logn, np.log(arr[:, col]), 1)[0])
        for key, col in (("bare", 1), ("raw", 2), ("newton", 3))
    }
    return {"rows": rows, "fits": fits}


# ---------------------------------------------------------------- peers (Pink)
def pink_arm20():
    """arm20 as a Pinocchio model: 20 revolute-z joints, uniform rods along x."""
    import pinocchio as pin

    sc = qpcom.scenario("arm20")
    m = sc.model
    model = pin.Model()
    parent = 0
    for i in range(m.n):
        L, mass = float(m.lengths[i]), float(m.masses[i])
        placement = pin.SE3(np.eye(3), np.array([float(m.offsets[i, 0]), 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
        rod = pin.Inertia(
            mass, np.array([L / 2, 0.0, 0.0]), np.diag([1e-9, mass * L * L / 12, mass * L * L / 12])
        )
        model.appendBodyToJoint(jid, rod, pin.SE3.Identity())
        parent = jid
    model.lowerPositionLimit = m.lower.copy()
    model.upperPositionLimit = m.upper.copy()
    return sc, model


def bench_pink(K: int, steps: int, solvers) -> dict | None:
    try:
        pin = importlib.import_module("pinocchio")
        pink = importlib.import_module("pink")
    except ImportError:
        return None
    from pink.exceptions import NoSolutionFound
    from pink.limits import ConfigurationLimit

    logging.getLogger().setLevel(logging.ERROR)  # Pink warns on every limit overshoot
    from pink.tasks import ComTask

    sc, model = pink_arm20()
    m = sc.model
    data = model.createData()
    # The two models agree: the CoM of a random posture.
    q = np.random.default_rng(0).uniform(m.lower, m.upper)
    pin.centerOfMass(model, data, q)
    model_gap = float(np.abs(data.com[0][:2] - m.com(q)).max())
    goals = radial_goals(sc, K)
    limit = ConfigurationLimit(model)
    res = {
        "versions": {"pin": pin.__version__, "pink": getattr(pink, "__version__", "?")},
        "model_gap": model_gap,
        "solvers": {},
    }
    for solver in solvers:
        step_times, converged, failed = [], 0, 0
        for g in goals:
            task = ComTask(cost=1.0)
            task.set_target(np.array([g[0], g[1], 0.0]))
            conf = pink.Configuration(model, data, sc.q0.copy())
            for _ in range(steps):
                t0 = time.perf_counter()
                try:
                    v = pink.solve_ik(
                        conf, [task], 1.0, solver=solver, damping=DEFAULTS["damping"] ** 2,
                        limits=[limit], safety_break=False,
                    )  # fmt: skip
                except NoSolutionFound:
                    failed += 1  # the QP became infeasible (a joint drifted past a limit)
                    break
                conf.integrate_inplace(v, 1.0)
                step_times.append(time.perf_counter() - t0)
                qq = np.clip(conf.q, m.lower, m.upper)
                if stationarity(m, [qpcom.CoMTask(g)], qq) <= STATIONARITY_BOUND:
                    converged += 1
                    break
        res["solvers"][solver] = {
            "step": float(np.median(step_times)),
            "converged": converged,
            "failed": failed,
            "seconds": float(np.sum(step_times)),  # solve_ik + integrate, no checks
        }
    # qpcom on the same goals, goal by goal (default finish, cic-active).
    t0 = time.perf_counter()
    ours = [qpcom.solve(m, [qpcom.CoMTask(g)], sc.q0) for g in goals]
    res["qpcom_seconds"] = time.perf_counter() - t0
    res["qpcom_step"] = float(np.median(np.concatenate([r.step_seconds for r in ours])))
    res["qpcom_converged"] = int(
        sum(
            stationarity(m, [qpcom.CoMTask(g)], r.q) <= STATIONARITY_BOUND
            for g, r in zip(goals, ours)
        )
    )
    res["K"], res["steps"] = K, steps
    return res


# ---------------------------------------------------------------- report
def header() -> None:
    mods = ["numpy", "scipy", "qpsolvers", "osqp", "proxsuite", "daqp", "pinocchio", "pink"]
    vers = []
    for name in mods:
        try:
            mod = importlib.import_module(name)
            ver = getattr(mod, "__version__", None)
            if ver is None:  # daqp has no __version__: ask the installed distribution
                from importlib.metadata import PackageNotFoundError, version

                try:
                    ver = version({"pinocchio": "pin", "pink": "pin-pink"}.get(name, name))
                except PackageNotFoundError:
                    ver = "?"
            vers.append(f"{name} {ver}")
        except ImportError:
            vers.append(f"{name} (not installed)")
    out(f"qpcom {qpcom.__version__}, Python {platform.python_version()}; " + ", ".join(vers))
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    out(
        f"machine: {platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores, "
        f"load average {', '.join(f'{x:.2f}' for x in load)} at start"
    )
    keys = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
    blas = {k: os.environ[k] for k in keys if k in os.environ}
    out(f"BLAS environment: {blas} (OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset unless listed)")
    out(
        f"driver settings (qpcom.settings.DriverSettings defaults): max_step {DEFAULTS['max_step']}, damping "
        f"{DEFAULTS['damping']}, tol {DEFAULTS['tol']} (stationarity, length²/rad), "
        f"max_iters {DEFAULTS['max_iters']}, safeguard backtrack, finish newton unless said"
    )
    out(f"convergence bound of the issue: stationarity <= {STATIONARITY_BOUND:g}")


def us(t: float) -> str:
    return f"{t * 1e6:.1f} µs"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="repeats per median")
    ap.add_argument("--goals", type=int, default=360, help="goals of the radial outline")
    ap.add_argument("--peer-goals", type=int, default=360, help="goals for the Pink run")
    ap.add_argument("--peer-steps", type=int, default=200, help="step budget per goal, Pink")
    ap.add_argument("--sizes", default="3,20,50,100,200", help="chain sizes for target 4")
    ap.add_argument("--no-peers", action="store_true", help="skip the Pink comparison")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    ap.add_argument("--border-only", action="store_true", help="only issue 11's border rows")
    args = ap.parse_args(argv)

    header()
    out()
    report_border(bench_border(args.repeat), args.repeat)
    out()
    if args.border_only:
        write_markdown(args.markdown)
        return 0
    out("## Target 1: one step on arm20 (and arm3) against a bare numpy DLS step")
    out(
        "| model | bare DLS step | raw cic-active step (ratio, bound 1.5) | Newton finish step (ratio, bound 3) | ratios from CPU time (raw, Newton) | raw step on the approach (ratio; no bound: issue 11's approach bound is its own table's) | CIC passes/step raw: median (mean) | with finish: median (mean) |"
    )
    out("|---|---|---|---|---|---|---|---|")
    checks = []
    for name in ("arm20", "arm3"):
        r = bench_steps(name, args.repeat)
        t = r["times"]
        checks.append((name, r["bare_check"], r["tuned_check"], t["tuned"][0], r["raw"]))
        out(
            f"| {name} | {us(r['bare'])} | {us(r['raw'])} ({r['raw'] / r['bare']:.2f}) | "
            f"{us(r['newton'])} ({r['newton'] / r['bare']:.2f}) | "
            f"{t['raw'][1] / t['bare'][1]:.2f}, {t['newton'][1] / t['bare'][1]:.2f} | "
            f"{us(r['approach'])} ({r['approach'] / r['bare']:.2f}) | {r['passes_raw_median']:g} "
            f"({r['passes_raw_mean']:.2f}) | {r['passes_fin_median']:g} ({r['passes_fin_mean']:.2f}) |"
        )
    out(
        "bare DLS step (written in this script): phi = cumsum(q), u_k = R(phi_k) a_k, "
        "G = base + sum u, J = z x suffix-sums(u), e = g - G clamped to max_step, "
        "y = solve(J Jᵀ + λ² I, e), q + Jᵀ y; it equals qpcom's unconstrained step "
        "J⁺ clamp(e) (SVD pseudo-inverse) to "
        + ", ".join(f"{c[1]:.1e} on {c[0]}" for c in checks)
        + " (largest joint difference at the measured posture). The same step hand-tuned for "
        "numpy's per-call costs (complex rotations, ndarray methods, the 2x2 system in scalar "
        "arithmetic; equal to J⁺ clamp(e) to "
        + ", ".join(f"{c[2]:.1e}" for c in checks)
        + ") costs "
        + ", ".join(
            f"{us(c[3])} on {c[0]} (raw step / tuned bare step {c[4] / c[3]:.2f})" for c in checks
        )
        + ": the bound is stated against the step as a user writes it."
    )
    out(
        "raw/Newton step: a full driver step (kinematics, stationarity test, step, commit, "
        "safeguard) at a border posture, per step of 300-step solves with tol=0; blocks of "
        "bare steps, raw and Newton solves interleaved, medians over "
        f"{args.repeat} repeats (wall clock; the CPU-time ratios are process_time's); "
        "approach: mean step of raw solves (100 steps) from the zero posture to 36 "
        "radial goals; passes on those 36 radial runs, raw (100 steps) and finished (to "
        "convergence)."
    )
    out()
    out(
        f"## Target 3: {args.goals}-goal radial outline of arm20 (radius 2 x reach around the start CoM)"
    )
    o = bench_outline(args.goals, args.repeat)
    out(
        "| mode | wall time (bound) | CPU time | converged | stationarity <= 1e-9 | max stationarity |"
    )
    out("|---|---|---|---|---|---|")
    out(
        f"| goal by goal, cic-active + Newton finish | {o['seq_wall']:.3f} s (0.5 s) | "
        f"{o['seq_cpu']:.3f} s | {o['seq_converged']}/{o['K']} | {o['seq_ok']}/{o['K']} | "
        f"{o['seq_max_stat']:.1e} |"
    )
    out(
        f"| batched (solve_batch) | {o['batch_wall']:.3f} s (0.1 s) | {o['batch_cpu']:.3f} s | "
        f"{o['batch_converged']}/{o['K']} | {o['batch_ok']}/{o['K']} | {o['batch_max_stat']:.1e} |"
    )
    out(
        f"largest distance between the batched and goal-by-goal points: "
        f"{o['max_point_diff']:.1e} (bound 1e-9); median steps per goal {o['steps_median']:g}, "
        f"batched steps {o['batched_steps']}; times are medians over {args.repeat} repeats "
        "(wall clock and process_time; the CPU time is the one other engineers' load on "
        "this shared machine does not inflate)"
    )
    out()
    sizes = [int(s) for s in args.sizes.split(",")]
    out(
        "## Target 4: per-step time against the number of joints (chain, ±10°, at a border posture)"
    )
    gr = bench_growth(sizes, args.repeat)
    out("| n | bare DLS step | raw cic-active step | Newton finish step |")
    out("|---|---|---|---|")
    for n, tb, tr, tn, all_newton in gr["rows"]:
        note = "" if all_newton else " (not all Newton)"
        out(f"| {n} | {us(tb)} | {us(tr)} | {us(tn)}{note} |")
    f = gr["fits"]
    out(
        f"fitted exponent t ~ n^p: bare p = {f['bare']:.2f}, raw cic-active p = {f['raw']:.2f}, "
        f"Newton p = {f['newton']:.2f} (dense n x n Cholesky; O(n^3) asymptotically)"
    )
    out()
    out("## Target 5: peers side by side (Pink solve_ik, CoM task + configuration limit)")
    pk = None
    if not args.no_peers:
        solvers = [s for s in ("proxqp", "daqp") if importlib.util.find_spec(
            {"proxqp": "proxsuite", "daqp": "daqp"}[s]) is not None]  # fmt: skip
        pk = bench_pink(args.peer_goals, args.peer_steps, solvers)
    if pk is None:
        out(
            "skipped: --no-peers, or the optional peers extra is not installed "
            '(pip install -e ".[peers]")'
        )
    else:
        out(
            f"pin {pk['versions']['pin']}, pink {pk['versions']['pink']}; models agree to "
            f"{pk['model_gap']:.1e} (CoM of a random posture); {pk['K']} radial goals, "
            f"{pk['steps']} steps each at most, dt = 1, damping λ² = {DEFAULTS['damping'] ** 2:g}"
        )
        out(
            "| solver | median step | ratio to qpcom cic-active step | converged (stationarity <= 1e-9) "
            "| QP infeasible | total step time |"
        )
        out("|---|---|---|---|---|---|")
        for solver, s in pk["solvers"].items():
            out(
                f"| Pink + {solver} | {us(s['step'])} | {s['step'] / pk['qpcom_step']:.1f} | "
                f"{s['converged']}/{pk['K']} | {s['failed']} | {s['seconds']:.2f} s |"
            )
        out(
            f"| qpcom cic-active (+ Newton finish) | {us(pk['qpcom_step'])} | 1.0 | "
            f"{pk['qpcom_converged']}/{pk['K']} | 0 | {pk['qpcom_seconds']:.2f} s |"
        )
        out("qpcom's step time here is the driver's own per-step timer (median).")
    write_markdown(args.markdown)
    return 0


def write_markdown(path: Path | None) -> None:
    """Write the printed lines to ``path`` (nothing when ``None``)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "# Speed benchmark (issues 6 and 11)\n\n"
        f"Made by `python comparisons/bench.py --markdown {path}`.\n\n" + "\n".join(LINES) + "\n"
    )


if __name__ == "__main__":
    sys.exit(main())
