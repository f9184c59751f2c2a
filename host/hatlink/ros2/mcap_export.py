"""A capture as an MCAP file with ROS 2 messages: ``hatlink export CAPTURE -o session.mcap``.

The capture is read and fed through a fresh :class:`~hatlink.session.Session`
(Teleop, the safety gate and a simulated Stretch), exactly as ``hatlink plot``
re-runs one (:mod:`hatlink.rerun`): the capture's recorded decisions
(``teleop`` events, written by ``hatlink demo`` and ``Session.run(record=...)``)
drive it through a :class:`~hatlink.switching.RecordedOperator`; a capture
without them gets the documented assumption (start 1 s after the first usable frame, each head shake
selects the next mode).  The profile is the one given, else the one the
capture's header names, else ``paper``.  An observer
(:class:`McapObserver`) turns what the session sees and does into messages
built by :mod:`hatlink.ros2.messages`, serialised to CDR with rclpy's
serializer and written with the ``mcap`` writer under rosbag2's MCAP profile
(profile ``ros2``, message encoding ``cdr``, schema encoding ``ros2msg`` with
complete definitions from :mod:`hatlink.ros2.schemas`).  Topics: :data:`TOPICS`
and docs/ros2.md, "Export to MCAP".

Every message's log time (and publish time) is the host receive time in ns
since the Unix epoch: a frame's is the receive time of the chunk that
completed it, a command's the session's tick time on the same clock.

Needs the ``ros2`` extra (rclpy, the message packages, ``mcap``).
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from mcap.writer import CompressionType, Writer
from rclpy.serialization import serialize_message
from std_msgs.msg import String, UInt8MultiArray

from .. import __version__
from ..errors import CaptureError
from ..protocol import Frame, encode
from ..rerun import capture_decisions, feed_record, operator_for
from ..safety import GatedCommand
from ..session import Session, SessionObserver
from ..teleop import Command
from . import messages as m
from .hat_topics import DIAGNOSTICS_PERIOD_S  # the live topics' period: a file carries what the graph did
from .schemas import full_definition

log = logging.getLogger(__name__)

__all__ = [
    "CMD_VEL",
    "DECISIONS",
    "EVENTS",
    "FRAMES",
    "GATE",
    "JOINT_VELOCITIES",
    "TOPICS",
    "ExportResult",
    "McapObserver",
    "export_capture",
]

#: each orientation frame's 20 bytes as the hat sent them (std_msgs/UInt8MultiArray)
FRAMES = "/hatlink/frames"
#: the capture's own event records, verbatim JSON (std_msgs/String)
EVENTS = "/hatlink/events"
#: the decisions the re-run applied, JSON (std_msgs/String)
DECISIONS = "/hatlink/decisions"
#: the safety gate's interventions in the re-run, JSON (std_msgs/String)
GATE = "/hatlink/gate"
#: the re-run's base commands (geometry_msgs/Twist).  Not stretch_driver's
#: /stretch/cmd_vel, nor the live joint topic: `ros2 bag play` next to a running
#: robot must not drive it unless someone remaps these on purpose (docs/ros2.md).
CMD_VEL = "/hatlink/replay/cmd_vel"
#: the re-run's lift/arm/wrist/gripper commands (sensor_msgs/JointState)
JOINT_VELOCITIES = "/hatlink/replay/joint_velocities"

#: topic → ROS 2 message type, in the order the channels are registered
TOPICS: dict[str, str] = {
    FRAMES: "std_msgs/msg/UInt8MultiArray",
    m.IMU: "sensor_msgs/msg/Imu",
    CMD_VEL: "geometry_msgs/msg/Twist",
    JOINT_VELOCITIES: "sensor_msgs/msg/JointState",
    m.MODE: "std_msgs/msg/String",
    m.STATE: "std_msgs/msg/String",
    EVENTS: "std_msgs/msg/String",
    DECISIONS: "std_msgs/msg/String",
    GATE: "std_msgs/msg/String",
    m.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}

#: capture event → the link's state it starts (for /diagnostics)
LINK_STATES = {"connected": "connected", "lost": "lost", "end": "ended"}

#: ``progress(done, total)``: records of the capture handled so far, of all
ProgressHandler = Callable[[int, int], None]


def _ns(t_unix_s: float) -> int:
    """Host time (s since the Unix epoch) → integer ns, as MCAP log times are."""
    return int(round(t_unix_s * 1e9))


@dataclass
class ExportResult:
    """What :func:`export_capture` wrote."""

    path: Path
    counts: dict[str, int]  #: messages per topic
    profile: str  #: the Teleop profile of the re-run
    operator: str  #: "recorded" (the capture's decisions) or "assumed" (start 1 s after the first usable frame, shakes cycle modes)
    frames_lost: int  #: frames the decoder found missing (sequence gaps)
    damage: str | None  #: where reading the capture stopped, if it was damaged
    first_ns: int = 0  #: log time of the first and last message
    last_ns: int = 0
    wall_s: float = 0.0  #: seconds the export took

    @property
    def messages(self) -> int:
        """All messages written."""
        return sum(self.counts.values())


class McapObserver(SessionObserver):
    """Writes what a session sees and does as ROS 2 messages into an open MCAP ``writer``.

    ``origin_s``: the host (Unix) time of the session's time 0, so session time
    ``t`` is host time ``origin_s + t``.  The driving loop sets
    :attr:`receive_time_s` to each chunk's host receive time before feeding
    it, so frames get that exact time; it calls :meth:`capture_event` for the
    capture's event records and :meth:`link_state` for the link's state.
    """

    def __init__(self, writer: Writer, session: Session, origin_s: float) -> None:
        self.writer = writer
        self.session = session
        self.origin_s = origin_s
        self.receive_time_s = origin_s
        self.counts = {t: 0 for t in TOPICS}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._mode: str | None = None
        self._state: str | None = None
        self._next_diag: float | None = None
        self._link_state: str | None = None
        self._last_frame_t: float | None = None  # host time of the newest frame
        self.first_ns: int | None = None
        self.last_ns = 0
        schema_ids: dict[str, int] = {}
        for topic, type_name in TOPICS.items():
            if type_name not in schema_ids:
                schema_ids[type_name] = writer.register_schema(
                    name=type_name, encoding="ros2msg", data=full_definition(type_name).encode("utf-8")
                )
            self._channels[topic] = writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schema_ids[type_name]
            )
            self._seq[topic] = 0

    # -- writing -----------------------------------------------------------------
    def write(self, topic: str, msg: Any, t_unix_s: float) -> None:
        """One message on ``topic`` at host time ``t_unix_s`` (s), CDR-serialised."""
        ns = _ns(t_unix_s)
        if ns < 0:  # MCAP times are unsigned
            raise CaptureError(f"a host time of {t_unix_s!r} s is before 1970: the capture's times are not Unix times")
        self._seq[topic] += 1
        self.writer.add_message(
            self._channels[topic], log_time=ns, data=serialize_message(msg), publish_time=ns, sequence=self._seq[topic]
        )
        self.counts[topic] += 1
        if self.first_ns is None or ns < self.first_ns:
            self.first_ns = ns
        self.last_ns = max(self.last_ns, ns)

    def _json(self, topic: str, t_unix_s: float, obj: dict[str, Any]) -> None:
        self.write(topic, String(data=json.dumps(obj, sort_keys=True, allow_nan=False)), t_unix_s)

    # -- what the driving loop reports -------------------------------------------
    def capture_event(self, t_unix_s: float, event: dict[str, Any]) -> None:
        """An event record of the capture (``connected``, ``lost``, ``teleop``, ``gate``, …)."""
        self._json(EVENTS, t_unix_s, event)

    def link_state(self, t_unix_s: float, state: str) -> None:
        """The link's state from the capture's events (``connected``, ``lost``, ``ended``) at
        host time ``t_unix_s``: a /diagnostics message at each change."""
        if state != self._link_state:
            self._link_state = state
            self._diagnostics(t_unix_s, self.session.last_command.blocked if self.session.last_command else None)

    # -- SessionObserver -----------------------------------------------------------
    def on_frame(self, t_s: float, frame: Frame) -> None:
        t = self.receive_time_s
        self._last_frame_t = t
        self.write(FRAMES, UInt8MultiArray(data=encode(frame)), t)
        self.write(m.IMU, m.imu_msg(frame, t), t)

    def on_tick(self, t_s: float, gated: GatedCommand, command: Command) -> None:
        t = self.origin_s + t_s
        self.write(CMD_VEL, m.twist_msg(gated.velocities), t)
        self.write(JOINT_VELOCITIES, m.joint_state_msg(gated.velocities, t), t)
        if command.mode != self._mode:
            self._mode = command.mode
            self.write(m.MODE, m.mode_msg(command.mode), t)
        if command.state != self._state:
            self._state = command.state
            self.write(m.STATE, m.state_msg(command.state), t)
        if self._next_diag is None or t_s >= self._next_diag:
            self._diagnostics(t, gated.blocked)
            self._next_diag = t_s + DIAGNOSTICS_PERIOD_S

    def on_event(self, t_s: float, name: str, info: dict[str, Any]) -> None:
        t = self.origin_s + t_s
        if name == "teleop":
            self._json(DECISIONS, t, {"t_s": t_s, "action": info.get("action"), "mode": info.get("mode")})
        elif name == "gate":
            self._json(GATE, t, {"t_s": t_s, "reason": info.get("reason"), "teleop_state": info.get("teleop_state")})
            self._diagnostics(t, info.get("reason"))

    def _diagnostics(self, t_unix_s: float, blocked: str | None) -> None:
        """The health of the link, hat and gate now (host time ``t_unix_s``), on /diagnostics."""
        s = self.session
        f = s.last_frame
        battery = s.status[-1][1] if s.status else None
        self.write(
            m.DIAGNOSTICS,
            m.diagnostics_msg(
                t_unix_s,
                link_state=self._link_state,
                frames_lost=s.decoder.stats.lost,
                frame_age_s=None if self._last_frame_t is None else max(0.0, t_unix_s - self._last_frame_t),
                battery_mv=None if battery is None else battery.battery_mv,
                low_battery=bool(f is not None and f.low_battery),
                calib=None if f is None else (f.calib_sys, f.calib_gyro, f.calib_accel, f.calib_mag),
                sensor_fault=bool(f is not None and f.sensor_fault),
                interventions=s.gate.interventions,
                by_reason=dict(s.gate.by_reason),
                blocked=blocked,
            ),
            t_unix_s,
        )


def _check_output(out: Path, src: Path, overwrite: bool) -> None:
    from ..capture import same_file

    if out.exists() and same_file(str(out), str(src)):
        raise CaptureError(f"{out} is the capture being exported; write the MCAP file to another name")
    if os.path.lexists(out) and not overwrite:
        raise CaptureError(f"{out} exists; choose another name with -o or pass --overwrite")
    if out.exists() and out.is_dir():
        raise CaptureError(f"{out} is a folder; give the MCAP file's name, e.g. -o {out / 'session.mcap'}")
    if not out.parent.is_dir():
        raise CaptureError(f"no folder {str(out.parent)!r} for {out.name}; create it first")


def _publish(tmp: Path, out: Path, overwrite: bool) -> None:
    """Move the finished file into place: never over an existing file unless ``overwrite``."""
    if overwrite:
        os.replace(tmp, out)
        return
    try:
        os.link(tmp, out)  # fails if someone made ``out`` meanwhile
    except FileExistsError:
        raise CaptureError(f"{out} exists; choose another name with -o or pass --overwrite") from None
    except OSError:  # a file system without hard links
        if os.path.lexists(out):
            raise CaptureError(f"{out} exists; choose another name with -o or pass --overwrite") from None
        os.replace(tmp, out)
        return
    tmp.unlink()


def _create_partial(out: Path) -> tuple[int, Path]:
    """A new, empty file beside ``out`` (same folder, so it can be moved into place),
    with the permissions a plain ``open(out, "w")`` would give it."""
    for _ in range(100):
        tmp = out.with_name(f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.partial")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as e:
            raise CaptureError(f"cannot write in {out.parent}: {e.strerror or e}") from None
    raise CaptureError(f"cannot create a temporary file in {out.parent}")  # pragma: no cover


def export_capture(
    capture: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    profile: str | None = None,
    overwrite: bool = False,
    progress: ProgressHandler | None = None,
) -> ExportResult:
    """Export ``capture`` (a ``.hcap`` file) to the MCAP file ``output``; see the module docstring.

    ``profile``: the Teleop profile of the re-run (default: the capture's,
    else ``paper``).  ``overwrite``: replace an existing ``output``.
    ``progress(done, total)`` is called as the capture's records are handled
    (at most about 200 times).  The file is written under a temporary name
    and moved into place only when complete, so a failed export leaves
    nothing behind.  :class:`~hatlink.errors.CaptureError` for a missing,
    unreadable or frameless capture and for an output that exists or is the
    capture itself.
    """
    from .. import capture as cap

    t0 = time.monotonic()
    src, out = Path(capture), Path(output)
    if not src.is_file():
        raise CaptureError(f"no capture file {str(src)!r}; record one with `hatlink record` or `hatlink demo`")
    _check_output(out, src, overwrite)
    reader = cap.read(src, warn=False)  # damage: a log line, and ExportResult.damage
    records = list(reader)
    if not records:
        raise CaptureError(f"{src} has no records; nothing to export")
    dec = capture_decisions(records, reader.header)
    session = Session(
        operator=operator_for(dec),
        profile=profile if profile is not None else dec.profile,
        initial_mode=dec.initial_mode,
        keep_s=2.0,  # the record is not needed: keep memory flat on long captures
    )
    fd, tmp = _create_partial(out)
    try:
        with os.fdopen(fd, "wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library=f"hatlink {__version__}")
            writer.add_metadata(
                "hatlink",
                {
                    "capture": src.name,
                    "url": str(reader.header.url or ""),
                    "created_utc": str(reader.header.created_utc or ""),
                    "profile": session.teleop.profile.name,
                    "operator": "recorded" if dec.actions else "assumed",
                },
            )
            obs = McapObserver(writer, session, dec.origin_s)
            session.add_observer(obs)
            total = len(records)
            step = max(1, total // 200)
            for i, r in enumerate(records):
                if r.kind == "data":
                    obs.receive_time_s = r.host_time_s
                feed_record(session, r, dec.origin_s)  # as `hatlink plot` re-runs it
                if r.kind != "data":
                    name = r.event.get("event")
                    obs.capture_event(r.host_time_s, r.event)
                    if name in LINK_STATES:
                        obs.link_state(r.host_time_s, LINK_STATES[name])
                if progress is not None and (i + 1) % step == 0:
                    progress(i + 1, total)
            session.finish()
            writer.finish()
        if not obs.counts[FRAMES]:
            raise CaptureError(f"{src} holds no orientation frames; nothing to export")
        _publish(tmp, out, overwrite)
    finally:
        if tmp.exists():
            tmp.unlink()
    if progress is not None:
        progress(total, total)
    result = ExportResult(
        path=out,
        counts=dict(obs.counts),
        profile=session.teleop.profile.name,
        operator="recorded" if dec.actions else "assumed",
        frames_lost=session.decoder.stats.lost,
        damage=None if reader.damage is None else str(reader.damage),
        first_ns=obs.first_ns or 0,
        last_ns=obs.last_ns,
        wall_s=time.monotonic() - t0,
    )
    log.info("exported %s: %d messages", out, result.messages)
    return result
