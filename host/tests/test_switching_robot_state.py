"""Switch inputs decide by the robot's real state (Teleop's), not by a memory of their own.

Teleop stops by itself (a start whose calibration window did not fill, T10),
and another input can stop the robot or change its mode.  A whole Session
runs here on frames from a simulated hat (the hardware boundary) and the
sim robot; the operators, Teleop and the gate are the real ones.
"""

from __future__ import annotations

import math

import numpy as np

from hatlink.orientation import euler_to_quat
from hatlink.protocol import FLAG_BUTTON, Frame
from hatlink.session import Session
from hatlink.switching import ClickerOperator, GestureOperator
from hatlink.switching.operators import Action, RobotView, switch_prompt
from hatlink.teleop import Sample, Teleop

DT = 0.05  # the hat's 20 Hz


def frame(t: float, yaw: float, pitch: float, button: bool) -> Frame:
    w, x, y, z = (int(round(float(c) * 16384)) for c in euler_to_quat(yaw, pitch, 0.0))
    k = int(round(t / DT))  # frames lost in a stall show as a jump in seq, as on the radio
    return Frame(k & 0xFFFF, int(round(t * 1000)), w, x, y, z, 0xFF, FLAG_BUTTON if button else 0)


def wide(t0: float):
    """A wide yaw shake from ``t0``: 2.5 Hz, ±14° for 1.2 s (a 28° swing)."""
    return lambda t: 14.0 * math.sin(2 * math.pi * 2.5 * (t - t0)) if t0 <= t < t0 + 1.2 else 0.0


def small(t0: float):
    """A small yaw shake from ``t0``: 2.5 Hz, ±5° for 1.2 s (a 10° swing)."""
    return lambda t: 5.0 * math.sin(2 * math.pi * 2.5 * (t - t0)) if t0 <= t < t0 + 1.2 else 0.0


def quick_wide(t0: float):
    """A quick wide shake from ``t0``: 1.5 cycles at 4 Hz, ±15° (recognised in under 0.4 s)."""
    return lambda t: 15.0 * math.sin(2 * math.pi * 4.0 * (t - t0)) if t0 <= t < t0 + 0.375 else 0.0


class Hat:
    """Streams 20 Hz frames into a session; no frames (a stall) is the session's clock ticking alone."""

    def __init__(self, sess: Session) -> None:
        self.sess = sess
        self.t = 0.0

    def run(self, until: float, *, yaw=lambda t: 0.0, pitch: float = 0.0, button=lambda t: False) -> None:
        while self.t < until - 1e-9:
            t = self.t
            self.sess.frame(t, frame(t, yaw(t), pitch, button(t)))
            self.t = round(t + DT, 6)

    def stall(self, until: float) -> None:
        """The link delivers nothing until ``until``; the session ticks on its clock (as ``arun``)."""
        while self.t < until - 1e-9:
            self.sess.advance(self.t)
            self.t = round(self.t + DT, 6)


def moved(sess: Session, a: float, b: float, joint: str = "base_translate") -> float:
    """The largest |gated velocity| of ``joint`` in ticks a ≤ t < b."""
    rec = sess.record()
    sel = (rec.tick_t >= a) & (rec.tick_t < b)
    return float(np.abs(rec.velocities[joint][sel]).max(initial=0.0))


def test_a_start_the_link_cut_short_leaves_the_robot_stopped_and_one_wide_shake_starts_it():
    """Started by a wide shake, moving; the link stalls and comes back (Teleop re-arms: still
    started, so a wide shake pauses); the link stalls again just after a quick wide shake
    started the robot, so that start's calibration fails (T10: stopped); once the link is
    back, ONE wide shake starts it again."""
    op = GestureOperator("drive")
    sess = Session(operator=op, profile="paper")
    hat = Hat(sess)
    hat.run(2.5, yaw=wide(1.0))  # a wide shake: start
    assert [a[1] for a in sess.actions] == ["start"] and sess.teleop.state == "active"
    hat.run(3.5, pitch=30.0)  # head forward: drive forward
    assert moved(sess, 2.6, 3.5) > 0.0
    hat.run(4.0)
    hat.stall(6.0)  # the link stalls: stale, the robot stops
    assert sess.teleop.state == "stale" and moved(sess, 4.3, 6.0) == 0.0
    hat.run(7.0)  # back: Teleop re-arms by itself (T8) on the neutral head; still started
    assert sess.teleop.state == "active" and sess.teleop.started
    assert "pause" in switch_prompt(op, 7.0)
    hat.run(9.0, yaw=wide(7.0))  # so a wide shake pauses it
    assert [a[1] for a in sess.actions] == ["start", "stop"] and sess.teleop.state == "stopped"
    hat.stall(10.0)  # the link flaps: back at 10 s, the user shakes widely at once…
    hat.run(10.4, yaw=quick_wide(10.0))
    assert [a[1] for a in sess.actions] == ["start", "stop", "start"] and sess.teleop.state == "calibrating"
    hat.stall(11.5)  # …and it stalls again before the calibration window filled
    hat.run(12.5)
    assert sess.teleop.calibration_failures == 1 and sess.teleop.state == "stopped"
    assert "to start" in switch_prompt(op, 12.5)  # what the next wide shake will really do
    hat.run(15.0, yaw=wide(13.0))  # ONE wide shake
    assert [a[1] for a in sess.actions] == ["start", "stop", "start", "start"]
    assert sess.teleop.state == "active"
    hat.run(16.0, pitch=30.0)
    assert moved(sess, 15.1, 16.0) > 0.0  # moving again
    hat.run(17.0)
    assert sess.gate.interventions == 0
    assert moved(sess, 9.0, 15.0) == 0.0  # nothing moved while stopped, calibrating or switching


class Both:
    """A user with two inputs at once: head gestures and a sip/puff switch on the hat.

    (Test-only: the session takes one operator; this one hands each input what the
    session gives and merges their decisions in time order.)
    """

    def __init__(self, *ops) -> None:
        self.ops = ops

    def attach(self, robot: RobotView) -> None:
        for op in self.ops:
            op.attach(robot)

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        for op in self.ops:
            op.on_shake(t_s, swing_deg)

    def on_frame(self, t_s: float, frame: Frame) -> None:
        for op in self.ops:
            op.on_frame(t_s, frame)

    def actions_due(self, t_s: float) -> list[Action]:
        return sorted((a for op in self.ops for a in op.actions_due(t_s)), key=lambda a: a[0])


def test_a_stop_from_another_input_then_one_wide_shake_starts_and_the_modes_follow_the_robot():
    """Started by a wide shake; the sip/puff switch stops the robot (a single); a small
    shake then only closes the switch (never starts, no mode step) and ONE wide shake
    starts.  Modes: a small shake steps to arm, a double click on from there to wrist."""
    gesture = GestureOperator("drive")
    clicker = ClickerOperator("drive")
    sess = Session(operator=Both(gesture, clicker), profile="paper")
    hat = Hat(sess)
    hat.run(2.5, yaw=wide(1.0))
    hat.run(3.5, pitch=30.0)
    assert moved(sess, 2.6, 3.5) > 0.0
    hat.run(6.0, button=lambda t: 4.0 <= t < 4.1)  # a single sip: stop (known when its window ends)
    assert [a[1] for a in sess.actions] == ["start", "switch", "stop"] and sess.teleop.state == "stopped"
    assert "to start" in switch_prompt(gesture, 6.0)
    hat.run(9.0, yaw=small(6.5))  # a small shake while stopped: closes the switch, nothing else
    assert gesture.shakes[-1][2] == "small"
    assert [a[1] for a in sess.actions][3:] == ["cancel"]
    assert sess.teleop.state == "stopped" and sess.teleop.mode == "drive" and not sess.mode_switches
    assert "to start" in switch_prompt(gesture, 9.0)
    hat.run(11.5, yaw=wide(10.0))  # ONE wide shake
    assert [a[1] for a in sess.actions][4:] == ["start"] and sess.teleop.state == "active"
    hat.run(12.5, pitch=30.0)
    assert moved(sess, 11.6, 12.5) > 0.0  # moving again
    hat.run(15.0, yaw=small(13.5))  # a small shake while started: the next mode
    assert sess.teleop.mode == "arm"
    assert "2 next mode (wrist)" in switch_prompt(clicker, 15.0)  # the clicker counts from arm
    hat.run(17.5, button=lambda t: 15.5 <= t < 15.6 or 15.8 <= t < 15.9)  # a double sip
    assert [m[1:] for m in sess.mode_switches] == [("drive", "arm"), ("arm", "wrist")]
    assert sess.teleop.mode == "wrist" and sess.teleop.state == "active"
    assert "next mode (gripper)" in switch_prompt(gesture, 17.5)
    assert sess.gate.interventions == 0
    assert moved(sess, 4.0, 11.0) == 0.0  # nothing moved from the press until the wide shake's start


def test_teleop_started_follows_every_state():
    """Teleop.started: what a start-or-pause choice reads, through each state and switch."""
    tele = Teleop("paper")
    seen = []

    def note():
        seen.append((tele.state, tele.started))

    note()  # idle
    tele.begin_switch(0.0)
    note()  # switching from idle
    tele.cancel_switch()
    for k in range(3):
        tele.update(Sample(k * DT, 0.0, 0.0, 0.0), now_s=k * DT)
    tele.start(now_s=0.1)
    note()  # calibrating: the window is not full yet
    for k in range(3, 14):
        tele.update(Sample(k * DT, 0.0, 0.0, 0.0), now_s=k * DT)
    note()  # active
    tele.tick(1.0)
    note()  # stale: still started (it resumes by itself)
    tele.update(Sample(1.0, 0.0, 0.0, 0.0, valid=False), now_s=1.0)
    note()  # fault: still started
    tele.begin_switch(1.0)
    note()  # switching from a started robot
    tele.set_mode("arm")
    tele.stop()
    note()  # stopped
    tele.begin_switch(1.1)
    note()  # switching from stopped
    assert seen == [
        ("idle", False), ("switching", False), ("calibrating", True), ("active", True), ("stale", True),
        ("fault", True), ("switching", True), ("stopped", False), ("switching", False),
    ]


def test_a_session_attaches_the_robot_to_the_operator():
    op = GestureOperator("arm")
    sess = Session(operator=op, initial_mode="arm")
    sess.teleop.set_mode("gripper")  # the robot's mode is what the operator reads
    assert op.mode == "gripper" and not op.started
    assert "to start" in switch_prompt(op, 0.0)


def test_the_assumed_start_waits_for_a_frame_the_sessions_own_profile_takes():
    """CyclingOperator(after_first_frame=True) counts its start from the first frame Teleop
    would take under the session's profile: here a strict quat_norm_tol (0.01) rejects the
    first 2 s of frames (norm 1.03, inside the default 0.05), so the start is at 3 s, and
    the calibration fills and the robot drives."""
    from dataclasses import replace

    from hatlink.profiles import load_profile
    from hatlink.switching import CyclingOperator

    strict = replace(load_profile("paper"), quat_norm_tol=0.01)
    sess = Session(operator=CyclingOperator(1.0, after_first_frame=True), profile=strict)
    for k in range(160):
        t = k * DT
        scale = 1.03 if t < 2.0 else 1.0
        w, x, y, z = (int(round(float(c) * 16384 * scale)) for c in euler_to_quat(0.0, 30.0 if t > 5.0 else 0.0, 0.0))
        sess.frame(t, Frame(k, int(round(t * 1000)), w, x, y, z, 0xFF, 0))
    assert sess.start_t is not None and abs(sess.start_t - 3.0) < 1e-6
    assert sess.teleop.calibration_failures == 0
    assert moved(sess, 5.5, 8.0) > 0.0
