"""Measure the speech recogniser on the espeak-ng set: accuracy, rejection, time to a result.

    python bench/speech.py [--split held-out|tune|all] [--groups command,oog,minimal,human]
                           [--set NAME=VALUE ...] [--endpoint NAME=VALUE ...] [--ceiling]
                           [--voices V,V,...] [--speeds N,N,...] [--cache DIR] [--show N]

The set (hatlink.switching.speech_corpus) is made with espeak-ng on first use
and cached.  Each clip is read and resampled as recognize_file does, then fed to a
StreamingRecognizer in 30 ms blocks, as a microphone delivers it (the
result is recognize_file's: the tests check that the two agree):

* command accuracy: the commands recognised as themselves (clean and 20 dB SNR);
* out-of-grammar rejection: the near misses and sentences that gave None;
* minimal pairs ("star", "stock", …), on their own;
* ``human``: the 14 recordings of people in Debian's pocketsphinx-testdata
  (none a command): how many give None, and the word error rate of the
  competing-words decoding where the words are known (how well the model
  hears people, against espeak-ng's voices);
* ``--ceiling``: the command grammar alone on every command clip, no
  rejection: the most the acoustic model gets right, what a perfect
  rejector would reach;
* safety: stop heard as start (must be 0), any near miss taken for a command;
* time to a result after the audio ends: for recognize_file, the decoding
  after the last sample (wall and CPU); for streaming, from the end of the
  speech to the result: the endpointing's silence, plus what is left of the
  decoding there (the audio is decoded as it comes);
* the decoding's wall time per second of utterance audio (below 1: it keeps
  up with a microphone, on this machine);
* from the start of a clip (a shake, with 0.4 s of reaction time before the
  words) to the action, for the commands: what a listening window takes.

``--set`` changes a RecognizerParams field, ``--endpoint`` an EndpointParams one (for tuning on ``--split tune``;
the defaults were chosen that way and the held-out split reported).
CI does not run this file; host/tests/test_speech_recognition.py asserts
the figures with margins.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

from hatlink.switching import speech_corpus as corpus  # noqa: E402
from hatlink.switching.audio import load_pcm16  # noqa: E402
from hatlink.switching.speech import CommandRecognizer, RecognizerParams  # noqa: E402

from hatlink.switching.speech_stream import FRAME_SAMPLES, EndpointParams, StreamingRecognizer, Utterance  # noqa: E402


def _fields(cls: type, sets: list[str]) -> dict[str, object]:
    """NAME=VALUE strings → keyword arguments of the dataclass ``cls`` (typed as its defaults)."""
    kw: dict[str, object] = {}
    default = cls()
    for s in sets:
        name, _, value = s.partition("=")
        field_type = type(getattr(default, name))
        if field_type is bool:
            kw[name] = value.lower() in ("1", "true", "yes")
        elif field_type is tuple:  # warps=1.2,1.3 (empty: none)
            kw[name] = tuple(float(v) for v in value.split(",") if v.strip())
        else:
            kw[name] = field_type(value)
    return kw


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="held-out", choices=["held-out", "tune", "all"])
    ap.add_argument("--groups", default="command,oog,minimal,human",
                    help="command, oog, minimal, human (comma separated; default: all)")
    ap.add_argument("--ceiling", action="store_true",
                    help="also decode each command clip with the grammar alone (no rejection): the acoustic model's limit")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a RecognizerParams field")
    ap.add_argument("--endpoint", action="append", default=[], metavar="NAME=VALUE", help="an EndpointParams field")
    ap.add_argument("--cache", default=None, help="where the clips are kept (default: a temp folder)")
    ap.add_argument("--show", type=int, default=12, help="how many errors to list")
    ap.add_argument("--voices", default="", help="only these voices, comma separated (a subset while tuning)")
    ap.add_argument("--speeds", default="", help="only these speeds (words per minute), comma separated")
    a = ap.parse_args(argv)

    params = RecognizerParams(**_fields(RecognizerParams, a.set))  # type: ignore[arg-type]
    ep_params = EndpointParams(**_fields(EndpointParams, a.endpoint))  # type: ignore[arg-type]
    t0 = time.perf_counter()
    rec = CommandRecognizer(params)
    print(f"recogniser: {rec.vocabulary_size} words, loaded in {time.perf_counter() - t0:.2f} s; {params}")
    voices = {v for v in a.voices.split(",") if v}
    speeds = {int(w) for w in a.speeds.split(",") if w}
    groups = [g for g in a.groups.split(",") if g]
    unknown = set(groups) - {"command", "oog", "minimal", "human"}
    if unknown:
        ap.error(f"unknown group(s) {', '.join(sorted(unknown))}: give command, oog, minimal or human")
    chosen = [c for c in corpus.clips(a.split, [g for g in groups if g != "human"])
              if (not voices or c.voice in voices) and (not speeds or c.speed_wpm in speeds)]
    clips = corpus.build(chosen, a.cache)
    print(f"set: {len(clips)} clips ({a.split}), espeak: {corpus.espeak_version()}")

    ok: Counter[str] = Counter()
    n: Counter[str] = Counter()
    per_voice: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    errors: list[str] = []
    stop_as_start = 0
    after_end_wall: list[float] = []
    after_end_cpu: list[float] = []
    speech_end_to_result: list[float] = []
    speech_end_to_command: list[float] = []  # of the utterances that gave a command
    decode_wall: list[float] = []
    realtime: list[float] = []  # decoding wall time per second of utterance audio
    clip_start_to_action: list[float] = []
    ceiling: Counter[str] = Counter()  # voice → commands the grammar alone got right
    ceiling_errors: list[str] = []
    oog_edits = oog_words = 0  # the competing words' word error rate on the phrases (espeak-ng's voices)
    for clip, path in clips:
        # one pass, as a microphone delivers audio (30 ms blocks); the result is
        # recognize_file's (the tests check that streaming and files agree)
        pcm = load_pcm16(path)
        stream = StreamingRecognizer(rec, params=ep_params)
        utts = _feed_blocks(stream, pcm)
        end_w, end_c = time.perf_counter(), time.process_time()
        utts += stream.finish()
        after_end_wall.append(time.perf_counter() - end_w)
        after_end_cpu.append(time.process_time() - end_c)
        got = next((u.command for u in utts if u.command is not None), None)
        right = got == clip.expected
        if clip.group == "oog":
            e, w = _wer(clip.text, " ".join(u.text for u in utts))
            oog_edits, oog_words = oog_edits + e, oog_words + w
        if a.ceiling and clip.group == "command":
            g = rec.grammar_only(pcm)
            ceiling[clip.voice] += g == clip.expected
            if g != clip.expected:
                ceiling_errors.append(f"{clip.key} → {g!r}")
        n[clip.group] += 1
        ok[clip.group] += right
        if clip.group == "command":
            per_voice[clip.voice][0] += right
            per_voice[clip.voice][1] += 1
            stop_as_start += clip.text == "stop" and got == "start"
            if utts:
                u = utts[0]
                # the audio is decoded as it comes; decode_s is what is left of the
                # decoding after the endpoint (decided_s)
                speech_end_to_result.append(u.decided_s - u.end_s + u.decode_s)
                if u.command is not None:
                    speech_end_to_command.append(u.decided_s - u.end_s + u.decode_s)
                decode_wall.append(u.decode_wall_s)
                realtime.append(u.decode_wall_s / max(1e-3, u.decided_s - u.start_s + ep_params.preroll_s))
                clip_start_to_action.append(u.decided_s + u.decode_s)
        if not right:
            errors.append(f"{clip.group:8} {clip.key:55} → {got}  (heard {' / '.join(u.text for u in utts) or 'nothing'})")

    def rate(g: str) -> str:
        return f"{ok[g]}/{n[g]} = {100.0 * ok[g] / n[g]:.1f} %" if n[g] else "-"

    print()
    print(f"command accuracy            {rate('command')}")
    print(f"out-of-grammar rejection    {rate('oog')}")
    print(f"minimal pairs rejected      {rate('minimal')}")
    if oog_words:
        print(f"word error rate, phrases    {oog_edits}/{oog_words} = {100.0 * oog_edits / oog_words:.0f} % "
              "(the competing words' decoding of espeak-ng's voices)")
    print(f"stop heard as start         {stop_as_start}")
    print("per voice (commands):       " + ", ".join(f"{v} {a_}/{b}" for v, (a_, b) in per_voice.items()))
    if a.ceiling and n["command"]:
        c_ok = sum(ceiling.values())
        print(f"grammar alone (ceiling)     {c_ok}/{n['command']} = {100.0 * c_ok / n['command']:.1f} %  "
              "(no rejection: the most the acoustic model gets right)")
        print("  per voice:                " + ", ".join(f"{v} {ceiling[v]}/{b}" for v, (_, b) in per_voice.items()))
        for e in ceiling_errors:
            print("    " + e)
    if "human" in groups:
        _human(rec, ep_params)
    if not clips:
        return 0
    print()
    print(f"decoding after the stream ends: p50 {pct(after_end_wall, 50) * 1000:.0f} ms, p90 {pct(after_end_wall, 90) * 1000:.0f} ms wall"
          f" (CPU p50 {pct(after_end_cpu, 50) * 1000:.0f} ms, p90 {pct(after_end_cpu, 90) * 1000:.0f} ms)")
    print(f"end of speech → result (streaming, endpointing + decoding): p50 {pct(speech_end_to_result, 50):.2f} s, "
          f"p90 {pct(speech_end_to_result, 90):.2f} s; when it is a command p50 {pct(speech_end_to_command, 50):.2f} s, "
          f"p90 {pct(speech_end_to_command, 90):.2f} s")
    print(f"decoding (wall, all of it: as the audio came and at the end): "
          f"p50 {pct(decode_wall, 50) * 1000:.0f} ms, p90 {pct(decode_wall, 90) * 1000:.0f} ms, max {max(decode_wall, default=0) * 1000:.0f} ms; "
          f"per second of utterance audio p50 {pct(realtime, 50):.2f} s, p90 {pct(realtime, 90):.2f} s, max {max(realtime, default=0):.2f} s")
    print(f"clip start → action (0.4 s reaction + words + endpoint + decoding): p50 {pct(clip_start_to_action, 50):.2f} s, "
          f"p90 {pct(clip_start_to_action, 90):.2f} s")
    if errors and a.show:
        print(f"\nerrors ({len(errors)}, first {a.show}):")
        for e in errors[: a.show]:
            print("  " + e)
    return 0


def _feed_blocks(stream: StreamingRecognizer, pcm: np.ndarray) -> list[Utterance]:
    """``pcm`` fed in 30 ms blocks, as a microphone delivers it: the utterances that ended."""
    utts: list[Utterance] = []
    for i in range(0, len(pcm), FRAME_SAMPLES):
        utts += stream.feed(pcm[i : i + FRAME_SAMPLES])
    return utts


def _wer(ref: str, hyp: str) -> tuple[int, int]:
    """(word edits, reference words): Levenshtein distance over words."""
    r, h = ref.split(), hyp.split()
    d = list(range(len(h) + 1))
    for i, rw in enumerate(r, 1):
        prev, d[0] = d[0], i
        for j, hw in enumerate(h, 1):
            prev, d[j] = d[j], min(d[j] + 1, d[j - 1] + 1, prev + (rw != hw))
    return d[len(h)], len(r)


def _human(rec: CommandRecognizer, ep_params: EndpointParams) -> None:
    """The recordings of people (pocketsphinx-testdata): rejected, and how well they are heard."""
    recs = corpus.human_recordings()
    rejected = 0
    edits = words = 0
    lines = []
    for name, pcm, said in recs:
        stream = StreamingRecognizer(rec, params=ep_params)
        utts = _feed_blocks(stream, pcm) + stream.finish()
        got = next((u.command for u in utts if u.command is not None), None)
        rejected += got is None
        heard = " ".join(u.text for u in utts)
        if said:
            e, w = _wer(said, heard)
            edits, words = edits + e, words + w
        lines.append(f"{name:56} → {got}  (heard {heard!r})")
    print(f"people (pocketsphinx-testdata): {rejected}/{len(recs)} rejected; competing-words decoding's "
          f"word error rate {edits}/{words} = {100.0 * edits / max(1, words):.0f} % where the words are known")
    for line in lines:
        print("  " + line)


if __name__ == "__main__":
    sys.exit(main())
