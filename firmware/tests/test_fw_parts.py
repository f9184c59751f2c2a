# The small firmware parts: calibration store, battery, LED, clocks, fakes.
# Runs under pytest and in the MicroPython VM (tools/mptest.py).

import battery
import calib_store
import led
from fake_board import FakeADC, FakeLED, FakePin
from fake_clock import FakeClock
from fake_i2c import ENODEV, FakeI2C, Prng
from ticks import RealClock

OFFSETS = b"d\x00e\x00f\x00g\x00h\x00i\x00j\x00k\x00l\x00m\x00n\x00"  # 11 int16 fields 100..110 (in range)


def test_calibration_blob_round_trips_and_rejects_damage():
    blob = calib_store.encode(OFFSETS)
    assert len(blob) == 29 and blob[:3] == b"HC1"
    assert calib_store.decode(blob) == OFFSETS
    bad = bytearray(blob)
    bad[5] ^= 1
    assert calib_store.decode(bytes(bad)) is None
    assert calib_store.decode(blob[:-1]) is None
    assert calib_store.decode(b"XX1" + blob[3:]) is None
    assert calib_store.decode(None) is None


def test_file_store_save_load_clear():
    store = calib_store.FileStore("/tmp/hatlink-test-calib.bin")
    store.clear()
    assert store.load() is None
    store.save(OFFSETS)
    assert store.load() == OFFSETS
    with open(store.path, "wb") as f:
        f.write(b"garbage")
    assert store.load() is None  # a damaged file is ignored, not trusted
    store.clear()
    assert store.load() is None


def test_the_reported_battery_voltage_is_steady_despite_adc_noise():
    # one ESP32 ADC read jitters by a few LSB (~3 mV of battery each)
    adc = FakeADC(3900, noise_lsb=6, seed=9)
    single = [battery.uv_to_mv(adc.read_uv()) for _ in range(60)]
    assert max(single) - min(single) >= 25  # the noise is there
    b = battery.Battery(adc)
    got = [b.read_mv() for _ in range(60)]
    assert max(got) - min(got) <= 8, (min(got), max(got))
    assert all(abs(v - 3900) <= 6 for v in got)
    assert adc.reads == 60 + 60 * battery.READS
    # it follows a slow discharge within a few measurements
    adc.battery_mv = 3860
    for _ in range(12):
        v = b.read_mv()
    assert abs(v - 3860) <= 6, v
    # and takes a big change (a charger) at once
    adc.battery_mv = 4150
    assert abs(b.read_mv() - 4150) <= 10


def test_a_noisy_battery_near_the_threshold_does_not_flap_the_low_flag():
    adc = FakeADC(3500, noise_lsb=6, seed=3)
    b = battery.Battery(adc, low_mv=3500)
    flips = 0
    was = None
    for _ in range(100):
        b.read_mv()
        if was is not None and b.low != was:
            flips += 1
        was = b.low
    assert flips <= 1


def test_battery_divider_and_low_flag_hysteresis():
    assert battery.uv_to_mv(1063123) == 4000  # 4.0 V behind 442k/160k
    adc = FakeADC(3900)
    b = battery.Battery(adc, low_mv=3500)
    assert abs(b.read_mv() - 3900) <= 3 and not b.low
    adc.battery_mv = 3450
    b.read_mv()
    assert b.low
    adc.battery_mv = 3550  # inside the hysteresis band: still low
    b.read_mv()
    assert b.low
    adc.battery_mv = 3650
    b.read_mv()
    assert not b.low
    assert battery.Battery(None).read_mv() == 0


def test_status_led_colours_blink_and_write_only_on_change():
    fake = FakeLED()
    s = led.StatusLED(fake)
    s.update(led.STATE_CONNECTED, 0)
    s.update(led.STATE_CONNECTED, 500)
    assert fake.history == [led.COLOURS[led.STATE_CONNECTED]]
    s.update(led.STATE_FAULT, 600)
    assert fake.colour == led.COLOURS[led.STATE_FAULT]
    s.update(led.STATE_ADVERTISING, 1000)  # blink on
    assert fake.colour == led.COLOURS[led.STATE_ADVERTISING]
    s.update(led.STATE_ADVERTISING, 1500)  # blink off
    assert fake.colour == led.OFF
    assert s.changes == 4 and len(fake.history) == 4


def test_dotstar_sends_an_apa102_frame():
    data = FakePin(record=True)
    clock = FakePin(record=True)
    power = FakePin(level=1)
    d = led.DotStar(data, clock, power, brightness=8)
    assert power.level == 0  # powered (active low)
    d.show(0x12, 0x34, 0x56)
    bits = data.writes
    assert len(bits) == 8 * 12 and len(clock.writes) == 2 * 8 * 12

    def byte(i):
        v = 0
        for b in bits[8 * i : 8 * i + 8]:
            v = (v << 1) | b
        return v

    got = [byte(i) for i in range(12)]
    assert got == [0, 0, 0, 0, 0xE8, 0x56, 0x34, 0x12, 0xFF, 0xFF, 0xFF, 0xFF]


def test_fake_clock_wraps_like_the_esp32_and_runs_timers_in_order():
    c = FakeClock(start_us=(1 << 30) - 100)
    a = c.ticks_us()
    c.sleep_us(250)
    b = c.ticks_us()
    assert b < a and c.ticks_diff(b, a) == 250
    assert c.ticks_add(a, 250) == b
    assert c.ticks_diff(a, b) == -250
    seen = []
    c.call_at(3.0, lambda: seen.append(("b", c.elapsed_us())))
    c.call_at(1.0, lambda: seen.append(("a", c.elapsed_us())))
    c.sleep_ms(5)
    assert seen == [("a", 1000), ("b", 3000)]
    assert c.elapsed_us() == 5250


def test_real_clock_has_the_interface():
    c = RealClock()
    t0 = c.ticks_us()
    c.sleep_ms(10)
    # the unix port's sleep_ms may end up to ~1 ms early (ms-granular delay)
    assert 8000 <= c.ticks_diff(c.ticks_us(), t0) < 1000000
    assert c.ticks_diff(c.ticks_add(t0, 10), t0) == 10
    assert c.ticks_ms() >= 0


def test_fake_i2c_nacks_absent_addresses_like_the_esp32_port():
    bus = FakeI2C([])
    try:
        bus.readfrom_mem(0x28, 0, 1)
    except OSError as e:
        assert e.args[0] == ENODEV
    else:
        assert False, "no NACK"
    assert bus.nacks == 1 and bus.scan() == []


def test_prng_is_the_same_everywhere():
    p = Prng(1)
    assert [p.next32() for _ in range(3)] == [270369, 67634689, 2647435461]


class _TimesOut:
    address = 0x28

    def read_into(self, reg, buf):
        raise OSError(110)

    def write(self, reg, data):
        raise OSError(110)


def test_fake_i2c_timeouts_cost_the_bus_timeout_on_the_clock():
    import main

    c = FakeClock()
    bus = FakeI2C([_TimesOut()], clock=c)
    assert bus.timeout_us == main.I2C_TIMEOUT_US  # what the hat's bus is given
    bus = FakeI2C([_TimesOut()], clock=c, timeout_us=10000)
    for op in (lambda: bus.readfrom_mem(0x28, 0, 1), lambda: bus.writeto_mem(0x28, 0, b"\x00")):
        t0 = c.elapsed_us()
        try:
            op()
        except OSError as e:
            assert e.args[0] == 110
        else:
            assert False, "no timeout"
        assert c.elapsed_us() - t0 == 10000
    assert bus.timeouts == 2
