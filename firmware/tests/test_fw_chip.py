# The BNO055 emulator as strict as the chip (issue 16, firmware items 1, 6
# and 7), and the firmware against it: offsets the chip refuses, a
# realistic calibration progression and the save policy that works with
# it, the not-ready window after CHIP_ID answers, a breakout without the
# 32 kHz crystal, configuration registers read back, and the axis remap
# of each mounting preset end to end (item 9).
# Runs under pytest and in the MicroPython VM (tools/mptest.py).

import math
import struct
from binascii import crc32

import bno055
import bno055_emu
import calib_store
import config
import pose
from bno055_emu import OFFSET_LIMITS, BNO055Emulator
from calib_store import MemoryStore
from fake_clock import FakeClock
from fake_i2c import FakeI2C
from fwtest import raises
from hatrig import Rig, head_motion

ADDR = 0x28
# In range: accel 40, 41, 42; mag 43..45; gyro 46..48; radii 49, 50.
GOOD = b"(\x00)\x00*\x00+\x00,\x00-\x00.\x00/\x000\x001\x002\x00"


def _fields(values):
    b = bytearray(22)
    for i in range(11):
        v = values[i] & 0xFFFF
        b[2 * i] = v & 0xFF
        b[2 * i + 1] = v >> 8
    return bytes(b)


# magnetometer x offset 7000 > 6400 (datasheet 3.6.4.2): the chip refuses it
BAD_MAG = _fields((10, -20, 30, 7000, 0, 0, 1, 2, 3, 500, 600))


def _raw_blob(offsets):
    """What an older firmware's calib.bin holds: magic, bytes, CRC, with no
    range check (calib_store.encode refuses such bytes now)."""
    body = calib_store.MAGIC + offsets
    return body + struct.pack("<I", crc32(body) & 0xFFFFFFFF)


def _setup(**kw):
    clock = FakeClock()
    emu = BNO055Emulator(head_motion, clock, **kw)
    bus = FakeI2C([emu], clock=clock, us_per_byte=23)
    return clock, emu, bus


def _reg(bus, reg):
    b = bytearray(1)
    bus.readfrom_mem_into(ADDR, reg, b)
    return b[0]


def _to_fusion(clock, emu, bus, offsets):
    """Bring the emulator up by hand (no firmware) and start NDOF."""
    clock.sleep_ms(500)  # power-on and the not-ready window
    bus.writeto_mem(ADDR, 0x55, offsets)
    bus.writeto_mem(ADDR, 0x3D, b"\x0c")
    clock.sleep_ms(20)


# -- item 1: offsets the chip refuses ------------------------------------------
def test_emulator_refuses_out_of_range_offsets_when_the_fusion_starts():
    clock, emu, bus = _setup()
    _to_fusion(clock, emu, bus, BAD_MAG)
    assert _reg(bus, 0x39) == 1 and _reg(bus, 0x3A) == 9  # error, fusion config error
    q = bytearray(8)
    bus.readfrom_mem_into(ADDR, 0x20, q)
    assert q == bytearray(8)  # no fusion output
    clock, emu, bus = _setup()
    _to_fusion(clock, emu, bus, GOOD)
    assert _reg(bus, 0x39) == 5 and _reg(bus, 0x3A) == 0
    # each limit is inclusive: at the limit runs, one beyond is refused
    for i in range(11):
        for v, ok in ((OFFSET_LIMITS[i], True), (-OFFSET_LIMITS[i] - 1, False)):
            vals = [0] * 11
            vals[i] = v
            clock, emu, bus = _setup()
            _to_fusion(clock, emu, bus, _fields(vals))
            assert (_reg(bus, 0x39) == 5) == ok, (i, v)
            assert bno055.offsets_valid(_fields(vals)) == ok, (i, v)


def test_calib_store_refuses_to_save_or_load_offsets_the_chip_refuses():
    assert raises(ValueError, calib_store.encode, BAD_MAG)
    store = MemoryStore()
    assert raises(ValueError, store.save, BAD_MAG) and store.blob is None
    assert calib_store.decode(_raw_blob(BAD_MAG)) is None
    assert calib_store.decode(_raw_blob(GOOD)) == GOOD
    assert not bno055.offsets_valid(GOOD[:21]) and not bno055.offsets_valid(None)


def test_bad_offsets_in_an_old_calib_file_are_never_written_to_the_chip():
    store = MemoryStore()
    store.blob = _raw_blob(BAD_MAG)  # written by a firmware without the check
    rig = Rig(store=store, keep=False)
    rig.run(until_s=6.0)
    s = rig.sampler.sensor
    assert s.ready and not s.offsets_restored
    assert (0x55, BAD_MAG) not in rig.emu.writes()
    assert rig.emu.resets == 1 and s.resets == 1  # the boot's reset only
    assert rig.emu.violations == []


def test_offsets_the_chip_refuses_after_a_restore_are_dropped_not_rewritten():
    # A chip stricter than the firmware's check (a mag offset limit of 40):
    # the saved offsets pass bno055.offsets_valid but the fusion refuses them.
    limits = (4000, 4000, 4000, 40, 40, 40, 32000, 32000, 32000, 1000, 960)
    store = MemoryStore(GOOD)
    rig = Rig(store=store, emu={"offset_limits": limits, "calib_s": 60.0}, keep=False)
    rig.run(until_s=8.0)
    s = rig.sampler.sensor
    assert s.ready and rig.emu.fusion_running() and not rig.emu.fusion_error
    assert s.offsets is None and not s.offsets_restored
    assert store.load() is None  # dropped from the hat's store too: not at the next boot
    # written once, refused once, then one more reset: no reset loop
    assert [w for w in rig.emu.writes() if w[0] == 0x55] == [(0x55, GOOD)]
    assert s.resets == 2 and rig.emu.resets == 2
    assert any("refused the saved offsets (SYS_ERR 9)" in m for m in rig.logs)
    # and the hat streams good samples after it
    n = rig.sampler.samples
    faults = rig.sampler.fault_frames
    rig.run(n + 100)
    assert rig.sampler.fault_frames == faults


def test_the_save_job_never_stores_offsets_the_chip_would_refuse():
    clock, emu, bus = _setup(calib_s=1.0)
    emu.true_offsets = BAD_MAG  # what this chip learns (a broken chip)
    drv = bno055.BNO055(bus, clock)
    assert drv.begin(3000)
    clock.sleep_ms(1100)
    assert drv.read() and drv.poll_status() and drv.calibrated_to_save()
    assert drv.save_offsets()
    for _ in range(100):
        if drv.service():
            break
        clock.sleep_ms(1)
    assert drv.ready and drv.save_failed and drv.new_offsets is None
    assert drv.offsets is None


# -- item 6: calibration as slow as the chip's -------------------------------
def six_positions(t):
    """Hold each of the six faces up for 3 s (the accelerometer routine),
    then nod."""
    faces = ((0, 0, 0), (0, 0, 180), (0, 90, 0), (0, -90, 0), (0, 0, 90), (0, 0, -90))
    k = int(t // 3.0)
    if k < 6:
        return faces[k]
    return (0.0, 10.0 * math.sin(t), 0.0)


def _calib_at(emu, bus, clock, t_s):
    while emu.elapsed_s() < t_s:
        clock.sleep_ms(50)
        bus.readfrom_mem_into(ADDR, 0x20, bytearray(8))  # the fusion runs on
    return _reg(bus, 0x35)


def test_emulator_after_a_restore_the_magnetometer_starts_at_0():
    clock, emu, bus = _setup(calib_s=2.0, mag_restore_s=3.0)
    _to_fusion(clock, emu, bus, GOOD)
    c = _reg(bus, 0x35)
    assert c & 0x03 == 0 and c >> 6 == 0  # mag 0, system 0
    assert (c >> 4) & 3 == 3  # the restored gyro offsets hold at once
    c = _calib_at(emu, bus, clock, 0.52 + 1.5)
    assert 0 < c & 0x03 < 3
    c = _calib_at(emu, bus, clock, 0.52 + 3.1)
    assert c & 0x03 == 3 and c >> 6 == 3
    # a nodding head never gets the accelerometer past 1
    assert (c >> 2) & 3 <= 1


def test_emulator_the_accelerometer_needs_the_six_positions():
    clock = FakeClock()
    emu = BNO055Emulator(six_positions, clock, calib_s=1.0)
    bus = FakeI2C([emu], clock=clock, us_per_byte=23)
    clock.sleep_ms(500)
    bus.writeto_mem(ADDR, 0x3D, b"\x0c")
    levels = []
    for t in (2.9, 5.9, 8.9, 11.9, 14.9, 17.9, 19.0):
        levels.append((_calib_at(emu, bus, clock, t) >> 2) & 3)
    # 1 after one position held 2 s, 2 from the third, 3 only after all six
    assert levels[0] == 1 and levels[2] == 2 and levels[4] == 2
    assert levels[5] == 3 and levels[6] == 3, levels


def test_the_hat_saves_when_system_gyro_and_magnetometer_are_calibrated():
    # The user does the figure-eight but not the six-position routine (a
    # head in a cap cannot): the accelerometer stays below 3.
    rig = Rig(emu={"calib_s": 3.0}, keep=False)
    rig.run(until_s=6.0)
    s = rig.sampler.sensor
    assert s.calib & 0xF3 == 0xF3 and (s.calib >> 2) & 3 < 3
    assert rig.store.saves == 1 and rig.store.load() == rig.emu.true_offsets
    assert rig.sampler.calib_saves == 1


def test_restored_offsets_are_not_saved_again_while_the_magnetometer_catches_up():
    store = MemoryStore(GOOD)
    rig = Rig(store=store, emu={"mag_restore_s": 4.0}, keep=False)
    rig.run(until_s=3.0)
    s = rig.sampler.sensor
    assert s.offsets_restored and s.calib & 0x03 < 3 and not s.calibrated_to_save()
    assert store.saves == 0
    rig.run(until_s=7.0)
    assert s.calibrated_to_save() and store.load() == GOOD


# -- item 7: not ready, no crystal, read back --------------------------------
def test_no_write_lands_in_the_not_ready_window_after_chip_id_answers():
    for ready_us in (30000, 45000):
        clock, emu, bus = _setup(ready_us=ready_us)
        drv = bno055.BNO055(bus, clock)
        assert drv.begin(3000)
        assert emu.violations == [], (ready_us, emu.violations)
        assert _reg(bus, 0x3B) == 0x00 and drv.readback_errors == 0  # UNIT_SEL took
        assert emu.resets == 1 and drv.resets == 1  # the reset write landed


def test_a_write_the_chip_did_not_take_is_read_back_and_reported():
    # The chip keeps its previous AXIS_MAP_CONFIG for a map with one axis
    # twice (datasheet 3.4).  The constructor refuses such a map; set past
    # it, it stands for any configuration write that does not land.
    assert raises(ValueError, bno055.BNO055, None, FakeClock(), 0x28, bno055.MODE_NDOF, (0x00, 0))
    clock, emu, bus = _setup()
    logs = []
    drv = bno055.BNO055(bus, clock, log=logs.append)
    drv.axis_map = (0x00, 0x00)  # x, x, x
    assert not drv.begin(3000)  # never reports ready on a wrong remap
    assert not emu.fusion_running()  # stays in CONFIG, retrying
    n = drv.readback_errors
    assert n >= 3  # each retry is a whole start-up with a reset (~0.75 s)
    assert drv.fault == "bno055: register 0x41 reads 0x24 after 0x00 was written"
    # logged at the 1st, 2nd, 4th, 8th ... failure, not at every retry
    assert len([m for m in logs if m == drv.fault]) == len([k for k in range(1, n + 1) if k & (k - 1) == 0])
    drv.axis_map = (0x21, 0x04)  # fixed (P0): the next retry configures it
    for _ in range(400):
        drv.service()
        clock.sleep_ms(5)
    assert drv.ready and emu.fusion_running() and drv.readback_errors == n
    b = bytearray(2)
    bus.readfrom_mem_into(ADDR, 0x41, b)
    assert b == bytearray(b"\x21\x04")


def test_the_crystal_is_checked_after_it_is_selected():
    clock, emu, bus = _setup()
    drv = bno055.BNO055(bus, clock)
    assert drv.begin(3000)
    assert drv.crystal and emu.ext_clock
    sel = [i for i, e in enumerate(emu.log) if e[0] == "w" and e[1] == 0x3F and e[2] == b"\x80"][0]
    after = [e for e in emu.log[sel + 1 :] if e[0] == "r"]
    assert after[0][1] == 0x38 and after[0][3] - emu.log[sel][3] >= 10000  # SYS_CLK_STATUS, 10 ms on
    assert 0x3F in [e[1] for e in after[:3]]  # SYS_TRIGGER read back


def test_a_breakout_without_the_crystal_runs_on_the_internal_oscillator():
    clock, emu, bus = _setup(crystal=False)
    logs = []
    drv = bno055.BNO055(bus, clock, log=logs.append)
    assert drv.begin(4000)
    assert not drv.crystal and not emu.ext_clock
    assert any("no 32 kHz crystal" in m for m in logs)
    good = 0
    for _ in range(50):
        clock.sleep_ms(10)
        if drv.read():
            good += 1
            assert (drv.qw, drv.qx, drv.qy, drv.qz) == emu.expected_registers(emu.elapsed_s())
    assert good == 50 and drv.bad_samples == 0
    assert emu.violations == []


def test_the_hat_streams_from_a_breakout_without_the_crystal():
    rig = Rig(emu={"crystal": False, "calib_s": 60.0}, keep=False)  # no save job meanwhile
    rig.run(until_s=4.0)
    s = rig.sampler.sensor
    assert s.ready and not s.crystal and s.bad_samples == 0
    n = rig.sampler.samples
    faults = rig.sampler.fault_frames
    rig.run(n + 100)
    assert rig.sampler.fault_frames == faults


# -- the axis remap, end to end (datasheet 3.4; issue 16 item 9) --------------


def _tilted(pitch, roll):
    return lambda t: (30.0, pitch, roll)


def _head_angles(rig):
    """(pitch, roll) of the last orientation frame, as the host computes them."""
    f = rig.orientation()[-1]
    s = 1.0 / 16384.0
    yaw, pitch, roll = pose.quat_to_euler(f[3] * s, f[4] * s, f[5] * s, f[6] * s)
    return pitch, roll


def test_each_mounting_preset_gives_the_head_s_pitch_and_roll():
    for name in sorted(config.MOUNTINGS):
        for pitch, roll in ((20.0, 0.0), (0.0, 20.0), (-15.0, -25.0)):
            rig = Rig(
                trajectory=_tilted(pitch, roll),
                config={"mounting": name},
                emu={"placement": config.MOUNTINGS[name]},
            )
            rig.run(until_s=1.5)
            p, r = _head_angles(rig)
            assert abs(p - pitch) < 0.5 and abs(r - roll) < 0.5, (name, pitch, roll, p, r)


def test_a_wrong_mounting_preset_turns_a_nod_into_something_else():
    # the chip sits as P3 (turned 90 degrees about z) but config says P1:
    # a nod forward shows up as a roll, and a tilt to the right as a nod back
    emu = {"placement": config.MOUNTINGS["P3"]}
    rig = Rig(trajectory=_tilted(20.0, 0.0), config={"mounting": "P1"}, emu=emu)
    rig.run(until_s=1.5)
    p, r = _head_angles(rig)
    assert abs(p) < 0.5 and abs(abs(r) - 20.0) < 0.5, (p, r)
    rig = Rig(trajectory=_tilted(0.0, 20.0), config={"mounting": "P1"}, emu=emu)
    rig.run(until_s=1.5)
    p, r = _head_angles(rig)
    assert abs(abs(p) - 20.0) < 0.5 and abs(r) < 0.5, (p, r)
    # upside down (P5: z flipped) under the default preset: the nod's sign flips
    rig = Rig(trajectory=_tilted(20.0, 0.0), config={"mounting": "P1"}, emu={"placement": config.MOUNTINGS["P5"]})
    rig.run(until_s=1.5)
    p, r = _head_angles(rig)
    assert not (abs(p - 20.0) < 0.5 and abs(r) < 0.5), (p, r)


def test_the_remap_matrix_follows_the_datasheet_bits():
    assert bno055_emu.remap_matrix(0x24, 0x00) == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]  # P1, reset value
    # P0: x <- -y, y <- x, z <- z
    assert bno055_emu.remap_matrix(0x21, 0x04) == [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    # P5: x <- y, y <- x, z <- -z
    assert bno055_emu.remap_matrix(0x21, 0x01) == [[0, 1, 0], [1, 0, 0], [0, 0, -1]]
