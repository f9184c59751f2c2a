# Bosch BNO055 driver for the hat (datasheet BST-BNO055-DS000-14).
#
# Takes a machine.I2C-like object and uses only readfrom_mem_into,
# readfrom_mem and writeto_mem.  Start-up, re-initialisation and saving the
# calibration offsets are small non-blocking jobs (generators that yield how
# many ms to wait), so the sampler keeps streaming (fault-flagged frames)
# while the chip resets; begin() runs the same job to completion for simple
# scripts.  The per-sample path (read()) is one 8-byte burst read of the
# quaternion (0x20..0x27) into a preallocated buffer and allocates nothing;
# CALIB_STAT is read with the status registers about once a second
# (poll_status), see docs/firmware.md for why.
#
# Runs on the hat (MicroPython), in the MicroPython unix port and in CPython.

try:
    from micropython import const
except ImportError:  # CPython

    def const(x):
        return x


# Page 0 registers (datasheet section 4.2, table 4-2).
CHIP_ID = const(0x00)
PAGE_ID = const(0x07)
QUA_DATA = const(0x20)  # w, x, y, z int16 LE, 1.0 = 2**14 (section 3.6.5.5)
CALIB_STAT = const(0x35)  # first of the status block read by poll_status()
SYS_CLK_STATUS = const(0x38)  # bit 0: 1 = the clock source is being switched
SYS_STATUS = const(0x39)
SYS_ERR = const(0x3A)
UNIT_SEL = const(0x3B)
OPR_MODE = const(0x3D)
PWR_MODE = const(0x3E)
SYS_TRIGGER = const(0x3F)
AXIS_MAP_CONFIG = const(0x41)  # followed by AXIS_MAP_SIGN 0x42
OFFSETS = const(0x55)  # 0x55..0x6A: accel, mag, gyro offsets, radii

CHIP_ID_VALUE = const(0xA0)
OFFSETS_LEN = const(22)
QUA_LEN = const(8)  # 0x20..0x27: the quaternion, one coherent burst per sample
# 0x35..0x3D: CALIB_STAT, ST_RESULT, INT_STA, SYS_CLK_STATUS, SYS_STATUS,
# SYS_ERR, UNIT_SEL, (reserved), OPR_MODE -- one read about once a second.
STATUS_LEN = const(9)
_ST_CALIB = const(0)  # offsets into the status block
_ST_SYS_STATUS = const(4)
_ST_SYS_ERR = const(5)
_ST_OPR_MODE = const(8)

MODE_CONFIG = const(0x00)
MODE_IMU = const(0x08)
MODE_NDOF_FMC_OFF = const(0x0B)
MODE_NDOF = const(0x0C)
# config.json's `fusion` names -> OPR_MODE (datasheet table 3-5).  The names
# are also config.FUSION_MODES (validation, shared with the host); a
# firmware test pins the two together.
FUSION_MODES = {"ndof": MODE_NDOF, "ndof_fmc_off": MODE_NDOF_FMC_OFF, "imu": MODE_IMU}
# AXIS_MAP_CONFIG / AXIS_MAP_SIGN reset values (placement P1, section 3.4).
AXIS_MAP_DEFAULT = (0x24, 0x00)

PWR_NORMAL = const(0x00)
TRIGGER_RESET = const(0x20)  # RST_SYS
TRIGGER_EXT_CLOCK = const(0x80)  # CLK_SEL: external 32 kHz crystal
# UNIT_SEL written explicitly (the reset value is 0x80): Windows orientation
# (bit 7 = 0), deg C, Euler in degrees, gyro in dps, accel in m/s^2.  The
# quaternion we stream has no unit; this fixes the rest for anyone reading
# other registers.
UNIT_SEL_VALUE = const(0x00)

SYS_STATUS_IDLE = const(0)
SYS_STATUS_ERROR = const(1)
SYS_STATUS_FUSION = const(5)
SYS_ERR_FUSION_CONFIG = const(9)  # SYS_ERR: fusion algorithm configuration error

# Offset and radius limits of the 11 int16 LE fields at 0x55..0x6A
# (datasheet 3.6.4, tables 3-16..3-24): accel x, y, z +/-4000 (the 4 G range
# the fusion modes use), mag x, y, z +/-6400, gyro x, y, z +/-32000
# (2000 dps), accel radius +/-1000, mag radius +/-960.  The chip refuses
# offsets beyond them when the fusion starts (SYS_STATUS 1, SYS_ERR 9).
OFFSET_LIMITS = (4000, 4000, 4000, 6400, 6400, 6400, 32000, 32000, 32000, 1000, 960)


def offsets_valid(offsets):
    """True if offsets is 22 bytes (0x55..0x6A) whose fields are all within
    OFFSET_LIMITS, i.e. bytes the chip will accept."""
    if offsets is None or len(offsets) != OFFSETS_LEN:
        return False
    for i in range(len(OFFSET_LIMITS)):
        v = offsets[2 * i] | (offsets[2 * i + 1] << 8)
        if v & 0x8000:
            v -= 0x10000
        lim = OFFSET_LIMITS[i]
        if v > lim or v < -lim:
            return False
    return True


def axis_map_valid(config):
    """True if an AXIS_MAP_CONFIG value maps x, y, z onto three different
    axes (datasheet 3.4: the chip does not take anything else)."""
    a = config & 3
    b = (config >> 2) & 3
    c = (config >> 4) & 3
    return a != 3 and b != 3 and c != 3 and a != b and b != c and a != c


class ReadbackError(Exception):
    """A configuration register read back differently from what was
    written (the chip was not ready, or a bus fault corrupted the write)."""

# Timing (datasheet table 0-2 and 3-6), in ms, with 1 ms of margin.
TO_CONFIG_MS = const(20)  # operating mode -> CONFIG: 19 ms
TO_OP_MS = const(8)  # CONFIG -> operating mode: 7 ms
RESET_MIN_MS = const(600)  # first CHIP_ID poll after a reset (~650 ms to answer)
POLL_MS = const(20)  # CHIP_ID poll interval
SLOW_POLL_MS = const(200)  # after the timeout: keep looking, less often
CHIP_TIMEOUT_MS = const(1500)  # CHIP_ID must answer within this
SETTLE_MS = const(10)  # after PWR_MODE / clock selection
# After CHIP_ID first answers (power-on or reset) the chip takes no writes
# for a while; Adafruit's driver waits 50 ms there, so do we.
READY_MS = const(50)
CLOCK_MS = const(50)  # SYS_CLK_STATUS must show the switch done within this
RETRY_MS = const(20)  # after a failed job step
JOB_TRIES = const(3)  # attempts per register access inside a job

# Recovery levels.
LEVEL_CHECK = const(0)  # chip answers and still runs our mode: just resume
LEVEL_CONFIGURE = const(1)  # configure again (no reset)
LEVEL_RESET = const(2)  # full start-up with a software reset

# Faults before a re-init.
FAIL_LIMIT = const(3)  # consecutive samples whose burst read failed
BAD_LIMIT = const(5)  # consecutive samples with an impossible quaternion

# |q|^2 of (q >> 4) for a unit quaternion is 2**20; accept 0.5 .. 2 of it.
NORM_MIN = const(1 << 19)
NORM_MAX = const(1 << 21)


def quaternion_plausible(w, x, y, z):
    """True if int16 quaternion registers (1.0 = 2**14) have a norm a fusion
    output can have: |q >> 4|^2 within NORM_MIN..NORM_MAX (inclusive), in
    small ints (no long ints on the ESP32).  All-zero data fails."""
    a = w >> 4
    b = x >> 4
    c = y >> 4
    d = z >> 4
    n = a * a + b * b + c * c + d * d
    return NORM_MIN <= n <= NORM_MAX


class BNO055:
    """The chip on an I2C bus.

    i2c: machine.I2C-like.  clock: the clock interface (ticks_ms etc.).
    address: 0x28 or 0x29.  mode: the OPR_MODE fusion mode (MODE_NDOF,
    MODE_NDOF_FMC_OFF or MODE_IMU; FUSION_MODES maps config names to them).
    axis_map: (AXIS_MAP_CONFIG, AXIS_MAP_SIGN) register values (datasheet
    section 3.4; config.MOUNTINGS has the placement presets).
    offsets: 22 bytes to restore at start-up (or None).
    retries: immediate retries of a failed burst read.
    log: callable(str) for unexpected errors (None = silent).

    After read() returns True, qw, qx, qy, qz (int16, 1.0 = 2**14) hold the
    sample, read at sample_ms (ticks_ms; later than the call when a retry
    got it).  calib (CALIB_STAT), sys_status and sys_err are from the last
    poll_status().  ready is True while the fusion runs in our
    configuration; job_running while a start-up, recovery or save job is
    under way, saving while that job is the offset save.
    """

    def __init__(self, i2c, clock, address=0x28, mode=MODE_NDOF, axis_map=AXIS_MAP_DEFAULT, offsets=None, retries=2, log=None):
        if mode not in (MODE_NDOF, MODE_NDOF_FMC_OFF, MODE_IMU):
            raise ValueError("BNO055 mode must be MODE_NDOF, MODE_NDOF_FMC_OFF or MODE_IMU")
        if len(axis_map) != 2 or not (0 <= axis_map[0] <= 0x3F and 0 <= axis_map[1] <= 0x07) or not axis_map_valid(axis_map[0]):
            raise ValueError("axis_map must be (AXIS_MAP_CONFIG 0..0x3F mapping x, y, z to three different axes, AXIS_MAP_SIGN 0..7)")
        self._i2c = i2c
        self._log = log
        self._clock = clock
        self.address = address
        self.mode = mode
        self.axis_map = (axis_map[0], axis_map[1])
        self.offsets = offsets  # restored at every (re)configuration
        self.retries = retries
        # Time a burst read may take, retries included (us); the sampler
        # sets it to half its period.  A retry starts only if it would end
        # within the budget, judged by what the failed try cost (a timeout
        # costs the bus timeout, a NACK a few us).
        self.read_budget_us = 25000
        self.buf = bytearray(QUA_LEN)
        self._b1 = bytearray(1)
        self._b2 = bytearray(2)  # AXIS_MAP_CONFIG, AXIS_MAP_SIGN
        self._st = bytearray(STATUS_LEN)  # CALIB_STAT .. OPR_MODE
        self._off = bytearray(OFFSETS_LEN)
        self.qw = self.qx = self.qy = self.qz = 0
        self.calib = 0
        self.sample_ms = 0  # ticks_ms at the start of the read that got qw..qz
        self.sys_status = 0
        self.sys_err = 0
        self.ready = False
        self.missing = False  # CHIP_ID did not answer within the timeout
        self.offsets_restored = False  # offsets written at the last configuration
        self.offsets_rejected = False  # offsets dropped as invalid (the owner clears its store)
        self.crystal = True  # False once the 32 kHz crystal failed to start
        self.readback_errors = 0  # configuration writes that read back wrong
        self.fault = None  # text of the last configuration fault
        self._was_silent = False
        self.new_offsets = None  # set by a finished save job
        self.save_failed = False  # set when a save job hit a bus error
        self.i2c_errors = 0
        self.reinits = 0  # recoveries started after boot
        self.resets = 0  # software resets sent
        self.bad_samples = 0
        self.job_errors = 0  # jobs that died of an unexpected exception
        self._fails = 0
        self._bad = 0
        self._unrecovered = 0  # restarts without a good sample in between
        self._job = None
        self._job_level = LEVEL_RESET
        self._saving = False
        self._wake = 0

    # -- register helpers ---------------------------------------------------
    def _write(self, reg, value):
        b = self._b1
        b[0] = value
        self._i2c.writeto_mem(self.address, reg, b)

    def _read(self, reg):
        self._i2c.readfrom_mem_into(self.address, reg, self._b1)
        return self._b1[0]

    def _retry(self, op, reg, buf):
        """op(address, reg, buf) on the bus with bounded retries, for the
        jobs (not the sampling path); raises the last error."""
        n = JOB_TRIES
        while True:
            try:
                op(self.address, reg, buf)
                return
            except OSError:
                n -= 1
                if n <= 0:
                    raise
                self.i2c_errors += 1

    def _write_job(self, reg, value):
        self._b1[0] = value
        self._retry(self._i2c.writeto_mem, reg, self._b1)

    def _read_job(self, reg, buf):
        self._retry(self._i2c.readfrom_mem_into, reg, buf)

    def _write_buf_job(self, reg, buf):
        self._retry(self._i2c.writeto_mem, reg, buf)

    def _probe(self, count_errors):
        """True if CHIP_ID reads 0xA0 on page 0."""
        try:
            self._write(PAGE_ID, 0)
            return self._read(CHIP_ID) == CHIP_ID_VALUE
        except OSError:
            if count_errors:
                self.i2c_errors += 1
            return False

    # -- jobs -----------------------------------------------------------------
    def start(self, level=LEVEL_RESET):
        """Begin (re)initialisation in the background; see service()."""
        self.ready = False
        self._saving = False
        self._job_level = level
        self._job = self._init_job(level)
        self._wake = self._clock.ticks_ms()

    def restart(self, level):
        """Recover from a fault: escalate if the last recovery didn't help."""
        level += self._unrecovered
        if level > LEVEL_RESET:
            level = LEVEL_RESET
        self._unrecovered += 1
        self.reinits += 1
        self.start(level)

    @property
    def job_running(self):
        """True while a job (start-up, recovery, save) is running."""
        return self._job is not None

    @property
    def saving(self):
        """True while the running job is the offset save (CONFIG mode)."""
        return self._saving

    def wait_ms(self):
        """ms until the running job wants service (0 = now)."""
        if self._job is None:
            return -1
        d = self._clock.ticks_diff(self._wake, self._clock.ticks_ms())
        return d if d > 0 else 0

    def service(self):
        """Advance the running job if it is due.  Never raises: a step that
        fails (a bus error, or anything else a broken bus or driver bug may
        raise) is counted and the job starts over after RETRY_MS."""
        job = self._job
        if job is None:
            return self.ready
        c = self._clock
        now = c.ticks_ms()
        if c.ticks_diff(now, self._wake) < 0:
            return False
        try:
            wait = next(job)
        except StopIteration:
            self._job = None
            return self.ready
        except Exception as e:
            # A step failed: count it and start over (a failed save becomes
            # a re-configuration, to leave CONFIG mode safely).  The dead
            # generator is replaced, never left in place.
            if isinstance(e, OSError):
                self.i2c_errors += 1
            elif isinstance(e, ReadbackError):
                # counted in readback_errors; logged at 1, 2, 4, 8, ... (no flood)
                self.fault = e.args[0]
                n = self.readback_errors
                if self._log is not None and n & (n - 1) == 0:
                    self._log(self.fault)
            else:
                self.job_errors += 1
                if self._log is not None:
                    self._log("bno055 job: %r" % (e,))
            if self._saving:
                self._saving = False
                self.save_failed = True
            self._job = self._init_job(self._job_level)
            self._wake = c.ticks_add(now, RETRY_MS)
            return False
        self._wake = c.ticks_add(c.ticks_ms(), wait)
        return False

    def begin(self, timeout_ms=3000, idle=None):
        """Start up and wait (sleeping on the clock) until ready or timeout.

        idle: called while waiting (e.g. to feed a watchdog).  Returns ready.
        """
        c = self._clock
        self.start(LEVEL_RESET)
        t0 = c.ticks_ms()
        while self._job is not None and c.ticks_diff(c.ticks_ms(), t0) < timeout_ms:
            self.service()
            w = self.wait_ms()
            if w > 0:
                c.sleep_ms(w)
            if idle is not None:
                idle()
        return self.ready

    def _wait_chip(self, count_errors):
        """Job part: poll CHIP_ID until it answers (timeout -> missing).
        Sets _was_silent if it did not answer at the first try."""
        c = self._clock
        t0 = c.ticks_ms()
        self._was_silent = False
        while not self._probe(count_errors):
            self._was_silent = True
            if c.ticks_diff(c.ticks_ms(), t0) >= CHIP_TIMEOUT_MS:
                self.missing = True
                yield SLOW_POLL_MS
            else:
                yield POLL_MS
        self.missing = False

    def _reset_job(self):
        """Job part: software reset (in CONFIG mode); CHIP_ID is silent for
        ~650 ms, then the chip takes no writes for a while (READY_MS)."""
        self.resets += 1
        try:
            self._write(SYS_TRIGGER, TRIGGER_RESET)
        except OSError:
            pass  # the chip may stop acknowledging mid-reset
        yield RESET_MIN_MS
        for w in self._wait_chip(False):
            yield w
        yield READY_MS

    def _init_job(self, level):
        # 1. The chip answers on page 0 (power-up takes ~400 ms).
        for w in self._wait_chip(level != LEVEL_RESET or self.resets > 0):
            yield w
        if level == LEVEL_CHECK and not self._was_silent:
            # A bus fault may have left the chip running as we set it up.
            st = self._st
            self._read_job(CALIB_STAT, st)
            if st[_ST_OPR_MODE] & 0x0F == self.mode and st[_ST_SYS_STATUS] == SYS_STATUS_FUSION:
                self._take_status()
                self._running()
                return
        if self._was_silent or level == LEVEL_RESET:
            # it has just come up (or may have, at boot): not ready for
            # writes yet although CHIP_ID answers
            yield READY_MS
        # 2. CONFIG mode (19 ms from an operating mode).
        self._write_job(OPR_MODE, MODE_CONFIG)
        yield TO_CONFIG_MS
        if level == LEVEL_RESET:
            # 3. Software reset.
            for w in self._reset_job():
                yield w
        for w in self._configure():
            yield w
        if self.sys_status == SYS_STATUS_ERROR and self.offsets_restored:
            # The chip refused the restored offsets: drop them (a reset
            # clears the chip's copy) rather than write them again forever.
            self._drop_offsets("the chip refused the saved offsets (SYS_ERR %d)" % self.sys_err)
            self._write_job(OPR_MODE, MODE_CONFIG)
            yield TO_CONFIG_MS
            for w in self._reset_job():
                yield w
            for w in self._configure():
                yield w
        self._running()

    def _configure(self):
        """Job part, in CONFIG mode after a reset or on a running chip:
        power, clock, units, axis remap, offsets, each read back, then the
        fusion mode and a status read (sys_status, sys_err)."""
        # 4. Normal power, page 0, external crystal (CONFIG mode only).
        self._write_job(PWR_MODE, PWR_NORMAL)
        yield SETTLE_MS
        self._write_job(PAGE_ID, 0)
        if self.crystal:
            for w in self._select_crystal():
                yield w
        if not self.crystal and self._read_trigger() & TRIGGER_EXT_CLOCK:
            self._write_job(SYS_TRIGGER, 0)  # internal oscillator
            yield SETTLE_MS
        # 5. Units and axis remap (CONFIG mode only), read back.
        self._write_job(UNIT_SEL, UNIT_SEL_VALUE)
        self._b1[0] = UNIT_SEL_VALUE
        self._read_back(UNIT_SEL, bytes(self._b1))
        want = bytes((self.axis_map[0], self.axis_map[1]))
        b = self._b2
        b[0] = want[0]
        b[1] = want[1]
        self._write_buf_job(AXIS_MAP_CONFIG, b)
        self._read_back(AXIS_MAP_CONFIG, want)
        # 6. Calibration offsets saved on the hat (CONFIG mode only), if
        # the chip will take them; read back.
        self.offsets_restored = False
        if self.offsets is not None and not offsets_valid(self.offsets):
            self._drop_offsets("saved offsets out of the chip's range")
        if self.offsets is not None:
            self._write_buf_job(OFFSETS, self.offsets)
            self._read_back(OFFSETS, self.offsets)
            self.offsets_restored = True
        # 7. Fusion mode (7 ms).
        self._write_job(OPR_MODE, self.mode)
        yield TO_OP_MS
        self._read_job(CALIB_STAT, self._st)
        self._take_status()

    def _read_trigger(self):
        self._read_job(SYS_TRIGGER, self._b1)
        return self._b1[0]

    def _clock_switching(self):
        self._read_job(SYS_CLK_STATUS, self._b1)
        return self._b1[0] & 1

    def _clock_settled(self):
        """Job part: wait until SYS_CLK_STATUS shows no clock switch under
        way, CLOCK_MS at most."""
        c = self._clock
        t0 = c.ticks_ms()
        while self._clock_switching() and c.ticks_diff(c.ticks_ms(), t0) < CLOCK_MS:
            yield SETTLE_MS

    def _select_crystal(self):
        """Job part: select the external 32 kHz crystal (datasheet 4.3.63:
        only while SYS_CLK_STATUS bit 0 is 0) and check that it took:
        the switch completes within CLOCK_MS and SYS_TRIGGER reads bit 7
        back (the check from Bosch's forum).  A board without the crystal
        fails it; then crystal = False and the chip is reset onto its
        internal oscillator (its fusion outputs zeros otherwise)."""
        for w in self._clock_settled():
            yield w
        self._write_job(SYS_TRIGGER, TRIGGER_EXT_CLOCK)
        yield SETTLE_MS
        for w in self._clock_settled():
            yield w
        if not self._clock_switching() and self._read_trigger() & TRIGGER_EXT_CLOCK:
            return
        self.crystal = False
        if self._log is not None:
            self._log("bno055: no 32 kHz crystal answers (SYS_CLK_STATUS 0x38): using the internal oscillator")
        for w in self._reset_job():
            yield w
        self._write_job(PWR_MODE, PWR_NORMAL)
        yield SETTLE_MS
        self._write_job(PAGE_ID, 0)

    def _read_back(self, reg, want):
        """Read len(want) bytes from reg; ReadbackError if they differ."""
        n = len(want)
        buf = self._off if n == OFFSETS_LEN else (self._b2 if n == 2 else self._b1)
        self._read_job(reg, buf)
        for i in range(n):
            if buf[i] != want[i]:
                self.readback_errors += 1
                raise ReadbackError("bno055: register 0x%02X reads 0x%02X after 0x%02X was written" % (reg + i, buf[i], want[i]))

    def _drop_offsets(self, why):
        self.offsets = None
        self.offsets_restored = False
        self.offsets_rejected = True
        if self._log is not None:
            self._log("bno055: %s: dropped; calibrate again (move the head in a figure-eight)" % why)

    def _running(self):
        self.ready = True
        self._fails = 0
        self._bad = 0

    def save_offsets(self):
        """Start a job that reads the calibration offsets (CONFIG mode for
        ~30 ms; the sampler flags those samples).  When it ends,
        new_offsets holds the 22 bytes.  False if a job is running."""
        if self._job is not None:
            return False
        self.ready = False
        self.save_failed = False
        self._saving = True
        self._job_level = LEVEL_CONFIGURE
        self._job = self._save_job()
        self._wake = self._clock.ticks_ms()
        return True

    def _save_job(self):
        self._write_job(OPR_MODE, MODE_CONFIG)
        yield TO_CONFIG_MS
        self._read_job(OFFSETS, self._off)
        data = bytes(self._off)
        self._write_job(OPR_MODE, self.mode)
        yield TO_OP_MS
        self._saving = False
        if offsets_valid(data):
            self.offsets = data
            self.new_offsets = data
        else:  # never store what the chip would refuse at the next boot
            self.save_failed = True
            self.fault = "bno055: the chip's offsets are out of range: not saved"
            if self._log is not None:
                self._log(self.fault)
        self._running()

    # -- sampling ---------------------------------------------------------------
    def read(self):
        """One burst read of the quaternion (0x20..0x27).  True on a good sample.

        On failure the last good values stay in qw..qz.  Bounded retries
        (at most `retries`, and only within read_budget_us), then a re-init
        after FAIL_LIMIT failed samples in a row.  Never raises (any
        exception from the bus counts as a failed try), and allocates
        nothing unless the bus raises.  Not ready with no job running (a
        job that could not go on) starts a full start-up.
        """
        if not self.ready:
            if self._job is None:
                self.restart(LEVEL_RESET)
            return False
        buf = self.buf
        c = self._clock
        t0 = t = c.ticks_us()
        tries = self.retries + 1
        while tries > 0:
            tries -= 1
            ms = c.ticks_ms()
            try:
                self._i2c.readfrom_mem_into(self.address, QUA_DATA, buf)
            except Exception:  # OSError from the bus; anything else alike
                self.i2c_errors += 1
                now = c.ticks_us()
                if c.ticks_diff(now, t0) + c.ticks_diff(now, t) > self.read_budget_us:
                    break  # another try would overrun the budget
                t = now
                continue
            self._fails = 0
            if not self._take_quaternion(buf):
                # all-zero or corrupt data: not a fusion output
                self.bad_samples += 1
                self._bad += 1
                if self._bad >= BAD_LIMIT:
                    self.restart(LEVEL_CONFIGURE)
                return False
            self.sample_ms = ms
            self._bad = 0
            self._unrecovered = 0
            return True
        self._fails += 1
        if self._fails >= FAIL_LIMIT:
            self.restart(LEVEL_CHECK)
        return False

    def _take_quaternion(self, buf):
        """Decode w, x, y, z from buf; keep them if |q| is plausible."""
        w = buf[0] | (buf[1] << 8)
        x = buf[2] | (buf[3] << 8)
        y = buf[4] | (buf[5] << 8)
        z = buf[6] | (buf[7] << 8)
        if w & 0x8000:
            w -= 0x10000
        if x & 0x8000:
            x -= 0x10000
        if y & 0x8000:
            y -= 0x10000
        if z & 0x8000:
            z -= 0x10000
        if not quaternion_plausible(w, x, y, z):
            return False
        self.qw = w
        self.qx = x
        self.qy = y
        self.qz = z
        return True

    def poll_status(self):
        """Read CALIB_STAT .. OPR_MODE (0x35..0x3D) in one transaction
        (about once a second): calib, sys_status, sys_err.

        A chip that reset itself reads idle in CONFIG mode; an error status
        or a wrong mode starts a recovery.  Returns True if the read worked.
        """
        st = self._st
        try:
            self._i2c.readfrom_mem_into(self.address, CALIB_STAT, st)
        except Exception:  # OSError from the bus; anything else alike
            self.i2c_errors += 1
            return False
        self._take_status()
        if self.ready:
            if st[_ST_SYS_STATUS] == SYS_STATUS_ERROR:
                if self.offsets_restored:
                    self._drop_offsets("the chip refused the saved offsets (SYS_ERR %d)" % st[_ST_SYS_ERR])
                self.restart(LEVEL_RESET)
            elif st[_ST_OPR_MODE] & 0x0F != self.mode or st[_ST_SYS_STATUS] == SYS_STATUS_IDLE:
                self.restart(LEVEL_CONFIGURE)
        return True

    def _take_status(self):
        st = self._st
        self.calib = st[_ST_CALIB]
        self.sys_status = st[_ST_SYS_STATUS]
        self.sys_err = st[_ST_SYS_ERR]

    def calibrated_to_save(self):
        """CALIB_STAT good enough to save the offsets: system, gyro and
        magnetometer 3 in NDOF (the accelerometer needs the six-position
        routine, which a head in a cap never does, and the saved offsets
        keep the accelerometer's from the last time it was done); system,
        gyro and accelerometer 3 in IMU (no magnetometer)."""
        mask = 0xFC if self.mode == MODE_IMU else 0xF3
        return self.calib & mask == mask

    def fully_calibrated(self):
        """CALIB_STAT says done: all four 3 in NDOF; sys, gyro, accel in IMU."""
        mask = 0xFC if self.mode == MODE_IMU else 0xFF
        return self.calib & mask == mask
