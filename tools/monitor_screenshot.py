"""Make docs/monitor-terminal.png: the terminal view of a real ``sim:blanket`` session.

    python tools/monitor_screenshot.py [--out docs/monitor-terminal.png]

Runs the built-in blanket motion on the virtual hat (the firmware on the
MicroPython VM) through a Session with its scripted switch input, keeps the
snapshot in arm mode with the most commanded motion, renders it with rich
(``Console.save_svg``) and turns the SVG into a PNG with headless Chromium
(``chromium --headless --screenshot``).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from rich.console import Console  # noqa: E402

from hatlink.live import LiveState, LiveStateObserver  # noqa: E402
from hatlink.live.terminal import render  # noqa: E402
from hatlink.session import Session  # noqa: E402
from hatlink.sim.motion import builtin_motion  # noqa: E402
from hatlink.switching import ScriptedOperator  # noqa: E402


def busiest_arm_snapshot() -> LiveState:
    m = builtin_motion("blanket")
    s = Session("sim:blanket?speed=max", operator=ScriptedOperator(m.start_s, m.mode_requests),
                initial_mode=m.initial_mode)
    obs = LiveStateObserver(s)
    best: list[tuple[float, LiveState]] = []

    def keep(st: LiveState) -> None:
        if st.mode == "arm" and st.state == "active":
            score = sum(abs(a.fraction) for a in st.actuators)
            if not best or score > best[0][0]:
                best[:] = [(score, st)]

    obs.subscribe(keep)
    s.run()
    if not best:
        raise SystemExit("the blanket session never moved in arm mode")
    return best[0][1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "monitor-terminal.png"))
    ap.add_argument("--width", type=int, default=104, help="terminal columns (default: %(default)s)")
    a = ap.parse_args(argv)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("chromium is not installed: apt-get install chromium")
    st = busiest_arm_snapshot()
    c = Console(record=True, width=a.width, force_terminal=True, color_system="truecolor", file=open("/dev/null", "w"))
    c.print(render(st))
    with tempfile.TemporaryDirectory() as d:
        svg = Path(d) / "monitor.svg"
        c.save_svg(str(svg), title="hatlink monitor sim:blanket")
        w, h = (float(x) for x in re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', svg.read_text()).groups())
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--window-size={int(w)},{int(h) + 1}", f"--screenshot={a.out}", svg.as_uri()],
                       check=True, capture_output=True, timeout=120)
    print(f"{a.out}: t {st.t_s:.1f} s, mode {st.mode}, "
          + ", ".join(f"{x.name} {x.velocity:+.3f} {x.unit}" for x in st.actuators if x.velocity))
    return 0


if __name__ == "__main__":
    sys.exit(main())
