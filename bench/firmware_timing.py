# The sampler's timing on the virtual ESP32: main.Sampler.run() (the real
# loop, with its waits) on the fake clock, the BNO055 emulator behind a
# fake I2C bus that stretches SCL (sim/fake_i2c.ClockStretch: ~180 us a
# byte, one byte in 16 at 500-800 us), for both meanings of the hardware
# I2C timeout (DRIVER_LEGACY: SCL-low limit, v1.2x; DRIVER_NEW: whole
# transfer, ESP-IDF >= 5.5.2), with the ESP32 port's sleeps (FakeClock:
# sleep_us busy-waits holding the interpreter lock, sleep_ms blocks in
# 10 ms RTOS ticks).
#   python bench/firmware_timing.py          (or micropython; repository root)
# One line per rate and driver:
#   rate=HZ driver=D samples=N overruns=O late_max_ms=L fault_frames=F
#   timeouts=T read_max_us=R busy_pct=B longest_busy_us=G
# late_max_ms: the latest a frame's stamp came after its slot;
# read_max_us: the longest transfer (wire + stretching); busy_pct: share
# of the run spent busy-waiting with the lock held; longest_busy_us: the
# longest such wait without a release.  The first 6 s (start-up,
# calibration, the offsets save) are left out of the counts.
# Then one line per rate for the flash writes (sim/fake_flash.py: every
# write to the calibration store and bonds.bin stalls STALL_MS with the
# interpreter held, as littlefs can), over the first 8 s (pairing, the
# bond written, the offsets saved), with clock stretching:
#   save rate=HZ stall_ms=S writes=W overruns=O gap_max_ms=G gap_min_ms=M
# gap_max_ms / gap_min_ms: the longest / shortest time between two
# orientation frames (a catch-up burst would show as a short one).

import sys

sys.path[:0] = ["firmware", "firmware/sim", "firmware/tests"]

from fake_i2c import DRIVER_LEGACY, DRIVER_NEW, ClockStretch  # noqa: E402
from hatrig import ORIENTATION, Rig, fault  # noqa: E402

WARM_S = 6.0
RUN_S = 20.0


class _Frames:
    def __init__(self, period_ms):
        self.period_ms = period_ms
        self.t0 = None
        self.n = 0
        self.late_max = 0
        self.faults = 0

    def __call__(self, f, rig):
        if f[0] != ORIENTATION or rig.clock.elapsed_s() < WARM_S:
            return
        if self.t0 is None:
            self.t0 = f[1]
        late = f[1] - self.t0 - self.n * self.period_ms
        if late > self.late_max:
            self.late_max = late
        if fault(f):
            self.faults += 1
        self.n += 1


def measure(rate, driver):
    fr = _Frames(1000 // rate)
    rig = Rig(config={"rate_hz": rate}, keep=False, on_frame=fr)
    rig.i2c.stretch = ClockStretch(seed=rate)
    rig.i2c.driver = driver
    rig.run(until_s=WARM_S)
    s = rig.sampler
    c = rig.clock
    ov0 = s.overruns
    to0 = rig.i2c.timeouts
    n0 = s.samples
    c.reset_busy()
    rig.i2c.longest_us = 0
    t0 = c.elapsed_us()
    rig.run(until_s=WARM_S + RUN_S)
    busy = 100.0 * c.busy_us / (c.elapsed_us() - t0)
    print(
        "rate=%d driver=%s samples=%d overruns=%d late_max_ms=%d fault_frames=%d timeouts=%d read_max_us=%d busy_pct=%.1f longest_busy_us=%d"
        % (
            rate,
            "legacy" if driver == DRIVER_LEGACY else "new",
            s.samples - n0,
            s.overruns - ov0,
            fr.late_max,
            fr.faults,
            rig.i2c.timeouts - to0,
            rig.i2c.longest_us,
            busy,
            c.longest_busy_us,
        )
    )


STALL_MS = 100


class _Gaps:
    def __init__(self):
        self.last = None
        self.max = 0
        self.min = 1 << 30

    def __call__(self, f, rig):
        if f[0] != ORIENTATION:
            return
        if self.last is not None:
            g = f[1] - self.last
            self.max = max(self.max, g)
            self.min = min(self.min, g)
        self.last = f[1]


def measure_save(rate):
    g = _Gaps()
    rig = Rig(config={"rate_hz": rate}, emu={"calib_s": 3.0}, flash_stall_ms=STALL_MS, keep=False, on_frame=g)
    rig.i2c.stretch = ClockStretch(seed=rate)
    rig.run(until_s=8.0)
    writes = rig.store.slow.stalls + rig.bond_flash.slow.stalls
    print(
        "save rate=%d stall_ms=%d writes=%d overruns=%d gap_max_ms=%d gap_min_ms=%d"
        % (rate, STALL_MS, writes, rig.sampler.overruns, g.max, g.min)
    )


for rate in (20, 50, 100):
    for driver in (DRIVER_LEGACY, DRIVER_NEW):
        measure(rate, driver)
for rate in (20, 50, 100):
    measure_save(rate)
