# Clocks for the firmware: the interface main.py, bno055.py and the fakes use.
#
#   ticks_ms() ticks_us() ticks_add(a, b) ticks_diff(a, b) sleep_ms(n) sleep_us(n)
#
# FakeClock keeps virtual time that only moves when the code under test
# sleeps or a test calls advance_us(); RealClock wraps the time module (the
# hat itself, and the virtual hat at speed 1).  Both run under MicroPython
# and CPython, and neither allocates in ticks_*/sleep_* (the firmware's
# sampling path calls them every sample).

# RealClock is re-exported for the virtual hat.  The fake uses the ESP32
# port's tick period (2**30, ticks.TICKS_PERIOD), so that wrap-around is
# exercised by the tests.
from ticks import TICKS_PERIOD, RealClock  # noqa: F401

_TICKS_MASK = TICKS_PERIOD - 1
_TICKS_HALF = TICKS_PERIOD >> 1

# The ESP32 port's FreeRTOS tick (CONFIG_FREERTOS_HZ = 100: portTICK_PERIOD_MS
# is 10).  sleep_ms can give the CPU away only in whole ticks.
RTOS_TICK_US = 10000


class FakeClock:
    """Virtual time in microseconds.

    start_us: initial virtual time (set it near 2**30 to test tick wrap).
    Time advances only through sleep_ms/sleep_us/advance_us.  call_at()
    schedules a callback (e.g. a BLE connect) when virtual time reaches a
    point; callbacks run inside the sleep that crosses that point, in order.

    Sleeping costs what it costs on the ESP32 port (ports/esp32/mphalport.c,
    v1.22-v1.28):
    - sleep_us(n) (mp_hal_delay_us) busy-waits the whole n us with the
      interpreter lock held: the CPU stays at 100 % and the NimBLE task,
      which needs the lock to run the Python BLE IRQ handler
      (MICROPY_PY_BLUETOOTH_USE_SYNC_EVENTS), waits.  Counted in busy_us.
    - sleep_ms(n) (mp_hal_delay_ms) releases the lock and blocks until the
      next RTOS tick (ulTaskNotifyTake(pdFALSE, 1)) while a whole tick
      still fits in what is left; then it yields once (taskYIELD, lock
      released) and busy-waits the rest (< one tick) with mp_hal_delay_us.
      So sleep_ms(n <= 10) is a busy wait of n ms after one yield.  The
      ticks fall on multiples of RTOS_TICK_US of virtual time.
      Blocked time is counted in yield_us, the busy rest in busy_us.
    - longest_busy_us: the longest busy wait without a release of the lock
      in between (how long a BLE event could wait for the handler);
      reset_busy() starts the counts afresh.
    Bus transfers (advance_us from the fakes) count as neither: the port's
    hardware I2C releases the lock while the peripheral works.
    """

    def __init__(self, start_us=0):
        self._us = start_us  # monotonic, never wraps (ticks_* wrap)
        self._start_us = start_us
        self._timers = []  # [(at_us, fn)] sorted by at_us
        self.sleeps = 0  # number of sleep calls (for tests)
        self.busy_us = 0  # busy-waited with the interpreter lock held
        self.yield_us = 0  # blocked in RTOS ticks (CPU idle, lock free)
        self.longest_busy_us = 0
        self._busy_run = 0  # busy time since the lock was last released

    # -- the clock interface -------------------------------------------
    def ticks_us(self):
        return self._us & _TICKS_MASK

    def ticks_ms(self):
        return (self._us // 1000) & _TICKS_MASK

    def ticks_add(self, a, b):
        return (a + b) & _TICKS_MASK

    def ticks_diff(self, a, b):
        return ((a - b + _TICKS_HALF) & _TICKS_MASK) - _TICKS_HALF

    def sleep_ms(self, n):
        self.sleeps += 1
        us = n * 1000 if n > 0 else 0
        t0 = self._us
        while self._us - t0 + RTOS_TICK_US < us:
            # a whole tick still fits: block until the next one
            self._release()
            nxt = (self._us // RTOS_TICK_US + 1) * RTOS_TICK_US
            self.yield_us += nxt - self._us
            self.advance_us(nxt - self._us)
        self._release()  # taskYIELD
        rest = us - (self._us - t0)
        if rest > 0:
            self._busy(rest)

    def sleep_us(self, n):
        self.sleeps += 1
        if n > 0:
            self._busy(n)

    def _release(self):
        self._busy_run = 0

    def _busy(self, n):
        run = self._busy_run + n
        self._busy_run = run
        self.busy_us += n
        if run > self.longest_busy_us:
            self.longest_busy_us = run
        self.advance_us(n)

    def hold_us(self, n):
        """A C call that blocks n us without releasing the interpreter
        lock (a flash write): time passes, counted as busy."""
        if n > 0:
            self._busy(n)

    def reset_busy(self):
        """Start busy_us, yield_us and longest_busy_us afresh."""
        self.busy_us = 0
        self.yield_us = 0
        self.longest_busy_us = 0
        self._busy_run = 0

    # -- test controls ---------------------------------------------------
    def advance_us(self, n):
        """Move virtual time forward by n us, running due callbacks."""
        target = self._us + n
        timers = self._timers
        while timers and timers[0][0] <= target:
            at, fn = timers.pop(0)
            if at > self._us:
                self._us = at
            fn()
            if self._us > target:  # a callback slept past the target
                target = self._us
        self._us = target

    def call_at(self, at_ms, fn):
        """Run fn() when virtual time since start reaches at_ms (float ok)."""
        at = self._start_us + int(at_ms * 1000)
        timers = self._timers
        i = 0
        while i < len(timers) and timers[i][0] <= at:
            i += 1
        timers.insert(i, (at, fn))

    def elapsed_us(self):
        """Virtual microseconds since the clock was made (never wraps)."""
        return self._us - self._start_us

    def elapsed_s(self):
        return (self._us - self._start_us) / 1e6

