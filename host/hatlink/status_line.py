"""The one-line live status of a running session (``hatlink teleop``).

::

    12.3 s  link connected  drive active  calib 3/3/3/3  base_translate +0.150 m/s  gate 0  battery 3910 mV

Fields: session time; the link's state; mode and Teleop's state; the BNO055
calibration levels of the newest frame (system/gyro/accel/mag, 0–3); the
moving joints with their speeds (or ``still``); the safety gate's
interventions (and, when the gate holds the robot, why); the battery.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .session import Session

__all__ = ["status_line"]


def status_line(session: "Session") -> str:
    """The status of ``session`` now, as one line (no newline).

    Read from the same :class:`hatlink.live.LiveState` the live views draw,
    so the line cannot disagree with them or with what the robot was told.
    """
    from .live.state import LiveState

    s = LiveState.from_session(session)
    link = s.link
    parts = [f"{max(s.t_s, 0.0):6.1f} s", f"link {link.state or 'none'}", f"{s.mode} {s.state}"]
    if link.calib is not None:
        parts.append("calib " + "/".join(map(str, link.calib)))
    moving = [a for a in s.actuators if a.velocity != 0.0]
    parts.append("  ".join(f"{a.name} {a.velocity:+.3f} {a.unit}" for a in moving) if moving else "still")
    gate = f"gate {s.gate.interventions}"
    if s.gate.holding is not None and s.state == "active":
        gate += f" (holding: {s.gate.holding})"
    parts.append(gate)
    if session.hat is not None and link.battery_mv is not None:
        parts.append(f"battery {link.battery_mv} mV" if link.battery_mv else "battery not measured")
    return "  ".join(parts)
