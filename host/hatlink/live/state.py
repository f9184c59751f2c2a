"""The one live state of a running session, for every view (terminal, web).

A :class:`LiveState` is a frozen snapshot of what a :class:`~hatlink.session.Session`
knows at one moment: the head's tilt against the profile's bands, what each
tilt direction does in the current mode, mode and state, what the switch
input is waiting for, the *gated* speeds the robot was last given, the safety
gate's interventions and the link's health.  Every field is a plain value
(str, float, int, bool, None, tuples and small frozen dataclasses), so
:meth:`LiveState.to_dict` / :meth:`LiveState.to_json` give JSON as they are.

:class:`LiveStateObserver` is a :class:`~hatlink.session.SessionObserver`:
register it once and it makes a new snapshot after every orientation frame,
every command tick and every session event, on the session's own thread, from
the same objects the session and the gate just used (``session.last_command``
is the :class:`~hatlink.safety.GatedCommand` the robot got).  So no view can
show a speed the robot was not told.  Views read :attr:`LiveStateObserver.latest`
(one reference, safe to read from another thread) or subscribe with
:meth:`LiveStateObserver.subscribe` (called on the session's thread: hand the
snapshot over, do no slow work there).

Units: angles in degrees (pitch + = head forward/chin down, roll + = head
tilted right, docs/orientation.md); speeds in the units of
:data:`hatlink.robots.printer.UNITS`; times in seconds of session time unless
the name says ``wall``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

from ..orientation import wrap180
from ..profiles import ACTUATORS, AXES, STRETCH_LIMITS, Profile
from ..range_calibration import RANGE_CALIBRATED_MARK
from ..robots.printer import UNITS, PrintRobot
from ..robots.sim import SimStretch
from ..session import SessionObserver
from ..switching.operators import switch_prompt
from ..teleop import STATES  # every state a LiveState can carry (Teleop's own; docs/teleop.md)

if TYPE_CHECKING:
    from ..protocol import Frame
    from ..safety import GatedCommand
    from ..session import Session
    from ..teleop import Command

__all__ = [
    "ACTUATOR_WORDS",
    "STATES",
    "TILT_WORDS",
    "ActuatorView",
    "AxisView",
    "GateView",
    "LinkView",
    "LiveState",
    "LiveStateObserver",
    "direction_label",
]


#: What a positive / negative velocity of each actuator does, in the user's words
#: (signs as in :data:`hatlink.profiles.ACTUATORS`).  The one table every view uses.
ACTUATOR_WORDS: Mapping[str, tuple[str, str]] = {
    "base_translate": ("forward", "back"),
    "base_rotate": ("turn left", "turn right"),
    "lift": ("lift up", "lift down"),
    "arm": ("extend arm", "retract arm"),
    "wrist_yaw": ("wrist left", "wrist right"),
    "wrist_pitch": ("wrist up", "wrist down"),
    "gripper": ("open gripper", "close gripper"),
}

#: The head movement of each side of each axis: (positive, negative).
TILT_WORDS: Mapping[str, tuple[str, str]] = {
    "pitch": ("head forward", "head back"),
    "roll": ("tilt right", "tilt left"),
}


def direction_label(profile: Profile, mode: str, axis: str, positive: bool) -> str | None:
    """What tilting ``axis`` to its positive (or negative) side does in ``mode`` under
    ``profile``: e.g. ``"lift up"``; None when that axis drives nothing in the mode."""
    m = profile.modes[mode][axis]
    if m.actuator is None:
        return None
    pos, neg = ACTUATOR_WORDS[m.actuator]
    return pos if (m.sign > 0) == positive else neg


@dataclass(frozen=True)
class AxisView:
    """One head axis (``"pitch"`` or ``"roll"``) against its bands.

    ``deviation_deg``: the tilt from the calibrated zero (wrapped, the value
    the velocity law sees; None before a valid sample); ``raw_deg``: the angle
    itself; ``zero_deg``: the calibrated zero (0 before calibration).
    ``dead_pos``/``sat_pos``/``dead_neg``/``sat_neg``: the active profile's
    band (magnitudes in degrees; a range-calibrated profile's are the user's
    own); ``comfort_pos``/``comfort_neg``: the user's comfortable limits when
    known (see :class:`LiveStateObserver`), else None.  ``drive``: the velocity
    law's output for the tilt as a fraction of full speed, -1..1 (0 inside
    the dead zone, ±1 at and beyond saturation).  ``label_pos``/``label_neg``:
    what tilting to that side does in the mode (None: nothing);
    ``tilt_pos``/``tilt_neg``: the head movement of each side in words.
    """

    axis: str
    deviation_deg: float | None
    raw_deg: float | None
    zero_deg: float
    dead_pos: float
    sat_pos: float
    dead_neg: float
    sat_neg: float
    drive: float
    label_pos: str | None
    label_neg: str | None
    tilt_pos: str
    tilt_neg: str
    actuator: str | None
    comfort_pos: float | None = None
    comfort_neg: float | None = None

    @property
    def label_now(self) -> str | None:
        """The label of the side the head is past the dead zone on, else None."""
        if self.drive > 0.0:
            return self.label_pos
        if self.drive < 0.0:
            return self.label_neg
        return None


@dataclass(frozen=True)
class ActuatorView:
    """One actuator's commanded speed: ``velocity`` is the gated value the robot got
    (``unit``), ``requested`` what Teleop asked for, ``limit`` the profile's
    speed within the Stretch limits; ``fraction`` = velocity / limit, -1..1;
    ``label`` what the current motion does in words (None when still)."""

    name: str
    velocity: float
    requested: float
    limit: float
    unit: str
    fraction: float
    label: str | None


@dataclass(frozen=True)
class GateView:
    """The safety gate: ``interventions`` (commands with motion it zeroed: should stay 0),
    the latest one's ``last_reason`` and session time ``last_t_s``, and ``holding``: the
    reason it zeroed the latest command (None when it passed it)."""

    interventions: int
    last_reason: str | None
    last_t_s: float | None
    holding: str | None


@dataclass(frozen=True)
class LinkView:
    """The hat link's health.

    ``state``: the link's (``connecting``, ``connected``, ``lost``, ``closed``),
    None when frames are fed by hand; ``last_frame_age_s``: session time since
    the newest orientation frame (None before one); ``frames``: frames
    received; ``frames_lost``: frames the decoder found missing;
    ``reconnects``: connections after the first; ``battery_mv``: the newest
    status report's (0: the hat does not measure it; None: no report yet); ``low_battery``: the
    newest frame's flag; ``calib``: BNO055 calibration levels (system, gyro,
    accel, mag; 0–3) of the newest frame; ``sensor_fault``: its fault flag.
    """

    state: str | None
    last_frame_age_s: float | None
    frames: int
    frames_lost: int
    reconnects: int
    battery_mv: int | None
    low_battery: bool
    calib: tuple[int, int, int, int] | None
    sensor_fault: bool


@dataclass(frozen=True)
class LiveState:
    """A snapshot of a session (see the module docstring).

    ``t_s``: session time of the snapshot; ``wall_s``: Unix time it was made
    (for a view to tell an old snapshot); ``source``: the link URL, if any;
    ``profile``: the profile's name; ``range_calibrated``: the profile came
    from the guided range calibration; ``mode``; ``state`` (one of
    :data:`STATES`; what a command computed now would carry); ``calibrated``:
    a zero pose has been taken; ``pitch``/``roll``: :class:`AxisView`;
    ``switch_prompt``: what the switch input is waiting for, in words (None:
    nothing particular); ``switch_input``: the operator's class name;
    ``actuators``: every actuator of :data:`~hatlink.profiles.ACTUATORS`, in
    that order; ``gate``; ``link``; ``robot``: what the robot is (its class
    name); ``moves_robot``: False for robots that move nothing (the print and
    simulated ones).
    """

    t_s: float
    wall_s: float
    source: str | None
    profile: str
    range_calibrated: bool
    mode: str
    state: str
    calibrated: bool
    pitch: AxisView
    roll: AxisView
    switch_prompt: str | None
    switch_input: str
    actuators: tuple[ActuatorView, ...]
    gate: GateView
    link: LinkView
    robot: str
    moves_robot: bool

    @property
    def moving(self) -> bool:
        """True when the robot's latest command has any non-zero speed."""
        return any(a.velocity != 0.0 for a in self.actuators)

    def actuator(self, name: str) -> ActuatorView:
        """The :class:`ActuatorView` of ``name`` (one of ACTUATORS)."""
        for a in self.actuators:
            if a.name == name:
                return a
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (non-finite numbers become None)."""
        return _finite_only(asdict(self))

    def to_json(self) -> str:
        """:meth:`to_dict` as compact JSON text."""
        return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False)

    @classmethod
    def from_session(
        cls,
        session: "Session",
        now_s: float | None = None,
        *,
        last_frame_t_s: float | None = None,
        frames: int = 0,
        frames_lost: int | None = None,
        comfort: "Mapping[str, tuple[float, float]] | None" = None,
    ) -> "LiveState":
        """The snapshot of ``session`` at session time ``now_s`` (default: its newest time).

        ``last_frame_t_s``/``frames``: the newest frame's receive time and the
        frame count (a :class:`LiveStateObserver` keeps them); ``frames_lost``:
        the frames the decoder found missing (None: summed over ``session.gaps``,
        which grows with the session; the observer keeps a running count); ``comfort``:
        the user's comfortable limits per axis, (positive side, negative side)
        in degrees.
        """
        t = session.time_s if now_s is None else now_s
        tele = session.teleop
        p = tele.profile
        mode = tele.mode
        gated = session.last_command
        asked = session.last_teleop
        zp, zr = tele.zero
        f = session.last_frame
        raw_pitch = raw_roll = None
        if f is not None:
            s = tele.sample_from_frame(f, t)
            if s.valid:
                raw_pitch, raw_roll = s.pitch, s.roll
        comfort = comfort or {}
        axes = {
            ax: _axis_view(p, mode, ax, raw, zero, comfort.get(ax))
            for ax, raw, zero in (("pitch", raw_pitch, zp), ("roll", raw_roll, zr))
        }
        acts = []
        for a in ACTUATORS:
            v = gated.velocities[a] if gated is not None else 0.0
            req = asked.velocities[a] if asked is not None else 0.0
            lim = min(abs(p.speeds[a]), STRETCH_LIMITS[a])
            frac = max(-1.0, min(1.0, v / lim)) if lim > 0.0 else 0.0
            words = ACTUATOR_WORDS[a]
            label = None if v == 0.0 else words[0] if v > 0.0 else words[1]
            acts.append(ActuatorView(a, v, req, lim, UNITS[a], frac, label))
        last = session.interventions[-1] if session.interventions else None
        gate = GateView(
            session.gate.interventions,
            last[1] if last is not None else None,
            last[0] if last is not None else None,
            gated.blocked if gated is not None else None,
        )
        if frames_lost is None:
            frames_lost = sum(g[2] for g in session.gaps)
        link = _link_view(session, t, last_frame_t_s, frames, frames_lost)
        robot = session.robot
        return cls(
            t_s=t if t > -math.inf else 0.0,
            wall_s=time.time(),
            source=session.source if isinstance(session.source, str) else getattr(session.source, "url", None),
            profile=p.name,
            range_calibrated=RANGE_CALIBRATED_MARK in p.description,
            mode=mode,
            state=tele.state,
            calibrated=tele.calibration is not None,
            pitch=axes["pitch"],
            roll=axes["roll"],
            switch_prompt=switch_prompt(session.operator, t),
            switch_input=type(session.operator).__name__,
            actuators=tuple(acts),
            gate=gate,
            link=link,
            robot=type(robot).__name__,
            moves_robot=not isinstance(robot, (PrintRobot, SimStretch)),
        )


def _axis_view(
    p: Profile, mode: str, axis: str, raw: float | None, zero: float, comfort: "tuple[float, float] | None"
) -> AxisView:
    band = p.axis_range(axis)
    dev = wrap180(raw - zero) if raw is not None else None
    drive = band.velocity_scalar(dev, 1.0) if dev is not None else 0.0
    tilt = TILT_WORDS[axis]
    return AxisView(
        axis=axis,
        deviation_deg=dev,
        raw_deg=raw,
        zero_deg=zero,
        dead_pos=band.dead_pos,
        sat_pos=band.sat_pos,
        dead_neg=band.dead_neg,
        sat_neg=band.sat_neg,
        drive=drive,
        label_pos=direction_label(p, mode, axis, True),
        label_neg=direction_label(p, mode, axis, False),
        tilt_pos=tilt[0],
        tilt_neg=tilt[1],
        actuator=p.modes[mode][axis].actuator,
        comfort_pos=comfort[0] if comfort is not None else None,
        comfort_neg=comfort[1] if comfort is not None else None,
    )


def _link_view(session: "Session", t: float, last_frame_t: float | None, frames: int, frames_lost: int) -> LinkView:
    hat = session.hat
    f = session.last_frame
    battery: int | None = None
    reconnects = 0
    state = None
    if hat is not None:
        state = hat.state
        st = hat.stats
        reconnects = max(0, st.connects - 1)
        if hat.status is not None:
            battery = hat.status.battery_mv
    elif session.status:
        battery = session.status[-1][1].battery_mv
    age = max(0.0, t - last_frame_t) if last_frame_t is not None else None
    return LinkView(
        state=state,
        last_frame_age_s=age,
        frames=frames,
        frames_lost=frames_lost,
        reconnects=reconnects,
        battery_mv=battery,
        low_battery=bool(f.low_battery) if f is not None else False,
        calib=(f.calib_sys, f.calib_gyro, f.calib_accel, f.calib_mag) if f is not None else None,
        sensor_fault=bool(f.sensor_fault) if f is not None else False,
    )


def _finite_only(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite_only(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite_only(x) for x in v]
    return v


class LiveStateObserver(SessionObserver):
    """Keeps the newest :class:`LiveState` of a session (register it with
    :meth:`Session.add_observer`, or give the session to the constructor).

    ``comfort``: the user's comfortable limits per axis, ``{"pitch": (pos, neg),
    "roll": (pos, neg)}`` in degrees, shown beside the profile's bands (e.g. from
    :class:`hatlink.range_calibration.RangeResult`); None when not known.
    """

    def __init__(
        self, session: "Session | None" = None, *, comfort: "Mapping[str, tuple[float, float]] | None" = None
    ) -> None:
        self.session: "Session | None" = None
        self.comfort = dict(comfort) if comfort else None
        if self.comfort is not None and set(self.comfort) - set(AXES):
            from ..errors import ConfigError

            raise ConfigError(f"comfort limits for {sorted(self.comfort)}: give only {', '.join(AXES)}")
        #: the newest snapshot (None before the first frame, tick or event)
        self.latest: LiveState | None = None
        self.frames = 0
        self.last_frame_t_s: float | None = None
        self._gaps_seen = 0  # session.gaps counted into _frames_lost so far (the list only grows)
        self._frames_lost = 0
        self._subscribers: list[Callable[[LiveState], None]] = []
        if session is not None:
            self.attach(session)

    def attach(self, session: "Session") -> None:
        """Watch ``session`` from now on (and take a first snapshot of it)."""
        self.session = session
        self._gaps_seen = self._frames_lost = 0
        session.add_observer(self)
        self._publish()

    def subscribe(self, callback: Callable[[LiveState], None]) -> None:
        """Call ``callback(state)`` with every new snapshot, on the session's thread."""
        self._subscribers.append(callback)

    def snapshot(self, now_s: float | None = None) -> LiveState:
        """A fresh snapshot now (on the session's thread: it reads the session)."""
        if self.session is None:
            from ..errors import ConfigError

            raise ConfigError("this LiveStateObserver watches no session: attach(session) first")
        gaps = self.session.gaps
        while self._gaps_seen < len(gaps):  # a snapshot per frame: never re-sum the whole list
            self._frames_lost += gaps[self._gaps_seen][2]
            self._gaps_seen += 1
        return LiveState.from_session(
            self.session, now_s, last_frame_t_s=self.last_frame_t_s, frames=self.frames,
            frames_lost=self._frames_lost, comfort=self.comfort,
        )

    def _publish(self, now_s: float | None = None) -> None:
        state = self.snapshot(now_s)
        self.latest = state
        for cb in self._subscribers:
            cb(state)

    # -- SessionObserver ---------------------------------------------------------
    def on_frame(self, t_s: float, frame: "Frame") -> None:
        self.frames += 1
        self.last_frame_t_s = t_s
        self._publish(t_s)

    def on_tick(self, t_s: float, gated: "GatedCommand", command: "Command") -> None:
        # at the tick's own time: a tick due before a frame runs when that frame arrives
        self._publish(t_s)

    def on_event(self, t_s: float, name: str, info: dict[str, Any]) -> None:
        self._publish()
