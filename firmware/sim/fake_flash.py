# Flash that takes time: littlefs on the ESP32's SPI flash.  A write that
# needs a block erased, or a metadata commit that compacts a block, stalls
# the caller for tens of milliseconds: SPI NOR sector erase is typically
# ~45 ms (up to 400 ms) on the W25Q-class chips ESP32 modules carry, and
# littlefs writes copy-on-write, so even a small file rewrite erases.
# While it runs, the interpreter lock is held (the VFS call is C code that
# does not release it) and the ESP32 disables the flash cache, so nothing
# else in Python runs.  These wrappers charge that time on FakeClock as a
# busy stall (FakeClock.hold_us) around the real store's work.
# Runs under MicroPython and CPython.

from bonds import RamFlash
from calib_store import MemoryStore


class _Stall:
    def __init__(self, clock, stall_ms):
        self.clock = clock
        self.stall_ms = stall_ms  # one int, or a list cycled through
        self.stalls = 0
        self.stalled_us = 0
        self._i = 0

    def stall(self):
        v = self.stall_ms
        if isinstance(v, (list, tuple)):
            v = v[self._i % len(v)]
            self._i += 1
        us = int(v * 1000)
        self.stalls += 1
        self.stalled_us += us
        self.clock.hold_us(us)


class SlowMemoryStore(MemoryStore):
    """calib_store.MemoryStore whose save() and clear() stall stall_ms."""

    def __init__(self, clock, stall_ms=100, offsets=None):
        MemoryStore.__init__(self, offsets)
        self.slow = _Stall(clock, stall_ms)

    def save(self, offsets):
        self.slow.stall()
        MemoryStore.save(self, offsets)

    def clear(self):
        self.slow.stall()
        MemoryStore.clear(self)


class SlowRamFlash(RamFlash):
    """bonds.RamFlash whose write() stalls stall_ms."""

    def __init__(self, clock, stall_ms=100, data=None):
        RamFlash.__init__(self, data)
        self.slow = _Stall(clock, stall_ms)

    def write(self, data):
        self.slow.stall()
        RamFlash.write(self, data)
