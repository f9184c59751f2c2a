"""The ROS 2 options of ``hatlink teleop`` (``--robot ros2``, ``--ros-topics``, ``--ros-*``).

:func:`add_ros2_options` adds them to a parser; :func:`ros2_from_args` builds
the shared node, the ``ros2`` robot and the hat topics from them.  Nothing
imports rclpy unless they are used.  docs/ros2.md describes them.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError

if TYPE_CHECKING:
    from ..robots import Robot
    from ..ros2.hat_topics import HatTopics
    from ..ros2.node import RosNode
    from ..session import Session

__all__ = ["RosSetup", "add_ros2_options", "ros2_from_args"]

_RANGES = ("localhost", "subnet", "off", "system_default")

#: the ``--ros-*`` options' defaults (dest → value): the parser's, and what "given" is measured against
_DEFAULTS: dict[str, Any] = {
    "ros_domain_id": None, "ros_range": "localhost", "ros_peer": [],
    "ros_cmd_vel": "/stretch/cmd_vel", "ros_joint_topic": "/hatlink/joint_velocities",
    "ros_navigation_service": "/switch_to_navigation_mode", "ros_stop_service": "/stop_the_robot",
    "ros_service_timeout": 5.0,
}


def add_ros2_options(p: argparse.ArgumentParser) -> None:
    """Add the ``--ros-*`` options (a group of their own) to ``p``."""
    g = p.add_argument_group("ROS 2 (--robot ros2, --ros-topics; docs/ros2.md; needs the ros2 extra)")
    g.add_argument("--ros-topics", action="store_true",
                   help="publish the hat topics (/hatlink/imu, /hatlink/mode, /hatlink/state, /diagnostics) "
                   "whichever robot drives; always on with --robot ros2")
    g.add_argument("--ros-domain-id", type=int, default=_DEFAULTS["ros_domain_id"], metavar="N",
                   help="ROS 2 domain id, the same as stretch_driver's (default: $ROS_DOMAIN_ID, else 0)")
    g.add_argument("--ros-range", choices=_RANGES, default=_DEFAULTS["ros_range"],
                   help="discovery range: localhost (default: only this computer can see or command "
                   "through hatlink), subnet (the local network: run on one computer, the robot on another), "
                   "off, system_default")
    g.add_argument("--ros-peer", action="append", default=list(_DEFAULTS["ros_peer"]), metavar="HOST",
                   help="a computer to reach beyond the range (ROS_STATIC_PEERS); repeat for more")
    g.add_argument("--ros-cmd-vel", default=_DEFAULTS["ros_cmd_vel"], metavar="TOPIC",
                   help="base velocity topic, geometry_msgs/Twist (default: %(default)s)")
    g.add_argument("--ros-joint-topic", default=_DEFAULTS["ros_joint_topic"], metavar="TOPIC",
                   help="lift/arm/wrist/gripper velocities, sensor_msgs/JointState (default: %(default)s)")
    g.add_argument("--ros-navigation-service", default=_DEFAULTS["ros_navigation_service"], metavar="NAME",
                   help="std_srvs/Trigger called at start ('' to skip; default: %(default)s)")
    g.add_argument("--ros-stop-service", default=_DEFAULTS["ros_stop_service"], metavar="NAME",
                   help="std_srvs/Trigger called at the end ('' to skip; default: %(default)s)")
    g.add_argument("--ros-service-timeout", type=float, default=_DEFAULTS["ros_service_timeout"], metavar="S",
                   help="how long to wait for the navigation-mode service (default: %(default)s s)")


class RosSetup:
    """The node shared by the ``ros2`` robot and the hat topics, for one teleop run."""

    def __init__(self, ros: "RosNode", robot: "Robot | None") -> None:
        self.ros = ros
        self.robot = robot  #: the Ros2Robot for --robot ros2, else None
        self.topics: "HatTopics | None" = None

    def attach(self, session: "Session") -> None:
        """Publish the hat topics of ``session`` from now on (opens the node)."""
        from ..ros2.hat_topics import HatTopics

        self.topics = HatTopics(self.ros).open().attach(session)

    def close(self) -> None:
        """Stop publishing the hat topics (the robot is closed by its session)."""
        if self.topics is not None:
            self.topics.close()
            self.topics = None


def _given(args: argparse.Namespace) -> list[str]:
    return ["--" + k.replace("_", "-") for k, v in _DEFAULTS.items() if getattr(args, k, v) != v]


def ros2_from_args(args: argparse.Namespace) -> RosSetup | None:
    """The ROS 2 set-up asked for by ``args`` (None when neither ``--robot ros2`` nor ``--ros-topics``)."""
    want_robot = getattr(args, "robot", None) == "ros2"
    if not (want_robot or getattr(args, "ros_topics", False)):
        given = _given(args)
        if given:
            raise ConfigError(f"{', '.join(given)} need --robot ros2 or --ros-topics")
        return None
    from ..ros2 import require_rclpy

    require_rclpy()
    from ..ros2.node import RosNode, RosOptions

    if not args.ros_service_timeout > 0:
        raise ConfigError(f"--ros-service-timeout {args.ros_service_timeout:g}: give a positive number of seconds")
    ros = RosNode(RosOptions(domain_id=args.ros_domain_id, discovery_range=args.ros_range,
                             static_peers=tuple(args.ros_peer)))
    robot: Any = None
    if want_robot:
        from ..robots.ros2 import Ros2Robot

        robot = Ros2Robot(ros, cmd_vel=args.ros_cmd_vel, joint_topic=args.ros_joint_topic,
                          navigation_service=args.ros_navigation_service, stop_service=args.ros_stop_service,
                          service_timeout_s=args.ros_service_timeout)
    return RosSetup(ros, robot)
