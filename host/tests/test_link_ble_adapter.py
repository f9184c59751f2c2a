"""The first connection waits for a Bluetooth adapter that is not there yet.

Right after boot, or while ``systemctl restart bluetooth`` runs, bluetoothd is
not on the bus (or has not registered the adapter yet).  A link that is up
already rides this out (test_link_bluez: a clean restart); a *first* open must
be as patient: it waits up to ``adapter_wait`` seconds, logging what it waits
for, then fails with advice; Ctrl-C ends the wait at once; and trouble that
waiting cannot fix (switched off, access denied) fails at once.  Meanwhile
nothing reaches the robot, and the session's time starts only once the link
is connected.

The fake radio (fakeble) raises what bleak 3.1 raises in each case (its
docstring cites manager.py and the D-Bus daemons' texts); the real bleak
scanner, client and adapter classes and hatlink's link and session run on top.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import threading
import time
from typing import Mapping

import pytest
from bleak.exc import BleakDBusError

import hatlink
from fakeble import FakeRadio
from hatlink.cli import main
from hatlink.errors import LinkError
from hatlink.link import ble
from hatlink.link.base import LinkLost
from hatlink.robots import Robot
from hatlink.session import Session
from test_link_ble import ADDR_A, HAT, collect, config_dir, fast, forever, paired, wait_for  # noqa: F401 - config_dir: a fixture

WAITING = "waiting for the Bluetooth adapter"


class RecordingRobot(Robot):
    """A robot that only records what it is told: (wall clock s, velocities, why_zero)."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, dict[str, float], str | None]] = []
        self.times: list[float] = []  # session time of each call

    def _apply(self, velocities: Mapping[str, float], now_s: float, why_zero: str | None) -> None:
        if self.times and now_s < self.times[-1]:  # as SimStretch: a robot's time never goes back
            raise ValueError(f"time went backwards ({self.times[-1]} -> {now_s})")
        self.times.append(now_s)
        self.calls.append((time.monotonic(), dict(velocities), why_zero))

    @property
    def commands(self) -> list[tuple[float, dict[str, float], str | None]]:
        """Calls other than plain stops (a stop needs no gate and moves nothing)."""
        return [c for c in self.calls if c[2] != "stop"]


def streaming_hat(radio: FakeRadio):
    """A hat paired in an earlier process (another event loop: bleak's manager
    of this one has not met bluetoothd yet), streaming when connected."""
    p = radio.add(ADDR_A, HAT)
    paired(radio, p)
    p.program = forever()
    return p


def waiting_lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if WAITING in r.getMessage()]


# ---------------------------------------------------------------- it comes up


@pytest.mark.parametrize("case", ["ServiceUnknown", "NameHasNoOwner", "no adapter yet"])
def test_a_first_open_while_bluetoothd_is_down_waits_and_connects_when_it_is_up(case, caplog):
    caplog.set_level(logging.WARNING, logger="hatlink")
    radio = FakeRadio()
    streaming_hat(radio)

    async def main_():
        loop = asyncio.get_running_loop()
        if case == "no adapter yet":  # bluetoothd runs; the adapter registers 2 s later
            radio.available = False
            loop.call_later(2.0, setattr, radio, "available", True)
        else:
            radio.unowned_error = f"org.freedesktop.DBus.Error.{case}"
            radio.bluetoothd_stop()
            radio.bluetoothd_start(after_s=2.0)
        t0 = time.monotonic()
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            took = time.monotonic() - t0
            frames = await collect(hat, 5)
            assert len(frames) == 5 and [f.seq for f in frames] == sorted(f.seq for f in frames)
            assert hat.stats.connects == 1
        assert took >= 2.0  # not before it was up
        assert took < 2.0 + ble.BleTransport.ADAPTER_POLL_S[1] + 1.5  # at the next attempt after it (loaded CI: slack)
        assert radio.open_buses == 0

    asyncio.run(main_())
    lines = waiting_lines(caplog)
    assert len(lines) >= 3  # progress, not silence
    guess = "bluetoothd starting or restarting" if case == "no adapter yet" else "bluetoothd not running?"
    text = "No Bluetooth adapters found." if case == "no adapter yet" else f"[org.freedesktop.DBus.Error.{case}]"
    assert all(guess in line and text in line and "retrying in" in line for line in lines), lines
    assert "giving up in 30 s" in lines[0]  # the default bound, said up front


def test_an_adapter_switched_off_as_bluetoothd_starts_is_waited_for_too():
    # bluetoothd registers the adapter, then powers it on (AutoEnable): an attempt
    # in between sees it switched off, which here is part of the start-up
    radio = FakeRadio()
    streaming_hat(radio)

    async def main_():
        loop = asyncio.get_running_loop()
        radio.bluetoothd_stop()
        radio.bluetoothd_start(after_s=0.5)
        radio.powered = False
        loop.call_later(1.2, setattr, radio, "powered", True)
        t0 = time.monotonic()
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            assert time.monotonic() - t0 >= 1.2
            assert len(await collect(hat, 3)) == 3

    asyncio.run(main_())


# ---------------------------------------------------------------- it never comes up


def test_bluetoothd_never_up_ends_with_the_clear_error_after_adapter_wait_and_the_robot_never_moves():
    radio = FakeRadio()
    streaming_hat(radio)
    radio.bluetoothd_stop()
    scans, connects = radio.scans, radio.connect_calls  # the pairing's
    robot = RecordingRobot()
    session = Session(f"ble:{HAT}", robot)
    t0 = time.monotonic()
    with pytest.raises(LinkError) as e:
        session.run(**fast(radio, adapter_wait=1.0))
    took = time.monotonic() - t0
    msg = str(e.value)
    assert "no Bluetooth adapter is available after 1 s of waiting" in msg
    assert "org.freedesktop.DBus.Error.ServiceUnknown" in msg and "sudo systemctl start bluetooth" in msg
    assert 1.0 <= took < 1.0 + 2.0  # the bound, not at once and not much later
    assert robot.commands == []  # never commanded
    assert all(not any(v.values()) for _, v, _ in robot.calls)  # only stops
    assert session.time_s == -float("inf")  # no tick ran
    assert radio.scans == scans and radio.connect_calls == connects and radio.open_buses == 0


def test_the_link_timeout_ending_the_wait_says_what_it_waited_for():
    radio = FakeRadio()
    streaming_hat(radio)
    radio.bluetoothd_stop()
    with pytest.raises(LinkError, match=rf"no connection within 0.6 s \(last error: {WAITING} \(bluetoothd not running\?"):
        hatlink.open(f"ble:{HAT}", **fast(radio, connect_timeout_s=0.6))


def test_teleop_adapter_wait_option_bounds_the_wait_and_says_what_to_do(monkeypatch, capsys):
    radio = FakeRadio()
    streaming_hat(radio)
    radio.bluetoothd_stop()
    monkeypatch.setattr(ble, "DEFAULT_SCANNER_BACKEND", radio.scanner_backend())
    monkeypatch.setattr(ble, "DEFAULT_CLIENT_BACKEND", radio.client_backend())
    monkeypatch.setattr(ble, "DEFAULT_ADAPTER_BACKEND", radio.adapter_backend())
    t0 = time.monotonic()
    rc = main(["teleop", f"ble:{HAT}", "--robot", "sim", "--quiet", "--adapter-wait", "0.5"])
    took = time.monotonic() - t0
    cap = capsys.readouterr()
    assert rc != 0
    assert "no Bluetooth adapter is available after 0.5 s of waiting" in cap.err
    assert "sudo systemctl start bluetooth" in cap.err
    assert 0.5 <= took < 3.0
    assert main(["teleop", "sim:still", "--adapter-wait", "5"]) != 0
    assert "--adapter-wait applies to ble: links only" in capsys.readouterr().err


def test_the_help_says_how_long_it_waits(capsys):
    with pytest.raises(SystemExit):
        main(["teleop", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--adapter-wait S" in out and "bluetoothd not running" in out and "(default 30 s;" in out
    assert ble.BleTransport.defaults["adapter_wait"] == 30.0 == ble.ADAPTER_WAIT_S


# ---------------------------------------------------------------- waiting cannot help


@pytest.mark.parametrize("case", ["powered off", "NotReady", "denied", "denied while bluetoothd is down"])
def test_trouble_that_waiting_cannot_fix_fails_at_once_with_its_own_advice(case):
    radio = FakeRadio()
    streaming_hat(radio)
    if case == "powered off":
        radio.powered = False
        want = r"switched off \(BleakBluetoothNotAvailableError: No powered Bluetooth adapters found.*bluetoothctl power on"
    elif case == "NotReady":  # switched off between bleak's check and StartDiscovery
        radio.scan_errors = [BleakDBusError("org.bluez.Error.NotReady", ["Resource Not Ready"])]
        want = r"switched off \(BleakDBusError: \[org.bluez.Error.NotReady\].*rfkill unblock bluetooth"
    else:
        radio.denied = True
        if case == "denied while bluetoothd is down":
            radio.bluetoothd_stop()
        want = r"may not use Bluetooth \(BleakDBusError: \[org.freedesktop.DBus.Error.AccessDenied\].*bluetooth group"

    async def main_():
        hat = hatlink.aopen(f"ble:{HAT}", **fast(radio))  # adapter_wait: the default 30 s
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=want):
            await hat.start()
        assert time.monotonic() - t0 < 1.0
        assert hat.stats.connect_failures == 1 and hat.state == "closed"

    asyncio.run(main_())


def test_adapter_wait_must_be_seconds():
    radio = FakeRadio()
    for bad in ("-1", "nan", "soon"):
        with pytest.raises(LinkError, match="adapter_wait"):
            hatlink.aopen(f"ble:{HAT}?adapter_wait={bad}", **fast(radio))
    hatlink.aopen(f"ble:{HAT}?adapter_wait=inf", **fast(radio))  # wait for ever: allowed


# ---------------------------------------------------------------- Ctrl-C / cancel


def test_cancelling_the_wait_leaves_nothing_open():
    radio = FakeRadio()
    streaming_hat(radio)
    radio.bluetoothd_stop()

    async def main_():
        hat = hatlink.aopen(f"ble:{HAT}", **fast(radio))
        starting = asyncio.create_task(hat.start())
        await asyncio.sleep(0.6)
        assert not starting.done() and hat.state == "connecting"  # still waiting, not failed
        starting.cancel()
        with pytest.raises(asyncio.CancelledError):
            await starting
        await hat.aclose()
        assert hat.state == "closed"
        others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        assert others == []  # no scanner, no link task left behind
        assert radio.open_buses == 0

    asyncio.run(main_())


def _interrupt_after(delay_s: float) -> threading.Thread:
    main_thread = threading.main_thread().ident
    assert main_thread is not None

    def fire():
        time.sleep(delay_s)
        signal.pthread_kill(main_thread, signal.SIGINT)

    t = threading.Thread(target=fire)
    t.start()
    return t


def test_ctrl_c_while_hatlink_open_waits_raises_at_once_and_closes_everything():
    radio = FakeRadio()
    streaming_hat(radio)
    radio.bluetoothd_stop()
    before = threading.active_count()
    t0 = time.monotonic()
    t = _interrupt_after(0.6)
    with pytest.raises(KeyboardInterrupt):
        hatlink.open(f"ble:{HAT}", **fast(radio, connect_timeout_s=None))
    took = time.monotonic() - t0
    t.join()
    assert took < 3.0  # at once, not at the 30 s bound
    assert radio.open_buses == 0
    assert threading.active_count() == before  # the link's thread ended


def test_ctrl_c_while_teleop_waits_for_the_adapter_ends_cleanly_and_nothing_moved(monkeypatch, capsys, caplog):
    caplog.set_level(logging.WARNING, logger="hatlink")
    radio = FakeRadio()
    streaming_hat(radio)
    radio.bluetoothd_stop()
    connects = radio.connect_calls
    monkeypatch.setattr(ble, "DEFAULT_SCANNER_BACKEND", radio.scanner_backend())
    monkeypatch.setattr(ble, "DEFAULT_CLIENT_BACKEND", radio.client_backend())
    monkeypatch.setattr(ble, "DEFAULT_ADAPTER_BACKEND", radio.adapter_backend())
    before = signal.getsignal(signal.SIGINT)
    t0 = time.monotonic()
    t = _interrupt_after(1.0)
    rc = main(["teleop", f"ble:{HAT}", "--robot", "sim", "--quiet"])
    took = time.monotonic() - t0
    t.join()
    cap = capsys.readouterr()
    err = cap.err + cap.out
    assert rc == 0, err
    assert "stopped (Ctrl-C)" in err and waiting_lines(caplog)
    assert "x +0.000 m, y +0.000 m, heading +0.0°" in err  # the simulated Stretch did not move
    assert took < 4.0  # the first Ctrl-C ended the wait
    assert radio.open_buses == 0 and radio.connect_calls == connects
    assert signal.getsignal(signal.SIGINT) is before


# ---------------------------------------------------------------- the session's time


def test_the_wait_does_not_use_up_the_sessions_time():
    radio = FakeRadio()
    streaming_hat(radio)
    robot = RecordingRobot()
    session = Session(f"ble:{HAT}", robot)

    async def main_():
        radio.bluetoothd_stop()
        radio.bluetoothd_start(after_s=1.5)
        t0 = time.monotonic()
        await session.arun(duration_s=1.0, **fast(radio))
        return t0

    t0 = asyncio.run(main_())
    rec = session.record()
    assert len(rec.frame_t) > 50  # the whole second of frames (the hat sends ~500/s), not none
    assert 0.0 <= rec.frame_t[0] < 0.5  # session time 0 is the connection, not the start of the wait
    assert rec.tick_t[-1] >= 0.9
    assert all(wall >= t0 + 1.5 for wall, _, _ in robot.calls)  # nothing reached the robot while waiting
    assert robot.calls  # and it was run (and stopped) after


def test_what_the_wait_was_for_is_forgotten_once_an_attempt_fails_for_another_reason():
    # the adapter comes, but the hat is not there: that failure, not the wait, is the news
    radio = FakeRadio()  # no hat at all

    async def main_():
        radio.available = False
        asyncio.get_running_loop().call_later(0.5, setattr, radio, "available", True)
        hat = hatlink.aopen(f"ble:{HAT}?any=1", **fast(radio))
        with pytest.raises((LinkError, LinkLost)) as e:  # LinkLost: the link retries; LinkError: it gives up
            await hat.transport.connect()
        assert WAITING not in str(e.value)
        assert radio.scan_attempts >= 2  # it did wait first
        assert hat.transport.waiting is None

    asyncio.run(main_())


def test_a_hat_given_while_it_is_lost_keeps_the_sessions_clock_when_it_reconnects():
    # session time 0 is the first connection only for a link that never connected:
    # a hat that had (lost now, reconnecting) must not restart the clock when it is
    # back, or the ticks stop for as long as it was lost and the run overruns its time
    radio = FakeRadio()
    streaming_hat(radio)
    robot = RecordingRobot()

    async def main_():
        hat = hatlink.aopen(f"ble:{HAT}", **fast(radio))
        await hat.start()
        assert len(await collect(hat, 3)) == 3
        radio.bluetoothd_restart(down_s=1.0)
        assert await wait_for(lambda: hat.state == "lost", 1.0)
        session = Session(hat, robot)
        t0 = time.monotonic()
        await session.arun(duration_s=2.0)
        return session, hat, time.monotonic() - t0

    session, hat, took = asyncio.run(main_())
    rec = session.record()
    assert hat.stats.connects == 2  # it was back within the run
    assert took < 2.0 + 0.6  # the run's own 2 s, not 2 s after the reconnection
    gaps = [b - a for a, b in zip(rec.tick_t[:-1], rec.tick_t[1:])]
    assert rec.tick_t[0] < 0.5 and rec.tick_t[-1] >= 1.9 and max(gaps) < 0.5, gaps  # ticks all the way
    assert list(rec.frame_t) == sorted(rec.frame_t)
