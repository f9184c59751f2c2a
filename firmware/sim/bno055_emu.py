# A register-level Bosch BNO055 emulator for the fake I2C bus.
#
# It answers the registers the firmware uses (datasheet BST-BNO055-DS000-14,
# section 4 register map, page 0), follows the datasheet's timing (power-on
# ~400 ms and reset ~650 ms during which the chip does not acknowledge;
# CONFIG -> operating mode 7 ms, operating mode -> CONFIG 19 ms), models
# calibration progress, and produces fusion output at 100 Hz from a head
# trajectory:  trajectory(t_s) -> (yaw_deg, pitch_deg, roll_deg), in the
# convention of docs/orientation.md (pose.euler_to_quat).
#
# Strictness beyond the register map (issue 16, items 1, 6, 7):
# - offsets out of the datasheet's ranges (section 3.6.4, tables 3-16..3-24:
#   accel +/-4000 at the 4 G range the fusion modes use, mag +/-6400, gyro
#   +/-32000 at 2000 dps, accel radius +/-1000, mag radius +/-960) are stored
#   as written, but entering a fusion mode with them gives SYS_STATUS = 1
#   (system error) and SYS_ERR = 9 (fusion algorithm configuration error,
#   section 4.3.59) and no fusion output, as Bosch's forum reports;
# - calibration progresses as on the chip (Bosch's forum, Adafruit's
#   restore_offsets example): after a restore the magnetometer status starts
#   at 0 and needs mag_restore_s of fusion (the user moves the head) to reach
#   3; the accelerometer status counts the stable positions the trajectory
#   has held for 2 s (the six-position routine: 1-2 positions -> 1, 3-5 -> 2,
#   all 6 -> 3), so a head that only nods never gets past 1;
# - after power-on and after a reset CHIP_ID answers before the chip takes
#   writes: for ready_us (30 ms) after the first acknowledge, writes are
#   ignored (a "not-ready" violation).  Adafruit's driver waits 50 ms there;
# - crystal=False is a breakout without the 32 kHz crystal: selecting the
#   external clock (SYS_TRIGGER bit 7) never completes (SYS_CLK_STATUS bit 0
#   stays 1, "in configuration state", SYS_TRIGGER reads bit 7 back as 0, as
#   in Bosch's forum check) and the fusion outputs zeros (the boards that
#   "read all zero" with Adafruit's setExtCrystalUse(true)).  A reset clears
#   the selection;
# - an AXIS_MAP_CONFIG that maps one axis twice is not taken (datasheet 3.4:
#   the previous configuration is restored), so only a read-back sees it.
# - the axis remap (datasheet 3.4, AXIS_MAP_CONFIG 0x41: bits 1:0, 3:2, 5:4
#   name the sensor axis (0 x, 1 y, 2 z) that becomes the remapped x, y, z;
#   AXIS_MAP_SIGN 0x42: bits 2, 1, 0 negate the remapped x, y, z) is applied
#   to the output as the chip applies it to its sensor data before fusion.
#   placement is how the chip sits in the cap, given as the (AXIS_MAP_CONFIG,
#   AXIS_MAP_SIGN) of the datasheet's placement P0..P7 (table 3-5) that turns
#   the chip's axes into the head's (x forward, y left, z up); default P1,
#   the chip's reset value.  The quaternion is then that of the remapped
#   frame: q_head * q(M_placement * M_remap^T), so only the matching preset
#   gives the head's pose (issue 16 item 9).
#
# Faults it can inject: random bus errors (ETIMEDOUT / EIO / NACK) at a rate,
# chip self-resets at given times, a stuck bus (every transaction times
# out), and all-zero data.  It records the register traffic and every
# access that breaks a datasheet rule (`violations`), so tests can check
# the driver's sequence.
#
# Runs under MicroPython and CPython.  With table_s set the trajectory is
# evaluated once at construction and the read path allocates nothing (the
# firmware benchmark uses that).

import pose
from fake_i2c import EIO, ENODEV, ETIMEDOUT, Prng, rate_threshold

# Page 0 registers (datasheet table 4-2).
CHIP_ID = 0x00
PAGE_ID = 0x07
EUL_DATA = 0x1A
QUA_DATA = 0x20
TEMP = 0x34
CALIB_STAT = 0x35
ST_RESULT = 0x36
SYS_CLK_STATUS = 0x38
SYS_STATUS = 0x39
SYS_ERR = 0x3A
UNIT_SEL = 0x3B
OPR_MODE = 0x3D
PWR_MODE = 0x3E
SYS_TRIGGER = 0x3F
TEMP_SOURCE = 0x40
AXIS_MAP_CONFIG = 0x41
AXIS_MAP_SIGN = 0x42
OFFSETS = 0x55  # 0x55..0x6A, 22 bytes
OFFSETS_LEN = 22

MODE_CONFIG = 0x00
MODE_IMU = 0x08
MODE_NDOF_FMC_OFF = 0x0B
MODE_NDOF = 0x0C

CHIP_ID_VALUE = 0xA0
BOOT_US = 400000  # power-on to first acknowledge (datasheet table 0-2: 400 ms)
RESET_US = 650000  # SYS_TRIGGER reset to CHIP_ID readable (~650 ms)
TO_OP_US = 7000  # CONFIG -> any operating mode (table 3-6)
TO_CONFIG_US = 19000  # any operating mode -> CONFIG
FUSION_PERIOD_US = 10000  # 100 Hz fusion output
READY_US = 30000  # after CHIP_ID first answers: writes are ignored
CLK_SWITCH_US = 10000  # SYS_CLK_STATUS bit 0 after selecting the crystal
POSITION_HOLD_US = 2000000  # a stable position counts after 2 s
SYS_ERR_FUSION_CONFIG = 9  # SYS_ERR: fusion algorithm configuration error
# Offset and radius limits, int16 LE fields from 0x55 (datasheet 3.6.4).
OFFSET_LIMITS = (4000, 4000, 4000, 6400, 6400, 6400, 32000, 32000, 32000, 1000, 960)

# Registers writable in an operating mode; everything else only in CONFIG
# (datasheet 3.3: "all writable register map entries can be changed in
# CONFIGMODE", except OPR_MODE and the interrupt registers).
_WRITABLE_IN_OP = (PAGE_ID, OPR_MODE, SYS_TRIGGER)


def _defaults():
    r = bytearray(128)
    r[0x00] = CHIP_ID_VALUE
    r[0x01] = 0xFB  # ACC_ID
    r[0x02] = 0x32  # MAG_ID
    r[0x03] = 0x0F  # GYR_ID
    r[0x04] = 0x11  # SW_REV_ID_LSB
    r[0x05] = 0x03  # SW_REV_ID_MSB
    r[0x06] = 0x15  # BL_REV_ID
    r[TEMP] = 25
    r[ST_RESULT] = 0x0F  # all self tests passed
    r[UNIT_SEL] = 0x80  # reset value: Android orientation
    r[AXIS_MAP_CONFIG] = 0x24
    r[AXIS_MAP_SIGN] = 0x00
    return r


def _i16_le(regs, at, v):
    v &= 0xFFFF
    regs[at] = v & 0xFF
    regs[at + 1] = v >> 8


def _s16(regs, at):
    v = regs[at] | (regs[at + 1] << 8)
    return v - 0x10000 if v & 0x8000 else v


def offsets_in_range(regs, at=OFFSETS, limits=OFFSET_LIMITS):
    """True if the 22 offset bytes at regs[at:] are within the chip's
    ranges (limits, one per int16 field)."""
    for i in range(len(limits)):
        v = _s16(regs, at + 2 * i)
        if v > limits[i] or v < -limits[i]:
            return False
    return True


def _axis_map_ok(v):
    """AXIS_MAP_CONFIG v maps x, y, z onto three different axes."""
    a = v & 3
    b = (v >> 2) & 3
    c = (v >> 4) & 3
    return a != 3 and b != 3 and c != 3 and a != b and b != c and a != c


def remap_matrix(config, sign):
    """The signed permutation of an axis remap: row i is remapped axis i
    (x, y, z) as +-1 on the sensor axis it takes (datasheet 3.4)."""
    m = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    for i in range(3):
        m[i][(config >> (2 * i)) & 3] = -1 if sign & (4 >> i) else 1
    return m


def _matrix_quat(r):
    """(w, x, y, z) of a proper rotation matrix r (rows of ints or floats)."""
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0.0:
        k = 0.5 / (t + 1.0) ** 0.5
        return (0.25 / k, (r[2][1] - r[1][2]) * k, (r[0][2] - r[2][0]) * k, (r[1][0] - r[0][1]) * k)
    if r[0][0] >= r[1][1] and r[0][0] >= r[2][2]:
        k = 2.0 * (1.0 + r[0][0] - r[1][1] - r[2][2]) ** 0.5
        return ((r[2][1] - r[1][2]) / k, 0.25 * k, (r[0][1] + r[1][0]) / k, (r[0][2] + r[2][0]) / k)
    if r[1][1] >= r[2][2]:
        k = 2.0 * (1.0 + r[1][1] - r[0][0] - r[2][2]) ** 0.5
        return ((r[0][2] - r[2][0]) / k, (r[0][1] + r[1][0]) / k, 0.25 * k, (r[1][2] + r[2][1]) / k)
    k = 2.0 * (1.0 + r[2][2] - r[0][0] - r[1][1]) ** 0.5
    return ((r[1][0] - r[0][1]) / k, (r[0][2] + r[2][0]) / k, (r[1][2] + r[2][1]) / k, 0.25 * k)


def _qmul(a, b):
    return (
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


def _as_list(v):
    if v is None:
        return []
    if isinstance(v, (list, tuple)):
        return sorted(v)
    return [v]


def _us(s):
    return None if s is None else int(s * 1000000)


class BNO055Emulator:
    """A BNO055 on the fake bus.

    trajectory(t_s) -> (yaw_deg, pitch_deg, roll_deg); t_s counts from the
    emulator's power-on (its construction).  clock: the clock interface.
    seed: for the fault PRNG and the offsets the chip "learns".
    i2c_error_rate: chance that a transaction fails (ETIMEDOUT, EIO or NACK).
    reset_at_s: one time or a list of times the chip resets itself.
    stuck_from_s/stuck_until_s: the bus times out on every transaction.
    zero_from_s/zero_until_s: fusion data registers read all zero.
    calib_s: fusion running time until gyro, magnetometer and system are
    calibrated (the figure-eight done; from scratch).
    mag_restore_s: fusion running time after a restore until the
    magnetometer (and the system) status is 3 again.
    crystal: False for a breakout without the 32 kHz crystal.
    ready_us: after CHIP_ID first answers, writes are ignored this long.
    offset_limits: the 11 field limits the chip enforces (a chip that
    refuses offsets the firmware's own check lets through, for tests).
    boot_us: power-on time during which the chip does not acknowledge.
    table_s: precompute the trajectory for this many seconds (looped) so
    reads allocate nothing.
    record/log_limit: keep the first log_limit transactions in .log as
    ("r", reg, nbytes, t_us) / ("w", reg, bytes, t_us).
    """

    def __init__(
        self,
        trajectory,
        clock,
        address=0x28,
        seed=1,
        i2c_error_rate=0.0,
        reset_at_s=None,
        stuck_from_s=None,
        stuck_until_s=None,
        zero_from_s=None,
        zero_until_s=None,
        calib_s=2.0,
        mag_restore_s=3.0,
        crystal=True,
        ready_us=READY_US,
        offset_limits=OFFSET_LIMITS,
        boot_us=BOOT_US,
        table_s=None,
        record=True,
        log_limit=600,
        placement=(0x24, 0x00),
    ):
        self.trajectory = trajectory
        self.placement = remap_matrix(placement[0], placement[1])
        self._remap_key = -1  # (AXIS_MAP_CONFIG << 8 | SIGN) self._remap_q is for
        self._remap_q = None  # the output rotation, None = identity
        self.clock = clock
        self.address = address
        self._prng = Prng(seed)
        self._err_threshold = rate_threshold(i2c_error_rate)
        self._resets = [_us(s) for s in _as_list(reset_at_s)]
        self._stuck_from = _us(stuck_from_s)
        self._stuck_until = _us(stuck_until_s)
        self._zero_from = _us(zero_from_s)
        self._zero_until = _us(zero_until_s)
        self._calib_us = int(calib_s * 1000000)
        self._mag_restore_us = int(mag_restore_s * 1000000)
        self.crystal = crystal
        self.ready_us = ready_us
        self.offset_limits = offset_limits
        self.record = record
        self.log_limit = log_limit
        # Preallocated: a list that grows while samples allocate garbage
        # fragments the unix port's heap until the growth fails.
        self._log = [None] * log_limit
        self._log_n = 0
        self.violations = []
        self.resets = 0  # resets so far (self and commanded)
        self.errors_injected = 0
        p = Prng(seed ^ 0x5A5A5A5A)
        o = bytearray(OFFSETS_LEN)
        for i in range(len(OFFSET_LIMITS)):
            lim = OFFSET_LIMITS[i]
            v = p.below(lim) - lim // 2 if i < 9 else 400 + p.below(500)
            _i16_le(o, 2 * i, v)
        self.true_offsets = bytes(o)  # what the chip learns: in range
        self._last_tick = clock.ticks_us()
        self._t_us = 0
        self._table = None
        if table_s is not None:
            self._build_table(table_s)
        self._power_up(boot_us)

    # -- state ---------------------------------------------------------------
    def _power_up(self, silent_us):
        self._regs = _defaults()
        self._page1 = bytearray(128)
        self._page = 0
        self._silent_until = self._t_us + silent_us
        self._mode = MODE_CONFIG
        self._mode_from = self._t_us
        self._busy_until = self._t_us
        self._fusion_since = None
        self._calib_base = 0
        self._restored = False
        self._restored_at = 0
        self._learned = False  # calibration time when offsets were restored
        self._tick = -1
        self.ext_clock = False
        self._clk_since = None  # when the external clock was selected
        self.fusion_error = False
        self._pos = -1  # stable position (gravity axis) and since when
        self._pos_since = 0
        self._pos_mask = 0  # positions held for POSITION_HOLD_US

    def _build_table(self, seconds):
        n = int(seconds * 100)
        t = bytearray(8 * n)
        for i in range(n):
            q = pose.quat_to_registers(*pose.euler_to_quat(*self.trajectory(i * 0.01)))
            for k in range(4):
                _i16_le(t, 8 * i + 2 * k, q[k])
        self._table = t
        self._table_n = n

    def elapsed_s(self):
        return self._t_us / 1e6

    def _now(self):
        c = self.clock
        now = c.ticks_us()
        self._t_us += c.ticks_diff(now, self._last_tick)
        self._last_tick = now
        t = self._t_us
        resets = self._resets
        while resets and resets[0] <= t:
            at = resets.pop(0)
            self._reset(at)
        return t

    def _reset(self, at):
        self.resets += 1
        saved = self._t_us
        self._t_us = at
        self._power_up(RESET_US)
        self._t_us = saved

    def fusion_running(self, t=None):
        if t is None:
            t = self._now()
        return MODE_IMU <= self._mode <= MODE_NDOF and t >= self._mode_from

    def _calib_elapsed(self, t):
        e = self._calib_base
        if self._fusion_since is not None:
            e += t - self._fusion_since
        return e

    def _update(self, t):
        """Bring fusion output, calibration and status up to time t."""
        regs = self._regs
        regs[SYS_CLK_STATUS] = 0
        if self._clk_since is not None and (not self.crystal or t - self._clk_since < CLK_SWITCH_US):
            regs[SYS_CLK_STATUS] = 1  # the clock switch has not completed
        running = MODE_IMU <= self._mode <= MODE_NDOF and t >= self._mode_from
        if running and self.fusion_error:
            regs[SYS_STATUS] = 1  # system error
            regs[SYS_ERR] = SYS_ERR_FUSION_CONFIG
            return
        if running and self._fusion_since is None:
            self._fusion_since = self._mode_from
        if not running:
            regs[SYS_STATUS] = 0 if self._mode == MODE_CONFIG else 6
            return
        regs[SYS_STATUS] = 5  # fusion algorithm running
        tick = t // FUSION_PERIOD_US
        if tick == self._tick:
            return
        self._tick = tick
        if self.ext_clock and not self.crystal:
            for i in range(8):  # no clock for the fusion: all zero
                regs[QUA_DATA + i] = 0
            return
        # quaternion
        table = self._table
        rq = self._remap(t)
        if rq is not None:
            self._write_remapped(regs, rq, tick)
        elif table is not None:
            base = 8 * (tick % self._table_n)
            for i in range(8):
                regs[QUA_DATA + i] = table[base + i]
        else:
            ts = tick * FUSION_PERIOD_US / 1e6
            ypr = self.trajectory(ts)
            q = pose.quat_to_registers(*pose.euler_to_quat(ypr[0], ypr[1], ypr[2]))
            for k in range(4):
                _i16_le(regs, QUA_DATA + 2 * k, q[k])
            yaw = ypr[0] % 360.0
            _i16_le(regs, EUL_DATA, int(yaw * 16))
            _i16_le(regs, EUL_DATA + 2, int(ypr[2] * 16))
            _i16_le(regs, EUL_DATA + 4, int(ypr[1] * 16))
        self._track_position(t)
        regs[CALIB_STAT] = self._calib_stat(t)

    def _remap(self, t):
        """The output rotation q(M_placement * M_remap^T) for the remap
        registers now, or None when it is the identity (the firmware wrote
        the placement's own preset).  Allocates nothing unless they changed."""
        regs = self._regs
        key = (regs[AXIS_MAP_CONFIG] << 8) | regs[AXIS_MAP_SIGN]
        if key != self._remap_key:
            self._remap_key = key
            self._remap_q = self._remap_rotation(regs[AXIS_MAP_CONFIG], regs[AXIS_MAP_SIGN], t)
        return self._remap_q

    def _remap_rotation(self, config, sign, t):
        # kept out of _remap: its comprehensions would make _remap allocate
        # closure cells on every call under MicroPython
        p = self.placement
        f = remap_matrix(config, sign)
        c = [[sum(p[i][k] * f[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        det = (
            c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1])
            - c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0])
            + c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0])
        )
        if det < 0:
            # a mirrored frame: the datasheet's presets never give one
            self._violation("left-handed axis remap", AXIS_MAP_CONFIG, t)
            c = [[-v for v in row] for row in c]
        if c[0][0] == 1 and c[1][1] == 1 and c[2][2] == 1:
            return None
        return _matrix_quat(c)

    def _write_remapped(self, regs, rq, tick):
        ypr = self.trajectory(tick * FUSION_PERIOD_US / 1e6)
        q = _qmul(pose.euler_to_quat(ypr[0], ypr[1], ypr[2]), rq)
        r = pose.quat_to_registers(q[0], q[1], q[2], q[3])
        for k in range(4):
            _i16_le(regs, QUA_DATA + 2 * k, r[k])
        e = pose.quat_to_euler(q[0], q[1], q[2], q[3])
        _i16_le(regs, EUL_DATA, int((e[0] % 360.0) * 16))
        _i16_le(regs, EUL_DATA + 2, int(e[2] * 16))
        _i16_le(regs, EUL_DATA + 4, int(e[1] * 16))

    def _track_position(self, t):
        """The six-position routine: which axis gravity lies along (from the
        quaternion registers, ints only), held for POSITION_HOLD_US."""
        regs = self._regs
        w = _s16(regs, QUA_DATA) >> 7
        x = _s16(regs, QUA_DATA + 2) >> 7
        y = _s16(regs, QUA_DATA + 4) >> 7
        z = _s16(regs, QUA_DATA + 6) >> 7
        # gravity (world +z) in the sensor frame, 1.0 = 2**14
        gx = 2 * (x * z - w * y)
        gy = 2 * (y * z + w * x)
        gz = w * w - x * x - y * y + z * z
        lim = 13107  # 0.8 g: clearly along one axis
        pos = -1
        if gz >= lim:
            pos = 0
        elif gz <= -lim:
            pos = 1
        elif gx >= lim:
            pos = 2
        elif gx <= -lim:
            pos = 3
        elif gy >= lim:
            pos = 4
        elif gy <= -lim:
            pos = 5
        if pos != self._pos:
            self._pos = pos
            self._pos_since = t
        elif pos >= 0 and t - self._pos_since >= POSITION_HOLD_US:
            self._pos_mask |= 1 << pos

    def _calib_stat(self, t):
        """CALIB_STAT: sys 7:6, gyro 5:4, accel 3:2, mag 1:0."""
        e = self._calib_elapsed(t)
        imu = self._mode == MODE_IMU
        full = self._calib_us
        gyro = 3 if e >= full // 6 else 0
        if self._restored:
            # restored offsets: gyro back at once, magnetometer from 0
            gyro = 3
            m = e - self._restored_at
            mag = 0 if m < 0 else (3 * m) // self._mag_restore_us if self._mag_restore_us > 0 else 3
        else:
            mag = (4 * e) // (3 * full) * 3 if full > 0 else 3  # 3 at 3/4 of calib_s
        if mag > 3:
            mag = 3
        n = 0
        m = self._pos_mask
        while m:
            n += m & 1
            m >>= 1
        accel = 3 if n == 6 else (2 if n >= 3 else (1 if n >= 1 else 0))
        if imu:
            mag = 0
            sys = gyro if gyro < accel else accel
        else:
            sys = gyro if gyro < mag else mag
            if not self._restored and e < full:
                sys = 0  # from scratch the system is last
        if sys == 3 and not self._restored and not self._learned:
            self._learned = True
            o = self.true_offsets
            for i in range(OFFSETS_LEN):
                self._regs[OFFSETS + i] = o[i]
        return (sys << 6) | (gyro << 4) | (accel << 2) | mag

    def _fault(self, t):
        """Raise the injected bus fault for a transaction at time t, if any."""
        if self._stuck_from is not None and self._stuck_from <= t and (self._stuck_until is None or t < self._stuck_until):
            self.errors_injected += 1
            raise OSError(ETIMEDOUT)
        if t < self._silent_until:
            raise OSError(ENODEV)  # booting: no acknowledge
        if self._err_threshold and self._prng.chance(self._err_threshold):
            self.errors_injected += 1
            k = self._prng.below(10)
            raise OSError(ETIMEDOUT if k < 5 else (EIO if k < 8 else ENODEV))

    def _zeroed(self, t):
        return self._zero_from is not None and self._zero_from <= t and (self._zero_until is None or t < self._zero_until)

    def _violation(self, what, reg, t):
        if len(self.violations) < 100:
            self.violations.append((what, reg, t))

    # -- bus interface -------------------------------------------------------
    def read_into(self, reg, buf):
        t = self._now()
        self._fault(t)
        n = len(buf)
        if self.record and self._log_n < self.log_limit:
            self._log[self._log_n] = ("r", reg, n, t)
            self._log_n += 1
        if t < self._busy_until:
            self._violation("busy", reg, t)
        if self._page == 1:
            regs = self._page1
            regs[PAGE_ID] = 1
        else:
            regs = self._regs
            self._update(t)
        zero = self._page == 0 and self._zeroed(t)
        i = 0
        while i < n:
            r = (reg + i) & 0x7F
            if zero and EUL_DATA <= r < TEMP:
                buf[i] = 0
            else:
                buf[i] = regs[r]
            i += 1

    def write(self, reg, data):
        t = self._now()
        self._fault(t)
        if self.record and self._log_n < self.log_limit:
            self._log[self._log_n] = ("w", reg, bytes(data), t)
            self._log_n += 1
        if t < self._busy_until:
            self._violation("busy", reg, t)
        if self._page == 0:
            self._update(t)
        if t < self._silent_until + self.ready_us:
            # CHIP_ID answers but the chip does not take writes yet; a
            # PAGE_ID <- 0 on page 0 (the probe) changes nothing anyway.
            if not (reg == PAGE_ID and self._page == 0 and len(data) == 1 and data[0] == 0):
                self._violation("not-ready", reg, t)
            return
        for i in range(len(data)):
            self._write_reg((reg + i) & 0x7F, data[i], t)

    def _write_reg(self, reg, v, t):
        if reg == PAGE_ID:
            self._page = v & 1
            return
        if self._page == 1:
            if self._mode != MODE_CONFIG:
                self._violation("config-only", 0x80 | reg, t)
                return
            self._page1[reg] = v
            return
        regs = self._regs
        if reg == OPR_MODE:
            self._set_mode(v & 0x0F, t)
            regs[OPR_MODE] = v & 0x0F
            return
        if reg == SYS_TRIGGER:
            if v & 0x20:  # RST_SYS
                self.resets += 1
                self._t_us = t
                self._power_up(RESET_US)
                return
            if self._mode != MODE_CONFIG:
                if v & 0x80:
                    self._violation("config-only", reg, t)
                return
            ext = bool(v & 0x80)
            if ext and not self.ext_clock:
                self._clk_since = t
            elif not ext:
                self._clk_since = None
            self.ext_clock = ext
            # without a crystal the selection does not take (reads 0)
            regs[SYS_TRIGGER] = 0x80 if ext and self.crystal else 0
            return
        if self._mode != MODE_CONFIG:
            self._violation("config-only", reg, t)
            return
        if reg in (CHIP_ID, 1, 2, 3, 4, 5, 6) or EUL_DATA <= reg <= SYS_ERR:
            self._violation("read-only", reg, t)
            return
        if reg == AXIS_MAP_CONFIG and not _axis_map_ok(v):
            # datasheet 3.4: one axis mapped twice (or the value 11) is an
            # invalid condition and the previous configuration is restored
            return
        regs[reg] = v
        if OFFSETS <= reg < OFFSETS + OFFSETS_LEN:
            if not self._restored:
                self._restored_at = self._calib_base
            self._restored = True

    def _set_mode(self, new, t):
        old = self._mode
        if new == old:
            return
        if old == MODE_CONFIG:
            delay = TO_OP_US
        elif new == MODE_CONFIG:
            delay = TO_CONFIG_US
        else:
            delay = TO_CONFIG_US + TO_OP_US
            self._violation("op-to-op", OPR_MODE, t)
        if self._fusion_since is not None:
            self._calib_base += t - self._fusion_since
            self._fusion_since = None
        if old == MODE_CONFIG:
            # the fusion takes the offsets as they are now (range-checked)
            self.fusion_error = not offsets_in_range(self._regs, OFFSETS, self.offset_limits)
            if self.fusion_error:
                for i in range(8):
                    self._regs[QUA_DATA + i] = 0
        else:
            self.fusion_error = False
            self._regs[SYS_ERR] = 0
        self._mode = new
        self._mode_from = t + delay
        self._busy_until = t + delay
        self._tick = -1

    # -- helpers for tests ---------------------------------------------------
    @property
    def log(self):
        """The recorded transactions, oldest first (a new list)."""
        return self._log[: self._log_n]

    def clear_log(self):
        self._log_n = 0

    def expected_registers(self, t_s):
        """QUA register values the chip outputs at emulator time t_s."""
        tick = int(round(t_s * 1000000)) // FUSION_PERIOD_US
        ypr = self.trajectory(tick * FUSION_PERIOD_US / 1e6)
        return pose.quat_to_registers(*pose.euler_to_quat(ypr[0], ypr[1], ypr[2]))

    def writes(self):
        """[(reg, bytes)] of the recorded writes, in order."""
        return [(e[1], e[2]) for e in self.log if e[0] == "w"]
