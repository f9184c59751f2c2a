"""A robot on ROS 2: base velocities to stretch_driver, the other joints as a JointState.

:class:`Ros2Robot` publishes every command it is given (the gate's zeros
too, never skipped): a ``geometry_msgs/Twist`` on ``/stretch/cmd_vel``
(stretch_driver's base input) and a ``sensor_msgs/JointState`` (names and
velocities of lift, arm, wrist yaw/pitch and gripper) on
``/hatlink/joint_velocities``, for any robot that wants them.  At
:meth:`~Ros2Robot.open` it asks stretch_driver for navigation mode through
its ``std_srvs/Trigger`` service (a :class:`~hatlink.RobotError` saying what to
do if the service does not answer); at :meth:`~Ros2Robot.close` it publishes a
final zero, waits for it to be acknowledged, and calls the stop service.

QoS (docs/ros2.md, "QoS and rate"): reliable, keep-last depth 1, volatile.
Reliable, because stretch_driver subscribes to ``cmd_vel`` with the default
(reliable) profile and a best-effort publisher would not match it; depth 1,
because only the newest velocity means anything and a queue would deliver
stale ones; volatile, because a subscriber that joins late must never be
handed an old velocity.  The rate is the session's tick (10 Hz by default),
well inside stretch_driver's 0.5 s twist timeout, so if hatlink or the
network stops, the driver stops the base on its own.

stretch_driver's FollowJointTrajectory action needs ``control_msgs``, which
is not on the Python package index; hatlink does not send trajectory goals
(docs/ros2.md says how to bridge the JointState topic instead).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any, Mapping

from ..errors import RobotError
from . import Robot

if TYPE_CHECKING:
    from ..ros2.node import RosNode, RosOptions

log = logging.getLogger(__name__)

__all__ = ["Ros2Robot", "command_qos", "control_msgs_available"]

#: How long :meth:`Ros2Robot.open` waits for stretch_driver's navigation-mode service (s).
SERVICE_TIMEOUT_S = 5.0
#: How long :meth:`Ros2Robot.close` waits for the final zero's acknowledgement and the stop service (s).
CLOSE_TIMEOUT_S = 2.0


def command_qos(depth: int = 1) -> Any:
    """The QoS of the command topics: reliable, keep last ``depth`` (1), volatile (see the module docstring)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def control_msgs_available() -> bool:
    """True when ``control_msgs`` (FollowJointTrajectory) can be imported."""
    try:
        import control_msgs.action  # type: ignore[import-not-found]  # noqa: F401
    except ImportError:
        return False
    return True


class Ros2Robot(Robot):
    """Hatlink's commands as ROS 2 messages (see the module docstring).

    ``ros``: a shared :class:`~hatlink.ros2.node.RosNode` (the hat topics may use
    the same one); else one is made from ``options`` (default: localhost only,
    ``ROS_DOMAIN_ID`` or 0).  ``cmd_vel``/``joint_topic``: topic names.
    ``navigation_service``/``stop_service``: stretch_driver's Trigger services
    (empty string or None: do not call it).  ``service_timeout_s``: how long
    :meth:`open` waits for the navigation-mode service.  ``depth``: the
    keep-last depth of the command topics (1; only a recorder that must see
    every command, such as the tests, wants more).  ``ack_timeout_s``: how
    long :meth:`close` waits for the final zero to be acknowledged (with
    depth 1 that takes milliseconds; a deep queue waits for Fast DDS's
    heartbeat, about 3 s).
    """

    def __init__(
        self,
        ros: "RosNode | None" = None,
        *,
        options: "RosOptions | None" = None,
        cmd_vel: str | None = None,
        joint_topic: str | None = None,
        navigation_service: str | None = "/switch_to_navigation_mode",
        stop_service: str | None = "/stop_the_robot",
        service_timeout_s: float = SERVICE_TIMEOUT_S,
        depth: int = 1,
        ack_timeout_s: float = CLOSE_TIMEOUT_S,
    ) -> None:
        from ..ros2 import require_rclpy

        require_rclpy()  # a clear error now, not at the first command
        from ..ros2 import messages
        from ..ros2.node import RosNode

        self.ros = ros if ros is not None else RosNode(options)
        self.cmd_vel = cmd_vel or messages.CMD_VEL
        self.joint_topic = joint_topic or messages.JOINT_VELOCITIES
        self.navigation_service = navigation_service or None
        self.stop_service = stop_service or None
        self.service_timeout_s = service_timeout_s
        self.depth = depth
        self.ack_timeout_s = ack_timeout_s
        self._twist_pub: Any = None
        self._joint_pub: Any = None
        self._lock = threading.Lock()
        self.published = 0  #: commands published (Twist and JointState pairs)
        self.stop_result: tuple[bool, str] | None = None  #: the stop service's (success, message), after close

    # -- services --------------------------------------------------------------
    def _trigger(self, name: str, timeout_s: float) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service; (success, message); RobotError if it does not answer."""
        from std_srvs.srv import Trigger

        node = self.ros.node
        client: Any = node.create_client(Trigger, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise RobotError(self._absent(name, timeout_s))
            done = threading.Event()
            future = client.call_async(Trigger.Request())
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout_s):
                future.cancel()
                raise RobotError(f"{name} did not answer within {timeout_s:g} s: check that stretch_driver is running and not stuck")
            reply = future.result()
            if reply is None:
                raise RobotError(f"{name} failed ({future.exception()}): check stretch_driver's log")
            return bool(reply.success), str(reply.message)
        finally:
            node.destroy_client(client)

    def _absent(self, name: str, timeout_s: float) -> str:
        o = self.ros.options
        return (
            f"the ROS 2 service {name} did not appear within {timeout_s:g} s on ROS domain {self.ros.domain_id} "
            f"(discovery range {o.discovery_range}): start stretch_driver "
            "(ros2 launch stretch_core stretch_driver.launch.py), give its ROS_DOMAIN_ID with --ros-domain-id, "
            "use --ros-range subnet if it runs on another computer (docs/ros2.md, Network safety), "
            "or name the service with --ros-navigation-service ('' to skip it)"
        )

    # -- Robot -----------------------------------------------------------------
    def open(self) -> None:
        """Start the node, create the publishers and switch stretch_driver to navigation mode."""
        from geometry_msgs.msg import Twist
        from sensor_msgs.msg import JointState

        self.ros.open()
        try:
            node = self.ros.node
            qos = command_qos(self.depth)
            self._twist_pub = node.create_publisher(Twist, self.cmd_vel, qos)
            self._joint_pub = node.create_publisher(JointState, self.joint_topic, qos)
            if control_msgs_available():
                log.info("control_msgs is installed, but hatlink sends no FollowJointTrajectory goals: "
                         "the joints go on %s (docs/ros2.md)", self.joint_topic)
            if self.navigation_service:
                ok, msg = self._trigger(self.navigation_service, self.service_timeout_s)
                if not ok:
                    raise RobotError(f"{self.navigation_service} refused: {msg!r}; fix that on the robot "
                                     "(is it homed? run stretch_robot_home.py) and start again")
                log.info("%s: %s", self.navigation_service, msg)
                self._wait_for_driver()
            if self._joint_pub.get_subscription_count() < 1:
                # stretch_driver itself does not read this topic (its joints take
                # FollowJointTrajectory goals): say so before the user tries arm mode
                log.warning("nothing subscribes to %s yet: in arm, wrist and gripper modes no joint will move "
                            "unless a node of yours listens there (stretch_driver does not; for Stretch's "
                            "joints use --robot stretch on the robot: docs/ros2.md)", self.joint_topic)
        except BaseException:
            self._release()
            raise

    def _wait_for_driver(self) -> None:
        """After navigation mode: wait (up to the service timeout) for stretch_driver's cmd_vel subscription.

        The driver answered, so it runs; if it does not listen on our topic (launched
        without the remapping to /stretch/cmd_vel, say), nothing would move and
        nothing would say why: a warning says it.
        """
        end = time.monotonic() + self.service_timeout_s
        while self._twist_pub.get_subscription_count() < 1:
            if time.monotonic() > end:
                log.warning("nothing subscribes to %s although %s answered: is stretch_driver's cmd_vel remapped "
                            "elsewhere? (--ros-cmd-vel TOPIC)", self.cmd_vel, self.navigation_service)
                return
            time.sleep(0.02)

    def _apply(self, velocities: Mapping[str, float], now_s: float, why_zero: str | None) -> None:
        from ..ros2.messages import joint_state_msg, twist_msg

        with self._lock:
            tw, js = self._twist_pub, self._joint_pub
            if tw is None or js is None:
                if any(v != 0.0 for v in velocities.values()):
                    raise RobotError("Ros2Robot is not open: call open() before commanding it")
                return  # a stop before open or after close: nothing is listening to us
            tw.publish(twist_msg(velocities))
            js.publish(joint_state_msg(velocities, time.time()))
            self.published += 1

    def close(self) -> None:
        """Publish a final zero (waiting for its acknowledgement), call the stop service, release the node."""
        if self._twist_pub is None:
            return
        from rclpy.duration import Duration

        try:
            self.stop(0.0)
            for pub in (self._twist_pub, self._joint_pub):
                if pub.get_subscription_count() and not pub.wait_for_all_acked(Duration(seconds=self.ack_timeout_s)):
                    log.warning("the final zero on %s was not acknowledged within %g s", pub.topic_name, self.ack_timeout_s)
            if self.stop_service:
                try:
                    self.stop_result = self._trigger(self.stop_service, CLOSE_TIMEOUT_S)
                except RobotError as e:
                    log.warning("%s (the zero velocity was published; stretch_driver also stops the base "
                                "0.5 s after the last cmd_vel)", e)
        finally:
            self._release()

    def _release(self) -> None:
        with self._lock:
            pubs = (self._twist_pub, self._joint_pub)
            self._twist_pub = self._joint_pub = None
        if self.ros.is_open:
            for pub in pubs:
                if pub is not None:
                    self.ros.node.destroy_publisher(pub)
        self.ros.close()
