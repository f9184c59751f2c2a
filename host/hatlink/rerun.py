"""Re-running a recorded session: a capture through a fresh :class:`~hatlink.session.Session`.

``hatlink plot`` and ``hatlink demo replay:…`` use this.  A capture written
by ``hatlink demo`` stores its decisions (``teleop`` events) and, in its
header's ``demo`` key, the initial mode, profile and task phases; those are
applied again exactly.  A capture without decisions gets a
:class:`~hatlink.switching.CyclingOperator` (start 1 s after the hat's first
usable frame, each head shake
selects the next mode).

A capture can come from anywhere, so everything read here is checked: a
field of the wrong shape raises :class:`~hatlink.errors.CaptureError`
naming it, never a traceback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import CaptureError
from .profiles import MODES
from .session import Session, SessionRecord
from .switching import ACTIONS, Action, CyclingOperator, Operator, RecordedOperator

__all__ = ["CaptureDecisions", "capture_decisions", "feed_record", "operator_for", "session_from_capture"]


@dataclass
class CaptureDecisions:
    """What a capture says about the session that recorded it (times in s)."""

    origin_s: float  #: host time of the session's time 0 (the first ``connected`` event)
    actions: list[Action]  #: the ``teleop`` decisions, session times
    initial_mode: str
    profile: str | None  #: the profile name stored in the header, or None
    phases: list[tuple[str, float, float]]


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CaptureError(f"{where} is {value!r}, not a finite number; the capture is damaged or not from hatlink")
    return float(value)


def _demo_info(extra: Any) -> tuple[str, str | None, list[tuple[str, float, float]]]:
    """(initial mode, profile, phases) from a header's ``extra`` (checked)."""
    demo = extra.get("demo", {}) if isinstance(extra, dict) else {}
    if not isinstance(demo, dict):
        raise CaptureError(f"the header's demo entry is {type(demo).__name__}, not an object")
    mode = demo.get("initial_mode", "drive")
    if mode not in MODES:
        raise CaptureError(f"the header's demo.initial_mode is {mode!r}, not one of {', '.join(MODES)}")
    profile = demo.get("profile")
    if profile is not None and not isinstance(profile, str):
        raise CaptureError(f"the header's demo.profile is {profile!r}, not a profile name")
    phases_in = demo.get("phases", [])
    if not isinstance(phases_in, list):
        raise CaptureError("the header's demo.phases is not a list")
    phases = []
    for i, ph in enumerate(phases_in):
        if not (isinstance(ph, list) and len(ph) == 3 and isinstance(ph[0], str)):
            raise CaptureError(f"the header's demo.phases[{i}] is {ph!r}, not [label, start_s, end_s]")
        phases.append((ph[0], _number(ph[1], f"demo.phases[{i}] start"), _number(ph[2], f"demo.phases[{i}] end")))
    return str(mode), profile, phases


def capture_decisions(records: list[Any], header: Any) -> CaptureDecisions:
    """The decisions, origin, initial mode, profile and phases a capture stores
    (``teleop`` events and the header's ``demo`` key, both written by ``hatlink demo``)."""
    mode, profile, phases = _demo_info(getattr(header, "extra", {}))
    origin = None
    for name in ("session", "connected"):  # the demo's own time 0, else the first connection
        for r in records:
            if r.kind == "event" and r.event.get("event") == name:
                origin = _number(r.host_time_s, f"the {name} event's time")
                break
        if origin is not None:
            break
    if origin is None:
        origin = _number(records[0].host_time_s, "the first record's time") if records else 0.0
    actions: list[Action] = []
    for i, r in enumerate(records):
        if r.kind != "event" or r.event.get("event") != "teleop":
            continue
        ev = r.event
        where = f"record {i} (teleop event)"
        t = _number(ev.get("t_s", r.host_time_s - origin), f"{where} t_s")
        action = ev.get("action")
        if action not in ACTIONS:
            raise CaptureError(f"{where}: action {action!r} is not one of {', '.join(ACTIONS)}")
        m = ev.get("mode")
        if action == "mode" and m not in MODES:
            raise CaptureError(f"{where}: mode {m!r} is not one of {', '.join(MODES)}")
        actions.append((t, str(action), m if action == "mode" else None))
    return CaptureDecisions(origin_s=origin, actions=actions, initial_mode=mode, profile=profile, phases=phases)


def operator_for(decisions: CaptureDecisions, speech_delay_s: float = 0.8) -> Operator:
    """A :class:`RecordedOperator` when the capture stores decisions, else a
    :class:`CyclingOperator` (start 1 s after the first usable frame, each shake
    → the next mode: a capture's first frames may come from a hat still booting)."""
    if decisions.actions:
        return RecordedOperator(decisions.actions)
    return CyclingOperator(1.0, initial_mode=decisions.initial_mode, speech_delay_s=speech_delay_s,
                           after_first_frame=True)


def feed_record(session: Session, record: Any, origin_s: float) -> None:
    """One capture record into ``session``: a data chunk is fed at session time
    ``host_time_s - origin_s`` (s); a ``connected`` event after frames starts a
    new byte stream (docs/capture-format.md).  Other events change nothing."""
    if record.kind == "data":
        session.feed(record.host_time_s - origin_s, record.data)
    elif record.event.get("event") == "connected" and session.decoder.stats.frames:
        session.decoder.reset()


def session_from_capture(path: str | Path, *, profile: Any = None, warn: bool = True) -> tuple[Session, SessionRecord]:
    """Feed a capture through a fresh Session, applying its recorded decisions.

    Times are relative to the capture's first ``connected`` event (or its
    first record).  ``warn``: a damaged file gives a CaptureWarning (True)
    or a log line (False).
    """
    from . import capture as cap

    reader = cap.read(path, warn=warn)
    records = list(reader)
    if not records:
        raise CaptureError(f"{path} has no records; nothing to plot")
    dec = capture_decisions(records, reader.header)
    operator = operator_for(dec)
    session = Session(operator=operator, profile=profile if profile is not None else dec.profile, initial_mode=dec.initial_mode)
    for r in records:
        feed_record(session, r, dec.origin_s)
    session.finish()
    title = f"{Path(path).name} — {reader.header.url or reader.header.transport}"
    if not dec.actions:
        title += " — no decisions recorded: start 1 s after the first usable frame, each shake assumed to select the next mode"
    return session, session.record(phases=dec.phases, title=title)
