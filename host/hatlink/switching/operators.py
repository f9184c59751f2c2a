"""Operators: the source of the user's decisions (a script, a recording, a cycling rule).

An :class:`Operator` is told when a head shake opened mode switching
(:meth:`Operator.on_shake`) and gives back timed actions
(:meth:`Operator.actions_due`).  The session applies them to Teleop and to
the safety gate (``hatlink.session``).  An operator whose choice depends on
what the robot is doing (the gesture's start-or-pause, the clicker's next
mode) reads it from Teleop through a :class:`RobotView` the session attaches
(:func:`attach_robot`), never from a memory of its own decisions: Teleop also
stops by itself (a failed calibration, a switch timeout) and other inputs
decide too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Protocol, Tuple

from ..errors import ConfigError
from ..profiles import MODES, next_mode

if TYPE_CHECKING:
    from ..protocol import Frame

#: What an operator can decide: start (calibrate, then move), stop, a mode,
#: cancel (nothing recognised: leave switching without a new mode), or switch
#: (open mode switching at once, as a head shake does: nothing moves until a
#: result).
ACTIONS = ("start", "stop", "mode", "cancel", "switch")

#: (session time in s, action, mode or None)
Action = Tuple[float, str, "str | None"]


class Operator(Protocol):
    """The source of the user's decisions (speech, a clicker, a script, a recording)."""

    def actions_due(self, t_s: float) -> list[Action]:
        """Actions with time ≤ ``t_s`` not given yet: (t_s, action, mode).

        ``action`` is one of :data:`ACTIONS`; ``mode`` is set for ``"mode"``.
        """
        ...

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        """A head shake was recognised at ``t_s`` (mode switching is open);
        ``swing_deg``: its largest swing of yaw (degrees)."""
        ...

    def on_frame(self, t_s: float, frame: "Frame") -> None:
        """Each orientation frame, received at ``t_s`` (its ``button`` flag: the hat's switch)."""
        ...

    # Optional (not part of the protocol, so any operator still fits it):
    #   def prompt(self, t_s: float) -> str | None
    # what the switch input is waiting for at ``t_s``, in the user's words, for
    # the live views; read it with :func:`switch_prompt`.
    #   def attach(self, robot: RobotView) -> None
    # the robot's state to read when deciding (the session calls it once, with
    # its Teleop; see :func:`attach_robot`).


class RobotView(Protocol):
    """What an operator may read of the robot it decides for (:class:`hatlink.Teleop` fits it).

    Read only: an operator changes the robot through its actions alone, so
    the safety gate hears of every change.
    """

    @property
    def mode(self) -> str:
        """The mode now (one of :data:`~hatlink.profiles.MODES`)."""
        ...

    @property
    def state(self) -> str:
        """Teleop's state now (one of :data:`hatlink.teleop.STATES`)."""
        ...

    @property
    def started(self) -> bool:
        """True while a start is in force (moving, or calibrating to move), also
        under an open switch that began there; False when idle or stopped."""
        ...

    def usable(self, frame: "Frame") -> bool:
        """Whether ``frame`` is a head pose the robot would take (no sensor fault,
        a unit quaternion, a pose the mounting can read), under its profile."""
        ...


def attach_robot(operator: object, robot: RobotView) -> None:
    """Give ``operator`` the robot's state to decide by, through its optional
    ``attach(robot)`` method (operators without one need nothing)."""
    attach = getattr(operator, "attach", None)
    if attach is not None:
        attach(robot)


def switch_prompt(operator: object, t_s: float) -> str | None:
    """What ``operator`` is waiting for at session time ``t_s`` ("say a command", …),
    from its optional ``prompt(t_s)`` method; None when it has none or says nothing."""
    prompt = getattr(operator, "prompt", None)
    if prompt is None:
        return None
    text = prompt(t_s)
    return text if isinstance(text, str) and text else None


class _Queue:
    """Timed actions, handed out in time order (the base of the operators here)."""

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        """A head shake: nothing to do unless the operator listens for one."""

    def on_frame(self, t_s: float, frame: "Frame") -> None:
        """A frame: nothing to do unless the operator reads the hat's switch."""

    def prompt(self, t_s: float) -> str | None:
        """What the switch input waits for at ``t_s``, in words (None: nothing particular)."""
        return None

    def __init__(self) -> None:
        self._q: list[Action] = []

    def push(self, t: float, action: str, mode: str | None = None) -> None:
        self._q.append((t, action, mode))
        self._q.sort(key=lambda a: a[0])

    def actions_due(self, t_s: float) -> list[Action]:
        n = 0
        while n < len(self._q) and self._q[n][0] <= t_s:
            n += 1
        due, self._q = self._q[:n], self._q[n:]
        return due


class _FollowsRobot(_Queue):
    """A queue of decisions that depend on the robot's mode and whether it is started.

    Once attached (:meth:`attach`, done by the session) both are read from the
    robot at the moment of each decision.  Unattached (an operator tried on
    its own), the operator goes by the decisions it gave, as Teleop would
    take them.
    """

    def __init__(self, initial_mode: str) -> None:
        super().__init__()
        if initial_mode not in MODES:
            raise ConfigError(f"mode {initial_mode!r} is not one of {', '.join(MODES)}")
        self._robot: RobotView | None = None
        self._own_mode = initial_mode  # read only while unattached
        self._own_started = False

    def attach(self, robot: RobotView) -> None:
        """Read the mode and the started state from ``robot`` from now on
        (the operator's own memory of its decisions is no longer kept)."""
        self._robot = robot

    @property
    def mode(self) -> str:
        """The robot's mode (unattached: the latest mode this operator chose)."""
        return self._robot.mode if self._robot is not None else self._own_mode

    @property
    def started(self) -> bool:
        """Whether the robot is started (see :attr:`RobotView.started`; unattached:
        whether this operator's latest start was not followed by a stop or a cancel)."""
        return self._robot.started if self._robot is not None else self._own_started

    def push(self, t: float, action: str, mode: str | None = None) -> None:
        super().push(t, action, mode)
        if self._robot is not None:
            return  # attached: the robot's own state is read, never this memory
        if action == "start":
            self._own_started = True
        elif action in ("stop", "cancel"):
            self._own_started = False
        elif action == "mode" and mode is not None:
            self._own_mode = mode


class ScriptRequests:
    """A script's mode requests, each answered once: which one a recognised shake is.

    A shake that begins at most ``match_window_s`` after a request's time
    (or 0.5 s before it) is that request's shake (the earliest one not yet
    used).  Used by :class:`ScriptedOperator` and the spoken script
    (:mod:`hatlink.switching.spoken_script`).
    """

    def __init__(self, requests: Iterable[Any], match_window_s: float = 3.0) -> None:
        self.requests = sorted(requests, key=lambda r: r.t_s)
        self.match_window_s = float(match_window_s)
        self.used: set[int] = set()

    def match(self, t_s: float) -> Any | None:
        """The request a shake at ``t_s`` answers (marked used), or None."""
        for i, r in enumerate(self.requests):
            if i not in self.used and r.t_s - 0.5 <= t_s <= r.t_s + self.match_window_s:
                self.used.add(i)
                return r
        return None

    @property
    def missed(self) -> list[Any]:
        """Requests no shake answered."""
        return [r for i, r in enumerate(self.requests) if i not in self.used]


class ScriptedOperator(_Queue):
    """Speech stand-in for a scripted session.

    Says "start" at ``start_s``; after each recognised shake answers, after
    ``speech_delay_s``, with the mode of the scripted request whose shake
    began at most ``match_window_s`` before (each request once).  A shake
    with no request nearby gets "cancel" (like a recogniser hearing nothing
    it knows).
    """

    def __init__(
        self,
        start_s: float | None,
        requests: Iterable[Any] = (),
        *,
        speech_delay_s: float = 0.8,
        match_window_s: float = 3.0,
    ) -> None:
        super().__init__()
        self.script = ScriptRequests(requests, match_window_s)
        self.requests = self.script.requests
        self.speech_delay_s = speech_delay_s
        self.unmatched_shakes: list[float] = []
        if start_s is not None:
            self.push(start_s, "start")

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        r = self.script.match(t_s)
        if r is not None:
            self.push(t_s + self.speech_delay_s, "mode", r.mode)
            return
        self.unmatched_shakes.append(t_s)
        self.push(t_s + self.speech_delay_s, "cancel")

    def prompt(self, t_s: float) -> str | None:
        """The script's next decision, in words."""
        if not self._q:
            return "scripted: a head shake asks for the next scripted mode"
        at, action, mode = self._q[0]
        what = f"switch to {mode}" if action == "mode" else action
        return f"scripted: {what} at {at:.1f} s"

    @property
    def missed_requests(self) -> list[Any]:
        """Scripted requests whose shake was not recognised."""
        return self.script.missed


class RecordedOperator(_Queue):
    """Replays the ``teleop`` decisions stored in a capture."""

    def __init__(self, actions: Iterable[Action]) -> None:
        super().__init__()
        for t, a, m in actions:
            self.push(t, a, m)


class CyclingOperator(_Queue):
    """For a capture without decisions: start at ``start_s``, each shake → the next mode.

    ``after_first_frame``: ``start_s`` counts from the first usable frame (no
    sensor fault, a unit quaternion: as the attached robot judges it, under
    the session's profile; unattached, under the default profile) instead of
    from session time 0, so a hat that boots late, or a robot that takes
    seconds to open, does not put the start before there is anything to
    calibrate on.
    """

    def __init__(self, start_s: float, initial_mode: str = "drive", speech_delay_s: float = 0.8,
                 *, after_first_frame: bool = False) -> None:
        super().__init__()
        self.start_s = start_s
        self._waiting_for_frame = after_first_frame
        if not after_first_frame:
            self.push(start_s, "start")
        self._mode = initial_mode
        self.speech_delay_s = speech_delay_s
        self._robot: RobotView | None = None

    def attach(self, robot: RobotView) -> None:
        """Judge the first usable frame as ``robot`` does (the session's Teleop, its profile)."""
        self._robot = robot

    def on_frame(self, t_s: float, frame: "Frame") -> None:
        if not self._waiting_for_frame:
            return
        if self._robot is None:
            from ..teleop import Teleop

            self._robot = Teleop()  # used alone: the default profile's judgement
        if self._robot.usable(frame):
            self._waiting_for_frame = False
            self.push(t_s + self.start_s, "start")

    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        self._mode = next_mode(self._mode)
        self.push(t_s + self.speech_delay_s, "mode", self._mode)

    def prompt(self, t_s: float) -> str | None:
        """Which mode the next shake selects."""
        if self._waiting_for_frame:
            return "waiting for the hat's first usable frame, then start"
        nxt = next_mode(self._mode)
        return f"shake your head: next mode ({nxt})"
