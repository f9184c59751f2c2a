"""Command-line options of the web view (``--web [PORT]``, ``--host``, ``--camera``),
shared by ``hatlink teleop`` and ``hatlink monitor`` (docs/live-view.md)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from ..live.web import ALL_INTERFACES, DEFAULT_PORT  # stdlib only at import: websockets is imported when serving

if TYPE_CHECKING:
    from ..live.web import WebView


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a port: --web takes an optional PORT, so give SOURCE before --web "
            f"(e.g. 'hatlink teleop sim:blanket --web') or a port after it (--web {DEFAULT_PORT})"
        ) from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port}: give 1..65535 (0: any free port)")
    return port


def add_web_options(p: argparse.ArgumentParser) -> None:
    """Add ``--web [PORT]``, ``--host HOST`` and ``--camera SOURCE`` to a command."""
    p.add_argument("--web", nargs="?", const=DEFAULT_PORT, default=None, type=_port, metavar="PORT",
                   help="also serve the live view as a web page for a tablet or phone, at http://HOST:PORT/ "
                   f"(default port {DEFAULT_PORT}; needs the web extra)")
    p.add_argument("--host", default=None, metavar="HOST",
                   help="address the web view listens on (default 127.0.0.1: this computer only; another one, "
                   "e.g. 0.0.0.0 for a tablet on the same network, logs a warning: anyone who reaches it can watch)")
    p.add_argument("--camera", default=None, metavar="SOURCE",
                   help="show a camera beside the tilt diagram in the web view: ros2:TOPIC (a "
                   "sensor_msgs/CompressedImage topic; Stretch's head camera is "
                   "ros2:/camera/color/image_raw/compressed?rotate=90), opencv:0 or /dev/videoN (needs OpenCV)")


def start_web(args: argparse.Namespace) -> "WebView | None":
    """The web view the options ask for, started (None without ``--web``); errors for
    ``--host``/``--camera`` without ``--web``, a busy port, a camera that cannot be used."""
    from ..errors import ConfigError

    port = getattr(args, "web", None)
    host = getattr(args, "host", None)
    camera = getattr(args, "camera", None)
    if port is None:
        if host is not None or camera is not None:
            raise ConfigError(f"{'--host' if host is not None else '--camera'} is for the web view: add --web [PORT]")
        return None
    from ..live.camera import open_camera
    from ..live.web import WebView

    # a ros2: camera joins the graph the --ros-* options name (the robot's), unless its text says otherwise
    cam = open_camera(camera, domain_id=getattr(args, "ros_domain_id", None),
                      discovery_range=getattr(args, "ros_range", "localhost"),
                      static_peers=tuple(getattr(args, "ros_peer", None) or ())) if camera is not None else None
    web = WebView(port, host if host is not None else "127.0.0.1", camera=cam).start()
    import sys

    where = web.url
    if web.host in ALL_INTERFACES:
        where += f" (from a tablet: http://<this computer's address>:{web.port}/)"
    print(f"hatlink: the live view is at {where}" + (f" (camera {cam.spec})" if cam is not None else ""),
          file=sys.stderr)
    return web
