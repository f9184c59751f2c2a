"""The core loop of hatlink: hat frames → Teleop → safety gate → robot, with a record.

A :class:`Session` has no I/O of its own.  It takes decoded frames
(:meth:`Session.frame`) or raw received bytes (:meth:`Session.feed`, decoded
here with the normal :class:`~hatlink.protocol.StreamDecoder`), each with its
receive time on the session's host clock (seconds).  For each orientation
frame it runs :class:`~hatlink.Teleop` and tells the
:class:`~hatlink.safety.SafetyGate` what it saw; the user's decisions come
from an :class:`~hatlink.switching.Operator`.  At the command rate (10 Hz by
default) it asks Teleop for a command, passes it through the gate, and hands
the gated result to the robot: nothing else ever reaches the robot.

What the gate is told (docs/safety.md, "Sessions and the gate"): every
frame with its receive time; ``start``/``stop`` from the operator;
``begin_switch`` when a command carries a head shake, ``end_switch`` when the
operator gives a mode or cancels; ``calibrated`` whenever Teleop's
calibration changes.

Times: the session clock is whatever the caller's receive times are.  For
``sim:`` at ``speed=max`` those are virtual (the hat's clock), so a 50 s
session runs in about a second and still sees its own timing, including
staleness during an injected disconnect or radio stall.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Iterable, Protocol

import numpy as np

from .profiles import ACTUATORS, STRETCH_LIMITS, ProfileSpec
from .protocol import FLAG_SENSOR_FAULT, Frame, Status, StreamDecoder, split_packets
from .robots import Robot
from .robots.sim import SimStretch
from .safety import GatedCommand, SafetyGate
from .switching import ClickerOperator, Operator
from .switching.operators import attach_robot
from .teleop import Command, Teleop

log = logging.getLogger(__name__)

__all__ = ["Session", "SessionObserver", "SessionRecord", "TICK_HZ"]

TICK_HZ = 10.0  #: robot command rate (the paper's 10 Hz)

if TYPE_CHECKING:
    from .link import AsyncHat

#: ``on_event(t_s, name, info)``: a session event at session time ``t_s``.
EventHandler = Callable[[float, str, "dict[str, Any]"], None]
#: ``on_tick(gated, command)``: after each command the robot received.
TickHandler = Callable[[GatedCommand, Command], None]


class SessionObserver:
    """Something that watches a session as it runs: a ROS 2 publisher, a live view, a log.

    Register with :meth:`Session.add_observer`.  Each method is called
    synchronously, in the session's own order, after the session has handled
    the input (so ``session.teleop``, ``session.gate`` and ``session.last_*``
    already describe it); the defaults do nothing.  An observer only reads:
    nothing it does reaches the robot.  An exception from an observer ends
    :meth:`Session.arun` with the robot stopped, like one from ``on_tick``.
    Times are session times (s).
    """

    def on_frame(self, t_s: float, frame: Frame) -> None:
        """An orientation frame received at ``t_s`` has been through Teleop and the gate."""

    def on_tick(self, t_s: float, gated: GatedCommand, command: Command) -> None:
        """The robot was just given ``gated`` (Teleop had asked for ``command``) at ``t_s``."""

    def on_event(self, t_s: float, name: str, info: dict[str, Any]) -> None:
        """A session event: ``"teleop"`` (``action``, ``mode``) or ``"gate"`` (``reason``)."""


class StopFlag(Protocol):
    """What :meth:`Session.arun` polls to end early: an ``asyncio.Event``, a
    ``threading.Event``, or :class:`hatlink.commands.sigterm.StopRequest`."""

    def is_set(self) -> bool: ...


@dataclass
class SessionRecord:
    """Everything a session saw, as arrays for summaries and figures (times in s)."""

    frame_t: np.ndarray  #: receive time of each orientation frame
    frame_seq: np.ndarray
    frame_flags: np.ndarray
    yaw_deg: np.ndarray  #: NaN where the sample was invalid
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    valid: np.ndarray  #: bool
    tick_t: np.ndarray  #: command ticks
    tick_mode: list[str]
    tick_state: list[str]
    velocities: dict[str, np.ndarray]  #: per actuator, the gated velocity at each tick
    limits: dict[str, float]  #: the profile's speed per actuator (for normalising)
    zero_pitch_deg: float
    zero_roll_deg: float
    start_t: float | None
    pitch_band: tuple[float, float, float, float]  #: dead_neg, sat_neg, dead_pos, sat_pos
    roll_band: tuple[float, float, float, float]
    actions: list[tuple[float, str, str | None]]
    shakes: list[float]
    robot_traj: np.ndarray  #: rows t, x, y, theta, lift, arm, wrist_yaw, wrist_pitch, gripper
    interventions: list[tuple[float, str]] = field(default_factory=list)  #: (t, reason) of each gate intervention
    phases: list[tuple[str, float, float]] = field(default_factory=list)
    title: str = ""


class Session:
    """The pipeline: frames in, gated commands to a robot out (see the module docstring).

    ``source``: a link URL (``"ble:HAT-1A2B"``, ``"sim:blanket"``, …) or an
    :class:`~hatlink.link.AsyncHat` for :meth:`run`; None when frames are fed
    by hand (:meth:`frame`, :meth:`feed`).  ``robot``: any
    :class:`~hatlink.robots.Robot` (default a kinematic
    :class:`~hatlink.robots.sim.SimStretch`).  ``profile``: the Teleop profile.
    ``operator``: who decides start, stop and modes (default: a
    :class:`~hatlink.switching.ClickerOperator` on the hat's switch, so nothing
    moves until the user holds it to start).
    ``on_event(t_s, name, info)`` is called for each decision applied
    (``"teleop"``, with ``action`` and ``mode``) and each gate intervention
    (``"gate"``, with ``reason``); ``on_tick(gated, command)`` after each
    command the robot received (the gated one and Teleop's).
    ``per_frame``: command the robot at every frame as well as at the
    ``tick_hz`` clock (which still stops it when frames stop coming).
    ``keep_s``: how many seconds of frames and ticks :meth:`record` keeps
    (None: all; a long live session should bound it).

    :meth:`feed` and :meth:`frame` run the command ticks due up to each
    received frame, so with no data arriving no tick runs until the next one
    (the ticks of the gap then run, all zero because the data is stale, but
    late).  A loop driving a real robot must tick on a clock instead:
    :meth:`run` does, or call :meth:`advance` every 1/``tick_hz`` s.
    """

    def __init__(
        self,
        source: "str | AsyncHat | None" = None,
        robot: Robot | None = None,
        profile: ProfileSpec = None,
        *,
        operator: Operator | None = None,
        initial_mode: str = "drive",
        tick_hz: float = TICK_HZ,
        per_frame: bool = False,
        on_event: EventHandler | None = None,
        on_tick: TickHandler | None = None,
        keep_s: float | None = None,
    ) -> None:
        if not (tick_hz > 0.0 and math.isfinite(tick_hz)):
            from .errors import ConfigError

            raise ConfigError(f"tick_hz={tick_hz!r}: give a command rate in Hz above 0 (the paper uses 10)")
        self.source = source
        self.operator: Operator = operator if operator is not None else ClickerOperator(initial_mode)
        self.per_frame = per_frame
        self.on_tick = on_tick
        self.teleop = Teleop(profile, mode=initial_mode)
        # an operator that decides by the robot's state reads it from Teleop, at each decision
        attach_robot(self.operator, self.teleop)
        self.gate = SafetyGate(self.teleop.profile)
        self.robot: Robot = robot if robot is not None else SimStretch()
        self.decoder = StreamDecoder()
        self.tick_dt = 1.0 / tick_hz
        self.on_event = on_event
        self.status: list[tuple[float, Status]] = []
        self.replies: list[tuple[float, str]] = []
        self._next_tick: float | None = None
        self._tick0 = 0.0
        self._tick_k = 0
        self._last_t = -math.inf
        self._clock: Callable[[], float] | None = None  # set while a real-time run is under way
        # a frame is kept 1/20 s, a tick 1/tick_hz s: bound both by keep_s
        self._frames: deque[tuple[float, int, int, float, float, float, bool]] = deque(
            maxlen=None if keep_s is None else int(keep_s * 100) + 1
        )
        self._ticks: deque[tuple[float, str, str, tuple[float, ...]]] = deque(
            maxlen=None if keep_s is None else int(keep_s * tick_hz) + 1
        )
        self._cal_serial = 0
        self.actions: list[tuple[float, str, str | None]] = []
        self.shakes: list[float] = []
        self.start_t: float | None = None
        self.mode_switches: list[tuple[float, str, str]] = []
        #: (last frame before, first frame after, frames lost) at each sequence gap
        self.gaps: list[tuple[float, float, int]] = []
        #: (t, reason) of each command with motion that the gate zeroed (must stay empty)
        self.interventions: list[tuple[float, str]] = []
        self.last_command: GatedCommand | None = None
        self.last_teleop: Command | None = None
        self.last_frame: Frame | None = None
        #: the link while :meth:`run` runs (its state and counters, for a status line)
        self.hat: "AsyncHat | None" = None
        self.robot_open = False
        #: watchers of frames, ticks and events (:meth:`add_observer`)
        self.observers: list[SessionObserver] = []

    def add_observer(self, observer: SessionObserver) -> None:
        """Call ``observer``'s methods for every frame, tick and event from now on."""
        self.observers.append(observer)

    # -- input ----------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """The newest session time seen (s; -inf before the first input)."""
        return self._last_t

    def clock_s(self) -> float:
        """Session time now (s): for a real-time :meth:`run`, the host clock since it began.

        What an operator that listens on its own thread (a microphone) stamps
        its results with.  Outside such a run, the newest session time seen
        (0.0 before any).
        """
        if self._clock is not None:
            return self._clock()
        return self._last_t if self._last_t > -math.inf else 0.0

    def feed(self, t_s: float, data: bytes) -> None:
        """Raw bytes received at session time ``t_s``: decoded here, then dispatched."""
        lost = self.decoder.stats.lost
        packets = self.decoder.feed(data)
        if self.decoder.stats.lost != lost:
            self.note_loss(t_s, self.decoder.stats.lost - lost)
        got = split_packets(packets)  # all received at t_s: the order of kinds does not matter
        for f in got.frames:
            self.frame(t_s, f)
        t = self._advance_to(t_s)
        self.status += [(t, st) for st in got.status]
        self.replies += [(t, r.text.decode(errors="replace")) for r in got.replies]

    def frame(self, t_s: float, frame: Frame) -> None:
        """One decoded orientation frame received at session time ``t_s`` (non-decreasing)."""
        t = self._advance_to(t_s)
        self._run_ticks(t, inclusive=False)
        self.gate.frame(frame, t)
        sample = self.teleop.sample_from_frame(frame, t)  # for the record
        cmd = self.teleop.update_frame(frame, t)
        self._frames.append((t, frame.seq, frame.flags, sample.yaw, sample.pitch, sample.roll, sample.valid))
        self.last_frame = frame
        self._note_calibration(t)
        if cmd.shake:
            self.shakes.append(t)
            self.gate.begin_switch(t)
            self.operator.on_shake(t, self.teleop.last_shake_swing_deg)
        self.operator.on_frame(t, frame)
        self._apply_actions(t)
        for ob in self.observers:
            ob.on_frame(t, frame)
        if self.per_frame:
            self._command(t, self.teleop.tick(t))

    def note_loss(self, t_s: float, frames_lost: int) -> None:
        """The link's decoder found ``frames_lost`` frames missing before session time ``t_s``."""
        prev = self._frames[-1][0] if self._frames else t_s
        self.gaps.append((prev, max(t_s, self._last_t), frames_lost))

    def advance(self, t_s: float) -> None:
        """Run every command tick due up to session time ``t_s`` (inclusive)
        without new data: for a clock-driven loop (see the class docstring)."""
        if t_s < self._last_t:
            return
        self._last_t = t_s
        self._run_ticks(t_s, inclusive=True)

    def _advance_to(self, t_s: float) -> float:
        if t_s < self._last_t:
            t_s = self._last_t  # a receive time never goes back
        self._last_t = t_s
        return t_s

    def _note_calibration(self, t: float) -> None:
        cal = self.teleop.calibration
        if cal is not None and cal.serial != self._cal_serial:
            self._cal_serial = cal.serial
            self.gate.calibrated(t, cal.first_seq, cal.last_seq)

    def _apply_actions(self, t: float) -> None:
        """Apply the operator's decisions due by session time ``t``.

        A decision takes effect when it is applied, at ``now = max(its time, t)``:
        Teleop and the gate are told ``now`` (a host time never goes back for
        them), the record keeps the decision's own time.
        """
        tele, gate = self.teleop, self.gate
        for at, action, mode in self.operator.actions_due(t):
            now = max(at, t)
            if action == "start":
                gate.start(now)
                tele.start(now_s=now)
                self.start_t = at
                self._note_calibration(now)
            elif action == "stop":
                tele.stop()
                gate.stop(now)
            elif action == "mode" and mode is not None:
                if mode != tele.mode:
                    self.mode_switches.append((at, tele.mode, mode))
                tele.set_mode(mode)
                gate.end_switch(now)
            elif action == "cancel":
                # no result ("repeat", nothing heard): a started robot stays stopped in its mode
                tele.cancel_switch()
                gate.cancel_switch(now)
            elif action == "switch":
                gate.begin_switch(now)
                tele.begin_switch(now_s=now)
            else:
                log.warning("unknown operator action %r", action)
                continue
            self.actions.append((at, action, mode))
            self._event(at, "teleop", action=action, mode=mode)

    def _run_ticks(self, t: float, *, inclusive: bool) -> None:
        if self._next_tick is None:
            self._tick0, self._tick_k = t, 0
            self._next_tick = t
        while self._next_tick < t or (inclusive and self._next_tick <= t):
            tt = self._next_tick
            self._apply_actions(tt)
            self._command(tt, self.teleop.tick(tt))
            self._tick_k += 1
            # tick k at t0 + k·dt: no rounding error builds up over a long session
            self._next_tick = self._tick0 + self._tick_k * self.tick_dt

    def _command(self, t: float, cmd: Command) -> None:
        before = self.gate.interventions
        gated = self.gate.check(cmd.velocities, t)
        if self.gate.interventions != before:
            self.interventions.append((t, gated.blocked or "?"))
            self._event(t, "gate", reason=gated.blocked, teleop_state=cmd.state)
        self.robot.command(gated)
        self.last_command = gated
        self.last_teleop = cmd
        vel = gated.velocities
        self._ticks.append((t, cmd.mode, cmd.state, tuple(vel[j] for j in ACTUATORS)))
        if self.on_tick is not None:
            self.on_tick(gated, cmd)
        for ob in self.observers:
            ob.on_tick(t, gated, cmd)

    def _event(self, t: float, name: str, **info: Any) -> None:
        if self.on_event is not None:
            self.on_event(t, name, info)
        for ob in self.observers:
            ob.on_event(t, name, info)

    def finish(self, t_end: float | None = None) -> None:
        """Run the ticks up to ``t_end`` (default: the last receive time plus 0.5 s,
        so the record ends stopped) and stop the robot."""
        if t_end is None:
            t_end = self._last_t + 0.5
        if math.isfinite(t_end):
            self._last_t = max(self._last_t, t_end)
            self._run_ticks(t_end, inclusive=True)
            self.robot.stop(t_end)

    # -- running on a link -------------------------------------------------------
    def run(self, **options: Any) -> None:
        """Run on :attr:`source` until it ends, or until Ctrl-C (options as for :meth:`arun`).

        The robot is stopped on every way out: the end of the source, Ctrl-C,
        an exception (also one raised by ``on_tick``), and at once when the link
        is lost.
        """
        asyncio.run(self.arun(**options))

    async def arun(
        self,
        *,
        record: str | None = None,
        record_overwrite: bool = False,
        record_extra: dict[str, Any] | None = None,
        duration_s: float | None = None,
        stop: "StopFlag | None" = None,
        clock: Callable[[], float] = time.monotonic,
        **link_options: Any,
    ) -> None:
        """The async form of :meth:`run`.

        ``record``: write a capture (``record_overwrite``, ``record_extra`` as
        for :func:`hatlink.aopen`); the session's decisions and the gate's
        interventions go into it as events.  ``duration_s``: stop after that
        many seconds of session time; ``stop``: stop when the event is set.
        ``clock``: the host's monotonic clock (s).  A real-time source is
        stamped and ticked on it; a source that replays as fast as it can
        (``replay:…?speed=max``, ``sim:`` at ``speed=max``) keeps its own times
        and ticks at its frames.  Other keywords are link options.
        """
        from .link import CLOSED, CONNECTED, LOST, AsyncHat, aopen

        if isinstance(self.source, AsyncHat):
            hat = self.source
        elif isinstance(self.source, str):
            hat = aopen(self.source, record=record, record_overwrite=record_overwrite, **link_options)
        else:
            from .errors import ConfigError

            raise ConfigError("this Session has no source: give a link URL, e.g. Session('ble:HAT-1A2B', robot)")
        if record_extra:
            hat.record_extra = dict(record_extra)
        self.hat = hat
        transport = hat.transport
        realtime = bool(transport.realtime)
        mono0 = math.nan  # the clock at session time 0: the robot open, then the first connection (below)
        origin = [math.nan]  # host (Unix) time of session time 0
        counted = [0, 0]  # frames the link's decoder found lost so far; the "session" event written
        closed = asyncio.Event()
        user_on_event = self.on_event

        def now() -> float:
            return clock() - mono0 if realtime else self._last_t

        if realtime:
            self._clock = lambda: clock() - mono0

        def on_event(t: float, name: str, info: dict[str, Any]) -> None:
            hat.record_event(origin[0] + t, name, t_s=t, **info)
            if user_on_event is not None:
                user_on_event(t, name, info)

        failed: list[BaseException] = []
        done = [False]

        def on_frame(item: tuple[float, Frame]) -> None:
            # Called by the link as each frame is decoded (its counters are this frame's).
            # An error here (the user's on_tick, say) ends the run: it is raised by arun,
            # never swallowed by the link.
            if failed or done[0]:
                return  # the run is ending: nothing more reaches the robot
            try:
                frame_in(item)
            except BaseException as e:  # noqa: BLE001 - re-raised by arun below
                failed.append(e)
                closed.set()

        def frame_in(item: tuple[float, Frame]) -> None:
            t_host, frame = item
            if origin[0] != origin[0]:  # a replayed source: its own time 0, else its first frame
                origin[0] = transport.time_origin_s if transport.time_origin_s is not None else t_host
            if not counted[1]:
                hat.record_event(origin[0], "session", origin_s=origin[0])
                counted[1] = 1
            t = now() if realtime else t_host - origin[0]
            if duration_s is not None and t > duration_s:
                done[0] = True
                closed.set()
                return
            n = hat.decoder.stats.lost
            if n != counted[0]:  # frames missing before this one
                self.note_loss(t, n - counted[0])
                counted[0] = n
            self.frame(t, frame)

        # the link has connected once: a hat given that connected before (connected now, or
        # lost and reconnecting) keeps session time 0 at the robot's opening (below)
        connected = [hat.stats.connects > 0]

        def on_state(state: str) -> None:
            nonlocal mono0
            if state == CONNECTED and not connected[0]:
                # session time 0 is when the link first connects (before any frame):
                # a connection that waits (for the Bluetooth adapter while bluetoothd
                # starts, say) must not use up the time a script or the user gives
                connected[0] = True
                mono0 = clock()
                if realtime:
                    origin[0] = time.time()
            if state in (LOST, CLOSED) and self.robot_open:
                self.robot.stop(max(now(), self._last_t))  # at once, not at the stale timeout
            if state == CLOSED:
                closed.set()

        self.on_event = on_event
        hat.on_frame.append(on_frame)
        hat.on_state.append(on_state)
        self.robot.open()
        self.robot_open = True
        # session time 0 is when the robot is ready (a robot that takes seconds to open,
        # stretch_body's start-up or a ROS service, must not use up the time a script or
        # the user gives from the start), or later, when a link that never connected does
        mono0 = clock()
        if realtime:
            origin[0] = time.time()
        try:
            # connecting may take a while (the link waits for a Bluetooth adapter); a stop
            # asked meanwhile (Ctrl-C) ends it at once.  Nothing reaches the robot until then.
            starting = asyncio.ensure_future(hat.start())
            while not starting.done():
                if stop is not None and stop.is_set():
                    starting.cancel()
                    await asyncio.wait({starting})
                    break
                await asyncio.wait({starting}, timeout=0.05)
            if not starting.cancelled():
                starting.result()  # the link's error, if it could not connect
            while not closed.is_set():
                if stop is not None and stop.is_set():
                    break
                if duration_s is not None and self._last_t >= duration_s:
                    break
                if realtime:
                    try:
                        self.advance(now())  # the clock's ticks, whether or not frames come
                    except BaseException as e:  # noqa: BLE001 - re-raised below, robot stopped
                        failed.append(e)
                        break
                    await asyncio.sleep(self.tick_dt / 4)
                else:
                    try:
                        await asyncio.wait_for(closed.wait(), 0.05)
                    except asyncio.TimeoutError:
                        pass
            done[0] = True
            if failed:
                raise failed[0]
            if connected[0]:  # else stopped while connecting: no ticks, the robot is only stopped
                self.finish(now() if realtime else None)
            if origin[0] == origin[0]:
                hat.record_event(origin[0] + self._last_t, "end")
        finally:
            self.on_event = user_on_event
            self._clock = None
            try:
                t_stop = max(now(), self._last_t)  # a real-time run that never connected: its clock
                self.robot.stop(t_stop if math.isfinite(t_stop) else 0.0)
            finally:
                self.robot_open = False
                self.robot.close()
                await hat.aclose()

    # -- results ----------------------------------------------------------------
    def record(self, *, phases: Iterable[Any] = (), title: str = "") -> SessionRecord:
        """The session's frames, ticks and decisions as arrays (see :class:`SessionRecord`)."""
        f = self._frames
        tk = self._ticks
        p = self.teleop.profile
        zp, zr = self.teleop.zero
        vel = {j: np.array([row[3][i] for row in tk], dtype=float) for i, j in enumerate(ACTUATORS)}
        traj = self.robot.trajectory() if isinstance(self.robot, SimStretch) else np.zeros((0, 9))
        return SessionRecord(
            frame_t=np.array([r[0] for r in f], dtype=float),
            frame_seq=np.array([r[1] for r in f], dtype=np.int64),
            frame_flags=np.array([r[2] for r in f], dtype=np.int64),
            yaw_deg=np.array([r[3] for r in f], dtype=float),
            pitch_deg=np.array([r[4] for r in f], dtype=float),
            roll_deg=np.array([r[5] for r in f], dtype=float),
            valid=np.array([r[6] for r in f], dtype=bool),
            tick_t=np.array([r[0] for r in tk], dtype=float),
            tick_mode=[r[1] for r in tk],
            tick_state=[r[2] for r in tk],
            velocities=vel,
            limits={j: min(abs(p.speeds[j]), STRETCH_LIMITS[j]) or 1.0 for j in ACTUATORS},
            zero_pitch_deg=zp,
            zero_roll_deg=zr,
            start_t=self.start_t,
            pitch_band=(p.pitch.dead_neg, p.pitch.sat_neg, p.pitch.dead_pos, p.pitch.sat_pos),
            roll_band=(p.roll.dead_neg, p.roll.sat_neg, p.roll.dead_pos, p.roll.sat_pos),
            actions=list(self.actions),
            shakes=list(self.shakes),
            robot_traj=traj,
            interventions=list(self.interventions),
            phases=[(ph.label, ph.start_s, ph.end_s) if not isinstance(ph, tuple) else ph for ph in phases],
            title=title,
        )

    @property
    def flagged_frames(self) -> int:
        """Orientation frames with the sensor-fault flag."""
        return sum(1 for r in self._frames if r[2] & FLAG_SENSOR_FAULT)
