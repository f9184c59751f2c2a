"""``hatlink teleop SOURCE``: drive a robot with the hat.

The hat in, safe velocities out, at the robot's rate: a thin shell over
:class:`hatlink.session.Session` (Teleop → safety gate → robot).  The robot
is stopped when the source ends, on Ctrl-C, on any error, and at once when
the link is lost.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from typing import Any, TextIO

from ..robots import ROBOTS
from .linkopts import add_link_options, link_url
from .ros2opts import add_ros2_options, ros2_from_args
from .webopts import add_web_options, start_web

SWITCHES = ("clicker", "gesture", "speech", "script", "cycle")


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "teleop",
        help="drive a robot with the hat (Teleop, safety gate, robot)",
        description=(
            "Open SOURCE (ble:NAME, serial:PORT, sim:..., replay:FILE) and drive a robot with the hat: "
            "head tilt → Teleop (calibration, the velocity law, the time model) → the safety gate → the "
            "robot, at --rate Hz (or at every frame with --per-frame). A one-line status shows the link, "
            "mode, state, calibration levels, speeds and the gate's interventions. Ctrl-C stops the "
            "robot and ends cleanly."
        ),
    )
    p.add_argument("source", help="link URL, e.g. ble:HAT-1A2B, serial:/dev/ttyUSB0, sim:blanket")
    p.add_argument("--robot", choices=ROBOTS, default="sim",
                   help="stretch: a Hello Robot Stretch through stretch_body (run it on the robot); sim: the "
                   "kinematic Stretch; print: a line per command, for dry runs; ros2: stretch_driver on ROS 2 "
                   "(/stretch/cmd_vel, docs/ros2.md) (default: %(default)s)")
    p.add_argument("--profile", default=None, help="Teleop profile: paper (default), study, a user profile or a TOML path")
    p.add_argument("--switch", choices=SWITCHES, default=None,
                   help="who decides start/stop/modes: clicker (the hat's switch, or any key here: a single "
                   "press stops, double/triple next/previous mode, a 1 s hold starts), gesture (head shakes "
                   "alone: a large one starts or pauses, a small one steps to the next mode), speech (a head shake, then "
                   "say \"start\" or \"switch to drive|arm|wrist|gripper\" into the microphone; \"stop\" at any "
                   "time; needs the speech extra), script (a built-in "
                   "sim: motion's own script), cycle (for dry runs on motion files and recordings: start "
                   "1.5 s after the hat's first usable frame, each head shake selects the next mode). Default: script for a built-in sim: "
                   "motion, else clicker")
    rate = p.add_mutually_exclusive_group()
    rate.add_argument("--rate", type=float, default=10.0, metavar="HZ", help="command rate (default: %(default)s Hz, as in the paper)")
    rate.add_argument("--per-frame", action="store_true", help="also command at every frame (the rate clock still stops the robot when frames stop)")
    p.add_argument("--record", metavar="FILE", help="record the session into a capture file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --record file")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of session time")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--monitor", action="store_true",
                   help="the live terminal view (tilt against the thresholds, mode, switch prompt, commanded "
                   "speeds, gate, link health; docs/live-view.md) instead of the status line")
    p.add_argument("--mic", default=None, metavar="DEVICE",
                   help="microphone for --switch speech: a sounddevice device number or name (default: the system's)")
    add_link_options(p)
    add_ros2_options(p)
    add_web_options(p)
    p.set_defaults(func=run)


class _Keys(threading.Thread):
    """Presses of any key in the terminal become clicker presses (cbreak mode, restored on exit)."""

    def __init__(self, stream: TextIO, press: Any) -> None:
        super().__init__(name="hatlink keys", daemon=True)
        self.stream, self.press = stream, press
        self._saved: Any = None

    def start(self) -> None:
        import termios
        import tty

        fd = self.stream.fileno()
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        super().start()

    def run(self) -> None:
        while True:
            ch = self.stream.read(1)
            if not ch:
                return
            self.press()

    def restore(self) -> None:
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None


def run(args: argparse.Namespace) -> int:
    import time

    from ..errors import ConfigError
    from ..link import make_transport
    from ..robots import open_robot
    from ..robots.sim import SimStretch
    from ..session import Session
    from ..status_line import status_line
    from ..switching import ClickerOperator, CyclingOperator, ScriptedOperator
    from ..switching.gesture import GestureOperator

    if not (0.5 <= args.rate <= 100.0):
        raise ConfigError(f"--rate {args.rate:g}: give 0.5 to 100 Hz (the paper uses 10)")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration:g}: give a positive number of seconds")
    url = link_url(args.source, args)
    transport = make_transport(url)  # builds, opens nothing
    motion = transport.motion  # a sim: motion's script, if any
    scripted = motion is not None and motion.start_s is not None
    switch = args.switch or ("script" if scripted else "clicker")
    keys = None
    listener: Any = None  # the microphone's listening thread, for --switch speech
    if switch == "script":
        if not scripted:
            raise ConfigError("--switch script needs a built-in scripted sim: motion (e.g. sim:blanket)")
        operator: Any = ScriptedOperator(motion.start_s, motion.mode_requests)
        initial_mode = motion.initial_mode
    elif switch == "gesture":
        initial_mode = motion.initial_mode if motion is not None else "drive"
        operator = GestureOperator(initial_mode)
    elif switch == "speech":
        from ..switching.feedback import Feedback
        from ..switching.speech import CommandRecognizer
        from ..switching.speech_live import Microphone
        from ..switching.speech_operator import LiveSpeechOperator

        if not transport.realtime:
            raise ConfigError(f"--switch speech listens to a microphone in real time, but {args.source} replays "
                              "as fast as it can: give a real-time source (e.g. sim:still?speed=1, ble:…)")
        initial_mode = motion.initial_mode if motion is not None else "drive"
        mic = Microphone(device=int(args.mic) if args.mic and args.mic.isdigit() else args.mic)  # no microphone: a SpeechError that says so, before the robot moves
        operator = listener = LiveSpeechOperator(CommandRecognizer(), mic, clock=lambda: session.clock_s(),
                                                 feedback=Feedback())
    elif switch == "cycle":
        initial_mode = motion.initial_mode if motion is not None else "drive"
        operator = CyclingOperator(1.5, initial_mode=initial_mode, after_first_frame=True)
    else:
        initial_mode = motion.initial_mode if motion is not None else "drive"
        operator = ClickerOperator(initial_mode)
        if sys.stdin.isatty():
            keys = _Keys(sys.stdin, operator.press)
    ros = ros2_from_args(args)  # --robot ros2 / --ros-topics: the node the robot and the hat topics share
    robot = ros.robot if ros is not None and ros.robot is not None else open_robot(args.robot)
    tty = sys.stderr.isatty()
    last = [0.0]

    def on_tick(gated: Any, cmd: Any) -> None:
        if args.quiet or args.monitor:
            return
        now = time.monotonic()
        if now - last[0] >= (0.2 if tty else 1.0):
            last[0] = now
            line = status_line(session)
            print(("\r" + line + "\x1b[K") if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)

    session = Session(url, robot, args.profile, operator=operator, initial_mode=initial_mode,
                      tick_hz=args.rate, per_frame=args.per_frame, on_tick=on_tick, keep_s=600.0)
    if ros is not None:
        ros.attach(session)  # the hat topics, whichever robot drives
    try:
        web = start_web(args)  # --web: binds its port and starts --camera now, before anything moves
    except BaseException:
        if ros is not None:
            ros.close()  # else the node's thread still spins at exit and the process aborts (SIGABRT)
        raise
    how = {"clicker": "press any key or the hat's switch: one press stops, a 1 s hold starts",
           "gesture": "a large head shake starts or pauses, a small one: the next mode",
           "speech": 'shake, then say "start" or "switch to drive|arm|wrist|gripper"; "stop" at any time',
           "script": "the motion's script decides", "cycle": "start 1.5 s after the first usable frame, each shake: the next mode"}[switch]
    name = getattr(args, "prog_name", "hatlink teleop")  # hatlink monitor runs this too
    print(f"{name}: {args.source} → {args.robot} ({switch}: {how}); Ctrl-C stops", file=sys.stderr)
    if keys is not None:
        keys.start()
    if listener is not None:
        listener.start()
    from ..live.terminal import LiveMonitor

    monitor = LiveMonitor(session).start() if args.monitor else None
    if web is not None:  # both views read one LiveStateObserver
        web.watch(session, monitor.observer if monitor is not None else None)
    ended = "the source ended"
    from .sigterm import EXIT_TERMINATED, Terminated, stop_requested

    # Ctrl-C and SIGTERM ask the loop to end at its next step (robot stopped, link closed,
    # capture complete) instead of raising at an arbitrary point; a second one raises.
    try:
        with stop_requested() as asked:
            session.run(record=args.record, record_overwrite=args.overwrite, duration_s=args.duration, stop=asked)
        if asked.why:
            ended = asked.why
        elif args.duration is not None and session.time_s >= args.duration:
            ended = f"--duration {args.duration:g} s"
    except KeyboardInterrupt as e:  # a second Ctrl-C or SIGTERM
        ended = "SIGTERM" if isinstance(e, Terminated) else "Ctrl-C"
    finally:
        if monitor is not None:
            monitor.stop()
        if web is not None:
            web.close()
        if keys is not None:
            keys.restore()
        if listener is not None:
            listener.close()
        if ros is not None:
            ros.close()
        if tty and not args.quiet and not args.monitor:
            print(file=sys.stderr)
    print(f"{name}: stopped ({ended}); the robot was told to stop. "
          f"{session.gate.interventions} gate interventions, {len(session.mode_switches)} mode switches"
          + (f"; capture {args.record}" if args.record else ""), file=sys.stderr)
    if isinstance(robot, SimStretch):
        st = robot.state
        print(f"simulated Stretch at the end: x {st.x_m:+.3f} m, y {st.y_m:+.3f} m, heading {math.degrees(st.theta_rad):+.1f}°, "
              f"lift {st.lift_m:.3f} m, arm {st.arm_m:.3f} m, wrist yaw {st.wrist_yaw_rad:+.3f} rad, "
              f"wrist pitch {st.wrist_pitch_rad:+.3f} rad, gripper {st.gripper_rad:.3f} rad")
    if ended == "SIGTERM":
        return EXIT_TERMINATED
    return 0 if session.gate.interventions == 0 else 1
