# Nordic UART Service peripheral for the hat, with LE Secure Connections.
#
# The hat sends 20-byte frames as notifications of TX and receives short
# text commands on RX.  One small class owns the handles; the IRQ handler
# only records events (copies the data it needs: IRQ memoryviews are valid
# only inside the handler); sending is separate from connection bookkeeping.
#
# Security (docs/security.md): bonding with LE Secure Connections, Just
# Works (the hat has no display and no keyboard).  RX and the TX value need
# an encrypted link (the stack refuses the rest with an ATT error).  A link
# is used only after _IRQ_ENCRYPTION_UPDATE reports it encrypted, with a
# full 16-byte key, and then only as:
#   bonded -- its keys are a bond in bonds.BondStore (restored, or made in
#             the pairing window): frames and every command;
#   guest  -- paired without bonding while the window was open: frames and
#             the commands that change nothing.
# Anything else (a bond refused outside the window, pairing outside it, no
# encryption within SECURE_TIMEOUT_MS) is disconnected.  Bond keys go
# through bonds.BondStore (_IRQ_GET_SECRET / _IRQ_SET_SECRET).
#
# Takes a bluetooth.BLE()-like object, so tests and the virtual hat pass
# sim/fake_ble.FakeBLE.  Runs under MicroPython and CPython.

try:
    from micropython import const
except ImportError:  # CPython

    def const(x):
        return x


import bonds

# IRQ codes (not exported by the bluetooth module; docs/library/bluetooth.rst).
_IRQ_CENTRAL_CONNECT = const(1)
_IRQ_CENTRAL_DISCONNECT = const(2)
_IRQ_GATTS_WRITE = const(3)
_IRQ_MTU_EXCHANGED = const(21)
_IRQ_ENCRYPTION_UPDATE = const(28)
_IRQ_GET_SECRET = const(29)
_IRQ_SET_SECRET = const(30)
_IRQ_PASSKEY_ACTION = const(31)

# Characteristic flags (bluetooth.FLAG_*; NimBLE's BLE_GATT_CHR_F_*).
_FLAG_READ = const(0x0002)
_FLAG_WRITE_NO_RESPONSE = const(0x0004)
_FLAG_WRITE = const(0x0008)
_FLAG_NOTIFY = const(0x0010)
_FLAG_READ_ENCRYPTED = const(0x0200)
_FLAG_WRITE_ENCRYPTED = const(0x1000)

# ble.config(io=...): BLE_HS_IO_NO_INPUT_OUTPUT -> Just Works pairing.
IO_NO_INPUT_OUTPUT = const(3)
KEY_SIZE = const(16)  # the only encryption key size accepted, bytes
SECURE_TIMEOUT_MS = const(20000)  # a link not secured by then is dropped

# Link levels (BLEUART.level).
LEVEL_NONE = const(0)  # connected, not (yet) usable
LEVEL_GUEST = const(1)
LEVEL_BONDED = const(2)

# Advertising data types (Bluetooth Core Supplement, part A 1.x).
_ADV_TYPE_FLAGS = const(0x01)
_ADV_TYPE_UUID128_COMPLETE = const(0x07)
_ADV_TYPE_NAME_SHORT = const(0x08)
_ADV_TYPE_NAME_COMPLETE = const(0x09)
_ADV_FLAGS = const(0x06)  # LE general discoverable, BR/EDR not supported

ADV_MAX = const(31)
ADV_INTERVAL_US = const(100000)
ADV_RETRY_CHECKS = const(50)  # check() calls between retries of a failed gap_advertise

# The NUS UUIDs (host/hatlink/link/ble.py has them too; a host test pins
# the two copies together).
NUS_UUID = "6E400001-B5A3-F393-E0A9-E50E24DCCA9E"
NUS_RX_UUID = "6E400002-B5A3-F393-E0A9-E50E24DCCA9E"
NUS_TX_UUID = "6E400003-B5A3-F393-E0A9-E50E24DCCA9E"

_EALREADY = const(114)  # gap_disconnect: a termination is already under way

RX_MAX = const(64)  # longest RX write kept; longer ones are cut (and rejected)
_RX_QUEUE = const(4)  # commands waiting for the main loop


def _uuid(text):
    try:
        import bluetooth
    except ImportError:  # CPython / unix port: the fake takes text
        return text
    return bluetooth.UUID(text)


def uuid128_le(text):
    """The 16 bytes of a 128-bit UUID in advertising (little-endian) order."""
    h = text.replace("-", "")
    b = bytearray(16)
    for i in range(16):
        b[15 - i] = int(h[2 * i : 2 * i + 2], 16)
    return bytes(b)


def _field(kind, value):
    return bytes((len(value) + 1, kind)) + value


def advertising_payloads(name):
    """(adv_data, resp_data) for a name (str).

    The advertisement carries the flags and the 128-bit NUS UUID (21 bytes)
    and the name when it fits in 31 bytes (HAT-XXXX does, exactly); if not, a
    shortened name fills the rest.  The scan response always carries the
    complete name.  Both are at most 31 bytes.
    """
    nb = name.encode()
    adv = _field(_ADV_TYPE_FLAGS, bytes((_ADV_FLAGS,))) + _field(
        _ADV_TYPE_UUID128_COMPLETE, uuid128_le(NUS_UUID)
    )
    room = ADV_MAX - len(adv) - 2
    if len(nb) <= room:
        adv += _field(_ADV_TYPE_NAME_COMPLETE, nb)
    elif room > 0:
        adv += _field(_ADV_TYPE_NAME_SHORT, nb[:room])
    resp = _field(_ADV_TYPE_NAME_COMPLETE, nb[: ADV_MAX - 2])
    return adv, resp


def format_addr(addr):
    """'AA:BB:CC:DD:EE:FF' of 6 address bytes."""
    return ":".join("%02X" % b for b in addr)


class BLEUART:
    """NUS peripheral with bonding.

    ble: bluetooth.BLE()-like.  name: advertised name ("" = HAT-XXXX from
    the MAC, config.default_name).  allowlist: identity addresses
    ('AA:BB:CC:DD:EE:FF') allowed to stay connected; empty = all.
    bond_store: bonds.BondStore (None = a RAM-only one).  locked: accept no
    central and do not advertise (a damaged config).  log: callable(str).
    """

    def __init__(self, ble, name="", allowlist=(), bond_store=None, locked=False, log=None):
        self._ble = ble
        self.allowlist = [a.upper() for a in allowlist]
        self.bonds = bond_store if bond_store is not None else bonds.BondStore()
        self.locked = locked
        self._log = log
        self.conn = None  # handle of the accepted central, or None
        self.peer = None  # its address text (as the connect IRQ gave it)
        self.identity = None  # its bonded identity address text, once known
        self.level = LEVEL_NONE
        self.encrypted = False
        self.mtu = 23
        self.drops = 0  # notifications that failed (ENOMEM etc.)
        self.sent = 0
        self.connects = 0
        self.disconnects = 0
        self.rejected = 0  # centrals turned away at connect (allowlist, busy, locked)
        self.insecure = 0  # links dropped: refused bond, pairing outside the window, weak key, timeout
        self.irq_errors = 0
        self.advertisements = 0
        self.advertising = False  # our last gap_advertise worked and no central came since
        self.adv_failures = 0  # gap_advertise calls that raised
        self._adv_retry_in = 0
        self.rx_overflow = 0  # RX writes dropped, queue full (only the IRQ writes it)
        self._overflow_answered = 0  # of those, answered (only the main loop writes it)
        self.pending = []  # queued RX writes (bytes, bonded), oldest first
        self._rejecting = []
        self._dropping = None  # the accepted conn we asked the stack to drop
        self._redrop = []  # conns whose gap_disconnect failed: check() retries
        self.drop_failures = 0  # gap_disconnect calls that raised (not EALREADY)
        self._drop_after_reply = False
        # The IRQ handler first: ble.active(True) already asks for the
        # hat's IRK (_IRQ_GET_SECRET / _IRQ_SET_SECRET type 10).
        ble.irq(self._irq)
        ble.config(bond=True, le_secure=True, mitm=False, io=IO_NO_INPUT_OUTPUT)
        ble.active(True)
        if not name:
            import config

            name = config.default_name(ble.config("mac")[1])
        self.name = name
        self.adv_data, self.resp_data = advertising_payloads(name)
        try:
            ble.config(gap_name=name)
        except (ValueError, OSError):
            pass
        services = (
            (
                _uuid(NUS_UUID),
                (
                    (_uuid(NUS_TX_UUID), _FLAG_READ | _FLAG_READ_ENCRYPTED | _FLAG_NOTIFY),
                    (_uuid(NUS_RX_UUID), _FLAG_WRITE | _FLAG_WRITE_NO_RESPONSE | _FLAG_WRITE_ENCRYPTED),
                ),
            ),
        )
        ((self._tx, self._rx_handle),) = ble.gatts_register_services(services)
        ble.gatts_set_buffer(self._rx_handle, RX_MAX + 1, False)
        self.advertise()

    @property
    def bonded(self):
        """The connected central is a bonded one on an encrypted link."""
        return self.level == LEVEL_BONDED

    def _say(self, msg):
        if self._log is not None:
            self._log(msg)

    def advertise(self):
        """Start advertising (connectable).  A failure (OSError: EBUSY,
        ENOMEM while the controller is busy; the stack stopped the old
        advertisement first, so the hat is then invisible) is counted and
        retried by check() every ADV_RETRY_CHECKS samples."""
        if self.locked:
            return
        try:
            self._ble.gap_advertise(ADV_INTERVAL_US, adv_data=self.adv_data, resp_data=self.resp_data)
            self.advertisements += 1
            self.advertising = True
        except OSError:
            self.advertising = False
            self.adv_failures += 1
            self._adv_retry_in = ADV_RETRY_CHECKS

    def _drop(self, conn):
        """Ask the stack to disconnect conn.  The disconnect IRQ comes later
        (or inside the call).  gap_disconnect answers False if the link is
        already gone (ENOTCONN) and raises OSError for other errors
        (extmod/modbluetooth.c): EALREADY means a termination is under way
        (nothing to do); anything else (EBUSY, ENOMEM: not started, the
        link stays up) is retried by check() on the next sample."""
        if conn == self.conn:
            self._dropping = conn
        try:
            self._ble.gap_disconnect(conn)
        except OSError as e:
            if e.args and e.args[0] == _EALREADY:
                return
            self.drop_failures += 1
            if conn not in self._redrop:
                self._redrop.append(conn)

    # -- IRQ: record, copy, return -------------------------------------------
    def _irq(self, event, data):
        # An exception escaping here would make MicroPython drop the handler
        # for good (extmod/modbluetooth.c invoke_irq_handler_run_protected).
        try:
            return self._event(event, data)
        except Exception:
            self.irq_errors += 1
            if event == _IRQ_SET_SECRET:
                return data[2] is not None  # never False for a write (bonds.py)
            return None

    def _event(self, event, data):
        if event == _IRQ_GET_SECRET:
            return self.bonds.get(data[0], data[1], data[2])
        if event == _IRQ_SET_SECRET:
            return self.bonds.set(data[0], data[1], data[2])
        if event == _IRQ_CENTRAL_CONNECT:
            conn = data[0]
            raw = bytes(data[2])  # copy: the view dies with the IRQ
            addr = format_addr(raw)
            # The stack reports the identity address of a central whose
            # resolvable private address (random, top bits 01) it resolved
            # with a bonded peer's IRK; an RPA still shown here is a central
            # the hat has no bond with (a new phone or Mac, or a bonded one
            # whose keys the hat lost).  Its identity is known only once it
            # bonds, so the allowlist is applied then (_secured).  With the
            # pairing window closed it can neither bond nor be a guest:
            # turned away now rather than holding the hat for
            # SECURE_TIMEOUT_MS.
            private = data[1] == 1 and raw[0] & 0xC0 == 0x40
            if private:
                allowed = self.bonds.accepting
            else:
                allowed = not self.allowlist or addr in self.allowlist
            self.advertising = False  # the stack stopped it for this connection
            if self.locked or not allowed or self.conn is not None:
                # locked, not allowed, or only one central at a time
                self.rejected += 1
                self._rejecting.append(conn)
                self._drop(conn)
                return None
            self.conn = conn
            self.peer = addr
            self.identity = None
            self.level = LEVEL_NONE
            self.encrypted = False
            self.connects += 1
            self.mtu = 23
            self.bonds.begin_link()
        elif event == _IRQ_CENTRAL_DISCONNECT:
            conn = data[0]
            if conn in self._redrop:
                self._redrop.remove(conn)
            if conn in self._rejecting:
                self._rejecting.remove(conn)
            elif conn == self.conn:
                self.conn = None
                self._dropping = None
                self.peer = None
                self.identity = None
                self.level = LEVEL_NONE
                self.encrypted = False
                self.disconnects += 1
                self._drop_after_reply = False
                self.pending = []
                self.bonds.end_link()
            if self.conn is None:
                self.advertise()  # never while a central is served
        elif event == _IRQ_GATTS_WRITE:
            conn, handle = data[0], data[1]
            if handle != self._rx_handle or conn != self.conn or self.level == LEVEL_NONE:
                return None  # the stack checked encryption; a link not judged yet waits
            value = self._ble.gatts_read(self._rx_handle)
            if len(self.pending) < _RX_QUEUE:
                self.pending.append((bytes(value), self.level == LEVEL_BONDED))
            else:
                self.rx_overflow += 1
        elif event == _IRQ_ENCRYPTION_UPDATE:
            # (conn_handle, encrypted, authenticated, bonded, key_size)
            if data[0] == self.conn:
                self._secured(data[1], data[3], data[4])
        elif event == _IRQ_MTU_EXCHANGED:
            if data[0] == self.conn:
                self.mtu = data[1]
        elif event == _IRQ_PASSKEY_ACTION:
            # Just Works asks for none; a central forcing one gets nothing.
            self._say("ignored a passkey request from %s" % self.peer)
        return None

    def _secured(self, encrypted, bonded, key_size):
        """Judge the link once the stack reports its encryption."""
        b = self.bonds
        self.encrypted = bool(encrypted)
        if not encrypted:
            self.level = LEVEL_NONE  # e.g. a pairing that failed: it may retry
            return
        state = b.link_state
        why = None
        if key_size < KEY_SIZE:
            why = "a %d-byte key" % key_size
        elif bonded and (state == bonds.LINK_RESTORED or state == bonds.LINK_NEW):
            self.level = LEVEL_BONDED
            self.identity = bonds.key_address(b.link_key)
            if self.allowlist and self.identity not in self.allowlist:
                why = "identity %s is not on the allowlist" % self.identity
                if state == bonds.LINK_NEW:
                    b.revoke_link_bond()  # keeps no bond and leaves the window open
            elif state == bonds.LINK_NEW:
                self._say("new bond: %s" % self.identity)
        elif not bonded and state == bonds.LINK_NONE and b.accepting:
            # a guest shows no identity: with an allowlist only an address on it will do
            if self.allowlist and self.peer not in self.allowlist:
                why = "a guest from %s, which is not on the allowlist" % self.peer
            else:
                self.level = LEVEL_GUEST
        elif state == bonds.LINK_REFUSED:
            why = "its new bond was refused (pairing window closed)"
        else:
            why = "it paired outside the pairing window"
        if why is not None:
            self.level = LEVEL_NONE
            self.insecure += 1
            self._say("dropped %s: %s" % (self.peer, why))
            self._drop(self.conn)

    # -- main-loop side --------------------------------------------------------
    def read_command(self):
        """The oldest queued RX write as (bytes, bonded), or None."""
        if self.pending:
            return self.pending.pop(0)
        return None

    def take_dropped(self):
        """True once for every RX write dropped because the queue was full
        (the main loop answers each with 'err busy').  The IRQ only counts
        up rx_overflow and this only counts up its own tally, so the two
        never race."""
        if self._overflow_answered != self.rx_overflow:
            self._overflow_answered += 1
            return True
        return False

    @property
    def has_input(self):
        """RX writes are waiting: queued ones, or dropped ones to answer."""
        return bool(self.pending) or self._overflow_answered != self.rx_overflow

    def send(self, buf):
        """Notify buf (one frame) if a usable (bonded or guest) link is up;
        True if it went out.

        A failed notify (OSError, ENOMEM when the link can't drain) drops
        the frame and counts it.  Allocates nothing on success.
        """
        conn = self.conn
        if conn is None or self.level == LEVEL_NONE:
            return False
        try:
            self._ble.gatts_notify(conn, self._tx, buf)
        except OSError:
            self.drops += 1
            return False
        self.sent += 1
        return True

    def check(self, since_connect_ms):
        """Main loop, once per sample: drop a link that was not secured
        within SECURE_TIMEOUT_MS of connecting, or one whose bond was just
        forgotten (after its reply went out); retry a disconnect the stack
        refused to start, and advertising that failed to start."""
        if self._redrop:
            self._drop(self._redrop.pop(0))
        if self.conn is None and not self.advertising and not self._rejecting and not self.locked:
            self._adv_retry_in -= 1
            if self._adv_retry_in <= 0:
                self.advertise()
        if self.conn is None or self._dropping == self.conn:
            return  # nothing to check, or already being dropped
        if self._drop_after_reply:
            self._drop_after_reply = False
            self.level = LEVEL_NONE
            self._drop(self.conn)
        elif self.level == LEVEL_NONE and since_connect_ms >= SECURE_TIMEOUT_MS:
            self.insecure += 1
            self._say("dropped %s: not secured within %d s" % (self.peer, SECURE_TIMEOUT_MS // 1000))
            self._drop(self.conn)

    def drop_after_reply(self):
        """Disconnect the current central at the next check()."""
        self._drop_after_reply = True
