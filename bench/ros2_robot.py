"""The ROS 2 robot's costs: publishing a command, its delivery, and the start and end calls.

    python bench/ros2_robot.py [--commands N] [--rate HZ]

Runs ``host/tests/ros2_stand_in.py`` (stretch_driver's topic and service
names, in another process, subscriptions of depth 1 as stretch_driver's) on a
random domain id with the localhost range, opens a ``Ros2Robot`` on it with
its defaults and measures:

* ``Ros2Robot.open()``: the node, the publishers and the navigation-mode
  service call, once the stand-in is running;
* a command (``Robot.stop``: one Twist and one JointState published), the
  time of the call, N times at ``--rate`` Hz;
* delivery: from the JointState's stamp (host time just before publishing)
  to the stand-in's callback (its host time), same computer, Fast DDS;
* ``Ros2Robot.close()``: the final zero, its acknowledgement and the stop
  service call;
* how many commands the stand-in received: with keep-last depth 1 a command
  still unacknowledged when the next is published is replaced by it (the
  newest wins, by design), which a loaded machine shows at 50 Hz.

Prints one ``BENCH_RESULT`` line; docs/ros2.md has the figures.
"""

from __future__ import annotations

import argparse
import platform
import random
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "host" / "tests"))
sys.path.insert(0, str(HERE.parent / "host"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commands", type=int, default=500)
    ap.add_argument("--rate", type=float, default=50.0, help="commands a second (default: 50)")
    a = ap.parse_args()

    from ros2_stand_in import StandIn

    from hatlink.robots.ros2 import Ros2Robot
    from hatlink.ros2.node import RosNode, RosOptions

    domain = random.SystemRandom().randint(120, 230)
    stand_in = StandIn(domain)
    try:
        robot = Ros2Robot(RosNode(RosOptions(domain_id=domain)))
        t = time.perf_counter()
        robot.open()
        open_s = time.perf_counter() - t
        while robot._twist_pub.get_subscription_count() < 1 or robot._joint_pub.get_subscription_count() < 1:
            time.sleep(0.01)
        mark = stand_in.mark()
        calls = []
        period = 1.0 / a.rate
        nxt = time.perf_counter()
        for _ in range(a.commands):
            nxt += period
            t = time.perf_counter()
            robot.stop(0.0)
            calls.append(time.perf_counter() - t)
            time.sleep(max(0.0, nxt - time.perf_counter()))
        stand_in.wait(lambda lines: len([x for x in lines[mark:] if x.get("topic") == "joints"]) >= a.commands, 10.0)
        got = stand_in.since(mark, "joints")
        t = time.perf_counter()
        robot.close()
        close_s = time.perf_counter() - t
    finally:
        stand_in.close()
    lat = np.array([x["got"] - x["stamp"] for x in got]) * 1e3
    us = np.array(calls) * 1e6
    print(f"# {platform.python_version()}, {platform.processor() or platform.machine()}, "
          f"{a.commands} commands at {a.rate:g} Hz, domain {domain}, localhost")
    print(f"BENCH_RESULT ros2_robot open {open_s * 1e3:.0f} ms; command call p50 {np.percentile(us, 50):.0f} us "
          f"p99 {np.percentile(us, 99):.0f} us; delivery p50 {np.percentile(lat, 50):.2f} ms "
          f"p99 {np.percentile(lat, 99):.2f} ms max {lat.max():.2f} ms; received {len(got)}/{a.commands}; "
          f"close {close_s * 1e3:.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
