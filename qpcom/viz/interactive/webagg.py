"""The browser adapter: an interactive session served as a web page (matplotlib's WebAgg).

A small tornado application embeds the session's figure with matplotlib's
``backend_webagg_core`` (no pyplot): the page ``/`` loads matplotlib's JavaScript
(``/mpl.js``, ``/_static``, ``/_images``) and talks to the figure over the websocket
``/ws``; mouse and key events arrive there as matplotlib events, so the session runs
unchanged, and frames go back to the browser as difference images (see
:mod:`qpcom.viz.interactive.view`). For machines without a display; tornado is an
optional dependency (``pip install 'qpcom[interactive]'``), imported on use.

One frame in flight
    A difference image is correct only over the image it was computed against, the
    server's previous frame; matplotlib's page drops a frame that arrives while the one
    before is still decoding (it sets the image's source again), and the pixels that frame
    changed stay stale: ghosts of the goal and the posture, until a full redraw. The page
    served here announces that it acknowledges frames (``frame_acks``) and sends
    ``frame_drawn`` once a frame is on its canvas (``refresh`` too, for a full frame,
    when one could not be decoded); :class:`PacedManager` sends such a page no new frame
    before that. Frames drawn meanwhile are not encoded: the next one sent is the
    difference to the last one sent, so it carries their changes as well. A socket that
    never announced acknowledgements (a client of its own) gets every frame.
    Consecutive pointer moves are merged the same way: a move waiting behind another
    message replaces the move before it (as Tk's event queue does), so a slow frame does
    not queue up the moves of a fast drag.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import webbrowser
from pathlib import Path
from typing import Any, cast

import matplotlib
from matplotlib.backends.backend_webagg_core import FigureCanvasWebAggCore, FigureManagerWebAgg

from qpcom.errors import OptionalDependencyError, QpcomError
from qpcom.viz.interactive.session import InteractiveSession

__all__ = ["PacedManager", "make_webagg_app", "serve"]

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<link rel="icon" href="_images/matplotlib.png" type="image/png">
<link rel="stylesheet" href="_static/css/page.css" type="text/css">
<link rel="stylesheet" href="_static/css/boilerplate.css" type="text/css">
<link rel="stylesheet" href="_static/css/fbm.css" type="text/css">
<link rel="stylesheet" href="_static/css/mpl.css" type="text/css">
<script src="_static/js/mpl_tornado.js"></script>
<script src="mpl.js"></script>
<script>
document.addEventListener("DOMContentLoaded", function () {
  var ws = new (mpl.get_websocket_type())(
    (window.location.protocol === "https:" ? "wss://" : "ws://") + window.location.host + "/ws");
  var fig = new mpl.figure(1, ws, function (f, fmt) {}, document.getElementById("figure"));
  // one frame in flight: say that this page acknowledges frames, acknowledge each one
  // once it is drawn (a frame that could not be decoded: ask for a full one)
  var open = ws.onopen;
  ws.onopen = function () { fig.send_message("frame_acks", {}); open(); };
  var draw = fig.imageObj.onload;
  fig.imageObj.onload = function () { draw(); fig.send_message("frame_drawn", {}); };
  fig.imageObj.onerror = function () {
    fig.send_message("refresh", {});
    fig.send_message("frame_drawn", {});
  };
});
</script>
<title>qpcom interactive: TITLE</title></head>
<body><p style="font-family: sans-serif">qpcom interactive: TITLE. Click the figure once so
it receives keys; press h for help.</p><div id="figure" style="margin: 10px"></div></body></html>
"""


def _tornado_missing(e: ImportError) -> OptionalDependencyError:
    """Return the error of a WebAgg window without tornado (the ``interactive`` extra)."""
    return OptionalDependencyError(
        f"gui='webagg' needs tornado ({e}): pip install 'qpcom[interactive]' (or tornado)"
    )


class PacedManager(FigureManagerWebAgg):
    """WebAgg's figure manager, sending a page a new frame only once it drew the last one.

    Sockets with ``acks_frames`` set (the page of :func:`make_webagg_app`) are waited
    for: after a frame was sent, :meth:`refresh_all` only notes that a newer one is due,
    and :meth:`frame_drawn` sends it when every such socket has drawn its frame. With no
    such socket waiting, each frame goes out at once, as with matplotlib's manager (the
    sockets share one difference base, so all of them get the same frames).

    Attributes
    ----------
    awaiting : the sockets whose last frame is not drawn yet.
    due : whether the canvas holds a frame not sent yet.
    """

    def __init__(self, canvas: FigureCanvasWebAggCore, num: int) -> None:
        super().__init__(canvas, num)
        self.awaiting: set[Any] = set()
        self.due = False

    def refresh_all(self) -> None:
        """Send the canvas's changes to every socket, unless a page has not drawn the last."""
        if self.awaiting:
            self.due = True
            return
        self.due = False
        if not self.web_sockets:
            return
        diff = cast(FigureCanvasWebAggCore, self.canvas).get_diff_image()
        if diff is None:
            return
        for s in self.web_sockets:
            s.send_binary(diff)
            if getattr(s, "acks_frames", False):
                self.awaiting.add(s)

    def frame_drawn(self, web_socket: Any) -> None:
        """Note that ``web_socket``'s page drew its frame; send the due one when all did."""
        self.awaiting.discard(web_socket)
        if self.due and not self.awaiting:
            self.refresh_all()

    def remove_web_socket(self, web_socket: Any) -> None:
        """Forget a closed socket (also as one awaited)."""
        self.web_sockets.discard(web_socket)
        self.frame_drawn(web_socket)


def _ignore_closed(sent: Any) -> None:
    """Retrieve a finished write's error (the socket closed), so asyncio does not log it."""
    if not sent.cancelled():
        sent.exception()


def make_webagg_app(session: InteractiveSession) -> tuple[Any, FigureManagerWebAgg]:
    """Build a tornado application serving ``session``'s figure (page ``/``, socket ``/ws``).

    The figure gets a WebAgg canvas and a :class:`PacedManager`; the manager's default
    key and mouse handlers are disconnected so the session's keys are not shadowed by the
    navigation shortcuts, and the session is connected to the canvas. ``/favicon.ico``
    answers 204 (the page names matplotlib's icon), so no request is logged as missing.

    Returns
    -------
    ``(app, manager)``: the ``tornado.web.Application`` and the figure's manager.
    """
    try:
        import tornado.ioloop
        import tornado.web
        import tornado.websocket
    except ImportError as e:
        raise _tornado_missing(e) from e

    canvas = FigureCanvasWebAggCore(session.view.fig)
    manager = PacedManager(canvas, 1)
    for cid in (manager.key_press_handler_id, manager.button_press_handler_id):
        if cid is not None:
            canvas.mpl_disconnect(cid)
    session.connect(canvas)
    page = _PAGE.replace("TITLE", session.scenario.name)

    class Page(tornado.web.RequestHandler):
        def get(self) -> None:
            self.write(page)

    class NoIcon(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_status(204)

    class MplJs(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "application/javascript")
            self.write(FigureManagerWebAgg.get_javascript())

    class Socket(tornado.websocket.WebSocketHandler):
        supports_binary = True
        acks_frames = False
        _move: dict[str, Any] | None = None

        def open(self) -> None:
            manager.add_web_socket(self)

        def on_close(self) -> None:
            manager.remove_web_socket(self)

        def on_message(self, message: str | bytes) -> None:
            msg = json.loads(message)
            kind = msg.get("type")
            if kind == "motion_notify":
                if self._move is None:
                    tornado.ioloop.IOLoop.current().add_callback(self._handle_move)
                self._move = msg  # a later move replaces one not handled yet
                return
            self._handle_move()  # a waiting move goes first: the messages keep their order
            if kind == "supports_binary":
                self.supports_binary = msg["value"]
            elif kind == "frame_acks":
                self.acks_frames = True
            elif kind == "frame_drawn":
                manager.frame_drawn(self)
            else:
                manager.handle_json(msg)

        def _handle_move(self) -> None:
            msg, self._move = self._move, None
            if msg is not None:
                manager.handle_json(msg)

        def _send(self, message: str | bytes, binary: bool = False) -> None:
            """Write ``message``; a socket closing meanwhile drops it (on_close follows)."""
            try:
                sent = self.write_message(message, binary=binary)
            except tornado.websocket.WebSocketClosedError:
                return
            sent.add_done_callback(_ignore_closed)

        def send_json(self, content: object) -> None:
            self._send(json.dumps(content))

        def send_binary(self, blob: bytes) -> None:
            if self.supports_binary:
                self._send(blob, binary=True)
            else:
                self._send("data:image/png;base64," + base64.b64encode(blob).decode())

    app = tornado.web.Application(
        [
            (r"/", Page),
            (r"/favicon.ico", NoIcon),
            (r"/mpl.js", MplJs),
            (r"/ws", Socket),
            (
                r"/_static/(.*)",
                tornado.web.StaticFileHandler,
                {"path": FigureManagerWebAgg.get_static_file_path()},
            ),
            (
                r"/_images/(.*)",
                tornado.web.StaticFileHandler,
                {"path": str(Path(matplotlib.get_data_path(), "images"))},
            ),
        ]
    )
    return app, manager


def serve(
    session: InteractiveSession, *, port: int, address: str, open_browser: bool
) -> InteractiveSession:
    """Serve ``session`` at ``http://address:port/`` until ``q`` is pressed or Ctrl+C.

    Parameters
    ----------
    session : the session to show.
    port : TCP port (0: any free port; the URL printed says which).
    address : address to listen on.
    open_browser : open the page in the default browser.

    Returns
    -------
    The session, after the server stopped.
    """
    app, _manager = make_webagg_app(session)
    try:
        import tornado.ioloop
        from tornado.httpserver import HTTPServer
        from tornado.netutil import bind_sockets
    except ImportError as e:
        raise _tornado_missing(e) from e

    async def main() -> None:
        try:
            sockets = bind_sockets(port, address)
        except OSError as e:
            raise QpcomError(
                f"port: could not listen on {address}:{port} ({e}); try another --port"
            ) from e
        HTTPServer(app).add_sockets(sockets)
        url = f"http://{address}:{sockets[0].getsockname()[1]}/"
        print(
            f"qpcom interactive ({session.scenario.name}): open {url}  (Ctrl+C stops the server)",
            flush=True,
        )
        if open_browser:
            with contextlib.suppress(Exception):
                webbrowser.open(url)
        stop = asyncio.Event()
        session.on_quit = stop.set
        session.start_timer()
        await stop.wait()

    with contextlib.suppress(KeyboardInterrupt):
        tornado.ioloop.IOLoop.current()  # make sure tornado's loop policy is in place
        asyncio.run(main())
    return session
