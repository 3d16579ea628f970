"""The interactive window in a browser (issue 12 item 9): blitting, WebAgg frames, Chromium.

The first tests need no browser: a blitted frame equals a full redraw, a resize drops the
background, and :class:`~qpcom.viz.interactive.webagg.PacedManager` withholds frames
from a page until it drew the last one, the frames it sends composing to the canvas. The
last test serves the session with ``qpcom interactive --gui webagg``, drives the page in
Debian's headless ``chromium`` over the DevTools protocol (a small client on
``tornado.websocket``), drags, screenshots the canvas and compares it with the PNG the
session saves from Agg; it skips where ``chromium`` is not on PATH.
"""

from __future__ import annotations

import asyncio
import base64
import io
import itertools
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.backend_bases import MouseButton, MouseEvent, ResizeEvent
from matplotlib.backends.backend_webagg_core import FigureCanvasWebAggCore
from PIL import Image
from tolerances import BROWSER_CHANNEL_ATOL, BROWSER_CORNER_PX

from qpcom.scenarios import scenario
from qpcom.viz.interactive.session import InteractiveSession
from qpcom.viz.interactive.webagg import PacedManager

DRAG = [[0.4, 0.0], [0.3, 0.3], [0.0, 0.4], [-0.3, 0.3], [-0.4, 0.0], [-0.3, -0.3], [0.9, -0.9]]
"""A drag round arm20's base (data coordinates), ending outside the region."""


def _drag(s: InteractiveSession, points: Any) -> None:
    """Press, move and release at ``points`` (data), through the canvas's callbacks."""
    canvas = s.view.fig.canvas
    pix = s.view.ax.transData.transform(np.asarray(points, dtype=float))
    (x0, y0), (x1, y1) = pix[0], pix[-1]
    events = [MouseEvent("button_press_event", canvas, x0, y0, button=MouseButton.LEFT)]
    events += [MouseEvent("motion_notify_event", canvas, x, y) for x, y in pix[1:]]
    events += [MouseEvent("button_release_event", canvas, x1, y1, button=MouseButton.LEFT)]
    for e in events:
        canvas.callbacks.process(e.name, e)


def _pixels(canvas: Any) -> np.ndarray:
    return np.asarray(canvas.buffer_rgba()).copy()


def _full_redraw(s: InteractiveSession) -> np.ndarray:
    s.view.redraw()
    s.view.fig.canvas.draw()
    return _pixels(s.view.fig.canvas)


def test_blitted_frames_equal_a_full_redraw():
    """Frames restore the background in place: the buffer is what a full draw paints."""
    s = InteractiveSession(scenario("arm20"))
    s.connect()
    s.view.fig.canvas.draw()
    _drag(s, DRAG)
    s.refresh()  # rewrite the (rate-limited) status line, blitted like any frame
    assert s.view.background is not None  # the frames were blitted
    np.testing.assert_array_equal(_pixels(s.view.fig.canvas), _full_redraw(s))


def test_a_resize_drops_the_background():
    s = InteractiveSession(scenario("arm20"))
    s.connect()
    fig = s.view.fig
    fig.canvas.draw()
    assert s.view.background is not None
    fig.set_size_inches(7.0, 6.0)
    fig.canvas.callbacks.process("resize_event", ResizeEvent("resize_event", fig.canvas))
    assert s.view.background is None
    fig.canvas.draw()  # what draw_idle leads to
    _drag(s, DRAG[:4])
    s.refresh()
    assert _pixels(fig.canvas).shape[:2] == (600, 700)
    np.testing.assert_array_equal(_pixels(fig.canvas), _full_redraw(s))


class _Page:
    """A page as the browser keeps it: full frames replace the image, diffs overlay it."""

    def __init__(self, acks: bool) -> None:
        self.acks_frames = acks
        self.image: np.ndarray | None = None
        self.mode = "full"
        self.frames = 0

    def send_json(self, content: Any) -> None:
        if content.get("type") == "image_mode":  # sent before the frame it applies to
            self.mode = content["mode"]

    def send_binary(self, blob: bytes) -> None:
        img = np.asarray(Image.open(io.BytesIO(blob)).convert("RGBA"))
        if self.image is None or self.mode == "full":
            self.image = img.copy()
        else:
            opaque = img[..., 3] > 0
            self.image[opaque] = img[opaque]
        self.frames += 1


def test_paced_manager_sends_a_page_one_frame_in_flight():
    s = InteractiveSession(scenario("arm20"))
    canvas = FigureCanvasWebAggCore(s.view.fig)
    manager = PacedManager(canvas, 1)
    s.connect(canvas)
    paced, plain = _Page(acks=True), _Page(acks=False)
    manager.web_sockets.update((paced, plain))
    canvas.draw()  # the first (full) frame goes to both
    assert paced.frames == plain.frames == 1 and manager.awaiting == {paced}
    _drag(s, DRAG)
    assert paced.frames == 1 and plain.frames == 1 and manager.due  # withheld meanwhile
    manager.frame_drawn(paced)  # the page drew frame 1: the due frame goes out
    assert paced.frames == 2 and manager.awaiting == {paced}
    expected = _pixels(canvas)
    np.testing.assert_array_equal(paced.image, expected)  # its diff carries every change
    manager.remove_web_socket(paced)
    assert not manager.awaiting
    _drag(s, DRAG[:3])
    assert plain.frames > 2  # a socket that does not acknowledge gets every frame
    np.testing.assert_array_equal(plain.image, _pixels(canvas))


def test_the_favicon_is_not_a_404():
    pytest.importorskip("tornado")
    import tornado.httpclient
    import tornado.httpserver
    import tornado.netutil

    from qpcom.viz.interactive.webagg import make_webagg_app

    app, _manager = make_webagg_app(InteractiveSession(scenario("two-link")))

    async def main() -> tuple[int, int, bytes]:
        sockets = tornado.netutil.bind_sockets(0, "127.0.0.1")
        server = tornado.httpserver.HTTPServer(app)
        server.add_sockets(sockets)
        base = f"http://127.0.0.1:{sockets[0].getsockname()[1]}"
        client = tornado.httpclient.AsyncHTTPClient()
        icon = await client.fetch(f"{base}/favicon.ico")
        png = await client.fetch(f"{base}/_images/matplotlib.png")
        server.stop()
        return icon.code, png.code, png.body[:8]

    icon_code, png_code, magic = asyncio.run(main())
    assert icon_code == 204 and png_code == 200 and magic == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- Chromium


class _Chromium:
    """Headless Chromium on 127.0.0.1, driven over the DevTools protocol (one page)."""

    def __init__(self) -> None:
        self.profile = tempfile.mkdtemp(prefix="qpcom-chromium-")
        self.proc = subprocess.Popen(
            [
                "chromium",
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={self.profile}",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                "--window-size=1000,900",
                "--force-device-scale-factor=1",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        self._ids = itertools.count(1)
        self._replies: dict[int, asyncio.Future[dict[str, Any]]] = {}
        self.session = ""

    async def connect(self, timeout: float = 20.0) -> None:
        import tornado.websocket

        port_file = Path(self.profile, "DevToolsActivePort")
        t0 = time.monotonic()
        while not (port_file.exists() and len(port_file.read_text().split()) == 2):
            if time.monotonic() - t0 > timeout or self.proc.poll() is not None:
                raise RuntimeError("chromium did not open its DevTools port")
            await asyncio.sleep(0.05)
        port, path = port_file.read_text().split()
        self.ws = await tornado.websocket.websocket_connect(f"ws://127.0.0.1:{port}{path}")
        self._reader = asyncio.ensure_future(self._read())
        target = await self.call("Target.createTarget", url="about:blank")
        attached = await self.call(
            "Target.attachToTarget", targetId=target["targetId"], flatten=True
        )
        self.session = attached["sessionId"]

    async def _read(self) -> None:
        while (msg := await self.ws.read_message()) is not None:
            reply = json.loads(msg)
            fut = self._replies.pop(reply.get("id", -1), None)
            if fut is not None:
                fut.set_result(reply)

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        i = next(self._ids)
        fut = asyncio.get_running_loop().create_future()
        self._replies[i] = fut
        msg: dict[str, Any] = {"id": i, "method": method, "params": params}
        if self.session:
            msg["sessionId"] = self.session
        await self.ws.write_message(json.dumps(msg))
        reply = await asyncio.wait_for(fut, 20.0)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply["result"]

    async def js(self, expression: str) -> Any:
        r = await self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return r["result"].get("value")

    async def mouse(self, kind: str, x: float, y: float, buttons: int) -> None:
        await self.call(
            "Input.dispatchMouseEvent",
            type=kind,
            x=x,
            y=y,
            button="left",
            buttons=buttons,
            clickCount=0 if kind == "mouseMoved" else 1,
        )

    async def key(self, key: str) -> None:
        code = f"Key{key.upper()}"
        await self.call("Input.dispatchKeyEvent", type="keyDown", key=key, text=key, code=code)
        await self.call("Input.dispatchKeyEvent", type="keyUp", key=key, code=code)

    async def screenshot(self, clip: dict[str, float]) -> bytes:
        r = await self.call("Page.captureScreenshot", format="png", clip={**clip, "scale": 1})
        return base64.b64decode(r["data"])

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)  # its own process group (new session)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        shutil.rmtree(self.profile, ignore_errors=True)


_CANVAS_BOX = """(() => {
  const c = document.querySelector("canvas.mpl-canvas");
  if (!c || c.width < 100) return null;
  const r = c.getBoundingClientRect();
  return {x: r.x, y: r.y, width: r.width, height: r.height};
})()"""


async def _canvas_box(browser: _Chromium, width: float | None = None) -> dict[str, float]:
    """Return the canvas's box on the page once it shows a figure (of ``width`` if given)."""
    t0 = time.monotonic()
    while (box := await browser.js(_CANVAS_BOX)) is None or width not in (None, box["width"]):
        if time.monotonic() - t0 > 20.0:
            raise TimeoutError(f"the page shows no figure (of width {width})")
        await asyncio.sleep(0.1)
    return dict(box)


async def _still(browser: _Chromium, timeout: float = 30.0) -> tuple[bytes, dict[str, float]]:
    """Return a screenshot of the canvas and its box once three taken 0.25 s apart agree.

    The box is read again each time: the page's header line arrives after the canvas
    and moves it down.
    """
    shots: list[tuple[bytes, dict[str, float]]] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        box = await _canvas_box(browser)
        shots = [*shots[-2:], (await browser.screenshot(box), box)]
        if len(shots) == 3 and shots[0] == shots[1] == shots[2]:
            return shots[-1]
        await asyncio.sleep(0.25)
    raise TimeoutError("the page kept changing")


async def _drag_and_save(browser: _Chromium, out: Path, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Drag round the base and out, let it settle, screenshot, press s: (shot, saved PNG)."""
    _shot, box = await _still(browser)
    cx, cy = box["x"] + 0.53 * box["width"], box["y"] + 0.46 * box["height"]
    r = 0.19 * box["width"]
    await browser.mouse("mouseMoved", cx + r, cy, buttons=0)
    await browser.mouse("mousePressed", cx + r, cy, buttons=1)
    for i in range(160):  # faster than the server's frames: queued moves, frames in flight
        a = 2.0 * np.pi * i / 60.0
        rr = r * (1.0 + 0.6 * np.sin(i / 7.0))
        await browser.mouse("mouseMoved", cx + rr * np.cos(a), cy - rr * np.sin(a), buttons=1)
    await browser.mouse("mouseReleased", cx + r, cy, buttons=0)
    shot, _box = await _still(browser)
    await browser.key("s")
    png = out / f"arm20-{k}.png"
    t0 = time.monotonic()
    while True:
        try:
            saved = np.asarray(Image.open(png).convert("RGB"))
            break
        except (OSError, SyntaxError):  # not written yet, or half written
            if time.monotonic() - t0 > 20.0:
                raise
            await asyncio.sleep(0.1)
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")), saved


def _differing(shot: np.ndarray, saved: np.ndarray) -> int:
    """Count pixels differing by more than the tolerance (the browser's corner left out)."""
    assert shot.shape == saved.shape
    d = np.abs(shot.astype(int) - saved.astype(int)).max(axis=2)
    d[-BROWSER_CORNER_PX:, -BROWSER_CORNER_PX:] = 0
    return int(np.count_nonzero(d > BROWSER_CHANNEL_ATOL))


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium on PATH")
def test_webagg_page_in_headless_chromium(tmp_path):
    """Drag the served page in Chromium: the canvas shows what Agg renders, no 404.

    Set QPCOM_SCREENSHOT=/some/file.png to keep each screenshot beside its saved PNG
    (``file-1.png``, ``file-2.png``).
    """
    pytest.importorskip("tornado")
    server = subprocess.Popen(
        [sys.executable, "-m", "qpcom", "interactive", "--gui", "webagg", "--port", "0"]
        + ["--no-browser", "--scenario", "arm20", "--out-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    stdout = server.stdout
    assert stdout is not None
    threading.Thread(target=lambda: lines.put(stdout.readline()), daemon=True).start()
    browser = _Chromium()

    async def drive() -> list[tuple[np.ndarray, np.ndarray]]:
        url = re.search(r"http://127\.0\.0\.1:\d+/", lines.get(timeout=30.0))
        assert url is not None, "the server printed no URL"
        await browser.connect()
        await browser.call("Page.navigate", url=url.group(0))
        await _canvas_box(browser)
        pairs = [await _drag_and_save(browser, tmp_path, 1)]
        # a resize from the page (mpl.js's resize handle): the background is captured anew
        await browser.js(
            'Object.assign(document.querySelector("canvas.mpl-canvas").parentElement.style,'
            ' {width: "700px", height: "600px"})'
        )
        await _canvas_box(browser, width=700)
        pairs.append(await _drag_and_save(browser, tmp_path, 2))
        return pairs

    try:
        pairs = asyncio.run(asyncio.wait_for(drive(), 60.0))
    finally:
        browser.close()
        server.send_signal(signal.SIGINT)  # serve() stops on Ctrl+C
        try:
            _out, err = server.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            _out, err = server.communicate()
    if os.environ.get("QPCOM_SCREENSHOT"):  # screenshot | saved PNG, per drag
        keep = Path(os.environ["QPCOM_SCREENSHOT"])
        for k, pair in enumerate(pairs, 1):
            Image.fromarray(np.hstack(pair)).save(keep.with_name(f"{keep.stem}-{k}{keep.suffix}"))
    assert server.returncode == 0, err
    assert re.search(r"\b404\b", err) is None, err  # tornado logs "404 GET /favicon.ico ..."
    assert "Traceback" not in err and "Task exception" not in err, err
    for shot, saved in pairs:
        assert _differing(shot, saved) == 0
    assert pairs[1][0].shape[1] == 700
