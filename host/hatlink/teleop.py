"""Teleop: head samples in, safe velocity Commands out.

One :class:`Teleop` object holds the calibration, the mode, the state
machine and the safety rules; it is pure (no threads, no I/O, no clock of
its own): callers pass the host time (``now_s``) and the samples carry
their own time.  ``docs/teleop.md`` states the time model as rules T1–T14;
the comments below cite them.  :class:`hatlink.safety.SafetyGate` checks
every command again, independently (docs/safety.md).

States (``Command.state``):

* ``idle``: made, never started.  All zero.
* ``calibrating``: ``start()`` was called but the calibration window is
  not yet full of fresh contiguous samples; or, after a gap in the data,
  Teleop is re-arming: it waits for a full window with the head back at
  neutral.  Becomes ``active`` by itself.
* ``active``: calibrated; head roll/pitch drive the current mode.
* ``switching``: a head shake was detected; all zero until ``set_mode()``,
  ``start()``, ``stop()``, ``cancel_switch()`` or the switch timeout.
* ``stopped``: after ``stop()``.  All zero until ``start()``.
* ``stale``: active, but the newest valid sample is older than the stale
  timeout on the host clock (or there is none).  All zero.
* ``fault``: active, but the newest sample was invalid (sensor-fault flag,
  NaN, an impossible angle or a quaternion whose norm is not 1).  All zero;
  recovers with the next valid sample.
"""

from __future__ import annotations

import logging
import math
import statistics
from collections import deque
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Mapping, NamedTuple

from .errors import ConfigError
from .orientation import Mounting, wrap180
from .profiles import ACTUATORS, MODES, STRETCH_LIMITS, Profile, ProfileSpec, load_profile
from .protocol import QUAT_SCALE, TIME_MOD
from .shake import ShakeDetector

if TYPE_CHECKING:
    from .protocol import Frame

log = logging.getLogger(__name__)

__all__ = ["Calibration", "Command", "Sample", "Teleop", "STATES", "ZERO"]

#: A host time earlier than the newest one by more than this is refused (s, T3).
CLOCK_EPS_S = 1e-3
#: Sample-clock steps are compared with stale_s to within this (s): millisecond
#: device times as floats differ from their exact values by far less (T5).
_STEP_EPS_S = 1e-9

STATES = ("idle", "calibrating", "active", "switching", "stopped", "stale", "fault")

#: All actuators at rest.
ZERO: Mapping[str, float] = MappingProxyType({a: 0.0 for a in ACTUATORS})

_HALF_TIME_MOD = TIME_MOD >> 1


@dataclass(frozen=True)
class Sample:
    """One head pose: time in seconds, angles in degrees (docs/orientation.md).

    ``roll`` + = head tilted right, ``pitch`` + = head forward/down, ``yaw`` =
    heading (clockwise +).  ``valid=False`` marks a sample the hat flagged
    (sensor fault) or that failed a check; it never becomes motion.  ``seq``
    is the frame's sequence number when the sample came from a frame.
    """

    t: float
    roll: float
    pitch: float
    yaw: float
    valid: bool = True
    seq: int | None = None


@dataclass(frozen=True)
class Command:
    """What the robot should do now.

    ``velocities`` maps every actuator of :data:`hatlink.profiles.ACTUATORS`
    to a speed: base_translate m/s (+ forward), base_rotate rad/s (+ left),
    lift m/s (+ up), arm m/s (+ extend), wrist_yaw rad/s (+ left),
    wrist_pitch rad/s (+ up), gripper rad/s (+ open).  ``t`` is the host time
    (s) the command was computed for; ``shake`` is True on the command of
    the sample where a head shake was recognised.
    """

    mode: str
    state: str
    velocities: Mapping[str, float] = field(default_factory=lambda: ZERO)
    t: float = 0.0
    shake: bool = False

    @property
    def moving(self) -> bool:
        """True when any velocity is non-zero."""
        return any(v != 0.0 for v in self.velocities.values())


@dataclass(frozen=True)
class Calibration:
    """A zero pose and where it came from.

    ``pitch_deg``/``roll_deg``: the zero; ``t_s``: host time it was taken;
    ``first_seq``/``last_seq``: sequence numbers of the first and last frame
    of the window (None for samples without ``seq``); ``n``: samples in the
    window; ``serial``: 1, 2, … per Teleop; ``rearm``: taken to resume
    after a gap (T8) rather than on ``start()``.
    """

    pitch_deg: float
    roll_deg: float
    t_s: float
    first_seq: int | None
    last_seq: int | None
    n: int
    serial: int
    rearm: bool = False


class _Held(NamedTuple):
    """An accepted valid sample and its receipt time on the host clock (s)."""

    s: Sample
    r: float


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ConfigError(f"mode {mode!r} is not one of {', '.join(MODES)}")
    return mode


def _finite(x: float | None) -> bool:
    return x is not None and x == x and abs(x) != math.inf


class Teleop:
    """Turns head samples into velocity Commands for one mode at a time.

    ``profile`` is a :class:`~hatlink.profiles.Profile`, a built-in name
    (``"paper"``, ``"study"``), a user profile name or a TOML path; None
    means ``"paper"``.  Every profile is checked as a TOML file would be
    (:class:`~hatlink.errors.ConfigError` naming the field).  Outputs are
    clamped to the profile's speeds and to
    :data:`~hatlink.profiles.STRETCH_LIMITS`; a non-finite value gives 0.
    """

    def __init__(self, profile: ProfileSpec = None, *, mode: str = "drive") -> None:
        # load_profile checks every field, also of a Profile made in code
        # (Profile.check(): ConfigError naming the field and its range).
        p: Profile = load_profile(profile)
        self.profile = p
        self.mounting = Mounting(*p.mounting_deg)
        self._stale = p.stale_s
        self._limits = {a: min(abs(p.speeds[a]), STRETCH_LIMITS[a]) for a in ACTUATORS}
        self._mode = _check_mode(mode)
        self._phase = "idle"  # idle | calibrating | active | switching | stopped
        self._rearm = False  # calibrating to resume after a gap (T8), not after start()
        #: host time by which a calibration begun by start() must be done (T10), or None
        self._cal_deadline: float | None = None
        self.calibration_failures = 0  #: start()s whose window did not fill in time (T10)
        self._before_switch = "idle"
        self._switch_t: float | None = None
        #: H, the newest host time given (T3); None before the first
        self._host: float | None = None
        #: contiguous accepted valid samples since the latest gap or fault (T7, T10)
        # (the window mode holds up to window_s at the protocol's top rate of 100 Hz)
        keep = max(p.average_samples, p.calibration_samples, int(p.calibration_window_s * 100.0) + 16)
        self._hist: deque[_Held] = deque(maxlen=keep)
        self._avg_n = p.average_samples
        self._prev: _Held | None = None  #: the newest accepted valid sample
        #: steps between consecutive samples in sequence (s), for the observed rate
        self._steps: deque[float] = deque(maxlen=64)
        self._fault = False
        self._zero_pitch = 0.0
        self._zero_roll = 0.0
        self._calibration: Calibration | None = None
        self._shake = ShakeDetector() if p.shake_enabled else None
        self._out: dict[str, float] = dict(ZERO)  #: the previous output, for the ramp
        self._out_t: float | None = None
        # update_frame's unwrapped device clock (T2)
        self._dev_ms: int | None = None
        self._dev_total_ms = 0  # the hat clock unwrapped (ms)
        self.shakes = 0  #: head shakes recognised so far
        self.gaps = 0  #: gaps in the samples seen so far (T5)

    # -- public state -----------------------------------------------------------------
    @property
    def mode(self) -> str:
        """The current mode (one of :data:`~hatlink.profiles.MODES`)."""
        return self._mode

    @property
    def state(self) -> str:
        """The state a command computed now would carry (staleness is judged per command)."""
        if self._phase == "active":
            if self._fault:
                return "fault"
            if self._host is None or self._stale_at(self._host):
                return "stale"  # T9, as a command at H would say
        return self._phase

    @property
    def started(self) -> bool:
        """True while a ``start()`` is in force: ``active`` (also when ``stale``
        or ``fault``) or ``calibrating``, or ``switching`` from one of those;
        False when ``idle`` or ``stopped`` (or switching from them).

        What a switch input's start-or-pause follows (a cancelled switch
        stops exactly the started robot, as :meth:`cancel_switch` says).
        """
        phase = self._before_switch if self._phase == "switching" else self._phase
        return phase in ("active", "calibrating")

    @property
    def zero(self) -> tuple[float, float]:
        """Calibrated neutral (pitch, roll) in degrees."""
        return (self._zero_pitch, self._zero_roll)

    @property
    def calibration(self) -> Calibration | None:
        """The calibration of the current zero, or None before the first."""
        return self._calibration

    @property
    def last_shake_swing_deg(self) -> float:
        """The largest yaw swing of the latest head shake recognised (degrees; 0 before any)."""
        return self._shake.last_swing_deg if self._shake is not None else 0.0

    @property
    def host_time(self) -> float | None:
        """H: the newest host time Teleop was given (s), or None."""
        return self._host

    # -- control ----------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        """Choose the mode.  Ends a switch: back to the state before it."""
        self._mode = _check_mode(mode)
        if self._phase == "switching":
            self._phase = self._before_switch
        self._reset_ramp()

    def start(self, now_s: float | None = None) -> None:
        """Calibrate, then go active (T10).

        The zero is the mean pitch and roll of the calibration window: the
        newest contiguous valid samples (none from before the latest gap or
        fault), which must be fresh at ``max(H, now_s)``.  If the window is
        not full yet the state is ``calibrating`` (all zero) until it is.
        """
        self._advance(now_s)
        self._rearm = False
        self._reset_ramp()
        self._cal_deadline = None
        if self._calibrate():
            self._phase = "active"
        else:
            self._phase = "calibrating"
            if self._host is not None:
                self._cal_deadline = self._host + self.profile.calibration_window_s + self._stale

    def stop(self) -> None:
        """Stop all motion until the next ``start()``."""
        self._phase = "stopped"
        self._rearm = False
        self._cal_deadline = None
        self._reset_ramp()

    def begin_switch(self, now_s: float | None = None) -> None:
        """Enter ``switching`` (what a detected head shake does).

        The switch timeout counts on the host clock from ``max(H, now_s)``
        (T11).
        """
        self._advance(now_s)
        if self._phase != "switching":
            # "calibrating" comes back as "calibrating": never active without a zero pose.
            self._before_switch = self._phase
        self._phase = "switching"
        self._switch_t = self._host
        self._reset_ramp()

    def cancel_switch(self) -> None:
        """Leave ``switching`` without a result ("repeat", nothing heard): stopped in the same mode.

        A robot that was started (``active``, or ``calibrating`` after
        ``start()`` or a gap) is now ``stopped`` until the user acts again
        (a new ``start()``); ``idle`` and ``stopped`` stay as they were (T11).
        """
        if self._phase == "switching":
            before = self._before_switch
            if self.started:
                self.stop()
            else:
                self._phase = before
                self._reset_ramp()

    # -- input ------------------------------------------------------------------------
    def update(self, sample: Sample, now_s: float | None = None) -> Command:
        """Feed one sample received at host time ``now_s``; returns the command for then.

        Without ``now_s`` the sample's own time stands in for its receipt
        time, but moves the host clock forward by at most ``stale_s`` (T4).
        A late, out-of-order or duplicate sample is ignored (T5); a sample
        after a gap restarts everything computed from samples (T7) and, if
        Teleop was active, makes it re-arm (T8).
        """
        stale = self._stale
        t = sample.t
        h = self._host
        if now_s is not None:
            if not _finite(now_s) or (h is not None and now_s < h - CLOCK_EPS_S):
                return self._zero_command(now_s)  # T3: the host clock never goes back
            r = now_s if h is None or now_s > h else h
        elif not _finite(t):
            r = h if h is not None else math.nan
        elif h is None:
            r = t
        else:
            if t < h - stale:
                if sample.valid and _plausible(sample):
                    return self._command(h, False)  # T5: late, refreshes nothing
                r = h  # T6: an invalid sample is a fault whatever its time
            else:
                r = min(max(t, h), h + stale)  # T4
        if r == r:
            self._host = r
        shake = False
        if sample.valid and _plausible(sample):
            prev = self._prev
            if prev is not None:
                dt = t - prev.s.t
                if -stale - _STEP_EPS_S <= dt <= 0.0:
                    return self._command(r, False)  # T5: out of order or duplicate
                # (without now_s the receipt time comes from t, so only t can show a gap)
                if dt > stale + _STEP_EPS_S or dt < -stale - _STEP_EPS_S or (now_s is not None and r - prev.r > stale):
                    self._gap(dt, r - prev.r)
                else:
                    self._steps.append(dt)
            held = _Held(sample, r)
            self._prev = held
            self._fault = False
            self._hist.append(held)
            if self._shake is not None and self._shake.update(t, sample.yaw, sample.pitch, sample.roll):
                shake = True
                self.shakes += 1
                self.begin_switch()
        else:
            # T6: never average or calibrate across a fault.
            self._fault = True
            self._hist.clear()
            self._reset_ramp()
        if self._phase == "calibrating" and not self._calibration_late() and self._calibrate():
            self._phase = "active"
        return self._command(self._host if self._host is not None else r, shake)

    def update_frame(self, frame: "Frame", now_s: float) -> Command:
        """Feed a decoded :class:`hatlink.protocol.Frame` received at host time ``now_s``.

        The sample time is the hat's clock (``device_ms``, unwrapped; T2).
        Applies the profile's mounting; a sensor-fault flag or a quaternion
        whose norm is off 1 by more than ``safety.quat_norm_tol`` makes an
        invalid sample.
        """
        ms = frame.device_ms
        if self._dev_ms is None:
            self._dev_total_ms = ms
        else:
            # unwrapped in whole milliseconds: one device time is always the same float
            self._dev_total_ms += (ms - self._dev_ms + _HALF_TIME_MOD) % TIME_MOD - _HALF_TIME_MOD
        self._dev_ms = ms
        return self.update(self.sample_from_frame(frame, self._dev_total_ms / 1000.0), now_s)

    def usable(self, frame: "Frame") -> bool:
        """Whether ``frame`` gives a valid sample under this profile (what a calibration takes)."""
        return self.sample_from_frame(frame, 0.0).valid

    def sample_from_frame(self, frame: "Frame", t_s: float) -> Sample:
        """The Sample a Frame gives under this profile at time ``t_s`` (invalid if flagged or bad)."""
        # Frame.quat_norm: the one definition, the safety gate judges frames by it too
        if frame.sensor_fault or abs(frame.quat_norm - 1.0) > self.profile.quat_norm_tol:
            return Sample(t_s, math.nan, math.nan, math.nan, False, frame.seq)
        w, x, y, z = frame.qw * QUAT_SCALE, frame.qx * QUAT_SCALE, frame.qy * QUAT_SCALE, frame.qz * QUAT_SCALE
        ang = self.mounting.head_angles(w, x, y, z)
        if ang is None:
            return Sample(t_s, math.nan, math.nan, math.nan, False, frame.seq)
        yaw, pitch, roll = ang
        return Sample(t_s, roll, pitch, yaw, True, frame.seq)

    def tick(self, now_s: float) -> Command:
        """The command for host time ``now_s`` (call at the robot's command rate).

        A NaN or infinite ``now_s``, or one earlier than the newest host time
        by more than 1 ms, gives zero (T3).  Once the newest valid sample is
        older than the stale timeout the command is zero (T9).
        """
        if not _finite(now_s) or (self._host is not None and now_s < self._host - CLOCK_EPS_S):
            return self._zero_command(now_s)
        self._advance(now_s)
        assert self._host is not None  # set by _advance from a finite now_s
        return self._command(self._host, False)

    # -- internals --------------------------------------------------------------------
    def _advance(self, now_s: float | None) -> None:
        """Move H forward to ``now_s`` (never back, never to a non-finite time)."""
        if _finite(now_s) and (self._host is None or now_s > self._host):  # type: ignore[operator]
            self._host = now_s

    def _zero_command(self, now_s: float) -> Command:
        """All zero, for a call whose host time is refused (T3)."""
        self._reset_ramp()
        state = self.state
        return Command(self._mode, "stale" if state == "active" else state, ZERO, now_s, False)

    def _reset_ramp(self) -> None:
        # After any zeroing, the acceleration limit starts again from rest (T13).
        self._out = dict(ZERO)
        self._out_t = None

    def _gap(self, dt_sample: float, dt_host: float) -> None:
        """A gap in the samples: forget everything computed from them (T7), re-arm (T8)."""
        self.gaps += 1
        log.info("gap in the samples (sample clock %+.3f s, host clock %+.3f s): restarting", dt_sample, dt_host)
        self._hist.clear()
        self._steps.clear()
        self._reset_ramp()
        if self._shake is not None:
            self._shake.reset()
        if self._phase == "active":
            self._phase = "calibrating"
            self._rearm = True
        elif self._phase == "switching" and self._before_switch == "active":
            self._before_switch = "calibrating"
            self._rearm = True

    def _calibration_late(self) -> bool:
        """T10: a start() whose window did not fill in time has failed: stop, ask again.

        The pose the user chose is the one around the moment they said
        "start"; samples from later (after a stall, say) may already be a tilt.
        """
        d = self._cal_deadline
        if d is None or self._rearm or self._host is None or self._host <= d:
            return False
        self._cal_deadline = None
        self._phase = "stopped"
        self.calibration_failures += 1
        log.warning("calibration failed: no full window of fresh samples within %.2f s of start(); say start again",
                    self.profile.calibration_window_s + self._stale)
        return True

    def _calibrate(self) -> bool:
        """Take the zero from a full window of fresh contiguous samples (T10, T8).

        Window mode: the samples of the last ``calibration.window_s`` must
        span the window (less one sample period) and number at least 3 and
        60 % of the samples the observed rate gives.  Sample-count mode
        (``calibration.samples`` > 0): the last N samples.  When re-arming
        after a gap, every sample of the window must be at neutral by the
        current zero.
        """
        h = self._hist
        if not h or self._fault or self._host is None or self._host - h[-1].r > self._stale:
            return False
        p = self.profile
        if p.calibration_samples > 0:
            if len(h) < p.calibration_samples:
                return False
            pts = [held.s for held in list(h)[-p.calibration_samples :]]
        else:
            w = p.calibration_window_s
            t_end = h[-1].s.t
            pts = []
            for held in reversed(h):
                if held.s.t <= t_end - w:
                    break
                pts.append(held.s)
            pts.reverse()
            if len(pts) < 3 or not self._steps:
                return False
            # The sample period observed: the median step between samples in
            # sequence (lost samples inside the window must not lower the bar).
            period = statistics.median(self._steps)
            if period <= 0.0 or pts[-1].t - pts[0].t < w - period - 1e-9 or len(pts) < 0.6 * w / period:
                return False
        if self._rearm:
            # Re-arming: the window confirms the head is back at neutral by the
            # zero the user chose at start(); the zero itself is kept (T8).
            zp, zr = self._zero_pitch, self._zero_roll
            for s in pts:
                if p.pitch.velocity_scalar(s.pitch - zp, 1.0) != 0.0 or p.roll.velocity_scalar(s.roll - zr, 1.0) != 0.0:
                    return False
        else:
            self._zero_pitch = _mean_angle([s.pitch for s in pts])
            self._zero_roll = _mean_angle([s.roll for s in pts])
        serial = self._calibration.serial + 1 if self._calibration is not None else 1
        self._calibration = Calibration(
            self._zero_pitch, self._zero_roll, self._host, pts[0].seq, pts[-1].seq, len(pts), serial, self._rearm
        )
        log.info(
            "%s: zero pitch %.1f°, roll %.1f° from %d samples",
            "re-armed after a gap" if self._rearm else "calibrated", self._zero_pitch, self._zero_roll, len(pts),
        )
        self._rearm = False
        self._cal_deadline = None
        return True

    def _command(self, now: float, shake: bool) -> Command:
        if self._phase == "calibrating":
            self._calibration_late()
        phase = self._phase
        if phase == "switching":
            if self._switch_t is None:
                self._switch_t = now  # switching began before any host time was known
            elif now - self._switch_t > self.profile.switch_timeout_s:  # T11: host clock only
                log.info("mode switch timed out after %.1f s: stopped in %s until the user acts again",
                         self.profile.switch_timeout_s, self._mode)
                self.cancel_switch()
                phase = self._phase
        if phase != "active":
            self._reset_ramp()
            return Command(self._mode, phase, ZERO, now, shake)
        if self._fault:
            self._reset_ramp()
            return Command(self._mode, "fault", ZERO, now, shake)
        if self._stale_at(now):  # T9
            self._reset_ramp()
            return Command(self._mode, "stale", ZERO, now, shake)
        vel = self._ramp(self._velocities(), now)
        return Command(self._mode, "active", MappingProxyType(vel), now, shake)

    def _stale_at(self, now: float) -> bool:
        """T9: no valid sample to drive by, or the newest is older than stale_s at host time ``now``."""
        prev = self._prev
        return prev is None or not self._hist or now - prev.r > self._stale

    def _velocities(self) -> dict[str, float]:
        p = self.profile
        h = self._hist
        n = min(self._avg_n, len(h))
        if n == 1:
            s = h[-1].s
            pitch, roll = s.pitch, s.roll
        else:
            pts = [h[-i].s for i in range(1, n + 1)]
            pitch = _mean_angle([s.pitch for s in pts])
            roll = _mean_angle([s.roll for s in pts])
        dp = wrap180(pitch - self._zero_pitch)
        dr = wrap180(roll - self._zero_roll)
        maps = p.modes[self._mode]
        mp, mr = maps["pitch"], maps["roll"]
        use_p = mp.actuator is not None
        use_r = mr.actuator is not None
        if p.combine == "dominant" and use_p and use_r:
            if p.dominance == "raw":
                roll_wins = abs(roll) > abs(pitch)
            else:
                roll_wins = abs(dr) > abs(dp)
            use_p, use_r = not roll_wins, roll_wins
        out = dict(ZERO)
        lims = self._limits
        if use_p:
            a = mp.actuator
            assert a is not None  # use_p is only set with an actuator
            out[a] = _clamp(out[a] + mp.sign * p.pitch.velocity_scalar(dp, lims[a]), lims[a])
        if use_r:
            a = mr.actuator
            assert a is not None  # use_r is only set with an actuator
            out[a] = _clamp(out[a] + mr.sign * p.roll.velocity_scalar(dr, lims[a]), lims[a])
        # the other actuators are exactly 0.0 (from ZERO)
        return out

    def _ramp(self, vel: dict[str, float], now: float) -> dict[str, float]:
        """T13: rise at most limit / ramp_s per second of host time since the last output."""
        ramp = self.profile.ramp_s
        prev_t = self._out_t
        self._out_t = now
        if ramp <= 0.0:
            self._out = vel
            return vel
        dt = 0.0 if prev_t is None else max(0.0, now - prev_t)
        out = {}
        for a, v in vel.items():
            pv = self._out.get(a, 0.0)
            if v == 0.0 or (pv != 0.0 and (v > 0.0) != (pv > 0.0)):
                out[a] = 0.0  # stopping is immediate; a reversal stops first
            elif abs(v) <= abs(pv):
                out[a] = v  # slowing down is immediate
            else:
                step = self._limits[a] / ramp * dt
                out[a] = min(v, pv + step) if v > 0.0 else max(v, pv - step)
        self._out = out
        return out


def _clamp(v: float, lim: float) -> float:
    """``v`` clamped to ±``lim`` (and to the Stretch limits); NaN or inf gives 0.0 (T12)."""
    if not (math.isfinite(v) and math.isfinite(lim)):
        return 0.0
    return max(-lim, min(lim, v))


def _mean_angle(values: "list[float]") -> float:
    """Mean of angles in degrees, taken around the last one (wrap-aware)."""
    ref = values[-1]
    return wrap180(ref + sum(wrap180(v - ref) for v in values) / len(values))


def _plausible(s: Sample) -> bool:
    r, p, y, t = s.roll, s.pitch, s.yaw, s.t
    # NaN fails every comparison, so these also reject NaN and inf (T6).
    return (-180.0 <= r <= 180.0) and (-90.0 <= p <= 90.0) and (-360.0 <= y <= 360.0) and (t == t) and abs(t) != math.inf
