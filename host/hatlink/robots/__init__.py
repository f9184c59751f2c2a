"""Robots that take hatlink's velocity commands, only through the safety gate.

:class:`Robot` is the interface: ``command(gated)`` sets the joint
velocities from ``gated.t`` on, ``stop(now_s)`` sets them all to zero,
``close()`` releases the robot.  ``command`` takes only a
:class:`hatlink.safety.GatedCommand` (made by
:meth:`hatlink.safety.SafetyGate.check`) and raises ``TypeError`` for
anything else, so nothing reaches a motor without passing the gate
(docs/safety.md).  Velocities use the keys and units of
``hatlink.Command.velocities`` (:data:`hatlink.profiles.ACTUATORS`).

An implementation writes :meth:`Robot._apply`; see docs/architecture.md for
how to add one.  Here: :class:`hatlink.robots.sim.SimStretch` (kinematic, no
hardware), :class:`hatlink.robots.printer.PrintRobot` (a line per
command, for dry runs) and :class:`hatlink.robots.stretch.StretchRobot`
(a real Stretch through stretch_body; docs/robots.md) and
:class:`hatlink.robots.ros2.Ros2Robot` (stretch_driver on ROS 2; docs/ros2.md).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import MappingProxyType
from typing import Any, Mapping

from ..profiles import ACTUATORS, STRETCH_LIMITS
from ..safety import GatedCommand

_STOP: Mapping[str, float] = MappingProxyType({a: 0.0 for a in ACTUATORS})


class Robot(ABC):
    """Something that moves when given gated velocities."""

    def command(self, gated: GatedCommand) -> None:
        """Apply a command that passed the safety gate, from ``gated.t`` (s) on."""
        if not isinstance(gated, GatedCommand):
            raise TypeError(
                f"{type(self).__name__}.command() takes a GatedCommand from hatlink.safety.SafetyGate.check(), "
                f"not {type(gated).__name__}: every robot command must pass the safety gate"
            )
        self._apply(gated.velocities, gated.t, gated.blocked)

    def stop(self, now_s: float) -> None:
        """Stop every joint at ``now_s`` (always allowed: zero needs no gate)."""
        self._apply(_STOP, now_s, "stop")

    @abstractmethod
    def _apply(self, velocities: Mapping[str, float], now_s: float, why_zero: str | None) -> None:
        """Set ``velocities`` (keys from ACTUATORS; missing keys mean 0) from ``now_s`` on.

        ``why_zero``: None for a command that passed the gate, else why it is all
        zeros (a gate reason, or ``"stop"``).  Only :meth:`command` and
        :meth:`stop` call this.
        """

    def open(self) -> None:
        """Make the robot ready (connect, start-up checks); :class:`~hatlink.RobotError` if it cannot move.

        A session calls this before the first command and :meth:`close` after
        the last.  The default does nothing.
        """

    @property
    def speed_limits(self) -> Mapping[str, float]:
        """Largest speed per actuator this robot takes (units of ``ACTUATORS``)."""
        return STRETCH_LIMITS

    def close(self) -> None:
        """Release the robot (stops it first where that matters)."""

    def __enter__(self) -> "Robot":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


ROBOTS = ("stretch", "sim", "print", "ros2")


def open_robot(name: str = "sim", **options: Any) -> Robot:
    """A robot by name (not yet opened): ``"stretch"`` drives a Hello Robot Stretch
    through stretch_body, ``"sim"`` is the kinematic Stretch, ``"print"`` prints each command,
    ``"ros2"`` publishes to stretch_driver on ROS 2 (``options``: keywords of
    :class:`~hatlink.robots.ros2.Ros2Robot`; needs the ``ros2`` extra)."""
    if name == "ros2":
        from .ros2 import Ros2Robot

        return Ros2Robot(**options)
    if options:
        from ..errors import ConfigError

        raise ConfigError(f"robot {name!r} takes no options (got {', '.join(sorted(options))})")
    if name == "stretch":
        from .stretch import StretchRobot

        return StretchRobot()
    if name == "sim":
        from .sim import SimStretch

        return SimStretch()
    if name == "print":
        from .printer import PrintRobot

        return PrintRobot()
    from ..errors import ConfigError

    raise ConfigError(f"unknown robot {name!r}; available: {', '.join(ROBOTS)}")


__all__ = ["ROBOTS", "Robot", "open_robot"]
