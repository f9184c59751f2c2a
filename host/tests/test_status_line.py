"""`hatlink teleop`'s one-line status: read from the live views' state object, so it says
what the robot was told (the gated command), stale when the data is, and the calibration."""

from __future__ import annotations

import numpy as np

from hatlink.demo import ScriptedOperator
from hatlink.orientation import euler_to_quat
from hatlink.protocol import Frame
from hatlink.session import Session
from hatlink.status_line import status_line


def frame(i: int, pitch: float, calib: int = 0xFF) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, 0.0) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), calib, 0)


def test_the_line_follows_the_gated_command_and_goes_stale():
    s = Session(operator=ScriptedOperator(1.0, []))
    for i in range(100):  # still until 3 s, then the head forward 30°
        s.frame(i * 0.05, frame(i, 30.0 if i * 0.05 > 3.0 else 0.0))
    line = status_line(s)
    v = s.last_command.velocities["base_translate"]
    assert v > 0.0
    assert f"base_translate {v:+.3f} m/s" in line
    assert "drive active" in line and "link none" in line and "gate 0" in line
    assert "calib 3/3/3/3" in line
    assert "battery" not in line  # no link, no status report: nothing to say
    s.advance(s.time_s + 1.0)  # no frame for a second: stale, and the robot was told zero
    line = status_line(s)
    assert "drive stale" in line and "still" in line and "base_translate" not in line


def test_before_any_frame_the_line_says_nothing_moves():
    s = Session(operator=ScriptedOperator(1.0, []))
    line = status_line(s)
    assert "still" in line and "gate 0" in line and "calib" not in line
