# Radio security on the fake NimBLE stack: bonding through the secret IRQs,
# encryption before any frame, the pairing window, bonded-only state
# changes, reconnects and power cycles, and the attacks docs/security.md
# names.  Runs under pytest and in the MicroPython VM (tools/mptest.py).

import ble_uart
import bonds
import commands
import pairing
from ble_uart import SECURE_TIMEOUT_MS
from fake_ble import ATT_INSUFFICIENT_AUTHEN, ATT_INSUFFICIENT_ENC, OUR_IRK, FakeCentral
from fake_board import FakePin
from hatrig import Rig

HOST = "AA:BB:CC:DD:EE:01"
STRANGER = "66:77:88:99:AA:BB"


def _stored(rig):
    """The bond entries on the rig's flash: [(type, key)]."""
    entries = bonds.decode(rig.bond_flash.data)
    return [(t, k) for t, k, v in entries] if entries is not None else None


def test_a_stranger_reads_no_frame_and_changes_no_state():
    offsets = b"(\x00)\x00*\x00+\x00,\x00-\x00.\x00/\x000\x001\x002\x00"
    rig = Rig(connect=False)
    rig.store.save(offsets)
    stranger = rig.ble.connect(3, STRANGER)
    rig.run(40)  # 2 s: the hat samples, the stranger sits on an unencrypted link
    assert rig.ble.notify_count == 0 and rig.frames == []
    # the stack refuses its writes and reads: no bond for it -> "insufficient authentication"
    for cmd in (b"rate 1", b"clear", b"unpair", b"ping"):
        assert rig.ble.write_rx(cmd, 3) == ATT_INSUFFICIENT_AUTHEN
    assert rig.ble.read_tx(3)[0] == ATT_INSUFFICIENT_AUTHEN
    rig.run(60)
    s = rig.sampler
    assert s.rate_hz == 20 and s.commands == 0 and rig.store.load() == offsets
    assert rig.ble.notify_count == 0
    # it never secures the link: dropped after SECURE_TIMEOUT_MS, advertising again
    rig.run(until_s=SECURE_TIMEOUT_MS / 1000.0 + 0.2)
    assert rig.ble.disconnect_requests == [3] and s.uart.insecure == 1
    assert rig.ble.advertising and s.uart.conn is None
    assert stranger.keys == {} and _stored(rig) == [(OUR_IRK, b"irk")]  # only the hat's own IRK


def test_a_stranger_that_pairs_after_the_window_closed_is_dropped_and_stored_nowhere():
    rig = Rig(config={"pair_window_s": 5})  # the host bonds at once, closing the window
    flash_before = rig.bond_flash.data
    rig.run(until_s=6.0)
    assert not rig.sampler.window.is_open
    flash_before = rig.bond_flash.data
    rig.ble.disconnect(1)
    stranger = FakeCentral(STRANGER, seed=99)
    rig.ble.connect(4, central=stranger)
    assert not rig.ble.pair(4)  # Just Works completes, then the hat drops the link
    assert rig.ble.disconnect_requests == [4]
    s = rig.sampler
    assert s.bonds.refused == 1 and s.uart.insecure == 1
    rig.frames = []
    rig.run(rig.sampler.samples + 20)
    assert s.uart.conn is None and rig.frames == []
    assert rig.bond_flash.data == flash_before  # the hat kept no key of it
    assert s.bonds.identities() == [HOST]
    assert any("refused a new bond from 66:77:88:99:AA:BB" in m for m in rig.logs)
    # the host still gets in with its keys
    assert rig.connect_host(5)
    rig.run(rig.sampler.samples + 10)
    assert len(rig.orientation()) == 10


def test_no_frame_goes_out_before_the_encryption_update():
    rig = Rig(connect=False)
    rig.ble.connect(1, central=rig.central)
    rig.run(20)
    assert rig.ble.notify_count == 0  # connected, not encrypted: nothing
    assert rig.ble.pair(1)
    rig.run(40)
    assert rig.ble.plain_notifies == 0
    o = rig.orientation()
    assert len(o) == 20 and o[0][2] > 0  # the sequence counted on while nobody could listen


def test_a_bonded_host_works_across_reconnects_and_power_cycles():
    rig = Rig()
    rig.run(40)
    assert rig.sampler.uart.bonded and rig.sampler.uart.identity == HOST
    assert (bonds.PEER_SEC, bytes((0, 1, 0xEE, 0xDD, 0xCC, 0xBB, 0xAA))) in _stored(rig)
    rig.ble.write_rx(b"rate 50")
    rig.run(rig.sampler.samples + 5)
    assert rig.replies()[-1] == b"ok rate 50" and rig.sampler.rate_hz == 50
    # reconnect: the central re-encrypts with its stored LTK, no new pairing
    rig.ble.disconnect(1)
    pairings = len(rig.ble.pairings)
    assert rig.connect_host(2)
    assert len(rig.ble.pairings) == pairings
    rig.frames = []
    rig.run(rig.sampler.samples + 10)
    assert len(rig.orientation()) == 10
    # power cycle: a new stack and sampler, the same flash and the same host
    flash, host = rig.bond_flash, rig.central
    second = Rig(bond_flash=flash, central=host, connect=False)
    assert second.sampler.bonds.identities() == [HOST]
    assert second.ble.irk == rig.ble.irk  # the hat's own IRK came back from flash
    assert host.id_key in second.ble.resolving  # the peer IRKs were read at active(True)
    assert second.connect_host(1)
    second.run(30)
    assert second.sampler.uart.bonded and len(second.orientation()) == 30
    second.ble.write_rx(b"clear")
    second.run(32)
    assert second.replies()[-1] == b"ok cleared"
    # and once more, with the window closed this time
    third = Rig(bond_flash=flash, central=host, config={"pair_window_s": 0})
    third.run(10)
    assert not third.sampler.window.is_open and third.sampler.uart.bonded
    assert len(third.orientation()) == 10
    assert third.ble.pairings == []  # keys restored, nothing paired


def test_a_closed_window_refuses_a_new_bond_and_a_new_bond_closes_it():
    rig = Rig(connect=False, config={"pair_window_s": 10})
    assert rig.sampler.window.is_open and rig.sampler.bonds.accepting
    rig.run(until_s=9.0)
    assert "pair open 1s" in rig.sampler.info()
    rig.run(until_s=10.1)
    assert not rig.sampler.window.is_open and not rig.sampler.bonds.accepting
    rig.ble.connect(1, central=rig.central)
    assert not rig.ble.pair(1)
    assert rig.sampler.bonds.identities() == [] and rig.central.keys  # only the central kept keys
    # ... and those keys are worth nothing to the hat
    rig.central.keys = {}
    # in a fresh window the first bond is taken, and it closes the window
    rig2 = Rig(connect=False, config={"pair_window_s": 60})
    assert rig2.connect_host(1)
    rig2.run(2)
    assert not rig2.sampler.window.is_open
    assert any("pairing window closed (a new bond was made)" in m for m in rig2.logs)
    rig2.ble.disconnect(1)
    late = FakeCentral(STRANGER, seed=5)
    rig2.ble.connect(2, central=late)
    assert not rig2.ble.pair(2)
    assert rig2.sampler.bonds.identities() == [HOST]


def test_an_unbonded_peer_gets_a_clear_refusal_for_state_changes():
    offsets = b"(\x00)\x00*\x00+\x00,\x00-\x00.\x00/\x000\x001\x002\x00"
    guest = FakeCentral("12:34:56:78:9A:BC", bond=False)
    rig = Rig(central=guest)  # pairs in the window without bonding: a guest
    rig.store.save(offsets)
    u = rig.sampler.uart
    assert not u.bonded and u.level == 1 and rig.sampler.bonds.identities() == []
    rig.run(20)
    for cmd in (b"rate 1", b"clear", b"save", b"unpair"):
        rig.ble.write_rx(cmd)
        rig.run(rig.sampler.samples + 1)
        assert rig.replies()[-1] == commands.ERR_NOT_BONDED, cmd
    rig.ble.write_rx(b"ping")
    rig.run(rig.sampler.samples + 1)
    assert rig.replies()[-1] == b"pong"
    s = rig.sampler
    assert s.rate_hz == 20 and rig.store.load() == offsets and s.dispatcher.refused == 4
    assert s.stats()["not_bonded_refusals"] == 4


def test_a_guest_is_only_let_in_while_the_window_is_open():
    rig = Rig(connect=False, config={"pair_window_s": 1})
    rig.run(until_s=1.5)
    guest = FakeCentral("12:34:56:78:9A:BC", bond=False)
    rig.ble.connect(2, central=guest)
    assert not rig.ble.pair(2)  # encrypted, but paired outside the window
    assert rig.sampler.uart.insecure == 1 and rig.ble.disconnect_requests == [2]


def test_a_central_whose_keys_the_hat_lost_cannot_encrypt():
    rig = Rig()
    rig.run(20)
    host = rig.central
    lost = Rig(central=host, connect=False, config={"pair_window_s": 0})  # a new flash: no bonds
    lost.ble.connect(1, central=host)
    assert not lost.ble.encrypt(1) and host.last_failure == "PIN or key missing"
    assert lost.ble.write_rx(b"rate 5", 1) == ATT_INSUFFICIENT_AUTHEN
    lost.run(40)
    assert lost.ble.notify_count == 0 and lost.sampler.rate_hz == 20
    # the hat still has the keys -> the same write is "insufficient encryption"
    # (the central should encrypt), as NimBLE's check_perms answers
    rig.ble.disconnect(1)
    rig.ble.connect(2, central=host)
    assert rig.ble.write_rx(b"rate 5", 2) == ATT_INSUFFICIENT_ENC
    assert rig.ble.encrypt(2)


def test_a_same_address_spoofer_cannot_replace_the_hosts_bond():
    rig = Rig(config={"pair_window_s": 3})
    rig.run(until_s=4.0)
    flash = rig.bond_flash.data
    rig.ble.disconnect(1)
    spoofer = FakeCentral(HOST, seed=1234)  # the host's public address, none of its keys
    rig.ble.connect(2, central=spoofer)
    assert rig.ble.write_rx(b"unpair", 2) == ATT_INSUFFICIENT_ENC
    assert not spoofer.keys
    assert not rig.ble.pair(2)  # NimBLE deletes the "old bond" and re-pairs; the hat refuses
    assert rig.ble.disconnect_requests == [2]
    rig.run(rig.sampler.samples + 5)
    assert rig.bond_flash.data == flash
    assert rig.connect_host(3)  # the real host's keys still work
    rig.ble.write_rx(b"ping")
    rig.run(rig.sampler.samples + 2)
    assert rig.replies()[-1] == b"pong"


def test_the_button_held_5_s_opens_the_window_again():
    button = FakePin(1)
    rig = Rig(config={"pair_window_s": 30, "button_pin": 4}, button=button)
    rig.run(until_s=1.0)
    assert not rig.sampler.window.is_open  # the host's bond closed it
    rig.at(2.0, lambda: button.value(0))
    rig.at(2.0 + (pairing.HOLD_MS - 100) / 1000.0, lambda: button.value(1))
    rig.run(until_s=8.0)
    assert not rig.sampler.window.is_open  # 4.9 s was not long enough
    rig.at(9.0, lambda: button.value(0))
    rig.at(9.0 + pairing.HOLD_MS / 1000.0 + 0.1, lambda: button.value(1))
    rig.run(until_s=9.0 + pairing.HOLD_MS / 1000.0 + 0.2)
    s = rig.sampler
    assert s.window.is_open and s.window.opened == 2
    assert s.window.remaining_s(rig.clock.ticks_ms()) in (30, 29)
    assert any("pairing window open for 30 s (button held)" in m for m in rig.logs)
    assert rig.led.colour in ((0, 30, 0),)  # the host is connected: green
    second = FakeCentral("11:22:33:44:55:66", seed=3)
    rig.ble.disconnect(1)
    assert rig.connect_host(2, second)
    rig.run(rig.sampler.samples + 2)
    assert s.bonds.identities() == [HOST, "11:22:33:44:55:66"] and not s.window.is_open


def test_status_and_info_show_the_window_and_the_bonds():
    rig = Rig(connect=False, config={"pair_window_s": 60})
    rig.run(20)
    rig.connect_host(1)
    rig.ble.write_rx(b"status")
    rig.run(22)
    assert rig.replies()[-1] == b"ok pair closed bonds " + HOST.encode()
    rig.ble.write_rx(b"info")
    rig.run(24)
    assert rig.replies()[-1].endswith(b" pair closed bonds 1")
    fresh = Rig(connect=False, config={"pair_window_s": 60})
    fresh.run(until_s=1.5)
    assert fresh.sampler.security_text() == "pair open 59s bonds none"
    assert any("pairing window open for 60 s (power-on)" in m for m in fresh.logs)
    assert fresh.led.colour == (30, 0, 40) or fresh.led.colour == (0, 0, 0)  # purple, blinking


def test_unpair_forgets_every_bond_and_drops_the_link():
    rig = Rig()
    rig.run(20)
    rig.ble.write_rx(b"unpair")
    rig.run(24)  # reply, then the drop, then the stack's disconnect
    assert rig.replies()[-1] == b"ok unpaired 1"
    assert rig.ble.disconnect_requests == [1] and rig.sampler.uart.conn is None
    assert rig.sampler.bonds.identities() == []
    assert [t for t, k in _stored(rig)] == [OUR_IRK]  # the hat's own IRK stays
    rig.ble.connect(2, central=rig.central)
    assert not rig.ble.encrypt(2)  # its old keys are gone on the hat


def test_a_short_encryption_key_is_not_enough():
    for size in (7, 15):  # the smallest a central may offer, and one short of 16
        weak = FakeCentral("AA:BB:CC:DD:EE:07", max_key_size=size)
        rig = Rig(central=weak, connect=False)
        rig.ble.connect(1, central=weak)
        assert not rig.ble.pair(1), size
        assert rig.sampler.uart.insecure == 1 and any("%d-byte key" % size in m for m in rig.logs), size
    full = FakeCentral("AA:BB:CC:DD:EE:07", max_key_size=16)
    rig = Rig(central=full)
    assert rig.sampler.uart.bonded and rig.ble.link(1).key_size == 16


def test_a_phone_with_private_addresses_is_known_by_its_identity_once_bonded():
    phone = FakeCentral("C4:00:00:00:00:09", random=True, private=True, seed=11)
    rig = Rig(connect=False, central=phone, config={"allowlist": ["C4:00:00:00:00:09"]})
    rig.ble.connect(1, central=phone)
    first = rig.sampler.uart.peer
    assert first != "C4:00:00:00:00:09" and int(first[:2], 16) & 0xC0 == 0x40  # an RPA
    assert rig.ble.pair(1) and rig.sampler.uart.identity == "C4:00:00:00:00:09"
    rig.ble.disconnect(1)
    rig.ble.connect(2, central=phone)
    assert rig.sampler.uart.peer == "C4:00:00:00:00:09"  # resolved with its IRK
    assert rig.ble.encrypt(2)
    # a phone whose identity is not on the allowlist is dropped once it shows it
    other = FakeCentral("C4:00:00:00:00:0A", random=True, private=True, seed=12)
    rig2 = Rig(connect=False, central=other, config={"allowlist": ["C4:00:00:00:00:09"]})
    rig2.ble.connect(1, central=other)
    assert not rig2.ble.pair(1)
    assert any("not on the allowlist" in m for m in rig2.logs)
    # it keeps no bond there, and the window stays open for the owner
    rig2.run(2)
    assert rig2.sampler.bonds.identities() == [] and rig2.sampler.window.is_open
    assert bonds.decode(rig2.bond_flash.data) == [(OUR_IRK, b"irk", rig2.ble.irk)]
    phone.forget()  # its keys were for the first rig's hat (the same MAC)
    assert rig2.connect_host(2, phone)
    assert rig2.sampler.bonds.identities() == ["C4:00:00:00:00:09"]
    # a guest (no bonding: no identity) from a private address is not let in either
    guest = FakeCentral("C4:00:00:00:00:0C", random=True, private=True, bond=False, seed=13)
    rig3 = Rig(connect=False, central=guest, config={"allowlist": ["C4:00:00:00:00:09"]})
    rig3.ble.connect(1, central=guest)
    assert not rig3.ble.pair(1) and rig3.sampler.uart.level == 0
    assert any("guest from" in m for m in rig3.logs)


def test_a_bonded_phone_with_rotating_private_addresses_is_let_in_on_every_reconnect():
    # The phone shows a new resolvable private address on every connection;
    # the stack resolves it with the IRK from the bond (also after a power
    # cycle: the IRKs come back from bonds.bin at active(True)) and reports
    # the identity, which is on the allowlist.
    phone = FakeCentral("C4:00:00:00:00:09", random=True, private=True, seed=21)
    cfg = {"allowlist": ["C4:00:00:00:00:09"], "pair_window_s": 60}
    rig = Rig(connect=False, central=phone, config=cfg)
    assert rig.connect_host(1, phone) and rig.sampler.uart.bonded
    rig.run(5)
    seen = [rig.ble.link(1).ota_addr]
    rig.ble.disconnect(1)
    rig.run(until_s=61.0)  # the pairing window is closed now
    assert not rig.sampler.window.is_open
    for conn in (2, 3, 4):
        rig.ble.connect(conn, central=phone)
        link = rig.ble.link(conn)
        seen.append(link.ota_addr)
        assert rig.sampler.uart.peer == "C4:00:00:00:00:09", conn  # resolved
        assert rig.ble.encrypt(conn) and rig.sampler.uart.bonded, conn
        n = len(rig.orientation())
        rig.run(rig.sampler.samples + 5)
        assert len(rig.orientation()) == n + 5, conn
        rig.ble.disconnect(conn)
    assert len(set(seen)) == 4 and all(a[0] & 0xC0 == 0x40 for a in seen)  # four different RPAs
    # a power cycle: same bond file, a new stack
    again = Rig(connect=False, central=phone, bond_flash=rig.bond_flash, config=cfg)
    again.run(until_s=61.0)
    again.ble.connect(1, central=phone)
    assert again.sampler.uart.peer == "C4:00:00:00:00:09" and again.ble.encrypt(1)
    assert again.sampler.uart.bonded and again.sampler.uart.identity == "C4:00:00:00:00:09"


def test_an_unknown_private_address_is_turned_away_at_connect_once_the_window_is_closed():
    # Not resolved by the stack = no bond here; with the window closed it
    # can neither bond nor be a guest, so it must not hold the hat for the
    # 20 s a link gets to be secured.
    owner = FakeCentral("C4:00:00:00:00:09", random=True, private=True, seed=21)
    for cfg in ({"pair_window_s": 0}, {"pair_window_s": 0, "allowlist": ["C4:00:00:00:00:0A"]}):
        stranger = FakeCentral("C4:00:00:00:00:0A", random=True, private=True, seed=22)
        rig = Rig(connect=False, central=owner, config=cfg)
        rig.run(2)
        assert rig.ble.connect(1, central=stranger) is not None
        assert rig.ble.disconnect_requests == [1] and rig.sampler.uart.rejected == 1, cfg
        rig.run(8)
        assert rig.ble.connections == [] and rig.ble.advertising, cfg  # free for the owner at once
        assert rig.sampler.uart.insecure == 0 and rig.sampler.bonds.identities() == []


def test_a_new_phone_is_judged_by_the_identity_it_bonds_with_and_the_stack_moves_to_it():
    phone = FakeCentral("C4:00:00:00:00:09", random=True, private=True, seed=23)
    rig = Rig(connect=False, central=phone, config={"allowlist": ["C4:00:00:00:00:09"]})
    rig.ble.connect(1, central=phone)
    rpa = rig.ble.link(1).addr
    assert rig.sampler.uart.peer == ble_uart.format_addr(rpa) and rpa[0] & 0xC0 == 0x40
    assert rig.ble.pair(1) and rig.sampler.uart.identity == "C4:00:00:00:00:09"
    # NimBLE moved the link to the identity (ble_sm_persist_keys); the
    # disconnect IRQ carries it
    assert rig.ble.link(1).addr == bytes((0xC4, 0, 0, 0, 0, 0x09))
    rig.ble.disconnect(1)
    assert rig.ble.disconnects_reported == [(1, 1, bytes((0xC4, 0, 0, 0, 0, 0x09)))]
    assert rig.sampler.uart.conn is None and rig.ble.advertising


def test_the_allowlist_still_turns_away_a_public_address_at_connect():
    rig = Rig(connect=False, config={"allowlist": ["aa:bb:cc:dd:ee:02"]})
    rig.ble.connect(1, "AA:BB:CC:DD:EE:01")
    assert rig.ble.disconnect_requests == [1] and rig.sampler.uart.rejected == 1
    rig.run(2)
    assert rig.ble.advertising and rig.ble.connections == []  # advertising again after the rejection
    allowed = FakeCentral("AA:BB:CC:DD:EE:02")
    assert rig.connect_host(2, allowed)
    rig.run(12)
    assert rig.sampler.uart.peer == "AA:BB:CC:DD:EE:02" and len(rig.orientation()) == 10


def test_the_irk_is_asked_for_before_anything_else_and_kept():
    rig = Rig(connect=False)
    entries = bonds.decode(rig.bond_flash.data) if rig.bond_flash.data else None
    assert entries is None  # not flushed before the first loop
    rig.run(1)
    entries = bonds.decode(rig.bond_flash.data)
    assert entries == [(OUR_IRK, b"irk", rig.ble.irk)]
    assert rig.ble.irk != bytes(16)


def test_a_damaged_bond_file_means_no_bonds_until_a_new_one():
    rig = Rig()
    rig.run(5)
    good = rig.bond_flash.data
    for damage in (good[:-1], good[:10] + bytes((good[10] ^ 1,)) + good[11:], b"HB1", b""):
        flash = bonds.RamFlash(damage)
        again = Rig(bond_flash=flash, central=rig.central, connect=False, config={"pair_window_s": 0})
        assert again.sampler.bonds.identities() == [] and again.sampler.bonds.damaged
        again.ble.connect(1, central=rig.central)
        assert not again.ble.encrypt(1)
        assert any("damaged" in m for m in again.logs)
    assert bonds.decode(good) is not None


def test_a_locked_hat_does_not_advertise_and_takes_no_central():
    rig = Rig(connect=False, config={"allowlist": ["AA:BB:CC:DD:EE:01", "nope"]})
    s = rig.sampler
    assert s.locked and s.uart.locked
    assert rig.ble.adverts == [] and not rig.ble.advertising
    # not advertising, so nobody can connect, not even a known host
    assert rig.ble.connect(1, central=rig.central) is None and rig.ble.connect_misses == 1
    assert rig.ble.connections == [] and s.uart.conn is None
    rig.run(until_s=31.0)
    assert rig.ble.notify_count == 0 and not s.window.is_open
    locks = [m for m in rig.logs if m.startswith("LOCKED: config.json is damaged")]
    assert len(locks) == 2  # at boot and again 30 s later
    assert "allowlist entry 'nope'" in locks[0]
    assert rig.led.colour in ((60, 0, 0), (0, 0, 0))
    assert (0, 0, 0) in rig.led.history  # blinking, unlike a sensor fault
    assert " cfg locked " in s.info() and s.stats()["locked"]


# -- the parts on their own, at their boundaries ------------------------------


def test_the_window_opens_at_exactly_the_hold_time_and_closes_at_exactly_its_end():
    from fake_clock import FakeClock

    clock = FakeClock()
    store = bonds.BondStore()
    w = pairing.PairingWindow(clock, 10, store)
    t0 = clock.ticks_ms()
    assert w.is_open and store.accepting and w.remaining_s(t0) == 10
    w.update(clock.ticks_add(t0, 9999), False)
    assert w.is_open and w.remaining_s(clock.ticks_add(t0, 9999)) == 1
    w.update(clock.ticks_add(t0, 10000), False)
    assert not w.is_open and not store.accepting and w.text(t0) == "pair closed"
    p = clock.ticks_add(t0, 20000)
    w.update(p, True)
    w.update(clock.ticks_add(p, pairing.HOLD_MS - 1), True)
    assert not w.is_open
    w.update(clock.ticks_add(p, pairing.HOLD_MS), True)
    assert w.is_open and w.opened == 2
    w.close("test")
    w.update(clock.ticks_add(p, pairing.HOLD_MS + 50), True)  # the same press does not reopen it
    assert not w.is_open
    w.update(clock.ticks_add(p, pairing.HOLD_MS + 100), False)
    q = clock.ticks_add(p, pairing.HOLD_MS + 200)
    w.update(q, True)
    w.update(clock.ticks_add(q, pairing.HOLD_MS), True)
    assert w.is_open and w.opened == 3
    never = pairing.PairingWindow(clock, 0, bonds.BondStore())
    never.update(q, True)
    never.update(clock.ticks_add(q, pairing.HOLD_MS), True)
    assert not never.is_open and never.opened == 0


def test_a_link_is_dropped_at_exactly_the_secure_timeout():
    rig = Rig(connect=False)
    rig.ble.connect(1, STRANGER)
    u = rig.sampler.uart
    u.check(SECURE_TIMEOUT_MS - 1)
    assert rig.ble.disconnect_requests == []
    u.check(SECURE_TIMEOUT_MS)
    assert rig.ble.disconnect_requests == [1] and u.insecure == 1


def _key(i):
    return bytes((0, i, 0, 0, 0xAA, 0xBB, 0xCC))


def test_the_store_keeps_at_most_4_peers_and_replaces_the_oldest():
    store = bonds.BondStore(bonds.RamFlash())
    store.accepting = True
    for i in range(1, bonds.MAX_PEERS + 1):
        store.begin_link()
        assert store.set(bonds.OUR_SEC, _key(i), b"o%d" % i) and store.set(bonds.PEER_SEC, _key(i), b"p%d" % i)
    assert len(store.identities()) == bonds.MAX_PEERS
    store.begin_link()
    store.set(bonds.OUR_SEC, _key(9), b"o9")
    store.set(bonds.PEER_SEC, _key(9), b"p9")
    ids = store.identities()
    assert len(ids) == bonds.MAX_PEERS and bonds.key_address(_key(1)) not in ids and bonds.key_address(_key(9)) in ids
    assert store.get(bonds.OUR_SEC, 0, _key(1)) is None and store.get(bonds.OUR_SEC, 0, _key(2)) == b"o2"
    assert store.flush() and bonds.decode(store._flash.data) is not None


def test_the_store_answers_the_stack_as_nimble_needs():
    store = bonds.BondStore(bonds.RamFlash())
    assert store.set(bonds.OUR_IRK, b"irk", b"I" * 16) and store.get(bonds.OUR_IRK, 0, b"irk") == b"I" * 16
    store.accepting = True
    store.begin_link()
    store.set(bonds.OUR_SEC, _key(1), b"ours")
    store.set(bonds.PEER_SEC, _key(1), b"theirs")
    assert store.link_state == bonds.LINK_NEW and store.new_bonds == 1
    # iterating by index (key None), as NimBLE does for its resolving list
    assert store.get(bonds.PEER_SEC, 0, None) == b"theirs" and store.get(bonds.PEER_SEC, 1, None) is None
    assert store.get(bonds.PEER_SEC, -1, None) is None
    store.end_link()
    assert store.dirty and store.flush() and not store.dirty
    store.accepting = False
    # outside the window: a delete hides the entry for this link only, and
    # says False once there is nothing left to delete (ends NimBLE's loop)
    store.begin_link()
    assert store.set(bonds.OUR_SEC, _key(1), None) is True
    assert store.set(bonds.OUR_SEC, _key(1), None) is False
    assert store.get(bonds.OUR_SEC, 0, _key(1)) is None
    # ... and a write is "done" but only held in RAM
    assert store.set(bonds.OUR_SEC, _key(1), b"evil") is True and store.link_state == bonds.LINK_REFUSED
    assert store.get(bonds.OUR_SEC, 0, _key(1)) == b"evil"  # the stack sees it during this link
    assert store.refused == 1 and not store.dirty
    store.end_link()
    assert store.get(bonds.OUR_SEC, 0, _key(1)) == b"ours"  # the real bond is back
    assert store.set(bonds.PEER_SEC, _key(7), None) is False  # never stored
    # a restore marks the link, a PEER_SEC lookup does not
    store.begin_link()
    store.get(bonds.PEER_SEC, 0, _key(1))
    assert store.link_state == bonds.LINK_NONE
    store.get(bonds.OUR_SEC, 0, _key(1))
    assert store.link_state == bonds.LINK_RESTORED and store.link_key == _key(1)


def test_a_pairing_keeps_its_first_decision_when_the_window_changes_mid_way():
    store = bonds.BondStore(bonds.RamFlash())
    store.accepting = True
    store.begin_link()
    store.set(bonds.OUR_SEC, _key(1), b"ours")
    store.accepting = False  # the window's time ran out between the two writes
    store.set(bonds.PEER_SEC, _key(1), b"theirs")
    assert store.link_state == bonds.LINK_NEW and store.identities() == [bonds.key_address(_key(1))]
    store.begin_link()
    store.set(bonds.OUR_SEC, _key(2), b"ours")  # closed: refused
    store.accepting = True
    store.set(bonds.PEER_SEC, _key(2), b"theirs")  # still refused: one decision per link
    assert store.link_state == bonds.LINK_REFUSED
    store.end_link()
    assert bonds.key_address(_key(2)) not in store.identities()


def test_the_bond_file_round_trips_and_rejects_damage():
    entries = [(bonds.OUR_IRK, b"irk", b"I" * 16), (bonds.OUR_SEC, _key(1), bytes(80)), (bonds.PEER_SEC, _key(1), bytes(range(80)))]
    blob = bonds.encode(entries)
    assert bonds.decode(blob) == entries
    assert bonds.decode(bonds.encode([])) == []
    for bad in (blob[:-1], blob + b"\0", b"HB2" + blob[3:], blob[:5] + bytes((blob[5] ^ 0x40,)) + blob[6:], b"", None):
        assert bonds.decode(bad) is None
    # a count that claims more entries than there are, with a valid CRC
    import struct
    from binascii import crc32

    body = bytearray(blob[:-4])
    body[3] += 1
    assert bonds.decode(bytes(body) + struct.pack("<I", crc32(body) & 0xFFFFFFFF)) is None
    assert bonds.key_address(_key(1)) == "CC:BB:AA:00:00:01"


def test_a_write_still_in_flight_on_a_dropped_link_is_ignored():
    weak = FakeCentral("AA:BB:CC:DD:EE:07", max_key_size=15)
    rig = Rig(central=weak, connect=False)
    rig.ble.connect(1, central=weak)
    assert not rig.ble.pair(1)  # encrypted, but the hat is dropping it
    assert rig.ble.link(1) is not None and rig.ble.link(1).encrypted
    assert rig.ble.write_rx(b"rate 1", 1) == 0  # the stack took it before the link went
    rig.run(10)
    s = rig.sampler
    assert s.rate_hz == 20 and s.commands == 0 and rig.ble.connections == []


def test_writes_still_queued_when_their_central_leaves_are_dropped():
    rig = Rig()
    rig.run(10)
    rig.ble.write_rx(b"rate 50")  # acknowledged by the stack, not yet read by the loop
    rig.ble.disconnect(1)
    assert rig.connect_host(2)
    rig.frames = []
    rig.run(rig.sampler.samples + 5)
    assert rig.sampler.rate_hz == 20 and rig.replies() == []  # nothing acted, no stray reply


def test_an_encryption_update_the_store_had_no_part_in_is_not_trusted():
    rig = Rig(connect=False)
    rig.ble.connect(1, STRANGER)
    rig.ble.report_encryption(1, 1, 0, 1, 16)  # "bonded", but no key was looked up or stored
    assert rig.sampler.uart.level == 0 and rig.sampler.uart.insecure == 1
    rig.run(5)
    assert rig.ble.notify_count == 0 and rig.ble.connections == []


def test_forged_keys_then_pairing_without_bonding_gets_nothing():
    rig = Rig(config={"pair_window_s": 2})
    rig.run(until_s=3.0)
    rig.ble.disconnect(1)
    forger = FakeCentral(HOST, seed=77, bond=False)
    forger.keys[rig.ble.mac] = (bytes(16), 1, 2)  # made-up LTK, EDIV, Rand
    rig.ble.connect(2, central=forger)
    assert not rig.ble.encrypt(2)  # the hat's LTK for HOST was looked up, but it does not match
    assert forger.last_failure == "PIN or key missing"
    assert not rig.ble.pair(2)  # then Just Works without bonding, outside the window
    assert rig.sampler.uart.insecure == 1
    rig.run(rig.sampler.samples + 5)
    assert rig.ble.connections == [] and rig.sampler.bonds.identities() == [HOST]
    assert rig.connect_host(3)


def test_only_resolvable_private_addresses_wait_for_their_identity():
    for addr, addr_type in (("C4:00:00:00:00:0B", 1), ("40:11:22:33:44:55", 0), ("7F:11:22:33:44:55", 0)):
        # a random static address (top bits 11) and public addresses whose
        # top bits happen to be 01: all are identities, checked at connect
        rig = Rig(connect=False, config={"allowlist": ["AA:BB:CC:DD:EE:01"]})
        rig.ble.connect(1, addr, addr_type)
        assert rig.ble.disconnect_requests == [1] and rig.sampler.uart.rejected == 1, addr


class _FullFlash:
    """A flash whose writes fail (full), then work again."""

    def __init__(self):
        self.data = None
        self.fail = True
        self.tries = 0

    def read(self):
        return self.data

    def write(self, data):
        self.tries += 1
        if self.fail:
            raise OSError(28)  # ENOSPC
        self.data = bytes(data)


def test_a_failing_bond_write_is_retried_every_5_s_and_streaming_goes_on():
    flash = _FullFlash()
    rig = Rig(bond_flash=flash)
    rig.run(until_s=4.0)
    s = rig.sampler
    assert flash.tries == 1 and s.bonds.dirty and s.bonds.flash_errors == 1
    assert s.uart.bonded and len(rig.orientation()) == 81 and s.loop_errors == 0
    rig.run(until_s=5.2)
    assert flash.tries == 2
    flash.fail = False
    rig.run(until_s=10.2)
    assert flash.tries == 3 and not s.bonds.dirty
    assert [t for t, k, v in bonds.decode(flash.data)] == [OUR_IRK, bonds.OUR_SEC, bonds.PEER_SEC]
