"""The head gesture as the switch input: a large shake starts or pauses, a small one steps the mode."""

from __future__ import annotations

import math

import pytest

from hatlink.errors import ConfigError
from hatlink.orientation import euler_to_quat
from hatlink.protocol import Frame
from hatlink.session import Session
from hatlink.switching.gesture import GestureOperator


def frame(seq, t, yaw, pitch):
    w, x, y, z = (int(round(float(c) * 16384)) for c in euler_to_quat(yaw, pitch, 0.0))
    return Frame(seq & 0xFFFF, int(round(t * 1000)), w, x, y, z, 0xFF, 0)


def session_with(shakes, tilts, until):
    """shakes: (t0, amplitude°) of 2.5 Hz, 1.2 s yaw shakes; tilts: (t0, t1) of 30° forward pitch."""
    op = GestureOperator("drive")
    sess = Session(operator=op, profile="paper")
    for k in range(int(until * 20)):
        t = k * 0.05
        yaw = sum(a * math.sin(2 * math.pi * 2.5 * (t - t0)) for t0, a in shakes if t0 <= t < t0 + 1.2)
        pitch = 30.0 if any(a <= t < b for a, b in tilts) else 0.0
        sess.frame(t, frame(k, t, yaw, pitch))
    return sess, op


def test_large_starts_small_steps_large_pauses():
    sess, op = session_with([(1.0, 14.0), (6.0, 5.0), (11.0, 14.0)], [(3.5, 5.0), (8.0, 9.5), (12.8, 14.0)], 15.0)
    assert [k for _, _, k in op.shakes] == ["large", "small", "large"]
    assert [sw > 20 for _, sw, _ in op.shakes] == [True, False, True]
    rec = sess.record()
    t, v = rec.tick_t, rec.velocities
    assert v["base_translate"][(t > 3.6) & (t < 5.0)].min() > 0  # started, drive: forward
    assert sess.mode_switches and sess.mode_switches[0][1:] == ("drive", "arm")
    assert v["lift"][(t > 8.1) & (t < 9.5)].max() < 0  # small shake → arm: head down lowers the lift
    assert (v["lift"][t > 12.5] == 0).all() and sess.teleop.state == "stopped"  # large shake: paused
    assert sess.gate.interventions == 0


def test_a_small_shake_never_starts_the_robot():
    sess, op = session_with([(1.0, 5.0)], [(3.0, 5.0)], 6.0)
    assert [k for _, _, k in op.shakes] == ["small"] and not op.started
    assert all((v == 0).all() for v in sess.record().velocities.values())
    assert [a[1] for a in sess.actions] == ["cancel"]


def test_settings_are_checked():
    with pytest.raises(ConfigError):
        GestureOperator("swim")
    with pytest.raises(ConfigError):
        GestureOperator(large_swing_deg=5.0)
