# Battery voltage of the TinyPICO: GPIO35 through a 442k/160k divider
# (board.py), read with the ESP32's calibrated ADC (read_uv()).
# The ESP32's ADC jitters by a few LSB from read to read (~3 mV of battery
# per LSB behind the divider), so one measurement is READS reads with the
# highest and lowest dropped and the rest averaged, then smoothed across
# measurements (1/SMOOTH of each new one, about once a second); a change
# of JUMP_MV or more (a charger plugged in, the first measurement) is
# taken at once.  Ints only: nothing is allocated.
# Runs under MicroPython and CPython; the ADC is passed in.

import board

HYSTERESIS_MV = 100
READS = 8  # ADC reads per measurement
SMOOTH = 4  # each measurement moves the reported mV by 1/SMOOTH of the change
JUMP_MV = 150  # a change this large is taken at once


def uv_to_mv(pin_uv):
    """Battery mV from the voltage at the pin, in uV (ints only)."""
    return pin_uv * board.BATTERY_DIVIDER_NUM // (board.BATTERY_DIVIDER_DEN * 1000)


class Battery:
    """adc: object with read_uv() (machine.ADC on the hat), or None.

    low_mv: below this the low flag is set; it clears HYSTERESIS_MV above.
    """

    def __init__(self, adc, low_mv=3500):
        self._adc = adc
        self.low_mv = low_mv
        self.mv = 0
        self.low = False

    def read_mv(self):
        """Measure (READS ADC reads, smoothed with the last measurements);
        returns the battery's mV (0 = not measured)."""
        if self._adc is None:
            self.mv = 0
            return 0
        try:
            mv = uv_to_mv(self._trimmed_uv())
        except (OSError, ValueError):
            mv = 0
        prev = self.mv
        if mv > 0 and prev > 0 and -JUMP_MV < mv - prev < JUMP_MV:
            mv = prev + (mv - prev) // SMOOTH if mv >= prev else prev - (prev - mv) // SMOOTH
        self.mv = mv
        if mv <= 0:
            self.low = False
        elif mv < self.low_mv:
            self.low = True
        elif mv > self.low_mv + HYSTERESIS_MV:
            self.low = False
        return mv

    def _trimmed_uv(self):
        """Mean of READS reads less the highest and the lowest, uV."""
        adc = self._adc
        lo = hi = adc.read_uv()
        total = lo
        for _ in range(READS - 1):
            v = adc.read_uv()
            total += v
            if v < lo:
                lo = v
            elif v > hi:
                hi = v
        return (total - lo - hi) // (READS - 2)
