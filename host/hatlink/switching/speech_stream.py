"""Streaming recognition: chunks of PCM in, utterances out, endpointed by voice activity.

:class:`StreamingRecognizer` takes audio in any chunking (any rate: it
resamples to 16 kHz as it goes) and cuts it into 30 ms frames that a
voice-activity detector (pocketsphinx's ``Vad``, a WebRTC-style detector)
marks as speech or not.  :class:`Endpointer` turns those marks into
utterances:

* **Onset**: ``onset_frames`` speech frames among the last
  ``onset_frames + 1`` start an utterance; ``preroll_s`` of audio before
  them is kept, so the first consonant is not lost.
* **Decoding as it comes**: from its onset (preroll included) the
  utterance's audio goes to the recogniser frame by frame
  (:meth:`~hatlink.switching.speech.CommandRecognizer.begin`), so at its
  end only the decision is left to do.
* **End**: after ``end_silence_s`` without speech the utterance ends
  and is decided.  A command ends the utterance at once.  Anything that is the start of a
  command ("switch", "switch to") waits up to ``pause_s`` for more speech
  and, if it comes, the utterance goes on: a slow speaker who pauses
  after "switch to" is not cut off, and a quick "stop" is not kept waiting.
* ``max_utterance_s`` bounds an utterance (noise that never stops, a
  long sentence): it is decoded there.  Bursts shorter than
  ``min_speech_s`` (a click, a cough's start) are dropped.

Times are audio times: seconds of audio fed so far.  The same samples in
any chunking give the same utterances, so
:meth:`~hatlink.switching.speech.CommandRecognizer.recognize_file` (which
feeds a whole file at once) agrees with live audio.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np

from .audio import RATE_HZ, Resampler, to_pcm16

if TYPE_CHECKING:
    from .speech import CommandRecognizer, Decoding

log = logging.getLogger(__name__)

__all__ = ["EndpointParams", "Endpointer", "StreamingRecognizer", "Utterance"]

FRAME_S = 0.03  #: the voice-activity detector's frame (s)
FRAME_SAMPLES = int(RATE_HZ * FRAME_S)  #: 480 samples at 16 kHz


@dataclass(frozen=True)
class EndpointParams:
    """Endpointing (defaults measured in docs/speech.md); times in seconds."""

    vad_mode: int = 3  #: pocketsphinx Vad aggressiveness, 0 (loose) … 3 (strict)
    onset_frames: int = 3  #: speech frames among the last onset_frames + 1 that start an utterance
    preroll_s: float = 0.21  #: audio kept from before the onset
    end_silence_s: float = 0.21  #: silence after which the utterance ends (its result is decided)
    pause_s: float = 1.2  #: how long the start of a command waits for the rest
    max_utterance_s: float = 6.0  #: an utterance is decoded at this length at the latest
    min_speech_s: float = 0.12  #: bursts with less speech than this are ignored


@dataclass(frozen=True)
class Utterance:
    """One utterance found in the stream, decoded."""

    start_s: float  #: audio time of the first speech frame (s)
    end_s: float  #: audio time just after the last speech frame (s)
    decided_s: float  #: audio time when the endpoint was decided (end_s + the silence waited)
    command: Optional[str]  #: the command, or None (not a command, or not clear enough)
    text: str  #: what the decoder heard
    #: wall time of the decoding still due after ``decided_s`` (s): the audio was
    #: decoded as it came, so the result is ready at audio time ``decided_s + decode_s``
    decode_s: float
    decode_wall_s: float = 0.0  #: wall time the utterance's decoding took in all, as it came and at the end (s)


class Endpointer:
    """Speech/non-speech marks per frame → utterance boundaries (the rules in the module docstring).

    Pure bookkeeping, no audio decoding: :meth:`push` takes one frame and
    whether it is speech, and returns "end" when the utterance so far should
    be decoded (the caller then calls :meth:`decided` with the result).
    """

    def __init__(self, params: EndpointParams | None = None) -> None:
        self.params = p = params if params is not None else EndpointParams()
        self._pre_n = max(0, int(round(p.preroll_s / FRAME_S)))
        self._end_n = max(1, int(round(p.end_silence_s / FRAME_S)))
        self._pause_n = max(self._end_n, int(round(p.pause_s / FRAME_S)))
        self._max_n = max(1, int(round(p.max_utterance_s / FRAME_S)))
        self._min_n = max(1, int(round(p.min_speech_s / FRAME_S)))
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new stream)."""
        self._recent: deque[tuple[int, bytes, bool]] = deque(maxlen=self._pre_n + self.params.onset_frames + 1)
        self.frames: list[bytes] = []  #: the current utterance's frames (preroll included)
        self.first_frame = 0  #: index of frames[0]
        self.speech_first = -1  #: index of the utterance's first speech frame, -1 when idle
        self.speech_last = -1
        self.speech_count = 0
        self.silence = 0
        self.waiting_pause = False  #: the utterance so far is the start of a command
        self._index = 0

    @property
    def in_speech(self) -> bool:
        """An utterance is open."""
        return self.speech_first >= 0

    def push(self, frame: bytes, speech: bool) -> Optional[str]:
        """One frame; returns "start" when it opened an utterance (:attr:`frames` holds
        its audio so far, preroll included), "end" when the open utterance should be
        decided now, "drop" when it was too short, else None."""
        i = self._index
        self._index += 1
        p = self.params
        if not self.in_speech:
            self._recent.append((i, frame, speech))
            window = list(self._recent)[-(p.onset_frames + 1) :]
            if sum(1 for _, _, s in window if s) >= p.onset_frames:
                first = next(j for j, _, s in window if s)
                kept = [(j, f) for j, f, _ in self._recent if j >= first - self._pre_n]
                self.frames = [f for _, f in kept]
                self.first_frame = kept[0][0]
                self.speech_first = first
                self.speech_last = i
                self.speech_count = sum(1 for _, _, s in window if s)
                self.silence = 0
                self._recent.clear()
                return "start"
            return None
        self.frames.append(frame)
        if speech:
            self.speech_last = i
            self.speech_count += 1
            self.silence = 0
            self.waiting_pause = False
        else:
            self.silence += 1
        if len(self.frames) >= self._max_n:
            return "end"
        limit = self._pause_n if self.waiting_pause else self._end_n
        if self.silence == limit or (self.waiting_pause and self.silence > limit):
            if self.speech_count < self._min_n:
                self._close()
                return "drop"
            return "end"
        return None

    def stream_end(self) -> bool:
        """The stream ended: True when an open utterance has enough speech to be decoded."""
        if not self.in_speech:
            return False
        if self.speech_count < self._min_n:
            self._close()
            return False
        return True

    def decided(self, prefix: bool) -> bool:
        """The decoded utterance was (``prefix``) only the start of a command: wait for more?

        Returns True when the utterance stays open (waiting up to
        ``pause_s`` for the rest), False when it is closed.
        """
        if prefix and self.can_wait:
            self.waiting_pause = True
            return True
        self._close()
        return False

    @property
    def can_wait(self) -> bool:
        """The open utterance may still wait for the rest of a command (it did not yet, and is not at ``max_utterance_s``)."""
        return not self.waiting_pause and len(self.frames) < self._max_n

    def _close(self) -> None:
        self.frames = []
        self.speech_first = self.speech_last = -1
        self.speech_count = self.silence = 0
        self.waiting_pause = False

    def frame_time(self, index: int) -> float:
        """Audio time of the start of frame ``index`` (s)."""
        return index * FRAME_S

    @property
    def next_index(self) -> int:
        return self._index


class StreamingRecognizer:
    """Audio chunks in, decoded :class:`Utterance` s out (see the module docstring).

    ``rate_hz``: the rate of the chunks given to :meth:`feed` (resampled to
    16 kHz here).  Chunks are int16 or float arrays in [-1, 1], mono.
    """

    def __init__(
        self,
        recognizer: "CommandRecognizer",
        *,
        rate_hz: int = RATE_HZ,
        params: EndpointParams | None = None,
    ) -> None:
        from .speech import import_pocketsphinx

        ps = import_pocketsphinx()
        self.recognizer = recognizer
        self.rate_hz = int(rate_hz)
        self.endpointer = Endpointer(params)
        self._vad = ps.Vad(self.endpointer.params.vad_mode, RATE_HZ, FRAME_S)
        if self._vad.frame_bytes != 2 * FRAME_SAMPLES:  # pragma: no cover - pocketsphinx's own rule
            raise RuntimeError(f"unexpected VAD frame size {self._vad.frame_bytes}")
        self._resampler = Resampler(self.rate_hz, RATE_HZ)
        self._pending = np.zeros(0, dtype=np.int16)
        self._decoding: Optional["Decoding"] = None  #: the open utterance's decoding
        self.utterances: list[Utterance] = []  #: every utterance so far

    @property
    def time_s(self) -> float:
        """Audio time consumed so far (s, whole frames)."""
        return self.endpointer.frame_time(self.endpointer.next_index)

    @property
    def in_speech(self) -> bool:
        """An utterance is open (speech started and was not decoded yet)."""
        return self.endpointer.in_speech

    def feed(self, chunk: np.ndarray) -> list[Utterance]:
        """More audio; returns the utterances that ended in it."""
        x = np.asarray(chunk)
        if x.ndim > 1:
            x = x.mean(axis=1) if x.shape[1] > 1 else x[:, 0]
        if self._resampler.identity and x.dtype == np.int16:
            return self._frames(x)
        f = x.astype(np.float64) / 32768.0 if x.dtype.kind in "iu" else x.astype(np.float64)
        return self._frames(to_pcm16(self._resampler.process(f)))

    def finish(self) -> list[Utterance]:
        """The end of the stream: what is left is decoded (an open utterance ends here)."""
        out: list[Utterance] = []
        if not self._resampler.identity:
            out += self._frames(to_pcm16(self._resampler.flush()))
        if len(self._pending):
            pad = np.zeros(FRAME_SAMPLES - len(self._pending), dtype=np.int16)
            out += self._frames(pad)  # the last partial frame, completed with silence
        if self.endpointer.stream_end():
            u = self._decide(final=True)
            if u is not None:
                out.append(u)
        return out

    def _frames(self, pcm: np.ndarray) -> list[Utterance]:
        buf = np.concatenate([self._pending, np.asarray(pcm, dtype=np.int16)]) if len(self._pending) else np.asarray(pcm, dtype=np.int16)
        n = len(buf) // FRAME_SAMPLES
        out: list[Utterance] = []
        ep = self.endpointer
        for k in range(n):
            frame = buf[k * FRAME_SAMPLES : (k + 1) * FRAME_SAMPLES]
            raw = frame.tobytes()
            was_open = ep.in_speech
            what = ep.push(raw, bool(self._vad.is_speech(raw)))
            if what == "start":
                self._decoding = self.recognizer.begin()
                self._decoding.feed(np.frombuffer(b"".join(ep.frames), dtype=np.int16))
                continue
            if was_open and self._decoding is not None:
                self._decoding.feed(frame)  # decoded as it comes
            if what == "drop":
                self._decoding = None  # the next begin() ends it
            elif what == "end":
                u = self._decide(final=False)
                if u is not None:
                    out.append(u)
        self._pending = buf[n * FRAME_SAMPLES :].copy()
        return out

    def _decide(self, *, final: bool) -> Optional[Utterance]:
        ep = self.endpointer
        dec = self._decoding
        if dec is None:  # pragma: no cover - an open utterance always has its decoding
            raise RuntimeError("an utterance ended that was never begun")
        decided = ep.frame_time(ep.next_index)
        if not final and ep.can_wait:  # else partial() could not change the answer
            command, heard = dec.partial()
            if command is None and _is_command_prefix(heard) and ep.decided(True):
                # "switch to" and a pause: the utterance goes on (decoded as it comes)
                log.debug("speech: %r at %.2f s is the start of a command: waiting", heard, decided)
                return None
        start = ep.frame_time(ep.speech_first)
        end = ep.frame_time(ep.speech_last + 1)
        d = dec.finish()
        self._decoding = None
        ep.decided(False)
        u = Utterance(start, end, decided, d.command, d.text, d.decode_s, d.wall_s)
        self.utterances.append(u)
        log.debug("speech: %.2f–%.2f s %r → %s", start, end, d.text, d.command)
        return u


def _is_command_prefix(text: str) -> bool:
    """``text`` is the first word(s) of a command and not the whole of one ("switch", "switch to")."""
    from .speech import COMMANDS

    words = text.split()
    if not words:
        return False
    return any(c.split()[: len(words)] == words and len(c.split()) > len(words) for c in COMMANDS)
