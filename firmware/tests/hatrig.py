# Test rig for the firmware tests: the real firmware (main.Sampler) wired to
# the hardware fakes in firmware/sim/, plus a frame decoder.  By default a
# host central connects at once and bonds (the pairing window is open at
# power-on), as `hatlink pair` then `ble:` would.  Runs under pytest and in
# the MicroPython VM.

import math
import struct
from binascii import crc32

import main
from bonds import BondStore, RamFlash
from bno055_emu import BNO055Emulator
from calib_store import FileStore, MemoryStore
from fake_ble import FakeBLE, FakeCentral
from fake_board import FakeADC, FakeLED, FakeWDT
from fake_clock import FakeClock
from fake_flash import SlowMemoryStore, SlowRamFlash
from fake_i2c import FakeI2C

ORIENTATION = 1
STATUS = 2
REPLY = 3


def head_motion(t):
    """A smooth head trajectory: (yaw, pitch, roll) in degrees."""
    return (
        40.0 * math.sin(0.31 * t) + 10.0 * math.sin(1.7 * t),
        25.0 * math.sin(0.53 * t + 0.4),
        20.0 * math.sin(0.47 * t + 1.1),
    )


def decode(buf):
    """A 20-byte frame -> tuple; raises ValueError if it is not valid.

    orientation: (1, t_ms, seq, qw, qx, qy, qz, calib, flags)
    status:      (2, t_ms, seq, battery_mv, sys, fw, rate, overruns, i2c_errors, drops)
    reply:       (3, text_bytes, more)
    """
    b = bytes(buf)
    if len(b) != 20:
        raise ValueError("length")
    if struct.unpack("<I", b[16:20])[0] != crc32(b[:16]) & 0xFFFFFFFF:
        raise ValueError("crc")
    h = b[0]
    if h == 0x11:
        v = struct.unpack("<IHhhhhBB", b[:16])
        return (ORIENTATION, v[0] >> 8, v[1], v[2], v[3], v[4], v[5], v[6], v[7])
    if h == 0x12:
        v = struct.unpack("<IHHBBBBHH", b[:16])
        return (STATUS, v[0] >> 8, v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8])
    if h == 0x13:
        n = b[1] & 0x0F
        if n > 14:
            raise ValueError("reply length")
        return (REPLY, b[2 : 2 + n], bool(b[1] & 0x80))
    raise ValueError("header")


class Rig:
    """Clock, emulator, bus, radio and the firmware, ready to run.

    keep: keep up to keep_limit decoded frames in .frames; on_frame(f, rig):
    called with every decoded notified frame (long runs).
    bond_flash: the flash the bond store lives in (bonds.RamFlash; pass the
    same one to a second Rig for a power cycle); central: the host's
    FakeCentral (kept across power cycles too); connect: it connects at
    once on conn handle 1 and bonds (or re-encrypts if it has keys).
    flash_stall_ms: the calibration store and the bond flash stall this
    long on every write (littlefs; sim/fake_flash.py).
    """

    def __init__(
        self,
        trajectory=head_motion,
        config=None,
        emu=None,
        us_per_byte=23,
        start_us=0,
        store=None,
        connect=True,
        keep=True,
        on_frame=None,
        usb=None,
        battery_mv=3900,
        chip=True,
        keep_limit=3000,
        bond_flash=None,
        central=None,
        button=None,
        flash_stall_ms=None,
    ):
        self.clock = FakeClock(start_us)
        if flash_stall_ms is not None:  # littlefs stalls (sim/fake_flash.py)
            if store is None:
                store = SlowMemoryStore(self.clock, flash_stall_ms)
            if bond_flash is None:
                bond_flash = SlowRamFlash(self.clock, flash_stall_ms)
        kw = emu or {}
        self.emu = BNO055Emulator(trajectory, self.clock, **kw) if chip else None
        # a timeout costs what it costs on the hat (main.I2C_TIMEOUT_US)
        self.i2c = FakeI2C(
            [self.emu] if chip else [], clock=self.clock, us_per_byte=us_per_byte, timeout_us=main.I2C_TIMEOUT_US
        )
        self.keep = keep
        # Preallocated: a list growing in small steps between the samples'
        # garbage fragments the unix port's heap until a growth fails.
        self._frames = [None] * keep_limit if keep else []
        self._n = 0
        self.bad_frames = 0
        self._on_frame = on_frame
        self.logs = []
        self.ble = FakeBLE(on_notify=self._notified, record=False, clock=self.clock)
        self.bond_flash = bond_flash if bond_flash is not None else RamFlash()
        self.central = central if central is not None else FakeCentral("AA:BB:CC:DD:EE:01")
        self.store = store if store is not None else MemoryStore()
        self.usb = usb
        self.wdt = FakeWDT(self.clock)
        self.led = FakeLED()
        self.adc = FakeADC(battery_mv)
        cfg, errors = main.config.validate(config or {})
        self.bond_store = BondStore(self.bond_flash, log=self._log)
        self.sampler = main.Sampler(
            self.i2c,
            self.ble,
            self.clock,
            cfg,
            errors,
            usb=usb,
            wdt=self.wdt,
            led=self.led,
            adc=self.adc,
            store=self.store,
            button=button,
            log=self._log,
            bond_store=self.bond_store,
        )
        if connect:
            assert self.connect_host(), self.central.last_failure

    def connect_host(self, conn=1, central=None):
        """A central connects on conn and secures the link: re-encrypts with
        its keys for this hat, or pairs if it has none.  True if secured."""
        c = central if central is not None else self.central
        self.ble.connect(conn, central=c)
        if self.ble.mac in c.keys:
            return self.ble.encrypt(conn)
        return self.ble.pair(conn)

    def _log(self, msg):
        if len(self.logs) < 50:
            self.logs.append(msg)

    def _notified(self, conn, handle, data):
        try:
            f = decode(data)
        except ValueError:
            self.bad_frames += 1
            return
        if self.keep and self._n < len(self._frames):
            self._frames[self._n] = f
            self._n += 1
        if self._on_frame is not None:
            self._on_frame(f, self)

    @property
    def frames(self):
        """Decoded frames kept so far (a new list), oldest first."""
        return self._frames[: self._n]

    @frames.setter
    def frames(self, value):
        if value:
            raise ValueError("only rig.frames = [] (forget the kept frames)")
        self._n = 0

    def run(self, samples=None, until_s=None):
        if until_s is not None:
            clock = self.clock
            end = int(until_s * 1000000)
            out = self.sampler.run(samples, lambda: clock.elapsed_us() >= end)
        else:
            out = self.sampler.run(samples)
        # the real stack would have dropped the handler: nothing would work
        assert not self.ble.irq_exceptions, self.ble.irq_exceptions
        # nothing ever goes out on a link that is not encrypted
        assert self.ble.plain_notifies == 0, self.ble.plain_notifies
        return out

    def at(self, t_s, fn):
        self.clock.call_at(t_s * 1000.0, fn)

    def _kept(self):
        fr = self._frames
        for i in range(self._n):
            yield fr[i]

    def orientation(self):
        return [f for f in self._kept() if f[0] == ORIENTATION]

    def status(self):
        return [f for f in self._kept() if f[0] == STATUS]

    def replies(self):
        """Joined reply texts, in order."""
        out = []
        part = b""
        for f in self._kept():
            if f[0] == REPLY:
                part += f[1]
                if not f[2]:
                    out.append(part)
                    part = b""
        return out


class TempFileStore(FileStore):
    """The hat's FileStore on a fresh path under /tmp (CPython and the
    MicroPython VM alike).  Counts saves; close() (or leaving a `with`
    block) deletes the file."""

    def __init__(self, offsets=None):
        import os
        from binascii import hexlify

        FileStore.__init__(self, "/tmp/hatlink-calib-" + hexlify(os.urandom(6)).decode() + ".bin")
        self.saves = 0
        if offsets is not None:
            FileStore.save(self, offsets)

    def save(self, offsets):
        FileStore.save(self, offsets)
        self.saves += 1

    def exists(self):
        import os

        try:
            os.stat(self.path)
            return True
        except OSError:
            return False

    def close(self):
        self.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def regs_close(f, expected, tol=1):
    return (
        abs(f[3] - expected[0]) <= tol
        and abs(f[4] - expected[1]) <= tol
        and abs(f[5] - expected[2]) <= tol
        and abs(f[6] - expected[3]) <= tol
    )


def fault(f):
    return bool(f[8] & 0x01)
