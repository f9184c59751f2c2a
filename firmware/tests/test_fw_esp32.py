# The ESP32 port as strict as MicroPython (issue 16, firmware items 2, 3, 4
# and 8): sleeps that hold the interpreter lock, SCL clock stretching and
# the two meanings of the hardware I2C timeout, a BLE IRQ handler that the
# stack drops after an exception and a gap_disconnect that fails, and the
# safe mode that keeps the watchdog from fighting bring-up.
# Runs under pytest and in the MicroPython VM (tools/mptest.py).

import board
import frame
import main
from fake_clock import RTOS_TICK_US, FakeClock
from hatrig import Rig


# -- item 8: sleeping ---------------------------------------------------------
def test_fake_clock_sleep_us_busy_waits_and_sleep_ms_yields_in_ticks():
    c = FakeClock()
    c.sleep_us(3000)
    assert (c.busy_us, c.yield_us, c.longest_busy_us) == (3000, 0, 3000)
    c.reset_busy()
    # at 3 ms into a tick: block to 10, 20, 30, 40 ms (37 ms), then < 1 tick busy
    c.sleep_ms(45)
    assert c.elapsed_us() == 48000
    assert c.yield_us == 37000
    assert c.busy_us == 8000
    assert c.longest_busy_us == 8000
    c.reset_busy()
    c.sleep_ms(10)  # a whole tick does not fit: all of it busy, after one yield
    assert (c.busy_us, c.yield_us) == (10000, 0)
    c.sleep_ms(1)  # the yield ends the busy run
    assert c.longest_busy_us == 10000
    assert c.busy_us == 11000


def _busy_share(rate_hz, seconds, connect=True):
    rig = Rig(config={"rate_hz": rate_hz}, connect=connect, keep=False)
    rig.clock.reset_busy()
    rig.run(until_s=seconds)
    c = rig.clock
    return rig, c.busy_us / c.elapsed_us(), c.longest_busy_us


def test_bring_up_job_waits_give_the_cpu_away():
    # The chip's start-up (reset ~650 ms, mode switches) runs while the loop
    # waits: those waits must be sleep_ms, not lock-holding sleep_us.
    for rate in (1, 5, 20):
        # bring-up: power-on 0.4 s, reset 0.65 s, the 50 ms not-ready waits
        # after CHIP_ID answers and the crystal check (test_fw_chip.py)
        rig, share, longest = _busy_share(rate, 1.3, connect=False)
        assert rig.sampler.sensor.ready, rate
        # never more than one RTOS tick plus the 1-2 ms tail without a release
        assert longest <= RTOS_TICK_US + 2000, (rate, longest)
        assert share < 0.3, (rate, share)


def test_steady_waits_hold_the_lock_at_most_a_tick():
    for rate in (20, 50):
        rig, share, longest = _busy_share(rate, 3.0)
        assert rig.sampler.samples >= rate * 3 - 1
        assert longest <= RTOS_TICK_US + 2000, (rate, longest)
        # at 20 Hz most of the 50 ms period is given away
        if rate == 20:
            assert share < 0.25, share


# -- item 3: clock stretching and the two meanings of the I2C timeout ----------
from fake_i2c import DRIVER_LEGACY, DRIVER_NEW, ETIMEDOUT, SCL_LOW_MAX_US, ClockStretch, FakeI2C  # noqa: E402


class _Regs:
    """A device that answers every read with its register number."""

    address = 0x28

    def __init__(self):
        self.reads = 0

    def read_into(self, reg, buf):
        self.reads += 1
        for i in range(len(buf)):
            buf[i] = reg

    def write(self, reg, data):
        pass


def test_stretch_distribution_is_about_180_us_with_slow_bytes():
    st = ClockStretch(seed=3)
    vals = [st.byte_us() for _ in range(4000)]
    slow = [v for v in vals if v >= 500]
    assert min(vals) >= 150 and max(vals) <= 800
    assert 150 < len(slow) < 350  # one in 16
    mean = sum(vals) / len(vals)
    assert 180 < mean < 230, mean


def _bus(driver, timeout_us, stretch):
    c = FakeClock()
    dev = _Regs()
    return c, dev, FakeI2C([dev], clock=c, us_per_byte=23, timeout_us=timeout_us, stretch=stretch, driver=driver)


def _timed_out(bus, n):
    try:
        bus.readfrom_mem_into(0x28, 0x20, bytearray(n))
    except OSError as e:
        assert e.args[0] == ETIMEDOUT
        return True
    return False


def test_a_stretched_22_byte_burst_takes_4_to_6_ms():
    c, dev, bus = _bus(DRIVER_LEGACY, 10000, ClockStretch(seed=5, slow_every=0))
    buf = bytearray(22)
    bus.readfrom_mem_into(0x28, 0x55, buf)
    assert buf == bytearray([0x55] * 22)
    assert 4000 <= c.elapsed_us() <= 6000, c.elapsed_us()  # the bare wire: 0.55 ms


def test_legacy_timeout_limits_one_stretch_and_is_capped_near_13_ms():
    always_slow = ClockStretch(slow_every=1, slow_min_us=800, slow_max_us=800)
    c, dev, bus = _bus(DRIVER_LEGACY, 10000, always_slow)
    assert not _timed_out(bus, 22)  # 22 x 0.8 ms = 17.6 ms: no single stretch is too long
    assert c.elapsed_us() > 17600
    hold = ClockStretch(slow_every=1, slow_min_us=30000, slow_max_us=30000)  # SCL held 30 ms
    c, dev, bus = _bus(DRIVER_LEGACY, 20000, hold)
    assert bus.effective_timeout_us() == SCL_LOW_MAX_US
    assert _timed_out(bus, 8) and dev.reads == 0
    assert c.elapsed_us() == 10 * 23 + SCL_LOW_MAX_US


def test_new_driver_timeout_is_the_whole_transfer_in_whole_ms():
    always_slow = ClockStretch(slow_every=1, slow_min_us=800, slow_max_us=800)
    c, dev, bus = _bus(DRIVER_NEW, 10000, always_slow)
    assert _timed_out(bus, 22) and dev.reads == 0
    assert c.elapsed_us() == 10000  # gave up at the deadline
    c, dev, bus = _bus(DRIVER_NEW, 10999, always_slow)
    assert bus.effective_timeout_us() == 10000  # timeout_us // 1000 ms
    # the sampling path's read (8 quaternion bytes) fits the firmware's
    # timeout on both drivers even if every byte is stretched the most
    for driver in (DRIVER_LEGACY, DRIVER_NEW):
        c, dev, bus = _bus(driver, board.I2C_TIMEOUT_US, always_slow)
        assert not _timed_out(bus, 8), driver
    assert board.I2C_TIMEOUT_US <= SCL_LOW_MAX_US  # means the same on v1.2x: not clamped
    assert board.I2C_TIMEOUT_US % 1000 == 0  # whole ms on the new driver
    # and a hung bus costs at most one sample period at 100 Hz
    assert board.I2C_TIMEOUT_US <= 1000000 // 100


def _stretched_run(rate, driver, seconds):
    rig = Rig(config={"rate_hz": rate}, keep=False)
    rig.i2c.stretch = ClockStretch(seed=rate)
    rig.i2c.driver = driver
    rig.run(until_s=6.0)  # start-up, calibration, the offsets save
    s = rig.sampler
    before = (s.overruns, s.fault_frames, rig.i2c.timeouts, s.samples)
    rig.run(until_s=6.0 + seconds)
    return rig, (s.overruns - before[0], s.fault_frames - before[1], rig.i2c.timeouts - before[2], s.samples - before[3])


def test_the_sampler_keeps_every_rate_with_clock_stretching_on_both_drivers():
    for rate in (20, 50, 100):
        for driver in (DRIVER_LEGACY, DRIVER_NEW):
            rig, (overruns, faults, timeouts, samples) = _stretched_run(rate, driver, 3.0)
            assert rig.i2c.stretch_us > 0
            assert samples >= rate * 3, (rate, samples)
            assert (overruns, timeouts) == (0, 0), (rate, driver, overruns, timeouts)
            assert faults == 0, (rate, driver, faults)
            # a stretched quaternion read costs ~1.5-2 ms, not 0.23 ms
            assert rig.i2c.longest_us > 1500


# -- item 4: the BLE IRQ handler and gap_disconnect ---------------------------
from fake_ble import EBUSY, ENOMEM, FakeBLE, FakeCentral  # noqa: E402


def test_the_fake_stack_drops_a_handler_that_raised_as_the_real_one():
    ble = FakeBLE()
    seen = []

    def handler(event, data):
        seen.append(event)
        raise ValueError("bug")

    ble.irq(handler)
    ble.active(True)  # _IRQ_GET_SECRET for the hat's IRK: raises
    assert len(ble.irq_exceptions) == 1 and isinstance(ble.irq_exceptions[0][1], ValueError)
    ble.connect(1)  # the handler is gone: nothing is called, nothing raised into the caller
    assert seen == [29] and len(ble.irq_exceptions) == 1


def test_the_hats_handler_survives_its_own_errors():
    rig = Rig(connect=False)
    u = rig.sampler.uart
    u.bonds.get = None  # any bug inside the handler body (TypeError when called)
    rig.ble.connect(1, central=rig.central)
    rig.ble.pair(1)  # GET/SET_SECRET now raise inside _event
    rig.run(samples=5)  # Rig.run asserts the stack kept the handler
    assert u.irq_errors >= 1 and rig.ble.irq_exceptions == []


def _refused(rig, errnos):
    rig.ble.fail_disconnect = list(errnos)
    # a public address not on the allowlist: turned away in the connect IRQ
    assert rig.ble.connect(2, central=FakeCentral("AA:BB:CC:DD:EE:02")) is not None


def test_a_refused_central_is_dropped_even_when_gap_disconnect_fails_first():
    rig = Rig(connect=False, config={"allowlist": ["AA:BB:CC:DD:EE:01"]})
    u = rig.sampler.uart
    _refused(rig, [EBUSY, ENOMEM])
    assert 2 in rig.ble.connections and u.drop_failures == 1
    rig.run(samples=10)
    assert 2 not in rig.ble.connections, rig.ble.connections
    assert u.drop_failures == 2 and u.rejected == 1
    assert rig.ble.advertising and u.conn is None  # advertising again once it is gone
    assert rig.connect_host(1) and u.conn == 1 and u.bonded  # the owner's host gets in


def test_a_link_judged_insecure_is_dropped_even_when_gap_disconnect_fails():
    rig = Rig(connect=False)
    s = rig.sampler
    rig.run(until_s=1.0)
    rig.ble.fail_disconnect = [EBUSY]
    rig.ble.connect(1, central=rig.central)
    rig.run(until_s=1.0 + 21.0)  # not secured within 20 s: dropped, and retried
    assert 1 not in rig.ble.connections
    assert s.uart.insecure == 1 and s.uart.drop_failures == 1 and s.uart.conn is None
    assert rig.ble.advertising  # advertising again for the next central


# -- item 2: safe mode against the watchdog at bring-up -------------------------
def _tmp(name):
    import os
    from binascii import hexlify

    return "/tmp/hatlink-%s-%s" % (name, hexlify(os.urandom(5)).decode())


def _rm(path):
    import os

    try:
        os.remove(path)
    except OSError:
        pass


class _Start:
    def __init__(self):
        self.calls = 0

    def __call__(self, log=None, config_path=None):
        self.calls += 1


def test_a_safe_file_keeps_the_hat_from_starting_and_arming_the_watchdog():
    safe = _tmp("safe")
    start = _Start()
    # no file: the hat starts
    assert main.boot(safe_path=safe, start=start, config_path=_tmp("nocfg")) is None
    assert start.calls == 1
    with open(safe, "w") as f:
        f.write("")
    try:
        why = main.boot(safe_path=safe, start=start, config_path=_tmp("nocfg"))
    finally:
        _rm(safe)
    assert why is not None and "present" in why
    assert start.calls == 1  # run() (which arms the watchdog) never ran
    assert "mpremote rm :" in main.safe_text(why, safe)


def test_the_switch_held_at_power_up_is_safe_mode():
    import config

    pin = config.BUTTON_PINS[0]
    cfg_path = _tmp("cfg")
    with open(cfg_path, "w") as f:
        f.write('{"button_pin": %d}' % pin)
    start = _Start()
    read = []
    try:
        why = main.boot(safe_path=_tmp("nosafe"), read_pin=lambda p: read.append(p) or 0, start=start, config_path=cfg_path)
        assert why is not None and ("GPIO %d" % pin) in why and start.calls == 0
        assert read == [pin]
        assert main.boot(safe_path=_tmp("nosafe"), read_pin=lambda p: 1, start=start, config_path=cfg_path) is None
        assert start.calls == 1
    finally:
        _rm(cfg_path)


class _Watch:
    """on_frame for long runs (the unix port's heap is small): orientation
    frame gaps, overrun flags, the last status frame's drops."""

    def __init__(self):
        self.last_t = None
        self.gaps = []  # gaps longer than 1.5 periods, ms
        self.min_gap = 1 << 30
        self.max_gap = 0
        self.flagged = 0
        self.status_drops = 0
        self.period = 0

    def __call__(self, f, rig):
        if f[0] == 2:
            self.status_drops = f[9]
            return
        if f[0] != 1:
            return
        if f[8] & frame.FLAG_OVERRUN:
            self.flagged += 1
        if self.last_t is not None:
            g = f[1] - self.last_t
            self.min_gap = min(self.min_gap, g)
            self.max_gap = max(self.max_gap, g)
            if g > self.period * 3 // 2:
                self.gaps.append(g)
        self.last_t = f[1]


def test_a_slow_connection_interval_at_100_hz_drops_and_counts_frames_without_blocking():
    # 50 ms connection events taking 4 notifications each: 80 frames/s leave,
    # 101/s are made (100 orientation + 1 status); 12 host buffers fill in
    # about half a second, then gatts_notify raises ENOMEM.
    w = _Watch()
    rig = Rig(config={"rate_hz": 100}, keep=False, on_frame=w)
    rig.ble.set_link_rate(50, per_event=4, buffers=12)
    rig.run(until_s=10.0)
    s = rig.sampler
    u = s.uart
    assert rig.ble.notify_enomem > 0 and u.drops == rig.ble.notify_enomem
    made = s.samples + s.status_frames
    assert u.sent + u.drops >= made - 25  # every frame was tried (a few before the link)
    assert 150 < u.drops < 260, u.drops
    assert s.stats()["overruns"] == 0 and s.loop_errors == 0  # it never blocked or raised
    assert w.status_drops > 0  # the status frame says frames were dropped
    # at 20 Hz the same link keeps up: nothing is dropped
    rig = Rig(config={"rate_hz": 20}, keep=False)
    rig.ble.set_link_rate(50, per_event=4, buffers=12)
    rig.run(until_s=10.0)
    assert rig.sampler.uart.drops == 0 and rig.ble.notify_enomem == 0


def test_a_flash_write_stall_is_a_counted_gap_never_a_burst():
    # littlefs stalls 10-100 ms on a write with the interpreter held
    # (sim/fake_flash.py): the bond written at pairing and the calibration
    # saved once the chip is calibrated.  The sampler cannot sample through
    # it; it must count the missed periods, flag the next frame, and go on
    # on its own deadlines (no catch-up burst of frames).
    for rate, stall in ((100, 100), (50, 40), (20, 100)):
        period = 1000 // rate
        w = _Watch()
        w.period = period
        rig = Rig(config={"rate_hz": rate}, emu={"calib_s": 3.0}, flash_stall_ms=stall, keep=False, on_frame=w)
        rig.run(until_s=8.0)
        s = rig.sampler
        assert rig.store.saves == 1 and rig.store.slow.stalls == 1, rate
        assert rig.bond_flash.slow.stalls >= 1
        stalls = rig.store.slow.stalls + rig.bond_flash.slow.stalls
        # each stall is one gap of about the stall (plus up to a period)
        assert w.max_gap <= stall + 2 * period, (rate, w.max_gap)
        assert len(w.gaps) == stalls, (rate, w.gaps)
        # never a burst: no two frames closer than a period less a ms
        assert w.min_gap >= period - 1, (rate, w.min_gap)
        missed = s.stats()["overruns"]
        assert stalls * (stall // period - 1) <= missed <= stalls * (stall // period + 1), (rate, missed)
        assert w.flagged == stalls, (rate, w.flagged)
        # the host's stale stop (0.2 s) is not reached by a 100 ms stall
        assert w.max_gap < 200
