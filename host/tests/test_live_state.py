"""LiveState: the one snapshot both live views read, made from what the session and
the gate produced (so a view cannot disagree with what the robot was told)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from hatlink.errors import ConfigError
from hatlink.live import ACTUATOR_WORDS, LiveState, LiveStateObserver, direction_label
from hatlink.orientation import euler_to_quat
from hatlink.profiles import ACTUATORS, MODES, AxisMap, load_profile
from hatlink.protocol import FLAG_BUTTON, FLAG_SENSOR_FAULT, Frame
from hatlink.robots.sim import SimStretch
from hatlink.session import Session
from hatlink.switching import ClickerOperator, CyclingOperator, GestureOperator, ScriptedOperator
from hatlink.switching.operators import switch_prompt
from hatlink.switching.speech_operator import SpeechSwitch


def frame(i: int, pitch: float = 0.0, roll: float = 0.0, *, flags: int = 0, calib: int = 0xFF) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, roll) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), calib, flags)


class RecordingStretch(SimStretch):
    """The simulated Stretch, also keeping every command it was given (the robot boundary)."""

    def __init__(self) -> None:
        super().__init__()
        self.got: list[tuple[float, dict[str, float]]] = []

    def _apply(self, velocities, now_s, why_zero):
        self.got.append((now_s, {a: velocities.get(a, 0.0) for a in ACTUATORS}))
        super()._apply(velocities, now_s, why_zero)


def feed(session: Session, t0: float, t1: float, pitch: float = 0.0, roll: float = 0.0, *, seq0: int | None = None,
         flags: int = 0) -> int:
    """Frames every 50 ms from ``t0`` to ``t1`` (exclusive); returns the next sequence number."""
    n = int(round((t1 - t0) / 0.05))
    i0 = int(round(t0 / 0.05)) if seq0 is None else seq0
    for k in range(n):
        session.frame(t0 + k * 0.05, frame(i0 + k, pitch, roll, flags=flags))
    return i0 + n


def started_arm_session(robot=None) -> tuple[Session, LiveStateObserver]:
    s = Session(robot=robot, operator=ScriptedOperator(0.5, []), initial_mode="arm")
    obs = LiveStateObserver(s)
    feed(s, 0.0, 2.0)
    assert s.teleop.state == "active"
    return s, obs


def test_every_snapshot_after_a_tick_has_the_speeds_the_robot_was_given():
    robot = RecordingStretch()
    s = Session(robot=robot, operator=ScriptedOperator(0.5, []), initial_mode="arm")
    obs = LiveStateObserver(s)
    after_tick: list[tuple[LiveState, dict[str, float]]] = []

    def on_state(st: LiveState) -> None:
        # the tick's robot command is the newest one the robot got
        if robot.got and robot.got[-1][0] == st.t_s:
            after_tick.append((st, robot.got[-1][1]))

    obs.subscribe(on_state)
    seq = feed(s, 0.0, 2.0)
    seq = feed(s, 2.0, 4.0, pitch=-60.0, seq0=seq)  # tilt back beyond saturation: lift up
    feed(s, 4.0, 5.0, pitch=25.0, roll=-30.0, seq0=seq)
    moving = [(st, got) for st, got in after_tick if any(got.values())]
    assert len(moving) >= 20
    for st, got in after_tick:
        assert {a.name: a.velocity for a in st.actuators} == got
    lift = [st.actuator("lift") for st, _ in moving if st.actuator("lift").velocity > 0]
    assert lift and lift[-1].velocity == pytest.approx(0.15)
    assert lift[-1].fraction == 1.0 and lift[-1].label == "lift up"
    # the newest snapshot is the session's gated command, number for number
    final = obs.latest
    assert final is not None
    assert {a.name: a.velocity for a in final.actuators} == dict(s.last_command.velocities)
    assert {a.name: a.requested for a in final.actuators} == dict(s.last_teleop.velocities)


def test_tilt_beyond_saturation_in_arm_mode_reads_lift_up_at_full_drive():
    s, obs = started_arm_session()
    feed(s, 2.0, 3.0, pitch=-60.0)
    st = obs.latest
    assert st.mode == "arm" and st.state == "active" and st.calibrated
    assert st.pitch.deviation_deg == pytest.approx(-60.0, abs=0.2)
    assert st.pitch.drive == -1.0
    assert st.pitch.label_now == "lift up"
    assert (st.pitch.label_neg, st.pitch.label_pos) == ("lift up", "lift down")
    assert (st.roll.label_neg, st.roll.label_pos) == ("retract arm", "extend arm")
    assert st.pitch.actuator == "lift" and st.roll.actuator == "arm"
    # the profile's bands and speed limits, as the law uses them
    assert (st.pitch.dead_neg, st.pitch.sat_neg) == (15.0, 45.0)
    assert st.actuator("lift").limit == pytest.approx(0.15)
    assert st.actuator("lift").unit == "m/s"


def test_direction_labels_follow_the_profiles_mapping_for_every_mode():
    p = load_profile("paper")
    seen = set()
    for mode in MODES:
        for axis in ("pitch", "roll"):
            m = p.modes[mode][axis]
            for positive in (True, False):
                got = direction_label(p, mode, axis, positive)
                if m.actuator is None:
                    assert got is None
                    continue
                up, down = ACTUATOR_WORDS[m.actuator]
                assert got == (up if (m.sign > 0) == positive else down)
                seen.add(got)
    assert {"forward", "back", "turn left", "turn right", "lift up", "lift down"} <= seen
    # the paper's drive mode: head forward drives forward, tilt right turns right
    assert direction_label(p, "drive", "pitch", True) == "forward"
    assert direction_label(p, "drive", "roll", True) == "turn right"
    # a profile with the pitch sign flipped flips the label; a view never hard-codes it
    modes = dict(p.modes)
    modes["drive"] = {"pitch": AxisMap("base_translate", -1), "roll": p.modes["drive"]["roll"]}
    flipped = replace(p, modes=modes)
    assert direction_label(flipped, "drive", "pitch", True) == "back"
    assert direction_label(p, "gripper", "roll", True) is None


def test_stale_data_shows_as_stale_with_the_frames_age():
    s, obs = started_arm_session()
    feed(s, 2.0, 2.5, pitch=-60.0)
    assert obs.latest.state == "active" and obs.latest.moving
    last_t = 2.45
    s.advance(3.5)  # no frames for a second: the clock's ticks run
    st = obs.latest
    assert st.state == "stale"
    assert st.t_s == pytest.approx(3.5)
    assert st.link.last_frame_age_s == pytest.approx(3.5 - last_t)
    assert not st.moving
    assert st.gate.holding == "stale"


def test_a_sensor_fault_frame_shows_as_fault_and_its_flag():
    s, obs = started_arm_session()
    s.frame(2.0, frame(40, -60.0, flags=FLAG_SENSOR_FAULT))
    st = obs.latest
    assert st.state == "fault"
    assert st.link.sensor_fault
    assert st.pitch.deviation_deg is None and st.pitch.drive == 0.0


def test_a_switch_in_progress_says_what_the_clicker_waits_for():
    op = ClickerOperator("arm")
    s = Session(operator=op, initial_mode="arm")
    obs = LiveStateObserver(s)
    assert obs.latest.state == "idle"
    assert obs.latest.switch_prompt.startswith("click: 1 stop, 2 next mode (wrist), 3 previous (drive)")
    seq = feed(s, 0.0, 1.0)
    seq = feed(s, 1.0, 1.1, flags=FLAG_BUTTON, seq0=seq)  # the hat's switch pressed…
    seq = feed(s, 1.1, 1.3, seq0=seq)  # …and released
    st = obs.latest
    assert st.state == "switching"
    assert st.switch_prompt.startswith("counting clicks: 1 so far (robot stopped)")
    assert "2 next mode (wrist)" in st.switch_prompt
    assert st.switch_input == "ClickerOperator"


def test_operator_prompts():
    g = GestureOperator("drive")
    assert "to start" in switch_prompt(g, 0.0)
    g.on_shake(1.0, 30.0)  # a large shake starts
    assert "next mode (arm)" in switch_prompt(g, 1.0) and "pause" in switch_prompt(g, 1.0)
    c = CyclingOperator(1.5, "wrist")
    assert switch_prompt(c, 0.0) == "shake your head: next mode (gripper)"
    sc = ScriptedOperator(2.0, [])
    assert switch_prompt(sc, 0.0) == "scripted: start at 2.0 s"
    sc.actions_due(2.0)
    sc.on_shake(5.0)  # no request near: the script cancels
    assert switch_prompt(sc, 5.1) == "scripted: cancel at 5.8 s"
    sw = SpeechSwitch(listen_s=4.0)
    assert sw.prompt(0.0).startswith("shake your head, then say a command")
    sw.open(10.0)
    assert sw.prompt(11.0).startswith("say a command (3 s left)")
    assert sw.prompt(14.5).startswith("shake your head")  # the window ran out

    class Silent:
        """An operator without a prompt still fits (prompt is optional)."""

    assert switch_prompt(Silent(), 0.0) is None


def test_json_has_only_plain_finite_values():
    s = Session(operator=ScriptedOperator(0.5, []))
    obs = LiveStateObserver(s)
    before = json.loads(obs.latest.to_json())  # before any frame: no angles, no age
    assert before["pitch"]["deviation_deg"] is None and before["link"]["last_frame_age_s"] is None
    feed(s, 0.0, 2.0, pitch=30.0)
    d = json.loads(obs.latest.to_json())
    assert d["mode"] == "drive" and d["state"] == "active"
    assert [a["name"] for a in d["actuators"]] == list(ACTUATORS)
    assert d["pitch"]["label_pos"] == "forward" and d["link"]["calib"] == [3, 3, 3, 3]
    assert d == obs.latest.to_dict()
    assert not d["moves_robot"] and d["robot"] == "SimStretch"


def test_comfort_limits_are_shown_and_checked():
    s = Session(operator=ScriptedOperator(0.5, []))
    obs = LiveStateObserver(s, comfort={"pitch": (40.0, 30.0)})
    assert (obs.latest.pitch.comfort_pos, obs.latest.pitch.comfort_neg) == (40.0, 30.0)
    assert obs.latest.roll.comfort_pos is None
    with pytest.raises(ConfigError, match="pitch, roll"):
        LiveStateObserver(s, comfort={"yaw": (1.0, 1.0)})
    with pytest.raises(ConfigError, match="attach"):
        LiveStateObserver().snapshot()


def test_a_range_calibrated_profile_is_marked():
    p = load_profile("paper")
    mine = replace(p, name="alice", description="(range calibrated)")
    s = Session(profile=mine, operator=ScriptedOperator(0.5, []))
    st = LiveStateObserver(s).latest
    assert st.range_calibrated and st.profile == "alice"


def test_link_health_on_a_simulated_hat_with_a_dropped_link():
    # sim: runs the firmware on the MicroPython VM; the link drops at 4 s for 1 s
    robot = RecordingStretch()
    s = Session("sim:still?speed=max&duration=8&disconnect_at=4", robot, operator=ScriptedOperator(1.5, []))
    obs = LiveStateObserver(s)
    states: list[LiveState] = []
    obs.subscribe(states.append)
    s.run()
    st = obs.latest
    assert st.source.startswith("sim:still")
    # the drop is the hat's radio inside the VM: the host link stayed up, the decoder saw the gap
    assert st.link.reconnects == s.hat.stats.connects - 1 == 0
    assert st.link.frames_lost == sum(g[2] for g in s.gaps) == s.hat.decoder.stats.lost > 10
    assert st.link.frames == obs.frames > 100
    assert st.link.calib is not None
    assert st.link.battery_mv == 0  # the virtual hat reports no battery measurement
    assert any(x.state == "stale" for x in states)  # during the drop
    assert math.isfinite(st.t_s) and st.t_s > 7.0


def test_frames_lost_counts_every_gap_as_it_comes():
    """Frames fed as bytes, as from the radio: the decoder finds each jump in seq, the session
    notes the loss, and the observer's snapshot at the next frame counts it."""
    from hatlink.protocol import encode

    s = Session(operator=ScriptedOperator(None, []))
    obs = LiveStateObserver(s)
    s.feed(0.0, encode(frame(0)))
    lost, seq = 0, 0
    for i, n in enumerate((3, 1, 7)):
        seq += n + 1  # n frames never arrive
        s.feed(i + 0.5, encode(frame(seq)))
        lost += n
        assert obs.latest.link.frames_lost == lost
        assert LiveState.from_session(s).link.frames_lost == lost  # the observer-less path sums
    again = LiveStateObserver(s)  # a second observer starts late and still counts the earlier gaps
    assert again.latest.link.frames_lost == 11


def test_the_example_in_docs_live_view_prints_what_the_page_says():
    import re
    import subprocess
    import sys
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "live-view.md").read_text(encoding="utf-8")
    m = re.search(r"```python\n(.*?)```\n\n```text\n(.*?)```", doc, re.S)
    assert m, "docs/live-view.md lost its example"
    r = subprocess.run([sys.executable, "-c", m.group(1)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == m.group(2)
