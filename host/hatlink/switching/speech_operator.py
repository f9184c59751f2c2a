"""Speech after a shake: operators that turn recognised commands into the session's actions.

:class:`SpeechSwitch` is the pure part, the rules for what an utterance
means (times in seconds on the session clock):

* a head shake opens a **listening window** of ``listen_s``: the first
  utterance that *starts* inside it decides (an utterance already under way
  when the window ends is waited for, so a slow speaker is not cut off):
  "start" → ``("start", None)``, "switch to X" → ``("mode", X)``, anything
  else → ``("cancel", None)`` and the user hears "repeat";
* no speech before the window ends → ``("cancel", None)`` and "repeat";
* **"stop" is always heard**: inside a window or not → ``("stop", None)``;
* outside a window every other utterance is ignored (logged).

The user hears the recognised command (or "repeat") through a
:class:`~hatlink.switching.feedback.Feedback`, which never blocks or
raises.

Two operators (the :class:`~hatlink.switching.Operator` seam) use it:

* :class:`SpeechOperator` plays **recorded audio** on the session's clock:
  a WAV or PCM per shake (by index) and/or at given session times.  The
  audio goes through the real :class:`~hatlink.switching.speech_stream.StreamingRecognizer`,
  frame by frame, as a microphone would deliver it; an action is due at the
  endpoint's audio time plus the decoding time.  This is what lets
  ``hatlink demo`` use a recogniser on synthetic speech.
* :class:`LiveSpeechOperator` listens to a **microphone** all the time (a
  :class:`~hatlink.switching.speech_live.LiveListener` thread), so "stop"
  works outside a window too.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional, Union

import numpy as np

from ..errors import SpeechError
from .audio import RATE_HZ, load_pcm16
from .speech import command_action
from .speech_stream import FRAME_S, FRAME_SAMPLES, EndpointParams, StreamingRecognizer, Utterance

if TYPE_CHECKING:
    from ..protocol import Frame
    from .feedback import Feedback
    from .operators import Action
    from .speech import CommandRecognizer
    from .speech_live import HeardUtterance, Microphone

log = logging.getLogger(__name__)

__all__ = ["LiveSpeechOperator", "SpeechOperator", "SpeechSwitch"]

#: a recording: a WAV path, or int16 samples at 16 kHz
Clip = Union[str, "os.PathLike[str]", np.ndarray]

LISTEN_S = 4.0  #: default listening window after a shake (s): speech must start within it


class SpeechSwitch:
    """What an utterance means, given the listening window (the rules in the module docstring)."""

    def __init__(self, listen_s: float = LISTEN_S, feedback: "Feedback | None" = None) -> None:
        if not listen_s > 0:
            raise SpeechError(f"listen_s={listen_s!r}: give a listening window in seconds above 0")
        self.listen_s = float(listen_s)
        self.feedback = feedback
        self.open_until: float | None = None  #: end of the open window, None when closed
        self.opened_at: float | None = None
        self.log: list[tuple[float, str, Optional[str], str]] = []  #: (t, action, mode, why) of each decision

    @property
    def is_open(self) -> bool:
        return self.open_until is not None

    def open(self, t_s: float) -> None:
        """A shake at ``t_s``: listen until ``t_s + listen_s``."""
        self.opened_at = t_s
        self.open_until = t_s + self.listen_s

    def heard(self, t_s: float, speech_start_s: float, command: Optional[str]) -> "Action | None":
        """An utterance that began at ``speech_start_s`` was recognised at ``t_s`` as ``command``."""
        if command == "stop":
            self._close()
            return self._decide(t_s, "stop", None, "stop heard", "stop")
        inside = self.open_until is not None and self.opened_at is not None and self.opened_at <= speech_start_s <= self.open_until
        if not inside:
            log.info("speech: %r outside a listening window: ignored", command)
            return None
        self._close()
        if command is None:
            return self._decide(t_s, "cancel", None, "not a command", "repeat")
        action, mode = command_action(command)
        return self._decide(t_s, action, mode, "heard", command)

    def timeout(self, t_s: float, in_speech: bool) -> "Action | None":
        """At ``t_s``: the window ran out with nothing said (``in_speech``: an utterance is under way)."""
        if self.open_until is None or t_s < self.open_until or in_speech:
            return None
        at = self.open_until
        self._close()
        return self._decide(at, "cancel", None, "nothing heard", "repeat")

    def prompt(self, t_s: float) -> str:
        """What the user may say now (for the live views)."""
        if self.open_until is not None and t_s <= self.open_until:
            left = self.open_until - t_s
            return (f'say a command ({left:.0f} s left): "start", "stop" or '
                    '"switch to drive|arm|wrist|gripper"')
        return 'shake your head, then say a command; "stop" at any time'

    def _close(self) -> None:
        self.open_until = self.opened_at = None

    def _decide(self, t: float, action: str, mode: Optional[str], why: str, say: str) -> "Action":
        self.log.append((t, action, mode, why))
        log.info("speech: %s → %s %s", why, action, mode or "")
        if self.feedback is not None:
            self.feedback.say(say)
        return (t, action, mode)


class _Due:
    """Actions in time order, handed out when due."""

    def __init__(self) -> None:
        self._q: list["Action"] = []
        self._lock = threading.Lock()

    def push(self, a: "Action") -> None:
        with self._lock:
            self._q.append(a)
            self._q.sort(key=lambda x: x[0])

    def due(self, t_s: float) -> list["Action"]:
        with self._lock:
            n = 0
            while n < len(self._q) and self._q[n][0] <= t_s:
                n += 1
            out, self._q = self._q[:n], self._q[n:]
            return out


def _as_pcm(clip: Clip) -> np.ndarray:
    if isinstance(clip, np.ndarray):
        x = clip.reshape(-1)
        if x.dtype != np.int16:
            from .audio import to_pcm16

            x = to_pcm16(x)
        return x
    return load_pcm16(clip)


class SpeechOperator:
    """Speech after a shake, from recordings (see the module docstring).

    ``at_shake``: shake index (0 = the first shake of the session) → the
    recording the user says after it; it starts playing at the shake (its
    own leading silence is the user's reaction time).  ``at_time``: session
    time → a recording that starts then, shake or not (a "stop" in the
    middle of driving, say).  Recordings are WAV paths (any format
    :func:`~hatlink.switching.audio.load_pcm16` reads) or int16 arrays at
    16 kHz; files are read when the operator is made, so a bad one fails
    early.

    ``processing_s``: the time counted for decoding an utterance, after its
    endpoint.  None (the default) counts the decoding's measured wall time;
    a number makes runs exactly repeatable.
    ``start_s``: say "start" at this time without audio (the session's
    begin), or None.
    """

    def __init__(
        self,
        recognizer: "CommandRecognizer",
        at_shake: Mapping[int, Clip] | None = None,
        at_time: Mapping[float, Clip] | None = None,
        *,
        listen_s: float = LISTEN_S,
        feedback: "Feedback | None" = None,
        processing_s: float | None = None,
        start_s: float | None = None,
        params: EndpointParams | None = None,
    ) -> None:
        self.recognizer = recognizer
        self.switch = SpeechSwitch(listen_s, feedback)
        self.processing_s = processing_s
        self.params = params
        self._at_shake = {int(k): _as_pcm(v) for k, v in (at_shake or {}).items()}
        self._timeline: list[tuple[float, np.ndarray]] = sorted(
            ((float(t), _as_pcm(v)) for t, v in (at_time or {}).items()), key=lambda a: a[0]
        )
        self._due = _Due()
        if start_s is not None:
            self._due.push((float(start_s), "start", None))
        self.shakes = 0
        self.utterances: list[tuple[float, Utterance]] = []  #: (session time of audio 0, utterance)
        self._stream: StreamingRecognizer | None = None
        self._seg_t0 = 0.0  # session time of the stream's audio time 0
        self._fed = 0  # samples fed to the stream

    # -- the Operator seam -----------------------------------------------------
    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        self._advance(t_s)
        k = self.shakes
        self.shakes += 1
        self.switch.open(t_s)
        clip = self._at_shake.get(k)
        if clip is not None:
            self._timeline.append((t_s, clip))
            self._timeline.sort(key=lambda a: a[0])
        log.debug("speech operator: shake %d at %.2f s, listening %.1f s", k, t_s, self.switch.listen_s)

    def on_frame(self, t_s: float, frame: "Frame") -> None:
        """Frames carry nothing for speech."""

    def actions_due(self, t_s: float) -> list["Action"]:
        self._advance(t_s)
        return self._due.due(t_s)

    # -- the audio timeline ----------------------------------------------------
    def prompt(self, t_s: float) -> str | None:
        """What the user may say at ``t_s`` (the listening window's state)."""
        return self.switch.prompt(t_s)

    def _now_audio(self) -> float:
        return self._seg_t0 + self._fed / RATE_HZ

    def _advance(self, t_s: float) -> None:
        """Feed the audio up to session time ``t_s`` (frame by frame), deciding as it goes."""
        while True:
            if self._stream is None:
                nxt = self._next_start()
                if nxt is None or nxt > t_s:
                    if self.switch.is_open:
                        self._timeout(t_s, False)
                    return
                self._stream = StreamingRecognizer(self.recognizer, params=self.params)
                self._seg_t0, self._fed = nxt, 0
            end = self._now_audio() + FRAME_S
            if end > t_s + 1e-9:
                self._timeout(t_s, self._stream.in_speech)
                return
            frame = self._render(self._now_audio())
            self._fed += FRAME_SAMPLES
            for u in self._stream.feed(frame):
                self._heard(u)
            self._timeout(self._now_audio(), self._stream.in_speech)
            if not self._stream.in_speech and not self.switch.is_open and not self._playing(self._now_audio()):
                self._stream = None  # idle: nothing to listen to until the next recording or window

    def _next_start(self) -> float | None:
        now = self._now_audio()
        self._timeline = [(t0, c) for t0, c in self._timeline if t0 + len(c) / RATE_HZ > now]  # played ones go
        starts = [max(t0, now) for t0, _ in self._timeline]
        if self.switch.is_open and self.switch.opened_at is not None:
            starts.append(max(self.switch.opened_at, now))
        return min(starts) if starts else None

    def _playing(self, t: float) -> bool:
        return any(t0 <= t < t0 + len(c) / RATE_HZ for t0, c in self._timeline)

    def _render(self, t: float) -> np.ndarray:
        """The FRAME_S of audio starting at session time ``t`` (recordings mixed, silence elsewhere)."""
        out = np.zeros(FRAME_SAMPLES, dtype=np.int32)
        for t0, clip in self._timeline:
            i0 = int(round((t - t0) * RATE_HZ))
            if i0 + FRAME_SAMPLES <= 0 or i0 >= len(clip):
                continue
            a, b = max(i0, 0), min(i0 + FRAME_SAMPLES, len(clip))
            out[a - i0 : b - i0] += clip[a:b]
        return np.clip(out, -32768, 32767).astype(np.int16)

    def _heard(self, u: Utterance) -> None:
        self.utterances.append((self._seg_t0, u))
        took = u.decode_s if self.processing_s is None else self.processing_s
        action = self.switch.heard(self._seg_t0 + u.decided_s + took, self._seg_t0 + u.start_s, u.command)
        if action is not None:
            self._due.push(action)

    def _timeout(self, t: float, in_speech: bool) -> None:
        action = self.switch.timeout(t, in_speech)
        if action is not None:
            self._due.push(action)


class LiveSpeechOperator:
    """Speech after a shake from a microphone; "stop" is heard at any time.

    ``clock`` must be the session's clock (the times given to
    :meth:`on_shake` and :meth:`actions_due`); results are stamped with it
    when they are known.  :meth:`start` opens the microphone (a
    :class:`~hatlink.errors.SpeechError` if there is none) and starts the
    listener thread; :meth:`close` stops both.
    """

    def __init__(
        self,
        recognizer: "CommandRecognizer",
        microphone: "Microphone | None" = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        listen_s: float = LISTEN_S,
        feedback: "Feedback | None" = None,
        params: EndpointParams | None = None,
    ) -> None:
        from .speech_live import LiveListener, Microphone

        self.switch = SpeechSwitch(listen_s, feedback)
        self._lock = threading.Lock()
        self._due = _Due()
        mic = microphone if microphone is not None else Microphone()
        self.listener = LiveListener(recognizer, mic, self._on_result, clock=clock, params=params)
        self.heard: list["HeardUtterance"] = []

    def start(self) -> None:
        self.listener.start()

    def close(self) -> None:
        self.listener.stop()

    def __enter__(self) -> "LiveSpeechOperator":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_result(self, h: "HeardUtterance") -> None:
        start = h.speech_end_s - (h.utterance.end_s - h.utterance.start_s)
        with self._lock:
            self.heard.append(h)
            action = self.switch.heard(h.heard_at_s, start, h.utterance.command)
        if action is not None:
            self._due.push(action)

    # -- the Operator seam -----------------------------------------------------
    def on_shake(self, t_s: float, swing_deg: float = 0.0) -> None:
        with self._lock:
            self.switch.open(t_s)

    def on_frame(self, t_s: float, frame: "Frame") -> None:
        """Frames carry nothing for speech."""

    def prompt(self, t_s: float) -> str | None:
        """What the user may say at ``t_s`` (the listening window's state)."""
        with self._lock:
            return self.switch.prompt(t_s)

    def actions_due(self, t_s: float) -> list["Action"]:
        stream: Any = self.listener.stream
        with self._lock:
            action = self.switch.timeout(t_s, bool(stream is not None and stream.in_speech))
        if action is not None:
            self._due.push(action)
        return self._due.due(t_s)
