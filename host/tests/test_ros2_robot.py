"""Ros2Robot on real ROS 2 (rclpy over Fast DDS) against a stretch_driver stand-in in another process.

The stand-in (``ros2_stand_in.py``) has stretch_driver's topic and service
names and types and reports every message it receives.  One stand-in serves
the whole module, on a random domain id with the localhost discovery range,
so nothing else on the network is seen or disturbed.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

try:
    import rclpy  # noqa: F401
except ImportError:  # a failure, never a skip
    rclpy = None

from ros2_stand_in import domain_id, poll  # noqa: E402

from hatlink import Session
from hatlink.errors import RobotError
from hatlink.switching import CyclingOperator

DOMAIN_ID = domain_id(0)  # random per run, one per module (ros2_stand_in.py)
DEPTH = 5000  #: keep-last depth for the tests, so that every command can be compared

# A scripted head, t_s → (pitch, roll) held in phases (the drive profile: pitch + forward, roll - left).
START_S = 2.5
PHASES = [  # label, pitch, roll, start of the hold, end of the hold (s)
    ("forward", 30.0, 0.0),
    ("back", -30.0, 0.0),
    ("left", 0.0, -32.0),
    ("right", 0.0, 32.0),
]


def write_motion(path: Path) -> list[tuple[str, float, float]]:
    """The phases as a motion CSV (100 Hz); returns (label, hold start, hold end) of each."""
    t, rows, holds = 0.0, [], []
    pose = [0.0, 0.0]

    def seg(dur: float, to: tuple[float, float]) -> None:
        nonlocal t
        a = list(pose)
        n = int(round(dur * 100))
        for i in range(1, n + 1):
            u = 0.5 - 0.5 * math.cos(math.pi * i / n)
            rows.append((t + i / 100, a[0] + u * (to[0] - a[0]), a[1] + u * (to[1] - a[1])))
        t += n / 100
        pose[:] = to

    rows.append((0.0, 0.0, 0.0))
    seg(3.0, (0.0, 0.0))
    for label, p, r in PHASES:
        seg(0.7, (p, r))
        h0 = t
        seg(2.0, (p, r))
        holds.append((label, h0, t))
        seg(0.7, (0.0, 0.0))
        seg(0.6, (0.0, 0.0))
    seg(1.0, (0.0, 0.0))
    path.write_text("t_s,yaw_deg,pitch_deg,roll_deg\n" + "".join(f"{a:.2f},0.0,{b:.4f},{c:.4f}\n" for a, b, c in rows))
    return holds


@pytest.fixture(scope="module")
def stand_in():
    if rclpy is None:
        pytest.fail("rclpy is not installed: pip install -e '.[ros2]' (the ROS 2 tests need it)")
    from ros2_stand_in import StandIn

    s = StandIn(DOMAIN_ID, "--depth", str(DEPTH))
    yield s
    s.close()


@pytest.fixture(scope="module")
def motion(tmp_path_factory):
    path = tmp_path_factory.mktemp("ros2") / "tilts.csv"
    holds = write_motion(path)
    return path, holds


def make_robot(**kw):
    from hatlink.robots.ros2 import Ros2Robot
    from hatlink.ros2.node import RosNode, RosOptions

    class Matched(Ros2Robot):
        """The real robot; its open() also waits until the stand-in's subscriptions have matched
        (so that the first commands are not published before anyone listens: the tests count them all)."""

        def open(self):
            super().open()
            assert poll(lambda: self._twist_pub.get_subscription_count() >= 1
                        and self._joint_pub.get_subscription_count() >= 1, 10.0), "the stand-in never subscribed"

    kw.setdefault("depth", DEPTH)
    if kw["depth"] > 100:  # a deep queue is acknowledged only at Fast DDS's heartbeat (~3 s): the test waits itself
        kw.setdefault("ack_timeout_s", 0.05)
    return Matched(RosNode(RosOptions(domain_id=DOMAIN_ID)), **kw)


def run(stand_in, url, mode="drive", *, on_tick=None, robot=None, raises=None):
    """Run a session on ``url`` with a Ros2Robot; the gated commands given to it, and the stand-in's lines."""
    robot = robot or make_robot()
    ticks = []

    def tick(gated, cmd):
        ticks.append((gated, cmd))
        if on_tick is not None:
            on_tick(gated, cmd)

    mark = stand_in.mark()
    sess = Session(url, robot, "paper", operator=CyclingOperator(START_S, initial_mode=mode), initial_mode=mode, on_tick=tick)
    if raises is None:
        sess.run()
    else:
        with pytest.raises(raises):
            sess.run()
    assert robot.published > 0
    assert stand_in.wait(
        lambda lines: len([x for x in lines[mark:] if x.get("topic") == "cmd_vel"]) >= robot.published
        and len([x for x in lines[mark:] if x.get("topic") == "joints"]) >= robot.published
        and any(x.get("service") == "/stop_the_robot" for x in lines[mark:]),
        20.0,
    ), "the stand-in did not get every command and the stop"
    return robot, ticks, mark


def twists(stand_in, mark):
    return [(x["linear"], x["angular"]) for x in stand_in.since(mark, "cmd_vel")]


# --- the Twist values, phase by phase ----------------------------------------------------------

def test_twist_values_follow_the_session_phase_by_phase_with_signs(stand_in, motion):
    path, holds = motion
    robot, ticks, mark = run(stand_in, f"sim:{path}?speed=max")
    got = twists(stand_in, mark)
    # every command the gate gave the robot went out, zeros included, then the final zero(s) of stop/close
    moving_ticks = len(ticks)
    assert len(got) == robot.published >= moving_ticks
    for (lin, ang), (gated, _) in zip(got, ticks):
        assert lin == [gated.velocities["base_translate"], 0.0, 0.0]
        assert ang == [0.0, 0.0, gated.velocities["base_rotate"]]
    for lin, ang in got[moving_ticks:]:
        assert lin == [0.0, 0.0, 0.0] and ang == [0.0, 0.0, 0.0]
    assert sum(1 for g, _ in ticks if g.velocities["base_translate"] == 0.0 and g.velocities["base_rotate"] == 0.0) > 20
    # phase by phase, in the middle of each hold
    expect = {"forward": (1, 0), "back": (-1, 0), "left": (0, 1), "right": (0, -1)}
    for label, h0, h1 in holds:
        sel = [i for i, (g, _) in enumerate(ticks) if h0 + 0.4 <= g.t <= h1 - 0.2]
        assert len(sel) >= 10, label
        lx = np.array([got[i][0][0] for i in sel])
        az = np.array([got[i][1][2] for i in sel])
        sx, sz = expect[label]
        assert (np.sign(lx) == sx).all(), (label, lx)
        assert (np.sign(az) == sz).all(), (label, az)
        moving = lx if sx else az
        assert np.abs(moving).min() > 0.02, (label, moving)  # well beyond a rounding error: m/s, rad/s
        assert np.abs(moving).max() <= 1.0 + 1e-9
    # the navigation mode was asked for before the first command, the stop after the session
    lines = stand_in.since(mark)
    first_cmd = next(i for i, x in enumerate(lines) if x.get("topic") == "cmd_vel")
    assert [i for i, x in enumerate(lines) if x.get("service") == "/switch_to_navigation_mode"] == [
        i for i, x in enumerate(lines) if x.get("service") == "/switch_to_navigation_mode" and i < first_cmd
    ] != []
    assert robot.stop_result == (True, "Stopped the robot.")


def test_zeros_while_stale_are_published(stand_in, motion):
    path, holds = motion
    label, h0, h1 = holds[0]  # forward: moving when the radio stalls for 1 s
    stall = h0 + 0.8
    robot, ticks, mark = run(stand_in, f"sim:{path}?speed=max&stall_at={stall}&stall_s=1.0")
    got = twists(stand_in, mark)
    assert len(got) == robot.published >= len(ticks)
    inside = [i for i, (g, _) in enumerate(ticks) if stall + 0.35 <= g.t <= stall + 0.9]
    before = [i for i, (g, _) in enumerate(ticks) if h0 + 0.3 <= g.t < stall - 0.05]
    assert len(inside) >= 4 and before
    assert all(got[i][0][0] > 0.02 for i in before)  # driving forward until the stall
    for i in inside:
        assert got[i] == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert ticks[i][0].blocked == "stale" or ticks[i][1].state == "stale"


def test_zeros_while_switching_and_joint_states_in_arm_mode(stand_in):
    # the blanket task: shakes and mode switches, the arm extended and the lift raised in arm mode
    robot = make_robot()
    ticks = []
    mark = stand_in.mark()
    from hatlink.sim.motion import builtin_motion
    from hatlink.switching import ScriptedOperator

    m = builtin_motion("blanket")
    sess = Session("sim:blanket?speed=max", robot, "paper", operator=ScriptedOperator(m.start_s, m.mode_requests),
                   on_tick=lambda g, c: ticks.append((g, c)))
    sess.run()
    assert stand_in.wait(lambda lines: len([x for x in lines[mark:] if x.get("topic") == "joints"]) >= robot.published, 20.0)
    got = twists(stand_in, mark)
    joints = stand_in.since(mark, "joints")
    assert len(got) == len(joints) == robot.published >= len(ticks)
    switching = [i for i, (g, c) in enumerate(ticks) if c.state == "switching"]
    assert len(switching) >= 5
    for i in switching:
        assert got[i] == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert joints[i]["velocity"] == [0.0] * 5
    names = ["joint_lift", "joint_arm", "joint_wrist_yaw", "joint_wrist_pitch", "joint_gripper_finger_left"]
    keys = ["lift", "arm", "wrist_yaw", "wrist_pitch", "gripper"]
    for j, (g, c) in zip(joints, ticks):
        assert j["name"] == names and j["position"] == []
        assert j["velocity"] == [g.velocities[k] for k in keys]
    arm = [i for i, (g, c) in enumerate(ticks) if c.mode == "arm" and c.state == "active"]
    extend = [joints[i]["velocity"][1] for i in arm if joints[i]["velocity"][1] != 0.0]
    lift = [joints[i]["velocity"][0] for i in arm if joints[i]["velocity"][0] != 0.0]
    assert extend and all(v > 0 for v in extend)  # "extend": roll right extends the arm (+ out)
    assert lift and all(v > 0 for v in lift)  # "lift": head up raises the lift (+ up)
    assert max(extend) > 0.05 and max(lift) > 0.02
    # the JointState is stamped with host time
    import time

    assert abs(joints[-1]["stamp"] - time.time()) < 60.0


def test_joint_states_in_wrist_mode(stand_in, motion):
    path, holds = motion
    robot, ticks, mark = run(stand_in, f"sim:{path}?speed=max", mode="wrist")
    joints = stand_in.since(mark, "joints")
    assert len(joints) == robot.published
    # paper profile, wrist: pitch → -wrist_pitch (a nod tips the wrist down), roll → -wrist_yaw (right tilt turns right)
    expect = {"forward": (3, -1), "back": (3, 1), "left": (2, 1), "right": (2, -1)}
    for label, h0, h1 in holds:
        col, sign = expect[label]
        sel = [i for i, (g, _) in enumerate(ticks) if h0 + 0.4 <= g.t <= h1 - 0.2]
        v = np.array([joints[i]["velocity"][col] for i in sel])
        assert len(v) >= 10 and (np.sign(v) == sign).all() and np.abs(v).min() > 0.05, (label, v)
        other = [joints[i]["velocity"][c] for i in sel for c in range(5) if c != col]
        assert other == [0.0] * len(other), label
    for lin, ang in twists(stand_in, mark):  # the base never moves in wrist mode
        assert lin == [0.0, 0.0, 0.0] and ang == [0.0, 0.0, 0.0]


# --- the final zero on every way out ---------------------------------------------------------------

@pytest.mark.parametrize("how", ["ctrl_c", "exception"])
def test_final_zero_on_ctrl_c_and_on_an_exception(stand_in, motion, how):
    path, holds = motion
    seen = []

    def on_tick(gated, cmd):
        seen.append(gated.moving)
        if sum(seen) == 8:  # driving forward for 0.8 s
            raise KeyboardInterrupt if how == "ctrl_c" else ValueError("a bug in the user's callback")

    robot, ticks, mark = run(stand_in, f"sim:{path}?speed=max", on_tick=on_tick,
                             raises=KeyboardInterrupt if how == "ctrl_c" else ValueError)
    got = twists(stand_in, mark)
    assert len(got) == robot.published == len(ticks) + 2  # Session's stop, then close()'s own final zero
    assert got[len(ticks) - 1][0][0] > 0.02  # the last tick moved the base forward ...
    assert got[-1] == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]) == got[-2]  # ... and zeros followed
    assert stand_in.since(mark, "joints")[-1]["velocity"] == [0.0] * 5
    assert len(stand_in.since(mark, service="/stop_the_robot")) == 1


# --- services ------------------------------------------------------------------------------------

def test_an_absent_navigation_service_is_a_clear_robot_error(stand_in):
    robot = make_robot(navigation_service="/nobody/switch_to_navigation_mode", service_timeout_s=0.5)
    with pytest.raises(RobotError, match=r"did not appear within 0.5 s on ROS domain \d+ .*stretch_driver.*--ros-range subnet"):
        robot.open()
    assert not robot.ros.is_open  # nothing left running
    robot.close()  # harmless after a failed open


def test_a_refused_navigation_mode_is_a_robot_error_with_the_drivers_message(stand_in):
    mark = stand_in.mark()
    robot = make_robot(navigation_service="/refusing/switch_to_navigation_mode")
    with pytest.raises(RobotError, match="refused: 'cannot switch: robot not homed'"):
        robot.open()
    assert stand_in.wait(lambda lines: any(x.get("service") == "/refusing/switch_to_navigation_mode" for x in lines[mark:]), 5.0)
    assert not robot.ros.is_open


def test_a_joint_topic_nobody_reads_is_a_warning_at_open(stand_in, caplog):
    """stretch_driver does not read the joint topic: with nothing listening there the user
    is told at start-up that arm, wrist and gripper modes will move nothing."""
    from hatlink.robots.ros2 import Ros2Robot
    from hatlink.ros2.node import RosNode, RosOptions

    robot = Ros2Robot(RosNode(RosOptions(domain_id=DOMAIN_ID)), joint_topic="/nobody/reads/this", stop_service=None)
    with caplog.at_level("WARNING", logger="hatlink.robots.ros2"):
        robot.open()
        robot.close()
    assert any("nothing subscribes to /nobody/reads/this" in r.getMessage() and "arm, wrist and gripper" in r.getMessage()
               for r in caplog.records), [r.getMessage() for r in caplog.records]
    caplog.clear()
    robot = make_robot(stop_service=None)  # the stand-in reads the default joint topic
    with caplog.at_level("WARNING", logger="hatlink.robots.ros2"):
        robot.open()
        robot.close()
    assert not any("arm, wrist and gripper" in r.getMessage() for r in caplog.records)
    assert not any("although" in r.getMessage() for r in caplog.records)  # the stand-in reads cmd_vel too


def test_a_cmd_vel_nobody_reads_after_navigation_mode_is_a_warning_at_open(stand_in, caplog):
    """The driver answered the navigation-mode call but nothing listens on our cmd_vel (a driver
    launched without the remapping): after waiting up to the service timeout, the user is told."""
    import time

    from hatlink.robots.ros2 import Ros2Robot
    from hatlink.ros2.node import RosNode, RosOptions

    robot = Ros2Robot(RosNode(RosOptions(domain_id=DOMAIN_ID)), cmd_vel="/nobody/cmd_vel", stop_service=None,
                      service_timeout_s=3.0)  # also the service discovery's wait: not shorter
    with caplog.at_level("WARNING", logger="hatlink.robots.ros2"):
        t0 = time.monotonic()
        robot.open()
        waited = time.monotonic() - t0
        robot.close()
    msgs = [r.getMessage() for r in caplog.records]
    assert any("nothing subscribes to /nobody/cmd_vel although /switch_to_navigation_mode answered" in m
               for m in msgs), msgs
    assert waited >= 3.0  # it waited the service timeout for discovery before saying so


def test_services_can_be_left_out_and_the_default_qos_is_reliable_depth_1_volatile(stand_in):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    mark = stand_in.mark()
    robot = make_robot(navigation_service="", stop_service=None, depth=1)
    robot.open()
    try:
        node = robot.ros.node
        assert poll(lambda: node.count_subscribers("/stretch/cmd_vel") >= 1, 10.0)
        # as the graph sees it (an earlier test's publisher may linger in discovery until its lease ends)
        infos = [i for i in node.get_publishers_info_by_topic("/stretch/cmd_vel") if i.node_name == "hatlink"]
        assert infos
        for info in infos:
            assert info.topic_type == "geometry_msgs/msg/Twist"
            q = info.qos_profile
            assert (q.reliability, q.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
        assert robot._twist_pub.qos_profile.depth == 1  # (DDS discovery does not carry the depth)
        js = node.get_publishers_info_by_topic("/hatlink/joint_velocities")
        assert js and {i.topic_type for i in js} == {"sensor_msgs/msg/JointState"}
        robot.stop(0.0)
    finally:
        robot.close()
    assert stand_in.wait(lambda lines: len([x for x in lines[mark:] if x.get("topic") == "cmd_vel"]) >= 2, 10.0)
    assert stand_in.since(mark, service="/stop_the_robot") == []
    assert stand_in.since(mark, service="/switch_to_navigation_mode") == []


def test_a_moving_command_before_open_is_refused():
    robot = make_robot()
    robot.stop(0.0)  # a stop is always allowed (nothing to send it to yet)
    with pytest.raises(RobotError, match="not open"):
        robot._apply({"base_translate": 0.1}, 0.0, None)
    assert robot.published == 0 and not robot.ros.is_open  # nothing was published, no node was started


# --- the command line, interrupted for real -------------------------------------------------------

def test_teleop_robot_ros2_ctrl_c_mid_turn_ends_with_a_zero_and_the_stop_service(stand_in):
    """`hatlink teleop --robot ros2` in its own process, in real time, gets a real SIGINT while
    the base turns: the last Twist stretch_driver's stand-in receives is all zeros, and the stop
    service is called after it (not just a KeyboardInterrupt raised inside a Session)."""
    import os
    import signal
    import subprocess

    mark = stand_in.mark()
    # no navigation-mode call: waiting for its discovery delays the hat's start against the script's
    # session clock, and the scripted start can then fall in the virtual hat's boot (calibration fails,
    # nothing moves; see the review notes). The call itself is tested above.
    p = subprocess.Popen([sys.executable, "-m", "hatlink", "teleop", "sim:blanket?speed=1", "--robot", "ros2",
                          "--ros-domain-id", str(DOMAIN_ID), "--ros-navigation-service", "", "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        # the blanket task turns left a few seconds in (sim/motion.py): wait until the base is turning
        turning = stand_in.wait(lambda lines: p.poll() is not None or any(
            x.get("topic") == "cmd_vel" and x["angular"][2] > 0.02 for x in lines[mark:]), 40.0)
        if p.poll() is not None or not turning:
            p.kill()
            out, err = p.communicate()
            pytest.fail(f"the base never turned (exit {p.returncode}):\n{err}")
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    assert "stopped (Ctrl-C)" in err and "Traceback" not in err
    assert stand_in.wait(lambda lines: any(x.get("service") == "/stop_the_robot" for x in lines[mark:]), 10.0)
    lines = stand_in.since(mark)
    cmds = [i for i, x in enumerate(lines) if x.get("topic") == "cmd_vel"]
    stop = next(i for i, x in enumerate(lines) if x.get("service") == "/stop_the_robot")
    assert lines[cmds[-1]]["linear"] == [0.0, 0.0, 0.0] and lines[cmds[-1]]["angular"] == [0.0, 0.0, 0.0]
    assert cmds[-1] < stop  # the zero went out before the stop service was asked
    assert stand_in.since(mark, "joints")[-1]["velocity"] == [0.0] * 5
