"""Offline recognition of the mode-switching commands, with pocketsphinx.

The commands (:data:`COMMANDS`) are the study's "start", "switch to drive",
"switch to arm", "switch to wrist", "switch to gripper", plus "stop".
:class:`CommandRecognizer` returns one of them, exactly as written there,
or None.  It never guesses: a near miss ("and", "end", "switch to
camera", "repeat", an everyday sentence) gives None, never a different
command.  (The original HAT sent audio to a cloud service and matched
loose synonyms, so "and" became "end", which stopped the robot.)

How (measured and explained in docs/speech.md):

* **Competing words, not free dictation.**  pocketsphinx decodes with a
  small language model made at start-up: the commands, and as their
  competitors the ``garbage_words`` most frequent words of the English
  model that ships in the pocketsphinx wheel (their unigram probabilities
  from that model's ``en-us.lm.bin``).  Speech that is not a command is
  explained better by ordinary words than by a command, so the decoded
  text is then not exactly a command and the answer is None.  A command
  must come out *exactly*: "switch to" followed by anything but one of the
  four modes is not one.  ``command_logp`` is the log10 prior of saying
  a command at all; it trades accuracy against rejection and was tuned
  on one set of voices and phrases, then reported on another.
* **A second opinion.**  The same audio is also decoded against the
  command grammar alone (JSGF); both must name the same command.
* **Frequency warping** (speaker normalisation).  When the competing
  words do not produce the grammar's command, they are decoded again
  with the spectrum warped (``warps``: pocketsphinx ``warp_type``
  inverse_linear, factor 1.3), which brings voices with formants far above
  the model's (high female voices) nearer to it; they must then produce
  exactly the grammar's command.  Not when the unwarped decoding heard
  "switch to" and a word that is no mode ("switch to music"): that is
  another target, never a mode.
* **Start must beat stop.**  A "stop" taken for "start" would start the
  robot, so a "start" is decoded once more against "stop" alone, at each
  of ``start_check_warps`` (1, 1.1, 1.2, 1.3); unless "start" wins every
  time, the answer is None.
* **Decoded as it comes.**  Every decoder takes the utterance's audio
  frame by frame while it is spoken (:meth:`CommandRecognizer.begin`,
  :class:`Decoding`), so at the end of the speech only the decision is
  left (a few ms).  The cepstral mean is then a fixed one
  (``cmn_init``), not the utterance's own; when that gives None, the
  whole utterance is decoded once more with its own mean
  (``whole_fallback``) and a command found there is taken.
* Words the acoustic model cannot tell from a command word (exact
  homophones such as "two" for "to") are left out of the competitors.
* Accents: the lexicon adds non-rhotic and British forms (``start`` as
  S T AA T, ``stop`` as S T AO P, ``arm`` as AA M, ``gripper`` ending AH).

Audio: 16 kHz mono int16 (:mod:`hatlink.switching.audio` converts
anything else).  :meth:`CommandRecognizer.recognize_file` runs the file
through the same endpointing as live audio
(:class:`hatlink.switching.speech_stream.StreamingRecognizer`), so a file
and the same samples streamed give the same result.

pocketsphinx is imported only when a recogniser is made: ``hatlink``
itself does not need it (``pip install 'hatlink[speech]'``).
"""

from __future__ import annotations

import logging
import math
import os
import re
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Optional

import numpy as np

from ..errors import SpeechError
from ..profiles import MODES
from .audio import RATE_HZ, PathLike, load_pcm16

log = logging.getLogger(__name__)

__all__ = [
    "COMMANDS",
    "CommandRecognizer",
    "Decoded",
    "RecognizerParams",
    "command_action",
    "import_pocketsphinx",
]

#: the commands, canonical text (what the recogniser returns)
COMMANDS: tuple[str, ...] = ("start", "stop") + tuple(f"switch to {m}" for m in MODES)

#: command words and the extra pronunciations (CMU phones) added for accents
_EXTRA_PRONUNCIATIONS = {
    "start": ("S T AA T",),
    "stop": ("S T AO P",),
    "arm": ("AA M",),
    "gripper": ("G R IH P AH",),
}

_FILLERS = frozenset({"<s>", "</s>", "<sil>", "[NOISE]", "[SPEECH]", "[BREATH]", "[COUGH]"})


def command_action(command: str) -> tuple[str, Optional[str]]:
    """The operator action of a command: ("start", None), ("stop", None) or ("mode", "arm"), …"""
    if command == "start":
        return "start", None
    if command == "stop":
        return "stop", None
    if command.startswith("switch to ") and command[10:] in MODES:
        return "mode", command[10:]
    raise ValueError(f"not a command: {command!r} (one of {', '.join(COMMANDS)})")


def import_pocketsphinx() -> Any:
    """The ``pocketsphinx`` module, or a :class:`SpeechError` that says how to install it."""
    try:
        import pocketsphinx  # type: ignore[import-not-found,import-untyped,unused-ignore]
    except ImportError:
        raise SpeechError("speech recognition needs pocketsphinx: pip install 'hatlink[speech]'") from None
    return pocketsphinx


@dataclass(frozen=True)
class RecognizerParams:
    """Tuning of :class:`CommandRecognizer` (defaults measured in docs/speech.md)."""

    garbage_words: int = 2000  #: how many frequent English words compete with the commands
    command_logp: float = -0.05  #: log10 prior probability of a command, against all ordinary speech
    #: ordinary words get probabilities ∝ (their frequency) ** this: 1 keeps the
    #: English model's odds, 0 makes them all equal (rare words compete as
    #: well as common ones)
    frequency_power: float = 0.5
    #: log10 back-off weight after a command's last word: words after a
    #: command ("switch to drive you") are that much less likely
    after_command_logp: float = -1.5
    second_opinion: bool = True  #: also decode with the command grammar alone; both must agree
    #: frequency warps (pocketsphinx ``warp_type`` inverse_linear, ``warp_params``) of
    #: further competing-words decodings, tried in order when the unwarped one is
    #: not the grammar's command: speaker normalisation for voices whose formants
    #: sit far from the model's (high female voices); () for none
    warps: tuple[float, ...] = (1.3,)
    #: a "start" is checked against "stop" alone (a grammar of the two words, stop
    #: given this many times start's prior) at every one of ``start_check_warps``:
    #: unless "start" wins each time, the answer is None.  A "stop" taken for
    #: "start" would start the robot.  ``start_check_warps=()`` turns it off
    start_over_stop: float = 1.0
    start_check_warps: tuple[float, ...] = (1.0, 1.1, 1.2, 1.3)
    #: low-level noise added before decoding (int16 RMS): digital silence
    #: between words (synthetic or gated audio) upsets pocketsphinx's noise
    #: removal, a real microphone never gives it; fixed seed, so deterministic
    noise_floor: float = 30.0
    #: when decoding as the audio came gives None, the whole utterance is decoded once
    #: more at its end, normalised with its own cepstral mean (``cmn batch``): slower
    #: (the decoding then waits for the end) but it rescues commands the fixed mean
    #: lost; its answer is taken when it is a command (docs/speech.md)
    whole_fallback: bool = True
    #: the cepstral mean every utterance is normalised with (pocketsphinx
    #: ``set_cmn``): decoding as the audio arrives cannot use the utterance's
    #: own mean.  The mean of the tune split's utterances (docs/speech.md);
    #: "" keeps the model's default (``cmninit``)
    cmn_init: str = "49.44,-10.66,-3.69,3.03,-8.15,-1.93,-4.10,-7.41,-3.50,-3.97,-1.26,-1.62,-1.98"
    decoder: tuple[tuple[str, Any], ...] = field(default=(("fwdflat", False),))  #: extra pocketsphinx options


@dataclass(frozen=True)
class Decoded:
    """One utterance decoded: the command (or None) and why."""

    command: Optional[str]  #: a member of :data:`COMMANDS`, or None
    text: str  #: what the language-model decoder heard (fillers removed)
    grammar_text: str  #: what the grammar decoder heard ("" if not run)
    frames: int  #: 10 ms feature frames decoded
    decode_s: float  #: wall time of the decoding left at the end of the utterance (s)
    wall_s: float = 0.0  #: wall time of all of its decoding, as the audio came and at the end (s)


class CommandRecognizer:
    """Offline recognition of :data:`COMMANDS` (see the module docstring).

    ``model_dir``: a pocketsphinx acoustic model directory with its
    ``cmudict-en-us.dict`` and ``en-us.lm.bin`` beside it (default: the
    English model in the pocketsphinx wheel).  Making one takes about a
    second (it builds its language model); reuse it.
    """

    def __init__(self, params: RecognizerParams | None = None, *, model_dir: PathLike | None = None) -> None:
        self.params = params if params is not None else RecognizerParams()
        ps = import_pocketsphinx()
        self._ps = ps
        base = os.fspath(model_dir) if model_dir is not None else ps.get_model_path("en-us")
        hmm = os.path.join(base, "en-us")
        dict_path = os.path.join(base, "cmudict-en-us.dict")
        lm_path = os.path.join(base, "en-us.lm.bin")
        for p in (hmm, dict_path, lm_path):
            if not os.path.exists(p):
                raise SpeechError(f"speech model incomplete: {p} is missing (reinstall pocketsphinx)")
        t0 = time.perf_counter()
        lexicon = _read_lexicon(dict_path)
        vocab = self._vocabulary(ps, lm_path, lexicon)
        with tempfile.TemporaryDirectory(prefix="hatlink-speech-") as tmp:
            d = os.path.join(tmp, "words.dict")
            lm = os.path.join(tmp, "commands.arpa")
            _write_lexicon(d, vocab, lexicon)
            _write_lm(lm, vocab, self.params, ps, lm_path)
            opts = dict(self.params.decoder)
            try:
                self._lm_dec = ps.Decoder(hmm=hmm, dict=d, lm=lm, samprate=RATE_HZ, loglevel="FATAL", **opts)
                self._warp_decs = [
                    ps.Decoder(hmm=hmm, dict=d, lm=lm, samprate=RATE_HZ, loglevel="FATAL", **_warp(w), **opts)
                    for w in self.params.warps
                ]
                self._ss_decs = []
                if self.params.start_check_warps:
                    sd = os.path.join(tmp, "startstop.dict")
                    _write_lexicon(sd, ["start", "stop"], lexicon)
                    w = self.params.start_over_stop
                    if not (w > 0 and math.isfinite(w)):
                        raise SpeechError(f"start_over_stop={w!r}: give a positive weight")
                    gram = f"#JSGF V1.0;\ngrammar startstop;\npublic <c> = /1/ start | /{w:g}/ stop;\n"
                    for warp in self.params.start_check_warps:
                        dec = ps.Decoder(hmm=hmm, dict=sd, lm=None, samprate=RATE_HZ, loglevel="FATAL", **_warp(warp))
                        dec.add_jsgf_string("startstop", gram)
                        dec.activate_search("startstop")
                        self._ss_decs.append(dec)
                self._fsg_dec = None
                if self.params.second_opinion:
                    cd = os.path.join(tmp, "commands.dict")
                    _write_lexicon(cd, _command_words(), lexicon)
                    self._fsg_dec = ps.Decoder(hmm=hmm, dict=cd, lm=None, samprate=RATE_HZ, loglevel="FATAL")
                    self._fsg_dec.add_jsgf_string("commands", _jsgf())
                    self._fsg_dec.activate_search("commands")
            except (RuntimeError, ValueError) as e:
                raise SpeechError(f"pocketsphinx could not load the speech model: {e}") from None
        self.vocabulary_size = len(vocab)
        self.load_s = time.perf_counter() - t0
        self._rng_seed = 20261216
        self._open: Optional[Decoding] = None  #: the utterance being decoded, if any
        log.debug("speech recogniser ready: %d words in %.2f s", len(vocab), self.load_s)

    # -- building ------------------------------------------------------------
    def _vocabulary(self, ps: Any, lm_path: str, lexicon: dict[str, list[str]]) -> list[str]:
        """The command words, then the most frequent plain words that do not sound like one."""
        cmd = _command_words()
        cmd_prons = {p for w in cmd for p in _pronunciations(w, lexicon)}
        lm = ps.NGramModel(ps.Config(loglevel="FATAL"), ps.LogMath(), lm_path)
        ranked = sorted(((lm.prob([w]), w) for w in lexicon if _plain(w)), key=lambda a: (-a[0], a[1]))
        out = list(cmd)
        n = self.params.garbage_words
        for _, w in ranked:
            if len(out) - len(cmd) >= n:
                break
            if w in cmd or any(p in cmd_prons for p in lexicon[w]):
                continue  # the same sound as a command word: it cannot compete fairly
            out.append(w)
        return out

    # -- recognising -----------------------------------------------------------
    def begin(self) -> "Decoding":
        """Start decoding one utterance incrementally: :meth:`Decoding.feed` it audio as it
        arrives, :meth:`Decoding.finish` gives the result (see :class:`Decoding`).

        One utterance at a time per recogniser: beginning another ends the
        one still open, which is then refused (:class:`SpeechError`).
        """
        if self._open is not None:
            self._open._abandon()
        self._open = Decoding(self)
        return self._open

    def decode(self, pcm16: np.ndarray) -> Decoded:
        """Decode one whole utterance (int16 mono at 16 kHz, silence around it is fine)."""
        d = self.begin()
        d.feed(pcm16)
        return d.finish()

    def _decoders(self) -> list[Any]:
        return [self._lm_dec, *self._warp_decs, *([self._fsg_dec] if self._fsg_dec is not None else []), *self._ss_decs]

    def _split(self, texts: list[str]) -> tuple[str, list[str], str, list[str]]:
        """(language model, warps, grammar or "", start check) of texts in :meth:`_decoders`' order."""
        nw = len(self._warp_decs)
        g = 1 + nw + (self._fsg_dec is not None)
        return texts[0], texts[1 : 1 + nw], texts[1 + nw] if self._fsg_dec is not None else "", texts[g:]

    def _decide(self, text: str, gtext: str, wtexts: Iterable[str], ss_texts: Iterable[str]) -> tuple[Optional[str], str]:
        """(the command or None, what was heard) from each decoder's text (the module docstring's rules).

        ``wtexts`` (the warped decodings) and ``ss_texts`` (the start check)
        are read only when a rule needs them, and only as far as it needs.
        """
        command = text if text in COMMANDS else None
        if self._fsg_dec is not None:
            if command is not None and gtext != command:
                log.debug("speech: language model heard %r, grammar %r: rejected", command, gtext)
                command = None
            heard = text.split()
            other_target = heard[:2] == ["switch", "to"] and len(heard) > 2 and heard[2] not in MODES
            if command is None and gtext in COMMANDS and not other_target:
                # the same audio, frequency-warped (another speaker's formants): the
                # competing words must now produce exactly the grammar's command.
                # Not when they clearly heard "switch to" something else ("switch
                # to music", "switch to camera"): the warp would turn that into a mode
                if gtext in wtexts:
                    log.debug("speech: %r heard with a frequency warp (unwarped: %r)", gtext, text)
                    command = text = gtext
        if command == "start" and any(t != "start" for t in ss_texts):
            log.debug("speech: 'start' does not always beat 'stop' alone: rejected")
            command = None
        return command, text

    def recognize_pcm(self, pcm16: np.ndarray, rate_hz: int = RATE_HZ) -> Optional[str]:
        """The command said in these samples (int16 or float in [-1, 1], mono, any rate), or None.

        The audio goes through the endpointing of live audio: the result is
        the first utterance that is a command (see
        :class:`~hatlink.switching.speech_stream.StreamingRecognizer`).
        """
        from .speech_stream import StreamingRecognizer

        stream = StreamingRecognizer(self, rate_hz=rate_hz)
        utts = stream.feed(pcm16) + stream.finish()
        for u in utts:
            if u.command is not None:
                return u.command
        return None

    def recognize_file(self, path: PathLike) -> Optional[str]:
        """The command said in a WAV file, or None (any rate, channels, 8/16/24/32-bit or float).

        Raises :class:`~hatlink.errors.SpeechError` for a file that is not
        a readable WAV.
        """
        return self.recognize_pcm(load_pcm16(path), RATE_HZ)

    def grammar_only(self, pcm16: np.ndarray) -> str:
        """What the command grammar alone hears in one whole utterance (int16 mono, 16 kHz).

        No rejection and no other check: the grammar always names a command
        (or the start of one, "switch to", when its search ends there), so
        this is the most the acoustic model can get right on a clip, the
        accuracy a perfect rejector would reach (``bench/speech.py
        --ceiling``, docs/speech.md).  Not for deciding anything.
        """
        if self._fsg_dec is None:
            raise SpeechError("grammar_only needs the grammar decoder: RecognizerParams(second_opinion=True)")
        x = self._with_noise_floor(pcm16, np.random.default_rng(self._rng_seed))  # as every decoding gets it
        return self._whole(self._fsg_dec, x.tobytes())

    def _with_noise_floor(self, pcm16: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """int16 samples with ``params.noise_floor`` (RMS) of white noise from ``rng`` added."""
        x = np.asarray(pcm16, dtype=np.int16).reshape(-1)
        if self.params.noise_floor > 0 and len(x):
            x = np.clip(x + rng.standard_normal(len(x)) * self.params.noise_floor, -32768, 32767).astype(np.int16)
        return x

    def _decode_whole(self, raw: bytes) -> tuple[Optional[str], str, str]:
        """(command, text, grammar text) of a whole utterance, normalised with its own mean.

        :meth:`_decide`'s rules; the warped decodings and the start check
        are handed to it unevaluated, so each decodes only when the rules
        consult it, and they stop at the first that settles the answer.
        """
        text = self._whole(self._lm_dec, raw)
        gtext = self._whole(self._fsg_dec, raw) if self._fsg_dec is not None else ""
        warps = (self._whole(dec, raw) for dec in self._warp_decs)
        checks = (self._whole(dec, raw) for dec in self._ss_decs)
        command, text = self._decide(text, gtext, warps, checks)
        return command, text, gtext

    @staticmethod
    def _whole(dec: Any, raw: bytes) -> str:
        # from the same front-end state as every utterance; ``full_utt``: the
        # utterance's own cepstral mean (the model's ``cmn batch``)
        with _WARP_LOCK:
            _set_warp(dec)
            dec.reinit_feat()
        dec.start_utt()
        dec.process_raw(raw, False, True)
        dec.end_utt()
        return _words(dec.hyp())


class Decoding:
    """One utterance decoded as its audio arrives (from :meth:`CommandRecognizer.begin`).

    Every decoder of the recogniser (the competing words, their warped
    copies, the grammar, the start check) takes each chunk as it comes
    (``process_raw`` without ``full_utt``), so that at the end of the speech
    only their last frames and the decision are left: :meth:`finish` takes a
    few milliseconds instead of decoding the whole utterance then.  Without
    the whole utterance the cepstral mean cannot be the utterance's own
    (pocketsphinx's ``cmn batch``); it is ``RecognizerParams.cmn_init``, a
    fixed mean (measured on the tune split) that pocketsphinx's live
    normalisation keeps for an utterance this short (it updates after 800
    frames, ``cmn_live.c``).  Each utterance starts from that same state, so
    a result never depends on what was heard before, and the same samples
    in any chunking give the same result.
    """

    def __init__(self, rec: CommandRecognizer) -> None:
        self._rec = rec
        self._decs = rec._decoders()
        self._rng = np.random.default_rng(rec._rng_seed)  # the noise floor, the same for every utterance
        self._live = True
        self.samples = 0  #: samples fed so far (16 kHz)
        self._raw: list[bytes] = []  #: what was fed (noise floor added), for the whole-utterance fallback (only with it)
        self.feed_s = 0.0  #: wall time spent in :meth:`feed` (s)
        t0 = time.perf_counter()
        with _WARP_LOCK:  # the warp's filterbank is built here, from process-wide statics
            for dec in self._decs:
                _set_warp(dec)
                dec.reinit_feat()
                if rec.params.cmn_init:
                    dec.set_cmn(rec.params.cmn_init)
                dec.start_utt()
        self.feed_s += time.perf_counter() - t0

    def _check(self) -> None:
        if not self._live:
            raise SpeechError("this utterance's decoding was ended (another began on the same recogniser); begin a new one")

    def feed(self, pcm16: np.ndarray) -> None:
        """More of the utterance (int16 mono at 16 kHz, any length)."""
        self._check()
        t0 = time.perf_counter()
        x = self._rec._with_noise_floor(pcm16, self._rng)
        if len(x):
            raw = x.tobytes()
            if self._rec.params.whole_fallback:
                self._raw.append(raw)  # kept only for the fallback
            for dec in self._decs:
                dec.process_raw(raw, False, False)
            self.samples += len(x)
        self.feed_s += time.perf_counter() - t0

    def partial(self) -> tuple[Optional[str], str]:
        """(command, text) decided on what the decoders have heard so far; the utterance goes on.

        Without the start check (that is for :meth:`finish`): used to tell
        whether the utterance so far is only the start of a command
        ("switch to", a pause) and should wait for the rest.
        """
        self._check()
        rec = self._rec
        # the start check's decoders are last; their hypotheses are not needed here
        text, wtexts, gtext, _ = rec._split([_words(dec.hyp()) for dec in self._decs[: len(self._decs) - len(rec._ss_decs)]])
        return rec._decide(text, gtext, wtexts, [])

    def finish(self) -> Decoded:
        """The end of the utterance: the decision (``decode_s`` is this call's wall time)."""
        self._check()
        t0 = time.perf_counter()
        self._live = False
        if self._rec._open is self:
            self._rec._open = None
        texts = []
        for dec in self._decs:
            dec.end_utt()
            texts.append(_words(dec.hyp()))
        rec = self._rec
        text, wtexts, gtext, ss_texts = rec._split(texts)
        command, text = rec._decide(text, gtext, wtexts, ss_texts)
        if command is None and rec.params.whole_fallback and self._raw:
            command, whole_text, whole_g = rec._decode_whole(b"".join(self._raw))
            if command is not None:
                log.debug("speech: %r heard in the whole utterance (as it came: %r)", command, text)
                text, gtext = whole_text, whole_g
        self._raw = []
        took = time.perf_counter() - t0
        self.feed_s += took
        return Decoded(command, text, gtext, rec._lm_dec.n_frames(), took, self.feed_s)

    def _abandon(self) -> None:
        if self._live:
            self._live = False
            for dec in self._decs:
                dec.end_utt()


def _words(h: Any) -> str:
    return "" if h is None else " ".join(_base_word(w) for w in h.hypstr.split() if w not in _FILLERS)


# -- lexicon and language model ------------------------------------------------
#: pocketsphinx keeps the frequency warp's parameters in process-wide statics
#: (fe_warp_inverse_linear.c: ``params``, ``is_neutral``, ``p_str``) and skips
#: a new setting whose text equals the last one, even when an unwarped front
#: end has reset ``is_neutral`` since: a warped decoder made or reinitialised
#: after an unwarped one would then run unwarped.  Each warped reinit gets a
#: text that differs from the previous one (a trailing space, which the
#: parser ignores), and decoding holds this lock so that no other front end
#: is built in between.
_WARP_LOCK = threading.RLock()
_warp_flip = [0]


def _set_warp(dec: Any) -> None:
    cfg = dec.config
    w = cfg["warp_params"]
    if w:
        _warp_flip[0] ^= 1
        cfg["warp_params"] = w.strip() + " " * _warp_flip[0]


def _warp(factor: float) -> dict[str, str]:
    """pocketsphinx front-end options for a frequency warp (1: none)."""
    if not (0.5 <= factor <= 2.0):
        raise SpeechError(f"frequency warp {factor!r}: give a factor between 0.5 and 2 (1 is none)")
    return {} if factor == 1.0 else {"warp_type": "inverse_linear", "warp_params": f"{factor:g}"}



def _command_words() -> list[str]:
    seen: list[str] = []
    for c in COMMANDS:
        for w in c.split():
            if w not in seen:
                seen.append(w)
    return seen


def _plain(word: str) -> bool:
    return word.isalpha() and word.isascii() and len(word) > 1 or word in ("a", "i")


def _base_word(w: str) -> str:
    return re.sub(r"\(\d+\)$", "", w)


def _read_lexicon(path: str) -> dict[str, list[str]]:
    lex: dict[str, list[str]] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            parts = line.split()
            if len(parts) < 2:
                continue
            lex.setdefault(_base_word(parts[0]), []).append(" ".join(parts[1:]))
    for w, extra in _EXTRA_PRONUNCIATIONS.items():
        lex.setdefault(w, [])
        lex[w] += [p for p in extra if p not in lex[w]]
    return lex


def _pronunciations(word: str, lexicon: dict[str, list[str]]) -> list[str]:
    if word not in lexicon:
        raise SpeechError(f"the speech model's dictionary has no {word!r}")
    return lexicon[word]


def _write_lexicon(path: str, words: Iterable[str], lexicon: dict[str, list[str]]) -> None:
    with open(path, "w", encoding="utf-8") as f:
        for w in words:
            for i, p in enumerate(_pronunciations(w, lexicon)):
                f.write(f"{w} {p}\n" if i == 0 else f"{w}({i + 1}) {p}\n")


def _jsgf() -> str:
    modes = " | ".join(MODES)
    return f"#JSGF V1.0;\ngrammar commands;\npublic <command> = start | stop | switch to ({modes});\n"


def _write_lm(path: str, vocab: list[str], params: RecognizerParams, ps: Any, lm_path: str) -> None:
    """An ARPA trigram model: the commands with prior ``command_logp``, other words by frequency.

    Ordinary words get their unigram probabilities from the shipped model,
    scaled to the mass ``1 - 10**command_logp``; a command is a chain of
    bigrams/trigrams from the sentence start.  Words after a command, or a
    command word inside ordinary speech, fall back on the unigrams.
    """
    command_logp, after_logp = params.command_logp, params.after_command_logp
    if not (command_logp < 0.0 and math.isfinite(command_logp)):
        raise SpeechError(f"command_logp={command_logp!r}: give a log10 probability below 0")
    big = ps.NGramModel(ps.Config(loglevel="FATAL"), ps.LogMath(), lm_path)
    l10 = math.log10(1.0001)  # pocketsphinx's log base
    base = {w: big.prob([w]) * l10 * params.frequency_power for w in vocab}
    total = math.log10(sum(10.0**v for v in base.values()))
    other_mass = math.log10(1.0 - 10.0**command_logp)
    uni = {w: v - total + other_mass for w, v in base.items()}
    each = command_logp - math.log10(len(COMMANDS))
    switch = [c.split() for c in COMMANDS if c.startswith("switch to ")]
    bi: dict[tuple[str, str], float] = {}
    tri: dict[tuple[str, str, str], float] = {}
    for c in COMMANDS:
        w = c.split()
        if len(w) == 1:
            bi[("<s>", w[0])] = each
            bi[(w[0], "</s>")] = 0.0
    bi[("<s>", "switch")] = each + math.log10(len(switch))
    bi[("switch", "to")] = 0.0
    for _, _, mode in switch:
        tri[("switch", "to", mode)] = -math.log10(len(switch))
        bi[("to", mode)] = uni[mode]  # pocketsphinx wants the trigram's own bigram; ordinary odds
        bi[(mode, "</s>")] = 0.0
    lines = ["\\data\\", f"ngram 1={len(uni) + 2}", f"ngram 2={len(bi)}", f"ngram 3={len(tri)}", "", "\\1-grams:"]
    lines += ["-1.0000 </s> 0.0000", "-99.0000 <s> 0.0000"]
    ends = {c.split()[-1] for c in COMMANDS}
    lines += [f"{v:.4f} {w} {after_logp if w in ends else 0.0:.4f}" for w, v in uni.items()]
    lines += ["", "\\2-grams:"] + [f"{v:.4f} {a} {b} 0.0000" for (a, b), v in bi.items()]
    lines += ["", "\\3-grams:"] + [f"{v:.4f} {a} {b} {c}" for (a, b, c), v in tri.items()]
    lines += ["", "\\end\\", ""]
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines))
