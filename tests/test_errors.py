"""Bad input gets a typed error naming the parameter, what was expected and what came."""

from __future__ import annotations

import numpy as np
import pytest

import qpcom

INF = np.inf


def chain(**overrides):
    kw = {"lengths": [1.0, 1.0], "masses": [1.0, 1.0], "lower": [-1.0, -1.0], "upper": [1.0, 1.0]}
    kw.update(overrides)
    return qpcom.PlanarChain(**kw)


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        ({"masses": [1.0, 1.0, 1.0]}, r"masses: expected 2 values"),
        ({"lower": [-1.0]}, r"lower: expected 2 joint limits"),
        ({"masses": [0.0, 0.0]}, r"total mass > 0"),
        ({"masses": [1.0, -0.5]}, r"masses: expected values >= 0"),
        ({"lengths": [1.0, -1.0]}, r"lengths: expected values >= 0"),
        ({"lower": [0.5, -1.0], "upper": [0.2, 1.0]}, r"lower\[0\] > upper\[0\]"),
        ({"lower": [np.nan, -1.0]}, r"lower: expected numbers or \+-inf, got NaN"),
        ({"lengths": [1.0, np.nan]}, r"lengths: expected finite values"),
        ({"lower": [INF, -1.0], "upper": [INF, 1.0]}, r"leaves no admissible angle"),
        ({"tip_mass": -1.0}, r"tip_mass: expected a finite number >= 0"),
        ({"lengths": [[1.0, 1.0]]}, r"lengths: expected a 1-D vector"),
        # a subnormal total mass lost the mass fractions: the CoM came out NaN
        ({"masses": [1e-310, 1e-310]}, r"masses: expected a total mass .* normal float"),
        ({"masses": [True, True]}, r"masses: expected .* got booleans"),
        ({"names": "ab"}, r"names: expected a sequence of 2 strings"),
        ({"names": ["a", 1]}, r"names: expected non-empty strings, got 1"),
        ({"names": ["a", "a"]}, r"names: expected distinct names, got \['a'\]"),
    ],
)
def test_bad_model_parameters(overrides, pattern):
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        chain(**overrides)


def test_bad_tree_parents():
    with pytest.raises(
        qpcom.InvalidInputError, match=r"parents\[1\]: expected -1 \(base\) or a body index below 1"
    ):
        qpcom.PlanarTree([-1, 1], [1, 1], [1, 1], [-1, -1], [1, 1])


def test_bad_point_mass_body():
    with pytest.raises(qpcom.InvalidInputError, match=r"point_masses\[0\].body"):
        chain(point_masses=[(5, (0, 0), 1.0)])


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda: qpcom.CoMTask([np.nan, 0.0]), r"goal: expected finite values"),
        (lambda: qpcom.CoMTask([1.0, np.inf]), r"goal: expected finite values"),
        (lambda: qpcom.CoMTask([1.0, 2.0, 3.0, 4.0]), r"goal: expected 2 or 3 values, got 4"),
        (lambda: qpcom.CoMTask([1.0, 2.0], axes="xx"), r"axes: expected distinct letters"),
        (lambda: qpcom.CoMTask([1.0, 2.0], axes="xyz"), r"goal: expected shape \(3,\)"),
        (lambda: qpcom.EffectorTask("far"), r"target: expected a vector of numbers"),
        (lambda: qpcom.PostureTask([0.0, 0.0], gain=2.0), r"gain: expected a value in \(0, 1\]"),
        (lambda: qpcom.CoMTask([0.0, 0.0], weight=0.0), r"weight: expected a finite number > 0"),
    ],
)
def test_bad_tasks(make, pattern):
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        make()


def test_spatial_com_goal_refused_by_a_planar_figure():
    model = chain()
    with pytest.raises(qpcom.InvalidInputError, match=r"axes: a planar figure has axes 'xy'"):
        qpcom.solve(model, [qpcom.CoMTask([0.1, 0.2, 0.3], axes="xyz")], np.zeros(model.n))
    with pytest.raises(qpcom.InvalidInputError, match=r"goal: expected 2 values for axes 'xy'"):
        qpcom.solve(model, [qpcom.CoMTask([0.1, 0.2, 0.3])], np.zeros(model.n))


def test_bad_solve_arguments():
    model = chain()
    task = [qpcom.CoMTask([1.0, 0.5])]
    with pytest.raises(
        qpcom.InvalidInputError, match=r"q0\[0\]: expected a posture inside the joint limits"
    ):
        qpcom.solve(model, task, [2.0, 0.0])
    with pytest.raises(qpcom.InvalidInputError, match=r"q0: expected finite values"):
        qpcom.solve(model, task, [np.nan, 0.0])
    with pytest.raises(qpcom.InvalidInputError, match=r"q0: expected shape \(2,\)"):
        qpcom.solve(model, task, [0.0, 0.0, 0.0])
    with pytest.raises(qpcom.InvalidInputError, match=r"max_step: expected a finite number > 0"):
        qpcom.solve(model, task, [0.0, 0.0], max_step=0.0)
    with pytest.raises(qpcom.InvalidInputError, match=r"max_iters: expected an integer >= 1"):
        qpcom.solve(model, task, [0.0, 0.0], max_iters=0)
    with pytest.raises(qpcom.InvalidInputError, match=r"damping: expected a finite number >= 0"):
        qpcom.solve(model, task, [0.0, 0.0], damping=-1.0)
    with pytest.raises(qpcom.InvalidInputError, match=r"tasks: expected at least one task"):
        qpcom.solve(model, [], [0.0, 0.0])
    with pytest.raises(qpcom.InvalidInputError, match=r"must be the last"):
        qpcom.solve(model, [qpcom.PostureTask([0.0, 0.0]), task[0]], [0.0, 0.0])
    with pytest.raises(
        qpcom.InvalidInputError, match=r"PostureTask.rest: expected 2 angles, got 3"
    ):
        qpcom.solve(model, [task[0], qpcom.PostureTask([0.0, 0.0, 0.0])], [0.0, 0.0])
    with pytest.raises(qpcom.InvalidInputError, match=r"EffectorTask.body"):
        qpcom.solve(model, [qpcom.EffectorTask([1.0, 1.0], body=7)], [0.0, 0.0])


def test_unknown_names_list_the_valid_ones():
    model = chain()
    with pytest.raises(
        qpcom.UnknownNameError,
        match=r"unknown method 'cic2'; expected one of: naive, cic, cic-clamp, cic-active",
    ):
        qpcom.solve(model, [qpcom.CoMTask([1.0, 0.5])], [0.0, 0.0], method="cic2")
    with pytest.raises(
        qpcom.UnknownNameError, match=r"unknown scenario 'arm4'; expected one of: two-link, arm3"
    ):
        qpcom.scenario("arm4")
    with pytest.raises(qpcom.UnknownNameError, match=r"unknown cascade"):
        qpcom.solve(model, [qpcom.CoMTask([1.0, 0.5])], [0.0, 0.0], cascade="nested")


def test_every_error_is_a_qpcom_error():
    for cls in (
        qpcom.InvalidInputError,
        qpcom.UnknownNameError,
        qpcom.SolverError,
        qpcom.SolverNotInstalledError,
    ):
        assert issubclass(cls, qpcom.QpcomError)


# --- issue 12 item 15: every bad input a qpcom error naming the parameter -------------


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        ({"lower": ["a", -1.0]}, r"lower: expected"),
        ({"upper": [1.0, "b"]}, r"upper: expected"),
        ({"tip_mass": "heavy"}, r"tip_mass: expected a number"),
        ({"tip_mass": "2"}, r"tip_mass: expected a number"),
        ({"tip_mass": [1.0]}, r"tip_mass: expected a number"),
        ({"tip_mass": None}, r"tip_mass: expected a number"),
        ({"point_masses": [("tip", (0.0, 0.0), 1.0)]}, r"point_masses\[0\]\.body"),
        ({"point_masses": [(1, (0.0, 0.0), "x")]}, r"point_masses\[0\]\.mass"),
        ({"lengths": [1e308, 1e308], "masses": [1e308, 1e308]}, r"lengths/masses: .*overflow"),
        ({"lengths": [1.0 + 1j, 1.0]}, r"lengths: expected real numbers"),
        ({"offsets": [[0.0, "x"], [1.0, 0.0]]}, r"offsets: expected"),
    ],
)
def test_bad_model_parameters_of_every_type(overrides, pattern):
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        chain(**overrides)


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        ({"max_joint_step": "big"}, r"max_joint_step: expected a number > 0 or inf"),
        ({"max_joint_step": None}, r"max_joint_step: expected a number > 0 or inf"),
        ({"max_step": "0.1"}, r"max_step: expected a number"),
        ({"formulation": "weighted"}, r"formulation: only used with method='qp'"),
        ({"tolerance": "high"}, r"tolerance: only used with method='qp'"),
        ({"backend": "osqp"}, r"backend: only used with method='qp'"),
        ({"stepsize": 0.1}, r"stepsize: not a setting of solve"),
        ({"settings": {"tol": 1e-3}}, r"settings: expected a DriverSettings"),
    ],
)
def test_bad_solve_options(options, pattern):
    m = chain()
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        qpcom.solve(m, [qpcom.CoMTask([1.0, 1.0])], np.zeros(2), **options)


@pytest.mark.parametrize("model", [None, "arm3", 3.0])
def test_solve_needs_a_model(model):
    with pytest.raises(qpcom.InvalidInputError, match="model: expected a PlanarTree"):
        qpcom.solve(model, [qpcom.CoMTask([1.0, 1.0])], np.zeros(2))


def test_a_scenario_passed_as_the_model_is_named():
    sc = qpcom.scenario("arm3")
    with pytest.raises(qpcom.InvalidInputError, match=r"pass scenario\.model"):
        qpcom.solve(sc, sc.tasks, sc.q0)
    with pytest.raises(qpcom.InvalidInputError, match=r"pass scenario\.model"):
        qpcom.solve_batch(sc, [[5.0, 0.0]], sc.q0)


def test_scenario_needs_a_name():
    with pytest.raises(qpcom.UnknownNameError, match="unknown scenario"):
        qpcom.scenario(["arm3"])


def test_complex_input_is_refused_not_cast():
    with pytest.raises(qpcom.InvalidInputError, match="goal: expected real numbers"):
        qpcom.CoMTask([1.0 + 2j, 0.0])
    with pytest.raises(qpcom.InvalidInputError, match="q0: expected real numbers"):
        qpcom.solve(chain(), [qpcom.CoMTask([1.0, 1.0])], np.zeros(2, dtype=complex))


@pytest.mark.parametrize(
    ("J", "kw", "pattern"),
    [
        (np.array([[np.nan, 1.0]]), {}, r"J: expected finite values"),
        (np.array([1.0, 2.0]), {}, r"J: expected a 2-D matrix"),
        (np.eye(2), {"damping": -1.0}, r"damping: expected a finite number >= 0"),
        (np.eye(2), {"rank_tol": 0.0}, r"rank_tol: expected a finite number > 0"),
        ([["a"]], {}, r"J: expected"),
    ],
)
def test_bad_pseudo_inverse_input(J, kw, pattern):
    from qpcom.methods.pseudoinverse import dls_pinv

    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        dls_pinv(J, **kw)


def test_driver_settings_are_validated_and_recorded():
    s = qpcom.DriverSettings(max_step=0.1, finish=None)
    assert s.replace(tol=1e-6).tol == 1e-6
    with pytest.raises(qpcom.InvalidInputError, match="damping"):
        s.replace(damping=-1.0)
    with pytest.raises(qpcom.UnknownNameError, match="safeguard"):
        qpcom.DriverSettings(safeguard="linesearch")
    with pytest.raises(qpcom.UnknownNameError, match="formulation"):
        qpcom.QPOptions(formulation="lexicographic")
    m = chain()
    res = qpcom.solve(m, [qpcom.CoMTask([1.0, 1.0])], np.zeros(2), settings=s, tol=1e-8)
    assert res.settings == {**s.as_dict(), "tol": 1e-8}
    qp = qpcom.solve(m, [qpcom.CoMTask([1.0, 1.0])], np.zeros(2), method="qp",
                     qp=qpcom.QPOptions(tolerance="high"))  # fmt: skip
    assert qp.settings["qp"]["tolerance"] == "high"


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        ({"rank_tol": 1.0}, r"rank_tol: expected a number in \(0, 1\), got 1.0"),
        ({"rank_tol": 1e300}, r"rank_tol: expected a number in \(0, 1\)"),
        ({"max_joint_step": "inf"}, r"max_joint_step: expected a number > 0 or inf, got 'inf'"),
        ({"max_step": True}, r"max_step: expected a number, got True"),
    ],
)
def test_bad_driver_settings(options, pattern):
    """rank_tol >= 1 dropped every singular value (every pseudo-inverse method stalled at
    q0); a string max_joint_step was read as a number where max_step refuses one."""
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        qpcom.solve(chain(), [qpcom.CoMTask([1.0, 1.0])], [0.0, 0.0], **options)


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (
            lambda: qpcom.CoMTask([1e200, 0.0]),
            r"goal: expected values of magnitude at most 1e\+100",
        ),
        (lambda: qpcom.CoMTask([True, False]), r"goal: expected .* got booleans"),
        (lambda: qpcom.CoMTask([1.0]), r"goal: expected 2 or 3 values, got 1"),
        (lambda: qpcom.EffectorTask([0.0, -1e160]), r"target: expected values of magnitude"),
        (lambda: qpcom.FrameTask("f", [1e155, 0.0, 0.0]), r"target: expected values of magnitude"),
    ],
)
def test_bad_task_goals(make, pattern):
    """A goal whose squared distance overflows stalled at the start with errors inf (and
    numpy's overflow warnings); booleans were read as coordinates (1, 0)."""
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        make()


def test_far_goals_of_a_trace_and_a_batch_are_refused_by_name():
    """trace(radius=1e200) returned the start CoM repeated (the error clamp's square
    overflowed to a zero step)."""
    sc = qpcom.scenario("arm3")
    with pytest.raises(qpcom.InvalidInputError, match=r"radius: expected values of magnitude"):
        qpcom.trace(sc, goals=4, radius=1e200)
    with pytest.raises(qpcom.InvalidInputError, match=r"goal_points: expected values of magnitude"):
        qpcom.trace(sc, goal_points=[[1e300, 0.0]])
    with pytest.raises(qpcom.InvalidInputError, match=r"goals: expected values of magnitude"):
        qpcom.solve_batch(sc.model, [[1e300, 0.0]], sc.q0)


def test_a_pose_target_last_row_within_the_rotation_tolerance_is_accepted():
    """The rotation block had a 1e-9 tolerance but the last row had to be exactly 0 0 0 1:
    a pose off by 1e-17 there (a product of poses) was refused. It is stored exact."""
    pose = np.eye(4)
    pose[3, 2] = 1e-17
    t = qpcom.FrameTask("f", pose)
    np.testing.assert_array_equal(t.target[3], [0.0, 0.0, 0.0, 1.0])
    assert pose[3, 2] == 1e-17  # the caller's array untouched
    pose[3, 2] = 1e-3
    with pytest.raises(qpcom.InvalidInputError, match=r"target: expected a homogeneous pose"):
        qpcom.FrameTask("f", pose)


def test_trace_of_a_model_asks_for_a_scenario():
    """A model passed to trace was pointed at the spatial tracer."""
    with pytest.raises(
        qpcom.InvalidInputError, match=r"scenario: expected a Scenario .* PlanarChain"
    ):
        qpcom.trace(qpcom.scenario("arm3").model)
