"""hatlink on ROS 2: the ``ros2`` robot's messages, the node set-up and the hat topics.

Nothing here imports ROS at ``import hatlink.ros2``: the submodules
:mod:`~hatlink.ros2.messages`, :mod:`~hatlink.ros2.node` and
:mod:`~hatlink.ros2.hat_topics` need the ``ros2`` extra
(``pip install -e '.[ros2]'``); :func:`require_rclpy` says so clearly.
docs/ros2.md describes the topics, QoS and network settings.
"""

from __future__ import annotations

from ..errors import RobotError

__all__ = ["Ros2Unavailable", "require_rclpy"]

INSTALL_HINT = "pip install -e '.[ros2]' (or pip install 'hatlink[ros2]')"


class Ros2Unavailable(RobotError):
    """ROS 2's Python client library (rclpy) or its messages cannot be imported."""


def require_rclpy() -> None:
    """Import rclpy and hatlink's messages, or raise :class:`Ros2Unavailable` saying what to install."""
    try:
        import rclpy  # noqa: F401

        from . import messages  # noqa: F401
    except ImportError as e:
        raise Ros2Unavailable(f"ROS 2 is not installed ({e}): {INSTALL_HINT}") from e
