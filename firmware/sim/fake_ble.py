# A fake bluetooth.BLE with NimBLE's security behaviour: the methods
# firmware/ble_uart.py uses, plus the central's side for tests and the
# virtual hat: connect(), pair(), encrypt(), write_rx(), read_tx(),
# disconnect().  Runs under MicroPython and CPython.
#
# What it copies from the real stack (MicroPython 1.2x extmod/modbluetooth.c
# and extmod/nimble/modbluetooth_nimble.c over apache/mynewt-nimble's host,
# nimble/host/src/ble_sm.c, ble_store.c, ble_store_util.c, ble_att_svr.c):
#
# - IRQ data: tuples whose byte fields (addresses, secret keys and values)
#   are memoryviews into buffers reused after the handler returns; this fake
#   zeroes them afterwards, so a handler that keeps a view sees garbage.
#   A handler that raises is dropped for good, as invoke_irq_handler_run_
#   protected does (the exception is kept in irq_exceptions).
# - ble.active(True) asks for the hat's own IRK: _IRQ_GET_SECRET (10, 0,
#   b"irk"), and if there is none a random one is offered with
#   _IRQ_SET_SECRET (10, b"irk", irk) (load_irk); then the peers' IRKs are
#   read for the resolving list, _IRQ_GET_SECRET (2, i, None) for i = 0, 1,
#   ... until None (ble_hs_misc_restore_irks).  With no IRQ handler yet the
#   GET answers None and the SET False: the stack's fixed IRK is used.
# - A central using resolvable private addresses (phones, Macs: a new RPA
#   every connection here, every ~15 min on a real phone) is reported by its
#   identity address only if the resolving list has its IRK; otherwise the
#   connect IRQ carries the random address.  modbluetooth_nimble.c reports
#   desc.peer_id_addr at BLE_GAP_EVENT_CONNECT (central_gap_event_cb), which
#   is the identity only when the controller resolved the RPA (NimBLE puts
#   every bonded peer's IRK in the controller's resolving list:
#   ble_hs_misc_restore_irks at sync, ble_store_write_peer_sec ->
#   ble_hs_pvcy_add_entry when a bond is written).  The connect IRQ is the
#   only one that carries an address: after a bonding pairing NimBLE moves
#   the link to the identity address (ble_sm_persist_keys sets
#   bhc_peer_addr and sends BLE_GAP_EVENT_IDENTITY_RESOLVED, which
#   MicroPython does not pass on), so the firmware learns the identity only
#   from the keys it is asked to store; the _IRQ_CENTRAL_DISCONNECT then
#   carries the identity (event->disconnect.conn.peer_id_addr).  A pairing
#   without bonding distributes no identity: the link keeps the RPA.
# - A central can connect only while the hat advertises connectable, and
#   advertising stops when one connects (NimBLE ends the advertising
#   procedure with the connection; MicroPython does not restart it): a
#   second central's connect() finds nothing and returns None.
# - Characteristic permissions (ble_att_svr_check_perms): a write to a
#   characteristic with _FLAG_WRITE_ENCRYPTED on a link that is not
#   encrypted is refused: the central gets ATT error 0x0F (insufficient
#   encryption) if the store has the peer's keys (_IRQ_GET_SECRET (2, 0,
#   key)) and 0x05 (insufficient authentication) if not, and the peripheral
#   gets no _IRQ_GATTS_WRITE.  Reads with _FLAG_READ_ENCRYPTED likewise.
#   Notifications are not checked by the stack: gatts_notify sends on any
#   link, so a frame sent on an unencrypted link is counted (plain_notifies).
# - Pairing runs only when the central asks (pair()).  Just Works only
#   (io=3, NoInputNoOutput): authenticated is 0.  In this order:
#   ble_sm_chk_repeat_pairing reads the peer's keys (2, 0, key); if found,
#   MicroPython's REPEAT_PAIRING handler deletes the old bond --
#   _IRQ_SET_SECRET (1, key, None) repeated until it answers False, then
#   the same for type 2 (ble_store_util_delete_all) -- and retries the read.
#   After the key exchange, with bonding on both sides, ble_sm_persist_keys
#   writes (1, key, ours) then (2, key, theirs); a write answered False is
#   "store full" (ble_store_util_status_rr -> ble_gap_unpair_oldest_peer,
#   which finds no peer through MicroPython's store and gives up: the keys
#   are then simply not stored).  Then _IRQ_ENCRYPTION_UPDATE (conn, 1, 0,
#   bonded, 16).  A pairing the stack cannot do (MITM asked with Just Works)
#   fails with _IRQ_ENCRYPTION_UPDATE (conn, 0, 0, 0, 0).
# - A bonded central reconnecting re-encrypts with its stored LTK (encrypt()):
#   the stack looks up our keys for the peer, _IRQ_GET_SECRET (1, 0, key)
#   (ble_sm_retrieve_ltk).  Found, with the same EDIV/Rand and LTK ->
#   _IRQ_ENCRYPTION_UPDATE (conn, 1, auth, 1, key_size).  Not found (the hat
#   lost its keys), or a value of the wrong length -> a negative LTK reply
#   and no IRQ at all (ble_sm_ltk_restore_exec); the central sees "PIN or
#   key missing".  Found but a different LTK -> the link-layer encryption
#   fails and the link drops.
# - gap_disconnect only starts the termination (ble_gap_terminate): the
#   _IRQ_CENTRAL_DISCONNECT comes once the central has acknowledged it,
#   a connection interval or more later (Core spec vol 6 part B 5.1.3).
#   With a clock this fake delivers it DISCONNECT_DELAY_MS later (inside
#   the firmware's sleep, like any IRQ); without one at settle() or the
#   central's next action.  A write the central had in flight still
#   arrives in between, and a second gap_disconnect raises
#   OSError(EALREADY) as MicroPython does for BLE_HS_EALREADY.
#   extmod/modbluetooth.c bluetooth_ble_gap_disconnect: 0 -> True,
#   ENOTCONN -> False, any other error raises OSError (ble_gap_terminate
#   can fail with BLE_HS_EBUSY / ENOMEM while the controller is busy):
#   fail_disconnect = [errno, ...] makes the next calls raise those, and
#   the link stays up.
# - Notifications take the host's buffers until the controller sends them
#   at the link's connection events.  gatts_notify -> ble_gatts_notify_custom
#   copies the value into an mbuf from NimBLE's msys pool; when none is
#   free it fails with BLE_HS_ENOMEM -> OSError(ENOMEM) (modbluetooth_nimble.c
#   ble_hs_err_to_errno), and the buffers come back only as packets go out
#   (a few per connection event, as many as the two controllers agree on).
#   The central chooses the interval (30-50 ms from Linux by default), so
#   100 Hz frames outrun a slow link.  With a clock, set_link_rate(
#   interval_ms, per_event, buffers) models that: at most `buffers`
#   notifications wait, `per_event` leave at every connection event, and a
#   notification that finds them all taken raises ENOMEM (counted in
#   notify_enomem).  Without it every notification drains at once.
# - An _IRQ_ENCRYPTION_UPDATE reports the link's security state as it is
#   (modbluetooth_nimble.c reads it back with ble_gap_conn_find), so a
#   failed pairing on a link that was already encrypted reports it still
#   encrypted.
#
# The bond value layout is this fake's own stand-in for NimBLE's struct
# ble_store_value_sec (SEC_VALUE_LEN bytes; the firmware keeps it opaque).

ENOMEM = 12
ENODEV = 19
EINVAL = 22
ENOTCONN = 107
EALREADY = 114
EBUSY = 16

DISCONNECT_DELAY_MS = 50  # gap_disconnect -> _IRQ_CENTRAL_DISCONNECT
ADV_DATA_MAX = 31  # BLE_HCI_MAX_ADV_DATA_LEN, legacy advertising and scan response

_IRQ_CENTRAL_CONNECT = 1
_IRQ_CENTRAL_DISCONNECT = 2
_IRQ_GATTS_WRITE = 3
_IRQ_MTU_EXCHANGED = 21
_IRQ_ENCRYPTION_UPDATE = 28
_IRQ_GET_SECRET = 29
_IRQ_SET_SECRET = 30

_FLAG_READ = 0x0002
_FLAG_WRITE_NO_RESPONSE = 0x0004
_FLAG_WRITE = 0x0008
_FLAG_READ_ENCRYPTED = 0x0200
_FLAG_READ_AUTHENTICATED = 0x0400
_FLAG_WRITE_ENCRYPTED = 0x1000
_FLAG_WRITE_AUTHENTICATED = 0x2000

OUR_SEC = 1
PEER_SEC = 2
OUR_IRK = 10

ATT_OK = 0
ATT_READ_NOT_PERMITTED = 0x02
ATT_WRITE_NOT_PERMITTED = 0x03
ATT_INSUFFICIENT_AUTHEN = 0x05
ATT_INSUFFICIENT_ENC = 0x0F

IO_NO_INPUT_OUTPUT = 3
SEC_VALUE_LEN = 80
_LOOP_CAP = 64  # more turns than this: the real stack would spin forever

NUS_RX_UUID = "6E400002-B5A3-F393-E0A9-E50E24DCCA9E"
NUS_TX_UUID = "6E400003-B5A3-F393-E0A9-E50E24DCCA9E"

DEFAULT_MAC = b"\x24\x0a\xc4\x12\x1a\x2b"
# NimBLE's fixed default IRK (ble_hs_pvcy.c), used when the app stores none
FIXED_IRK = b"\xef\x8d\xe2\x16\x4f\xec\x43\x0d\xbf\x5b\xdd\x34\xc0\x53\x1e\xb8"


def _uuid_str(u):
    return str(u).upper().replace("UUID(", "").replace(")", "").replace("'", "")


def _addr_bytes(addr):
    if isinstance(addr, str):
        return bytes(int(p, 16) for p in addr.split(":"))
    return bytes(addr)


def addr_key(addr_type, addr):
    """NimBLE's ble_addr_t bytes: type, then the address LSB first."""
    b = _addr_bytes(addr)
    return bytes((addr_type,)) + bytes(b[5 - i] for i in range(6))


class _Rand:
    """xorshift32 bytes (the fakes' PRNG, same on both interpreters)."""

    def __init__(self, seed):
        self.s = (seed & 0xFFFFFFFF) or 0x9E3779B9

    def byte(self):
        x = self.s
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self.s = x
        return x & 0xFF

    def bytes(self, n):
        return bytes(self.byte() for _ in range(n))


def sec_value(key, key_size, ediv, rand, ltk, irk, authenticated, sc):
    """This fake's ble_store_value_sec bytes."""
    v = bytearray(SEC_VALUE_LEN)
    v[0:7] = key
    v[7] = key_size
    v[8] = ediv & 0xFF
    v[9] = ediv >> 8
    for i in range(8):
        v[16 + i] = (rand >> (8 * i)) & 0xFF
    v[24:40] = ltk
    v[40] = 1  # ltk_present
    if irk is not None:
        v[41:57] = irk
        v[57] = 1  # irk_present
    v[75] = 1 if authenticated else 0
    v[76] = 1 if sc else 0
    return bytes(v)


def sec_fields(v):
    """(key, key_size, ediv, rand, ltk or None, irk or None, authenticated) of a value."""
    v = bytes(v)
    rand = 0
    for i in range(8):
        rand |= v[16 + i] << (8 * i)
    return (
        v[0:7],
        v[7],
        v[8] | (v[9] << 8),
        rand,
        v[24:40] if v[40] else None,
        v[41:57] if v[57] else None,
        bool(v[75]),
    )


class FakeCentral:
    """A central (the host, a phone, an attacker) that keeps its own keys.

    identity: its identity address text; random: a random (static)
    identity instead of a public one; private: it connects from resolvable
    private addresses (phones, Macs), resolved by the hat only once bonded;
    bond: it asks for bonding when it pairs.  max_key_size: the largest
    encryption key it offers (7..16 bytes; the link gets the smaller of
    the two sides' maxima, 16 on NimBLE).  keys: hat MAC -> the keys it
    stored for that hat.  The same object survives the hat's power cycles.
    """

    def __init__(self, identity="AA:BB:CC:DD:EE:01", random=False, private=False, bond=True, seed=7, max_key_size=16):
        self.identity = identity
        self.id_type = 1 if random else 0
        self.private = private
        self.bond = bond
        self.max_key_size = max_key_size
        self._rand = _Rand(seed)
        self.irk = self._rand.bytes(16)
        self.keys = {}
        self.last_att_error = 0
        self.last_failure = None  # why the last pair()/encrypt() failed

    @property
    def id_key(self):
        return addr_key(self.id_type, self.identity)

    def address(self):
        """(addr_type, 6 bytes MSB first) it connects from."""
        if not self.private:
            return self.id_type, _addr_bytes(self.identity)
        b = bytearray(self._rand.bytes(6))
        b[0] = (b[0] & 0x3F) | 0x40  # resolvable private address
        return 1, bytes(b)

    def forget(self, mac=None):
        """Drop its keys for one hat (or all): `bluetoothctl remove`."""
        if mac is None:
            self.keys = {}
        elif bytes(mac) in self.keys:
            del self.keys[bytes(mac)]


class _Link:
    def __init__(self, central, addr_type, addr):
        self.central = central
        self.addr_type = addr_type
        self.addr = addr  # as reported in the connect IRQ (peer_id_addr)
        self.ota_addr = addr  # the address it connected from, over the air
        self.id_key = addr_key(addr_type, addr)
        self.encrypted = False
        self.authenticated = False
        self.bonded = False
        self.key_size = 0


class FakeBLE:
    """Stand-in for bluetooth.BLE() on the hat.

    mac: the 6-byte address config('mac') reports.
    on_notify(conn_handle, value_handle, data): called for every notification
    that went out (the virtual hat writes frames to stdout through it).
    record: keep the first record_limit notifications in .notifications
    (long runs should check frames in on_notify instead: the unix port's
    heap is small).  seed: the stack's random numbers (keys, IRK).
    clock: the clock interface with call_at(ms, fn) and elapsed_us() (the
    fake clock, the virtual hat's timer clock) for delayed disconnects.
    """

    def __init__(self, mac=DEFAULT_MAC, on_notify=None, record=True, record_limit=500, seed=1, clock=None):
        self.mac = bytes(mac)
        self._clock = clock
        self._closing = []  # conn handles whose termination is under way
        self.on_notify = on_notify
        self.record = record
        self.record_limit = record_limit
        self._rand = _Rand(seed ^ 0x51ED)
        self._active = False
        self._irq = None
        self.irq_exceptions = []  # what the handler raised (it was dropped then)
        self._name = "MPY"
        self.mtu = 23  # ATT MTU; a notification carries mtu - 3 bytes
        self.sm = {"bond": False, "le_secure": False, "mitm": False, "io": IO_NO_INPUT_OUTPUT}
        self.irk = None  # the IRK the stack uses, after active(True)
        self.resolving = {}  # peer identity key -> IRK (the resolving list)
        self._values = {}  # value handle -> bytearray
        self._buf_len = {}  # value handle -> max length
        self._uuids = {}  # value handle -> UUID text
        self._flags = {}  # value handle -> characteristic flags
        self._next_handle = 1
        self.adverts = []  # (interval_us, adv_data, resp_data, connectable)
        self.advertising = False
        self._connectable = True
        self.connect_misses = 0  # connect() calls while the hat did not advertise
        self.fail_advertise = []  # errnos the next gap_advertise calls raise
        self.connections = []  # conn handles
        self._links = {}  # conn handle -> _Link
        self._notes = [None] * record_limit  # preallocated (heap fragmentation)
        self._notes_n = 0
        self.notify_count = 0
        self.plain_notifies = 0  # notifications sent on a link that was not encrypted
        self.fail_notify = 0  # the next N notifications raise ENOMEM
        self.notify_enomem = 0  # notifications refused for want of buffers (set_link_rate)
        self._itvl_us = None
        self._per_event = 4
        self._tx_buffers = 12
        self._queued = 0
        self._event = -1
        self.disconnect_requests = []  # conn handles the firmware dropped
        self.disconnects_reported = []  # (conn, addr_type, addr) of every _IRQ_CENTRAL_DISCONNECT
        self.fail_disconnect = []  # errnos the next gap_disconnect calls raise
        self.store_write_failures = 0  # persist writes the handler answered False
        self.pairings = []  # (conn, ok, bonded, sc) of every pair()
        self._pending = []
        self._in_irq = False
        self._addr_buf = bytearray(6)
        self._key_buf = bytearray(7)
        self._val_buf = bytearray(SEC_VALUE_LEN)

    # -- bluetooth.BLE API ---------------------------------------------------
    def active(self, *args):
        if args:
            on = bool(args[0])
            if on and not self._active:
                self._active = True
                self._sync()
            elif not on:
                self._active = False
                self.advertising = False
                self.connections = []
                self._links = {}
        return self._active

    def config(self, *args, **kw):
        if args:
            key = args[0]
            if key == "mac":
                if not self._active:
                    # modbluetooth_nimble.c: ERRNO_BLUETOOTH_NOT_ACTIVE
                    raise OSError(ENODEV)
                return (0, self.mac)
            if key == "gap_name":
                return self._name.encode()
            if key == "mtu":
                return self.mtu
            if key in self.sm:
                return self.sm[key]
            raise ValueError("unknown config param")
        for key in kw:
            v = kw[key]
            if key == "gap_name":
                self._name = v.decode() if isinstance(v, (bytes, bytearray)) else str(v)
            elif key == "mtu":
                self.mtu = int(v)
            elif key in ("bond", "le_secure", "mitm"):
                self.sm[key] = bool(v)
            elif key == "io":
                self.sm[key] = int(v)
            elif key != "addr_mode":
                # rxbuf too: the ESP32 port builds with
                # MICROPY_PY_BLUETOOTH_USE_SYNC_EVENTS (ports/esp32/
                # mpconfigport.h), and extmod/modbluetooth.c knows rxbuf
                # only without it, so config(rxbuf=...) is "unknown config
                # param" there (elsewhere < 16 or > 65535 is a ValueError)
                raise ValueError("unknown config param")
        return None

    def irq(self, handler):
        self._irq = handler

    def gatts_register_services(self, services):
        if not self._active:
            raise OSError(5)
        out = []
        for svc in services:
            handles = []
            for ch in svc[1]:
                h = self._next_handle + 1  # declaration handle, then value
                self._next_handle += 2
                self._values[h] = bytearray()
                self._buf_len[h] = 20
                self._uuids[h] = _uuid_str(ch[0])
                self._flags[h] = ch[1]
                handles.append(h)
            out.append(tuple(handles))
        return tuple(out)

    def gatts_set_buffer(self, value_handle, length, append=False):
        self._buf_len[value_handle] = length

    def gatts_write(self, value_handle, data, send_update=False):
        self._values[value_handle] = bytearray(data)

    def gatts_read(self, value_handle):
        return bytes(self._values[value_handle])

    def set_link_rate(self, interval_ms, per_event=4, buffers=12):
        """A slow link: notifications drain per_event per connection event
        every interval_ms; at most `buffers` wait (needs the clock).  None:
        no limit."""
        if interval_ms is not None and self._clock is None:
            raise ValueError("set_link_rate needs FakeBLE(clock=...)")
        self._itvl_us = None if interval_ms is None else int(interval_ms * 1000)
        self._per_event = per_event
        self._tx_buffers = buffers
        self._queued = 0
        self._event = -1

    def _tx_room(self):
        """Frees the buffers the connection events since the last call
        sent; True if one is free now."""
        if self._itvl_us is None:
            return True
        ev = int(self._clock.elapsed_us()) // self._itvl_us
        if self._event < 0:
            self._event = ev
        sent = (ev - self._event) * self._per_event
        self._event = ev
        self._queued = self._queued - sent if self._queued > sent else 0
        if self._queued >= self._tx_buffers:
            return False
        self._queued += 1
        return True

    def gatts_notify(self, conn_handle, value_handle, data=None):
        if conn_handle not in self.connections:
            raise OSError(ENOTCONN)
        if self.fail_notify > 0:
            self.fail_notify -= 1
            raise OSError(ENOMEM)
        if not self._tx_room():
            self.notify_enomem += 1
            raise OSError(ENOMEM)  # no msys mbuf free: the frame is not queued
        if data is None:
            data = self._values[value_handle]
        self.notify_count += 1
        if not self._links[conn_handle].encrypted:
            self.plain_notifies += 1
        limit = self.mtu - 3
        if len(data) > limit:
            data = data[:limit]  # the stack truncates silently
        if self.record and self._notes_n < self.record_limit:
            self._notes[self._notes_n] = (conn_handle, value_handle, bytes(data))
            self._notes_n += 1
        if self.on_notify is not None:
            self.on_notify(conn_handle, value_handle, data)

    def gap_advertise(self, interval_us, adv_data=None, resp_data=None, connectable=True):
        # mp_bluetooth_gap_advertise_start stops the running advertisement
        # first, then ble_gap_adv_set_data / ble_gap_adv_rsp_set_data refuse
        # more than BLE_HCI_MAX_ADV_DATA_LEN (31) bytes with BLE_HS_EINVAL
        # -> OSError(EINVAL): a failed call leaves the hat not advertising.
        # Not active: ERRNO_BLUETOOTH_NOT_ACTIVE (ENODEV).
        if interval_us is None:
            self.advertising = False
            return
        if not self._active:
            raise OSError(ENODEV)
        self.advertising = False
        if self.fail_advertise:
            raise OSError(self.fail_advertise.pop(0))
        adv = bytes(adv_data or b"")
        resp = bytes(resp_data or b"")
        if len(adv) > ADV_DATA_MAX or len(resp) > ADV_DATA_MAX:
            raise OSError(EINVAL)
        self.advertising = True
        self._connectable = bool(connectable)
        self.adverts.append((interval_us, adv, resp, connectable))

    def gap_disconnect(self, conn_handle):
        if conn_handle not in self.connections:
            return False
        if conn_handle in self._closing:
            raise OSError(EALREADY)
        if self.fail_disconnect:
            raise OSError(self.fail_disconnect.pop(0))  # not started: the link stays up
        self._closing.append(conn_handle)
        self.disconnect_requests.append(conn_handle)
        self._pending.append((_IRQ_CENTRAL_DISCONNECT, conn_handle))
        c = self._clock
        if c is not None:
            c.call_at(c.elapsed_us() / 1000.0 + DISCONNECT_DELAY_MS, self.settle)
        return True

    def settle(self):
        """Deliver the disconnects the firmware asked for (the central has
        acknowledged them)."""
        if not self._in_irq:
            self._flush()

    # -- the stack's own work ---------------------------------------------------
    def _sync(self):
        """What NimBLE's sync callback does at ble.active(True)."""
        irk = self._get(OUR_IRK, 0, b"irk")
        if irk is not None and len(irk) == 16:
            self.irk = bytes(irk)
        else:
            new = self._rand.bytes(16)
            self.irk = new if self._set(OUR_IRK, b"irk", new) else FIXED_IRK
        self.resolving = {}
        i = 0
        while i < _LOOP_CAP:
            v = self._get(PEER_SEC, i, None)
            if v is None:
                break
            if len(v) == SEC_VALUE_LEN:
                f = sec_fields(v)
                if f[5] is not None:
                    self.resolving[f[0]] = f[5]
            i += 1

    def _get(self, sec_type, index, key):
        """_IRQ_GET_SECRET -> bytes or None (a non-buffer result raises)."""
        if key is None:
            view = None
        else:
            kb = self._key_buf
            n = len(key)
            kb[:n] = key
            view = memoryview(kb)[:n]
        r = self._call(_IRQ_GET_SECRET, (sec_type, index, view))
        for i in range(len(self._key_buf)):
            self._key_buf[i] = 0
        if r is None:
            return None
        return bytes(memoryview(r))  # mp_get_buffer_raise: TypeError if not a buffer

    def _set(self, sec_type, key, value):
        """_IRQ_SET_SECRET -> truth of the handler's answer."""
        kb = self._key_buf
        n = len(key)
        kb[:n] = key
        kview = memoryview(kb)[:n]
        vview = None
        if value is not None:
            vb = self._val_buf
            m = len(value)
            if m > len(vb):
                vb = self._val_buf = bytearray(m)
            vb[:m] = value
            vview = memoryview(vb)[:m]
        r = self._call(_IRQ_SET_SECRET, (sec_type, kview, vview))
        for i in range(len(self._key_buf)):
            self._key_buf[i] = 0
        for i in range(len(self._val_buf)):
            self._val_buf[i] = 0
        return bool(r)

    def _delete_peer(self, key):
        """ble_store_util_delete_peer: delete_all(OUR_SEC), delete_all(PEER_SEC)."""
        for t in (OUR_SEC, PEER_SEC):
            n = 0
            while self._set(t, key, None):
                n += 1
                if n > _LOOP_CAP:
                    raise RuntimeError("the store keeps answering True to deletes: NimBLE's delete loop would not end")

    def _persist(self, t, key, value):
        if self._set(t, key, value):
            return
        # BLE_HS_ESTORE_CAP -> ble_gap_unpair_oldest_peer: it iterates OUR_SEC,
        # which MicroPython asks for with the all-zero address (no match)
        self.store_write_failures += 1
        self._get(OUR_SEC, 0, b"\0" * 7)

    # -- the central's side (tests, virtual hat) -----------------------------
    def connect(self, conn_handle=0, addr="AA:BB:CC:DD:EE:01", addr_type=0, central=None):
        """A central connects; the stack stops advertising.  Returns the
        FakeCentral (one is made from addr/addr_type if none is given)."""
        self.settle()
        if central is None:
            central = FakeCentral(addr, random=addr_type == 1)
        if not (self._active and self.advertising and self._connectable):
            self.connect_misses += 1  # nobody answers: the central times out
            return None
        t, a = central.address()
        ota = a
        if central.private and central.id_key in self.resolving:
            t, a = central.id_type, _addr_bytes(central.identity)  # resolved
        self.connections.append(conn_handle)
        link = _Link(central, t, a)
        link.ota_addr = ota
        self._links[conn_handle] = link
        self.advertising = False
        self._deliver(_IRQ_CENTRAL_CONNECT, conn_handle, t, a)
        return central

    def disconnect(self, conn_handle=0):
        """The central (or the link) goes away."""
        self.settle()
        if conn_handle in self.connections:
            self._deliver_disconnect(conn_handle)

    def link(self, conn_handle=0):
        """The stack's view of a link (encrypted, bonded, ...), or None."""
        return self._links.get(conn_handle)

    def pair(self, conn_handle=0):
        """The central on conn_handle pairs (and bonds if both sides want
        to).  Returns True if the link is encrypted afterwards."""
        self.settle()
        if conn_handle not in self.connections:
            return False
        link = self._links[conn_handle]
        c = link.central
        sm = self.sm
        if sm["io"] != IO_NO_INPUT_OUTPUT:
            raise ValueError("FakeBLE models Just Works pairing only (io=3)")
        # ble_sm_chk_repeat_pairing: an existing bond is deleted, then retried
        turns = 0
        while self._get(PEER_SEC, 0, link.id_key) is not None:
            turns += 1
            if turns > _LOOP_CAP:
                raise RuntimeError("the bond cannot be deleted: NimBLE's repeat-pairing loop would not end")
            self._delete_peer(link.id_key)
        if sm["mitm"]:
            # MITM protection cannot come from Just Works: BLE_SM_ERR_AUTHREQ;
            # the update reports the link as it still is
            c.last_failure = "authentication requirements"
            self.pairings.append((conn_handle, False, False, sm["le_secure"]))
            self._report(conn_handle, link)
            return False
        bonding = sm["bond"] and c.bond
        sc = sm["le_secure"]
        key_size = min(16, c.max_key_size)
        ltk = self._rand.bytes(16)
        ediv = 0 if sc else (self._rand.byte() | (self._rand.byte() << 8))
        rand = 0
        if not sc:  # legacy pairing: EDIV and Rand identify the LTK
            for i in range(7):
                rand |= self._rand.byte() << (8 * i)
        # key distribution: the peer's identity address and IRK replace the
        # address it connected from (ble_sm_persist_keys)
        key = c.id_key
        link.id_key = key
        if bonding:
            link.addr_type, link.addr = c.id_type, _addr_bytes(c.identity)
            self._persist(OUR_SEC, key, sec_value(key, key_size, ediv, rand, ltk, self.irk, False, sc))
            self._persist(PEER_SEC, key, sec_value(key, key_size, ediv, rand, ltk, c.irk, False, sc))
            self.resolving[key] = c.irk
            c.keys[self.mac] = (ltk, ediv, rand)
        link.encrypted = True
        link.bonded = link.bonded or bonding  # never revoked (ble_sm_update_sec_state)
        link.key_size = key_size
        self.pairings.append((conn_handle, True, bonding, sc))
        if conn_handle in self.connections:
            self._report(conn_handle, link)
        return self._usable(conn_handle)

    def encrypt(self, conn_handle=0):
        """The central restores encryption with the keys it keeps for this
        hat.  Returns True if the link is encrypted afterwards."""
        self.settle()
        if conn_handle not in self.connections:
            return False
        link = self._links[conn_handle]
        c = link.central
        mine = c.keys.get(self.mac)
        if mine is None:
            c.last_failure = "no keys for this hat"
            return False
        v = self._get(OUR_SEC, 0, link.id_key)
        if v is None or len(v) != SEC_VALUE_LEN:
            c.last_failure = "PIN or key missing"  # negative LTK reply, no IRQ
            return False
        f = sec_fields(v)
        if f[2] != mine[1] or f[3] != mine[2]:
            c.last_failure = "PIN or key missing"
            return False
        if f[4] != mine[0]:
            c.last_failure = "MIC failure"
            self.disconnect(conn_handle)
            return False
        link.encrypted = True
        link.bonded = True
        link.authenticated = f[6]
        link.key_size = f[1]
        self._report(conn_handle, link)
        return self._usable(conn_handle)

    def _report(self, conn_handle, link):
        """_IRQ_ENCRYPTION_UPDATE with the link's state as it is."""
        self._call(
            _IRQ_ENCRYPTION_UPDATE,
            (conn_handle, 1 if link.encrypted else 0, 1 if link.authenticated else 0, 1 if link.bonded else 0, link.key_size),
        )

    def _usable(self, conn_handle):
        """Encrypted, connected and not being dropped by the hat."""
        return conn_handle in self.connections and conn_handle not in self._closing and self._links[conn_handle].encrypted

    def report_encryption(self, conn_handle, encrypted, authenticated, bonded, key_size):
        """Fault injection: an _IRQ_ENCRYPTION_UPDATE the stack sends on its
        own, with these values (the store not asked)."""
        self._call(_IRQ_ENCRYPTION_UPDATE, (conn_handle, encrypted, authenticated, bonded, key_size))

    def _permitted(self, link, flags, writing):
        if writing:
            if not flags & (_FLAG_WRITE | _FLAG_WRITE_NO_RESPONSE):
                return ATT_WRITE_NOT_PERMITTED
            enc, authen = flags & _FLAG_WRITE_ENCRYPTED, flags & _FLAG_WRITE_AUTHENTICATED
        else:
            if not flags & _FLAG_READ:
                return ATT_READ_NOT_PERMITTED
            enc, authen = flags & _FLAG_READ_ENCRYPTED, flags & _FLAG_READ_AUTHENTICATED
        if (enc or authen) and not link.encrypted:
            v = self._get(PEER_SEC, 0, link.id_key)
            if v is not None and len(v) == SEC_VALUE_LEN and sec_fields(v)[4] is not None:
                return ATT_INSUFFICIENT_ENC
            return ATT_INSUFFICIENT_AUTHEN
        if authen and not link.authenticated:
            return ATT_INSUFFICIENT_AUTHEN
        return ATT_OK

    def write_rx(self, data, conn_handle=None):
        """The central writes data to the NUS RX characteristic.  Returns 0
        or the ATT error code the central gets (then the hat sees nothing)."""
        h = self.handle_of(NUS_RX_UUID)
        if conn_handle is None:
            if not self.connections:
                raise ValueError("write_rx: no central is connected")
            conn_handle = self.connections[0]
        link = self._links[conn_handle]
        err = self._permitted(link, self._flags[h], True)
        link.central.last_att_error = err
        if not err:  # also on a link being dropped: the write was in flight
            self._values[h] = bytearray(bytes(data)[: self._buf_len[h]])
            self._call(_IRQ_GATTS_WRITE, (conn_handle, h))
        return err

    def read_tx(self, conn_handle=None):
        """The central reads the NUS TX value: (att_error, bytes)."""
        self.settle()
        h = self.handle_of(NUS_TX_UUID)
        if conn_handle is None:
            conn_handle = self.connections[0]
        err = self._permitted(self._links[conn_handle], self._flags[h], False)
        return err, (b"" if err else bytes(self._values[h]))

    def exchange_mtu(self, mtu, conn_handle=0):
        self.settle()
        self.mtu = mtu
        self._call(_IRQ_MTU_EXCHANGED, (conn_handle, mtu))

    def handle_of(self, uuid):
        want = _uuid_str(uuid)
        for h in self._values:
            if self._uuids[h] == want:
                return h
        raise KeyError(uuid)

    def flags_of(self, uuid):
        return self._flags[self.handle_of(uuid)]

    @property
    def notifications(self):
        """Recorded notifications (conn_handle, value_handle, bytes), oldest first."""
        return self._notes[: self._notes_n]

    def clear_notifications(self):
        self._notes_n = 0

    def last_advert(self):
        return self.adverts[-1] if self.adverts else None

    # -- IRQ delivery --------------------------------------------------------
    def _deliver(self, event, conn_handle, addr_type, addr):
        buf = self._addr_buf
        for i in range(6):
            buf[i] = addr[i]
        if event == _IRQ_CENTRAL_DISCONNECT and conn_handle in self.connections:
            self.connections.remove(conn_handle)
            del self._links[conn_handle]
            if conn_handle in self._closing:
                self._closing.remove(conn_handle)
        self._call(event, (conn_handle, addr_type, memoryview(buf)))
        for i in range(6):
            buf[i] = 0  # the view is only valid inside the handler

    def _call(self, event, data):
        was = self._in_irq
        self._in_irq = True
        result = None
        try:
            if self._irq is not None:
                result = self._irq(event, data)
        except Exception as e:  # printed and the handler dropped, as on the hat
            self.irq_exceptions.append((event, e))
            self._irq = None
            result = None
        finally:
            self._in_irq = was
        return result

    def _flush(self):
        while self._pending:
            event, conn = self._pending.pop(0)
            if event == _IRQ_CENTRAL_DISCONNECT and conn in self.connections:
                self._deliver_disconnect(conn)

    def _deliver_disconnect(self, conn):
        link = self._links[conn]
        self.disconnects_reported.append((conn, link.addr_type, bytes(link.addr)))
        self._deliver(_IRQ_CENTRAL_DISCONNECT, conn, link.addr_type, link.addr)
