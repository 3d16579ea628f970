"""comparisons/peers_spatial.py: a tiny run (Pink beside qpcom on talos-standing)."""

import importlib.util
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")
pytest.importorskip("pink")

import qpcom  # noqa: E402
from qpcom.errors import OptionalDependencyError  # noqa: E402
from tests.tolerances import PEERS_BOX_ATOL, PEERS_INSIDE_ATOL, PEERS_SOFT_DRIFT_ATOL  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[1] / "comparisons" / "peers_spatial.py"


def load():
    spec = importlib.util.spec_from_file_location("peers_spatial", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # the dataclasses of the script resolve their annotations here
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def peers():
    return load()


@pytest.fixture(scope="module")
def talos():
    try:
        return qpcom.scenario("talos-standing")
    except OptionalDependencyError as e:
        pytest.skip(str(e))


def test_goals_match_the_radial_angles(peers, talos):
    c0 = talos.model.com(talos.q0)[:2]
    g = peers.goals_around(c0, 16, 1.0)
    assert g.shape == (16, 2)
    np.testing.assert_allclose(np.linalg.norm(g - c0, axis=1), 1.0, rtol=0, atol=1e-15)
    a = np.arctan2(*(g[0] - c0)[::-1])
    assert a == pytest.approx(2 * np.pi * (0.5 + peers.DEFAULT_PHASE) / 16, abs=1e-12)


def test_held_frames_are_the_soles(peers, talos):
    assert [t.frame for t in peers.held_frames(talos)] == ["left_sole_link", "right_sole_link"]


@pytest.mark.parametrize("hold", ["soft", "hard"])
def test_pink_reaches_an_inside_goal(peers, talos, hold):
    """Inside the region Pink converges to the goal with the soles kept."""
    goal = talos.model.com(talos.q0)[:2] + np.array([0.05, 0.02])
    pp = peers.PinkProblem(talos, peers.PINK_SOLE_COST["daqp"], peers.PINK_LM_DAMPING)
    p = pp.run(goal, "daqp", hold, 200, peers.PINK_DAMPING)
    assert not p.failed
    assert p.converged and 0 < p.steps < 200
    assert np.linalg.norm(p.com - goal) <= PEERS_INSIDE_ATOL
    assert p.drift <= PEERS_SOFT_DRIFT_ATOL
    assert p.outside <= PEERS_BOX_ATOL
    assert len(p.step_seconds) == len(p.solve_seconds) == p.steps
    assert all(s >= t > 0 for s, t in zip(p.step_seconds, p.solve_seconds))


def test_pink_moves_toward_an_outside_goal(peers, talos):
    c0 = talos.model.com(talos.q0)[:2]
    goal = c0 + np.array([1.0, 0.0])
    pp = peers.PinkProblem(talos, peers.PINK_SOLE_COST["daqp"], peers.PINK_LM_DAMPING)
    p = pp.run(goal, "daqp", "hard", 10, peers.PINK_DAMPING)
    assert p.steps == 10 and not p.converged and not p.failed
    assert np.linalg.norm(p.com - goal) < np.linalg.norm(c0 - goal) - 0.1
    assert p.outside <= PEERS_BOX_ATOL


def test_measure_of_qpcom_point_agrees_with_its_result(peers, talos):
    goal = talos.model.com(talos.q0)[:2] + np.array([0.3, 0.0])
    p = peers.run_qpcom(talos, goal, "cic-active", None, raw=False)
    assert p.converged and not p.failed
    r = qpcom.solve(talos.model, talos.with_com_goal(goal), talos.q0, **talos.solve_options)
    assert p.limits == frozenset(r.at_limits)
    np.testing.assert_allclose(p.com, talos.model.com(r.q)[:2], rtol=0, atol=1e-12)
    assert p.drift <= 1e-12 and p.outside == 0.0


def test_tiny_run_writes_the_report(peers, tmp_path):
    out = tmp_path / "peers.md"
    argv = ["--scenarios", "talos-standing", "--goals", "1", "--inside", "1"]
    argv += ["--pink-steps", "5", "--raw-iters", "5", "--markdown", str(out)]
    assert peers.main(argv) == 0
    text = out.read_text()
    assert "## talos-standing" in text
    assert "Issue target" in text
    for name in ("Pink + daqp (soft)", "Pink + proxsuite (hard)", "qpcom cic-active, raw"):
        assert name in text
    assert f"pin-pink {version('pin-pink')}" in text


def test_skips_cleanly_without_pink(tmp_path):
    """Without the peers extra the script says why and exits 0."""
    code = (
        "import sys, runpy; sys.modules['pink'] = None; "
        f"sys.argv = ['peers_spatial.py', '--markdown', {str(tmp_path / 'x.md')!r}]; "
        f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "skipped: pink is not installed" in out.stdout
    assert not (tmp_path / "x.md").exists()
