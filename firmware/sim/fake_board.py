# Small fakes for the rest of the hat's hardware boundary: battery ADC,
# watchdog, DotStar LED, USB serial, GPIO pin.  Run under MicroPython and
# CPython.

from fake_i2c import Prng


class FakeADC:
    """machine.ADC on GPIO35: read_uv() returns the pin voltage for a
    battery of `battery_mv` behind the 442k/160k divider, with the ESP32
    ADC's noise: every read is off by up to noise_lsb LSB (triangular, the
    sum of two uniform draws), one LSB being ~0.8 mV at the pin at 11 dB
    attenuation (12 bits over ~3.3 V).  Espressif's ADC notes call the
    ESP32's ADC noisy and advise multisampling; a few LSB of jitter from
    read to read is what boards show (issue 16 item 9).  noise_lsb=0: exact.
    """

    LSB_UV = 800

    def __init__(self, battery_mv=3900, noise_lsb=6, seed=5):
        self.battery_mv = battery_mv
        self.noise_lsb = noise_lsb
        self.reads = 0
        self._rng = Prng(seed)

    def read_uv(self):
        self.reads += 1
        uv = self.battery_mv * 1000 * 160 // 602
        n = self.noise_lsb
        if n > 0:
            uv += (self._rng.below(n + 1) + self._rng.below(n + 1) - n) * self.LSB_UV
        return uv


class FakeWDT:
    """machine.WDT: counts feeds; with a clock, tracks the longest gap."""

    def __init__(self, clock=None, timeout_ms=8000):
        self.clock = clock
        self.timeout_ms = timeout_ms
        self.feeds = 0
        self.max_gap_ms = 0
        self._last = clock.ticks_ms() if clock is not None else 0

    def feed(self):
        self.feeds += 1
        if self.clock is not None:
            now = self.clock.ticks_ms()
            gap = self.clock.ticks_diff(now, self._last)
            if gap > self.max_gap_ms:
                self.max_gap_ms = gap
            self._last = now

    def expired(self):
        return self.max_gap_ms > self.timeout_ms


class FakeLED:
    """Object with show(r, g, b), as led.StatusLED drives; keeps the history."""

    def __init__(self):
        self.colour = None
        self.history = []

    def show(self, r, g, b):
        self.colour = (r, g, b)
        if len(self.history) < 1000:
            self.history.append(self.colour)


class FakeUSB:
    """USB serial: write(buf) collects the bytes (bounded)."""

    def __init__(self, limit=1 << 20):
        self.data = bytearray()
        self.limit = limit
        self.writes = 0

    def write(self, buf):
        self.writes += 1
        if len(self.data) < self.limit:
            self.data.extend(buf)
        return len(buf)


class FakePin:
    """machine.Pin: value() / value(v); keeps the written levels."""

    def __init__(self, level=1, record=False):
        self.level = level
        self.record = record
        self.writes = []

    def value(self, *v):
        if v:
            self.level = 1 if v[0] else 0
            if self.record:
                self.writes.append(self.level)
            return None
        return self.level
