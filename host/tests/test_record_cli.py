"""`hatlink record`: limits in the hat's frames and time, and nothing destroyed.

The first run as a new user found that at ``speed=max`` ``-n 5`` recorded 59
frames, ``-n 30`` 62, and ``-d 5`` the whole 49 s session (wall seconds);
and that ``record "replay:x.hcap?speed=max" -o x.hcap --overwrite``
truncated its own source.  Each of those is a test here.
"""

from __future__ import annotations

import asyncio
import os

import pytest

import hatlink
from hatlink import capture, link
from hatlink.cli import main
from hatlink.errors import CaptureError
from hatlink.link import Transport
from hatlink.protocol import TIME_MOD, Frame, Status, encode

T0 = 1_765_750_000.0


def make_session(path, seconds=49.0, frames_per_chunk=1, start_ms=1000, restart_at=None):
    """A 20 Hz session of ``seconds`` with a status frame each second, recorded as a BLE link would be
    (one frame per chunk) or as serial reads (``frames_per_chunk`` frames per chunk, cut anywhere)."""
    n = int(seconds * 20)
    stream = []
    ms, seq = start_ms, 0
    for i in range(n):
        if restart_at is not None and i == restart_at:
            ms, seq = 0, 0  # the hat rebooted
        stream.append(encode(Frame(seq & 0xFFFF, ms % TIME_MOD, 16384, i % 1000, 0, 0, 0xFF, 0)))
        seq += 1
        if i % 20 == 19:
            stream.append(encode(Status(seq & 0xFFFF, ms % TIME_MOD, 3900, 5, 0, 0x10, 20, 0, 0, 0)))
            seq += 1
        ms += 50
    with capture.CaptureWriter(path, capture.CaptureHeader(url="ble:HAT-1", transport="ble", device={"name": "HAT-1"})) as w:
        w.write_event(T0, "connected", device={"name": "HAT-1"})
        if frames_per_chunk == 1:
            for i, b in enumerate(stream):
                w.write(T0 + i * 0.05, b)
        else:
            raw = b"".join(stream)
            size = 20 * frames_per_chunk + 7  # chunks that cut frames
            for i in range(0, len(raw), size):
                w.write(T0 + i / 400.0, raw[i : i + size])
    return path


def recorded(path):
    d = capture.decode(path)
    assert d.damage is None and d.stats.crc_errors == 0
    return d


@pytest.mark.parametrize("n", [1, 5, 30, 333])
@pytest.mark.parametrize("frames_per_chunk", [1, 13])
def test_frames_counts_the_hats_frames_at_any_speed(tmp_path, capsys, n, frames_per_chunk):
    src = make_session(tmp_path / "src.hcap", frames_per_chunk=frames_per_chunk)
    dst = tmp_path / "dst.hcap"
    assert main(["record", f"replay:{src}?speed=max", "-o", str(dst), "-n", str(n)]) == 0
    d = recorded(dst)
    assert [tf.frame for tf in d.frames] == [tf.frame for tf in recorded(src).frames[:n]]
    assert f"{n} frames" in capsys.readouterr().err
    assert [e["event"] for _, e in d.events] == ["connected", "end"]


@pytest.mark.parametrize("seconds", [0.05, 1.0, 5.0, 12.34])
@pytest.mark.parametrize("frames_per_chunk", [1, 13])
def test_duration_counts_the_hats_time_not_the_wall_clock(tmp_path, seconds, frames_per_chunk):
    src = make_session(tmp_path / "src.hcap", frames_per_chunk=frames_per_chunk)  # 49 s of the hat's time
    dst = tmp_path / "dst.hcap"
    assert main(["record", f"replay:{src}?speed=max", "-o", str(dst), "-d", str(seconds)]) == 0
    frames = [tf.frame for tf in recorded(dst).frames]
    first = frames[0].device_ms
    assert all(f.device_ms - first < seconds * 1000 for f in frames)
    full = [tf.frame for tf in recorded(src).frames]
    assert frames == full[: len(frames)]
    assert full[len(frames)].device_ms - first >= seconds * 1000  # the next one would have reached it
    assert len(frames) == max(1, int(-(-seconds * 1000 // 50)))  # 20 Hz: D s hold ceil(20 D) frames


def test_duration_across_the_device_clock_wrap_and_a_restart(tmp_path):
    wrap = make_session(tmp_path / "wrap.hcap", seconds=20, start_ms=TIME_MOD - 2000)
    assert main(["record", f"replay:{wrap}?speed=max", "-o", str(tmp_path / "w.hcap"), "-d", "5"]) == 0
    assert len(recorded(tmp_path / "w.hcap").frames) == 100
    restart = make_session(tmp_path / "restart.hcap", seconds=20, restart_at=40)  # reboot after 2 s
    assert main(["record", f"replay:{restart}?speed=max", "-o", str(tmp_path / "r.hcap"), "-d", "5"]) == 0
    d = recorded(tmp_path / "r.hcap")
    assert len(d.frames) == 101 and d.stats.restarts == 1  # the step back adds no time


def test_the_library_records_the_same_way(tmp_path):
    src = make_session(tmp_path / "src.hcap", seconds=5)
    rec = capture.Recorder(f"replay:{src}?speed=max", tmp_path / "dst.hcap", frames=17)
    rec.run()
    assert rec.ended_by == "frames" and rec.frames == 17
    assert rec.stats.decoder.orientation == 17 and rec.stats.state == "closed"
    rec = capture.Recorder(f"replay:{src}?speed=max", tmp_path / "all.hcap")
    rec.run()
    assert rec.ended_by == "end" and rec.frames == 100
    with pytest.raises(CaptureError, match="whole number"):
        capture.Recorder(f"replay:{src}", tmp_path / "x.hcap", frames=0)
    with pytest.raises(CaptureError, match="positive, finite"):
        capture.Recorder(f"replay:{src}", tmp_path / "x.hcap", duration_s=float("nan"))


@pytest.mark.parametrize("args,message", [(["-n", "0"], "--frames 0"), (["-d", "-1"], "--duration -1"),
                                          (["-d", "inf"], "--duration inf")])
def test_bad_limits_are_clear_errors(tmp_path, capsys, args, message):
    src = make_session(tmp_path / "src.hcap", seconds=1)
    assert main(["record", f"replay:{src}", "-o", str(tmp_path / "o.hcap"), *args]) == 1
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o.hcap").exists()


def spellings(tmp_path, src):
    """Other names of ``src``: itself, relative, with ``..``, a symlink, a hard link."""
    (tmp_path / "sub").mkdir()
    os.symlink(src, tmp_path / "link.hcap")
    os.link(src, tmp_path / "hard.hcap")
    return [str(src), os.path.relpath(src), str(tmp_path / "sub" / ".." / src.name),
            str(tmp_path / "link.hcap"), str(tmp_path / "hard.hcap")]


def test_record_never_writes_over_its_own_replay_source(tmp_path, capsys):
    src = make_session(tmp_path / "x.hcap", seconds=2)
    before = src.read_bytes()
    for out in spellings(tmp_path, src):
        for extra in ([], ["--overwrite"]):
            assert main(["record", f"replay:{src}?speed=max", "-o", out, *extra]) == 1, (out, extra)
            err = capsys.readouterr().err
            assert "is the capture replay:" in err and "destroy" in err, err
            assert src.read_bytes() == before
    # the same through the library, with its keyword
    with pytest.raises(CaptureError, match="is the capture"):
        hatlink.open(f"replay:{tmp_path / 'link.hcap'}?speed=max", record=str(src), record_overwrite=True)
    with pytest.raises(CaptureError, match="is the capture"):
        capture.Recorder(f"replay:{src}", tmp_path / "hard.hcap", overwrite=True)
    assert src.read_bytes() == before


def test_the_overwrite_hint_names_the_flag_on_the_cli_and_the_keyword_in_the_library(tmp_path, capsys):
    src = make_session(tmp_path / "src.hcap", seconds=1)
    dst = tmp_path / "dst.hcap"
    dst.write_bytes(b"precious")
    assert main(["record", f"replay:{src}?speed=max", "-o", str(dst)]) == 1
    err = capsys.readouterr().err
    assert "pass --overwrite" in err and "record_overwrite" not in err
    with pytest.raises(CaptureError, match=r"pass record_overwrite=True"):
        hatlink.open(f"replay:{src}?speed=max", record=str(dst))
    with pytest.raises(CaptureError, match=r"pass overwrite=True"):
        capture.Recorder(f"replay:{src}", dst)
    assert dst.read_bytes() == b"precious"
    assert main(["record", f"replay:{src}?speed=max", "-o", str(dst), "--overwrite"]) == 0
    assert len(recorded(dst).frames) == 20


class SilentHat(Transport):
    """A live link (a serial port) to a hat that sends nothing: reads just block."""

    scheme = "silent"

    async def connect(self) -> None:
        self.device_info = {"port": "silent"}

    async def chunks(self):
        await asyncio.sleep(3600)
        yield  # pragma: no cover

    async def write(self, data: bytes) -> None:
        pass

    async def close(self) -> None:
        pass


def test_a_silent_live_hat_does_not_record_forever(tmp_path):
    link.register_scheme("silent", SilentHat)
    try:
        rec = capture.Recorder("silent:", tmp_path / "s.hcap", duration_s=0.2)
        rec.run()
    finally:
        link.unregister_scheme("silent")
    assert rec.ended_by == "silence" and rec.frames == 0
    d = capture.decode(tmp_path / "s.hcap")
    assert [e["event"] for _, e in d.events] == ["connected"] and d.frames == []


def test_a_fast_replays_link_events_are_on_its_own_clock(tmp_path):
    """At speed=max the chunks carry the source's own times, so must its events: the
    'end' comes after the last frame (it was stamped with the wall clock, ~T0+now, far
    from the data), and 'connected' before the first."""
    src = make_session(tmp_path / "src.hcap", seconds=10.0)
    dst = tmp_path / "dst.hcap"
    assert main(["record", f"replay:{src}?speed=max", "-o", str(dst)]) == 0
    recs = list(capture.read(dst))
    data = [r.host_time_s for r in recs if r.kind == "data"]
    events = {r.event["event"]: r.host_time_s for r in recs if r.kind == "event"}
    assert "end" in events and "connected" in events
    assert data[-1] <= events["end"] < data[-1] + 1.0
    assert data[0] - 1.0 < events["connected"] <= data[0]
