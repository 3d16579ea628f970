"""The browser adapter: an interactive session served as a web page (matplotlib's WebAgg).

A small tornado application embeds the session's figure with matplotlib's
``backend_webagg_core`` (no pyplot): the page ``/`` loads matplotlib's JavaScript
(``/mpl.js``, ``/_static``, ``/_images``) and talks to the figure over the websocket
``/ws``; mouse and key events arrive there as matplotlib events, so the session runs
unchanged, and frames go back to the browser as difference images (see
:mod:`qpcom.viz.interactive.view`). For machines without a display; tornado is an
optional dependency (``pip install 'qpcom[interactive]'``), imported on use.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import webbrowser
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.backends.backend_webagg_core import FigureCanvasWebAggCore, FigureManagerWebAgg

from qpcom.errors import QpcomError
from qpcom.viz.interactive.session import InteractiveSession

__all__ = ["make_webagg_app", "serve"]

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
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
});
</script>
<title>qpcom interactive: TITLE</title></head>
<body><p style="font-family: sans-serif">qpcom interactive: TITLE. Click the figure once so
it receives keys; press h for help.</p><div id="figure" style="margin: 10px"></div></body></html>
"""


def _tornado_missing(e: ImportError) -> QpcomError:
    return QpcomError(
        f"gui='webagg' needs tornado ({e}): pip install 'qpcom[interactive]' (or tornado)"
    )


def make_webagg_app(session: InteractiveSession) -> tuple[Any, FigureManagerWebAgg]:
    """Build a tornado application serving ``session``'s figure (page ``/``, socket ``/ws``).

    The figure gets a WebAgg canvas and manager; the manager's default key and mouse
    handlers are disconnected so the session's keys are not shadowed by the navigation
    shortcuts, and the session is connected to the canvas.

    Returns
    -------
    ``(app, manager)``: the ``tornado.web.Application`` and the figure's manager.
    """
    try:
        import tornado.web
        import tornado.websocket
    except ImportError as e:
        raise _tornado_missing(e) from e

    canvas = FigureCanvasWebAggCore(session.view.fig)
    manager = FigureManagerWebAgg(canvas, 1)
    for cid in (manager.key_press_handler_id, manager.button_press_handler_id):
        if cid is not None:
            canvas.mpl_disconnect(cid)
    session.connect(canvas)
    page = _PAGE.replace("TITLE", session.scenario.name)

    class Page(tornado.web.RequestHandler):
        def get(self) -> None:
            self.write(page)

    class MplJs(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "application/javascript")
            self.write(FigureManagerWebAgg.get_javascript())

    class Socket(tornado.websocket.WebSocketHandler):
        supports_binary = True

        def open(self) -> None:
            manager.add_web_socket(self)

        def on_close(self) -> None:
            manager.remove_web_socket(self)

        def on_message(self, message: str | bytes) -> None:
            msg = json.loads(message)
            if msg.get("type") == "supports_binary":
                self.supports_binary = msg["value"]
            else:
                manager.handle_json(msg)

        def send_json(self, content: object) -> None:
            self.write_message(json.dumps(content))

        def send_binary(self, blob: bytes) -> None:
            if self.supports_binary:
                self.write_message(blob, binary=True)
            else:
                self.write_message("data:image/png;base64," + base64.b64encode(blob).decode())

    app = tornado.web.Application(
        [
            (r"/", Page),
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
