"""The interactive session (issue 5) driven headless with synthetic mouse and key events.

Events are real ``matplotlib.backend_bases`` events built at the display pixel of a data
point and processed by the figure's (Agg) canvas, so they go through the same callbacks
as in a window. A last test opens the real Tk window under a virtual display (Xvfb) and
drags it with xdotool; it skips where Xvfb, xdotool or tkinter is missing.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import time
import types

import numpy as np
import pytest
from matplotlib.backend_bases import KeyEvent, MouseEvent
from matplotlib.colors import to_rgba
from tolerances import (
    CSV_RTOL,
    EXACT_ATOL,
    INTERACTIVE_STATIONARITY,
    PIXEL_ATOL,
    POSITION_ATOL,
)

import qpcom
import qpcom.viz.interactive.session as qi
from qpcom.optimality import stationarity
from qpcom.scenarios import custom_scenario
from qpcom.viz.drawing import LIMIT_COLOR, draw_posture, new_figure, wedge_vertices
from qpcom.viz.interactive import launch_interactive, webagg
from qpcom.viz.interactive.session import InteractiveSession
from qpcom.viz.interactive.view import make_figure

SETTLE_FRAMES = 400  # frames allowed for a left goal to settle (each up to 3 steps)


def _mouse(session, name, xy, **kw):
    x, y = session.view.ax.transData.transform(np.asarray(xy, dtype=float))
    MouseEvent(name, session.view.fig.canvas, x, y, **kw)._process()


def _drag(session, points, **kw):
    points = np.asarray(points, dtype=float)
    _mouse(session, "button_press_event", points[0], button=1, **kw)
    for p in points[1:]:
        _mouse(session, "motion_notify_event", p, **kw)
    _mouse(session, "button_release_event", points[-1], button=1, **kw)


def _key(session, key):
    KeyEvent("key_press_event", session.view.fig.canvas, key)._process()


def _settle(session):
    for _ in range(SETTLE_FRAMES):
        if session.settled:
            return
        session.frame()
    raise AssertionError(f"not settled after {SETTLE_FRAMES} frames: {session.last!r}")


def _session(name="arm20", **kw):
    kw.setdefault("autodraw", False)
    s = InteractiveSession(qpcom.scenario(name), **kw)
    s.connect()
    return s


def test_goal_follows_the_mouse():
    s = _session()
    path = [s.com, [0.45, 0.05], [0.3, 0.2], [-0.2, 0.6]]
    _mouse(s, "button_press_event", path[0], button=1)
    np.testing.assert_allclose(s.goal, path[0], atol=PIXEL_ATOL)
    for p in path[1:]:
        _mouse(s, "motion_notify_event", p)
        np.testing.assert_allclose(s.goal, p, atol=PIXEL_ATOL)
    _mouse(s, "button_release_event", path[-1], button=1)
    _mouse(s, "motion_notify_event", [0.1, 0.1])  # no button held: the goal stays
    np.testing.assert_allclose(s.goal, path[-1], atol=PIXEL_ATOL)
    assert [r[1] for r in s.recording] == ["press", "move", "move", "move", "release"]


def test_right_button_and_outside_the_axes_do_not_move_the_goal():
    s = _session()
    before = s.goal
    _mouse(s, "button_press_event", [0.2, 0.2], button=3)
    np.testing.assert_array_equal(s.goal, before)
    assert s.dragging is None
    x, y = s.view.ax.transAxes.transform([1.05, 0.5])  # right of the Axes, inside the figure
    MouseEvent("button_press_event", s.view.fig.canvas, x, y, button=1)._process()
    np.testing.assert_array_equal(s.goal, before)


def test_posture_follows_a_reachable_goal():
    s = _session()
    goal = np.array([0.47, 0.06])  # inside arm20's region, near the start CoM (0.5, 0)
    _drag(s, np.linspace(s.com, goal, 8))
    _settle(s)
    assert s.last.status is qpcom.Status.CONVERGED
    np.testing.assert_allclose(s.com, goal, atol=POSITION_ATOL)
    assert np.all(s.q >= s.model.lower) and np.all(s.q <= s.model.upper)


def test_trail_grows_with_the_frames_and_ends_at_the_com():
    s = _session()
    path = np.linspace(s.com, [0.2, 0.4], 12)
    _mouse(s, "button_press_event", path[0], button=1)
    lengths = []
    for p in path[1:]:
        _mouse(s, "motion_notify_event", p)
        lengths.append(len(s.trail))
        np.testing.assert_allclose(s.trail[-1], s.com, atol=EXACT_ATOL)
    assert np.all(np.diff(lengths) >= 0)
    assert lengths[-1] >= len(path) - 2  # the CoM moved on (nearly) every frame
    assert np.all(np.linalg.norm(np.diff(s.trail, axis=0), axis=1) > 0)


def test_drag_far_outside_ends_on_the_border_cic_active():
    s = _session(method="cic-active")
    far = np.array([-0.3, 1.0])  # well outside arm20's crescent (it spans |y| < 0.4)
    _drag(s, np.linspace(s.com, far, 25))
    _settle(s)
    assert s.last.status is qpcom.Status.CONVERGED
    assert stationarity(s.model, s.tasks, s.q) <= INTERACTIVE_STATIONARITY
    assert np.linalg.norm(s.com - far) > 0.3  # the CoM stopped short: a border point
    assert np.count_nonzero(s.model.limit_state(s.q)) > 0
    np.testing.assert_allclose(s.trail[-1], s.com, atol=EXACT_ATOL)


def test_key_h_toggles_the_help():
    s = _session()
    assert not s.view.help_text.get_visible()
    _key(s, "h")
    assert s.view.help_text.get_visible()
    assert "clear the trail" in s.view.help_text.get_text()
    _key(s, "h")
    assert not s.view.help_text.get_visible()


def test_keys_switch_the_method():
    s = _session(method="naive")
    _key(s, "m")
    assert s.method == "cic"
    _key(s, "M")
    assert s.method == "naive"
    _key(s, "4")
    assert s.method == "cic-active"
    _key(s, "5")
    assert s.method == "qp"
    _key(s, "m")
    assert s.method == "naive"


def test_qp_failures_become_messages_not_crashes(monkeypatch):
    s = _session()
    _key(s, "5")

    def missing_backend(*a, **k):
        raise qpcom.SolverNotInstalledError("back end 'nosuch' is not installed")

    monkeypatch.setattr(qi, "solve", missing_backend)
    s.backend = "nosuch"
    s.move_goal([0.3, 0.3])
    assert s.frame() is None
    assert s.backend is None and "nosuch" in s.message


def test_qp_options_reach_only_the_qp_method(monkeypatch):
    calls = []

    def spy(model, tasks, q, method, **kw):
        calls.append((method, kw))
        raise qpcom.QpcomError("spy")

    s = _session(solve_options={"tolerance": "high", "damping": 0.02})
    monkeypatch.setattr(qi, "solve", spy)
    s.move_goal([0.3, 0.3])
    s.frame()
    _key(s, "5")
    s.frame()
    (m1, kw1), (m2, kw2) = calls
    assert m1 == "cic-active" and "tolerance" not in kw1 and "backend" not in kw1
    assert kw1["damping"] == 0.02 and kw1["max_iters"] == s.steps_per_frame
    assert m2 == "qp" and kw2["tolerance"] == "high" and kw2["backend"] is None
    assert kw2["damping"] == 0.02 and "spy" in s.message


def test_key_b_cycles_the_back_ends(monkeypatch):
    monkeypatch.setattr(qi, "installed_backends", lambda: ["osqp", "proxsuite"])
    s = _session()
    seen = []
    for _ in range(3):
        _key(s, "b")
        seen.append(s.backend)
    assert seen == ["osqp", "proxsuite", "osqp"]
    monkeypatch.setattr(qi, "installed_backends", lambda: [])
    _key(s, "b")
    assert s.backend == "osqp" and "no QP back end" in s.message


def test_key_r_toggles_the_reference_overlay(monkeypatch):
    outline = np.array([[0.0, 0.0], [0.5, 0.3], [0.9, 0.0], [0.0, 0.0]])
    region = types.SimpleNamespace(outline=lambda: [outline])
    monkeypatch.setattr(qi, "reference_region", lambda sc: region)
    s = _session()
    _key(s, "r")
    assert s.show_reference
    assert s.poll_reference(timeout=10.0)
    (line,) = s.view.reference_lines
    assert line.get_visible()
    np.testing.assert_array_equal(np.column_stack(line.get_data()), outline)
    _key(s, "r")
    assert not s.show_reference and not line.get_visible()


def test_key_r_reports_a_failing_reference_computation(monkeypatch):
    def broken(sc):
        raise RuntimeError("no reference for you")

    monkeypatch.setattr(qi, "reference_region", broken)
    s = _session()
    _key(s, "r")
    assert not s.poll_reference(timeout=10.0)
    assert not s.show_reference and "no reference for you" in s.message


def test_key_c_clears_the_trail_and_z_resets_posture_and_goals():
    s = _session()
    sc = qpcom.scenario("arm20")
    _drag(s, np.linspace(s.com, [0.1, 0.5], 10))
    assert len(s.trail) > 0 and not np.array_equal(s.q, sc.q0)
    _key(s, "c")
    assert len(s.trail) == 0
    _key(s, "z")
    np.testing.assert_array_equal(s.q, sc.q0)
    np.testing.assert_array_equal(s.goal, sc.tasks[0].goal)


def test_key_s_saves_trail_figure_and_drag(tmp_path):
    s = _session(out_dir=tmp_path)
    _drag(s, np.linspace(s.com, [0.2, 0.45], 10))
    trail = s.trail
    _key(s, "s")
    csv, png, drag = (
        tmp_path / "arm20-1-trail.csv",
        tmp_path / "arm20-1.png",
        tmp_path / "arm20-1-drag.csv",
    )
    saved = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(saved, trail, rtol=CSV_RTOL, atol=0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = drag.read_text().splitlines()
    assert rows[0] == "t,kind,x,y,target" and len(rows) == 1 + len(s.recording)
    _key(s, "s")  # a second save does not overwrite the first
    assert (tmp_path / "arm20-2-trail.csv").exists()


def test_key_s_with_a_folder_that_cannot_be_made_leaves_a_message(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    s = _session(out_dir=blocker / "out")
    _drag(s, np.linspace(s.com, [0.2, 0.45], 5))
    assert s.on_key(KeyEvent("key_press_event", s.view.fig.canvas, "s")) is True
    assert "could not save" in s.message and str(blocker / "out") in s.message
    assert s.view.message_text.get_text().startswith("could not save")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_key_s_failing_on_the_png_keeps_the_window_drawing(tmp_path):
    (tmp_path / "arm20-1.png").mkdir()  # the PNG cannot be written: a folder has its name
    s = _session(out_dir=tmp_path, autodraw=True)
    _drag(s, np.linspace(s.com, [0.2, 0.45], 5))
    _key(s, "s")
    assert "could not save" in s.message and "arm20-1.png" in s.message
    assert all(a.get_animated() for a in [*s.view.polys, s.view.com_square, s.view.status_text])
    assert s.view.background is not None  # redrawn in full after the failed save
    _drag(s, np.linspace(s.com, [0.0, 0.6], 6))  # later frames blit over a clean background
    img = np.asarray(s.view.fig.canvas.buffer_rgba())
    x, y = s.view.ax.transData.transform(s.com)
    assert np.all(img[img.shape[0] - int(round(y)), int(round(x)), :3] < 40)
    assert "could not save" in s.view.message_text.get_text()


def test_unknown_key_is_ignored():
    s = _session()
    q, goal, method = s.q.copy(), s.goal, s.method
    assert s.on_key(KeyEvent("key_press_event", s.view.fig.canvas, "j")) is False
    np.testing.assert_array_equal(s.q, q)
    np.testing.assert_array_equal(s.goal, goal)
    assert s.method == method


def test_fixed_end_modifier_drags_the_effector_target():
    s = _session("arm20-fixed-end")
    goal, target = s.goal, s.effector_target
    p = target + np.array([-0.05, 0.04])
    _mouse(s, "button_press_event", p, button=1, key="shift")
    np.testing.assert_allclose(s.effector_target, p, atol=PIXEL_ATOL)
    np.testing.assert_array_equal(s.goal, goal)
    _mouse(s, "button_release_event", p, button=1)
    _mouse(s, "button_press_event", [0.3, 0.2], button=1)  # plain drag: the CoM goal
    np.testing.assert_allclose(s.goal, [0.3, 0.2], atol=PIXEL_ATOL)
    np.testing.assert_allclose(s.effector_target, p, atol=PIXEL_ATOL)
    _mouse(s, "button_release_event", [0.3, 0.2], button=1)
    _key(s, "e")  # a plain drag now moves the effector target
    _mouse(s, "button_press_event", [0.6, 0.1], button=1)
    np.testing.assert_allclose(s.effector_target, [0.6, 0.1], atol=PIXEL_ATOL)


def test_artists_updated_in_place_match_draw_posture():
    s = _session()
    n_patches = len(s.view.ax.patches)
    _drag(s, np.linspace(s.com, [-0.2, 0.7], 15))
    assert len(s.view.ax.patches) == n_patches  # no patch added per frame
    state = s.model.limit_state(s.q)
    assert np.count_nonzero(state) > 0
    _, ax = new_figure()
    fresh = draw_posture(ax, s.model, s.q)
    for poly, ref in zip(s.view.polys, fresh[: s.model.n]):
        np.testing.assert_allclose(poly.get_xy()[:3], ref.get_xy()[:3], atol=EXACT_ATOL)
        np.testing.assert_array_equal(poly.get_facecolor(), ref.get_facecolor())
    np.testing.assert_allclose(
        np.array([p.get_xy()[:3] for p in s.view.polys]),
        wedge_vertices(s.model, s.q),
        atol=EXACT_ATOL,
    )
    limit_rgba = np.array(to_rgba(LIMIT_COLOR))
    for poly, st in zip(s.view.polys, state):
        assert np.allclose(poly.get_facecolor(), limit_rgba) == (st != 0)
    np.testing.assert_allclose(
        np.asarray(s.view.com_square.get_xy()) + 0.5 * s.view.com_square.get_width(),
        s.com,
        atol=EXACT_ATOL,
    )


def test_status_line_names_method_backend_timing_and_limits():
    s = _session(method="cic-clamp")
    _drag(s, np.linspace(s.com, [-0.2, 0.7], 10))
    line = s.status_line()
    k = int(np.count_nonzero(s.model.limit_state(s.q)))
    assert "cic-clamp" in line and "back end" in line and "ms/step" in line and "fps" in line
    assert f"at limits {k}/{s.model.n}" in line
    assert np.isfinite(s.fps()) and s.fps() > 0


def test_blitting_renders_frames_over_the_background():
    s = _session(autodraw=True)
    assert s.view.use_blit
    _drag(s, np.linspace(s.com, [0.0, 0.6], 6))
    assert s.view.background is not None  # the first frame drew in full, the others blitted
    img = np.asarray(s.view.fig.canvas.buffer_rgba())
    x, y = s.view.ax.transData.transform(s.com)
    row = img.shape[0] - int(round(y))
    assert np.all(img[row, int(round(x)), :3] < 40)  # the black CoM square is on screen


def test_user_model_and_bad_input():
    chain = qpcom.PlanarChain([0.5, 0.4, 0.3], [1.0, 1.0, 2.0], [-0.5, -1.0, -1.5], [0.5, 1.0, 1.5])
    s = InteractiveSession(chain, autodraw=False)
    s.connect()
    _drag(s, np.linspace(s.com, [0.5, 0.3], 6))
    np.testing.assert_allclose(s.goal, [0.5, 0.3], atol=PIXEL_ATOL)
    with pytest.raises(qpcom.UnknownNameError, match="method"):
        InteractiveSession(chain, method="newton")
    with pytest.raises(qpcom.InvalidInputError, match="steps_per_frame"):
        InteractiveSession(chain, steps_per_frame=0)
    with pytest.raises(qpcom.InvalidInputError, match="max_iters"):
        InteractiveSession(chain, solve_options={"max_iters": 3})
    with pytest.raises(qpcom.UnknownNameError, match="solve_options"):
        InteractiveSession(chain, solve_options={"fast_path": True})
    with pytest.raises(qpcom.InvalidInputError, match="damping"):
        InteractiveSession(chain, solve_options={"damping": -1.0})
    with pytest.raises(qpcom.UnknownNameError, match="tolerance"):
        InteractiveSession(chain, solve_options={"tolerance": "loose"})
    with pytest.raises(qpcom.InvalidInputError, match="sc"):
        InteractiveSession("arm20")
    orient = custom_scenario(chain, tasks=[qpcom.OrientationTask(0.2)])
    with pytest.raises(qpcom.InvalidInputError, match="CoMTask or an EffectorTask"):
        InteractiveSession(orient)
    with pytest.raises(qpcom.UnknownNameError, match="gui"):
        launch_interactive("arm20", gui="qt9")
    with pytest.raises(qpcom.InvalidInputError, match="target"):
        launch_interactive(42)


def test_cli_runs_the_subcommand(monkeypatch, capsys):
    from qpcom import cli

    seen = {}

    def fake_launch(target, **kw):
        seen.update(kw, target=target)
        s = _session(target, method=kw["method"])
        _drag(s, np.linspace(s.com, [0.3, 0.4], 4))
        return s

    monkeypatch.setattr(cli, "launch_interactive", fake_launch)
    argv = ["interactive", "--scenario", "arm3", "--method", "cic", "--gui", "webagg"]
    assert cli.main([*argv, "--no-browser", "--port", "0"]) == 0
    expected = {"target": "arm3", "method": "cic", "gui": "webagg", "port": 0}
    assert {k: seen[k] for k in expected} == expected
    assert seen["open_browser"] is False and seen["steps_per_frame"] == 3
    assert "trail points" in capsys.readouterr().out
    monkeypatch.undo()
    try:
        code = cli.main(["interactive", "--gui", "qt9"])
    except SystemExit as e:  # argparse's own check of the choices
        code = e.code
    assert code == 2


def test_webagg_page_and_socket_drive_the_session():
    pytest.importorskip("tornado")
    import tornado.httpclient
    import tornado.httpserver
    import tornado.netutil
    import tornado.websocket

    s = InteractiveSession(qpcom.scenario("arm20"))
    app, _manager = webagg.make_webagg_app(s)
    target = np.array([0.2, 0.35])
    x, y = s.view.ax.transData.transform(target)
    height = s.view.fig.canvas.get_renderer().height

    async def main():
        sockets = tornado.netutil.bind_sockets(0, "127.0.0.1")
        server = tornado.httpserver.HTTPServer(app)
        server.add_sockets(sockets)
        port = sockets[0].getsockname()[1]
        client = tornado.httpclient.AsyncHTTPClient()
        page = await client.fetch(f"http://127.0.0.1:{port}/")
        js = await client.fetch(f"http://127.0.0.1:{port}/mpl.js")
        ws = await tornado.websocket.websocket_connect(f"ws://127.0.0.1:{port}/ws")
        await ws.write_message(json.dumps({"type": "draw"}))  # as the page does on load
        base = {"x": float(x), "y": float(height - y), "modifiers": [], "guiEvent": None}
        for kind, buttons in (("button_press", 1), ("motion_notify", 1), ("button_release", 0)):
            await ws.write_message(
                json.dumps({**base, "type": kind, "button": 0, "buttons": buttons})
            )
        await ws.write_message(
            json.dumps({"type": "key_press", "key": "kh", "guiEvent": None})
        )  # "k" + key, as mpl.js
        binary = 0
        for _ in range(200):
            try:
                msg = await asyncio.wait_for(ws.read_message(), timeout=0.05)
            except asyncio.TimeoutError:
                msg = None
            binary += isinstance(msg, bytes)
            if s.show_help and binary >= 2:
                break
        ws.close()
        server.stop()
        return page.body.decode(), js.code, binary

    body, js_code, binary = asyncio.run(main())
    assert "mpl.figure" in body and js_code == 200
    assert binary >= 2  # the full draw, then frames pushed as image diffs (no full redraw)
    assert s.view.use_blit and s.view.pushes_diffs
    np.testing.assert_allclose(s.goal, target, atol=PIXEL_ATOL)
    assert s.show_help and len(s.trail) > 0


def _free_display() -> int:
    for n in range(90, 130):
        if not os.path.exists(f"/tmp/.X11-unix/X{n}") and not os.path.exists(f"/tmp/.X{n}-lock"):
            return n
    pytest.skip("no free X display number")


@pytest.mark.skipif(
    not (shutil.which("Xvfb") and shutil.which("xdotool")), reason="needs Xvfb and xdotool"
)
def test_real_tk_window_under_xvfb(tmp_path):
    """Open the Tk window on a virtual display, drag with xdotool, save, screenshot, quit.

    Set QPCOM_SCREENSHOT=/some/file.png to keep the screenshot.
    """
    pytest.importorskip("tkinter")
    from PIL import ImageGrab

    disp = f":{_free_display()}"
    xvfb = subprocess.Popen(
        ["Xvfb", disp, "-screen", "0", "1000x900x24", "-dpi", "96", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    env = {**os.environ, "DISPLAY": disp, "MPLBACKEND": "TkAgg"}
    app = None
    try:
        for _ in range(100):
            if os.path.exists(f"/tmp/.X11-unix/X{disp[1:]}"):
                break
            time.sleep(0.05)
        app = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "qpcom.cli",
                "interactive",
                "--scenario",
                "arm20",
                "--gui",
                "tk",
                "--out-dir",
                str(tmp_path),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

        def xdo(*args):
            return subprocess.run(
                ["xdotool", *args], env=env, capture_output=True, text=True, timeout=20, check=True
            ).stdout

        wid = xdo("search", "--sync", "--name", "qpcom interactive").split()[0]
        geometry, previous = "", None
        for _ in range(50):  # wait until the window has its final layout
            time.sleep(0.2)
            geometry = xdo("getwindowgeometry", wid)
            if geometry == previous:
                break
            previous = geometry
        time.sleep(0.3)
        # the same layout as the window's canvas (packed at the window's top, full width)
        sc = qpcom.scenario("arm20")
        fig, ax = make_figure(sc)
        h = fig.bbox.height
        # Tk scales the canvas by the screen's pixels per point (device pixel ratio)
        width = int(geometry.split("Geometry:")[1].split("x")[0])
        ratio = width / fig.bbox.width

        def to_px(p):
            x, y = ax.transData.transform(p)
            return str(int(round(ratio * x))), str(int(round(ratio * (h - y))))

        xdo("mousemove", "--window", wid, *to_px(sc.model.com(sc.q0)))
        xdo("mousedown", "1")
        angles = np.linspace(0.0, 2.0 * np.pi, 60)
        for a in angles:
            xdo("mousemove", "--window", wid, *to_px([0.25 + 0.75 * np.cos(a), 0.75 * np.sin(a)]))
            time.sleep(0.015)
        xdo("mouseup", "1")
        time.sleep(1.0)
        xdo("key", "--window", wid, "s")
        time.sleep(0.5)
        shot = ImageGrab.grab(xdisplay=disp)
        keep = os.environ.get("QPCOM_SCREENSHOT")
        if keep:
            shot.save(keep)
        # 'q' closes the window between key press and release: xdotool then reports an
        # X error on the release, which is expected here
        subprocess.run(
            ["xdotool", "key", "--window", wid, "q"], env=env, capture_output=True, timeout=20
        )
        out, err = app.communicate(timeout=20)
        assert app.returncode == 0, err
    finally:
        if app is not None and app.poll() is None:
            app.kill()
        xvfb.terminate()
        xvfb.wait(timeout=10)
    trail = np.loadtxt(tmp_path / "arm20-1-trail.csv", delimiter=",", skiprows=1)
    assert trail.shape[0] > 30 and trail.shape[1] == 2
    assert np.ptp(trail[:, 1]) > 0.3  # the sweep went round: the CoM went up and down
    assert (tmp_path / "arm20-1.png").stat().st_size > 10_000
    px = np.asarray(shot.convert("L"), dtype=float)
    assert px.std() > 10  # the screenshot shows a drawn window, not a blank screen
