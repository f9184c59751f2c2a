"""The hat's topics on ROS 2, whichever robot drives: a :class:`~hatlink.session.SessionObserver`.

:class:`HatTopics` watches a session and publishes (docs/ros2.md, "Topics"):

- ``/hatlink/imu`` (``sensor_msgs/Imu``): every orientation frame, stamped
  with host (Unix) time when it is published, frame ``hatlink_imu``;
- ``/hatlink/mode`` and ``/hatlink/state`` (``std_msgs/String``): Teleop's
  mode and state, at the first tick and whenever they change; latched
  (transient local) so a late ``ros2 topic echo`` sees the current value;
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): link, battery,
  BNO055 calibration and the gate, every second of session time and at
  once on a gate intervention.

It only reads the session: nothing it does reaches the robot.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

from ..session import SessionObserver

if TYPE_CHECKING:
    from ..protocol import Frame
    from ..safety import GatedCommand
    from ..session import Session
    from ..teleop import Command
    from .node import RosNode

log = logging.getLogger(__name__)

__all__ = ["HatTopics", "DIAGNOSTICS_PERIOD_S"]

#: seconds of session time between two diagnostics messages
DIAGNOSTICS_PERIOD_S = 1.0


def _qos(depth: int, latched: bool) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class HatTopics(SessionObserver):
    """Publishes a session's orientation, mode, state and health (see the module docstring).

    ``ros``: the (shared) node; :meth:`open` opens it.  ``frame_id``: the Imu
    messages' frame.  ``depth``: the keep-last depth of the Imu and
    diagnostics topics (10: a viewer that falls behind gets the newest);
    ``state_depth``: that of mode and state (1: a late subscriber gets the
    current value only; a recorder that must see every change of a session
    replayed at full speed wants more).
    Reliable QoS throughout: best-effort subscribers (rviz's sensor default)
    match a reliable publisher, the reverse would not.
    """

    def __init__(self, ros: "RosNode", *, frame_id: str | None = None, depth: int = 10, state_depth: int = 1,
                 diagnostics_period_s: float = DIAGNOSTICS_PERIOD_S) -> None:
        from . import messages

        self.ros = ros
        self.frame_id = frame_id or messages.HAT_FRAME_ID
        self.depth = depth
        self.state_depth = state_depth
        self.diagnostics_period_s = diagnostics_period_s
        self.session: "Session | None" = None
        self._pubs: dict[str, Any] = {}
        self._mode: str | None = None
        self._state: str | None = None
        self._next_diag: float | None = None
        self._frame_t: float | None = None
        #: messages published per topic name
        self.counts: dict[str, int] = {}

    def attach(self, session: "Session") -> "HatTopics":
        """Watch ``session`` (registers with :meth:`Session.add_observer`); returns self."""
        self.session = session
        session.add_observer(self)
        return self

    def open(self) -> "HatTopics":
        """Open the node and create the publishers; returns self."""
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Imu
        from std_msgs.msg import String

        from . import messages as m

        self.ros.open()
        node = self.ros.node
        self._pubs = {
            m.IMU: node.create_publisher(Imu, m.IMU, _qos(self.depth, False)),
            m.MODE: node.create_publisher(String, m.MODE, _qos(self.state_depth, True)),
            m.STATE: node.create_publisher(String, m.STATE, _qos(self.state_depth, True)),
            m.DIAGNOSTICS: node.create_publisher(DiagnosticArray, m.DIAGNOSTICS, _qos(self.depth, False)),
        }
        return self

    def close(self) -> None:
        """Publish a last diagnostics message, destroy the publishers and release the node."""
        if not self._pubs:
            return
        try:
            if self.session is not None:
                last = self.session.last_command
                self._diagnostics(None, last.blocked if last is not None else None)
        finally:
            pubs, self._pubs = self._pubs, {}
            if self.ros.is_open:
                for p in pubs.values():
                    self.ros.node.destroy_publisher(p)
            self.ros.close()

    def __enter__(self) -> "HatTopics":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _publish(self, topic: str, msg: Any) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            return  # not open (or closed): a session may outlive its topics
        pub.publish(msg)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # -- SessionObserver -----------------------------------------------------------
    def on_frame(self, t_s: float, frame: "Frame") -> None:
        from .messages import IMU, imu_msg

        self._frame_t = t_s
        if self._pubs:
            self._publish(IMU, imu_msg(frame, time.time(), self.frame_id))

    def on_tick(self, t_s: float, gated: "GatedCommand", command: "Command") -> None:
        from .messages import MODE, STATE, mode_msg, state_msg

        if command.mode != self._mode:
            self._mode = command.mode
            self._publish(MODE, mode_msg(command.mode))
        if command.state != self._state:
            self._state = command.state
            self._publish(STATE, state_msg(command.state))
        if self._next_diag is None or t_s >= self._next_diag:
            self._next_diag = t_s + self.diagnostics_period_s
            self._diagnostics(t_s, gated.blocked)

    def on_event(self, t_s: float, name: str, info: dict[str, Any]) -> None:
        if name == "gate":  # emitted before the session keeps the command: its reason is the event's
            self._diagnostics(t_s, info.get("reason"))

    def _diagnostics(self, t_s: float | None, blocked: str | None) -> None:
        """Health now (session time ``t_s``, None: the session's own); ``blocked``: why the
        latest command was held at zero (None: it passed)."""
        from .messages import DIAGNOSTICS, diagnostics_msg

        s = self.session
        if s is None or not self._pubs:
            return
        hat, f = s.hat, s.last_frame
        status = hat.status if hat is not None else (s.status[-1][1] if s.status else None)
        now = t_s if t_s is not None else s.time_s
        msg = diagnostics_msg(
            time.time(),
            link_state=hat.state if hat is not None else None,
            frames_lost=(hat.decoder.stats.lost if hat is not None else s.decoder.stats.lost),
            frame_age_s=(now - self._frame_t) if self._frame_t is not None else None,
            battery_mv=status.battery_mv if status is not None else None,
            low_battery=bool(f is not None and f.low_battery),
            calib=(f.calib_sys, f.calib_gyro, f.calib_accel, f.calib_mag) if f is not None else None,
            sensor_fault=bool(f is not None and f.sensor_fault),
            interventions=s.gate.interventions,
            by_reason=dict(s.gate.by_reason),
            blocked=blocked,
        )
        self._publish(DIAGNOSTICS, msg)
