"""A fake BLE radio at the bleak backend boundary.

``FakeRadio`` holds fake peripherals (hats or other devices) and the host
computer's Bluetooth stack state that outlives any client object (its bonds,
as BlueZ keeps them in ``/var/lib/bluetooth``).  Its ``scanner_backend()``
and ``client_backend()`` return subclasses of bleak's ``BaseBleakScanner`` /
``BaseBleakClient``; passed as ``backend=`` to the real ``BleakScanner`` /
``BleakClient``, they let every line of bleak's public API and of hatlink's
BLE transport run as in production, with only the radio replaced.

Security is modelled as the real stacks behave, never kinder.  Sources
(bleak 3.1.0 as installed, BlueZ 5.64+, NimBLE as built into MicroPython's
ESP32 port):

* A *secure* peripheral (hatlink firmware with radio security) marks RX
  ``_FLAG_WRITE_ENCRYPTED`` and notifies nothing before the link is
  encrypted (the firmware waits for ``_IRQ_ENCRYPTION_UPDATE``).
* NimBLE ``ble_att_svr.c`` ``ble_att_svr_check_perms``: an access that needs
  encryption on an unencrypted link gets ATT error 0x0F (Insufficient
  Encryption) when the hat holds a key for that peer, else 0x05
  (Insufficient Authentication).  A Write *Command* (write without response)
  has no response PDU, so it is dropped without any error to the host.
* BlueZ ``src/shared/att.c`` ``change_security``: on 0x05/0x0F to a request,
  BlueZ raises the link's security level (the kernel encrypts with a stored
  key, or starts SMP pairing when it has none) and retries the request once.
* BlueZ ``src/gatt-client.c`` ``create_gatt_dbus_error``: if that fails, 0x05,
  0x0F and 0x0C all become ``org.bluez.Error.NotPermitted`` "Not paired";
  bleak ``bluezdbus/utils.py`` ``assert_gatt_reply`` leaves that one as a
  ``BleakDBusError`` (its REVISIT comment says so).
* BlueZ ``src/device.c`` ``device_connect_le``: a paired device is connected
  at ``BT_IO_SEC_MEDIUM``, so the kernel encrypts with the stored key while
  connecting.  If the hat no longer has that key, encryption fails, the
  kernel drops the link, ``att_connect_cb`` fails with ``-ECONNABORTED``
  ("le-connection-abort-by-local") and bleak 3.1's BlueZ ``connect()``
  retries that error until its timeout, so the caller sees
  ``asyncio.TimeoutError`` (modelled so; the exact D-Bus text varies with the
  BlueZ version).
* ``BleakClient.pair()`` on BlueZ (bluezdbus/client.py): returns at once if
  BlueZ already has the device paired (even if the hat forgot the key), else
  calls ``Device1.Pair``.  How a hat outside its pairing window refuses
  (``FakePeripheral.refuse``):

  - ``"drop"``, what the hatlink firmware does (firmware/bonds.py,
    ble_uart.py ``_secured``): NimBLE completes SMP pairing (the bond store
    holds the keys in RAM only), and the hat disconnects when
    ``_IRQ_ENCRYPTION_UPDATE`` reports the refused bond.  The host has
    finished pairing by then: ``Pair`` succeeds, BlueZ *keeps keys the hat
    threw away*, and the link drops a moment later.  A request that was
    waiting fails with ``org.bluez.Error.Failed`` "Operation failed"
    (``create_gatt_dbus_error`` with no ATT code); one made after the drop
    with "Not connected".
  - ``"smp"``: the stack sends SMP Pairing Failed; the kernel reports an
    authentication failure and ``new_authentication_return`` in
    ``src/device.c`` answers ``org.bluez.Error.AuthenticationFailed``.
  - ``"disconnect"``: the hat drops the link mid-pairing:
    ``AuthenticationCanceled``, no keys anywhere.
* ``unpair()`` on BlueZ calls ``Adapter1.RemoveDevice`` (works without a
  connection, disconnects if connected; ``DoesNotExist`` becomes
  ``BleakDeviceNotFoundError``).
* macOS (``platform="macos"``, corebluetooth/client.py): ``pair()`` and
  ``unpair()`` raise ``NotImplementedError``; the OS pairs on demand when an
  encrypted characteristic is accessed, and ATT errors arrive as
  ``BleakGATTProtocolError(code)`` (PeripheralDelegate.py).  Addresses are
  per-computer UUIDs.  ``needs_service_filter``: some macOS versions report
  nothing to a scan without a service UUID filter (the ``service_uuids`` notes
  of bleak's ``BleakScanner`` for CoreBluetooth; bleak issue tracker).

Connection life on BlueZ (bleak 3.1 ``backends/bluezdbus/client.py``,
``manager.py``, ``adapter.py``; BlueZ 5.64 ``src/device.c``, ``src/adapter.c``):

* ``connect()`` opens a private D-Bus connection (one socket, one file
  descriptor) per client.  It is released only by ``disconnect()`` (its
  ``_release_bus``) or when ``connect()`` itself fails; an unexpected drop
  (``_on_disconnected``) clears the services and fires the disconnected
  callback but keeps the bus.  ``FakeRadio.open_buses`` counts them.
* ``disconnect()`` returns at once if the bus is already released; else, if
  still connected, it calls ``Device1.Disconnect`` and the
  ``Connected=False`` change fires the disconnected callback; whatever
  happens (even if it raises), the callback has fired once and the bus is
  released.  ``FakePeripheral.disconnect_error`` makes it raise after that.
* Connecting takes time (``FakeRadio.connect_latency_s``) and can fail with
  the D-Bus errors BlueZ returns: ``org.bluez.Error.InProgress`` ("In
  Progress", a second Connect while one is pending), ``org.bluez.Error.Failed``
  with ``le-connection-abort-by-local`` (bleak 3.1 retries that one itself
  until its timeout, so the caller sees ``asyncio.TimeoutError``) or another
  text (``FakePeripheral.connect_errors``).
* Powered off: bleak 3.1 ``manager.get_default_adapter`` (called by the
  scanner's ``start()`` and ``BleakAdapter.get``) raises
  ``BleakBluetoothNotAvailableError`` "No powered Bluetooth adapters found.
  Turn on Bluetooth and try again." (reason ``POWERED_OFF``) before any D-Bus
  call; only an adapter switched off between that check and
  ``Adapter1.StartDiscovery`` gets BlueZ's ``org.bluez.Error.NotReady``
  "Resource Not Ready" (queue it in ``scan_errors``).  No adapter at all
  (``available=False``): "No Bluetooth adapters found." (``NO_BLUETOOTH``).
  ``FakeRadio.scan_errors`` queues other errors for ``start()``
  (``InProgress`` while another discovery starts).
* bluetoothd not running when this process first needs it (right after boot,
  ``systemctl stop bluetooth``; ``FakeRadio(daemon_up=False)``,
  ``bluetoothd_stop()``): bleak 3.1 ``get_global_bluez_manager`` →
  ``BlueZManager.async_init`` connects to the system bus, then calls
  ``GetManagedObjects`` on ``org.bluez``; with nobody owning the name the bus
  answers an error, which ``assert_reply`` raises as ``BleakDBusError``:
  dbus-daemon ``org.freedesktop.DBus.Error.ServiceUnknown`` "The name
  org.bluez was not provided by any .service files", dbus-broker
  ``org.freedesktop.DBus.Error.NameHasNoOwner`` "Could not activate remote
  peer 'org.bluez': activation request failed: unknown unit"
  (``FakeRadio.unowned_error``).  The failed init keeps no bus, so every
  scanner, adapter and client call retries it; once it succeeds (per event
  loop, as bleak keeps one manager per loop) the manager stays, and a
  daemon that goes away later only removes the adapter ("No Bluetooth
  adapters found.", below).  ``bluetoothd_start(after_s)`` starts it.
* A user the D-Bus policy refuses (``FakeRadio.denied``; the
  ``/etc/dbus-1/system.d/bluetooth.conf`` rules): the same call gets
  ``org.freedesktop.DBus.Error.AccessDenied`` (the bus's "Rejected send
  message, …" text).
* BlueZ keeps a connection when the process that made it dies (bluez issue
  #89, quoted in bleak's ``connect()``); a connected hat does not advertise.
  bleak 3.1's ``BleakAdapter.get_connected_devices(service_uuids)`` lists
  such devices from the object manager (``manager.get_connected_devices``),
  and ``connect()`` on one skips ``Device1.Connect`` and adopts the link.
  ``FakeRadio.kill_process()`` models the death; ``adapter_backend()`` the
  listing.
* A bonded device's GATT table is cached in
  ``/var/lib/bluetooth/<adapter>/cache/<address>`` and reused on the next
  connection.  After new firmware moves the handles (``FakeRadio.stale_cache``),
  the cached handles point at the wrong attributes: the hat answers ATT
  0x01 Invalid Handle, which BlueZ reports as ``org.bluez.Error.Failed``
  "Operation failed with ATT error: 0x01" (``create_gatt_dbus_error``), or
  the cached table lacks the characteristic (bleak:
  ``BleakCharacteristicNotFoundError``).
* A bluetoothd crash (``FakeRadio.bluetoothd_crash()``) sends no
  ``InterfacesRemoved`` and no ``Connected=False``: bleak's client stays
  "connected" while nothing arrives.  The kernel drops the LE link when the
  daemon's ATT socket closes, so the hat advertises again.
* A clean bluetoothd restart (``FakeRadio.bluetoothd_restart(down_s)``,
  ``systemctl restart bluetooth``; BlueZ 5.64 ``src/adapter.c``
  ``adapter_shutdown`` powers every adapter off, then ``adapter_remove`` →
  ``device_remove`` unregisters the objects): the controller's power-off ends
  every LE link, and ``gdbus/object.c`` ``remove_interface`` flushes the
  pending ``PropertiesChanged`` (``Connected`` False) before it sends
  ``InterfacesRemoved`` for each device (with its GATT objects) and the
  adapter.  bleak 3.1 ``manager.py`` ``_parse_msg``: ``Connected`` False
  reaches the client's device watcher (``_on_disconnected``: the disconnected
  callback, the bus kept until ``disconnect()``); ``InterfacesRemoved`` drops
  the cached properties and the adapter from ``_adapters`` (it does not call
  the client).  Until the daemon is back there is no adapter:
  ``get_default_adapter`` raises ``BleakBluetoothNotAvailableError`` "No
  Bluetooth adapters found." for a scan and for the adapter listing, and a
  connect finds no device object (``BleakDeviceNotFoundError``).  After
  ``down_s`` the new daemon registers the adapter again, reloads the bonds
  from ``/var/lib/bluetooth`` and powers on; the hats advertise again (their
  side saw the link drop).  ``bluetoothd_restarts`` counts restarts.
* The hat's program starts when a central connects, not when it subscribes:
  MicroPython's ``gatts_notify`` sends whether or not the CCCD was written,
  and bleak drops values that arrive before ``start_notify``
  (``FakePeripheral.unsubscribed`` counts them).
* Notifications are delivered one for one: the fake never merges or splits
  them (BLE does not).
"""

from __future__ import annotations

import asyncio
import weakref
from dataclasses import dataclass, field
from typing import Any, Callable

from bleak.backends.adapter import BaseBleakAdapter
from bleak.backends.characteristic import BleakGATTCharacteristic
from bleak.backends.client import BaseBleakClient
from bleak.backends.device import BLEDevice
from bleak.backends.scanner import AdvertisementData, BaseBleakScanner
from bleak.backends.service import BleakGATTService, BleakGATTServiceCollection
from bleak.exc import (
    BleakBluetoothNotAvailableError,
    BleakBluetoothNotAvailableReason,
    BleakDBusError,
    BleakDeviceNotFoundError,
    BleakError,
    BleakGATTProtocolError,
)

from hatlink.link.ble import NUS_RX, NUS_SERVICE, NUS_TX
from hatlink.protocol import Reply, encode

TX_HANDLE = 0x000E  # what a MicroPython NUS peripheral typically gets
RX_HANDLE = 0x0010
HOST_ADDRESS = "00:1A:7D:DA:71:13"  # this computer's adapter (its identity on the hat)

#: what the bus answers a call to a name nobody owns (dbus-daemon / dbus-broker)
UNOWNED_TEXT = {
    "org.freedesktop.DBus.Error.ServiceUnknown": "The name org.bluez was not provided by any .service files",
    "org.freedesktop.DBus.Error.NameHasNoOwner":
        "Could not activate remote peer 'org.bluez': activation request failed: unknown unit",
}
ACCESS_DENIED = "org.freedesktop.DBus.Error.AccessDenied"
ACCESS_DENIED_TEXT = (
    'Rejected send message, 2 matched rules; type="method_call", sender=":1.87" (uid=1000 pid=4242 '
    'comm="python") interface="org.freedesktop.DBus.ObjectManager" member="GetManagedObjects" error '
    'name="(unset)" requested_reply="0" destination="org.bluez" (uid=0 pid=612 comm="/usr/libexec/bluetooth/bluetoothd")'
)

ATT_INSUFFICIENT_AUTHENTICATION = 0x05
ATT_INSUFFICIENT_ENCRYPTION = 0x0F


@dataclass
class FakePeripheral:
    address: str
    name: str | None
    rssi: int = -50
    nus: bool = True  # has (and advertises) the Nordic UART service
    advertising: bool = True
    #: hatlink firmware with radio security: RX needs encryption, nothing is
    #: notified before the link is encrypted.  False: older firmware or a
    #: device that asks for no security (a spoofer).
    secure: bool = True
    #: the hat accepts a new bond (its window after power-on or a button press)
    pairing_window: bool = False
    #: how the hat refuses a pairing when its window is closed: "drop" (the
    #: hatlink firmware: pairing completes, then the hat drops the link),
    #: "smp" (SMP Pairing Failed) or "disconnect" (it drops the link mid-pairing)
    refuse: str = "drop"
    #: identities of the centrals the hat holds keys for (kept in its flash)
    bonds: set[str] = field(default_factory=set)
    client: "Any" = None
    received: list[bytes] = field(default_factory=list)  # accepted RX writes from the host
    refused_writes: int = 0  # RX write requests answered with an ATT security error
    dropped_writes: int = 0  # RX write commands dropped on an unencrypted link
    withheld: int = 0  # notifications not sent because the link was not encrypted
    sent: int = 0  # notifications delivered to a subscribed host
    unsubscribed: int = 0  # notifications the host dropped: no start_notify yet
    connects: int = 0
    on_write: Callable[[bytes], None] | None = None
    #: what the hat's firmware answers to an RX line (one reply frame each)
    replies: dict[bytes, bytes] = field(default_factory=lambda: {b"ping\n": b"pong"})
    #: Coroutine function run (as the hat's firmware) while a client is connected.
    program: Callable[["FakePeripheral"], Any] | None = None
    #: errors the next connect() calls raise, in order (see the module docstring)
    connect_errors: list[BaseException] = field(default_factory=list)
    #: raised by disconnect() after it has torn down (bleak 3.1 may raise from it)
    disconnect_error: BaseException | None = None
    _task: Any = None

    def notify(self, data: bytes) -> None:
        """Send one notification of TX (dropped if nobody is subscribed).

        A secure hat sends nothing on a link that is not encrypted.
        """
        c = self.client
        if c is None or not c.link_up:
            return
        if self.secure and not c.encrypted:
            self.withheld += 1
            return
        if TX_HANDLE in c.notify_callbacks:
            self.sent += 1
            c.notify_callbacks[TX_HANDLE](bytearray(data))
        else:  # sent over the air; the host has no start_notify callback yet
            self.unsubscribed += 1

    def drop_link(self) -> None:
        """The radio link breaks (hat out of range / switched off)."""
        c, self.client = self.client, None
        if c is not None:
            c.lose()

    def power_cycle(self, window: bool = True) -> None:
        """Switch the hat off and on: the link drops; bonds stay in flash;
        the pairing window opens (as after power-on) unless ``window=False``."""
        self.drop_link()
        self.pairing_window = window

    @property
    def connected(self) -> bool:
        """The LE link is up (held by a live client or by BlueZ alone)."""
        return self.client is not None and self.client.link_up


class HeldLink:
    """A connection BlueZ holds after its process died (no subscriber)."""

    def __init__(self, encrypted: bool) -> None:
        self.encrypted = encrypted
        self.notify_callbacks: dict[int, Callable[[bytearray], None]] = {}
        self.link_up = True
        self.is_connected = True

    def lose(self) -> None:
        self.link_up = False


class FakeRadio:
    """The air: fake peripherals, advertising every ``interval_s``; and this
    computer's Bluetooth stack (``platform`` "bluez" or "macos")."""

    def __init__(self, interval_s: float = 0.01, available: bool = True, platform: str = "bluez",
                 needs_service_filter: bool = False, daemon_up: bool = True) -> None:
        if platform not in ("bluez", "macos"):
            raise ValueError("platform is 'bluez' or 'macos'")
        self.peripherals: list[FakePeripheral] = []
        self.interval_s = interval_s
        self.available = available
        self.platform = platform
        self.host_address = HOST_ADDRESS
        #: peripheral identities this computer holds keys for (survive client objects)
        self.host_bonds: set[str] = set()
        self.pairings = 0  # SMP pairings that completed
        self.scans = 0
        self.scan_attempts = 0  # scanner start() calls, failed or not
        #: macOS versions whose scan reports nothing without a service UUID filter
        self.needs_service_filter = needs_service_filter and platform == "macos"
        self.powered = True  # the adapter exists but is switched off when False
        #: errors the next scanner start() calls raise, in order
        self.scan_errors: list[BaseException] = []
        self.connect_latency_s = 0.0  # time a successful Connect takes
        #: addresses whose cached GATT table is stale: "moved" (wrong handles)
        #: or "missing" (no NUS in the cached table)
        self.stale_cache: dict[str, str] = {}
        self.open_buses = 0  # client D-Bus connections not yet released
        self.connect_calls = 0
        self.daemon_up = daemon_up  # bluetoothd is running (False during bluetoothd_restart)
        self.bluetoothd_restarts = 0
        #: the bus's answer to a call to org.bluez nobody owns (see the module docstring)
        self.unowned_error = "org.freedesktop.DBus.Error.ServiceUnknown"
        self.denied = False  # the D-Bus policy refuses this user
        self.manager_inits = 0  # failed or not: bleak's BlueZManager.async_init calls
        self._managers: "weakref.WeakSet[asyncio.AbstractEventLoop]" = weakref.WeakSet()

    def kill_process(self) -> None:
        """The process that owns every client dies without disconnecting:
        BlueZ keeps the LE links; the client objects are gone (no callbacks)."""
        for p in self.peripherals:
            c = p.client
            if c is not None and c.link_up and not isinstance(c, HeldLink):
                c._bus_open = False  # the kernel closed the dead process's sockets
                self.open_buses -= 1
                c._connected = False
                c._disconnected_callback = None
                p.client = HeldLink(c.encrypted)  # the hat's program keeps streaming, to nobody

    def bluetoothd_crash(self) -> None:
        """bluetoothd dies and restarts: every LE link drops at the kernel;
        clients get no D-Bus signal and still say they are connected."""
        for c in self._cut_links():
            c.encrypted = False
            c.notify_callbacks.clear()  # bleak still says connected

    def bluetoothd_restart(self, down_s: float = 1.0) -> None:
        """A clean restart of bluetoothd (see the module docstring): links
        drop with ``Connected`` False, the objects are removed, and for
        ``down_s`` seconds there is no adapter."""
        self.bluetoothd_restarts += 1
        self.daemon_up = False
        for c in self._cut_links():
            c.lose()  # Connected=False first (flushed before InterfacesRemoved)
        asyncio.get_running_loop().call_later(down_s, self._daemon_back)

    def _cut_links(self) -> list[Any]:
        """Every LE link ends on the hats' side (their programs stop); returns
        the live clients that held one (not the links BlueZ alone held)."""
        clients = []
        for p in self.peripherals:
            c = p.client
            if c is None:
                continue
            p.client = None
            if p._task is not None:
                p._task.cancel()
                p._task = None
            if not isinstance(c, HeldLink):
                clients.append(c)
        return clients

    def _daemon_back(self) -> None:
        self.daemon_up = True  # adapter registered again, bonds reloaded, powered

    def bluetoothd_stop(self) -> None:
        """``systemctl stop bluetooth`` with no link up (for links, see
        ``bluetoothd_restart``): nobody owns org.bluez until ``bluetoothd_start``."""
        self.daemon_up = False

    def bluetoothd_start(self, after_s: float = 0.0) -> None:
        """bluetoothd starts ``after_s`` seconds from now (registers the
        adapter, reloads the bonds, powers on)."""
        if after_s <= 0:
            self._daemon_back()
        else:
            asyncio.get_running_loop().call_later(after_s, self._daemon_back)

    def _manager(self) -> None:
        """bleak 3.1 ``get_global_bluez_manager()``: the first call on an event
        loop (and every call after a failed one) runs ``async_init``."""
        loop = asyncio.get_running_loop()
        if loop in self._managers:
            return
        self.manager_inits += 1
        if self.denied:
            raise BleakDBusError(ACCESS_DENIED, [ACCESS_DENIED_TEXT])
        if not self.daemon_up:
            raise BleakDBusError(self.unowned_error, [UNOWNED_TEXT[self.unowned_error]])
        self._managers.add(loop)

    def _default_adapter(self) -> None:
        """bleak 3.1 ``manager.get_default_adapter()``."""
        if not (self.available and self.daemon_up):
            raise self._no_adapter_error()
        if not self.powered:
            raise BleakBluetoothNotAvailableError(
                "No powered Bluetooth adapters found. Turn on Bluetooth and try again.",
                BleakBluetoothNotAvailableReason.POWERED_OFF,
            )

    def _no_adapter_error(self) -> BleakBluetoothNotAvailableError:
        # bleak 3.1 manager.get_default_adapter with no adapter (none, or
        # InterfacesRemoved took it while bluetoothd restarts)
        return BleakBluetoothNotAvailableError(
            "No Bluetooth adapters found.", BleakBluetoothNotAvailableReason.NO_BLUETOOTH
        )

    def add(self, address: str, name: str | None, **kw: Any) -> FakePeripheral:
        p = FakePeripheral(address.upper(), name, **kw)
        self.peripherals.append(p)
        return p

    def find(self, address: str) -> FakePeripheral | None:
        for p in self.peripherals:
            if p.address == address.upper() and p.advertising:
                return p
        for p in self.peripherals:
            if p.address == address.upper():
                return p
        return None

    def bond(self, p: FakePeripheral) -> None:
        """SMP pairing completed: both sides store keys."""
        p.bonds.add(self.host_address)
        self.host_bonds.add(p.address)
        self.pairings += 1

    def scanner_backend(self) -> type[BaseBleakScanner]:
        radio = self

        class FakeScanner(BaseBleakScanner):
            def __init__(self, detection_callback, service_uuids, scanning_mode="active", **kwargs):
                super().__init__(detection_callback, service_uuids)
                self._task: asyncio.Task | None = None

            async def start(self) -> None:
                radio.scan_attempts += 1
                radio._manager()
                radio._default_adapter()
                if radio.scan_errors:  # e.g. NotReady (BlueZ src/adapter.c start_discovery) in a race
                    raise radio.scan_errors.pop(0)
                radio.scans += 1
                self.seen_devices = {}
                self._task = asyncio.get_running_loop().create_task(self._advertise())

            async def _advertise(self) -> None:
                while True:
                    for p in list(radio.peripherals) if radio.daemon_up else ():
                        if not p.advertising or p.connected:
                            continue
                        adv = AdvertisementData(
                            local_name=p.name,
                            manufacturer_data={},
                            service_data={},
                            service_uuids=[NUS_SERVICE] if p.nus else [],
                            tx_power=None,
                            rssi=p.rssi,
                            platform_data=(),
                        )
                        if not self.is_allowed_uuid(adv.service_uuids):
                            continue
                        if radio.needs_service_filter and not self._service_uuids:
                            continue
                        dev = self.create_or_update_device(p.address, p.address, p.name, {"fake": True}, adv)
                        self.call_detection_callbacks(dev, adv)
                    await asyncio.sleep(radio.interval_s)

            async def stop(self) -> None:
                if self._task is not None:
                    self._task.cancel()
                    try:
                        await self._task
                    except asyncio.CancelledError:
                        pass
                    self._task = None

        return FakeScanner

    def client_backend(self) -> type[BaseBleakClient]:
        radio = self

        class FakeClient(BaseBleakClient):
            def __init__(self, address_or_ble_device, **kwargs):
                super().__init__(
                    address_or_ble_device,
                    disconnected_callback=kwargs.get("disconnected_callback"),
                    timeout=kwargs.get("timeout", 10.0),
                )
                self._connected = False
                self._bus_open = False
                self.encrypted = False
                self.notify_callbacks: dict[int, Callable[[bytearray], None]] = {}
                self.peripheral: FakePeripheral | None = None

            @property
            def link_up(self) -> bool:
                """The LE link this client made is up (the peripheral's view)."""
                p = self.peripheral
                return self._connected and p is not None and p.client is self

            @property
            def name(self) -> str:
                return self.peripheral.name if self.peripheral else ""

            @property
            def mtu_size(self) -> int:
                return 23

            async def connect(self, pair: bool, **kwargs: Any) -> None:
                if self._bus_open:
                    raise BleakError("Client is already connected")
                radio.connect_calls += 1
                radio._manager()
                if not radio.daemon_up:  # no Device1 object until the new daemon has it
                    raise BleakDeviceNotFoundError(self.address, f"Device with address {self.address} was not found.")
                p = radio.find(self.address)
                held = p is not None and isinstance(p.client, HeldLink)
                if p is None or (not held and (not p.advertising or p.connected)):
                    raise BleakDeviceNotFoundError(self.address, f"Device with address {self.address} was not found.")
                radio.open_buses += 1  # a private D-Bus connection per client
                self._bus_open = True
                try:
                    await self._connect(p, held, pair)
                except BaseException:
                    if not self._connected:  # bleak disconnects the bus when connect fails
                        self._bus_open = False
                        radio.open_buses -= 1
                    raise

            async def _connect(self, p: FakePeripheral, held: bool, pair: bool) -> None:
                await asyncio.sleep(0)
                if held:
                    # bleak 3.1: manager.is_connected → skip Device1.Connect, adopt the link
                    encrypted = p.client.encrypted
                    self._attach(p)
                    self.encrypted = encrypted
                    return
                if p.connect_errors:
                    e = p.connect_errors.pop(0)
                    if isinstance(e, BleakDBusError) and "le-connection-abort-by-local" in e.args[1:]:
                        # bleak retries this itself until its timeout
                        await asyncio.sleep(self._timeout)
                        raise asyncio.TimeoutError()
                    raise e
                if radio.connect_latency_s:
                    # bleak wraps the whole connect in async_timeout(timeout)
                    if radio.connect_latency_s > self._timeout:
                        await asyncio.sleep(self._timeout)
                        raise asyncio.TimeoutError()
                    await asyncio.sleep(radio.connect_latency_s)
                if not p.advertising or p.connected:
                    raise BleakDeviceNotFoundError(self.address, f"Device with address {self.address} was not found.")
                if p.address in radio.host_bonds and radio.host_address not in p.bonds:
                    # The host encrypts with its stored key while connecting;
                    # the hat has no key for it, so encryption fails and the
                    # link drops; bleak retries until its timeout (see above).
                    await asyncio.sleep(self._timeout)
                    raise asyncio.TimeoutError()
                self._attach(p)
                # a bonded pair encrypts on connect (BlueZ: BT_IO_SEC_MEDIUM)
                self.encrypted = p.address in radio.host_bonds
                if pair and not self.encrypted:
                    await self.pair()

            def _attach(self, p: FakePeripheral) -> None:
                services = BleakGATTServiceCollection()
                stale = radio.stale_cache.get(p.address) if p.address in radio.host_bonds else None
                if p.nus and stale != "missing":
                    svc = BleakGATTService(None, 0x000C, NUS_SERVICE)
                    services.add_service(svc)
                    services.add_characteristic(
                        BleakGATTCharacteristic(None, TX_HANDLE, NUS_TX, ["notify"], lambda: 20, svc)
                    )
                    services.add_characteristic(
                        BleakGATTCharacteristic(
                            None, RX_HANDLE, NUS_RX, ["write", "write-without-response"], lambda: 20, svc
                        )
                    )
                self.services = services
                self.stale = stale == "moved"
                self.peripheral = p
                p.client = self
                p.connects += 1
                self._connected = True
                if p.program is not None and (p._task is None or p._task.done()):
                    # The hat's firmware streams from the moment a central is
                    # connected: MicroPython's gatts_notify sends whether or not
                    # the central wrote the CCCD, and bleak drops values of a
                    # characteristic with no start_notify callback
                    # (bluezdbus/client.py on_value_changed).  A secure hat
                    # still withholds everything until the link is encrypted.
                    p._task = asyncio.get_running_loop().create_task(p.program(p))

            def _stop_program(self) -> None:
                p = self.peripheral
                if p is not None and p._task is not None:
                    p._task.cancel()
                    p._task = None

            def lose(self) -> None:
                """The link dropped (Connected=False): callback fires, the bus stays open."""
                self._stop_program()
                was = self._connected
                self._connected = False
                self.encrypted = False
                self.notify_callbacks.clear()
                if was and self._disconnected_callback is not None:
                    self._disconnected_callback()

            async def disconnect(self) -> None:
                if not self._bus_open:
                    return  # bleak: "already disconnected"
                await asyncio.sleep(0)  # a D-Bus round trip
                p = self.peripheral
                crashed = self._connected and p is not None and p.client is not self
                if p is not None and p.client is self:
                    p.client = None
                self.lose()  # Connected=False (or bleak's teardown) fires the callback once
                self._bus_open = False
                radio.open_buses -= 1
                if crashed:  # the restarted bluetoothd has no such device object yet
                    raise BleakDBusError("org.freedesktop.DBus.Error.UnknownObject",
                                         ["Method \"Disconnect\" with signature \"\" on interface "
                                          "\"org.bluez.Device1\" doesn't exist"])
                if p is not None and p.disconnect_error is not None:
                    raise p.disconnect_error

            def _smp_pair(self, p: FakePeripheral) -> str:
                """Run SMP pairing with ``p``: "bonded", or how the hat refused
                ("drop": the host keeps keys and the link drops right after;
                "smp"; "disconnect": the link drops, no keys)."""
                if p.pairing_window:
                    radio.bond(p)
                    self.encrypted = True
                    return "bonded"
                if p.refuse == "drop":
                    # the host finished pairing and keeps the keys; the hat's
                    # firmware judges the link refused (it sends and accepts
                    # nothing on it) and disconnects
                    radio.host_bonds.add(p.address)
                    asyncio.get_running_loop().call_soon(self._dropped_by_hat, p)
                    return "drop"
                if p.refuse == "disconnect":
                    p.drop_link()
                    return "disconnect"
                return "smp"

            def _dropped_by_hat(self, p: FakePeripheral) -> None:
                if p.client is self:
                    p.drop_link()

            async def pair(self, *args: Any, **kwargs: Any) -> None:
                if radio.platform == "macos":
                    raise NotImplementedError("Pairing is not available in Core Bluetooth.")
                if not self._connected:
                    await self.connect(pair=False)
                p = self.peripheral
                assert p is not None
                if p.address in radio.host_bonds:
                    return  # BlueZ already has it paired: bleak returns at once
                await asyncio.sleep(0)
                outcome = self._smp_pair(p)
                if outcome in ("bonded", "drop"):
                    return  # "drop": Pair succeeded; the hat drops the link next
                if outcome == "disconnect":
                    raise BleakDBusError("org.bluez.Error.AuthenticationCanceled", ["Authentication Canceled"])
                raise BleakDBusError("org.bluez.Error.AuthenticationFailed", ["Authentication Failed"])

            async def unpair(self) -> None:
                if radio.platform == "macos":
                    raise NotImplementedError("Pairing is not available in Core Bluetooth.")
                addr = self.address.upper()
                known = addr in radio.host_bonds or any(
                    q.address == addr and q.advertising for q in radio.peripherals
                )
                if not known:
                    raise BleakDeviceNotFoundError(addr, f"Device with address {addr} was not found.")
                radio.host_bonds.discard(addr)
                p = self.peripheral
                if self._connected and p is not None:
                    p.drop_link()

            @property
            def is_connected(self) -> bool:
                return self._connected

            async def read_gatt_char(self, characteristic, **kwargs):
                raise NotImplementedError

            async def read_gatt_descriptor(self, descriptor, **kwargs):
                raise NotImplementedError

            async def write_gatt_char(self, characteristic, data, response) -> None:
                if not self._connected:
                    raise BleakError("Not connected")
                assert characteristic.uuid == NUS_RX
                p = self.peripheral
                assert p is not None
                await asyncio.sleep(0)
                if p.client is not self:
                    # bluetoothd crashed: the D-Bus call gets no answer (the
                    # daemon that owned the object is gone)
                    raise BleakDBusError("org.freedesktop.DBus.Error.ServiceUnknown",
                                         ["The name org.bluez was not provided by any .service files"])
                if self.stale:
                    raise BleakDBusError("org.bluez.Error.Failed", ["Operation failed with ATT error: 0x01"])
                if not self._connected:
                    if radio.platform == "macos":
                        raise BleakError("disconnected")
                    raise BleakDBusError("org.bluez.Error.Failed", ["Not connected"])
                if p.secure and not self.encrypted:
                    if not response:
                        p.dropped_writes += 1  # a Write Command gets no error back
                        return
                    code = (
                        ATT_INSUFFICIENT_ENCRYPTION
                        if radio.host_address in p.bonds
                        else ATT_INSUFFICIENT_AUTHENTICATION
                    )
                    # the host stack raises security and retries once: with
                    # no key of its own it pairs, which the hat allows only
                    # in its window
                    outcome = self._smp_pair(p)
                    if outcome in ("drop", "disconnect"):
                        p.refused_writes += 1
                        if outcome == "drop":
                            await asyncio.sleep(0)  # the hat drops the link while the write waits
                        if radio.platform == "macos":  # corebluetooth/client.py fails pending futures so
                            raise BleakError("disconnected")
                        raise BleakDBusError("org.bluez.Error.Failed", ["Operation failed"])
                    if outcome == "smp":
                        p.refused_writes += 1
                        if radio.platform == "macos":
                            raise BleakGATTProtocolError(code)
                        raise BleakDBusError("org.bluez.Error.NotPermitted", ["Not paired"])
                p.received.append(bytes(data))
                if data == b"unpair\n" and p.secure:  # firmware main.py unpair(): forget every bond
                    n = len(p.bonds)
                    p.bonds.clear()
                    p.notify(encode(Reply(b"ok unpaired %d" % n, False)))
                    asyncio.get_running_loop().call_soon(self._dropped_by_hat, p)
                    return
                if p.on_write is not None:
                    p.on_write(bytes(data))
                answer = p.replies.get(bytes(data))
                if answer is not None:
                    p.notify(encode(Reply(answer, False)))

            async def write_gatt_descriptor(self, descriptor, data) -> None:
                raise NotImplementedError

            async def start_notify(self, characteristic, callback, **kwargs) -> None:
                if not self._connected:
                    raise BleakError("Not connected")
                await asyncio.sleep(0)
                if self.stale:  # the CCCD write goes to a handle that moved
                    raise BleakDBusError("org.bluez.Error.Failed", ["Operation failed with ATT error: 0x01"])
                self.notify_callbacks[characteristic.handle] = callback

            async def stop_notify(self, characteristic) -> None:
                self.notify_callbacks.pop(characteristic.handle, None)

        return FakeClient

    def adapter_backend(self) -> type[BaseBleakAdapter]:
        """bleak 3.1 ``BaseBleakAdapter``: lists devices connected at the OS level
        (bluezdbus/adapter.py: Alias equal to the dashed address means no name)."""
        radio = self

        class FakeAdapter(BaseBleakAdapter):
            @classmethod
            async def get(cls, **kwargs: Any) -> "FakeAdapter":
                radio._manager()
                radio._default_adapter()
                return cls()

            async def get_connected_devices(self, service_uuids: frozenset[str]) -> list[BLEDevice]:
                out = []
                for p in radio.peripherals:
                    if not p.connected:
                        continue
                    uuids = {NUS_SERVICE, "00001801-0000-1000-8000-00805f9b34fb"} if p.nus else {
                        "00001801-0000-1000-8000-00805f9b34fb"}
                    if not uuids & set(service_uuids):
                        continue
                    out.append(BLEDevice(p.address, p.name, {"path": "/org/bluez/hci0/dev_" + p.address.replace(":", "_")}))
                return out

        return FakeAdapter

    def options(self, **extra: Any) -> dict[str, Any]:
        """Keyword options for hatlink.open / aopen that put this radio under bleak."""
        return {"backend": self.client_backend(), "scanner_backend": self.scanner_backend(),
                "adapter_backend": self.adapter_backend(), **extra}
