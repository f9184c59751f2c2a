# The NUS peripheral on the fake radio: advertising payloads, connection
# tracking, re-advertising, notify only on a secured link, GATT flags.
# (Bonding, the pairing window and the allowlist: test_fw_security.py.)
# Runs under pytest and in the MicroPython VM (tools/mptest.py).

import ble_uart
from fake_ble import FIXED_IRK, FakeBLE, FakeCentral
from fwtest import raises
from hatrig import ORIENTATION, Rig

NUS_LE = bytes(
    (0x9E, 0xCA, 0xDC, 0x24, 0x0E, 0xE5, 0xA9, 0xE0, 0x93, 0xF3, 0xA3, 0xB5, 0x01, 0x00, 0x40, 0x6E)
)


def _fields(payload):
    """AD structures of an advertising payload -> {type: value}."""
    out = {}
    i = 0
    while i < len(payload):
        n = payload[i]
        assert n > 0 and i + 1 + n <= len(payload), "malformed AD structure"
        out[payload[i + 1]] = payload[i + 2 : i + 1 + n]
        i += 1 + n
    return out


def test_advertising_payload_fits_31_bytes_with_uuid_and_name():
    ble = FakeBLE(mac=b"\x24\x0a\xc4\x00\x1a\x2b")
    uart = ble_uart.BLEUART(ble, "")  # "" = HAT-XXXX from the MAC
    interval, adv, resp, connectable = ble.last_advert()
    assert len(adv) <= 31 and len(resp) <= 31
    assert connectable and interval == 100000
    f = _fields(adv)
    assert f[0x01] == b"\x06"
    assert f[0x07] == NUS_LE  # 128-bit NUS UUID, little-endian
    assert f[0x09] == b"HAT-1A2B"
    assert _fields(resp)[0x09] == b"HAT-1A2B"
    assert uart.name == "HAT-1A2B" and ble.advertising


def test_a_long_name_goes_whole_into_the_scan_response():
    ble = FakeBLE()
    ble_uart.BLEUART(ble, "Kitchen-Hat-0001")
    _, adv, resp, _ = ble.last_advert()
    assert len(adv) <= 31 and len(resp) <= 31
    f = _fields(adv)
    assert f[0x07] == NUS_LE
    assert 0x09 not in f and f[0x08] == b"Kitchen-"  # shortened name fills the rest
    assert _fields(resp)[0x09] == b"Kitchen-Hat-0001"


def test_uuid_bytes_helper():
    assert ble_uart.uuid128_le(ble_uart.NUS_UUID) == NUS_LE


def test_config_name_is_used_when_set():
    rig = Rig(config={"name": "Cap_2"})
    assert rig.sampler.name == "Cap_2"
    assert _fields(rig.ble.adverts[0][1])[0x09] == b"Cap_2"


def test_disconnect_reconnect_readvertises_and_resumes():
    host = FakeCentral("11:22:33:44:55:66")
    rig = Rig(connect=False, central=host)
    rig.at(2.0, lambda: rig.connect_host(5))  # pairs (the window is open)
    rig.at(4.0, lambda: rig.ble.disconnect(5))
    rig.at(6.0, lambda: rig.connect_host(6))  # re-encrypts with its keys
    rig.run(until_s=8.0)
    o = [f for f in rig.frames if f[0] == ORIENTATION]
    ts = [f[1] for f in o]
    assert ts and min(ts) >= 2000
    assert not any(4000 < t < 6000 for t in ts)  # nothing while disconnected
    assert max(ts) == 8000
    # after the reconnect frames come every 50 ms again, fresh and good
    after = [f for f in o if f[1] >= 6000]
    assert len(after) == 41 and not any(f[8] & 1 for f in after)
    # sequence numbers kept counting while nobody listened (the host sees the gap)
    first_after = after[0]
    last_before = [f for f in o if f[1] <= 4000][-1]
    assert (first_after[2] - last_before[2]) & 0xFFFF > 40
    u = rig.sampler.uart
    assert u.connects == 2 and u.disconnects == 1
    assert len(rig.ble.adverts) == 2 and rig.ble.adverts[1] == rig.ble.adverts[0]
    assert u.drops == 0 and rig.sampler.loop_errors == 0
    # notifications went to the handle of the current connection only
    assert u.conn == 6


def test_a_second_central_finds_no_hat_while_one_is_served():
    rig = Rig()
    assert not rig.ble.advertising  # the stack stopped advertising at the connect
    assert rig.ble.connect(2, "AA:BB:CC:DD:EE:09") is None and rig.ble.connect_misses == 1
    rig.run(5)
    assert not rig.ble.advertising and rig.sampler.uart.advertising is False
    assert rig.ble.connections == [1] and rig.sampler.uart.bonded


def test_a_second_central_is_turned_away_if_the_stack_lets_one_in():
    # Advertising restarted behind the firmware's back (the REPL, say): a
    # second central can then connect; the hat keeps the first and does not
    # advertise again when the second one is gone.
    rig = Rig()
    rig.ble.gap_advertise(100000, adv_data=rig.sampler.uart.adv_data)
    assert rig.ble.connect(2, "AA:BB:CC:DD:EE:09") is not None
    rig.run(10)
    assert rig.sampler.uart.conn == 1 and rig.ble.disconnect_requests == [2]
    assert rig.ble.connections == [1] and rig.sampler.uart.bonded  # the first one keeps its link
    assert not rig.ble.advertising  # not restarted while the first is served


def test_advertising_that_fails_to_start_is_retried():
    # gap_advertise stops the old advertisement before it can fail (EBUSY,
    # ENOMEM: modbluetooth_nimble.c mp_bluetooth_gap_advertise_start), so a
    # hat that gave up would stay invisible until a reboot.
    rig = Rig()
    u = rig.sampler.uart
    rig.ble.fail_advertise = [16, 12]  # EBUSY, then ENOMEM
    rig.ble.disconnect(1)
    assert not rig.ble.advertising and u.adv_failures == 1
    n = rig.sampler.samples  # run(n) runs until n samples in all
    rig.run(n + ble_uart.ADV_RETRY_CHECKS - 1)
    assert not rig.ble.advertising and u.adv_failures == 1
    rig.run(n + ble_uart.ADV_RETRY_CHECKS)
    assert u.adv_failures == 2 and not rig.ble.advertising  # the second attempt failed too
    rig.run(n + 2 * ble_uart.ADV_RETRY_CHECKS)
    assert rig.ble.advertising and u.advertising and u.adv_failures == 2
    assert rig.connect_host(2) and u.bonded


def test_advertising_data_over_31_bytes_is_refused_and_ours_fits():
    ble = FakeBLE()
    ble.active(True)
    ok = bytes(31)
    ble.gap_advertise(100000, adv_data=ok, resp_data=ok)
    assert ble.advertising
    for adv, resp in ((bytes(32), ok), (ok, bytes(32))):
        try:
            ble.gap_advertise(100000, adv_data=adv, resp_data=resp)
            raised = None
        except OSError as e:
            raised = e.args[0]
        assert raised == 22 and not ble.advertising  # EINVAL; the old advertisement was stopped
    for name in ("H", "HAT-1A2B", "a-very-long-hat-name", "x" * 40):
        adv, resp = ble_uart.advertising_payloads(name)
        ble.gap_advertise(100000, adv_data=adv, resp_data=resp)
        assert ble.advertising and len(adv) <= 31 and len(resp) <= 31, name


def test_rxbuf_is_an_unknown_config_param_on_the_esp32_and_unused():
    ble = FakeBLE()
    ble.active(True)
    assert raises(ValueError, lambda: ble.config(rxbuf=256))
    assert raises(ValueError, lambda: ble.config("rxbuf"))
    rig = Rig()  # the firmware never asks for it: it boots and streams
    rig.run(5)
    assert len(rig.orientation()) == 5


def test_nothing_is_notified_while_not_connected():
    rig = Rig(connect=False)
    rig.run(50)
    assert rig.ble.notify_count == 0 and rig.sampler.uart.drops == 0


def test_the_peer_address_is_copied_out_of_the_irq():
    rig = Rig(connect=False)
    rig.ble.connect(3, "C0:FF:EE:00:00:01")
    assert rig.sampler.uart.peer == "C0:FF:EE:00:00:01"
    assert bytes(rig.ble._addr_buf) == b"\0" * 6  # the fake reused the buffer


def test_mtu_exchange_is_recorded_and_frames_stay_20_bytes():
    rig = Rig()
    rig.ble.exchange_mtu(185, 1)
    rig.run(5)
    assert rig.sampler.uart.mtu == 185
    rig.ble.record = True
    rig.run(10)
    assert rig.ble.notifications and all(len(n[2]) == 20 for n in rig.ble.notifications)


def test_rx_and_tx_need_an_encrypted_link_and_bonding_is_just_works():
    ble = FakeBLE()
    ble_uart.BLEUART(ble, "")
    rx = ble.flags_of(ble_uart.NUS_RX_UUID)
    tx = ble.flags_of(ble_uart.NUS_TX_UUID)
    assert rx == 0x0008 | 0x0004 | 0x1000  # write, write without response, encrypted
    assert tx == 0x0002 | 0x0200 | 0x0010  # read (encrypted), notify
    assert ble.sm == {"bond": True, "le_secure": True, "mitm": False, "io": 3}


def test_the_irq_handler_is_set_before_the_stack_starts():
    # ble.active(True) asks for the hat's IRK at once: a handler set after it
    # misses that, and the stack falls back to its fixed IRK
    ble = FakeBLE()
    ble_uart.BLEUART(ble, "")
    assert ble.irk is not None and ble.irk != FIXED_IRK


def test_an_exception_in_the_handler_does_not_reach_the_stack():
    ble = FakeBLE()
    uart = ble_uart.BLEUART(ble, "")
    store = uart.bonds
    ble.connect(1, central=FakeCentral())
    uart.bonds = None  # a broken store: every secret IRQ raises inside the handler
    ble.pair(1)
    assert ble.irq_exceptions == [] and uart.irq_errors >= 3  # a GET, two SETs, the update
    assert uart.level == 0  # nothing trusted
    uart.bonds = store
    ble.disconnect(1)
    assert ble.advertising and uart.conn is None  # the handler still runs
