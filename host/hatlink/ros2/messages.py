"""ROS 2 messages for hatlink's data: pure functions, no node or context needed.

Topic names, and builders from hatlink's own values (frames, velocities,
modes, health) to ROS 2 message objects.  The robot (:mod:`hatlink.robots.ros2`),
the hat topics (:mod:`hatlink.ros2.hat_topics`) and the MCAP export all
build their messages here, so a live graph and an exported file carry the
same thing.  Needs the ``ros2`` extra (``pip install -e '.[ros2]'``); import
this module only when that is wanted (``hatlink.ros2`` itself imports nothing
from ROS).

Units and signs follow REP 103 and :data:`hatlink.profiles.ACTUATORS`:
m/s and rad/s, x forward, z up, counter-clockwise (left) positive.  Time
stamps are host (Unix) time in seconds.  docs/ros2.md lists every topic.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header, String

from ..protocol import Frame

__all__ = [
    "CMD_VEL",
    "DIAGNOSTICS",
    "HAT_FRAME_ID",
    "IMU",
    "JOINT_NAMES",
    "JOINT_VELOCITIES",
    "MODE",
    "NAVIGATION_MODE_SERVICE",
    "STATE",
    "STOP_SERVICE",
    "TRAJECTORY_ACTION",
    "diagnostics_msg",
    "imu_msg",
    "joint_state_msg",
    "mode_msg",
    "stamp",
    "state_msg",
    "twist_msg",
]

#: stretch_driver's base velocity input (geometry_msgs/Twist; its launch file
#: remaps the node's ``cmd_vel`` to this).
CMD_VEL = "/stretch/cmd_vel"
#: hatlink's lift/arm/wrist/gripper velocities (sensor_msgs/JointState: names + velocities).
JOINT_VELOCITIES = "/hatlink/joint_velocities"
#: head orientation from the hat (sensor_msgs/Imu).
IMU = "/hatlink/imu"
#: Teleop's mode: drive, arm, wrist or gripper (std_msgs/String).
MODE = "/hatlink/mode"
#: Teleop's state, e.g. active, stopped, switching (std_msgs/String).
STATE = "/hatlink/state"
#: hat and session health (diagnostic_msgs/DiagnosticArray), the ROS standard topic.
DIAGNOSTICS = "/diagnostics"
#: stretch_driver's std_srvs/Trigger services (stretch_core/stretch_driver.py).
NAVIGATION_MODE_SERVICE = "/switch_to_navigation_mode"
STOP_SERVICE = "/stop_the_robot"
#: stretch_driver's control_msgs/FollowJointTrajectory action server.
TRAJECTORY_ACTION = "/stretch_controller/follow_joint_trajectory"

#: frame_id of the Imu messages: the BNO055's own frame in the cap (with the
#: identity mounting, the head frame of docs/orientation.md: x forward, y left, z up).
HAT_FRAME_ID = "hatlink_imu"

#: hatlink actuator → joint name in JointState messages (stretch_driver's names,
#: stretch_core/command_groups.py).  Velocities: m/s for lift and arm, rad/s
#: for the wrist joints and the gripper finger joint.
JOINT_NAMES: Mapping[str, str] = {
    "lift": "joint_lift",
    "arm": "joint_arm",
    "wrist_yaw": "joint_wrist_yaw",
    "wrist_pitch": "joint_wrist_pitch",
    "gripper": "joint_gripper_finger_left",
}

# diagnostic levels (bytes in rclpy)
_OK, _WARN, _ERROR, _STALE = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE


def stamp(t_unix_s: float) -> Time:
    """A ``builtin_interfaces/Time`` for host (Unix) time ``t_unix_s`` (s, >= 0), to the nanosecond."""
    if not (math.isfinite(t_unix_s) and t_unix_s >= 0.0):
        from ..errors import ConfigError

        raise ConfigError(f"time stamp {t_unix_s!r} s: give a host (Unix) time in seconds, 0 or more")
    ns = int(round(t_unix_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(t_unix_s: float, frame_id: str) -> Header:
    return Header(stamp=stamp(t_unix_s), frame_id=frame_id)


def imu_msg(frame: Frame, t_unix_s: float, frame_id: str = HAT_FRAME_ID) -> Imu:
    """A ``sensor_msgs/Imu`` for one hat frame received at host time ``t_unix_s`` (s).

    ``orientation`` is the frame's quaternion as decoded (unit-less; it rotates
    the sensor frame into the BNO055's fusion frame: x, y level, z up).  The
    hat sends no rates or accelerations, so their covariance[0] is -1 (REP 145,
    "not produced"); the orientation covariance is all zeros ("unknown"),
    except that a frame flagged as a sensor fault gets orientation covariance[0]
    = -1 too: its quaternion is not a fusion output and must not be used.
    """
    m = Imu(header=_header(t_unix_s, frame_id))
    w, x, y, z = frame.quat
    o = m.orientation
    o.w, o.x, o.y, o.z = w, x, y, z
    if frame.sensor_fault:
        m.orientation_covariance[0] = -1.0
    m.angular_velocity_covariance[0] = -1.0
    m.linear_acceleration_covariance[0] = -1.0
    return m


def twist_msg(velocities: Mapping[str, float]) -> Twist:
    """A ``geometry_msgs/Twist`` for the base: ``base_translate`` → linear.x (m/s,
    + forward), ``base_rotate`` → angular.z (rad/s, + left / counter-clockwise).

    Missing keys are 0; every other field is 0.  hatlink's signs are REP 103's,
    which stretch_driver takes as they are.
    """
    m = Twist()
    m.linear.x = float(velocities.get("base_translate", 0.0))
    m.angular.z = float(velocities.get("base_rotate", 0.0))
    return m


def joint_state_msg(velocities: Mapping[str, float], t_unix_s: float, frame_id: str = "") -> JointState:
    """A ``sensor_msgs/JointState`` with the velocities of the joints other than the base.

    ``name``: :data:`JOINT_NAMES` in the order lift, arm, wrist_yaw, wrist_pitch,
    gripper; ``velocity``: m/s (lift + up, arm + out) or rad/s (wrist yaw + left,
    wrist pitch + up, gripper + open); missing keys are 0.  ``position`` and
    ``effort`` are empty (this is a command, not a measurement).
    """
    m = JointState(header=_header(t_unix_s, frame_id))
    m.name = list(JOINT_NAMES.values())
    m.velocity = [float(velocities.get(a, 0.0)) for a in JOINT_NAMES]
    return m


def mode_msg(mode: str) -> String:
    """A ``std_msgs/String`` with Teleop's mode (``drive``, ``arm``, ``wrist``, ``gripper``)."""
    return String(data=str(mode))


def state_msg(state: str) -> String:
    """A ``std_msgs/String`` with Teleop's state (``active``, ``stopped``, ``switching``, …)."""
    return String(data=str(state))


def _kv(values: Iterable[tuple[str, object]]) -> list[KeyValue]:
    return [KeyValue(key=k, value=str(v)) for k, v in values]


def diagnostics_msg(
    t_unix_s: float,
    *,
    link_state: str | None = None,
    frames_lost: int | None = None,
    frame_age_s: float | None = None,
    battery_mv: int | None = None,
    low_battery: bool = False,
    calib: tuple[int, int, int, int] | None = None,
    sensor_fault: bool = False,
    interventions: int = 0,
    by_reason: Mapping[str, int] | None = None,
    blocked: str | None = None,
    hardware_id: str = "hatlink",
) -> DiagnosticArray:
    """A ``diagnostic_msgs/DiagnosticArray`` of the hat's and the session's health.

    Four statuses, named ``hatlink: link``, ``hatlink: battery``,
    ``hatlink: calibration`` and ``hatlink: safety gate``.  ``None`` means not
    known yet (level STALE).  ``link_state``: the link's state (e.g.
    ``connected``, ``lost``); ``frames_lost``: frames missing so far;
    ``frame_age_s``: host time since the newest frame (s); ``battery_mv``: mV
    (0 means the hat does not measure it); ``calib``: BNO055 levels
    (system, gyro, accel, mag), each 0..3; ``interventions``: commands with
    motion that the gate had to zero (any is a bug: ERROR); ``by_reason``:
    those interventions per reason (``SafetyGate.by_reason``, as values
    ``zeroed_<reason>``); ``blocked``: why the
    latest command was held at zero (None: it passed).
    """
    arr = DiagnosticArray(header=_header(t_unix_s, ""))

    def status(name: str, level: bytes, message: str, values: Iterable[tuple[str, object]]) -> None:
        arr.status.append(
            DiagnosticStatus(level=level, name=f"hatlink: {name}", message=message, hardware_id=hardware_id, values=_kv(values))
        )

    # link
    if link_state is None:
        status("link", _STALE, "no link yet", [])
    else:
        lv = _OK if link_state == "connected" else _ERROR if link_state in ("lost", "closed") else _WARN
        vals: list[tuple[str, object]] = [("state", link_state)]
        if frames_lost is not None:
            vals.append(("frames_lost", frames_lost))
        if frame_age_s is not None:
            vals.append(("frame_age_s", f"{frame_age_s:.3f}"))
        status("link", lv, link_state, vals)
    # battery
    if battery_mv is None:
        status("battery", _STALE, "no status from the hat yet", [])
    elif battery_mv == 0:
        status("battery", _WARN if low_battery else _OK, "low" if low_battery else "not measured", [("battery_mv", 0)])
    else:
        status("battery", _WARN if low_battery else _OK, "low: charge the hat" if low_battery else "ok", [("battery_mv", battery_mv)])
    # calibration
    if calib is None:
        status("calibration", _STALE, "no frame yet", [])
    else:
        sysc, gyro, accel, mag = calib
        lv = _ERROR if sensor_fault else _OK if sysc == 3 else _WARN
        msg = "sensor fault" if sensor_fault else f"{sysc}/{gyro}/{accel}/{mag}"
        status("calibration", lv, msg, [("system", sysc), ("gyro", gyro), ("accel", accel), ("mag", mag)])
    # gate
    vals = [("interventions", interventions), ("blocked", blocked or "")]
    vals += [(f"zeroed_{k}", v) for k, v in sorted((by_reason or {}).items())]
    if interventions:
        status("safety gate", _ERROR, f"{interventions} moving command(s) zeroed: report a bug", vals)
    else:
        status("safety gate", _OK, f"holding: {blocked}" if blocked else "passing", vals)
    return arr
