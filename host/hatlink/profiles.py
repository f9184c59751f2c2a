"""User profiles: thresholds, speeds, signs, mounting, smoothing, safety.

A profile is a TOML file.  Two are built in (``hatlink/profiles/*.toml``):

* ``paper``: the published law (dead zone 15°, saturation 45°, both axes at
  once) and the paper's mode mapping and signs;
* ``study``: reproduces the original HAT loop that made the study
  recordings (mean of the last 3 samples, one dominant axis chosen by
  |raw roll| > |raw pitch|, zero = mean of the last 10 samples).

A user file only needs the values it changes; everything else comes from
its ``base`` profile (default ``paper``).  Every value is checked when the
profile is loaded; a bad one raises :class:`~hatlink.errors.ConfigError`
naming the field and the allowed range.  The field reference is in
``docs/teleop.md``.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Union

from .errors import ConfigError
from .velocity import AxisRange

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "ACTUATORS",
    "AXES",
    "MODES",
    "STRETCH_LIMITS",
    "AxisMap",
    "Profile",
    "builtin_profiles",
    "check_profile",
    "load_profile",
    "next_mode",
    "profile_from_dict",
    "profile_to_toml",
    "save_profile",
    "user_profile_dir",
]

#: Actuators of a Command, with units: m/s, rad/s (+ left/CCW), m/s (+ up),
#: m/s (+ extend), rad/s (+ left), rad/s (+ up), rad/s of the gripper joint (+ open).
ACTUATORS = ("base_translate", "base_rotate", "lift", "arm", "wrist_yaw", "wrist_pitch", "gripper")
MODES = ("drive", "arm", "wrist", "gripper")
AXES = ("pitch", "roll")


def next_mode(mode: str, step: int = 1) -> str:
    """The mode ``step`` places after ``mode`` in :data:`MODES`, cycling (-1: the one before)."""
    return MODES[(MODES.index(mode) + step) % len(MODES)]


#: Speed limits of Stretch (stretch_body nominal maxima, docs/architecture.md).  Every
#: Command is clamped to these whatever a profile says.  base_rotate: the
#: wheel limit of 0.3 m/s over half the track gives about 1.9 rad/s; we cap
#: at 1.0 rad/s (Hello Robot's gamepad teleop uses 0.5).  gripper: 1.0 rad/s
#: of the gripper joint, a conservative cap (no nominal figure published).
STRETCH_LIMITS: Mapping[str, float] = MappingProxyType(
    {
        "base_translate": 0.3,
        "base_rotate": 1.0,
        "lift": 0.15,
        "arm": 0.4,
        "wrist_yaw": 6.0,
        "wrist_pitch": 3.0,
        "gripper": 1.0,
    }
)

COMBINE = ("both", "dominant")
DOMINANCE = ("raw", "relative")


@dataclass(frozen=True)
class AxisMap:
    """Which actuator one head axis drives in a mode, and with which sign."""

    actuator: str | None
    sign: int = 1

    def __str__(self) -> str:
        return "" if self.actuator is None else ("+" if self.sign > 0 else "-") + self.actuator


@dataclass(frozen=True)
class Profile:
    """A validated teleoperation profile (see docs/teleop.md for each field)."""

    name: str = "paper"
    description: str = ""
    pitch: AxisRange = field(default_factory=AxisRange)
    roll: AxisRange = field(default_factory=AxisRange)
    #: per-actuator maximum speed (units of ACTUATORS), within STRETCH_LIMITS
    speeds: Mapping[str, float] = field(default_factory=lambda: MappingProxyType(dict(STRETCH_LIMITS)))
    #: mode → {"pitch": AxisMap, "roll": AxisMap}
    modes: Mapping[str, Mapping[str, AxisMap]] = field(default_factory=lambda: _default_modes())
    combine: str = "both"  #: "both" axes act at once, or only the "dominant" one
    dominance: str = "relative"  #: compare |raw| or |relative| angles to pick the dominant axis
    average_samples: int = 1  #: each output uses the mean of the last N samples
    calibration_window_s: float = 0.5  #: start() zero = mean of samples in this window…
    calibration_samples: int = 0  #: …or of the last N samples when N > 0
    mounting_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: sensor yaw/pitch/roll in the head frame
    stale_s: float = 0.2  #: zero when the newest valid sample is older than this
    ramp_s: float = 0.0  #: time from 0 to full speed (acceleration limit); 0 = off
    quat_norm_tol: float = 0.05  #: a quaternion whose norm is off 1 by more is invalid
    shake_enabled: bool = True  #: a head shake opens mode switching
    switch_timeout_s: float = 10.0  #: switching ends by itself after this long

    def axis_range(self, axis: str) -> AxisRange:
        return self.pitch if axis == "pitch" else self.roll

    def check(self) -> "Profile":
        """This profile with every field checked (the same checks as TOML loading).

        Raises :class:`ConfigError` naming the field (as in the TOML file)
        and its allowed range; returns a copy with numbers as floats.
        Teleop calls this for every profile, also one made in code with
        ``dataclasses.replace`` or ``Profile(...)``.
        """
        return check_profile(self)


_DEFAULT_MODES = {
    "drive": {"pitch": "+base_translate", "roll": "-base_rotate"},
    "arm": {"pitch": "-lift", "roll": "+arm"},
    "wrist": {"pitch": "-wrist_pitch", "roll": "-wrist_yaw"},
    "gripper": {"pitch": "+gripper", "roll": ""},
}

def _default_modes() -> Mapping[str, Mapping[str, AxisMap]]:
    return MappingProxyType(
        {m: MappingProxyType({ax: _axis_map(f"modes.{m}.{ax}", v) for ax, v in axes.items()}) for m, axes in _DEFAULT_MODES.items()}
    )


# The schema: section -> key -> (type, checker description)
_SECTIONS = {
    "range": None,  # handled specially
    "speeds": None,
    "modes": None,
    "filter": {"average_samples", "combine", "dominance"},
    "calibration": {"window_s", "samples"},
    "mounting": {"yaw_deg", "pitch_deg", "roll_deg"},
    "safety": {"stale_s", "ramp_s", "quat_norm_tol"},
    "shake": {"enabled", "switch_timeout_s"},
}
_TOP = {"name", "description", "base"}


def _num(where: str, v: Any, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}={v!r}: must be a number in {'(' if lo_open else '['}{lo}, {hi}]")
    if v < lo or v > hi or (lo_open and v == lo):
        raise ConfigError(f"{where}={v!r} is out of range: allowed {'(' if lo_open else '['}{lo}, {hi}]")
    return float(v)


def _int(where: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ConfigError(f"{where}={v!r}: must be an integer in [{lo}, {hi}]")
    return v


def _choice(where: str, v: Any, allowed: tuple[str, ...]) -> str:
    if v not in allowed:
        raise ConfigError(f"{where}={v!r}: allowed values are {', '.join(map(repr, allowed))}")
    return v


def _axis_map(where: str, v: Any) -> AxisMap:
    if not isinstance(v, str):
        raise ConfigError(f"{where}={v!r}: write a signed actuator like '+lift' or '-base_rotate', or ''")
    v = v.strip()
    if v in ("", "none"):
        return AxisMap(None, 1)
    sign, name = (v[0], v[1:]) if v[0] in "+-" else ("+", v)
    if name not in ACTUATORS:
        raise ConfigError(f"{where}={v!r}: actuator must be one of {', '.join(ACTUATORS)} (with + or -)")
    return AxisMap(name, 1 if sign == "+" else -1)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _check_keys(data: Mapping[str, Any]) -> None:
    for k, v in data.items():
        if k in _TOP:
            continue
        if k not in _SECTIONS:
            raise ConfigError(f"unknown profile field {k!r}; known: {', '.join(sorted(_TOP | set(_SECTIONS)))}")
        if not isinstance(v, dict):
            raise ConfigError(f"profile field {k!r} must be a table ([{k}])")
        allowed = _SECTIONS[k]
        if k == "range":
            allowed = set(AXES)
        elif k == "speeds":
            allowed = set(ACTUATORS)
        elif k == "modes":
            allowed = set(MODES)
        assert allowed is not None  # only range, speeds and modes have None in _SECTIONS
        for sub, subv in v.items():
            if sub not in allowed:
                raise ConfigError(f"unknown profile field {k}.{sub}; allowed: {', '.join(sorted(allowed))}")
            if k == "range":
                if not isinstance(subv, dict):
                    raise ConfigError(f"range.{sub} must be a table with dead_pos, sat_pos, dead_neg, sat_neg")
                for key in subv:
                    if key not in ("dead_pos", "sat_pos", "dead_neg", "sat_neg"):
                        raise ConfigError(
                            f"unknown profile field range.{sub}.{key}; allowed: dead_pos, sat_pos, dead_neg, sat_neg"
                        )
            if k == "modes":
                if not isinstance(subv, dict):
                    raise ConfigError(f"modes.{sub} must be a table with pitch and roll")
                for key in subv:
                    if key not in AXES:
                        raise ConfigError(f"unknown profile field modes.{sub}.{key}; allowed: pitch, roll")


def profile_from_dict(data: Mapping[str, Any], *, name: str | None = None) -> Profile:
    """Build and validate a profile from a parsed TOML mapping.

    Missing values come from ``data["base"]`` (a built-in profile name,
    default ``paper``).  Raises :class:`ConfigError` naming the bad field.
    """
    _check_keys(data)
    base_name = data.get("base", "paper")
    if base_name is None or base_name == "":
        full = dict(data)
    else:
        if base_name not in builtin_profiles():
            raise ConfigError(f"base={base_name!r}: must be one of the built-in profiles {', '.join(builtin_profiles())}")
        full = _merge(_builtin_dict(base_name), {k: v for k, v in data.items() if k != "base"})
    _check_keys(full)
    # The name is the file's own (or the file stem), never the base profile's.
    pname = data.get("name", name or "custom")
    if not isinstance(pname, str) or not pname:
        raise ConfigError(f"name={pname!r}: must be a non-empty string")
    desc = full.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError("description must be a string")

    ranges = {}
    for axis in AXES:
        r = full.get("range", {}).get(axis, {})
        vals = {key: r.get(key, 15.0 if key.startswith("dead") else 45.0) for key in _RANGE_KEYS}
        ranges[axis] = AxisRange(**vals)

    sp = full.get("speeds", {})
    speeds = {act: sp.get(act, STRETCH_LIMITS[act]) for act in ACTUATORS}

    modes: dict[str, Mapping[str, AxisMap]] = {}
    md = full.get("modes", {})
    for mode in MODES:
        m = md.get(mode, {})
        maps = {}
        for axis in AXES:
            maps[axis] = _axis_map(f"modes.{mode}.{axis}", m.get(axis, _DEFAULT_MODES[mode][axis]))
        modes[mode] = MappingProxyType(maps)

    f = full.get("filter", {})
    c = full.get("calibration", {})
    mo = full.get("mounting", {})
    s = full.get("safety", {})
    sh = full.get("shake", {})
    raw = Profile(
        name=pname,
        description=desc,
        pitch=ranges["pitch"],
        roll=ranges["roll"],
        speeds=MappingProxyType(speeds),
        modes=MappingProxyType(modes),
        combine=f.get("combine", "both"),
        dominance=f.get("dominance", "relative"),
        average_samples=f.get("average_samples", 1),
        calibration_window_s=c.get("window_s", 0.5),
        calibration_samples=c.get("samples", 0),
        mounting_deg=(mo.get("yaw_deg", 0.0), mo.get("pitch_deg", 0.0), mo.get("roll_deg", 0.0)),
        stale_s=s.get("stale_s", 0.2),
        ramp_s=s.get("ramp_s", 0.0),
        quat_norm_tol=s.get("quat_norm_tol", 0.05),
        shake_enabled=sh.get("enabled", True),
        switch_timeout_s=sh.get("switch_timeout_s", 10.0),
    )
    return check_profile(raw)


_RANGE_KEYS = ("dead_pos", "sat_pos", "dead_neg", "sat_neg")

#: Profile attribute -> (TOML field, low, high, low end open)
_NUMBERS = {
    "calibration_window_s": ("calibration.window_s", 0.0, 10.0, True),
    "stale_s": ("safety.stale_s", 0.0, 2.0, True),
    "ramp_s": ("safety.ramp_s", 0.0, 10.0, False),
    "quat_norm_tol": ("safety.quat_norm_tol", 0.0, 0.5, True),
    "switch_timeout_s": ("shake.switch_timeout_s", 0.5, 120.0, False),
}
#: Profile attribute -> (TOML field, low, high)
_INTS = {
    "average_samples": ("filter.average_samples", 1, 100),
    "calibration_samples": ("calibration.samples", 0, 1000),
}
_MOUNTING = (("mounting.yaw_deg", 180.0), ("mounting.pitch_deg", 90.0), ("mounting.roll_deg", 180.0))


def check_profile(p: Profile) -> Profile:
    """Check every field of a Profile; raise :class:`ConfigError` naming the
    TOML field and its allowed range.  Returns a copy with numbers as floats.

    The one validation used both for TOML files (``profile_from_dict``) and
    for profiles made in code (``Profile.check()``, called by Teleop).
    """
    if not isinstance(p, Profile):
        raise ConfigError(f"profile must be a hatlink Profile, not {type(p).__name__}")
    if not isinstance(p.name, str) or not p.name:
        raise ConfigError(f"name={p.name!r}: must be a non-empty string")
    if not isinstance(p.description, str):
        raise ConfigError("description must be a string")
    ranges = {}
    for axis in AXES:
        r = getattr(p, axis)
        if not isinstance(r, AxisRange):
            raise ConfigError(f"range.{axis} must be an AxisRange (dead_pos, sat_pos, dead_neg, sat_neg)")
        vals = {k: _num(f"range.{axis}.{k}", getattr(r, k), 0.0, 180.0) for k in _RANGE_KEYS}
        ranges[axis] = AxisRange(**vals).check(f"range.{axis}")
    if not isinstance(p.speeds, Mapping) or set(p.speeds) != set(ACTUATORS):
        raise ConfigError(f"speeds must give exactly the actuators {', '.join(ACTUATORS)}")
    speeds = {a: _num(f"speeds.{a}", p.speeds[a], 0.0, STRETCH_LIMITS[a]) for a in ACTUATORS}
    if not isinstance(p.modes, Mapping) or set(p.modes) != set(MODES):
        raise ConfigError(f"modes must give exactly the modes {', '.join(MODES)}")
    for mode in MODES:
        maps = p.modes[mode]
        if not isinstance(maps, Mapping) or set(maps) != set(AXES):
            raise ConfigError(f"modes.{mode} must map pitch and roll")
        for axis in AXES:
            am = maps[axis]
            if not isinstance(am, AxisMap) or am.actuator not in ACTUATORS + (None,) or am.sign not in (1, -1):
                raise ConfigError(f"modes.{mode}.{axis}={am!r}: must be a signed actuator of {', '.join(ACTUATORS)}, or none")
    if not isinstance(p.shake_enabled, bool):
        raise ConfigError(f"shake.enabled={p.shake_enabled!r}: must be true or false")
    if not isinstance(p.mounting_deg, tuple) or len(p.mounting_deg) != 3:
        raise ConfigError("mounting must be (yaw_deg, pitch_deg, roll_deg)")
    changes: dict[str, Any] = {
        "pitch": ranges["pitch"],
        "roll": ranges["roll"],
        "speeds": MappingProxyType(speeds),
        "combine": _choice("filter.combine", p.combine, COMBINE),
        "dominance": _choice("filter.dominance", p.dominance, DOMINANCE),
        "mounting_deg": tuple(_num(w, v, -lim, lim) for (w, lim), v in zip(_MOUNTING, p.mounting_deg)),
    }
    for attr, (where, lo, hi, lo_open) in _NUMBERS.items():
        changes[attr] = _num(where, getattr(p, attr), lo, hi, lo_open=lo_open)
    for attr, (where, lo, hi) in _INTS.items():
        changes[attr] = _int(where, getattr(p, attr), lo, hi)
    return replace(p, **changes)


def builtin_profiles() -> tuple[str, ...]:
    """Names of the profiles shipped with hatlink."""
    d = resources.files("hatlink") / "profiles"
    return tuple(sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml")))


def _builtin_dict(name: str) -> dict:
    text = (resources.files("hatlink") / "profiles" / f"{name}.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    data.pop("base", None)
    return data


def user_profile_dir() -> Path:
    """Where ``load_profile("NAME")`` looks for user profiles:
    ``$HATLINK_PROFILE_DIR`` or ``$XDG_CONFIG_HOME/hatlink/profiles``."""
    env = os.environ.get("HATLINK_PROFILE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "hatlink" / "profiles"


ProfileSpec = Union[None, str, os.PathLike, Profile]


def load_profile(spec: ProfileSpec = None) -> Profile:
    """A profile from a built-in name, a user profile name, a TOML path or a Profile.

    ``None`` gives the ``paper`` profile.  A Profile is checked
    (:meth:`Profile.check`), so one made in code is held to the same rules
    as a file.
    """
    if spec is None:
        spec = "paper"
    if isinstance(spec, Profile):
        return spec.check()
    s = os.fspath(spec)
    if s in builtin_profiles():
        data = _builtin_dict(s)
        data["base"] = ""
        return profile_from_dict(data, name=s)
    path = Path(s)
    if not path.suffix and not path.exists():
        path = user_profile_dir() / f"{s}.toml"
    if not path.is_file():
        raise ConfigError(
            f"no profile {s!r}: give a built-in name ({', '.join(builtin_profiles())}), "
            f"a TOML file, or a name of a file in {user_profile_dir()}"
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e}); fix the file or remove it") from e
    try:
        return profile_from_dict(data, name=path.stem)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def profile_to_toml(p: Profile) -> str:
    """The complete TOML text of a profile (loads back to an equal Profile)."""
    lines = [f"name = {_fmt(p.name)}", f"description = {_fmt(p.description)}", 'base = ""', ""]
    for axis in AXES:
        r = p.axis_range(axis)
        lines += [f"[range.{axis}]"] + [f"{k} = {_fmt(float(getattr(r, k)))}" for k in ("dead_pos", "sat_pos", "dead_neg", "sat_neg")] + [""]
    lines += ["[speeds]"] + [f"{a} = {_fmt(float(p.speeds[a]))}" for a in ACTUATORS] + [""]
    for mode in MODES:
        lines += [f"[modes.{mode}]"] + [f"{ax} = {_fmt(str(p.modes[mode][ax]))}" for ax in AXES] + [""]
    lines += [
        "[filter]",
        f"average_samples = {p.average_samples}",
        f"combine = {_fmt(p.combine)}",
        f"dominance = {_fmt(p.dominance)}",
        "",
        "[calibration]",
        f"window_s = {_fmt(p.calibration_window_s)}",
        f"samples = {p.calibration_samples}",
        "",
        "[mounting]",
        f"yaw_deg = {_fmt(p.mounting_deg[0])}",
        f"pitch_deg = {_fmt(p.mounting_deg[1])}",
        f"roll_deg = {_fmt(p.mounting_deg[2])}",
        "",
        "[safety]",
        f"stale_s = {_fmt(p.stale_s)}",
        f"ramp_s = {_fmt(p.ramp_s)}",
        f"quat_norm_tol = {_fmt(p.quat_norm_tol)}",
        "",
        "[shake]",
        f"enabled = {_fmt(p.shake_enabled)}",
        f"switch_timeout_s = {_fmt(p.switch_timeout_s)}",
        "",
    ]
    return "\n".join(lines)


def save_profile(p: Profile, path: "str | os.PathLike[str] | None" = None) -> Path:
    """Write a profile as TOML (default: the user profile dir, ``NAME.toml``)."""
    out = Path(path) if path is not None else user_profile_dir() / f"{p.name}.toml"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(profile_to_toml(p), encoding="utf-8")
    return out
