"""``ble:<name|address>``: a hat over Bluetooth LE (Nordic UART Service), via bleak.

Connecting scans for the hat (fresh on every reconnect; BlueZ often needs
it), connects with :class:`bleak.BleakClient`, subscribes to the NUS TX
characteristic and checks that the link is secure before any frame is
delivered.  Each notification becomes one :class:`Chunk`; the link's stream
decoder copes with frames split across or merged into notifications.  A
disconnect callback from bleak ends the chunk stream with :class:`LinkLost`,
and the link reconnects.

Trust (see :mod:`hatlink.userconfig` and :mod:`hatlink.link.pairing`):

* ``ble:NAME`` connects only to the identity recorded by ``hatlink pair
  NAME``; any other device advertising the same name is refused.  A hat
  this computer has not paired with is refused before any connection is
  made, unless the URL says ``any=1`` (CLI: ``--any``), which accepts an
  unpaired hat with a warning (two devices with the name are still an
  error).  ``ble:ADDRESS`` is trusted only if that address was paired.
* The link must be encrypted.  The hatlink firmware refuses RX writes on an
  unencrypted link and sends nothing before the link is encrypted, so after
  subscribing the transport writes ``ping`` *with response* and waits for
  the hat's answer: an ATT security error (BlueZ: ``NotPermitted`` "Not
  paired"; elsewhere ATT 0x05/0x0C/0x0F) or silence raise
  :class:`LinkError` saying how to pair.  On BlueZ a paired device is
  encrypted while connecting (``device_connect_le`` asks for medium
  security), so a device that copies a paired hat's address but lacks its
  key cannot complete a connection.

BlueZ realities (docs/link.md, "BLE on a real BlueZ"):

* Only "not available" / "not ready" errors (bleak's
  ``BleakBluetoothNotAvailableError``, ``org.bluez.Error.NotReady``, no D-Bus
  socket, bluetoothd not on the bus) are adapter trouble; every other
  BlueZ error (``InProgress``, ``Failed`` …) is a link error and is retried.
  Adapter trouble comes in kinds (:func:`adapter_trouble`): "missing" (no
  adapter yet, bluetoothd not running or restarting: right after boot or
  during ``systemctl restart bluetooth``) is waited for, with progress logged,
  for up to ``adapter_wait`` seconds (default :data:`ADAPTER_WAIT_S`) before
  :class:`NoAdapterError`; "off" (powered off, rfkill), "denied" (D-Bus
  policy, macOS privacy) and "unsupported" fail at once with their own advice
  (except that an adapter found switched off right after it appeared during
  such a wait is waited for too: bluetoothd powers it on as it starts).
* A process killed without ``disconnect()`` leaves BlueZ holding the
  connection, and a connected hat does not advertise: before scanning, the
  devices BlueZ already has connected are checked (bleak 3.1
  ``BleakAdapter.get_connected_devices``) and a trusted hat among them is
  used as it is.
* A stale GATT cache (new firmware moved the handles) is reported with the
  ``bluetoothctl remove`` to run, not retried.
* Connecting gives up after ``attempts`` identical failures in a row or
  ``deadline`` seconds without success, with the reason.
* ``close()`` always calls ``disconnect()`` (it also releases bleak's D-Bus
  connection after a drop).
* A stall watchdog: no notification for ``stall`` seconds (default 1) on a
  link that says it is connected ends it as lost, and the link reconnects.

Tests pass ``backend=`` / ``scanner_backend=`` / ``adapter_backend=`` (bleak
backend classes), so the real bleak client, scanner and adapter code runs
over a fake radio.
"""

from __future__ import annotations

import asyncio
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, AsyncIterator, ClassVar, Mapping

from ..errors import LinkError
from ..userconfig import identity_kind, normalise_address
from .backoff import Backoff
from .base import Chunk, LinkLost, OptionParser, Transport, now_s, parse_bool
from .ble_security import (
    HatDroppedLink,
    dropped_error,
    forget_refused_keys,
    insufficient_security,
    not_encrypted_error,
    open_session,
    pair_hint,
)

if TYPE_CHECKING:
    from ..userconfig import PairedHat

log = logging.getLogger(__name__)

NUS_SERVICE = "6e400001-b5a3-f393-e0a9-e50e24dcca9e"
NUS_RX = "6e400002-b5a3-f393-e0a9-e50e24dcca9e"  #: host → hat (write)
NUS_TX = "6e400003-b5a3-f393-e0a9-e50e24dcca9e"  #: hat → host (notify)
NAME_PREFIX = "HAT-"
WRITE_CHUNK = 20  #: bytes per RX write at the default ATT MTU of 23

#: Bleak backend classes used when none is passed (None: bleak picks the
#: platform's).  Tests of the command line put a fake radio here.
DEFAULT_CLIENT_BACKEND: Any = None
DEFAULT_SCANNER_BACKEND: Any = None
DEFAULT_ADAPTER_BACKEND: Any = None

#: The operating system (``sys.platform``); tests of macOS behaviour set "darwin".
PLATFORM: str = sys.platform


def on_macos() -> bool:
    """True on macOS (CoreBluetooth: per-computer device UUIDs, no addresses)."""
    return PLATFORM == "darwin"


#: The D-Bus answers when nobody owns ``org.bluez`` (bluetoothd not running,
#: or not yet): bleak 3.1 ``bluezdbus/manager.py`` ``async_init`` calls
#: ``GetManagedObjects`` on org.bluez and ``assert_reply`` raises the bus's
#: error as a ``BleakDBusError``: dbus-daemon's ServiceUnknown "The name
#: org.bluez was not provided by any .service files", dbus-broker's
#: NameHasNoOwner "Could not activate remote peer 'org.bluez': activation
#: request failed: unknown unit".
DAEMON_GONE_DBUS_ERRORS = frozenset({
    "org.freedesktop.DBus.Error.ServiceUnknown",
    "org.freedesktop.DBus.Error.NameHasNoOwner",
})
#: The bus refusing this user (the policy in /etc/dbus-1/system.d/bluetooth.conf).
ACCESS_DENIED_DBUS_ERROR = "org.freedesktop.DBus.Error.AccessDenied"
#: Seconds a connection waits for a Bluetooth adapter that is not there yet
#: (bluetoothd starting after boot or restarting) before giving up: a boot
#: takes a few seconds to bring up bluetoothd and the adapter, a restart about one.
ADAPTER_WAIT_S = 30.0
#: ATT error codes that mean a cached handle points at nothing (Invalid Handle,
#: Attribute Not Found): BlueZ reports them as "Operation failed with ATT error: 0x.."
STALE_ATT_CODES = frozenset({0x01, 0x0A})

def is_address(text: str) -> bool:
    """True for a BLE MAC (``AA:BB:..``) or a macOS device UUID."""
    return identity_kind(text) is not None


@dataclass
class SeenDevice:
    """A device seen while scanning."""

    address: str
    name: str | None
    rssi: int | None = None
    nus: bool = False  #: advertises the Nordic UART service
    device: Any = field(default=None, repr=False, compare=False)  #: bleak BLEDevice

    @property
    def looks_like_hat(self) -> bool:
        return self.nus or bool(self.name and self.name.startswith(NAME_PREFIX))

    def describe(self) -> str:
        rssi = "" if self.rssi is None else f", {self.rssi} dBm"
        return f"{self.name or '?'} ({self.address}{rssi})"


class NoAdapterError(LinkError):
    """No usable Bluetooth adapter; ``kind`` says why (see :func:`adapter_trouble`):
    "missing" (transient: it may still come), "off", "denied" or "unsupported"."""

    def __init__(self, message: str, kind: str, detail: str) -> None:
        super().__init__(message)
        self.kind = kind
        self.detail = detail  #: the underlying error, "Type: text"
        self.why = ""  #: a short guess at the cause of a missing adapter, for progress messages


def _detail(e: BaseException) -> str:
    """"Type: text" of an error (bleak's not-available error: its message, not its args)."""
    from bleak.exc import BleakBluetoothNotAvailableError

    text = e.args[0] if isinstance(e, BleakBluetoothNotAvailableError) and e.args else str(e)
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def adapter_trouble(e: BaseException) -> str | None:
    """What ``e`` says about the Bluetooth adapter, or None if it is not adapter trouble.

    * "missing": no adapter (yet), no BlueZ on the bus, no D-Bus socket (yet):
      bleak's ``NO_BLUETOOTH`` / ``UNKNOWN`` reasons ("No Bluetooth adapters
      found.", ``get_default_adapter``), :data:`DAEMON_GONE_DBUS_ERRORS`, no
      D-Bus socket (``FileNotFoundError`` …).  Transient after boot or while
      bluetoothd restarts.
    * "off": bleak's ``POWERED_OFF`` ("No powered Bluetooth adapters found.")
      or BlueZ ``org.bluez.Error.NotReady`` ("Resource Not Ready", the adapter
      powered off between bleak's check and ``StartDiscovery``).
    * "denied": bleak's ``DENIED_BY_*`` reasons (a D-Bus ``AuthError``, macOS
      privacy settings), the bus's ``AccessDenied``, ``PermissionError``.
    * "unsupported": ``NO_BLE_CENTRAL_ROLE`` (a classic-only adapter), no bleak backend.

    ``org.bluez.Error.InProgress``, ``Failed`` and the rest are link errors
    (every BlueZ error name contains "bluez", so the name alone says nothing).
    """
    from bleak.exc import BleakBluetoothNotAvailableError, BleakBluetoothNotAvailableReason as Why

    if isinstance(e, BleakBluetoothNotAvailableError):
        reason = e.args[1] if len(e.args) > 1 else None
        if reason is Why.POWERED_OFF:
            return "off"
        if reason in (Why.DENIED_BY_USER, Why.DENIED_BY_SYSTEM, Why.DENIED_BY_UNKNOWN):
            return "denied"
        if reason is Why.NO_BLE_CENTRAL_ROLE:
            return "unsupported"
        return "missing"
    name = getattr(e, "dbus_error", None)
    if isinstance(name, str):
        if name in DAEMON_GONE_DBUS_ERRORS:
            return "missing"
        if name == "org.bluez.Error.NotReady":  # bleak defs.BLUEZ_ERROR_NOT_READY; BlueZ src/adapter.c: powered off
            return "off"
        if name == ACCESS_DENIED_DBUS_ERROR:
            return "denied"
    if isinstance(e, PermissionError):
        return "denied"
    if isinstance(e, (FileNotFoundError, ConnectionRefusedError, ConnectionResetError)):
        return "missing"  # no D-Bus system bus socket (yet): dbus-fast MessageBus() / connect()
    if isinstance(e, ImportError):
        return "unsupported"
    text = str(e).lower()
    if "not ready" in text or "notready" in text:
        return "off"
    if "not available" in text or "no bluetooth adapter" in text:
        return "missing"
    return None


def _no_adapter(e: BaseException) -> NoAdapterError:
    """The error for adapter trouble ``e`` (of :func:`adapter_trouble`'s kind)."""
    err = no_adapter_error(adapter_trouble(e) or "missing", _detail(e))
    err.why = _why_missing(e)
    return err


def _why_missing(e: BaseException) -> str:
    """A short guess at why the adapter is missing, for the progress messages."""
    if getattr(e, "dbus_error", None) in DAEMON_GONE_DBUS_ERRORS:
        return "bluetoothd not running?"
    if isinstance(e, OSError):
        return "no D-Bus system bus yet?"
    return "bluetoothd starting or restarting, or the adapter not plugged in?"


def _seconds(s: float) -> str:
    """Seconds for a message: 0.5, 1, 30 (tenths below 10 s)."""
    return f"{s:.1f}".rstrip("0").rstrip(".") if s < 10 else f"{s:.0f}"


def no_adapter_error(kind: str, detail: str, waited_s: float | None = None) -> NoAdapterError:
    """The :class:`NoAdapterError` for ``kind`` (see :func:`adapter_trouble`), saying
    what to do; ``waited_s``: how long the link waited for an adapter first."""
    within = "" if waited_s is None else f" after {_seconds(waited_s)} s of waiting"
    if kind == "off":
        msg = (f"no usable Bluetooth adapter: it is switched off{within} ({detail}); switch Bluetooth on "
               + ("(System Settings > Bluetooth)" if on_macos() else
                  "(`bluetoothctl power on`; if it says blocked, `rfkill unblock bluetooth` first)")
               + " and start again, or use serial:PORT")
    elif kind == "denied":
        msg = (f"this program may not use Bluetooth ({detail}); "
               + ("allow the terminal (or Python) under System Settings > Privacy & Security > Bluetooth"
                  if on_macos() else
                  "BlueZ's D-Bus policy refused this user: add it to the bluetooth group (`sudo usermod -aG "
                  "bluetooth $USER`, then log in again) or ask the administrator")
               + ", or use serial:PORT")
    elif kind == "unsupported":
        msg = (f"no usable Bluetooth adapter ({detail}): hatlink needs a Bluetooth LE (4.0 or later) adapter "
               "that can act as a central; plug one in, or use serial:PORT")
    else:
        msg = (f"no Bluetooth adapter is available{within} ({detail}); check that BlueZ is running "
               "(`systemctl status bluetooth`; start it with `sudo systemctl start bluetooth`) and that "
               "`bluetoothctl list` shows the adapter (plugged in, not blocked), or use serial:PORT")
    return NoAdapterError(msg, kind, detail)


def _bleak_errors() -> tuple[type[BaseException], ...]:
    from bleak.exc import BleakBluetoothNotAvailableError

    return (BleakBluetoothNotAvailableError,)


def means_no_adapter(e: BaseException) -> bool:
    """True if ``e`` says there is no usable Bluetooth adapter (or no BlueZ):
    :func:`adapter_trouble` finds a kind."""
    return adapter_trouble(e) is not None


def att_error_code(e: BaseException) -> int | None:
    """The ATT error code in a BlueZ "Operation failed with ATT error: 0x01"
    (or bleak's ``BleakGATTProtocolError``), else None."""
    code = getattr(e, "code", None)
    if isinstance(code, int):
        return code
    text = str(e)
    mark = "ATT error: 0x"
    i = text.find(mark)
    if i < 0:
        return None
    digits = text[i + len(mark) : i + len(mark) + 2]
    try:
        return int(digits, 16)
    except ValueError:
        return None


#: Where BlueZ keeps its state: ``<adapter address>/cache/<device address>``
#: holds a device's cached GATT table (BlueZ ``src/device.c`` store_gatt_db).
BLUEZ_STATE_DIR = "/var/lib/bluetooth"


def gatt_cache_files(address: str) -> list[str]:
    """Existing BlueZ GATT cache files for ``address`` (readable directories only)."""
    import glob
    import os

    return sorted(glob.glob(os.path.join(BLUEZ_STATE_DIR, "*", "cache", address.upper())))


def stale_cache_error(what: str, address: str, name: str, detail: str) -> LinkError:
    """The error for a GATT table BlueZ cached before the hat's firmware changed."""
    files = gatt_cache_files(address)
    where = (" or ".join(files) if files else
             f"{BLUEZ_STATE_DIR}/ADAPTER/cache/{address} (ADAPTER: this computer's adapter address, "
             "`bluetoothctl list`)")
    return LinkError(
        f"{what}: BlueZ's cached GATT table for it looks stale ({detail}); new hat firmware moves the "
        f"handles. Run `bluetoothctl remove {address}` and pair again ({pair_hint(name)}). If that is not "
        f"enough, stop bluetoothd (sudo systemctl stop bluetooth), delete "
        f"{where} and start it again"
    )


class _ConnectFailed(LinkLost):
    """A connection attempt failed for a transient reason; ``cause`` is what
    identical failures have in common (the error without the RSSI or time)."""

    def __init__(self, message: str, cause: str) -> None:
        super().__init__(message)
        self.cause = cause


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise ValueError("give a whole number of 1 or more")
    return v


class Scan:
    """Collects advertisements while a bleak scanner runs."""

    def __init__(self) -> None:
        self.seen: dict[str, SeenDevice] = {}
        self.changed = asyncio.Event()

    def on_advertisement(self, device: Any, adv: Any) -> None:
        name = adv.local_name or device.name
        uuids = [u.lower() for u in (adv.service_uuids or [])]
        addr = device.address.upper()
        old = self.seen.get(addr)
        self.seen[addr] = SeenDevice(
            addr, name or (old.name if old else None), adv.rssi, NUS_SERVICE in uuids or (old.nus if old else False),
            device,
        )
        self.changed.set()

    def named(self, name: str) -> list[SeenDevice]:
        return [d for d in self.seen.values() if d.name == name]

    def hats(self) -> list[SeenDevice]:
        return sorted((d for d in self.seen.values() if d.looks_like_hat), key=lambda d: (d.name or "", d.address))


async def scan(
    timeout_s: float = 5.0, *, scanner_backend: Any = None, until: Any = None, scan: Scan | None = None
) -> Scan:
    """Scan for ``timeout_s`` seconds (or until ``until(scan)`` is true).

    Raises :class:`NoAdapterError` (a :class:`LinkError`) at once when no
    usable Bluetooth adapter is available; it does not wait for one.
    """
    from bleak import BleakScanner

    result = scan or Scan()
    if scanner_backend is None:
        scanner_backend = DEFAULT_SCANNER_BACKEND
    try:
        # Some macOS versions report nothing to a scan without a service filter
        # (bleak's CoreBluetooth notes); there, scan for the Nordic UART service.
        uuids = [NUS_SERVICE] if on_macos() else None
        scanner = BleakScanner(detection_callback=result.on_advertisement, service_uuids=uuids,
                               backend=scanner_backend)
        await scanner.start()
    except Exception as e:  # bleak's not-available error; no D-Bus socket / no BlueZ; InProgress …
        if means_no_adapter(e):
            raise _no_adapter(e) from None
        raise LinkLost(f"starting a Bluetooth scan failed ({type(e).__name__}: {e})") from None
    try:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while True:
            if until is not None and until(result):
                break
            left = end - loop.time()
            if left <= 0:
                break
            result.changed.clear()
            try:
                await asyncio.wait_for(result.changed.wait(), left)
            except asyncio.TimeoutError:
                break
    finally:
        try:
            await scanner.stop()
        except Exception as e:  # pragma: no cover - stopping must not hide the result
            log.debug("stopping the scanner: %s", e)
    return result


class BleTransport(Transport):
    """A hat over BLE (Nordic UART Service), paired and encrypted unless ``any``."""

    scheme: ClassVar[str] = "ble"
    options: ClassVar[Mapping[str, OptionParser]] = {
        "timeout": float,  # scan seconds
        "settle": float,  # extra scan seconds to spot a same-name twin (unpaired names with any=1)
        "any": parse_bool,  # accept a hat this computer has not paired with (default False)
        "verify_timeout": float,  # seconds to wait for the hat's answer after connecting
        "backend": str,  # keyword-only in practice: a bleak BaseBleakClient subclass
        "scanner_backend": str,  # keyword-only in practice: a bleak BaseBleakScanner subclass
        "adapter_backend": str,  # keyword-only in practice: a bleak BaseBleakAdapter subclass
        "connect_timeout": float,  # seconds bleak may take for one connection attempt
        "attempts": _positive_int,  # give up after this many identical failures in a row
        "deadline": float,  # give up after this many seconds of failed attempts (inf: never)
        "stall": float,  # seconds without a notification that end a "connected" link (0: off)
        "adapter_wait": float,  # seconds to wait for a missing adapter / bluetoothd (0: none, inf: forever)
    }
    defaults: ClassVar[Mapping[str, Any]] = {
        "timeout": 10.0,
        "settle": 1.0,
        "any": False,
        "verify_timeout": 3.0,
        "backend": None,
        "scanner_backend": None,
        "adapter_backend": None,
        "connect_timeout": 20.0,
        "attempts": 5,
        "deadline": 60.0,
        "stall": 1.0,
        "adapter_wait": ADAPTER_WAIT_S,
    }

    def __init__(self, target: str, **options: Any) -> None:
        super().__init__(target, **options)
        if not target:
            raise LinkError("ble: needs a hat name or address, e.g. ble:HAT-1A2B (see `hatlink scan`)")
        for key in ("backend", "scanner_backend", "adapter_backend"):
            if isinstance(self.opts[key], str):
                raise LinkError(f"the {key} option of ble: takes a bleak backend class, not text")
        if not self.opts["verify_timeout"] > 0:
            raise LinkError("the verify_timeout option of ble: must be a number of seconds > 0")
        if not self.opts["deadline"] > 0:
            raise LinkError("the deadline option of ble: must be a number of seconds > 0 (inf: never give up)")
        if not (self.opts["stall"] >= 0 and math.isfinite(self.opts["stall"])):
            raise LinkError("the stall option of ble: must be a number of seconds >= 0 (0 switches the watchdog off)")
        wait = self.opts["adapter_wait"]
        if not (isinstance(wait, (int, float)) and wait >= 0):
            raise LinkError("the adapter_wait option of ble: must be a number of seconds >= 0 (0: do not wait, "
                            "inf: wait for ever)")
        if not (isinstance(self.opts["attempts"], int) and self.opts["attempts"] >= 1):
            raise LinkError("the attempts option of ble: must be a whole number of 1 or more")
        self._streak_cause: str | None = None
        self._streak = 0
        self._failing_since: float | None = None
        self._client: Any = None
        self._queue: asyncio.Queue[Chunk | None] | None = None
        self._pending: list[Chunk] = []
        self._entry: PairedHat | None = None
        self._warned_unpaired = False

    # -- trust --
    def trusted(self) -> "PairedHat | None":
        """The user-config entry this link may connect to.

        Returns the paired entry; with ``any``, also an old address-only pin
        or None (no entry).  Raises :class:`LinkError` (before any radio
        traffic) for a hat this computer has not paired with.
        """
        from .. import userconfig

        target = self.target
        entry = userconfig.hat_at(target) if is_address(target) else userconfig.hat(target)
        if entry is not None and entry.paired:
            return entry
        if self.opts["any"]:
            return entry
        unpaired = (
            f"connect to an unpaired hat anyway with ble:{target}?any=1 (CLI: --any); its frames are then "
            "not protected against a device that copies its name"
        )
        if is_address(target):
            addr = normalise_address(target)
            raise LinkError(
                f"this computer has not paired with a hat at {addr}. Pair it with "
                f"`hatlink pair NAME --address {addr}` (NAME as `hatlink scan` lists it), or {unpaired}"
            )
        if entry is not None:
            raise LinkError(
                f"{target} is pinned to {entry.address} but was never paired (an address pin from an older "
                f"hatlink). To pair it, {pair_hint(target)}. Or {unpaired}"
            )
        raise LinkError(f"this computer has not paired with {target}. To pair it, {pair_hint(target)}. Or {unpaired}")

    # -- finding the device --
    async def find(self) -> SeenDevice:
        """Scan for the target; raise :class:`LinkError` if it is refused, not found or ambiguous."""
        target = self.target
        if on_macos() and identity_kind(target) == "address":
            raise LinkError(
                f"macOS does not show Bluetooth addresses (it names each device by a UUID of its own), so "
                f"ble:{target} cannot match here; connect with ble:NAME after `hatlink pair NAME` on this Mac"
            )
        entry = self._entry = self.trusted()
        if on_macos() and entry is not None and identity_kind(entry.address) == "address":
            raise LinkError(
                f"{target} is paired under the Bluetooth address {entry.address} (recorded on Linux or Windows?); "
                f"macOS names devices by a per-computer UUID instead, so that pin cannot match here. "
                f"Pair it on this Mac: {pair_hint(target)}"
            )
        held = await self._already_connected(entry)
        if held is not None:
            return held
        timeout = self.opts["timeout"]
        backend = self.opts["scanner_backend"]
        if is_address(target):
            addr = normalise_address(target)
            s = await scan(timeout, scanner_backend=backend, until=lambda s: addr in s.seen)
            if addr in s.seen:
                return s.seen[addr]
            raise self._not_found(s, f"no device with address {addr}")
        if entry is not None:
            pin = entry.address
            s = await scan(timeout, scanner_backend=backend, until=lambda s: pin in s.seen)
            for other in s.named(target):
                if other.address != pin:
                    log.warning(
                        "refusing %s: it advertises %s, which is paired with %s", other.address, target, pin
                    )
            if pin in s.seen:
                return s.seen[pin]
            impostors = [d.address for d in s.named(target)]
            if impostors:
                raise LinkError(
                    f"{target} is paired with {pin}, which was not seen; refused {', '.join(impostors)} "
                    f"advertising the same name. If the hat really changed, {pair_hint(target)}"
                )
            raise self._not_found(s, f"paired hat {target} ({pin}) not found")
        s = await scan(timeout, scanner_backend=backend, until=lambda s: bool(s.named(target)))
        if s.named(target) and self.opts["settle"] > 0:
            await scan(self.opts["settle"], scanner_backend=backend, scan=s,
                       until=lambda s: len(s.named(target)) > 1)
        found = s.named(target)
        if len(found) > 1:
            addrs = ", ".join(d.address for d in found)
            raise LinkError(
                f"{len(found)} devices advertise the name {target} ({addrs}); pair yours with "
                f"`hatlink pair {target} --address ADDRESS` or connect with ble:ADDRESS"
            )
        if not found:
            raise self._not_found(s, f"hat {target} not found")
        return found[0]

    async def _already_connected(self, entry: "PairedHat | None") -> SeenDevice | None:
        """The target if BlueZ already holds a connection to it, else None.

        A process killed without ``disconnect()`` leaves the connection up in
        BlueZ (bleak's bluezdbus/client.py cites bluez issue #89), and a
        connected hat does not advertise, so a scan cannot find it.  bleak 3.1
        ``BleakAdapter.get_connected_devices`` lists such devices without
        scanning; ``BleakClient.connect`` on one adopts the link.  The same
        trust rules apply as for a scan: the paired address, the address
        asked for, or (``any``) the one device with the name.
        """
        try:
            from bleak import BleakAdapter

            adapter = await BleakAdapter.get(backend=self.opts["adapter_backend"] or DEFAULT_ADAPTER_BACKEND)
            devices = await adapter.get_connected_devices([NUS_SERVICE])
        except Exception as e:  # not supported here, or no adapter: the scan will say
            log.debug("listing connected devices: %s: %s", type(e).__name__, e)
            return None
        seen = [SeenDevice(d.address.upper(), d.name, None, True, d) for d in devices]
        if is_address(self.target):
            want = normalise_address(self.target)
            found = [d for d in seen if d.address == want]
        elif entry is not None:
            found = [d for d in seen if d.address == entry.address]
        else:
            found = [d for d in seen if d.name == self.target]
        if len(found) != 1:
            return None
        log.info("%s is still connected to this computer (a process that ended without closing it?); "
                 "using that connection", found[0].describe())
        return found[0]

    def _not_found(self, s: Scan, what: str) -> LinkError:
        hats = s.hats()
        seen = "; ".join(d.describe() for d in hats) if hats else "none"
        others = len(s.seen) - len(hats)
        extra = f" (and {others} other BLE devices)" if others > 0 else ""
        return LinkError(
            f"{what} within {self.opts['timeout']:g} s. Hats seen: {seen}{extra}. "
            "Is the hat switched on and not connected to another computer?"
        )

    # -- Transport --
    #: (first, longest) seconds between attempts while waiting for an adapter
    ADAPTER_POLL_S: ClassVar[tuple[float, float]] = (0.25, 1.0)

    async def connect(self) -> None:
        """Find, connect, subscribe and check the link (see the module docstring).

        While the adapter is missing (bluetoothd not running yet, or
        restarting), attempts repeat with backoff for up to ``adapter_wait``
        seconds, each logged with what it waits for; then
        :class:`NoAdapterError`.  Other adapter trouble (switched off, access
        denied) raises :class:`NoAdapterError` at once.  Transient failures
        raise :class:`LinkLost` (the link retries); after ``attempts``
        identical ones in a row, or ``deadline`` seconds of failures,
        :class:`LinkError` with the reason.  Cancelling it while it waits
        leaves nothing open.
        """
        poll = Backoff(*self.ADAPTER_POLL_S)
        since: float | None = None  # monotonic s when the adapter was first found missing
        self.waiting = None
        try:
            while True:
                try:
                    await self._connect_counted()
                    break
                except NoAdapterError as e:
                    if since is None and e.kind == "missing":
                        since = time.monotonic()
                    delay = self._adapter_retry(e, since, poll.next())
                await asyncio.sleep(delay)
        except asyncio.CancelledError:
            # the link's connect_timeout_s or Ctrl-C: nothing is open, and
            # ``waiting`` still says what the wait was for (the link quotes it)
            raise
        except BaseException:
            self.waiting = None  # the attempt's own error is the news now
            raise
        self.waiting = None

    def _adapter_retry(self, e: NoAdapterError, since: float | None, delay: float) -> float:
        """Seconds to wait before trying again after ``e`` (the adapter missing
        since ``since``, monotonic s), or raise it (or the bound's error) when
        waiting cannot help."""
        if e.kind not in ("missing", "off") or since is None:
            raise e  # switched off (not starting up), denied, unsupported
        limit = self.opts["adapter_wait"]
        waited = time.monotonic() - since
        left = limit - waited
        if left <= 0:
            raise no_adapter_error(e.kind, e.detail, waited if limit > 0 else None) from None
        delay = min(delay, left)
        why = "switched off; bluetoothd powers it on as it starts" if e.kind == "off" else e.why
        self.waiting = f"waiting for the Bluetooth adapter ({why}; {e.detail})"
        log.warning("%s: %s; retrying in %s s (giving up in %s s, adapter_wait=%g)",
                    self.url, self.waiting, _seconds(delay), _seconds(left), limit)
        return delay

    async def _connect_counted(self) -> None:
        """One attempt; counts identical transient failures (``attempts``, ``deadline``)."""
        try:
            await self._connect_attempt()
        except _ConnectFailed as e:
            now = time.monotonic()
            if self._failing_since is None:
                self._failing_since = now
            if e.cause == self._streak_cause:
                self._streak += 1
            else:
                self._streak_cause, self._streak = e.cause, 1
            n, limit = self._streak, self.opts["attempts"]
            if n >= limit:
                raise LinkError(
                    f"{self.url}: gave up: connecting failed {n} times in a row with the same error ({e.cause}). "
                    "Switch the hat off and on, move it closer, or restart Bluetooth (sudo systemctl restart "
                    "bluetooth)"
                ) from None
            if now - self._failing_since >= self.opts["deadline"]:
                raise LinkError(
                    f"{self.url}: no connection within {self.opts['deadline']:g} s of trying (last error: {e}). "
                    "Switch the hat off and on, move it closer, or restart Bluetooth (sudo systemctl restart "
                    "bluetooth)"
                ) from None
            raise
        self._streak_cause, self._streak, self._failing_since = None, 0, None

    async def _connect_attempt(self) -> None:
        from bleak import BleakClient
        from bleak.exc import BleakCharacteristicNotFoundError, BleakError

        try:
            dev = await self.find()
        except LinkLost as e:  # a scan that failed for a transient reason
            raise _ConnectFailed(str(e), str(e)) from None
        entry = self._entry
        paired = entry is not None and entry.paired and entry.address == dev.address
        name = dev.name or (entry.name if entry is not None else None) or self.target
        queue: asyncio.Queue[Chunk | None] = asyncio.Queue()
        loop = asyncio.get_running_loop()

        def on_disconnect(_client: Any) -> None:
            loop.call_soon_threadsafe(queue.put_nowait, None)

        def on_notify(_char: Any, data: bytearray) -> None:
            queue.put_nowait(Chunk(now_s(), bytes(data)))

        client = BleakClient(
            dev.device if dev.device is not None else dev.address,
            disconnected_callback=on_disconnect,
            timeout=self.opts["connect_timeout"],
            backend=self.opts["backend"] or DEFAULT_CLIENT_BACKEND,
        )
        try:
            await client.connect()
        except asyncio.CancelledError:
            await self._drop(client)
            raise
        except Exception as e:
            await self._drop(client)  # bleak keeps nothing after a failed connect; harmless if so
            if means_no_adapter(e):
                raise _no_adapter(e) from None
            cause = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            raise _ConnectFailed(f"connecting to {dev.describe()} failed: {cause}", cause) from None
        what = dev.describe()
        try:
            await client.start_notify(NUS_TX, on_notify)
            pending = await open_session(client, queue, what, name, self.opts["verify_timeout"])
        except BleakCharacteristicNotFoundError:
            await self._drop(client)
            if dev.nus:  # it advertises the service, so the table BlueZ has is not the hat's
                raise stale_cache_error(what, dev.address, name, "no Nordic UART TX characteristic in it") from None
            raise LinkError(
                f"{what} has no Nordic UART TX characteristic ({NUS_TX}); is it a hat running hatlink firmware? "
                f"If it is and its firmware was just updated, run `bluetoothctl remove {dev.address}` "
                "(BlueZ's cached GATT table may be stale) and pair again"
            ) from None
        except HatDroppedLink as e:
            await self._drop(client)
            if paired:
                raise LinkLost(f"{what} dropped the connection while the link was being checked ({e})") from None
            # this computer had no bond (the link was not encrypted while
            # connecting), so any keys now held came from the refused pairing
            await forget_refused_keys(client, what)
            raise dropped_error(what, name, str(e)) from None
        except (BleakError, OSError) as e:
            await self._drop(client)
            if insufficient_security(e):
                raise not_encrypted_error(what, name, f"{type(e).__name__}: {e}") from None
            if att_error_code(e) in STALE_ATT_CODES:
                raise stale_cache_error(what, dev.address, name, f"{type(e).__name__}: {e}") from None
            raise _ConnectFailed(f"subscribing to {what} failed: {e}", f"{type(e).__name__}: {e}") from None
        except BaseException:
            await self._drop(client)
            raise
        if not paired and not self._warned_unpaired:
            self._warned_unpaired = True
            log.warning(
                "connected to %s, which this computer has not paired with (any=1): its frames are not "
                "protected against a device that copies its name; pair it with `hatlink pair %s`",
                what, name,
            )
        self._client = client
        self._queue = queue
        self._pending = pending
        self.device_info = {"name": dev.name, "address": dev.address, "rssi": dev.rssi, "paired": paired}
        log.info("connected to %s%s", what, "" if paired else " (not paired)")

    @staticmethod
    async def _drop(client: Any) -> None:
        try:
            await client.disconnect()
        except Exception as e:  # the original error matters more
            log.debug("disconnecting after a failed connect: %s", e)

    async def chunks(self) -> AsyncIterator[Chunk]:
        queue = self._queue
        if queue is None:
            raise LinkLost(f"{self.url}: not connected")
        pending, self._pending = self._pending, []
        for item in pending:  # received while the link was checked; no await in between
            yield item
        stall = self.opts["stall"]
        while True:
            if stall > 0:
                try:
                    got = await asyncio.wait_for(queue.get(), stall)
                except asyncio.TimeoutError:
                    # bluetoothd crashed or the adapter was pulled: bleak still
                    # says connected, but no PropertiesChanged will ever arrive
                    raise LinkLost(
                        f"{self.url}: no data for {stall:g} s on a link that says it is connected (stalled: "
                        "bluetoothd restarted or the adapter went away?); reconnecting"
                    ) from None
            else:
                got = await queue.get()
            if got is None:
                raise LinkLost(f"{self.url}: disconnected")
            yield got

    async def write(self, data: bytes) -> None:
        from bleak.exc import BleakError

        client = self._client
        if client is None or not client.is_connected:
            raise LinkLost(f"{self.url}: not connected")
        try:
            for i in range(0, len(data), WRITE_CHUNK):
                await client.write_gatt_char(NUS_RX, data[i : i + WRITE_CHUNK], response=False)
        except (BleakError, OSError) as e:
            raise LinkLost(f"{self.url}: write failed: {e}") from None

    async def close(self) -> None:
        client, self._client = self._client, None
        self._queue = None
        self._pending = []
        if client is None:
            return
        # Always: after a drop bleak says "not connected" but still holds this
        # client's D-Bus connection (bluezdbus/client.py _on_disconnected keeps
        # the bus; only disconnect() releases it), and BlueZ may still hold the
        # link.  disconnect() may raise after it has torn down; that is fine.
        try:
            await client.disconnect()
        except Exception as e:
            log.debug("disconnecting %s: %s: %s", self.url, type(e).__name__, e)


def allow_unpaired(url: str) -> str:
    """``url`` with ``any=1`` added: a ``ble:`` link that accepts a hat this
    computer has not paired with (what the CLI's ``--any`` does).

    Raises :class:`LinkError` for other schemes, where ``any`` means nothing.
    """
    return _with_ble_option(url, "any=1", "--any applies to ble: links only (pairing is a Bluetooth matter)")


def with_adapter_wait(url: str, seconds: float) -> str:
    """``url`` with ``adapter_wait=seconds`` added (what the CLI's ``--adapter-wait`` does).

    Raises :class:`LinkError` for other schemes or a value that is not >= 0 seconds.
    """
    waiting = _with_ble_option(url, f"adapter_wait={seconds!r}",
                               "--adapter-wait applies to ble: links only (it waits for a Bluetooth adapter)")
    if not seconds >= 0:
        raise LinkError(f"--adapter-wait {seconds:g}: give a number of seconds >= 0 (0: do not wait, inf: for ever)")
    return waiting


def _with_ble_option(url: str, option: str, only_ble: str) -> str:
    """``url`` with the query ``option`` ("key=value") added; :class:`LinkError`
    ``only_ble`` (what the option is for) when ``url`` is not a ``ble:`` link."""
    scheme = url.split(":", 1)[0].strip().lower() if ":" in url else ""
    if scheme != "ble":
        raise LinkError(f"{only_ble}, not to {url!r}")
    return url + ("&" if "?" in url else "?") + option
