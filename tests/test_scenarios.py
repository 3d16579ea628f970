"""The paper's scenarios, user-built scenarios, and drawing them."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import EXACT_ATOL

import qpcom
from qpcom.scenarios import SCENARIOS, SPEC_FIXED_END_Q0_DEG, arm20_fixed_end, chain_scenario
from qpcom.viz.drawing import draw_posture, new_figure


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_is_well_formed(name):
    sc = qpcom.scenario(name)
    assert sc.name == name
    x0 = sc.model.check_posture(sc.q0)  # chart coordinates (a planar posture is its own)
    assert x0.shape == (sc.model.n,)
    assert np.all(x0 >= sc.model.lower) and np.all(x0 <= sc.model.upper)
    res = qpcom.solve(sc.model, sc.tasks, sc.q0, max_iters=1)  # every stack is solvable
    assert res.iterations <= 1


def test_scenario_numbers_follow_the_spec():
    arm3 = qpcom.scenario("arm3").model
    np.testing.assert_allclose(np.degrees(arm3.upper), [20, 40, 80], atol=EXACT_ATOL)
    np.testing.assert_allclose(arm3.total_mass, 6.0, atol=EXACT_ATOL)
    arm20 = qpcom.scenario("arm20").model
    assert arm20.n == 20
    np.testing.assert_allclose(arm20.lengths.sum(), 1.0, atol=EXACT_ATOL)
    np.testing.assert_allclose(np.degrees(arm20.upper), 10.0, atol=EXACT_ATOL)
    fixed = qpcom.scenario("arm20-fixed-end")
    np.testing.assert_allclose(np.degrees(fixed.model.upper), 15.0, atol=EXACT_ATOL)
    np.testing.assert_allclose(
        fixed.tasks[0].target, fixed.model.effector(fixed.q0), atol=EXACT_ATOL
    )
    # the documented start puts the tip on the x axis (a region symmetric about it)
    np.testing.assert_allclose(fixed.tasks[0].target[1], 0.0, atol=EXACT_ATOL)
    spec = arm20_fixed_end(SPEC_FIXED_END_Q0_DEG)
    np.testing.assert_allclose(
        np.degrees(spec.q0), np.r_[np.full(10, 10.0), np.full(10, -10.0)], atol=EXACT_ATOL
    )
    two = qpcom.scenario("two-link").model
    assert two.upper[1] == np.inf and two.lower[1] == -np.inf


def test_chain_scenario_from_user_parameters():
    sc = chain_scenario(
        [0.5, 0.5, 0.5], [1, 2, 3], [-30, -30, -30], [30, 30, 30], tip_mass=1.0, q0_deg=[10, 0, -10]
    )
    np.testing.assert_allclose(sc.q0, np.radians([10, 0, -10]), atol=EXACT_ATOL)
    np.testing.assert_allclose(sc.tasks[0].goal, sc.model.com(sc.q0), atol=EXACT_ATOL)
    moved = sc.with_com_goal([1.0, 0.2])
    np.testing.assert_allclose(moved[0].goal, [1.0, 0.2], atol=EXACT_ATOL)


def test_draw_posture_uses_the_given_axes_only():
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    sc = qpcom.scenario("arm3")
    fig, ax = new_figure()
    q = np.array([sc.model.upper[0], 0.1, 0.2])
    artists = draw_posture(ax, sc.model, q, goal=[1.0, 2.0])
    assert plt.get_fignums() == before  # no pyplot state touched
    patches = ax.patches
    assert len(patches) == sc.model.n + 2  # one wedge per segment, goal and CoM squares
    # the CoM square is centred on the CoM, the segment at a limit is highlighted
    com_square = patches[-1]
    centre = np.array(com_square.get_xy()) + 0.5 * np.array(
        [com_square.get_width(), com_square.get_height()]
    )
    np.testing.assert_allclose(centre, sc.model.com(q), atol=EXACT_ATOL)
    from matplotlib.colors import to_rgba

    from qpcom.viz.drawing import LIMIT_COLOR

    assert patches[0].get_facecolor() == to_rgba(LIMIT_COLOR)
    assert patches[1].get_facecolor() != to_rgba(LIMIT_COLOR)
    assert len(artists) >= len(patches)
