"""The terminal view (hatlink monitor, teleop --monitor): rendered with rich's recording
console from snapshots of real sessions, and the command run end to end on sim:."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
from rich.console import Console

from hatlink.live import LiveStateObserver
from hatlink.live.terminal import BAR_HALF, STATE_STYLE, LiveMonitor, TerminalView, render, tilt_scale
from hatlink.orientation import euler_to_quat
from hatlink.protocol import FLAG_BUTTON, FLAG_LOW_BATTERY, FLAG_SENSOR_FAULT, Frame
from hatlink.session import Session
from hatlink.switching import ClickerOperator, ScriptedOperator
from hatlink.teleop import STATES


def frame(i: int, pitch: float = 0.0, roll: float = 0.0, *, flags: int = 0, calib: int = 0xFF) -> Frame:
    q = np.round(euler_to_quat(0.0, pitch, roll) * 16384).astype(int)
    return Frame(i, i * 50, *q.tolist(), calib, flags)


def feed(session: Session, t0: float, t1: float, pitch: float = 0.0, roll: float = 0.0, *, flags: int = 0,
         calib: int = 0xFF) -> None:
    for k in range(int(round((t1 - t0) / 0.05))):
        t = t0 + k * 0.05
        session.frame(t, frame(int(round(t / 0.05)), pitch, roll, flags=flags, calib=calib))


def text_of(renderable, width: int = 110) -> str:
    c = Console(record=True, width=width, color_system=None)
    c.print(renderable)
    return c.export_text()


def started(mode: str = "arm") -> tuple[Session, LiveStateObserver]:
    s = Session(operator=ScriptedOperator(0.5, []), initial_mode=mode)
    obs = LiveStateObserver(s)
    feed(s, 0.0, 2.0)
    return s, obs


def flat(text: str) -> str:
    """The view's words in one line: panel borders gone, wrapped lines joined."""
    return " ".join(ln.strip(" │╭╮╰╯─") for ln in text.splitlines()).replace("  ", " ")


def line_with(text: str, *needles: str) -> str:
    lines = [ln for ln in text.splitlines() if all(n in ln for n in needles)]
    assert lines, f"no line with {needles} in:\n{text}"
    return lines[0]


def test_tilt_beyond_saturation_in_arm_mode_shows_lift_up_at_a_full_bar():
    s, obs = started("arm")
    feed(s, 2.0, 3.0, pitch=-60.0)  # head back, past the 45° saturation
    out = text_of(render(obs.latest))
    assert "MODE  ARM" in out and "▶ ACTIVE" in out
    # the tilt, in words and on its scale: the head marker off the negative end
    assert "head back → lift up FULL" in out
    assert "◀ head back: lift up" in out and "head forward: lift down ▶" in out
    scale = line_with(out, "┃", "head back → lift up")
    assert scale.split("│")[1].lstrip().startswith("◀")  # the head: off the scale, at the left end
    # the commanded lift speed: a full bar to the positive side, its value and words
    lift = line_with(out, "lift ", "m/s")
    assert "│" + "█" * BAR_HALF in lift
    assert "+0.150 m/s" in lift and "+100 % FULL" in lift and "lift up" in lift
    arm = line_with(out, "arm ", "m/s")
    assert "█" not in arm and "still" in arm


def test_a_tilt_inside_the_ramp_shows_its_share_and_position():
    s, obs = started("drive")
    feed(s, 2.0, 3.0, pitch=30.0)  # halfway from the dead zone (15°) to saturation (45°)
    st = obs.latest
    out = text_of(render(st))
    assert "head forward → forward  50 %" in out
    fwd = line_with(out, "base_translate", "m/s")
    assert "+0.150 m/s" in fwd and "+50 %" in fwd and "forward" in fwd
    assert "█" * (BAR_HALF // 2) in fwd and "█" * (BAR_HALF // 2 + 1) not in fwd
    # the marker sits right of the zero, between the dead zone's edge and saturation
    line = str(tilt_scale(st.pitch, 41))
    zero, head, sat = line.index("│"), line.index("●"), line.rindex("┃")
    assert zero < head < sat
    assert line[head - 1] == "─" and line[zero + 1] == "·"


def test_stale_data_shows_as_stale():
    s, obs = started("drive")
    feed(s, 2.0, 2.5, pitch=30.0)
    s.advance(4.0)  # the hat went quiet for 1.5 s
    out = text_of(render(obs.latest))
    assert "⚠ STALE: no fresh head data, robot held still" in out
    assert re.search(r"last frame 1\.55 s ago \(STALE\)", out)
    assert "holding the robot still: stale" in out
    assert "█" not in line_with(out, "base_translate", "m/s")


def test_every_teleop_state_has_its_words_and_symbol():
    # a state Teleop gains without an entry here would show as "?" in the view
    assert set(STATE_STYLE) == set(STATES)
    assert len({sym + words for sym, words, _ in STATE_STYLE.values()}) == len(STATES)


def test_a_tilt_while_not_active_never_reads_as_motion():
    s, obs = started("drive")
    feed(s, 2.0, 2.5, roll=-60.0)
    assert "tilt left → turn left FULL" in text_of(render(obs.latest))
    s.advance(3.5)  # stale: the last sample is still a tilt, the robot is held still
    out = flat(text_of(render(obs.latest)))
    assert "tilt left: would be turn left full speed; stale, nothing moves" in out
    assert "→ turn left" not in out


def test_a_view_whose_snapshots_stopped_coming_says_so():
    s, obs = started("drive")
    now = [obs.latest.wall_s + 0.2]
    view = TerminalView(obs, clock=lambda: now[0])
    assert "NO UPDATES" not in text_of(view)
    now[0] += 3.0
    assert "⚠ NO UPDATES for 3.2 s" in text_of(view)


def test_a_switch_in_progress_shows_what_the_user_should_do():
    s = Session(operator=ClickerOperator("arm"), initial_mode="arm")
    obs = LiveStateObserver(s)
    feed(s, 0.0, 1.0)
    feed(s, 1.0, 1.1, flags=FLAG_BUTTON)  # one press of the hat's switch
    feed(s, 1.1, 1.3)
    out = text_of(render(obs.latest))
    assert "⇄ SWITCHING: robot stopped" in out
    assert "» counting clicks: 1 so far (robot stopped); 1 stop, 2 next mode (wrist), 3 previous (drive)" in flat(out)


def test_a_shake_in_a_scripted_session_shows_the_scripts_answer():
    s, obs = started("drive")
    s.operator.on_shake(2.0)  # as the session does when Teleop recognises a shake
    s.teleop.begin_switch(2.0)
    feed(s, 2.0, 2.4)
    out = text_of(render(obs.latest))
    assert "⇄ SWITCHING" in out and "» scripted: cancel at 2.8 s" in out


def test_fault_low_battery_and_calibration_levels_show_in_words():
    s, obs = started("drive")
    s.frame(2.0, frame(40, flags=FLAG_SENSOR_FAULT | FLAG_LOW_BATTERY, calib=0b11_10_01_00))
    out = text_of(render(obs.latest))
    assert "✖ FAULT: sensor data invalid, robot held still" in out
    assert "✖ SENSOR FAULT" in out and "⚠ LOW BATTERY" in out
    assert "BNO055 calib sys 3 gyro 2 accel 1 mag 0 (of 3)" in out
    assert "no valid sample" in out


def test_before_the_first_frame_and_before_calibration():
    s = Session(operator=ScriptedOperator(5.0, []))
    obs = LiveStateObserver(s)
    out = text_of(render(obs.latest))
    assert "■ IDLE" in out and "not calibrated yet" in out and "no frame yet" in out
    assert "waiting for the session's first frame" in text_of(render(None))


def test_comfort_limits_and_a_narrow_terminal():
    s = Session(operator=ScriptedOperator(0.5, []))
    obs = LiveStateObserver(s, comfort={"pitch": (40.0, 30.0), "roll": (35.0, 35.0)})
    feed(s, 0.0, 2.0)
    out = text_of(render(obs.latest), width=80)
    assert "your limits -30/+40°" in out and "your limits ±35°" in out
    assert "╎" in line_with(out, "┃", "·")
    assert max(len(x) for x in out.splitlines()) <= 80


def test_live_monitor_draws_the_final_view_when_stopped():
    s, _ = started("arm")
    c = Console(record=True, width=110, color_system=None, force_terminal=False)
    with LiveMonitor(s, console=c) as mon:
        feed(s, 2.0, 3.0, pitch=-60.0)
        assert mon.observer.latest.actuator("lift").fraction == 1.0
    out = c.export_text()
    assert "head back → lift up FULL" in out


def test_log_lines_print_above_the_view_and_the_handler_is_put_back():
    """A warning logged while the view runs goes through the view's console (rich keeps
    the view below it) instead of being written into the middle of a redraw."""
    import io
    import logging

    s, _ = started("arm")
    c = Console(record=True, width=110, color_system=None, force_terminal=False, file=io.StringIO())
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(h)
    try:
        with LiveMonitor(s, console=c):
            assert h.stream is not sys.stderr  # the handler writes through the console now
            logging.getLogger("hatlink.test").warning("the link is slow")
        assert h.stream is sys.stderr  # put back
    finally:
        root.removeHandler(h)
    out = c.export_text()
    assert "WARNING hatlink.test: the link is slow" in out
    assert out.index("the link is slow") < out.rindex("MODE")  # the final view comes after it


def hatlink(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, COLUMNS="130")  # rich's width when stderr is not a terminal
    return subprocess.run([sys.executable, "-m", "hatlink", *args], capture_output=True, text=True, timeout=timeout,
                          env=env)


def test_monitor_command_runs_a_sim_to_its_end():
    r = hatlink("monitor", "sim:blanket?speed=max&duration=12")
    assert r.returncode == 0, r.stderr
    err = r.stderr
    assert "no robot moves; the commands go to a simulated Stretch" in err
    assert "hatlink monitor" in err and "robot SimStretch (moves nothing)" in err
    assert "sim:blanket?speed=max&duration=12" in err
    assert "0 gate interventions" in err
    # the final view: the session ended (the source stopped), so the data is stale
    assert "⚠ STALE" in err and "GATE ✓ 0 interventions" in err


def test_monitor_command_runs_on_a_replay(tmp_path):
    cap = tmp_path / "s.hcap"
    r = hatlink("record", "sim:blanket?speed=max&duration=6", "-o", str(cap))
    assert r.returncode == 0, r.stderr
    r = hatlink("monitor", f"replay:{cap}?speed=max", "--switch", "cycle")
    assert r.returncode == 0, r.stderr
    err = flat(r.stderr)
    assert f"hatlink replay:{cap}?speed=max" in err and "(CyclingOperator) shake your head: next mode" in err
    assert "LINK closed" in err and "frames 120 lost 0" in err


def test_monitor_and_teleop_monitor_help():
    r = hatlink("monitor", "--help")
    assert r.returncode == 0
    words = " ".join(r.stdout.split())
    assert "no robot moves" in words and "--profile" in words and "SOURCE" in words
    r = hatlink("teleop", "--help")
    assert r.returncode == 0 and "--monitor" in r.stdout


def test_teleop_monitor_shows_the_view_beside_the_robot():
    r = hatlink("teleop", "sim:blanket?speed=max&duration=6", "--monitor", "--robot", "print")
    assert r.returncode == 0, r.stderr
    assert "hatlink monitor" in r.stderr and "robot PrintRobot (moves nothing)" in r.stderr
    assert "still" in r.stdout  # the print robot's lines went on as usual
