"""The hat topics on real ROS 2 (rclpy over Fast DDS), the node's network set-up and the CLI.

A stand-in process (``ros2_stand_in.py``) subscribes to ``/hatlink/imu``,
``/hatlink/mode``, ``/hatlink/state`` and ``/diagnostics`` and reports what it
receives.  A random domain id and the localhost range keep the tests to
themselves.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

try:
    import rclpy  # noqa: F401
except ImportError:  # a failure, never a skip
    rclpy = None

from ros2_stand_in import domain_id, poll  # noqa: E402

from hatlink import Session
from hatlink.protocol import Frame
from hatlink.robots.sim import SimStretch
from hatlink.session import SessionObserver

DOMAIN_ID = domain_id(1)  # random per run, one per module (ros2_stand_in.py)
DEPTH = 5000


@pytest.fixture(scope="module")
def stand_in():
    if rclpy is None:
        pytest.fail("rclpy is not installed: pip install -e '.[ros2]' (the ROS 2 tests need it)")
    from ros2_stand_in import StandIn

    s = StandIn(DOMAIN_ID, "--depth", str(DEPTH), "--no-services")
    yield s
    s.close()


class Frames(SessionObserver):
    """The decoded frames the session saw (to compare the Imu messages with)."""

    def __init__(self) -> None:
        self.frames: list[Frame] = []
        self.ticks: list[tuple[str, str]] = []

    def on_frame(self, t_s, frame):
        self.frames.append(frame)

    def on_tick(self, t_s, gated, command):
        self.ticks.append((command.mode, command.state))


def ros_node(**kw):
    from hatlink.ros2.node import RosNode, RosOptions

    return RosNode(RosOptions(domain_id=DOMAIN_ID, **kw))


def changes(seq):
    out = []
    for x in seq:
        if not out or out[-1] != x:
            out.append(x)
    return out


@pytest.fixture(scope="module")
def blanket_run(stand_in):
    """The blanket task on a simulated Stretch (not a ROS robot), with the hat topics published."""
    from hatlink.ros2.hat_topics import HatTopics
    from hatlink.sim.motion import builtin_motion
    from hatlink.switching import ScriptedOperator

    m = builtin_motion("blanket")
    mark = stand_in.mark()
    probe = Frames()
    sess = Session("sim:blanket?speed=max", SimStretch(), "paper", operator=ScriptedOperator(m.start_s, m.mode_requests))
    topics = HatTopics(ros_node(), depth=DEPTH, state_depth=DEPTH).open().attach(sess)
    sess.add_observer(probe)
    t0 = time.time()
    try:
        assert poll(lambda: all(p.get_subscription_count() >= 1 for p in topics._pubs.values()), 10.0)
        sess.run()
        t1 = time.time()
        assert stand_in.wait(lambda lines: len([x for x in lines[mark:] if x.get("topic") == "imu"]) >= len(probe.frames), 20.0)
    finally:
        topics.close()
    stand_in.wait(lambda lines: False, 0.3)  # the last diagnostics message
    got = stand_in.since(mark)  # this session's messages only (later tests publish more)
    return dict(sess=sess, probe=probe, topics=topics, got=got, t0=t0, t1=t1)


def of(run, topic):
    return [x for x in run["got"] if x.get("topic") == topic]


def test_imu_orientation_matches_the_decoded_frames(stand_in, blanket_run):
    probe = blanket_run["probe"]
    imu = of(blanket_run, "imu")
    assert len(probe.frames) > 800 and len(imu) == len(probe.frames) == blanket_run["topics"].counts["/hatlink/imu"]
    faults = 0
    for msg, f in zip(imu, probe.frames):
        assert msg["q"] == list(f.quat)  # exactly: raw registers × 2**-14 survive CDR's float64
        assert msg["frame_id"] == "hatlink_imu"
        assert msg["cov"][1:] == [-1.0, -1.0]  # no rates, no accelerations (REP 145)
        assert msg["cov"][0] == (-1.0 if f.sensor_fault else 0.0)
        faults += f.sensor_fault
    assert 0 < faults < len(imu)  # the boot frames are faults, the rest are not
    stamps = [m["stamp"] for m in imu]
    assert stamps == sorted(stamps)
    assert blanket_run["t0"] - 0.01 <= stamps[0] and stamps[-1] <= blanket_run["t1"] + 0.01  # host (Unix) time


def test_mode_and_state_follow_teleop(stand_in, blanket_run):
    probe = blanket_run["probe"]
    modes = [x["data"] for x in of(blanket_run, "mode")]
    states = [x["data"] for x in of(blanket_run, "state")]
    assert modes == changes(m for m, _ in probe.ticks) == ["drive", "arm", "gripper", "arm", "drive"]
    assert states == changes(s for _, s in probe.ticks)
    assert "active" in states and "switching" in states


def test_mode_and_state_are_latched_for_a_late_subscriber(stand_in):
    from ros2_stand_in import StandIn

    from hatlink.ros2.hat_topics import HatTopics
    from hatlink.switching import CyclingOperator

    sess = Session("sim:still?speed=max", SimStretch(), "paper", operator=CyclingOperator(2.5, initial_mode="wrist"),
                   initial_mode="wrist")
    with HatTopics(ros_node()).attach(sess):  # the defaults: mode and state keep the last value only
        sess.run()
        now = (sess.last_teleop.mode, sess.last_teleop.state)
        late = StandIn(DOMAIN_ID, "--no-services")  # joins after the session has ended
        try:
            assert late.wait(lambda lines: {x.get("topic") for x in lines} >= {"mode", "state"}, 10.0)
            late.wait(lambda lines: False, 0.5)  # anything more would come now
            got = ([x["data"] for x in late.since(0, "mode")], [x["data"] for x in late.since(0, "state")])
        finally:
            late.close()
    assert got == ([now[0]], [now[1]]) and now[0] == "wrist"


def test_diagnostics_report_link_battery_calibration_and_the_gate(stand_in, blanket_run):
    sess = blanket_run["sess"]
    diags = of(blanket_run, "diagnostics")
    duration = sess.time_s
    assert int(duration) - 1 <= len(diags) <= int(duration) + 3  # once a second of session time, and a last one
    names = ["hatlink: link", "hatlink: battery", "hatlink: calibration", "hatlink: safety gate"]
    for d in diags:
        assert [s["name"] for s in d["status"]] == names
    mid = diags[len(diags) // 2]["status"]
    link, battery, calib, gate = mid
    assert link["values"]["state"] == "connected" and link["level"] == 0
    assert float(link["values"]["frame_age_s"]) < 0.2
    assert calib["values"] and set(calib["values"]) == {"system", "gyro", "accel", "mag"}
    assert gate["level"] == 0 and gate["values"]["interventions"] == "0"
    last = diags[-1]["status"]
    f = sess.last_frame
    assert {k: int(v) for k, v in last[2]["values"].items()} == {
        "system": f.calib_sys, "gyro": f.calib_gyro, "accel": f.calib_accel, "mag": f.calib_mag}
    assert last[3]["values"]["interventions"] == str(sess.gate.interventions) == "0"
    zeroed = {k[len("zeroed_"):]: int(v) for k, v in last[3]["values"].items() if k.startswith("zeroed_")}
    assert zeroed == dict(sess.gate.by_reason) == {}  # interventions per reason: none
    held = [d["status"][3]["values"]["blocked"] for d in diags]
    assert "not_started" in held and "" in held  # held before the start, passing while driving
    # the battery: the hat's newest status frame
    assert sess.hat.status is not None
    assert last[1]["values"]["battery_mv"] == str(sess.hat.status.battery_mv)
    assert diags[0]["status"][1]["level"] == 3  # no status frame yet at the first tick: STALE


def test_the_gates_intervention_is_an_error_in_diagnostics():
    # pure: a session with an intervention must show ERROR (level 2) with what to do
    from hatlink.ros2.messages import diagnostics_msg

    msg = diagnostics_msg(1.0, link_state="lost", battery_mv=3500, low_battery=True, calib=(1, 3, 3, 0),
                          interventions=2, by_reason={"stale": 2}, blocked="stale")
    link, battery, calib, gate = msg.status
    assert link.level == b"\x02" and battery.level == b"\x01" and calib.level == b"\x01"
    assert gate.level == b"\x02" and "report a bug" in gate.message
    assert {kv.key: kv.value for kv in gate.values}["zeroed_stale"] == "2"


def test_a_gate_intervention_publishes_diagnostics_with_its_reason_at_once(stand_in):
    """Session._command emits "gate" before it keeps the command (session.py), so the
    diagnostics sent at the intervention must take ``blocked`` from the event, not from the
    session's previous command (here none: a fresh session)."""
    from hatlink.ros2.hat_topics import HatTopics
    from hatlink.switching import ScriptedOperator

    sess = Session(operator=ScriptedOperator(0.5, []))
    with HatTopics(ros_node()).attach(sess) as topics:
        assert poll(lambda: topics._pubs["/diagnostics"].get_subscription_count() >= 1, 10.0)
        mark = stand_in.mark()
        topics.on_event(2.5, "gate", {"reason": "stale", "teleop_state": "active"})
        assert stand_in.wait(lambda lines: any(x.get("topic") == "diagnostics" for x in lines[mark:]), 10.0)
    gate = {st["name"]: st for st in stand_in.since(mark, "diagnostics")[0]["status"]}["hatlink: safety gate"]
    assert gate["values"]["blocked"] == "stale"
    assert gate["values"]["interventions"] == "0" and gate["level"] == 0  # the session's own counter: untouched


# --- network safety ------------------------------------------------------------------------------

def test_the_discovery_range_reaches_rcl(stand_in):
    # range "off": this node discovers nothing of the stand-in; "localhost" (the default): it does
    before = dict(os.environ)
    with ros_node(discovery_range="off") as off:
        assert not poll(lambda: "/hatlink/imu" in dict(off.topics()), 1.5)
    with ros_node() as local:
        assert local.options.discovery_range == "localhost" and local.domain_id == DOMAIN_ID
        assert poll(lambda: "/hatlink/imu" in dict(local.topics()), 10.0)
    assert dict(os.environ) == before  # the variables were set only while rcl started


def test_bad_network_options_are_clear_errors(monkeypatch):
    from hatlink.errors import ConfigError
    from hatlink.ros2.node import RosOptions, RosNode

    with pytest.raises(ConfigError, match="give one of localhost, subnet"):
        RosNode(RosOptions(discovery_range="everywhere"))
    with pytest.raises(ConfigError, match="0..232"):
        RosNode(RosOptions(domain_id=300))
    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    with pytest.raises(ConfigError, match="ROS_DOMAIN_ID='seven'"):
        RosNode(RosOptions())
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert RosNode(RosOptions()).domain_id == 42
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert RosNode(RosOptions()).domain_id == 0


# --- the command line ------------------------------------------------------------------------------

def hatlink(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "hatlink", *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})


def test_teleop_publishes_the_hat_topics_with_the_sim_robot(stand_in):
    mark = stand_in.mark()
    # in real time for 4 s, so that discovery (up to a few seconds here) is over before the end
    r = hatlink("teleop", "sim:still?speed=1", "--duration", "4", "--robot", "sim", "--ros-topics",
                "--ros-domain-id", str(DOMAIN_ID), "--quiet")
    assert r.returncode == 0, r.stderr
    assert stand_in.wait(lambda lines: {"imu", "mode", "state", "diagnostics"} <= {x.get("topic") for x in lines[mark:]}, 10.0)
    assert [x["data"] for x in stand_in.since(mark, "mode")] == ["drive"]
    assert "active" in [x["data"] for x in stand_in.since(mark, "state")]  # the script's start at 2.5 s
    assert len(stand_in.since(mark, "imu")) > 20


def test_teleop_ros2_without_stretch_driver_says_what_to_do():
    r = hatlink("teleop", "sim:still?speed=max", "--robot", "ros2", "--ros-domain-id", str(DOMAIN_ID),
                "--ros-navigation-service", "/nobody/switch_to_navigation_mode", "--ros-service-timeout", "0.5", "--quiet")
    assert r.returncode == 1
    assert "did not appear within 0.5 s" in r.stderr and "start stretch_driver" in r.stderr


def test_ros_options_without_a_ros_robot_or_topics_are_refused():
    r = hatlink("teleop", "sim:still?speed=max", "--ros-domain-id", "3", "--quiet")
    assert r.returncode == 1 and "--ros-domain-id need --robot ros2 or --ros-topics" in r.stderr


def test_without_rclpy_hatlink_runs_and_ros2_says_what_to_install(tmp_path):
    # a sitecustomize that hides rclpy, as on a machine without the ros2 extra
    (tmp_path / "sitecustomize.py").write_text(
        "import sys\nsys.modules['rclpy'] = None\n")
    env = {"PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    r = hatlink("teleop", "sim:still?speed=max", "--robot", "print", "--quiet", env=env)
    assert r.returncode == 0, r.stderr
    r = hatlink("teleop", "sim:still?speed=max", "--robot", "ros2", "--quiet", env=env)
    assert r.returncode == 1 and "pip install -e '.[ros2]'" in r.stderr
    code = ("import hatlink, hatlink.ros2\n"
            "from hatlink.robots import open_robot\n"
            "from hatlink.ros2 import Ros2Unavailable\n"
            "try:\n    open_robot('ros2')\nexcept Ros2Unavailable as e:\n    print('refused', e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, **env}, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("refused ROS 2 is not installed"), r.stderr


def test_a_busy_web_port_with_the_hat_topics_is_a_clean_error():
    # the hat topics' node is open when --web fails to bind: it must be closed, else the
    # process aborted at exit (SIGABRT, "terminate called without an active exception")
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        r = hatlink("teleop", "sim:still?speed=max", "--ros-topics", "--ros-domain-id", str(DOMAIN_ID),
                    "--web", str(s.getsockname()[1]), "--quiet")
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "give another port" in r.stderr and "terminate called" not in r.stderr
