"""The BLE link against BlueZ's realities (issue 16): errors that are not "no
adapter", a connection left behind by a killed process, a stale GATT cache,
connecting that keeps failing, D-Bus connections released on close, and a
link that says "connected" while nothing arrives.

The fake radio (fakeble) models each as bleak 3.1 / BlueZ 5.64 behave (its
docstring cites the sources); the real bleak client, scanner and adapter
classes and hatlink's link run on top.
"""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time

import pytest
from bleak import BleakClient
from bleak.exc import BleakDBusError

import hatlink
from fakeble import FakeRadio
from hatlink.cli import main
from hatlink.errors import LinkError
from hatlink.link import ble
from test_link_ble import (  # noqa: F401 - config_dir: the autouse fixture that keeps pairings out of ~/.config
    ADDR_A, ADDR_B, HAT, REPLY_BYTES, collect, config_dir, fast, forever, frame_bytes, host_ready, pair_with, wait_for,
)


def in_progress() -> BleakDBusError:
    return BleakDBusError("org.bluez.Error.InProgress", ["In Progress"])


def failed(text: str) -> BleakDBusError:
    return BleakDBusError("org.bluez.Error.Failed", [text])


async def paired_streaming_hat(radio: FakeRadio, address: str = ADDR_A):
    p = radio.add(address, HAT)
    await pair_with(radio, p)
    p.program = forever()
    return p


# ------------------------------------------------------- 1. which errors mean "no adapter"


@pytest.mark.parametrize("error", [in_progress(), failed("Operation already in progress")])
def test_a_transient_bluez_error_while_scanning_is_retried_not_called_no_adapter(error):
    async def main_():
        radio = FakeRadio()
        await paired_streaming_hat(radio)
        radio.scan_errors = [error]
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            frames = await collect(hat, 5)
            assert len(frames) == 5
            assert hat.stats.connect_failures == 1  # the failed scan counted, then retried

    asyncio.run(main_())


def test_a_powered_off_adapter_is_no_usable_adapter_at_once():
    # bleak 3.1 get_default_adapter: POWERED_OFF before any StartDiscovery (more in test_link_ble_adapter)
    async def main_():
        radio = FakeRadio()
        await paired_streaming_hat(radio)
        radio.powered = False
        with pytest.raises(LinkError, match="no usable Bluetooth adapter: it is switched off.*No powered"):
            await hatlink.aopen(f"ble:{HAT}", **fast(radio)).start()

    asyncio.run(main_())


def test_connect_errors_in_progress_and_le_abort_are_retried():
    async def main_():
        radio = FakeRadio()
        p = await paired_streaming_hat(radio)
        p.connect_errors = [in_progress(), failed("le-connection-abort-by-local")]
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout=0.05)) as hat:
            assert len(await collect(hat, 5)) == 5
            assert hat.stats.connect_failures == 2 and hat.stats.connects == 1

    asyncio.run(main_())


def test_a_slow_connect_within_bleaks_timeout_works_and_beyond_it_gives_up():
    async def main_():
        radio = FakeRadio()
        await paired_streaming_hat(radio)
        radio.connect_latency_s = 0.2
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout=1.0)) as hat:
            assert len(await collect(hat, 3)) == 3
        link = hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout=0.05, connect_timeout_s=None))
        with pytest.raises(LinkError, match=r"5 times in a row .*\(TimeoutError\)"):
            await asyncio.wait_for(link.start(), 5)
        assert radio.open_buses == 0

    asyncio.run(main_())


def test_notifications_before_start_notify_are_dropped_not_garbled():
    """MicroPython notifies whether or not the central subscribed; bleak drops
    values that arrive before start_notify.  The link starts clean after them."""

    async def program(p):
        for seq in range(3):  # at once, while the host is still setting up
            p.notify(frame_bytes(seq))
        await host_ready(p)
        for seq in range(3, 6):
            p.notify(frame_bytes(seq))
        await asyncio.sleep(3600)

    async def main_():
        radio = FakeRadio()
        p = radio.add(ADDR_A, HAT)
        await pair_with(radio, p)
        p.program = program
        sent, unsubscribed = p.sent, p.unsubscribed
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            frames = await collect(hat, 3)
            assert [f.seq for f in frames] == [3, 4, 5]
            assert p.unsubscribed - unsubscribed == 3 and p.sent - sent == 1 + 3  # the reply, frames 3-5
            st = hat.stats
            assert st.bytes_received == 3 * 20 + REPLY_BYTES  # the first three never reached the host
            assert st.decoder.crc_errors == 0 and st.decoder.discarded_bytes == 0

    asyncio.run(main_())


# ------------------------------------------------------- 2. a connection left by a killed process


async def leave_connected(radio: FakeRadio, address: str) -> None:
    """A process connects with bleak and is killed without disconnect()."""
    client = BleakClient(address, backend=radio.client_backend())
    await client.connect()
    radio.kill_process()


def test_a_hat_left_connected_by_a_killed_process_is_adopted():
    async def main_():
        radio = FakeRadio()
        p = await paired_streaming_hat(radio)
        await leave_connected(radio, ADDR_A)
        assert p.connected and radio.open_buses == 0
        scans = radio.scans
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio, timeout=0.2)) as hat:
            frames = await collect(hat, 5)
            assert len(frames) == 5
            assert hat.device_info["address"] == ADDR_A and hat.device_info["paired"] is True
            assert radio.scans == scans  # found without scanning: it does not advertise
        assert not p.connected and radio.open_buses == 0  # and closing it really disconnects

    asyncio.run(main_())


def test_a_connected_stranger_with_the_hat_name_is_not_adopted():
    async def main_():
        radio = FakeRadio()
        await paired_streaming_hat(radio)
        radio.add(ADDR_B, HAT, secure=False, program=forever())  # an impostor, left connected
        await leave_connected(radio, ADDR_B)
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio, timeout=0.5)) as hat:
            await collect(hat, 3)
            assert hat.device_info["address"] == ADDR_A  # the paired one, found by scanning

    asyncio.run(main_())


# ------------------------------------------------------- 3. a stale GATT cache


@pytest.mark.parametrize("shape", ["moved", "missing"])
def test_a_stale_gatt_cache_says_what_to_run(shape, tmp_path, monkeypatch):
    monkeypatch.setattr(ble, "BLUEZ_STATE_DIR", str(tmp_path / "bluetooth"))
    cache = tmp_path / "bluetooth" / FakeRadio().host_address / "cache"
    cache.mkdir(parents=True)
    (cache / ADDR_A).write_text("[Attributes]\n")  # BlueZ's cached table for the hat

    async def main_():
        radio = FakeRadio()
        await paired_streaming_hat(radio)
        radio.stale_cache[ADDR_A] = shape  # new firmware moved the handles
        with pytest.raises(LinkError) as e:
            await asyncio.wait_for(hatlink.aopen(f"ble:{HAT}", **fast(radio)).start(), 5)
        msg = str(e.value)
        assert f"bluetoothctl remove {ADDR_A}" in msg
        assert str(cache / ADDR_A) in msg
        assert f"hatlink pair {HAT}" in msg  # removing the device removes the bond too
        assert radio.open_buses == 0

    asyncio.run(main_())


def test_without_a_readable_cache_the_message_names_the_pattern(tmp_path, monkeypatch):
    monkeypatch.setattr(ble, "BLUEZ_STATE_DIR", str(tmp_path / "none"))
    msg = str(ble.stale_cache_error("x", ADDR_A, HAT, "ATT error: 0x01"))
    assert f"{tmp_path / 'none'}/ADAPTER/cache/{ADDR_A}" in msg and "bluetoothctl list" in msg


# ------------------------------------------------------- 4. connecting that keeps failing


def test_open_gives_up_after_repeated_identical_errors_with_the_reason():
    async def main_():
        radio = FakeRadio()
        p = await paired_streaming_hat(radio)
        p.connect_errors = [failed("Software caused connection abort")] * 1000
        calls = radio.connect_calls  # the pairing's own connection
        # no connect_timeout_s: the link's own default must end this
        link = hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout_s=None))
        with pytest.raises(LinkError) as e:
            await asyncio.wait_for(link.start(), 5)
        msg = str(e.value)
        assert "Software caused connection abort" in msg and "5 times" in msg
        assert radio.connect_calls - calls == 5 and radio.open_buses == 0

    asyncio.run(main_())


def test_open_gives_up_at_its_deadline_when_errors_vary():
    async def main_():
        radio = FakeRadio()
        p = await paired_streaming_hat(radio)
        p.connect_errors = [in_progress(), failed("Software caused connection abort")] * 1000
        link = hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout_s=None, deadline=0.5))
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=r"no connection within 0.5 s.*(In Progress|connection abort)"):
            await asyncio.wait_for(link.start(), 5)
        assert 0.5 <= time.monotonic() - t0 < 3
        assert radio.connect_calls > 5

    asyncio.run(main_())


# ------------------------------------------------------- 5. close always disconnects


def test_every_connection_is_released_after_drops_and_a_failing_disconnect():
    async def main_():
        radio = FakeRadio()
        p = await paired_streaming_hat(radio)
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            for n in range(1, 4):
                await collect(hat, 3)
                p.drop_link()  # out of range for a moment; it advertises again
                assert await wait_for(lambda: hat.stats.connects == n + 1)
            assert radio.open_buses == 1  # only the live connection
            p.disconnect_error = failed("Operation failed")
            await collect(hat, 3)
        assert hat.state == "closed"
        assert radio.open_buses == 0 and not p.connected

    asyncio.run(main_())


# ------------------------------------------------------- 6. the stall watchdog


def test_a_bluetoothd_crash_is_caught_by_the_stall_watchdog_and_reconnected():
    async def main_():
        radio = FakeRadio()
        p = await paired_streaming_hat(radio)
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            await collect(hat, 5)
            radio.bluetoothd_crash()  # bleak still says connected; nothing arrives
            t0 = time.monotonic()
            assert await wait_for(lambda: hat.stats.losses == 1, 3.0)
            waited = time.monotonic() - t0
            assert 0.9 <= waited < 2.0  # the default watchdog: about 1 s
            assert await wait_for(lambda: hat.state == "connected" and hat.stats.connects == 2)
            assert len(await collect(hat, 5)) == 5
            assert p.connected
        assert radio.open_buses == 0

    asyncio.run(main_())


def _tilting_hat(pitch_after_s: float = 0.7, pitch_deg: float = 30.0, period_s: float = 0.01):
    """A fake-hat program at 100 Hz: a neutral head, then (pitch_after_s after
    its first connection) the head tilted forward; the hat's clock and sequence
    keep counting across reconnects, as the firmware's do."""
    from hatlink.orientation import euler_to_quat
    from hatlink.protocol import Frame, encode

    state = {"seq": 0, "t0": None}

    def frame(pitch: float) -> bytes:
        q = euler_to_quat(0.0, pitch, 0.0)
        w, x, y, z = (int(round(v * 16384)) for v in q)
        ms = int((time.monotonic() - state["t0"]) * 1000) % (1 << 24)
        seq = state["seq"] = (state["seq"] + 1) % 65536
        return encode(Frame(seq, ms, w, x, y, z, 0xFF, 0))

    async def program(p):
        if state["t0"] is None:
            state["t0"] = time.monotonic()
        while True:
            tilted = time.monotonic() - state["t0"] >= pitch_after_s
            p.notify(frame(pitch_deg if tilted else 0.0))
            await asyncio.sleep(period_s)

    return program


def test_a_clean_bluetoothd_restart_is_a_lost_link_the_robot_stops_and_it_reconnects():
    # systemctl restart bluetooth: Connected=False, then InterfacesRemoved for
    # the device and the adapter; for a second there is no adapter at all.
    from hatlink.teleop import Teleop

    async def main_():
        radio = FakeRadio()
        p = radio.add(ADDR_A, HAT)
        await pair_with(radio, p)
        p.program = _tilting_hat()
        tele = Teleop()
        ticks: list[tuple[float, bool, str]] = []
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            async def feed():
                async for f in hat:
                    tele.update_frame(f, time.monotonic())

            async def robot():  # the robot's 10 Hz command loop
                while True:
                    c = tele.tick(time.monotonic())
                    ticks.append((time.monotonic(), c.moving, c.state))
                    await asyncio.sleep(0.1)

            tasks = [asyncio.create_task(feed()), asyncio.create_task(robot())]
            try:
                await asyncio.sleep(0.4)
                tele.start(time.monotonic())  # calibrated on the neutral head
                assert await wait_for(lambda: ticks and ticks[-1][1], 2.0)  # tilted: the base drives
                t_restart = time.monotonic()
                radio.bluetoothd_restart(down_s=1.0)
                # reported at once by the disconnect (Connected=False), not by the 1 s watchdog
                assert await wait_for(lambda: hat.stats.losses == 1, 0.5)
                assert time.monotonic() - t_restart < 0.3
                attempts = radio.scan_attempts
                await asyncio.sleep(0.8)  # bluetoothd still down
                assert hat.state == "lost" and radio.scan_attempts >= attempts + 2  # still trying
                assert not p.connected and radio.bluetoothd_restarts == 1
                assert await wait_for(lambda: hat.state == "connected" and hat.stats.connects == 2, 3.0)
                t_back = time.monotonic()
                assert t_back - t_restart >= 1.0  # not before the daemon was back
                assert await wait_for(lambda: len(ticks) > 0 and ticks[-1][0] > t_back + 0.2, 2.0)
            finally:
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
        stale = tele.profile.stale_s
        # from one stale period (plus a tick) after the restart until the link
        # was back, every command the robot got was a stop
        outage = [(t, m, st) for t, m, st in ticks if t_restart + stale + 0.1 <= t <= t_back]
        # ~10 Hz over that window (the loop's sleeps run long under load: at least 3/4 of them)
        window = t_back - (t_restart + stale + 0.1)
        assert len(outage) >= max(5, int(0.75 * window / 0.1)), (window, outage)
        assert not any(m for _, m, _ in outage), outage
        assert all(st == "stale" for _, _, st in outage), outage
        assert any(m for t, m, _ in ticks if t < t_restart)  # it was moving before
        assert radio.open_buses == 0

    asyncio.run(main_())


def test_the_watchdog_can_be_switched_off_and_a_quiet_hat_is_not_dropped_under_it():
    async def main_():
        radio = FakeRadio()
        p = radio.add(ADDR_A, HAT)
        await pair_with(radio, p)
        p.program = forever(period_s=0.5)  # slow but alive: 2 Hz
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            await asyncio.sleep(1.6)
            assert hat.stats.losses == 0
        with pytest.raises(LinkError, match="stall"):
            hatlink.aopen(f"ble:{HAT}?stall=-1", **fast(radio))

    asyncio.run(main_())


# ------------------------------------------------------- SIGTERM closes the link (CLI)


def test_sigterm_during_record_closes_the_link(monkeypatch, tmp_path, capsys):
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT)
    asyncio.run(pair_with(radio, p))
    p.program = forever()
    monkeypatch.setattr(ble, "DEFAULT_SCANNER_BACKEND", radio.scanner_backend())
    monkeypatch.setattr(ble, "DEFAULT_CLIENT_BACKEND", radio.client_backend())
    monkeypatch.setattr(ble, "DEFAULT_ADAPTER_BACKEND", radio.adapter_backend())

    def terminate():
        end = time.monotonic() + 5
        while not p.connected and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    t = threading.Thread(target=terminate)
    t.start()
    rc = main(["record", f"ble:{HAT}", "-o", str(tmp_path / "r.hcap"), "--connect-timeout", "10"])
    t.join()
    assert rc == 143
    assert not p.connected and radio.open_buses == 0
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is removed again
    assert "terminated" in capsys.readouterr().err


# ------------------------------------------------------- 8. macOS


def test_macos_scans_with_a_service_filter_and_refuses_a_linux_address_pin(monkeypatch):
    from hatlink import userconfig

    monkeypatch.setattr(ble, "PLATFORM", "darwin")
    mac_uuid = "5C3F8E1A-0B7D-4E2A-9C61-2F0D8B7A4E13"

    async def main_():
        radio = FakeRadio(platform="macos", needs_service_filter=True)
        p = radio.add(mac_uuid, HAT)
        await pair_with(radio, p)
        p.program = forever()
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:  # found only with the filter
            assert len(await collect(hat, 3)) == 3
        with pytest.raises(LinkError, match="macOS does not show Bluetooth addresses"):
            await hatlink.aopen(f"ble:{ADDR_A}", **fast(radio)).start()
        # a config whose pin is a MAC (paired on Linux) cannot match on a Mac
        userconfig.record_pairing(HAT, ADDR_A)
        with pytest.raises(LinkError, match=rf"paired under the Bluetooth address {ADDR_A}.*hatlink pair {HAT}"):
            await hatlink.aopen(f"ble:{HAT}", **fast(radio)).start()

    asyncio.run(main_())
