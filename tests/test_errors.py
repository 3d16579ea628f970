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
        (lambda: qpcom.CoMTask([1.0, 2.0, 3.0]), r"goal: expected shape \(2,\)"),
        (lambda: qpcom.EffectorTask("far"), r"target: expected a vector of numbers"),
        (lambda: qpcom.PostureTask([0.0, 0.0], gain=2.0), r"gain: expected a value in \(0, 1\]"),
        (lambda: qpcom.CoMTask([0.0, 0.0], weight=0.0), r"weight: expected a finite number > 0"),
    ],
)
def test_bad_tasks(make, pattern):
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        make()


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
