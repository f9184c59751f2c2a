"""The speech test set: commands and out-of-grammar phrases spoken by espeak-ng, made on demand.

Nothing here is recorded or committed: :func:`build` runs ``espeak-ng``
(the Debian package) for every clip and adds noise with numpy, from a
seed derived from the clip's name, so the set is the same on every
machine with the same espeak-ng.  Clips are cached as WAV files (at
espeak-ng's own 22 050 Hz, so the recogniser's resampling is part of every
measurement) in a folder keyed by the espeak-ng version.

The set (docs/speech.md):

* every command of :data:`~hatlink.switching.speech.COMMANDS` in every
  voice, at 130, 175 and 220 words per minute, clean and with white noise
  at 20 dB SNR (the speech's power over the noise's);
* out-of-grammar phrases: near misses and everyday sentences, clean;
* two splits with no voice and no phrase in common: **tune** (the
  parameters were chosen on it) and **held-out** (the figures reported);
  the near misses the issue names ("and", "end", "switch to camera",
  "repeat") are held out;
* minimal pairs ("star", "stock", "stopped", …: one sound away from a
  command) are a third group, reported on their own.

Real voices: :func:`human_recordings` reads the 14 recordings of people
(read sentences, playing cards, digits) that Debian's
``pocketsphinx-testdata`` package installs.  None of them is a command, so
each must give None; the free decoding's word error rate on them shows
how much better the acoustic model hears people than espeak-ng.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

from ..errors import SpeechError
from .audio import load_pcm16, to_mono, to_pcm16, write_wav
from .feedback import espeak_wav
from .speech import COMMANDS

__all__ = [
    "Clip",
    "HELD_OUT_PHRASES",
    "HELD_OUT_VOICES",
    "MINIMAL_PAIRS",
    "SPEEDS_WPM",
    "TUNE_PHRASES",
    "TUNE_VOICES",
    "build",
    "clips",
    "espeak_version",
    "human_recordings",
]

TUNE_VOICES = ("en-us", "en-gb+f2", "en-us+m3", "en-gb-x-rp+f4")
HELD_OUT_VOICES = ("en-gb-scotland+m1", "en-029+f1", "en-us-nyc+m5", "en-gb-x-gbclan+f3")
SPEEDS_WPM = (130, 175, 220)
NOISE_SNR_DB: tuple[Optional[float], ...] = (None, 20.0)
LEAD_S = 0.4  #: silence before and after each phrase (s)

TUNE_PHRASES = (
    "send",
    "stand",
    "switch",
    "switch to",
    "drive",
    "arm",
    "switch to lights",
    "switch to music",
    "switch it off",
    "turn to the door",
    "grip",
    "alarm",
    "what time is it",
    "can you pass me the water",
    "I am thirsty",
    "thank you very much",
    "good morning",
    "turn on the television",
    "hello there",
    "the weather is nice today",
    "please call my nurse",
    "open the window",
)
HELD_OUT_PHRASES = (
    "and",
    "end",
    "switch to camera",
    "repeat",
    "switch on the light",
    "switch to camera mode",
    "dive",
    "harm",
    "gripping",
    "wrist watch",
    "where are my glasses",
    "I would like some tea",
    "let us watch a movie",
    "how are you doing",
    "it is cold in here",
    "I need a break",
    "put it on the table",
    "my name is Alex",
    "see you tomorrow",
    "that is wonderful",
    "could you turn the radio down",
    "the cat is sleeping on the sofa",
)
MINIMAL_PAIRS = ("star", "stock", "stab", "starch", "stopped", "shop", "strive", "arms")


@dataclass(frozen=True)
class Clip:
    """One clip of the set: what is said, how, and what the right answer is."""

    text: str
    voice: str  #: espeak-ng voice (-v)
    speed_wpm: int  #: espeak-ng speed (-s)
    snr_db: Optional[float]  #: white noise at this SNR, or None (clean)
    group: str  #: "command", "oog" (out of grammar) or "minimal"
    split: str  #: "tune" or "held-out"

    @property
    def expected(self) -> Optional[str]:
        """The right answer: the command, or None."""
        return self.text if self.group == "command" else None

    @property
    def key(self) -> str:
        snr = "clean" if self.snr_db is None else f"snr{self.snr_db:g}"
        return f"{self.text}|{self.voice}|{self.speed_wpm}|{snr}"

    @property
    def filename(self) -> str:
        return hashlib.sha1(self.key.encode()).hexdigest()[:20] + ".wav"


def clips(split: str = "held-out", groups: Iterable[str] = ("command", "oog")) -> list[Clip]:
    """The clips of a split ("tune", "held-out" or "all") and groups, in a fixed order."""
    if split not in ("tune", "held-out", "all"):
        raise ValueError(f"split must be 'tune', 'held-out' or 'all', not {split!r}")
    groups = tuple(groups)
    out: list[Clip] = []
    for sp, voices, phrases in (("tune", TUNE_VOICES, TUNE_PHRASES), ("held-out", HELD_OUT_VOICES, HELD_OUT_PHRASES)):
        if split not in (sp, "all"):
            continue
        for v in voices:
            for s in SPEEDS_WPM:
                if "command" in groups:
                    out += [Clip(c, v, s, n, "command", sp) for c in COMMANDS for n in NOISE_SNR_DB]
                if "oog" in groups:
                    out += [Clip(p, v, s, None, "oog", sp) for p in phrases]
                if "minimal" in groups:
                    out += [Clip(p, v, s, None, "minimal", sp) for p in MINIMAL_PAIRS]
    return out


def espeak_version(program: str = "espeak-ng") -> str:
    """espeak-ng's version line; :class:`SpeechError` if it is not installed."""
    exe = shutil.which(program)
    if exe is None:
        raise SpeechError("espeak-ng is not installed: on Debian/Ubuntu `sudo apt install espeak-ng` (tools/apt-packages.txt)")
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False)
    return out.stdout.strip()


def default_cache() -> Path:
    """Where clips are kept: a folder under the system's temporary directory."""
    return Path(tempfile.gettempdir()) / "hatlink-speech-set"


def synthesize(clip: Clip, program: str = "espeak-ng") -> tuple[np.ndarray, int]:
    """(int16 samples, rate in Hz) of one clip: espeak-ng, silence around it, the noise."""
    try:
        x, info = espeak_wav(clip.text, clip.voice, clip.speed_wpm, program=program)
    except SpeechError as e:
        raise SpeechError(f"{clip.key}: {e}") from None
    speech = to_mono(x)
    lead = np.zeros(int(LEAD_S * info.rate_hz))
    y = np.concatenate([lead, speech, lead])
    if clip.snr_db is not None:
        active = speech[np.abs(speech) > 0.01]  # the speech's own power, not its pauses
        p_sig = float(np.mean(active**2)) if len(active) else 1e-6
        rng = np.random.default_rng(zlib.crc32(clip.key.encode()))
        y = y + rng.standard_normal(len(y)) * np.sqrt(p_sig / 10.0 ** (clip.snr_db / 10.0))
    return to_pcm16(y), info.rate_hz


def build(selection: Iterable[Clip], cache_dir: os.PathLike[str] | str | None = None) -> list[tuple[Clip, Path]]:
    """Make (or reuse) the WAV of every clip: [(clip, path)], in the order given."""
    root = Path(cache_dir) if cache_dir is not None else default_cache()
    version = hashlib.sha1(espeak_version().encode()).hexdigest()[:8]
    folder = root / f"espeak-{version}"
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c in selection:
        p = folder / c.filename
        if not p.exists():
            pcm, rate = synthesize(c)
            tmp = p.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")  # one per writer
            write_wav(tmp, pcm, rate)
            os.replace(tmp, p)  # never a half-written clip in the cache
        out.append((c, p))
    return out


#: where Debian's pocketsphinx-testdata puts its recordings
TESTDATA_DIR = Path("/usr/share/pocketsphinx/test/data")

#: its recordings of people (16 kHz mono; path under TESTDATA_DIR → what is said, from the
#: package's transcription files and file names; "" where it gives none): CMU's test
#: recordings and LibriVox readings (public domain), none of them a command
HUMAN_RECORDINGS: tuple[tuple[str, str], ...] = (
    ("cards/001.wav", "ten of clubs"),
    ("cards/002.wav", "four queen of clubs"),
    ("cards/003.wav", "seven of clubs"),
    ("cards/004.wav", "five five"),
    ("cards/005.wav", "eight of spades four of clubs seven of hearts"),
    ("librivox/sense_and_sensibility_01_austen_64kb-0870.wav", "and mister john dashwood had then leisure to "
     "consider how much there might be prudently in his power to do for them"),
    ("librivox/sense_and_sensibility_01_austen_64kb-0880.wav", "he was not an ill disposed young man"),
    ("librivox/sense_and_sensibility_01_austen_64kb-0890.wav",
     "unless to be rather cold hearted and rather selfish is to be ill disposed"),
    ("librivox/sense_and_sensibility_01_austen_64kb-0920.wav",
     "had he married a more amiable woman he might have been made still more respectable than he was"),
    ("librivox/sense_and_sensibility_01_austen_64kb-0930.wav", "he might even have been made amiable himself"),
    ("goforward.raw", "go forward ten meters"),
    ("numbers.raw", ""),  # what is said is not written down with these two ("": none of it is a command)
    ("something.raw", ""),
    ("tidigits/dhd.2934z.raw", "two nine three four zero"),
)


def human_recordings(root: os.PathLike[str] | str | None = None) -> list[tuple[str, np.ndarray, str]]:
    """[(name, int16 samples at 16 kHz, what is said)] of :data:`HUMAN_RECORDINGS`.

    ``.raw`` files are headerless 16-bit little-endian mono at 16 kHz
    (pocketsphinx's own test data); WAVs are read and resampled as
    :meth:`~hatlink.switching.speech.CommandRecognizer.recognize_file`
    does.  :class:`SpeechError` when the package is not installed.
    """
    base = Path(root) if root is not None else TESTDATA_DIR
    out = []
    for rel, text in HUMAN_RECORDINGS:
        p = base / rel
        if not p.is_file():
            raise SpeechError(f"{p} is missing: the recordings of people come with Debian's pocketsphinx-testdata "
                              "(`sudo apt install pocketsphinx-testdata`, in tools/apt-packages.txt)")
        pcm = np.fromfile(p, dtype="<i2").astype(np.int16) if p.suffix == ".raw" else load_pcm16(p)
        out.append((rel, pcm, text))
    return out
