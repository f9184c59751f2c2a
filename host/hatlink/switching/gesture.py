"""The head gesture alone as the switch input: the original HAT's cycle mode.

For users who cannot use speech and have no switch: a yaw head shake opens
switching (Teleop does that, and the robot stops), and its size decides:

* a **small** shake (largest swing under :data:`LARGE_SWING_DEG`) steps to
  the next mode (drive → arm → wrist → gripper → drive) and moves again;
* a **large** shake starts (calibrating on the pose around it) when the
  robot is idle or stopped, and pauses (stops) when it is started (moving,
  or calibrating to move).

Which of those the robot is comes from Teleop at the moment of the shake
(:attr:`~hatlink.switching.operators.RobotView.started`, attached by the
session), not from the operator's own last decision: Teleop also stops by
itself (a start whose calibration failed, say after the link stalled), and
another input may have stopped it or changed the mode.  So one large shake
always does what the prompt says.

The original rule told a small shake (a 6–20° span of yaw) from a large one
(over 20°) the same way.  The detector ignores shakes for 3 s after one it
reported (its refractory period), so stepping through the modes takes a
shake every 3 s.
"""

from __future__ import annotations

from ..errors import ConfigError
from ..profiles import next_mode
from .operators import _FollowsRobot

__all__ = ["GestureOperator", "LARGE_SWING_DEG"]

#: A shake whose largest yaw swing reaches this (degrees) is "large".
LARGE_SWING_DEG = 20.0


class GestureOperator(_FollowsRobot):
    """Small shake: the next mode; large shake: start or pause (see the module docstring).

    ``initial_mode``: the mode the session starts in; ``large_swing_deg``: the
    boundary between a small and a large shake (degrees of yaw, 10–60).
    :attr:`started` and :attr:`mode` are the robot's once a session has
    attached it.
    """

    def __init__(self, initial_mode: str = "drive", *, large_swing_deg: float = LARGE_SWING_DEG) -> None:
        super().__init__(initial_mode)
        if not (10.0 <= large_swing_deg <= 60.0):
            raise ConfigError(f"large_swing_deg {large_swing_deg!r}: give 10 to 60 degrees (the original used 20)")
        self.large_swing_deg = large_swing_deg
        self.shakes: list[tuple[float, float, str]] = []  #: (t, swing, "small" | "large")

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        # Teleop is switching now; started is the state the shake opened the switch from.
        large = swing_deg >= self.large_swing_deg
        self.shakes.append((t_s, swing_deg, "large" if large else "small"))
        if large:
            self.push(t_s, "stop" if self.started else "start")
        elif self.started:
            self.push(t_s, "mode", next_mode(self.mode))
        else:
            # Not started: a small shake cannot start the robot; close the switch.
            self.push(t_s, "cancel")

    def prompt(self, t_s: float) -> str | None:
        """What a small and a large head shake would do now."""
        if not self.started:
            return f"shake your head widely (over {self.large_swing_deg:g}°) to start"
        nxt = next_mode(self.mode)
        return f"small head shake: next mode ({nxt}); wide shake (over {self.large_swing_deg:g}°): pause"
