"""The web view (``--web [PORT]``): the live state as one page for a tablet beside the user.

:class:`WebView` serves one HTTP page (``/``, with its script and style
under ``/static/``) and one WebSocket (``/ws``) from its own thread and
asyncio loop, so nothing it does (a slow tablet, a stalled network, JSON
encoding, camera images) can block or slow the session's loop.  The session
side only calls :meth:`WebView.publish` with each new
:class:`~hatlink.live.state.LiveState` (what
:class:`~hatlink.live.state.LiveStateObserver` makes, the same object the
terminal view reads): that stores one reference, nothing more.  The
server's thread looks for a new state every :data:`POLL_S` (20 ms) and
offers it to each browser, which gets the newest state when it is ready for
one; older ones are dropped, never queued.  Camera images (:mod:`hatlink.live.camera`) go the
same way, as binary WebSocket messages.

Messages to the page (text, JSON): ``{"type": "hello", "camera": {...}|null}``
once, then ``{"type": "state", "state": <LiveState.to_dict()>, "camera":
{"source", "images", "age_s", "rotate_deg"}|null}`` at the frame rate.
Binary messages are the newest camera image's bytes (JPEG or PNG).  The page
sends nothing; whatever it sends is ignored.

Security: the server binds 127.0.0.1 unless ``host`` says otherwise, and
then logs a warning (anyone who can reach the port sees the head tilt and
the robot's camera).  It never accepts commands.  WebSocket requests from a
page of another origin are refused (a web site open in the same browser
cannot read the stream), and the page's Content-Security-Policy lets it load
nothing from anywhere else.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from importlib import resources
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from ..errors import ConfigError

if TYPE_CHECKING:
    from ..session import Session
    from .camera import CameraImage, CameraSource
    from .state import LiveState, LiveStateObserver

log = logging.getLogger(__name__)

__all__ = ["ALL_INTERFACES", "DEFAULT_PORT", "LOCAL_HOSTS", "WebView", "require_websockets"]

#: ``--web`` without a port.
DEFAULT_PORT = 8765
#: How often the server's thread looks for a new state (s): faster than the hat's
#: 20 Hz, and it keeps the session's side down to storing a reference (bench/web_view.py).
POLL_S = 0.02
#: Bind addresses that only this computer can reach (no warning).
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
#: Bind addresses that mean every interface (the page's address is then this computer's).
ALL_INTERFACES = ("", "0.0.0.0", "::")
WEB_HINT = "pip install 'hatlink[web]' (or pip install -e '.[web]' in a checkout)"

#: Files under /static/ and their content types (nothing else is served).
STATIC_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
}
#: The page may load its own files and talk to its own server, nothing else.
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; "
       "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


def require_websockets() -> None:
    """Import websockets, or raise :class:`~hatlink.ConfigError` saying what to install."""
    try:
        import websockets.asyncio.server  # noqa: F401
    except ImportError as e:
        raise ConfigError(f"--web needs the websockets package ({e}): {WEB_HINT}") from e


def _static_files() -> dict[str, bytes]:
    """The page's files (package data under ``hatlink/live/static``) by name."""
    out: dict[str, bytes] = {}
    for entry in resources.files("hatlink.live").joinpath("static").iterdir():
        name = entry.name
        if entry.is_file() and any(name.endswith(s) for s in STATIC_TYPES):
            out[name] = entry.read_bytes()
    if "index.html" not in out:
        raise ConfigError("the web view's page (hatlink/live/static/index.html) is missing: reinstall hatlink")
    return out


class _Client:
    """One browser: the newest state text and image not yet sent to it."""

    def __init__(self) -> None:
        self.state: str | None = None
        self.image: "CameraImage | None" = None
        self.image_seq = 0  # the last image sent (each is sent once)
        self.wake = asyncio.Event()


class WebView:
    """The web view's server (see the module docstring).

    ``port``: TCP port (0: any free one; :attr:`port` says which);
    ``host``: bind address (default 127.0.0.1: this computer only);
    ``camera``: an optional :class:`~hatlink.live.camera.CameraSource`, started
    and closed with the server.  Use as a context manager, or
    :meth:`start` / :meth:`close`.
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", *,
                 camera: "CameraSource | None" = None) -> None:
        if not (0 <= port <= 65535):
            raise ConfigError(f"--web {port}: give a TCP port 1..65535 (default {DEFAULT_PORT})")
        require_websockets()
        self.host = host
        self.port = port
        self.camera = camera
        self._files = _static_files()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self._clients: set[_Client] = set()
        self._newest_state: "LiveState | None" = None
        self._newest_image: "CameraImage | None" = None
        self._pushed_state: "LiveState | None" = None
        self._image_due = False
        self._state_text: str | None = None
        #: the address the server is bound to (None until :meth:`start`)
        self.bound: tuple[Any, ...] | None = None
        #: states handed to :meth:`publish`, and the states and images sent to browsers
        self.published = 0
        self.sent_states = 0
        self.sent_images = 0
        if camera is not None:
            camera.subscribe(self.publish_image)

    # -- life cycle ---------------------------------------------------------------
    @property
    def url(self) -> str:
        """The page's address (for this computer when bound to all interfaces)."""
        host = self.host
        if host in ALL_INTERFACES:
            host = "127.0.0.1"
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/"

    @property
    def clients(self) -> int:
        """Browsers connected now."""
        return len(self._clients)

    def start(self) -> "WebView":
        """Bind and serve on a new thread; returns once the port is open.

        Raises :class:`~hatlink.ConfigError` when the port cannot be bound.
        """
        if self._thread is not None:
            return self
        self._ready.clear()
        self._error = None
        self._thread = threading.Thread(target=self._run, name="hatlink-web", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            err, self._error = self._error, None
            self._thread.join(timeout=2.0)
            self._thread = None
            if isinstance(err, OSError):
                raise ConfigError(f"--web: cannot listen on {self.host}:{self.port} ({err.strerror or err}); "
                                  "give another port (--web PORT) or stop what uses it") from err
            raise err
        if self.host not in LOCAL_HOSTS:
            log.warning(
                "web view on %s:%d: anyone who can reach this computer on that port can watch the head tilt"
                "%s; use it only on a network you trust (the default, 127.0.0.1, is this computer only)",
                self.host or "all interfaces", self.port, " and the robot's camera" if self.camera else "",
            )
        if self.camera is not None:
            try:
                self.camera.start()
            except BaseException:
                self.close()
                raise
        log.info("web view: %s", self.url)
        return self

    def close(self) -> None:
        """Stop the camera and the server, closing every page's socket (idempotent)."""
        if self.camera is not None:
            self.camera.close()
        loop, th = self._loop, self._thread
        if loop is not None and self._stop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:  # the loop has just ended
                pass
        if th is not None:
            th.join(timeout=5.0)
            if th.is_alive():
                log.warning("the web view's server did not stop within 5 s; it ends with the program")
        self._thread = None

    def __enter__(self) -> "WebView":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the session side -----------------------------------------------------------
    def watch(self, session: "Session", live: "LiveStateObserver | None" = None) -> "LiveStateObserver":
        """Show ``session``: publish every snapshot of ``live`` (the
        :class:`~hatlink.live.state.LiveStateObserver` the other views read; one is
        attached to ``session`` when None) and return that observer."""
        from .state import LiveStateObserver

        if live is None:
            live = LiveStateObserver(session)
        live.subscribe(self.publish)
        if live.latest is not None:
            self.publish(live.latest)
        return live

    def publish(self, state: "LiveState") -> None:
        """Offer ``state`` to every page (any thread; the newest state wins).

        It only stores a reference: no lock, no system call, nothing that waits.
        The server's thread picks the newest state up every :data:`POLL_S`.
        """
        self.published += 1
        self._newest_state = state

    def publish_image(self, image: "CameraImage") -> None:
        """Offer a camera image to every page (any thread; the newest image wins)."""
        self._newest_image = image
        if not self._image_due:
            self._image_due = True
            self._wake(self._push_image)

    def _wake(self, fn: Any) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            self._image_due = False
            return
        try:
            loop.call_soon_threadsafe(fn)
        except RuntimeError:  # the server is shutting down
            pass

    # -- the server thread ------------------------------------------------------------
    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as e:  # noqa: BLE001 - reported by start()
            if not self._ready.is_set():
                self._error = e
            else:
                log.exception("the web view's server stopped")
        finally:
            self._ready.set()
            self._loop = None
            loop.close()

    async def _serve(self) -> None:
        from websockets.asyncio.server import serve

        self._stop = asyncio.Event()
        async with serve(self._handler, self.host, self.port, process_request=self._http,
                         compression=None, max_size=4096, ping_interval=5.0, ping_timeout=10.0,
                         close_timeout=1.0,  # a page that keeps an HTTP socket open delays close() at most this
                         server_header=None) as server:
            if self.port == 0:
                self.port = server.sockets[0].getsockname()[1]
            self.bound = server.sockets[0].getsockname()
            self._ready.set()
            poll = asyncio.get_running_loop().create_task(self._poll_states())
            try:
                await self._stop.wait()
            finally:
                poll.cancel()

    def _camera_json(self) -> str:
        cam = self.camera
        if cam is None:
            return "null"
        img = self._newest_image
        return json.dumps({
            "source": cam.spec,
            "images": cam.images,
            "age_s": round(time.monotonic() - img.t_s, 3) if img is not None else None,
            "rotate_deg": cam.rotate_deg,
        })

    async def _poll_states(self) -> None:
        failed = False
        while True:
            await asyncio.sleep(POLL_S)
            try:
                self._push_state()
            except Exception:  # noqa: BLE001 - the pages show stale; the session goes on
                if not failed:
                    log.exception("web view: a state could not be sent; the pages will show it as stale")
                failed = True

    def _push_state(self) -> None:
        state = self._newest_state
        if state is None or state is self._pushed_state:
            return
        self._pushed_state = state
        text = '{"type":"state","state":' + state.to_json() + ',"camera":' + self._camera_json() + "}"
        self._state_text = text
        for c in self._clients:
            c.state = text
            c.wake.set()

    def _push_image(self) -> None:
        self._image_due = False
        img = self._newest_image
        if img is None:
            return
        for c in self._clients:
            c.image = img
            c.wake.set()

    def _response(self, status: int, body: bytes, content_type: str) -> Any:
        import email.utils
        import http

        from websockets.datastructures import Headers
        from websockets.http11 import Response

        st = http.HTTPStatus(status)
        headers = Headers([
            ("Date", email.utils.formatdate(usegmt=True)),
            ("Content-Type", content_type),
            ("Content-Length", str(len(body))),
            ("Cache-Control", "no-store"),
            ("X-Content-Type-Options", "nosniff"),
            ("Referrer-Policy", "no-referrer"),
            ("Content-Security-Policy", CSP),
            ("Connection", "close"),
        ])
        return Response(st.value, st.phrase, headers, body)

    def _http(self, connection: Any, request: Any) -> Any:
        """Serve the page's files; let a same-origin ``/ws`` through to the WebSocket."""
        path = urlsplit(request.path).path
        if path == "/ws":
            origin = request.headers.get("Origin")
            if origin is not None and urlsplit(origin).netloc != request.headers.get("Host"):
                log.warning("web view: refused a WebSocket from another origin (%s)", origin)
                return self._response(403, b"another origin may not read this stream\n", "text/plain; charset=utf-8")
            return None
        if path == "/favicon.ico":
            return self._response(204, b"", "text/plain; charset=utf-8")
        if path in ("/", "/index.html"):
            name = "index.html"
        elif path.startswith("/static/"):
            name = path[len("/static/"):]
        else:
            name = ""
        body = self._files.get(name)  # keys are bare file names: no path reaches outside them
        if body is None:
            return self._response(404, b"not found: the web view is at /\n", "text/plain; charset=utf-8")
        ext = name[name.rfind("."):]
        return self._response(200, body, STATIC_TYPES[ext])

    async def _handler(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        client = _Client()
        self._clients.add(client)
        reader = asyncio.get_running_loop().create_task(self._drain(ws))
        try:
            cam = self.camera
            hello = {"type": "hello", "camera": None if cam is None else {"source": cam.spec, "rotate_deg": cam.rotate_deg}}
            await ws.send(json.dumps(hello))
            client.state = self._state_text
            client.image = self._newest_image
            client.wake.set()
            while not reader.done():
                await client.wake.wait()
                client.wake.clear()
                image, client.image = client.image, None
                if image is not None and image.seq != client.image_seq:
                    client.image_seq = image.seq
                    await ws.send(image.data)
                    self.sent_images += 1
                text, client.state = client.state, None
                if text is not None:
                    await ws.send(text)
                    self.sent_states += 1
        except ConnectionClosed:
            pass
        finally:
            self._clients.discard(client)
            reader.cancel()

    async def _drain(self, ws: Any) -> None:
        """Read (and ignore) what the page sends, so a closed socket ends the handler."""
        from websockets.exceptions import ConnectionClosed

        try:
            async for _ in ws:
                pass
        except ConnectionClosed:
            pass
        finally:
            for c in list(self._clients):
                c.wake.set()
