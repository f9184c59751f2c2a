"""Export time of a long capture: ``hatlink export`` on a 30-minute session.

    python bench/export_mcap.py [--minutes M] [--repeat R] [--capture FILE]

Builds a capture of M minutes (default 30) at 20 Hz from the virtual hat at
``speed=max`` (the firmware in the MicroPython VM, on its fake clock): one
recording of the blanket task of the paper's Fig. 3 (``sim:blanket``, 50 s),
its packets repeated back to back with sequence numbers, hat clock and host
times running on, so the head tilts, shakes and switches modes all along.
That capture has no recorded decisions, so the export re-runs it with the
documented assumption (start 1 s after the first usable frame, each shake selects the next mode).
Then times :func:`hatlink.ros2.mcap_export.export_capture` R times (default
3; wall time and CPU time of this process, best of R) and prints the
capture's frames and records, the messages written, the MCAP file's size and
the time per record, then the peak of Python allocations during one more
(untimed) export.  ``--capture FILE`` exports that capture instead of
recording one.  Needs the ``ros2`` extra.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import tracemalloc
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

import hatlink  # noqa: E402
from hatlink import capture  # noqa: E402
from hatlink.protocol import SEQ_MOD, TIME_MOD, Frame, Status, encode  # noqa: E402
from hatlink.ros2.mcap_export import DECISIONS, FRAMES, export_capture  # noqa: E402


def record(folder: Path, minutes: float) -> Path:
    """A capture of ``minutes`` at 20 Hz: one ``sim:blanket`` session from the virtual hat,
    its packets repeated back to back with the sequence numbers, the hat's clock and the
    host times running on (the VM's heap cannot hold a 30-minute motion table)."""
    one = folder / "blanket.hcap"
    t0 = time.monotonic()
    with hatlink.open("sim:blanket?rate=20", record=str(one), queue_size=100_000) as hat:
        sum(1 for _ in hat)
    packets = [(t, p) for t, p in capture.iter_decoded(capture.read(one)) if isinstance(p, (Frame, Status))]
    t_first = packets[0][0]
    period_s = packets[-1][0] - t_first + 0.05
    period_ms = packets[-1][1].device_ms - packets[0][1].device_ms + 50
    n = len(packets)
    seq_span = (packets[-1][1].seq - packets[0][1].seq) % SEQ_MOD + 1
    reps = max(1, math.ceil(minutes * 60.0 / period_s))
    cap = folder / "long.hcap"
    header = capture.read(one).header
    with capture.CaptureWriter(cap, capture.CaptureHeader(url=header.url, transport=header.transport, device=header.device)) as w:
        w.write_event(t_first, "connected", device=header.device)
        for k in range(reps):
            for t, p in packets:
                q = p._replace(seq=(p.seq + k * seq_span) % SEQ_MOD, device_ms=(p.device_ms + k * period_ms) % TIME_MOD)
                w.write(t + k * period_s, encode(q))
        w.write_event(t + (reps - 1) * period_s + 0.05, "end")
    print(f"built {reps} x {n} packets ({reps * period_s / 60:.1f} min at 20 Hz) in {time.monotonic() - t0:.1f} s: {cap}")
    return cap


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--capture", type=Path, default=None, help="export this capture instead of recording one")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        cap = a.capture if a.capture is not None else record(folder, a.minutes)
        records = sum(1 for _ in capture.read(cap))
        frames = len(capture.decode(cap).frames)
        best_wall = best_cpu = float("inf")
        res = None
        for i in range(a.repeat):
            out = folder / f"out{i}.mcap"
            w0, c0 = time.perf_counter(), time.process_time()
            res = export_capture(cap, out)
            best_wall = min(best_wall, time.perf_counter() - w0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        assert res is not None
        tracemalloc.start()  # one more run, untimed: the peak of Python allocations
        export_capture(cap, folder / "traced.mcap")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        size = res.path.stat().st_size
        print(
            f"{frames} frames, {records} records -> {res.messages} messages "
            f"({res.counts[FRAMES]} frames, {res.frames_lost} lost, {res.counts[DECISIONS]} decisions), "
            f"{size / 1e6:.1f} MB MCAP"
        )
        print(
            f"export: best of {a.repeat}: {best_wall:.2f} s wall, {best_cpu:.2f} s CPU; "
            f"{1e6 * best_wall / records:.0f} us per record; "
            f"{frames / 20 / best_wall:.0f} x real time; peak Python memory {peak / 1e6:.1f} MB"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
