"""The head gesture alone as the switch input: the original HAT's cycle mode.

For users who cannot use speech and have no switch: a yaw head shake opens
switching (Teleop does that, and the robot stops), and its size decides:

* a **small** shake (largest swing under :data:`LARGE_SWING_DEG`) steps to
  the next mode (drive → arm → wrist → gripper → drive) and moves again;
* a **large** shake starts (calibrating on the pose around it) when the
  robot is idle or stopped, and pauses (stops) when it is moving.

The original rule told a small shake (a 6–20° span of yaw) from a large one
(over 20°) the same way.  The detector ignores shakes for 3 s after one it
reported (its refractory period), so stepping through the modes takes a
shake every 3 s.
"""

from __future__ import annotations

from ..errors import ConfigError
from ..profiles import MODES, next_mode
from .operators import _Queue

__all__ = ["GestureOperator", "LARGE_SWING_DEG"]

#: A shake whose largest yaw swing reaches this (degrees) is "large".
LARGE_SWING_DEG = 20.0


class GestureOperator(_Queue):
    """Small shake: the next mode; large shake: start or pause (see the module docstring).

    ``initial_mode``: the mode the session starts in; ``large_swing_deg``: the
    boundary between a small and a large shake (degrees of yaw, 10–60).
    """

    def __init__(self, initial_mode: str = "drive", *, large_swing_deg: float = LARGE_SWING_DEG) -> None:
        super().__init__()
        if initial_mode not in MODES:
            raise ConfigError(f"mode {initial_mode!r} is not one of {', '.join(MODES)}")
        if not (10.0 <= large_swing_deg <= 60.0):
            raise ConfigError(f"large_swing_deg {large_swing_deg!r}: give 10 to 60 degrees (the original used 20)")
        self.mode = initial_mode
        self.large_swing_deg = large_swing_deg
        self.running = False  #: this operator said start last (not stop)
        self.shakes: list[tuple[float, float, str]] = []  #: (t, swing, "small" | "large")

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        large = swing_deg >= self.large_swing_deg
        self.shakes.append((t_s, swing_deg, "large" if large else "small"))
        if large:
            self.running = not self.running
            self.push(t_s, "start" if self.running else "stop")
        elif self.running:
            self.mode = next_mode(self.mode)
            self.push(t_s, "mode", self.mode)
        else:
            # Not started: a small shake cannot start the robot; close the switch.
            self.push(t_s, "cancel")

    def prompt(self, t_s: float) -> str | None:
        """What a small and a large head shake would do now."""
        if not self.running:
            return f"shake your head widely (over {self.large_swing_deg:g}°) to start"
        nxt = next_mode(self.mode)
        return f"small head shake: next mode ({nxt}); wide shake (over {self.large_swing_deg:g}°): pause"
