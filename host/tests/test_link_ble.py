"""BLE link through the real bleak client and scanner, over a fake radio (fakeble).

The fake models the hat's radio security as the stacks do (see fakeble's
docstring for the sources): a secure hat refuses RX writes on an
unencrypted link and notifies nothing before encryption, pairs only in its
window, and both sides keep their bonds across reconnects and power cycles.
"""

from __future__ import annotations

import asyncio
import json
import logging
import random
import time

import pytest

import hatlink
from fakeble import FakeRadio
from hatlink import userconfig
from hatlink.errors import LinkError
from hatlink.link import pairing
from hatlink.link.ble import allow_unpaired
from hatlink.protocol import Frame, Reply, encode

HAT = "HAT-1A2B"
ADDR_A = "24:0A:C4:00:1A:2B"
ADDR_B = "24:0A:C4:00:99:99"
MAC_UUID = "5C3F8E1A-0B7D-4E2A-9C61-2F0D8B7A4E13"  # what macOS calls a hat on one Mac


async def wait_for(cond, timeout=5.0):
    """Poll ``cond()`` until it is true (True) or ``timeout`` s pass (False)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if cond():
            return True
        await asyncio.sleep(0.005)
    return bool(cond())


def frame_bytes(seq: int) -> bytes:
    return encode(Frame(seq, (seq * 50) % (1 << 24), 16384, 10, -20, seq % 100, 0xFF, 0))


REPLY_BYTES = len(encode(Reply(b"pong", False)))  # the hat's answer to the link check


def fast(radio: FakeRadio, **extra):
    # connect_timeout_s: a first connection that keeps failing ends the test, never hangs it
    opts = dict(timeout=1.0, settle=0.05, backoff_initial_s=0.01, backoff_max_s=0.05, connect_timeout_s=10.0)
    opts.update(extra)
    return radio.options(**opts)


async def pair_with(radio: FakeRadio, p, name: str = HAT, **kw):
    """Pair through the real pairing code while the hat's window is open, then close it."""
    p.pairing_window = True
    try:
        return await pairing.pair(name, scan_timeout_s=0.5, backend=radio.client_backend(),
                                  scanner_backend=radio.scanner_backend(), **kw)
    finally:
        p.pairing_window = False


def paired(radio: FakeRadio, p, name: str = HAT, **kw):
    return asyncio.run(pair_with(radio, p, name, **kw))


@pytest.fixture(autouse=True)
def config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("HATLINK_CONFIG_DIR", str(tmp_path / "cfg"))
    return tmp_path / "cfg"


async def host_ready(p) -> None:
    """Wait for the host's link check (its ``ping`` write), which it sends once
    subscribed.  The hat streams from the moment it is connected and the host
    drops what comes before ``start_notify`` (fakeble), so a test that counts
    every frame from the first starts its stream here."""
    n = len(p.received)
    assert await wait_for(lambda: len(p.received) > n)


def streamer(seqs, period_s=0.001, chunker=None, then=None):
    """A fake-hat program: once the host is ready, notify frames for ``seqs``
    (optionally re-chunked), then ``then(p)``."""

    async def program(p):
        await host_ready(p)
        data = b"".join(frame_bytes(s) for s in seqs)
        pieces = chunker(data) if chunker else [data[i : i + 20] for i in range(0, len(data), 20)]
        for piece in pieces:
            p.notify(piece)
            await asyncio.sleep(period_s)
        if then is not None:
            await then(p)

    return program


def forever(period_s=0.002, start=0):
    async def program(p):
        s = start
        while True:
            p.notify(frame_bytes(s))
            s += 1
            await asyncio.sleep(period_s)

    return program


async def collect(hat, n, timeout_s=5.0):
    out = []

    async def run():
        async for f in hat:
            out.append(f)
            if len(out) >= n:
                return

    await asyncio.wait_for(run(), timeout_s)
    return out


# ---------------------------------------------------------------- basics


def test_scan_connect_and_receive():
    async def main():
        radio = FakeRadio()
        radio.add("11:22:33:44:55:66", "Phone", nus=False)
        hat_p = radio.add(ADDR_A, HAT, program=streamer(range(50)))
        await pair_with(radio, hat_p)
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            assert hat.state == "connected"
            frames = await collect(hat, 50)
            assert [f.seq for f in frames] == list(range(50))
            assert frames[7] == Frame(7, 350, 16384, 10, -20, 7, 0xFF, 0)
            assert hat.device_info["address"] == ADDR_A
            assert hat.device_info["name"] == HAT
            assert hat.device_info["paired"] is True
            st = hat.stats
            assert st.connects == 1 and st.losses == 0
            assert st.decoder.orientation == 50 and st.decoder.crc_errors == 0
            frame, age = hat.latest()
            assert frame.seq == 49 and 0 <= age < 1.0
        assert hat.state == "closed"
        assert not hat_p.connected
        assert hat_p.withheld == 0  # every frame went over an encrypted link

    asyncio.run(main())


def test_connect_by_paired_address():
    async def main():
        radio = FakeRadio()
        radio.add(ADDR_B, HAT, program=streamer(range(5)))
        a = radio.add(ADDR_A, HAT, program=streamer(range(100, 105)))
        await pair_with(radio, a, address=ADDR_A.lower())
        async with hatlink.aopen(f"ble:{ADDR_A.lower()}", **fast(radio)) as hat:
            frames = await collect(hat, 5)
            assert [f.seq for f in frames] == list(range(100, 105))
            assert hat.device_info["address"] == ADDR_A and hat.device_info["paired"] is True

    asyncio.run(main())


def test_notifications_split_and_merged():
    rng = random.Random(4)

    def chunker(data):
        out, i = [], 0
        while i < len(data):
            n = rng.choice([1, 3, 7, 13, 19, 20, 21, 33, 40, 47])
            out.append(data[i : i + n])
            i += n
        return out

    split = streamer(range(300), period_s=0, chunker=chunker)

    async def program(p):
        # BLE never splits a notification, so the hat's reply to the link
        # check cannot land inside a split frame: stream after it (split
        # itself waits for the host's ping).
        await split(p)

    async def main():
        radio = FakeRadio()
        p = radio.add(ADDR_A, HAT, program=program)
        await pair_with(radio, p)
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            frames = await collect(hat, 300)
            assert [f.seq for f in frames] == list(range(300))
            st = hat.stats
            assert st.chunks_received > 100  # really split: not one notification per frame
            assert st.bytes_received == 300 * 20 + REPLY_BYTES
            assert st.decoder.crc_errors == 0 and st.decoder.resyncs == 0 and st.decoder.lost == 0

    asyncio.run(main())


def test_disconnect_mid_stream_then_reconnect():
    async def main():
        radio = FakeRadio()
        state = {"conn": 0}

        async def program(p):
            state["conn"] += 1
            await host_ready(p)
            if state["conn"] == 1:
                for s in range(20):
                    p.notify(frame_bytes(s))
                    await asyncio.sleep(0.001)
                p.notify(frame_bytes(20)[:9])  # the link breaks inside a frame
                p.advertising = False  # out of range until the link has tried and failed

                async def come_back():
                    hat = state.get("hat")
                    assert await wait_for(lambda: hat is not None and hat.stats.connect_failures >= 1)
                    p.advertising = True

                state["back"] = asyncio.get_running_loop().create_task(come_back())
                p.drop_link()
            else:
                for s in range(21, 40):
                    p.notify(frame_bytes(s))
                    await asyncio.sleep(0.001)

        p = radio.add(ADDR_A, HAT, program=program)
        await pair_with(radio, p)
        state["conn"] = 0  # the pairing's own connection ran the program once
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio, timeout=0.05)) as hat:
            state["hat"] = hat
            seen_states = []
            hat.on_state.append(seen_states.append)
            frames = await collect(hat, 39)
            await state["back"]
            assert [f.seq for f in frames] == list(range(20)) + list(range(21, 40))
            assert "lost" in seen_states and seen_states[-1] == "connected"
            st = hat.stats
            assert st.losses == 1 and st.connects == 2
            assert st.connect_failures >= 1  # it kept trying while the hat was away
            # The 9 bytes of frame 20 were dropped at the reconnect (a new byte
            # stream), not glued to the next connection's bytes and misparsed.
            assert st.decoder.crc_errors == 0 and st.decoder.discarded_bytes == 0
            assert st.bytes_received == 39 * 20 + 9 + 2 * REPLY_BYTES
            assert p.connects == 1 + 2  # pairing, then the link's two connections
            assert radio.scans >= 2  # a fresh scan before the reconnect
            assert radio.pairings == 1  # the reconnect used the bond, no new pairing

    asyncio.run(main())


def test_loss_does_not_raise_into_the_loop_and_frames_age():
    async def main():
        radio = FakeRadio()

        async def program(p):
            await host_ready(p)
            for s in range(5):
                p.notify(frame_bytes(s))
            await asyncio.sleep(0.01)
            p.advertising = False
            p.drop_link()

        p = radio.add(ADDR_A, HAT)
        await pair_with(radio, p)
        p.program = program
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio, timeout=0.02)) as hat:
            got = []
            async for f in hat.frames(idle_timeout_s=0.05):
                got.append(f)
                if got.count(None) >= 3:
                    break
            assert [f.seq for f in got if f is not None] == [0, 1, 2, 3, 4]
            assert hat.state == "lost"
            frame, age = hat.latest()
            assert frame.seq == 4 and age >= 0.1
            with pytest.raises(LinkError, match="lost"):
                await hat.send("ping")

    asyncio.run(main())


def test_not_found_lists_hats_seen():
    async def main():
        radio = FakeRadio()
        radio.add(ADDR_A, "HAT-0001")
        radio.add(ADDR_B, "HAT-0002", rssi=-61)
        radio.add("11:22:33:44:55:66", "Phone", nus=False)
        with pytest.raises(LinkError) as e:
            await hatlink.aopen("ble:HAT-9999?any=1", **fast(radio, timeout=0.1)).start()
        msg = str(e.value)
        assert "HAT-9999 not found" in msg
        assert f"HAT-0001 ({ADDR_A}" in msg and f"HAT-0002 ({ADDR_B}, -61 dBm)" in msg
        assert "1 other" in msg and "Phone" not in msg

    asyncio.run(main())


def test_no_bluetooth_adapter_with_adapter_wait_0_fails_at_once():
    radio = FakeRadio(available=False)
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="no Bluetooth adapter is available .*No Bluetooth adapters found"):
        hatlink.open(f"ble:{HAT}?any=1&adapter_wait=0", **fast(radio))
    assert time.monotonic() - t0 < 2.0


def test_device_without_uart_service():
    async def main():
        radio = FakeRadio()
        radio.add(ADDR_A, HAT, nus=False)
        with pytest.raises(LinkError, match="no Nordic UART TX"):
            await hatlink.aopen(f"ble:{HAT}?any=1", **fast(radio)).start()

    asyncio.run(main())


def test_send_and_ask_over_rx():
    radio = FakeRadio()
    text = b"hatlink-fw 0.1 rate=20Hz name=HAT-1A2B"

    def on_write(data):
        if data == b"version\n":
            parts = [text[i : i + 14] for i in range(0, len(text), 14)]
            for i, part in enumerate(parts):
                p.notify(encode(Reply(part, i < len(parts) - 1)))

    p = radio.add(ADDR_A, HAT, on_write=on_write, program=streamer(range(3)))
    paired(radio, p)
    p.received.clear()
    with hatlink.open(f"ble:{HAT}", **fast(radio)) as hat:
        assert hat.ask("version", timeout_s=2.0) == text.decode()
        assert hat.ask("ping", timeout_s=2.0) == "pong"
        hat.send("rate 50")
        long = "x" * 45
        hat.send(long)
    # the link check's ping comes first; the link's own reply never reached ask()
    assert p.received[:4] == [b"ping\n", b"version\n", b"ping\n", b"rate 50\n"]
    assert all(len(w) <= 20 for w in p.received)  # RX writes fit the default ATT MTU
    assert b"".join(p.received[4:]) == long.encode() + b"\n"


def test_sync_api_latest_and_iterator():
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, program=forever())
    paired(radio, p)
    with hatlink.open(f"ble:{HAT}", **fast(radio)) as hat:
        assert hat.state == "connected"
        it = iter(hat)
        seqs = [next(it).seq for _ in range(20)]
        assert seqs == list(range(seqs[0], seqs[0] + 20))
        frame, age = hat.latest()
        assert frame is not None and frame.seq >= seqs[-1] and age < 0.5
        assert hat.stats.decoder.orientation >= 20
    assert hat.state == "closed"
    assert hat.stats.state == "closed"


# ---------------------------------------------------------------- trust and security


def test_an_unpaired_hat_is_refused_before_any_radio_traffic():
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, secure=False, program=forever())
    with pytest.raises(LinkError) as e:
        hatlink.open(f"ble:{HAT}", **fast(radio))
    msg = str(e.value)
    assert f"has not paired with {HAT}" in msg and f"`hatlink pair {HAT}`" in msg
    assert "pairing window" in msg and "any=1" in msg
    assert radio.scans == 0 and p.connects == 0
    with pytest.raises(LinkError) as e:
        hatlink.open(f"ble:{ADDR_A}", **fast(radio))
    assert f"hatlink pair NAME --address {ADDR_A}" in str(e.value)
    assert radio.scans == 0 and p.connects == 0


@pytest.mark.parametrize(
    "refuse, words",
    [
        ("drop", ("dropped the connection while the link was being checked", "Operation failed")),
        ("smp", ("is not encrypted", "Not paired")),
        ("disconnect", ("dropped the connection while the link was being checked", "Operation failed")),
    ],
)
def test_a_stranger_reads_no_frame_and_gets_the_encryption_error(refuse, words):
    """An unpaired host (even with any=1) gets nothing from a secure hat whose window is closed,
    however the hat turns the pairing down; keys the refused pairing left on the host are removed."""
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, refuse=refuse, program=forever(period_s=0.001))
    delivered = []
    hat = hatlink.aopen(f"ble:{HAT}?any=1", **fast(radio))
    hat.on_frame.append(delivered.append)
    with pytest.raises(LinkError) as e:
        asyncio.run(hat.start())
    msg = str(e.value)
    assert all(w in msg for w in words), msg
    assert f"`hatlink pair {HAT}`" in msg and "switch the hat off and on" in msg
    assert delivered == [] and p.sent == 0  # no frame reached this computer
    assert p.received == [] and p.refused_writes == 1  # its write changed nothing on the hat
    assert radio.host_bonds == set() and p.bonds == set()  # and no bond is left on either side
    assert not p.connected


def test_a_silent_link_is_reported_as_not_encrypted():
    """A hat that accepts the check write but sends nothing (e.g. an unencrypted link) is an error."""
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, secure=False, replies={})  # answers nothing, streams nothing
    with pytest.raises(LinkError) as e:
        hatlink.open(f"ble:{HAT}?any=1", **fast(radio, verify_timeout=0.2))
    msg = str(e.value)
    assert "sent nothing within 0.2 s" in msg and "not encrypted" in msg and f"hatlink pair {HAT}" in msg
    assert p.received == [b"ping\n"] and not p.connected


def test_a_paired_host_keeps_working_across_reconnects_power_cycles_and_new_clients():
    async def main():
        radio = FakeRadio()
        p = radio.add(ADDR_A, HAT)
        await pair_with(radio, p)  # (the pairing link is not encrypted until the bond exists)
        p.program = forever()
        for round_ in range(2):  # two links: new BleakClient objects, same bonds
            async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
                await collect(hat, 10)
                p.drop_link()  # out of range for a moment
                assert await wait_for(lambda: hat.stats.connects == 2)
                await collect(hat, 10)
                p.power_cycle(window=False)  # switched off and on: the bond is in flash
                assert await wait_for(lambda: hat.stats.connects == 3)
                frames = await collect(hat, 10)
                assert len(frames) == 10 and hat.device_info["paired"] is True
        assert radio.pairings == 1  # never paired again
        assert p.connects == 1 + 2 * 3
        assert p.withheld == 0 and p.refused_writes == 0

    asyncio.run(main())


def test_a_same_name_spoofer_is_refused(caplog):
    """A device copying the paired hat's name (no security, valid CRCs, louder) never connects."""

    async def main():
        radio = FakeRadio()
        mine = radio.add(ADDR_A, HAT, rssi=-70, program=forever())
        await pair_with(radio, mine)
        spoofer = radio.add(ADDR_B, HAT, rssi=-30, secure=False, program=forever(start=900))
        with caplog.at_level(logging.WARNING, logger="hatlink.link.ble"):
            async with hatlink.aopen(f"ble:{HAT}", **fast(radio, settle=0.1)) as hat:
                frames = await collect(hat, 10)
                assert all(f.seq < 900 for f in frames)
                assert hat.device_info["address"] == ADDR_A
        assert spoofer.connects == 0
        refusals = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert refusals and all(f"refusing {ADDR_B}" in m and f"paired with {ADDR_A}" in m for m in refusals)

        radio.peripherals.remove(mine)  # only the spoofer is around now
        for url in (f"ble:{HAT}", f"ble:{HAT}?any=1"):  # any=1 does not override a pairing
            with pytest.raises(LinkError) as e:
                await hatlink.aopen(url, **fast(radio, timeout=0.2)).start()
            msg = str(e.value)
            assert f"paired with {ADDR_A}" in msg and f"refused {ADDR_B}" in msg and "hatlink pair" in msg
        assert spoofer.connects == 0 and spoofer.sent == 0

    asyncio.run(main())


def test_a_spoofer_copying_the_address_cannot_connect():
    """BlueZ encrypts a paired address with its key while connecting; a copy without the key fails."""

    async def main():
        radio = FakeRadio()
        mine = radio.add(ADDR_A, HAT, program=forever())
        await pair_with(radio, mine)
        radio.peripherals.remove(mine)
        spoofer = radio.add(ADDR_A, HAT, secure=False, program=forever(start=900))
        delivered = []
        hat = hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout=0.05, connect_timeout_s=0.5))
        hat.on_frame.append(delivered.append)
        # the encryption fails in every attempt: the link gives up after 5 identical
        # failures (ble: attempts) or at its deadline, whichever comes first
        with pytest.raises(LinkError, match=r"no connection within 0.5 s|gave up: .* 5 times .*TimeoutError"):
            await hat.start()
        assert delivered == [] and spoofer.sent == 0

    asyncio.run(main())


def test_two_same_name_devices_with_any_is_an_error():
    async def main():
        radio = FakeRadio()
        a = radio.add(ADDR_A, HAT)
        b = radio.add(ADDR_B, HAT)
        with pytest.raises(LinkError) as e:
            async with hatlink.aopen(f"ble:{HAT}?any=1", **fast(radio, settle=0.1)):
                pass
        assert ADDR_A in str(e.value) and ADDR_B in str(e.value) and "hatlink pair" in str(e.value)
        assert a.connects == 0 and b.connects == 0

    asyncio.run(main())


def test_any_connects_to_an_unpaired_hat_and_warns(caplog):
    radio = FakeRadio()
    radio.add(ADDR_A, HAT, secure=False, program=forever())  # firmware without radio security
    with caplog.at_level(logging.WARNING, logger="hatlink.link.ble"):
        with hatlink.open(f"ble:{HAT}?any=1", **fast(radio)) as hat:
            it = iter(hat)
            assert len([next(it) for _ in range(5)]) == 5
            assert hat.device_info["paired"] is False
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert "has not paired with" in warnings[0] and f"hatlink pair {HAT}" in warnings[0]
    assert allow_unpaired(f"ble:{HAT}") == f"ble:{HAT}?any=1"
    assert allow_unpaired(f"ble:{HAT}?timeout=3") == f"ble:{HAT}?timeout=3&any=1"
    with pytest.raises(LinkError, match="ble: links only"):
        allow_unpaired("serial:/dev/ttyUSB0")


def test_any_with_the_window_open_gets_bonded_by_the_stack(caplog):
    """BlueZ answers the hat's Insufficient Authentication by pairing (att.c change_security);
    in the window that bonds, so the link works; hatlink still calls it unpaired."""
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, pairing_window=True, program=forever())
    with caplog.at_level(logging.WARNING, logger="hatlink.link.ble"):
        with hatlink.open(f"ble:{HAT}?any=1", **fast(radio)) as hat:
            it = iter(hat)
            assert len([next(it) for _ in range(5)]) == 5
            assert hat.device_info["paired"] is False
    assert radio.pairings == 1 and ADDR_A in radio.host_bonds and radio.host_address in p.bonds
    assert any("has not paired with" in r.getMessage() for r in caplog.records)
    with pytest.raises(LinkError, match="has not paired with"):  # not in the user config
        hatlink.open(f"ble:{HAT}", **fast(radio))


def test_an_old_address_pin_or_a_damaged_entry_is_not_trusted(config_dir):
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, secure=False, program=forever())
    config_dir.mkdir(parents=True)
    path = config_dir / "config.json"
    path.write_text(json.dumps({"pins": {HAT: {"address": ADDR_A, "pinned_utc": "2026-01-01T00:00:00+00:00"}}}))
    with pytest.raises(LinkError) as e:
        hatlink.open(f"ble:{HAT}", **fast(radio))
    assert f"pinned to {ADDR_A} but was never paired" in str(e.value) and f"hatlink pair {HAT}" in str(e.value)
    for damaged in ({"address": 5, "paired": True}, {"address": "not-an-address", "paired": True}, "x", None):
        path.write_text(json.dumps({"pins": {HAT: damaged}}))
        with pytest.raises(LinkError, match="has not paired with"):
            hatlink.open(f"ble:{HAT}", **fast(radio))
    assert p.connects == 0


# ---------------------------------------------------------------- pairing


def test_pairing_with_the_window_closed_fails_with_what_to_do():
    radio = FakeRadio()
    shapes = {
        "drop": "dropped the connection right after pairing",  # the hatlink firmware
        "smp": "AuthenticationFailed",
        "disconnect": "AuthenticationCanceled",
    }
    for refuse, shape in shapes.items():
        p = radio.add(ADDR_A, HAT, refuse=refuse)
        with pytest.raises(LinkError) as e:
            asyncio.run(pairing.pair(HAT, scan_timeout_s=0.3, backend=radio.client_backend(),
                                     scanner_backend=radio.scanner_backend()))
        msg = str(e.value)
        assert "refused to pair" in msg and "pairing window is closed" in msg
        assert "switch the hat off and on again" in msg and f"`hatlink pair {HAT}`" in msg
        assert shape in msg  # what the stack said is kept
        assert radio.host_bonds == set() and p.bonds == set()  # keys the hat refused were removed
        assert userconfig.hat(HAT) is None
        assert not p.connected
        radio.peripherals.remove(p)


def test_pairing_again_with_the_window_closed_keeps_a_working_bond():
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, program=forever())
    first = paired(radio, p)
    again = asyncio.run(pairing.pair(HAT, scan_timeout_s=0.3, backend=radio.client_backend(),
                                     scanner_backend=radio.scanner_backend()))  # window closed
    assert again.address == first.address == ADDR_A and radio.pairings == 1
    assert ADDR_A in radio.host_bonds and radio.host_address in p.bonds
    with hatlink.open(f"ble:{HAT}", **fast(radio)) as hat:
        assert next(iter(hat)) is not None


def test_pairing_records_the_identity_and_unpair_removes_the_bond():
    radio = FakeRadio()
    p = radio.add(ADDR_A, HAT, program=forever())
    result = paired(radio, p)
    assert (result.name, result.address, result.identity, result.pairs_on_demand) == (HAT, ADDR_A, "address", False)
    entry = userconfig.hat(HAT)
    assert entry is not None and entry.paired and entry.address == ADDR_A and entry.paired_utc
    assert ADDR_A in radio.host_bonds and radio.host_address in p.bonds
    assert not p.connected  # pairing leaves the hat free for the link

    removed = asyncio.run(pairing.unpair(HAT, backend=radio.client_backend()))
    assert removed is not None and removed.os_bond_removed and removed.note == ""
    assert radio.host_bonds == set() and userconfig.hat(HAT) is None
    assert radio.host_address in p.bonds  # the hat keeps its side until its bonds are cleared
    with pytest.raises(LinkError, match="has not paired with"):
        hatlink.open(f"ble:{HAT}", **fast(radio))
    assert asyncio.run(pairing.unpair(HAT, backend=radio.client_backend())) is None


def test_a_hat_that_forgot_the_bond_cannot_connect_and_re_pairing_says_how():
    async def main():
        radio = FakeRadio()
        p = radio.add(ADDR_A, HAT, program=forever())
        await pair_with(radio, p)
        p.bonds.clear()  # the hat's bonds were cleared on the hat
        with pytest.raises(LinkError, match="no connection within"):
            await hatlink.aopen(f"ble:{HAT}", **fast(radio, connect_timeout=0.05, connect_timeout_s=0.3)).start()
        with pytest.raises(LinkError) as e:
            await pair_with(radio, p, connect_timeout_s=0.05)
        assert f"hatlink pair {HAT} --forget" in str(e.value)
        await pairing.unpair(HAT, backend=radio.client_backend())
        await pair_with(radio, p)
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            assert len(await collect(hat, 5)) == 5

    asyncio.run(main())


def test_macos_pairs_on_demand_and_records_its_uuid():
    async def main():
        radio = FakeRadio(platform="macos")
        p = radio.add(MAC_UUID, HAT, program=forever())
        result = await pair_with(radio, p)
        assert result.identity == "macos-uuid" and result.pairs_on_demand and result.address == MAC_UUID
        assert userconfig.hat(HAT).identity == "macos-uuid"
        async with hatlink.aopen(f"ble:{HAT}", **fast(radio)) as hat:
            assert len(await collect(hat, 5)) == 5
        removed = await pairing.unpair(HAT, backend=radio.client_backend())
        assert removed is not None and not removed.os_bond_removed and "System Settings" in removed.note

        # a stranger Mac, window closed: a stack that fails the pairing gives the
        # ATT error, the hatlink firmware drops the link; no frames either way
        other = FakeRadio(platform="macos")
        q = other.add(MAC_UUID, HAT, refuse="smp", program=forever())
        with pytest.raises(LinkError) as e:
            await hatlink.aopen(f"ble:{HAT}?any=1", **fast(other)).start()
        assert "not encrypted" in str(e.value) and "BleakGATTProtocolError" in str(e.value)
        q.refuse = "drop"
        with pytest.raises(LinkError) as e:
            await hatlink.aopen(f"ble:{HAT}?any=1", **fast(other)).start()
        assert "dropped the connection" in str(e.value) and "disconnected" in str(e.value)
        assert q.sent == 0 and q.received == []

    asyncio.run(main())
