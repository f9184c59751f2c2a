"""``hatlink export CAPTURE -o session.mcap``: a capture as MCAP with ROS 2 messages."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "export",
        help="write a capture as an MCAP file with ROS 2 messages (Foxglove, ros2 bag)",
        description=(
            "Re-run a capture through Teleop and the safety gate (with the capture's recorded decisions; "
            "without them, start 1 s after the first usable frame and each head shake selects the next mode) and write an MCAP file "
            "in rosbag2's format (profile ros2, CDR, ros2msg schemas): the frames' bytes, the head "
            "orientation (sensor_msgs/Imu), the commands the robot would have got (geometry_msgs/Twist and "
            "sensor_msgs/JointState, under /hatlink/replay/ so that playing the file drives no robot), mode, state, the capture's events, the decisions, "
            "the gate's interventions and diagnostics. Log times are host receive times. "
            "Needs the ros2 extra (pip install -e '.[ros2]'). Topics: docs/ros2.md, 'Export to MCAP'."
        ),
    )
    p.add_argument("capture", help="capture file (.hcap)")
    p.add_argument("-o", "--output", default=None, help="MCAP file to write (default: the capture's name with .mcap)")
    p.add_argument("--profile", default=None, help="Teleop profile of the re-run (default: the capture's, else paper)")
    p.add_argument("--overwrite", action="store_true", help="replace the MCAP file if it exists")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


class Progress:
    """Progress on stderr: a line at every 10 % of the capture's records."""

    def __init__(self, stream=None, step_pct: int = 10) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.step = step_pct
        self.shown = 0

    def __call__(self, done: int, total: int) -> None:
        pct = 100 * done // max(total, 1)
        if pct >= self.shown + self.step or (done == total and self.shown < 100):
            self.shown = pct - pct % self.step if done < total else 100
            print(f"hatlink export: {self.shown:3d} % ({done}/{total} records)", file=self.stream, flush=True)


def run(args: argparse.Namespace) -> int:
    from ..ros2 import require_rclpy

    require_rclpy()  # a clear error naming the extra, before any work
    try:
        import mcap  # noqa: F401
    except ImportError as e:
        from ..ros2 import INSTALL_HINT, Ros2Unavailable

        raise Ros2Unavailable(f"the mcap package is not installed ({e}): {INSTALL_HINT}") from e
    from ..ros2.mcap_export import CMD_VEL, FRAMES, export_capture

    src = Path(args.capture)
    out = Path(args.output) if args.output else src.with_suffix(".mcap")
    res = export_capture(
        src, out, profile=args.profile, overwrite=args.overwrite, progress=None if args.quiet else Progress()
    )
    if res.damage:
        print(f"hatlink export: {src} is damaged ({res.damage}); exported what came before", file=sys.stderr)
    span = (res.last_ns - res.first_ns) / 1e9
    print(
        f"{res.path}: {res.messages} messages over {span:.1f} s ({res.counts[FRAMES]} frames, "
        f"{res.counts[CMD_VEL]} commands, {res.frames_lost} frames lost); profile {res.profile}, "
        f"decisions {res.operator}; {res.wall_s:.1f} s"
    )
    return 0
