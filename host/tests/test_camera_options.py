"""--camera ros2: joins the ROS 2 graph that the command's --ros-* options name.

A camera on another domain or range than the robot would show nothing (or
another robot's camera).  The text's own ``?domain_id=``/``?range=`` win;
without them the camera takes ``--ros-domain-id``, ``--ros-range`` and
``--ros-peer``.  The last test starts the real web view and the camera's
real rclpy node and reads the domain the node joined.
"""

from __future__ import annotations

import pytest

from hatlink.cli import build_parser
from hatlink.commands.webopts import start_web
from hatlink.errors import ConfigError
from hatlink.live.camera import Ros2Camera, open_camera
from ros2_stand_in import domain_id


def test_the_camera_takes_the_commands_domain_range_and_peers_unless_its_text_says() -> None:
    cam = open_camera("ros2:/cam/compressed", domain_id=9, discovery_range="subnet", static_peers=("robot.local",))
    assert isinstance(cam, Ros2Camera)
    assert (cam.domain_id, cam.discovery_range, cam.static_peers) == (9, "subnet", ("robot.local",))
    own = open_camera("ros2:/cam/compressed?domain_id=3&range=localhost", domain_id=9, discovery_range="subnet")
    assert (own.domain_id, own.discovery_range) == (3, "localhost")  # type: ignore[attr-defined]
    plain = open_camera("ros2:/cam/compressed")
    assert (plain.domain_id, plain.discovery_range, plain.static_peers) == (None, "localhost", ())  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="domain_id"):
        open_camera("ros2:/cam?domain_id=x", domain_id=9)


def test_teleop_web_camera_joins_the_domain_of_ros_domain_id() -> None:
    domain = domain_id(2)  # this run's, away from the other modules' and from 0 (ros2_stand_in.py)
    args = build_parser().parse_args(["teleop", "sim:calm", "--web", "0", "--camera", "ros2:/hatlink_test/cam",
                                      "--ros-domain-id", str(domain)])
    web = start_web(args)
    assert web is not None
    try:
        cam = web.camera
        assert isinstance(cam, Ros2Camera) and cam.domain_id == domain
        assert cam._ros is not None and cam._ros.domain_id == domain  # the node really joined it
    finally:
        web.close()
