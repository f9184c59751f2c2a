"""The whole mode switch by speech, on the virtual hat: from the end of the shake to the new mode.

    python bench/switch_latency.py [--voices V,V,...] [--wpm N,N,...] [--reaction S]

Each run is ``hatlink demo --speech`` on ``sim:blanket``: the real firmware in
the MicroPython VM streams the scripted head motion (four head shakes, each
followed by "switch to <mode>"); the session's shake detector opens the
listening window; espeak-ng says the command after ``--reaction`` seconds of
silence; the audio goes frame by frame through the real streaming recogniser
(endpointing and decoding, the decoding's measured time counted); the mode
is active when the session applies the action.  Per switch:

* from the end of the shake's motion (the script knows it) to the new mode:
  the issue's figure (the original HAT: 4.1 s median, 5.7 s p90 from its shake
  detection to the mode change, in the study recordings);
* from the shake's detection to the new mode;
* from the end of the words (the last sample above -40 dBFS of the
  synthesised phrase, as played) to the new mode: what the recogniser and
  the session add after the user has spoken (endpointing silence and the
  decoding left), the part a recogniser can cut;
* switches that never came (a missed or wrong command: the robot stays stopped).

Voices and speeds default to every voice of the speech test set (tune and
held-out) at 130, 175 and 220 words per minute: 24 runs, 96 switches.
CI does not run this file (host/tests/test_demo_speech.py runs one session).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

from hatlink.demo import run_demo  # noqa: E402
from hatlink.switching import speech_corpus as corpus  # noqa: E402


def _last_sound_s(pcm: np.ndarray, rate_hz: int = 16000) -> float:
    """Time of the last sample above -40 dBFS in an int16 clip (s from its start)."""
    loud = np.nonzero(np.abs(pcm.astype(np.int32)) > 328)[0]
    return float(loud[-1] + 1) / rate_hz if len(loud) else 0.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--voices", default=",".join(corpus.TUNE_VOICES + corpus.HELD_OUT_VOICES),
                    help="espeak-ng voices, comma separated (default: all voices of the speech test set)")
    ap.add_argument("--wpm", default="130,175,220", help="speeds in words per minute, comma separated")
    ap.add_argument("--reaction", type=float, default=0.3, metavar="S",
                    help="silence from the end of the shake to the first word (default 0.3 s)")
    args = ap.parse_args(argv)
    voices = [v for v in args.voices.split(",") if v]
    speeds = [int(w) for w in args.wpm.split(",") if w]
    from_end: list[float] = []
    from_detect: list[float] = []
    from_words: list[float] = []
    by_wpm: dict[int, list[float]] = {}  # speed → end of shake → new mode
    missed: list[str] = []
    n_runs = len(voices) * len(speeds)
    t_all = time.monotonic()
    for i, voice in enumerate(voices):
        for j, wpm in enumerate(speeds):
            t0 = time.monotonic()
            res = run_demo("sim:blanket", capture=None, figure=None, speech=True, voice=voice, wpm=wpm,
                           reaction_s=args.reaction)
            s = res.session
            op = s.operator
            requests = list(op.requests)  # type: ignore[attr-defined]
            got = [0] * len(requests)
            # the end of the words in each mode's phrase (s from the start of its clip)
            words_end = {m: _last_sound_s(pcm) for m, pcm in op.clips.items()}  # type: ignore[attr-defined]
            played = dict(op.said)  # type: ignore[attr-defined]
            for n, r in enumerate(requests):
                shakes = [t for t in s.shakes if r.t_s - 0.5 <= t <= r.t_s + 3.0]
                if not shakes:
                    missed.append(f"{voice}@{wpm}: the shake at {r.t_s:.1f} s was not detected")
                    continue
                # the first decision after the shake is the answer to it
                after = [(at, a, m) for at, a, m in s.actions if at >= shakes[0] and a != "start"]
                if not after or after[0][1:] != ("mode", r.mode):
                    what = f"{after[0][1]} {after[0][2] or ''}".strip() if after else "nothing"
                    missed.append(f"{voice}@{wpm}: after the shake at {r.t_s:.1f} s, {what} instead of {r.mode}")
                    continue
                got[n] = 1
                at = after[0][0]
                from_detect.append(at - shakes[0])
                if r.end_s is not None:
                    from_end.append(at - r.end_s)
                    by_wpm.setdefault(wpm, []).append(at - r.end_s)
                t_said = next((t for t in played if t >= shakes[0] - 1e-9), None)
                if t_said is not None:
                    # the phrase plays from the shake, after waiting for the motion's end
                    start = max(t_said, r.end_s if r.end_s is not None else t_said)
                    from_words.append(at - (start + words_end[r.mode]))
            k = i * len(speeds) + j + 1
            print(f"[{k}/{n_runs}] {voice} at {wpm} wpm: {sum(got)}/{len(requests)} switches, "
                  f"{time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
    total = len(from_detect) + len(missed)

    def pct(x: list[float], q: float) -> str:
        return f"{np.percentile(x, q):.2f} s" if x else "-"

    print(f"\nwhole switch by speech on the virtual hat (sim:blanket, {n_runs} runs, reaction {args.reaction:g} s; "
          f"{time.monotonic() - t_all:.0f} s)")
    print(f"switches made             {len(from_detect)}/{total} (a wrong or missed command leaves the robot stopped)")
    print(f"end of shake → new mode   p50 {pct(from_end, 50)}, p90 {pct(from_end, 90)}, max {pct(from_end, 100)}")
    for w, xs in sorted(by_wpm.items()):
        print(f"  at {w} wpm               p50 {pct(xs, 50)}, p90 {pct(xs, 90)} ({len(xs)} switches)")
    print(f"detection → new mode      p50 {pct(from_detect, 50)}, p90 {pct(from_detect, 90)}")
    print(f"end of words → new mode   p50 {pct(from_words, 50)}, p90 {pct(from_words, 90)}, max {pct(from_words, 100)}"
          " (endpointing silence + decoding left)")
    for m in missed:
        print("  " + m)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
