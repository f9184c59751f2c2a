"""The web view (hatlink.live.web, --web/--camera) in a real browser: Debian's headless
Chromium driven by Playwright (executable_path: no browser is downloaded).

The page is fed by real Sessions: frames fed by hand (exact tilts) or the virtual hat
(``sim:`` in real time, the firmware in the MicroPython VM) with a radio stall.  The
camera pane is fed by a ROS 2 publisher of synthetic JPEGs in another process
(host/tests/ros2_jpeg_publisher.py) on a random domain, discovery on localhost only.
One browser for the module.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import random
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hatlink.errors import ConfigError
from hatlink.live.camera import STRETCH_HEAD_CAMERA, OpenCvCamera, Ros2Camera, open_camera
from hatlink.live.web import WebView
from hatlink.orientation import euler_to_quat
from hatlink.protocol import Frame
from hatlink.robots.sim import SimStretch
from hatlink.session import Session, SessionObserver
from hatlink.switching import ScriptedOperator

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PUBLISHER = HERE / "ros2_jpeg_publisher.py"


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:  # a failure, never a skip
        pytest.fail(f"Playwright is missing ({e}): pip install -e '.[test]'")
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("Debian's chromium is missing: apt-get install chromium (tools/apt-packages.txt; "
                    "tools/install-system-deps.sh installs it)")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    pg = ctx.new_page()
    yield pg
    ctx.close()


def expect(locator):
    from playwright.sync_api import expect as pw_expect

    return pw_expect(locator)


def frame(i: int, pitch: float = 0.0, roll: float = 0.0) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, roll) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), 0xFF, 0)


class Feed:
    """A Session fed frames by hand at 20 Hz of session time, started at 0.5 s, watched by a
    LiveStateObserver that a WebView publishes."""

    def __init__(self, web: WebView, mode: str = "arm") -> None:
        self.session = Session(operator=ScriptedOperator(0.5, []), initial_mode=mode)
        self.live = web.watch(self.session)
        self.i = 0

    def hold(self, seconds: float, pitch: float = 0.0, roll: float = 0.0) -> None:
        for _ in range(int(round(seconds * 20))):
            self.session.frame(self.i * 0.05, frame(self.i, pitch, roll))
            self.i += 1


class LiveFeed(Feed):
    """A :class:`Feed` that goes on holding the head still at 20 Hz of wall time on its own
    thread (``with LiveFeed(...) as feed:``), as a running session does: the page gets a
    state every frame, so whatever the test checks is the present, for as long as it checks
    (a feed that stops is marked "last known" by the page after NO_UPDATE_S, app.js)."""

    def __init__(self, web: WebView, mode: str = "arm") -> None:
        super().__init__(web, mode)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-feed", daemon=True)
        self.error: BaseException | None = None

    def _run(self) -> None:
        try:
            while not self._stop.wait(0.05):
                self.hold(0.05)
        except BaseException as e:  # noqa: BLE001 - raised by __exit__
            self.error = e

    def __enter__(self) -> "LiveFeed":
        self.hold(1.0)  # calibrated and active before the page looks
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        assert not self._thread.is_alive(), "the feed's thread did not stop"
        self.session.finish()
        if self.error is not None:
            raise self.error


class Pacer(SessionObserver):
    """Plays a session whose times are the virtual hat's own (``sim:...?speed=max``) at the
    pace of the wall clock, and holds it at ``hold_at_s`` until :meth:`release`.

    Added to the session before the web view's observer, it sleeps in the session's thread
    before each frame and tick is handled by the views, until the wall clock reaches that
    session time.  Teleop, the gate and the stale rules see only the hat's clock (the
    transport's virtual stamps, hatlink/sim/transport.py), so what they decide does not
    depend on how this shared machine schedules the VM and the session's thread; the page
    sees it in real time.  ``stop`` ends the pacing (the session then runs out at once).
    """

    def __init__(self, hold_at_s: float, stop: threading.Event, hold_timeout_s: float = 60.0) -> None:
        self.hold_at_s = hold_at_s
        self.stop = stop
        self.hold_timeout_s = hold_timeout_s
        self.held = threading.Event()
        self._go = threading.Event()
        self._wall0: float | None = None  # the wall clock at session time 0

    def release(self) -> None:
        self._go.set()

    def _pace(self, t_s: float) -> None:
        if self.stop.is_set():
            return
        if t_s >= self.hold_at_s and not self._go.is_set():
            self.held.set()
            if not self._go.wait(self.hold_timeout_s) and not self.stop.is_set():
                raise AssertionError(f"the test never released the session held at {t_s:.2f} s")
            self._wall0 = None  # resume from now
        if self._wall0 is None:
            self._wall0 = time.monotonic() - t_s
        delay = self._wall0 + t_s - time.monotonic()
        if delay > 0:
            self.stop.wait(delay)

    def on_frame(self, t_s: float, frame: Frame) -> None:
        self._pace(t_s)

    def on_tick(self, t_s: float, gated: object, command: object) -> None:
        self._pace(t_s)


def centre(page, selector: str) -> tuple[float, float]:
    b = page.locator(selector).bounding_box()
    assert b is not None, selector
    return b["x"] + b["width"] / 2, b["y"] + b["height"] / 2


def box(page, selector: str) -> dict:
    b = page.locator(selector).bounding_box()
    assert b is not None, selector
    return b


# -- the page, fed exact tilts --------------------------------------------------------------


def test_the_page_shows_the_mode_its_direction_labels_and_loads_nothing_from_elsewhere(page):
    with WebView(0) as web:
        feed = Feed(web, mode="arm")
        feed.hold(1.5)
        requests: list[str] = []
        page.on("request", lambda r: requests.append(r.url))
        page.goto(web.url)
        expect(page.locator("#mode")).to_have_text("arm")
        expect(page.locator("#state")).to_have_attribute("data-state", "active")
        # arm mode: head forward lowers the lift, back raises it, right extends the arm (docs/teleop.md)
        expect(page.locator("#label-pitch-pos .what")).to_have_text("lift down")
        expect(page.locator("#label-pitch-neg .what")).to_have_text("lift up")
        expect(page.locator("#label-roll-pos .what")).to_have_text("extend arm")
        expect(page.locator("#label-roll-neg .what")).to_have_text("retract arm")
        # the labels sit on the side of the diagram their tilt moves the dot to
        up, down = centre(page, "#label-pitch-pos"), centre(page, "#label-pitch-neg")
        left, right = centre(page, "#label-roll-neg"), centre(page, "#label-roll-pos")
        assert up[1] < down[1] and left[0] < right[0]
        # the page's own files and its socket, nothing else
        assert requests and all(u.startswith(web.url) for u in requests), requests
        feed.session.finish()


def test_the_dot_moves_with_the_tilt_and_marks_what_that_tilt_does(page):
    with WebView(0) as web:
        feed = Feed(web, mode="arm")
        feed.hold(1.5)
        page.goto(web.url)
        expect(page.locator("#state")).to_have_attribute("data-state", "active")
        dead = box(page, "#dead")
        x, y = centre(page, "#dot")
        assert dead["x"] < x < dead["x"] + dead["width"] and dead["y"] < y < dead["y"] + dead["height"]
        expect(page.locator(".dir.now")).to_have_count(0)

        feed.hold(0.5, pitch=-50.0)  # head back, beyond saturation: lift up at full speed
        expect(page.locator("#label-pitch-neg")).to_have_class(re.compile(r"\bnow\b"))
        x, y = centre(page, "#dot")
        sat = box(page, "#sat")
        assert y > sat["y"] + sat["height"], "the dot is below the saturation square (towards 'lift up')"
        assert dead["x"] < x < dead["x"] + dead["width"]
        expect(page.locator("#speeds .bar[data-actuator=lift] .txt")).to_contain_text("lift up 100 %")

        feed.hold(0.5, roll=25.0)  # tilt right, between dead zone and saturation: extend the arm
        expect(page.locator("#label-roll-pos")).to_have_class(re.compile(r"\bnow\b"))
        x, y = centre(page, "#dot")
        assert dead["x"] + dead["width"] < x < sat["x"] + sat["width"]
        assert dead["y"] < y < dead["y"] + dead["height"]
        expect(page.locator("#label-pitch-neg")).not_to_have_class(re.compile(r"\bnow\b"))
        expect(page.locator("#readout")).to_contain_text("roll +25°")
        feed.session.finish()


def test_a_tilt_while_not_active_is_never_marked_as_driving(page):
    # the terminal's twin: test_monitor_terminal.py::test_a_tilt_while_not_active_never_reads_as_motion
    with WebView(0) as web:
        feed = Feed(web, mode="arm")
        feed.hold(1.5)
        page.goto(web.url)
        feed.hold(0.5, pitch=-50.0)  # lift up at full speed
        expect(page.locator("#label-pitch-neg")).to_have_class(re.compile(r"\bnow\b"))
        feed.session.advance(feed.i * 0.05 + 3.0)  # no frames: stale, the last sample is still the tilt
        assert feed.live.latest.state == "stale" and feed.live.latest.pitch.drive == -1.0
        expect(page.locator("#state")).to_have_attribute("data-state", "stale")
        expect(page.locator(".dir.now")).to_have_count(0)
        expect(page.locator("#label-pitch-neg .what")).to_have_text("lift up")
        feed.session.finish()


def test_the_page_reconnects_by_itself_after_a_server_restart(page):
    web = WebView(0).start()
    port = web.port
    try:
        feed = Feed(web, mode="arm")
        feed.hold(1.0)
        page.goto(web.url)
        expect(page.locator("body")).to_have_attribute("data-conn", "live")
        expect(page.locator("#mode")).to_have_text("arm")
    finally:
        web.close()
    expect(page.locator("body")).to_have_attribute("data-conn", "gone")
    expect(page.locator("#conn")).to_contain_text("SERVER GONE")
    expect(page.locator("#conn")).to_contain_text("reconnecting")
    expect(page.locator("body")).to_have_attribute("data-stale", "1")
    # what is still shown is marked as the last known, not as what the robot does now
    expect(page.locator("body")).to_have_attribute("data-old", "1")
    expect(page.locator("#state-caption")).to_contain_text("last known")
    expect(page.locator("#speeds-caption")).to_contain_text("LAST KNOWN SPEEDS")
    time.sleep(1.5)  # a few failed attempts: the backoff grows
    # the new server's session goes on (LiveFeed): the page must show it as the present,
    # however long the checks below take (a feed that stopped after one state was "last
    # known" 1 s after the page reconnected, and the data-old check raced that second)
    with WebView(port) as web2, LiveFeed(web2, mode="wrist"):
        expect(page.locator("body")).to_have_attribute("data-conn", "live", timeout=8000)
        expect(page.locator("#mode")).to_have_text("wrist")
        expect(page.locator("#label-roll-pos .what")).to_have_text("wrist right")
        expect(page.locator("body")).to_have_attribute("data-old", "0")
        expect(page.locator("#state-caption")).to_have_text("STATE")


# -- a live session of the virtual hat --------------------------------------------------------


def page_shows(page, timeout_ms: float, **conditions: str) -> None:
    """Wait until every JavaScript condition holds in the page at one instant (checked at
    each animation frame), or fail naming those that did not hold at the end.

    For what the page shows only for a while (a tilt, a stall): one check of all of it at
    once, not one after another while the session moves on."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    body = " && ".join(f"({js})" for js in conditions.values())
    try:
        page.wait_for_function(f"() => {body}", timeout=timeout_ms)
    except PlaywrightTimeout:
        now = {name: page.evaluate(f"() => Boolean({js})") for name, js in conditions.items()}
        shown = page.evaluate("() => [document.body.dataset.conn, document.body.dataset.stale, "
                              "document.getElementById('state').dataset.state, document.getElementById('stale').textContent]")
        raise AssertionError(f"not all shown within {timeout_ms / 1000:g} s: {now}; conn, stale, state, banner: {shown}") from None


JS_DOT_LEFT_OF_DEAD = ("document.getElementById('dot').getBoundingClientRect().x + document.getElementById('dot')"
                       ".getBoundingClientRect().width / 2 < document.getElementById('dead').getBoundingClientRect().x")


def test_a_live_sim_session_shows_active_then_stale_while_the_radio_stalls(page):
    """sim:blanket: drive mode, the user tilts left from 3.5 s; the radio stalls from 5.0 s
    for 2.5 s.  The page shows the tilt, then STALE, then fresh data.

    The firmware runs in the MicroPython VM at speed=max, so the session's times are the
    hat's own clock, and a Pacer plays them at the wall clock's pace: what Teleop decides
    (calibration, stale) never depends on how a loaded machine schedules the VM (at speed=1
    a late burst of frames failed the calibration, T10, and the tilt never showed).  The
    session waits before "start" (2.5 s) until the page shows it."""
    from hatlink.sim.motion import blanket

    m = blanket()
    session = Session("sim:blanket?speed=max&stall_at=5.0&stall_s=2.5&duration=9", SimStretch(),
                      operator=ScriptedOperator(m.start_s, m.mode_requests), initial_mode=m.initial_mode)
    stop = threading.Event()
    pacer = Pacer(hold_at_s=2.0, stop=stop)
    session.add_observer(pacer)  # before the web view's observer: each state is published at its time
    errors: list[BaseException] = []

    def run() -> None:
        try:
            session.run(stop=stop)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    with WebView(0) as web:
        live = web.watch(session)
        th = threading.Thread(target=run)
        th.start()
        try:
            assert pacer.held.wait(30), errors
            page.goto(web.url)
            expect(page.locator("#mode")).to_have_text("drive")
            expect(page.locator("#label-roll-neg .what")).to_have_text("turn left")
            assert live.latest is not None and live.latest.state == "idle"
            pacer.release()
            # the tilt left: 'turn left' marked, active, fresh, the dot left of the dead zone
            page_shows(page, 8000,
                       marked="document.getElementById('label-roll-neg').classList.contains('now')",
                       active="document.getElementById('state').dataset.state === 'active'",
                       fresh="document.body.dataset.stale === '0'",
                       dot_left=JS_DOT_LEFT_OF_DEAD)
            # the stall: STALE on the page, the robot's speeds zero; the server still speaks, so
            # this is the present, not a last known state
            page_shows(page, 6000,
                       banner="document.getElementById('stale').checkVisibility() && "
                              "document.getElementById('stale').textContent.includes('STALE')",
                       stale="document.body.dataset.stale === '1'",
                       state_stale="document.getElementById('state').dataset.state === 'stale'",
                       still="document.querySelector('#speeds .bar[data-actuator=base_rotate] .txt')"
                             "?.textContent === 'still'",
                       present="document.body.dataset.old === '0'")
            # and fresh data again after it
            page_shows(page, 6000,
                       fresh="document.body.dataset.stale === '0'",
                       no_banner="!document.getElementById('stale').checkVisibility()")
        finally:
            stop.set()
            pacer.release()
            th.join(timeout=20)
    assert not th.is_alive()
    assert not errors, errors
    assert session.gate.interventions == 0
    assert session.teleop.calibration_failures == 0


# -- the camera pane ---------------------------------------------------------------------------


def pixel_levels(page, samples: int = 12, every_ms: int = 100) -> list[int]:
    """The shown camera image's left-half grey level, sampled over time in the page."""
    return page.evaluate(
        """async ([n, ms]) => {
            const img = document.getElementById("camera-img");
            const c = document.createElement("canvas");
            c.width = img.naturalWidth; c.height = img.naturalHeight;
            const g = c.getContext("2d");
            const out = [];
            for (let i = 0; i < n; i++) {
                g.drawImage(img, 0, 0);
                out.push(g.getImageData(10, c.height / 2, 1, 1).data[0]);
                await new Promise((r) => setTimeout(r, ms));
            }
            return out;
        }""",
        [samples, every_ms],
    )


def test_the_camera_pane_follows_a_ros2_publisher_in_another_process_and_goes_stale(page, tmp_path):
    domain = random.randint(1, 100)
    topic = f"/hatlink_test_{random.randint(0, 10**6)}/image_raw/compressed"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    pub = subprocess.Popen([sys.executable, str(PUBLISHER), topic, "--rate", "10"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert pub.stdout is not None
        line = pub.stdout.readline()
        assert line.strip() == "ready", (line, pub.stderr.read() if pub.poll() is not None else "")
        cam = open_camera(f"ros2:{topic}?domain_id={domain}")
        with WebView(0, camera=cam) as web:
            feed = Feed(web, mode="drive")
            feed.hold(1.0)
            page.goto(web.url)
            expect(page.locator("#camera-pane")).to_be_visible()
            page.wait_for_function("() => Number(document.getElementById('camera-img').dataset.count) >= 3",
                                   timeout=20000)
            assert page.evaluate("document.getElementById('camera-img').naturalWidth") == 160
            expect(page.locator("body")).to_have_attribute("data-camera-stale", "0")
            expect(page.locator("#camera-stale")).to_be_hidden()
            levels = pixel_levels(page)
            assert min(levels) < 60 and max(levels) > 200, f"the image did not change: {levels}"
            # the diagram stays whole beside the camera
            d, c = box(page, "#diagram"), box(page, "#camera-frame")
            assert d["x"] + d["width"] <= c["x"] or c["y"] >= d["y"] + d["height"], (d, c)
            count = int(page.get_attribute("#camera-img", "data-count") or 0)
            # the publisher stops: the pane says so within about a second
            pub.terminate()
            pub.wait(timeout=10)
            expect(page.locator("#camera-stale")).to_be_visible(timeout=4000)
            expect(page.locator("#camera-stale")).to_contain_text("CAMERA STALE")
            expect(page.locator("body")).to_have_attribute("data-camera-stale", "1")
            expect(page.locator("#camera-status")).to_contain_text("(stale)")
            assert cam.images >= count >= 3
            assert web.sent_images >= 3
            feed.session.finish()
    finally:
        if pub.poll() is None:
            pub.kill()
        pub.wait(timeout=10)


def test_camera_sources_from_their_text():
    cam = open_camera(f"ros2:{STRETCH_HEAD_CAMERA}?rotate=90&domain_id=7&range=subnet")
    assert isinstance(cam, Ros2Camera)
    assert (cam.topic, cam.rotate_deg, cam.domain_id, cam.discovery_range) == (STRETCH_HEAD_CAMERA, 90, 7, "subnet")
    assert isinstance(open_camera("ros2:"), Ros2Camera) and open_camera("ros2:").topic == STRETCH_HEAD_CAMERA
    dev = open_camera("/dev/video2")
    assert isinstance(dev, OpenCvCamera) and dev.device == "/dev/video2"
    num = open_camera("opencv:0")
    assert isinstance(num, OpenCvCamera) and num.device == 0
    for bad, words in [("http://cam/x.jpg", "give ros2:TOPIC"), ("ros2:relative/topic", "absolute"),
                       ("ros2:/t?rotate=45", "0, 90, 180 or 270"), ("ros2:/t?fps=3", "unknown option"),
                       ("opencv:", "camera number")]:
        with pytest.raises(ConfigError, match=re.escape(words)):
            open_camera(bad)


def test_a_local_camera_without_opencv_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "cv2", None)  # import cv2 raises ImportError, as without OpenCV
    with pytest.raises(ConfigError, match="pip install opencv-python-headless"):
        open_camera("opencv:0").start()


def test_a_local_camera_through_opencv_delivers_jpegs_and_says_when_images_stop(tmp_path, caplog):
    """The OpenCV path for real: cv2.VideoCapture reads a video file exactly as it reads a
    /dev/video device (the camera itself is the boundary); each image arrives as a JPEG of
    the frame's content, and when images stop (the file ends, as an unplugged camera does)
    the source says so and sends nothing more."""
    import io

    import cv2
    from PIL import Image

    path = tmp_path / "cam.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    assert w.isOpened()
    for i in range(12):
        w.write(np.full((120, 160, 3), 255 if i % 2 else 0, dtype=np.uint8))  # black, white, black, ...
    w.release()
    cam = open_camera(f"opencv:{path}")
    assert isinstance(cam, OpenCvCamera)
    got = []
    cam.subscribe(got.append)
    with caplog.at_level(logging.WARNING, logger="hatlink.live.camera"):
        cam.max_hz = 100.0
        with cam:
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and not any("no image from the camera" in r.getMessage() for r in caplog.records):
                time.sleep(0.05)
    assert len(got) == 12 and cam.images == 12
    means = []
    for img in got:
        assert img.mime == "image/jpeg"
        pic = Image.open(io.BytesIO(img.data))
        assert pic.size == (160, 120)
        means.append(float(np.asarray(pic.convert("L")).mean()))
    assert [m > 128 for m in means] == [bool(i % 2) for i in range(12)]
    assert any("no image from the camera" in r.getMessage() for r in caplog.records)


# -- the server ------------------------------------------------------------------------------


def test_the_default_bind_is_localhost_and_another_host_warns(caplog):
    with caplog.at_level(logging.WARNING, logger="hatlink.live.web"):
        with WebView(0) as web:
            assert web.bound is not None and web.bound[0] == "127.0.0.1"
            assert web.url.startswith("http://127.0.0.1:")
        assert not [r for r in caplog.records if r.name == "hatlink.live.web" and r.levelno >= logging.WARNING]
        with WebView(0, host="0.0.0.0") as web:
            assert web.bound is not None and web.bound[0] == "0.0.0.0"
    warned = [r.getMessage() for r in caplog.records if r.name == "hatlink.live.web" and r.levelno == logging.WARNING]
    assert len(warned) == 1 and "anyone who can reach this computer" in warned[0], warned


def test_a_busy_port_is_a_clear_error():
    with WebView(0) as web:
        with pytest.raises(ConfigError, match="give another port"):
            WebView(web.port).start()


def test_a_slow_page_gets_the_newest_state_and_the_session_never_waits():
    """A client that reads nothing while thousands of states are published: publish()
    returns at once every time, and the client then gets the newest state, not a queue."""
    from websockets.sync.client import connect

    with WebView(0) as web:
        feed = Feed(web, mode="drive")
        feed.hold(1.0)
        base = feed.live.latest
        assert base is not None
        states = [dataclasses.replace(base, t_s=1000.0 + k) for k in range(3000)]
        with connect(f"ws://127.0.0.1:{web.port}/ws", open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5))["type"] == "hello"
            n0 = web.published
            for s in states:  # the client reads nothing meanwhile
                web.publish(s)
            assert web.published - n0 == 3000
            got = []
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                msg = json.loads(ws.recv(timeout=5))
                got.append(msg["state"]["t_s"])
                if got[-1] == 1000.0 + 2999:
                    break
        assert got[-1] == 1000.0 + 2999, "the newest state reached the page"
        assert len(got) < 3000 / 10, f"old states were queued, not dropped ({len(got)} sent)"


def test_another_origin_may_not_open_the_socket():
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    with WebView(0) as web:
        with pytest.raises(InvalidStatus, match="403"):
            connect(f"ws://127.0.0.1:{web.port}/ws", origin="http://example.com", open_timeout=5)  # type: ignore[arg-type]
        with connect(f"ws://127.0.0.1:{web.port}/ws", origin=f"http://127.0.0.1:{web.port}",  # type: ignore[arg-type]
                     open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5)) == {"type": "hello", "camera": None}


def test_only_the_page_files_are_served():
    import urllib.error
    import urllib.request

    with WebView(0) as web:
        with urllib.request.urlopen(web.url, timeout=5) as r:
            assert r.headers["Content-Type"].startswith("text/html")
            assert "default-src 'none'" in r.headers["Content-Security-Policy"]
            html = r.read().decode()
        assert "/static/app.js" in html and "http" not in html.replace("http-equiv", "")
        with urllib.request.urlopen(web.url + "static/app.js", timeout=5) as r:
            assert r.headers["Content-Type"].startswith("text/javascript")
        for path in ("static/../web.py", "static/missing.js", "etc/passwd", "static/%2e%2e/web.py"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(web.url + path, timeout=5)
            assert e.value.code == 404, path
            e.value.close()


# -- the commands ----------------------------------------------------------------------------


def test_hatlink_monitor_web_serves_the_page_until_it_ends(page):
    """The command itself (a separate process): the page it serves shows its session, and
    says the server is gone when the command ends."""
    proc = subprocess.Popen([sys.executable, "-m", "hatlink", "monitor", "sim:still?speed=1", "--duration", "5",
                             "--web", "0"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        url = None
        for line in proc.stderr:
            m = re.search(r"the live view is at (http://127\.0\.0\.1:\d+/)", line)
            if m:
                url = m.group(1)
                break
        assert url, proc.stderr.read()
        page.goto(url)
        expect(page.locator("#mode")).to_have_text("drive")
        expect(page.locator("#state")).to_have_attribute("data-state", "active", timeout=8000)
        expect(page.locator("#health")).to_contain_text("moves nothing")
        rest = proc.communicate(timeout=30)[1]
        assert proc.returncode == 0, rest
        expect(page.locator("body")).to_have_attribute("data-conn", "gone")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_web_options_without_web_or_in_the_wrong_place_are_clear_errors(capsys):
    from hatlink.cli import main

    assert main(["teleop", "sim:still?speed=max", "--camera", "ros2:/x", "--quiet"]) == 1
    assert "--camera is for the web view: add --web" in capsys.readouterr().err
    assert main(["monitor", "sim:still?speed=max", "--host", "0.0.0.0"]) == 1
    assert "--host is for the web view: add --web" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["teleop", "--web", "sim:still"])
    assert "give SOURCE before --web" in capsys.readouterr().err


def test_hatlink_imports_without_the_web_extra():
    code = (
        "import sys; sys.modules['websockets'] = None\n"
        "import hatlink, hatlink.cli, hatlink.live.web, hatlink.live.camera, hatlink.commands.teleop\n"
        "from hatlink.errors import ConfigError\n"
        "try:\n    hatlink.live.web.WebView(0)\n"
        "except ConfigError as e:\n    print('refused:', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "refused: --web needs the websockets package" in out.stdout and "pip install 'hatlink[web]'" in out.stdout


def test_the_script_example_in_docs_live_view_runs():
    doc = (ROOT / "docs" / "live-view.md").read_text(encoding="utf-8")
    section = doc[doc.index("## Web view"):doc.index("## Camera pane")]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "the web view section lost its example"
    code = m.group(1).replace("WebView(8765)", "WebView(0)").replace("speed=1", "speed=max")
    assert code != m.group(1)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert re.fullmatch(r"the live view is at http://127\.0\.0\.1:\d+/\n", r.stdout), r.stdout
