"""A clicker, a key or the hat's switch (button, sip/puff) as the switch input.

For users who cannot use speech: presses are read into gestures within a
window (HAT2 used 1.5 s), and each gesture is a decision.

:class:`ClickInterpreter` is the pure part: presses and releases with their
times in, gestures out — ``single``, ``double``, ``triple`` (three or more
presses, each released, within ``window_s`` of the first) and ``hold`` (one
press held for ``hold_s``).  A gesture is known when the window has passed
with no further press, or at once when a press has been held ``hold_s``.

:class:`ClickerOperator` turns gestures into decisions (docs/switching.md):

=========  ===========================================================
any press  opens switching at once: the robot stops while the clicks are counted
single     stop (and stay stopped)
double     the next mode (drive → arm → wrist → gripper → drive), moving
           again if the robot was started (a stopped robot stays stopped)
triple     the previous mode, likewise
hold       start: calibrate on the pose held while holding, then move
=========  ===========================================================

So the quickest gesture, one press, always stops the robot, and nothing
starts it but a deliberate hold.  Each decision is fixed by its gesture; the
next and previous mode are counted from the robot's mode at the moment
(read from Teleop once the session has attached it), so a mode another
input chose is not undone.  Presses come from the hat's switch (the
``button`` flag of each frame, debounced on the hat) and from
:meth:`ClickerOperator.press` (a key or a USB clicker, from any thread).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import ConfigError
from ..profiles import next_mode
from .operators import Action, _FollowsRobot

if TYPE_CHECKING:
    from ..protocol import Frame

log = logging.getLogger(__name__)

__all__ = ["ClickInterpreter", "ClickerOperator", "GESTURES", "Gesture"]

GESTURES = ("single", "double", "triple", "hold")


@dataclass(frozen=True)
class Gesture:
    """A recognised gesture: ``kind`` (one of :data:`GESTURES`), when its first
    press began and when it was recognised (session seconds)."""

    kind: str
    t_first_s: float
    t_s: float


class ClickInterpreter:
    """Presses and releases in, gestures out (see the module docstring).

    ``window_s``: from the first press, how long further presses count
    (default 1.5 s, as HAT2); ``hold_s``: a press held this long is a hold
    (default 1.0 s, shorter than the window so a hold never waits for it).
    Times are seconds on one clock and must not go back.
    """

    def __init__(self, window_s: float = 1.5, hold_s: float = 1.0) -> None:
        if not (0.2 <= window_s <= 5.0):
            raise ConfigError(f"click window {window_s!r} s: give 0.2 to 5 seconds (HAT2 used 1.5)")
        if not (0.3 <= hold_s <= 5.0):
            raise ConfigError(f"hold time {hold_s!r} s: give 0.3 to 5 seconds")
        self.window_s = window_s
        self.hold_s = hold_s
        self._first: float | None = None  # first press of the gesture being counted
        self._presses = 0
        self._down_since: float | None = None
        self._held = False  # the press now down already made a hold
        self._t = float("-inf")

    @property
    def counting(self) -> bool:
        """True while a gesture has begun and is not yet known."""
        return self._first is not None

    @property
    def presses(self) -> int:
        """Presses of the gesture being counted so far."""
        return self._presses

    def press(self, t_s: float) -> list[Gesture]:
        """The switch went down at ``t_s``."""
        out = self.update(t_s)
        if self._down_since is not None:
            return out  # already down (a repeated report)
        self._down_since = t_s
        self._held = False
        if self._first is None:
            self._first = t_s
            self._presses = 0
        self._presses += 1
        return out

    def release(self, t_s: float) -> list[Gesture]:
        """The switch came up at ``t_s``."""
        out = self.update(t_s)
        self._down_since = None
        if self._held:  # the hold was reported; its release ends it
            self._held = False
            self._first = None
            self._presses = 0
        return out

    def click(self, t_s: float) -> list[Gesture]:
        """A press and release at once (a key, a clicker that sends key events)."""
        return self.press(t_s) + self.release(t_s)

    def update(self, t_s: float) -> list[Gesture]:
        """What is known by ``t_s`` (call it now and then, e.g. at each frame)."""
        if t_s < self._t:
            t_s = self._t
        self._t = t_s
        first = self._first
        if first is None:
            return []
        down = self._down_since
        if down is not None and not self._held and t_s - down >= self.hold_s:
            self._held = True
            self._presses = 0
            return [Gesture("hold", first, t_s)]
        if down is None and t_s - first >= self.window_s:
            n = self._presses
            self._first = None
            self._presses = 0
            kind = "single" if n == 1 else "double" if n == 2 else "triple"
            return [Gesture(kind, first, t_s)]
        return []


class ClickerOperator(_FollowsRobot):
    """Decisions from clicks (the table in the module docstring).

    ``initial_mode``: the mode the session starts in (for next/previous;
    once a session has attached the robot, :attr:`mode` is the robot's).
    ``use_hat_switch``: read the ``button`` flag of every frame (the hat's
    switch input).  :meth:`press` is for keys and USB clickers and may be
    called from any thread; it takes effect at the session's next frame or
    tick.
    """

    def __init__(
        self,
        initial_mode: str = "drive",
        *,
        window_s: float = 1.5,
        hold_s: float = 1.0,
        use_hat_switch: bool = True,
    ) -> None:
        super().__init__(initial_mode)
        self.clicks = ClickInterpreter(window_s, hold_s)
        self.use_hat_switch = use_hat_switch
        self.gestures: list[Gesture] = []
        self._switch_down = False
        self._keys = 0  # key clicks waiting (from another thread)
        self._lock = threading.Lock()

    def press(self) -> None:
        """One click of a key or clicker (thread-safe)."""
        with self._lock:
            self._keys += 1

    def on_frame(self, t_s: float, frame: "Frame") -> None:
        if self.use_hat_switch:
            down = bool(frame.button)
            if down != self._switch_down:
                self._switch_down = down
                self._take(self.clicks.press(t_s) if down else self.clicks.release(t_s), t_s, opened=down)
        self._poll(t_s)

    def actions_due(self, t_s: float) -> list[Action]:
        self._poll(t_s)
        return super().actions_due(t_s)

    def prompt(self, t_s: float) -> str | None:
        """The gestures and what each would do now; while counting, the presses so far."""
        nxt = next_mode(self.mode)
        prev = next_mode(self.mode, -1)
        choices = f"1 stop, 2 next mode ({nxt}), 3 previous ({prev}), hold {self.clicks.hold_s:g} s: start"
        if self.clicks.counting:
            n = self.clicks.presses
            return f"counting clicks: {n} so far (robot stopped); {choices}"
        return f"click: {choices}"

    def _poll(self, t_s: float) -> None:
        with self._lock:
            n, self._keys = self._keys, 0
        for _ in range(n):
            self._take(self.clicks.press(t_s), t_s, opened=True)
            self._take(self.clicks.release(t_s), t_s, opened=False)
        self._take(self.clicks.update(t_s), t_s, opened=False)

    def _take(self, gestures: list[Gesture], t_s: float, *, opened: bool) -> None:
        if opened and self.clicks.presses == 1 and self.clicks.counting:
            self.push(t_s, "switch")  # the first press of a gesture: stop while counting
        for g in gestures:
            self.gestures.append(g)
            log.info("clicker: %s", g.kind)
            if g.kind == "single":
                self.push(g.t_s, "stop")
            elif g.kind in ("double", "triple"):
                step = 1 if g.kind == "double" else -1
                self.push(g.t_s, "mode", next_mode(self.mode, step))
            else:  # hold
                self.push(g.t_s, "start")
