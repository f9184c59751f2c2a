"""The terminal view of a :class:`~hatlink.live.state.LiveState` (rich).

:func:`render` turns one snapshot into a rich renderable:

* a header: source, profile, robot (and whether it moves anything), session time;
* mode and state, each as a word and a symbol (colour is never the only cue);
  and what the switch input is waiting for;
* roll and pitch, each on a scale against the profile's dead zone and
  saturation (and the user's comfortable limits when known), with the head's
  position marked, the tilt in degrees and what each side does in the mode;
* the gated speeds the robot was last given, as bars from the centre, with
  their values, units and percent of the limit;
* the safety gate's interventions; the link's health (last-frame age,
  frames lost, reconnects, battery, BNO055 calibration levels).

:class:`TerminalView` is what :class:`rich.live.Live` refreshes (at its own
rate, 10 Hz in ``hatlink monitor``): each refresh renders the newest
snapshot of a :class:`~hatlink.live.state.LiveStateObserver`, and says when
no new snapshot came for a while.

Scale characters (also in the legend under the bars): ``·`` dead zone
(nothing moves), ``─`` speed rising, ``┃`` saturation angle (full speed
from there on), ``━`` beyond saturation, ``╎`` a comfortable limit, ``●`` the
head (``◀``/``▶`` at an end when it is off the scale), ``│`` the zero.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any, Callable

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from .state import ActuatorView, AxisView, LiveState

if TYPE_CHECKING:
    from rich.console import Console, ConsoleOptions, RenderResult

    from ..session import Session
    from .state import LiveStateObserver

__all__ = ["REFRESH_HZ", "STATE_STYLE", "LiveMonitor", "TerminalView", "render", "speed_bar", "tilt_scale"]

#: state → (symbol, words, style); the words and symbol carry the meaning, the colour repeats it.
STATE_STYLE: dict[str, tuple[str, str, str]] = {
    "idle": ("■", "IDLE: not started", "bold white"),
    "calibrating": ("◎", "CALIBRATING: hold still", "bold cyan"),
    "active": ("▶", "ACTIVE: head tilt drives the robot", "bold green"),
    "switching": ("⇄", "SWITCHING: robot stopped", "bold magenta"),
    "stopped": ("■", "STOPPED", "bold yellow"),
    "stale": ("⚠", "STALE: no fresh head data, robot held still", "bold black on yellow"),
    "fault": ("✖", "FAULT: sensor data invalid, robot held still", "bold white on red"),
}

#: Width of a tilt scale and of a speed bar (characters).
SCALE_W = 41
BAR_HALF = 12


def _side_scale_deg(a: AxisView) -> float:
    """The scale's half-width in degrees: a margin past the widest band or limit."""
    widest = max(a.sat_pos, a.sat_neg, a.comfort_pos or 0.0, a.comfort_neg or 0.0)
    return widest * 1.25


def tilt_scale(a: AxisView, width: int = SCALE_W) -> Text:
    """One axis as a line of ``width`` characters: negative side left, positive right
    (see the module docstring for the characters)."""
    half = width // 2
    span = _side_scale_deg(a)
    per = span / half  # degrees per character

    def col(deg: float) -> int:
        return half + int(round(deg / per))

    cells: list[tuple[str, str]] = []
    for i in range(width):
        deg = (i - half) * per
        dead, sat = (a.dead_pos, a.sat_pos) if deg >= 0 else (a.dead_neg, a.sat_neg)
        m = abs(deg)
        if i == half:
            cells.append(("│", "bold"))
        elif m < dead:
            cells.append(("·", "dim"))
        elif m < sat:
            cells.append(("─", "yellow"))
        else:
            cells.append(("━", "red"))
    for sat, sign in ((a.sat_pos, 1), (a.sat_neg, -1)):
        c = col(sign * sat)
        if 0 <= c < width:
            cells[c] = ("┃", "bold red")
    for lim, sign in ((a.comfort_pos, 1), (a.comfort_neg, -1)):
        if lim is not None:
            c = col(sign * lim)
            if 0 <= c < width:
                cells[c] = ("╎", "bold cyan")
    if a.deviation_deg is not None:
        c = col(a.deviation_deg)
        if c < 0:
            cells[0] = ("◀", "bold reverse")
        elif c >= width:
            cells[-1] = ("▶", "bold reverse")
        else:
            cells[c] = ("●", "bold reverse")
    t = Text()
    for ch, style in cells:
        t.append(ch, style)
    return t


def _deg(v: float) -> float:
    """``v`` rounded to 0.1°, without a "-0.0"."""
    r = round(v, 1)
    return r if r != 0.0 else 0.0


def _tilt_words(a: AxisView, state: str = "active") -> Text:
    """The tilt in degrees and what it does now (in a state other than ``active``:
    what it would do, and that nothing moves)."""
    t = Text()
    if a.deviation_deg is None:
        t.append("no valid sample", "bold")
        return t
    t.append(f"{_deg(a.deviation_deg):+6.1f}°", "bold")
    label = a.label_now
    side = a.tilt_pos if a.deviation_deg >= 0 else a.tilt_neg
    if a.drive == 0.0:
        t.append("  in the dead zone: still", "dim")
    elif label is None:
        t.append(f"  {side}: does nothing in this mode", "dim")
    elif state != "active":
        share = "full speed" if abs(a.drive) >= 1.0 else f"{abs(a.drive) * 100:.0f} %"
        t.append(f"  {side}: would be {label} {share}; {state}, nothing moves", "dim")
    else:
        full = abs(a.drive) >= 1.0
        t.append(f"  {side} → ", "")
        t.append(label, "bold")
        t.append(f" {'FULL' if full else f'{abs(a.drive) * 100:3.0f} %'}", "bold red" if full else "yellow")
    return t


def _pair(neg: float | None, pos: float | None) -> str:
    """``±15°`` for a symmetric band, else ``-10/+20°`` (``?`` for an unknown side)."""
    if neg is not None and neg == pos:
        return f"±{neg:g}°"
    n = f"-{neg:g}" if neg is not None else "?"
    p = f"+{pos:g}" if pos is not None else "?"
    return f"{n}/{p}°"


class _AxisBlock:
    """One axis in three lines: what each side does, the scale with the tilt in words,
    the band.  The scale is as wide as the space allows (``SCALE_W`` to 61 characters)."""

    def __init__(self, a: AxisView, state: str) -> None:
        self.a = a
        self.state = state

    def __rich_console__(self, console: "Console", options: "ConsoleOptions") -> "RenderResult":
        a = self.a
        name_w = 6
        room = options.max_width - name_w
        stacked = room - 42 < 31  # narrow: the tilt in words goes under the scale
        w = max(21, min(61, room - 1 if stacked else room - 42))
        w -= 1 - w % 2  # odd: the zero sits in the middle
        neg = f"◀ {a.tilt_neg}: {a.label_neg or 'nothing'}"
        pos = f"{a.tilt_pos}: {a.label_pos or 'nothing'} ▶"
        pad = " " * name_w
        line1 = Text(a.axis.ljust(name_w), "bold")
        if len(neg) + len(pos) + 2 <= w:
            line1.append(neg + " " * (w - len(neg) - len(pos)) + pos)
        else:
            line1.append(neg + "\n" + pad + pos.rjust(w))
        line2 = Table.grid(padding=(0, 2))
        line2.add_column(width=name_w + w, no_wrap=True)
        if stacked:
            line2.add_row(Text(pad) + tilt_scale(a, w))
            line2.add_row(Text(pad) + _tilt_words(a, self.state))
        else:
            line2.add_column(ratio=1)
            line2.add_row(Text(pad) + tilt_scale(a, w), _tilt_words(a, self.state))
        band = f"dead zone {_pair(a.dead_neg, a.dead_pos)}, full speed from {_pair(a.sat_neg, a.sat_pos)}"
        if a.comfort_pos is not None or a.comfort_neg is not None:
            band += f", your limits {_pair(a.comfort_neg, a.comfort_pos)}"
        line3 = Text(pad + band, "dim")
        yield line1
        yield line2
        yield line3


def speed_bar(v: ActuatorView, half: int = BAR_HALF) -> Text:
    """A bar from the centre: left for negative speeds, right for positive; a full
    half is the limit.  ``░`` marks the empty part, ``█`` the speed."""
    n = int(round(abs(v.fraction) * half))
    if v.fraction != 0.0 and n == 0:
        n = 1  # any motion shows
    left = ("█" * n).rjust(half, "░") if v.fraction < 0 else "░" * half
    right = ("█" * n).ljust(half, "░") if v.fraction > 0 else "░" * half
    t = Text()
    t.append(left, "bold green" if v.fraction < 0 else "dim")
    t.append("│", "bold")
    t.append(right, "bold green" if v.fraction > 0 else "dim")
    return t


def _speeds(s: LiveState) -> Table:
    used = {a.actuator for a in (s.pitch, s.roll) if a.actuator is not None}
    tbl = Table.grid(padding=(0, 1))
    for _ in range(5):
        tbl.add_column()
    for v in s.actuators:
        if v.name not in used and v.velocity == 0.0:
            continue
        what = v.label or "still"
        pct = f"{v.fraction * 100:+4.0f} %"
        tbl.add_row(
            Text(v.name, "bold"),
            speed_bar(v),
            Text(f"{v.velocity:+.3f} {v.unit}", "bold" if v.velocity else "dim"),
            Text(pct + (" FULL" if abs(v.fraction) >= 1.0 else "")),
            Text(what, "bold" if v.label else "dim"),
        )
    return tbl


def _header(s: LiveState) -> Text:
    t = Text()
    t.append("hatlink ", "bold")
    t.append(f"{s.source or 'frames fed by hand'}  ·  profile {s.profile}")
    if s.range_calibrated:
        t.append(" (your range)")
    t.append(f"  ·  robot {s.robot}")
    if not s.moves_robot:
        t.append(" (moves nothing)", "bold")
    t.append(f"  ·  t {s.t_s:.1f} s")
    return t


def _mode_state(s: LiveState) -> Text:
    sym, words, style = STATE_STYLE.get(s.state, ("?", s.state.upper(), "bold"))
    t = Text()
    t.append("MODE ", "dim")
    t.append(f" {s.mode.upper()} ", "bold reverse")
    t.append("   STATE ", "dim")
    t.append(f" {sym} {words} ", style)
    if s.link.state in ("lost", "connecting", "closed"):
        t.append(f"   ⚠ LINK {s.link.state.upper()}", "bold black on yellow")
    return t


def _switch(s: LiveState) -> Text:
    t = Text()
    t.append("SWITCH ", "dim")
    t.append(f"({s.switch_input}) ", "dim")
    if s.state == "switching":
        t.append("» ", "bold magenta")
    t.append(s.switch_prompt or "no prompt from this switch input", "bold" if s.switch_prompt else "dim")
    return t


def _gate(s: LiveState) -> Text:
    g = s.gate
    t = Text()
    t.append("GATE ", "dim")
    if g.interventions == 0:
        t.append("✓ 0 interventions", "green")
    else:
        t.append(f"✖ {g.interventions} intervention{'s' if g.interventions != 1 else ''}", "bold red")
        if g.last_reason is not None:
            t.append(f" (last: {g.last_reason} at {g.last_t_s:.1f} s)")
    if g.holding is not None:
        t.append(f"   holding the robot still: {g.holding}", "yellow")
    return t


def _link(s: LiveState) -> Text:
    k = s.link
    t = Text()
    t.append("LINK ", "dim")
    t.append(f"{k.state or 'fed by hand'}")
    if k.last_frame_age_s is None:
        t.append("  no frame yet", "bold yellow")
    else:
        old = s.state == "stale" or k.last_frame_age_s > 0.5
        t.append(f"  last frame {k.last_frame_age_s:.2f} s ago" + (" (STALE)" if old else ""),
                 "bold black on yellow" if old else "")
    t.append(f"  frames {k.frames}  lost {k.frames_lost}  reconnects {k.reconnects}")
    return t


def _hat(s: LiveState) -> Text:
    k = s.link
    t = Text()
    t.append("HAT ", "dim")
    if k.battery_mv:
        t.append(f"battery {k.battery_mv} mV")
    else:
        t.append("battery not measured" if k.battery_mv == 0 else "no status report yet", "dim")
    if k.low_battery:
        t.append("  ⚠ LOW BATTERY", "bold black on yellow")
    if k.calib is not None:
        sy, gy, ac, mg = k.calib
        t.append(f"  BNO055 calib sys {sy} gyro {gy} accel {ac} mag {mg} (of 3)",
                 "" if min(k.calib) == 3 else "yellow")
    if k.sensor_fault:
        t.append("  ✖ SENSOR FAULT", "bold white on red")
    return t


LEGEND = "· dead zone  ─ speed rising  ┃ full speed from here  ━ beyond  ╎ your limit  ● head  │ zero"


def render(s: LiveState | None, *, snapshot_age_s: float | None = None) -> RenderableType:
    """The terminal view of snapshot ``s`` (None: nothing received yet).

    ``snapshot_age_s``: how long ago (wall clock, s) the snapshot was made,
    when the caller knows it is old: over 1 s the view says no updates come.
    """
    if s is None:
        return Panel(Text("waiting for the session's first frame…", "bold"), title="hatlink monitor")
    parts: list[RenderableType] = [_header(s), _mode_state(s), _switch(s)]
    if snapshot_age_s is not None and snapshot_age_s > 1.0:
        parts.append(Text(f"⚠ NO UPDATES for {snapshot_age_s:.1f} s: the session is not running",
                          "bold black on yellow"))
    if not s.calibrated:
        parts.append(Text("not calibrated yet: angles are shown from 0°, not from your zero", "yellow"))
    parts += [
        Text(""),
        _AxisBlock(s.pitch, s.state),
        _AxisBlock(s.roll, s.state),
        Text(LEGEND, "dim"),
        Text(""),
        Text("COMMANDED (what the robot was given, after the safety gate)", "dim"),
        _speeds(s),
        Text(""),
        _gate(s),
        _link(s),
        _hat(s),
    ]
    return Panel(Group(*parts), title="hatlink monitor", border_style="bold")


class TerminalView:
    """A rich renderable that shows the newest snapshot of ``observer`` each time it is drawn.

    ``clock``: Unix time now (s), to tell a snapshot that stopped coming.
    """

    def __init__(self, observer: "LiveStateObserver", *, clock: Callable[[], float] = time.time) -> None:
        self.observer = observer
        self.clock = clock

    def __rich__(self) -> RenderableType:
        s = self.observer.latest
        age = None if s is None else max(0.0, self.clock() - s.wall_s)
        return render(s, snapshot_age_s=age)


#: How often the terminal view is redrawn (Hz): often enough to follow a head
#: movement, far below the frame rate (a snapshot per frame is still taken).
REFRESH_HZ = 10.0


class _ConsoleLines:
    """A text stream that prints whole lines through a rich console (above a live view)."""

    def __init__(self, console: "Console") -> None:
        self.console = console

    def write(self, text: str) -> int:
        line = text.rstrip("\n")
        if line:
            self.console.print(line, markup=False, highlight=False, soft_wrap=True)
        return len(text)

    def flush(self) -> None:
        pass


class LiveMonitor:
    """The terminal view running beside a session: a :class:`LiveStateObserver` on
    ``session`` and a :class:`rich.live.Live` that redraws :class:`TerminalView` at
    ``refresh_hz`` from its own thread (it only reads the newest snapshot).

    Use as a context manager around the session's run, or :meth:`start`/:meth:`stop`.
    ``console``: where to draw (default: a console on stderr).  On a console
    that is not a terminal, rich draws only the final view, at :meth:`stop`.
    """

    def __init__(self, session: "Session", *, console: "Console | None" = None,
                 refresh_hz: float = REFRESH_HZ) -> None:
        from rich.console import Console
        from rich.live import Live

        from .state import LiveStateObserver

        self.observer = LiveStateObserver(session)
        self.console = console if console is not None else Console(stderr=True)
        self.view = TerminalView(self.observer)
        self.live = Live(self.view, console=self.console, refresh_per_second=refresh_hz,
                         redirect_stdout=False, redirect_stderr=False)
        self._swapped: list[tuple[logging.StreamHandler[Any], Any]] = []  #: (handler, its own stream) while running

    def start(self) -> "LiveMonitor":
        self._route_logging()
        self.live.start()
        return self

    def _route_logging(self) -> None:
        """While the view runs, log lines that would go to the terminal print above it.

        A plain ``StreamHandler`` on stderr writes between rich's redraws and
        garbles the view; the console's own ``print`` keeps the view below the
        log.  The handlers are put back by :meth:`stop`.
        """
        import sys

        self._swapped = []
        for h in logging.getLogger().handlers:
            if type(h) is logging.StreamHandler and h.stream in (sys.stderr, sys.stdout, sys.__stderr__):
                self._swapped.append((h, h.stream))
                h.setStream(_ConsoleLines(self.console))  # type: ignore[arg-type]

    def stop(self) -> None:
        """Draw the final view and stop redrawing."""
        self.live.stop()
        for h, stream in self._swapped:
            h.setStream(stream)
        self._swapped = []
        if not self.console.is_terminal:
            self.console.line()  # a file or pipe gets the final view, then a line end before what follows

    def __enter__(self) -> "LiveMonitor":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
