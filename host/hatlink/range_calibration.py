"""Guided range calibration: the user's own comfortable tilt range per direction.

The paper's future work: a participant with limited roll wanted a smaller
range to reach full speed.  HAT2 calibrated per user: first the neutral
pose, then the comfortable limits.  :class:`RangeCalibration` does that as a
small state machine fed with :class:`~hatlink.teleop.Sample` values (from a
live hat, a recording or a test), so it needs no clock or I/O of its own:

1. ``neutral``: sit comfortably and hold still → the zero pose;
2. ``pitch_pos``: tilt the head forward/down as far as is comfortable and hold;
3. ``pitch_neg``: tilt it back/up and hold;
4. ``roll_pos``: tilt it to the right and hold;
5. ``roll_neg``: tilt it to the left and hold;
6. ``done``: :meth:`profile` gives a copy of the base profile with the new ranges.

A hold is recognised when pitch and roll stay within ``steady_deg`` for
``hold_s`` seconds; a limit must be at least ``min_limit_deg`` from the zero
in the asked direction, and the user comes back to neutral between steps.
For each direction the saturation angle is ``sat_fraction`` of the
comfortable limit (full speed a little before the limit) and the dead zone
``dead_ratio`` of that (the paper's 15°/45° is a ratio of 1/3), never wider
than the base profile's dead zone.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from .errors import ConfigError
from .profiles import Profile, ProfileSpec, load_profile
from .teleop import Sample
from .orientation import wrap180
from .velocity import AxisRange

#: What a profile made by :meth:`RangeCalibration.profile` carries in its description
#: (it survives saving to TOML; the live views read it).
RANGE_CALIBRATED_MARK = "(range calibrated)"

__all__ = ["STEPS", "PROMPTS", "RangeCalibration", "RangeResult"]

STEPS = ("neutral", "pitch_pos", "pitch_neg", "roll_pos", "roll_neg", "done")
PROMPTS = {
    "neutral": "Sit comfortably, look straight ahead and hold still.",
    "pitch_pos": "Tilt your head forward (chin down) as far as is comfortable, and hold.",
    "pitch_neg": "Tilt your head back (chin up) as far as is comfortable, and hold.",
    "roll_pos": "Tilt your head to the right (right ear down) as far as is comfortable, and hold.",
    "roll_neg": "Tilt your head to the left (left ear down) as far as is comfortable, and hold.",
    "done": "Done: your range is measured.",
    "return": "Good. Come back to your neutral pose.",
}


@dataclass(frozen=True)
class RangeResult:
    """Measured limits (degrees from the zero, positive magnitudes)."""

    zero_pitch: float
    zero_roll: float
    pitch_pos: float
    pitch_neg: float
    roll_pos: float
    roll_neg: float


class RangeCalibration:
    """Guided per-user range calibration (see module docstring)."""

    def __init__(
        self,
        base: ProfileSpec = None,
        *,
        hold_s: float = 1.0,
        steady_deg: float = 2.0,
        min_limit_deg: float = 8.0,
        sat_fraction: float = 0.9,
        dead_ratio: float = 1.0 / 3.0,
    ) -> None:
        self.base: Profile = load_profile(base)
        self.hold_s = hold_s
        self.steady_deg = steady_deg
        self.min_limit_deg = min_limit_deg
        self.sat_fraction = sat_fraction
        self.dead_ratio = dead_ratio
        self._step = 0
        self._returning = False
        self._win: deque[Sample] = deque()
        self._zero = (0.0, 0.0)
        self._limits: dict[str, float] = {}

    @property
    def step(self) -> str:
        """The current step name (one of STEPS)."""
        return STEPS[self._step]

    @property
    def prompt(self) -> str:
        """What to tell the user now."""
        return PROMPTS["return"] if self._returning else PROMPTS[self.step]

    @property
    def done(self) -> bool:
        return self.step == "done"

    def update(self, s: Sample) -> str:
        """Feed one sample; returns the step name after it."""
        if self.done or not s.valid or not (math.isfinite(s.pitch) and math.isfinite(s.roll)):
            return self.step
        zp, zr = self._zero
        dp, dr = wrap180(s.pitch - zp), wrap180(s.roll - zr)
        if self._returning:
            if abs(dp) < self.min_limit_deg / 2 and abs(dr) < self.min_limit_deg / 2:
                self._returning = False
                self._win.clear()
            return self.step
        w = self._win
        w.append(s)
        while w and s.t - w[0].t > self.hold_s:
            w.popleft()
        ps = [x.pitch for x in w]
        rs = [x.roll for x in w]
        steady = (
            len(w) >= 3
            and s.t - w[0].t >= 0.9 * self.hold_s
            and max(ps) - min(ps) <= self.steady_deg
            and max(rs) - min(rs) <= self.steady_deg
        )
        if not steady:
            return self.step
        mp = sum(wrap180(p - ps[-1]) for p in ps) / len(ps) + ps[-1]
        mr = sum(wrap180(r - rs[-1]) for r in rs) / len(rs) + rs[-1]
        name = self.step
        if name == "neutral":
            self._zero = (mp, mr)
            self._advance(returning=False)
            return self.step
        axis, side = name.split("_")
        d = wrap180((mp - zp) if axis == "pitch" else (mr - zr))
        d = d if side == "pos" else -d
        if d >= self.min_limit_deg:
            self._limits[name] = d
            self._advance(returning=True)
        return self.step

    def _advance(self, *, returning: bool) -> None:
        self._step += 1
        self._returning = returning and not self.done
        self._win.clear()

    def result(self) -> RangeResult:
        if not self.done:
            raise ConfigError(f"range calibration is at step {self.step!r}; finish all steps first")
        zp, zr = self._zero
        L = self._limits
        return RangeResult(zp, zr, L["pitch_pos"], L["pitch_neg"], L["roll_pos"], L["roll_neg"])

    def axis_range(self, pos_limit: float, neg_limit: float, base: AxisRange) -> AxisRange:
        """Dead/sat angles for measured comfortable limits of one axis."""
        sides = {}
        for side, lim, base_dead in (("pos", pos_limit, base.dead_pos), ("neg", neg_limit, base.dead_neg)):
            sat = self.sat_fraction * lim
            dead = min(base_dead, self.dead_ratio * sat)
            sides[f"dead_{side}"] = round(dead, 1)
            sides[f"sat_{side}"] = round(sat, 1)
        return AxisRange(**sides).check("range")

    def profile(self, name: str | None = None) -> Profile:
        """The base profile with this user's ranges (save it with ``profiles.save_profile``)."""
        r = self.result()
        b = self.base
        return replace(
            b,
            name=name or b.name,
            description=(b.description + " " if b.description else "") + RANGE_CALIBRATED_MARK,
            pitch=self.axis_range(r.pitch_pos, r.pitch_neg, b.pitch),
            roll=self.axis_range(r.roll_pos, r.roll_neg, b.roll),
        )
