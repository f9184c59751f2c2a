#!/usr/bin/env python3
"""Screenshots of the web view for docs/ (docs/web-view.png, web-view-camera.png, web-view-stale.png).

A real Session in arm mode is fed frames by hand (calibrated, then the head tilted
back and a little right: lift up at full speed, the arm extending slowly); the page is
opened in Debian's headless chromium through Playwright, at a tablet's 1280 x 800.
The camera shot adds a synthetic camera image (Pillow) through a camera source's
deliver(); the stale shot is a phone held upright (800 x 1280), drive mode, the camera
turned with rotate=90, taken 2 s after the last update.

    python tools/web_screenshot.py [--out docs]
"""

from __future__ import annotations

import argparse
import io
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from hatlink.live.camera import CameraSource
from hatlink.live.web import WebView
from hatlink.orientation import euler_to_quat
from hatlink.protocol import Frame
from hatlink.session import Session
from hatlink.switching import ScriptedOperator


class StillCamera(CameraSource):
    """A camera that shows one picture, handed over by the script."""

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass


def picture() -> bytes:
    img = Image.new("RGB", (640, 480), (90, 110, 130))
    d = ImageDraw.Draw(img)
    d.rectangle((0, 330, 640, 480), fill=(150, 130, 100))  # floor
    d.rectangle((380, 200, 600, 340), fill=(200, 200, 210))  # a bed
    d.rectangle((380, 180, 600, 215), fill=(120, 60, 60))  # its blanket
    d.rectangle((120, 240, 180, 400), fill=(40, 40, 40))  # the robot's mast, seen from its head
    d.text((12, 12), "synthetic camera image", fill=(255, 255, 255))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=85)
    return buf.getvalue()


def frame(i: int, pitch: float, roll: float) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, roll) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), 0xFF, 0)


def shoot(out: Path, camera: bool, stale: bool = False) -> Path:
    from playwright.sync_api import sync_playwright

    cam = None
    if stale:
        cam = StillCamera("ros2:/camera/color/image_raw/compressed?rotate=90", rotate_deg=90)
    elif camera:
        cam = StillCamera("ros2:/camera/color/image_raw/compressed")
    tilt = (25.0, -10.0) if stale else (-52.0, 22.0)
    with WebView(0, camera=cam) as web:
        s = Session(operator=ScriptedOperator(0.5, []), initial_mode="drive" if stale else "arm")
        web.watch(s)
        for i in range(60):
            pitch, roll = tilt if i >= 40 else (0.0, 0.0)
            s.frame(i * 0.05, frame(i, pitch, roll))
        if cam is not None:
            cam.deliver(picture())
        exe = shutil.which("chromium")
        if exe is None:
            sys.exit("chromium is missing: apt-get install chromium")
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=exe)
            page = b.new_page(viewport={"width": 800, "height": 1280} if stale else {"width": 1280, "height": 800})
            page.goto(web.url)
            page.wait_for_selector("#state[data-state=active]")
            if cam is not None:
                page.wait_for_function("() => Number(document.getElementById('camera-img').dataset.count) >= 1")
            if stale:
                time.sleep(2.0)  # no updates: stale, last known, the camera stale
            else:
                s.frame(60 * 0.05, frame(60, *tilt))  # keep the state fresh while the shot is taken
                time.sleep(0.3)
            path = out / ("web-view-stale.png" if stale else "web-view-camera.png" if camera else "web-view.png")
            page.screenshot(path=str(path), full_page=True)
            b.close()
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    args = ap.parse_args()
    for camera, stale in ((False, False), (True, False), (True, True)):
        print(shoot(args.out, camera, stale))
    return 0


if __name__ == "__main__":
    sys.exit(main())
