"""The web view's cost to the session, and how fresh the page's state is.

    python bench/web_view.py [--seconds S] [--clients N]

A real Session is fed frames by hand at 20 Hz in real time (the head tilting
back and forth, started), ticking at 10 Hz, watched by a LiveStateObserver
that a WebView publishes; N headless Chromium pages (Debian's chromium
through Playwright) show it.  It measures:

* the session thread's cost of the web view: ``WebView.publish`` per call
  (all the session thread does for the web view), and for scale the whole
  ``Session.frame`` step it is part of (Teleop, gate, the snapshot, publish);
* the age of each state when a page receives it: the page's ``Date.now()``
  at the message minus the snapshot's ``wall_s`` (same machine, same clock);
* states per second each page receives.

Then the same with a client that reads nothing for the whole run (a stalled
tablet): publish's cost must not change, since old states are dropped.
"""

from __future__ import annotations

import argparse
import platform
import shutil
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

import numpy as np  # noqa: E402

from hatlink.live.state import LiveStateObserver  # noqa: E402
from hatlink.live.web import WebView  # noqa: E402
from hatlink.orientation import euler_to_quat  # noqa: E402
from hatlink.protocol import Frame  # noqa: E402
from hatlink.session import Session  # noqa: E402
from hatlink.switching import ScriptedOperator  # noqa: E402

PAGE_PROBE = """() => {
    window.__ages = [];
    const ws = new WebSocket(`ws://${location.host}/ws`);
    ws.onmessage = (ev) => {
        if (typeof ev.data !== "string") return;
        const m = JSON.parse(ev.data);
        if (m.type === "state") window.__ages.push(Date.now() - 1000 * m.state.wall_s);
    };
}"""


def frame(i: int, pitch: float) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, 0.0) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), 0xFF, 0)


class Timed:
    """Wraps a callable and records each call's duration (s)."""

    def __init__(self, fn) -> None:
        self.fn, self.times = fn, []

    def __call__(self, *a) -> None:
        t0 = time.perf_counter()
        self.fn(*a)
        self.times.append(time.perf_counter() - t0)


def run(seconds: float, clients: int, stalled: bool) -> dict:
    from playwright.sync_api import sync_playwright

    s = Session(operator=ScriptedOperator(0.5, []), initial_mode="arm")
    with WebView(0) as web:
        live = LiveStateObserver()
        pub = Timed(web.publish)
        live.subscribe(pub)
        live.attach(s)
        step = Timed(s.frame)  # the whole session step (Teleop, gate, snapshot, publish), for scale
        stall_sock = None
        if stalled:
            import socket

            stall_sock = socket.create_connection(("127.0.0.1", web.port))
            stall_sock.sendall(
                (f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{web.port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                 "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
            # and never read again: the server's buffers to it fill up
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=shutil.which("chromium"))
            pages = [b.new_page() for _ in range(clients)]
            for p in pages:
                p.goto(web.url)
                p.evaluate(PAGE_PROBE)
            time.sleep(0.5)
            stop = threading.Event()

            def feed() -> None:
                t0 = time.monotonic()
                i = 0
                while not stop.is_set():
                    t = i * 0.05
                    while time.monotonic() - t0 < t:
                        time.sleep(0.002)
                    step(t, frame(i, 40.0 * np.sin(2 * np.pi * t / 4.0)))
                    i += 1

            th = threading.Thread(target=feed)
            pub.times.clear()
            step.times.clear()
            th.start()
            # the browsers' greenlet loop must keep running while the feed thread publishes
            pages[0].wait_for_timeout(seconds * 1000)
            stop.set()
            th.join()
            ages = [p.evaluate("window.__ages")[1:] for p in pages]  # the first: the snapshot from before
            b.close()
        if stall_sock is not None:
            stall_sock.close()
        sent = web.sent_states
    all_ages = np.concatenate([np.asarray(a, float) for a in ages])
    return {
        "publish_us": np.asarray(pub.times) * 1e6,
        "step_us": np.asarray(step.times) * 1e6,
        "ages_ms": all_ages,
        "rate_hz": [len(a) / seconds for a in ages],
        "published": len(pub.times),
        "sent": sent,
    }


def baseline(seconds: float) -> np.ndarray:
    """Session.frame (µs) with a LiveStateObserver and no web view, the same feed."""
    s = Session(operator=ScriptedOperator(0.5, []), initial_mode="arm")
    LiveStateObserver(s)
    step = Timed(s.frame)
    t0 = time.monotonic()
    i = 0
    while i * 0.05 < seconds:
        t = i * 0.05
        while time.monotonic() - t0 < t:
            time.sleep(0.002)
        step(t, frame(i, 40.0 * np.sin(2 * np.pi * t / 4.0)))
        i += 1
    return np.asarray(step.times[20:]) * 1e6


def show(name: str, r: dict) -> None:
    pu, sn, ag = r["publish_us"], r["step_us"], r["ages_ms"]
    print(f"{name}:")
    print(f"  WebView.publish on the session thread: median {np.median(pu):.1f} µs, p99 {np.percentile(pu, 99):.1f} µs, "
          f"max {pu.max():.1f} µs over {len(pu)} states")
    print(f"  (a whole Session.frame with it, for scale: median {np.median(sn):.0f} µs, p99 {np.percentile(sn, 99):.0f} µs)")
    print(f"  state age at the page: median {np.median(ag):.1f} ms, p99 {np.percentile(ag, 99):.1f} ms, max {ag.max():.1f} ms")
    print(f"  states per second per page: {', '.join(f'{x:.1f}' for x in r['rate_hz'])} "
          f"({r['published']} published, {r['sent']} sent to all clients)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--clients", type=int, default=2)
    args = ap.parse_args()
    print(f"{platform.python_implementation()} {platform.python_version()} on {platform.machine()}, "
          f"{args.clients} pages, {args.seconds:g} s, frames 20 Hz + ticks 10 Hz")
    b = baseline(args.seconds)
    print(f"baseline, no web view: Session.frame with a LiveStateObserver: median {np.median(b):.0f} µs, "
          f"p99 {np.percentile(b, 99):.0f} µs")
    show("pages reading", run(args.seconds, args.clients, stalled=False))
    show("pages reading + one stalled client", run(args.seconds, args.clients, stalled=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
