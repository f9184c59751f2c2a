"""What the live views cost the session: snapshots, JSON, terminal rendering.

    python bench/live_view.py [--frames N] [--repeat R]

Feeds N orientation frames (default 6000, i.e. 5 min at 20 Hz; tilts in
every direction, a scripted start) through a real :class:`hatlink.session.Session`
(Teleop, the safety gate, the 10 Hz ticks, a simulated Stretch), once
without and once with a :class:`hatlink.live.LiveStateObserver` (a snapshot
after every frame, tick and event), and reports the session's cost per frame
both ways (the difference is what the observer adds on the session's
thread).  Then it times, on a snapshot of that session: ``LiveStateObserver.snapshot()``,
``LiveState.to_json()`` (what a web view would send per frame) and one draw of
the terminal view (``render()`` printed by a rich Console 110 wide into
/dev/null; ``hatlink monitor`` draws 10 times a second).  Each figure is the
median of R runs (default 5), in µs per call (ms for the draw); the garbage
collector stays on.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402

from hatlink.live import LiveStateObserver  # noqa: E402
from hatlink.live.terminal import REFRESH_HZ, render  # noqa: E402
from hatlink.orientation import euler_to_quat  # noqa: E402
from hatlink.protocol import Frame  # noqa: E402
from hatlink.session import Session  # noqa: E402
from hatlink.switching import ScriptedOperator  # noqa: E402


def frames(n: int, rate: float = 20.0) -> list[tuple[float, Frame]]:
    t = np.arange(n) / rate
    pitch = 50.0 * np.sin(2 * np.pi * t / 17.0)
    roll = 40.0 * np.sin(2 * np.pi * t / 23.0)
    pitch[: int(3 * rate)] = 0.0  # still for the scripted start's calibration
    roll[: int(3 * rate)] = 0.0
    q = np.round(euler_to_quat(np.zeros(n), pitch, roll) * 16384).astype(int)
    return [(float(t[i]), Frame(i & 0xFFFF, int(t[i] * 1000) & 0xFFFFFF, *map(int, q[i]), 0xFF, 0)) for i in range(n)]


def session_us_per_frame(fs: list[tuple[float, Frame]], observe: bool) -> tuple[float, Session, LiveStateObserver | None]:
    s = Session(operator=ScriptedOperator(1.0, []), initial_mode="arm")
    obs = LiveStateObserver(s) if observe else None
    t0 = time.perf_counter()
    for t, f in fs:
        s.frame(t, f)
    return (time.perf_counter() - t0) / len(fs) * 1e6, s, obs


def per_call_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=6000)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    fs = frames(a.frames)
    bare, seen = [], []
    obs = None
    for _ in range(a.repeat):
        bare.append(session_us_per_frame(fs, False)[0])
        us, _s, obs = session_us_per_frame(fs, True)
        seen.append(us)
    assert obs is not None and obs.latest is not None
    snap = [per_call_us(obs.snapshot, 2000) for _ in range(a.repeat)]
    st = obs.latest
    js = [per_call_us(st.to_json, 1000) for _ in range(a.repeat)]
    with open(os.devnull, "w") as sink:
        console = Console(file=sink, width=110, force_terminal=True, color_system="truecolor")
        draw = [per_call_us(lambda: console.print(render(st)), 100) / 1000.0 for _ in range(a.repeat)]
    med = statistics.median
    print(f"hatlink live view cost, {a.frames} frames at 20 Hz, median of {a.repeat} runs "
          f"(Python {platform.python_version()}, {platform.machine()})")
    print(f"  session per frame, no observer      {med(bare):8.1f} µs")
    print(f"  session per frame, LiveStateObserver {med(seen):7.1f} µs  (+{med(seen) - med(bare):.1f} µs)")
    print(f"  LiveStateObserver.snapshot()        {med(snap):8.1f} µs")
    print(f"  LiveState.to_json()                 {med(js):8.1f} µs")
    print(f"  terminal view, one draw (110 cols)  {med(draw):8.2f} ms  "
          f"({med(draw) * REFRESH_HZ / 10:.1f} % of a core at {REFRESH_HZ:g} Hz)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
