"""Session observers: they see every frame, tick and event in the session's own order,
and one that raises ends the run with the robot stopped."""

from __future__ import annotations

import numpy as np
import pytest

from hatlink.demo import ScriptedOperator
from hatlink.orientation import euler_to_quat
from hatlink.protocol import Frame
from hatlink.robots.sim import SimStretch
from hatlink.session import Session, SessionObserver


class Log(SessionObserver):
    def __init__(self, session: Session) -> None:
        self.session = session
        self.seen: list[tuple] = []

    def on_frame(self, t_s, frame):
        # called after Teleop and the gate have handled the frame
        assert self.session.last_frame is frame
        self.seen.append(("frame", t_s, frame.seq))

    def on_tick(self, t_s, gated, command):
        assert self.session.last_command is gated
        self.seen.append(("tick", t_s, dict(gated.velocities), command.state))

    def on_event(self, t_s, name, info):
        self.seen.append(("event", t_s, name, info.get("action")))


def frame(i: int, pitch: float) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, 0.0) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), 0xFF, 0)


def test_an_observer_sees_frames_ticks_and_events_in_order():
    s = Session(operator=ScriptedOperator(1.0, []))
    log = Log(s)
    s.add_observer(log)
    for i in range(120):
        t = i * 0.05
        s.frame(t, frame(i, 30.0 if t > 3.0 else 0.0))
    s.finish()
    frames = [e for e in log.seen if e[0] == "frame"]
    ticks = [e for e in log.seen if e[0] == "tick"]
    events = [e for e in log.seen if e[0] == "event"]
    assert [e[2] for e in frames] == list(range(120))
    assert len(ticks) == len(s.record().tick_t)
    assert [e[3] for e in events] == ["start"]
    # the session's time order holds across kinds
    times = [e[1] for e in log.seen]
    assert times == sorted(times)
    # a tick with motion came after the tilt, and the final ticks are still
    moving = [e for e in ticks if e[2]["base_translate"] > 0.0]
    assert moving and moving[0][1] > 3.0
    assert ticks[-1][2]["base_translate"] == 0.0


def test_an_observer_that_raises_ends_the_run_with_the_robot_stopped():
    robot = SimStretch()
    stops: list[float] = []
    real_stop = robot.stop

    def stop(now_s: float) -> None:
        stops.append(now_s)
        real_stop(now_s)

    robot.stop = stop  # type: ignore[method-assign]

    class Boom(SessionObserver):
        n = 0

        def on_frame(self, t_s, frame):
            self.n += 1
            if self.n == 30:
                raise RuntimeError("publisher failed")

    s = Session("sim:still?speed=max&duration=4", robot=robot)
    s.add_observer(Boom())
    with pytest.raises(RuntimeError, match="publisher failed"):
        s.run()
    assert stops, "the robot was not stopped"


def test_session_time_starts_when_the_robot_is_ready():
    """A robot that takes seconds to open (stretch_body's start-up, a ROS 2 service) does
    not use up session time: the first frame arrives near time 0, not after the opening,
    so a script's or a user's start is not spent before there is anything to calibrate on."""
    import time

    offset = [0.0]

    def clock() -> float:
        return time.monotonic() + offset[0]

    class SlowRobot(SimStretch):
        def open(self) -> None:
            offset[0] += 3.0  # three seconds pass on the session's clock while it opens

    s = Session("sim:still?speed=1", robot=SlowRobot(), operator=ScriptedOperator(1.0, []))
    s.run(duration_s=2.0, clock=clock)
    rec = s.record()
    assert len(rec.frame_t) > 10
    assert rec.frame_t[0] < 1.0, rec.frame_t[0]
