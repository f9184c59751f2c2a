"""`hatlink export CAPTURE -o session.mcap`: a round trip through the mcap reader and rclpy's
deserializer gives back the capture's frames, orientations, events and the commands an
independent re-run of the session gives; the schemas are rosbag2's complete definitions;
the command shows progress, keeps existing files and says what is wrong with bad input."""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import ROOT
from hatlink import capture
from hatlink.cli import main
from hatlink.demo import run_demo
from hatlink.errors import CaptureError
from hatlink.protocol import HEADER_ORIENTATION, TIME_MOD, Frame, Status, encode
from hatlink.rerun import session_from_capture

# No skip: without the ros2 extra these imports fail the module, with the reason.
try:
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from hatlink.ros2 import messages as m
    from hatlink.ros2.mcap_export import CMD_VEL, DECISIONS, EVENTS, FRAMES, GATE, JOINT_VELOCITIES, TOPICS, export_capture
    from hatlink.ros2.schemas import DELIMITER, msg_file
except ImportError as e:  # pragma: no cover - the ros2 extra is part of the test command
    raise ImportError(f"the MCAP export tests need the ros2 extra: pip install -e '.[ros2]' ({e})") from e


def msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def read_mcap(path):
    """{topic: [(log_time_ns, publish_time_ns, message)]} in log-time order, the header,
    the schemas by topic and the channels by topic."""
    out: dict[str, list] = {}
    schemas, channels = {}, {}
    with open(path, "rb") as f:
        r = make_reader(f)
        header = r.get_header()
        summary = r.get_summary()
        for ch in summary.channels.values():
            channels[ch.topic] = ch
            schemas[ch.topic] = summary.schemas[ch.schema_id]
            out.setdefault(ch.topic, [])
        for schema, ch, msg in r.iter_messages(log_time_order=True):
            out[ch.topic].append((msg.log_time, msg.publish_time, deserialize_message(msg.data, msg_class(schema.name))))
    return out, header, schemas, channels


def ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """A scripted sim: session recorded by `hatlink demo` (decisions in the capture), and its export."""
    d = tmp_path_factory.mktemp("export")
    res = run_demo("sim:blanket", capture=d / "s.hcap", figure=None)
    out = export_capture(d / "s.hcap", d / "s.mcap")
    return res, d / "s.hcap", out, read_mcap(d / "s.mcap")


def test_frames_and_imu_equal_the_capture(demo):
    _, cap, res, (topics, header, _, _) = demo
    dec = capture.decode(cap)
    assert header.profile == "ros2"
    assert len(dec.frames) > 900 and res.counts[FRAMES] == len(dec.frames)
    # the frames' bytes are the data records' bytes (the virtual hat sends one frame per notification)
    sent = [r.data for r in capture.read(cap) if r.kind == "data" and r.data[0] == HEADER_ORIENTATION]
    got = [bytes(msg.data) for _, _, msg in topics[FRAMES]]
    assert got == sent
    assert [int.from_bytes(b[4:6], "little") for b in got] == [tf.frame.seq for tf in dec.frames]
    # log times are the host receive times
    want_ns = [ns(tf.host_time_s) for tf in dec.frames]
    assert [t for t, _, _ in topics[FRAMES]] == want_ns
    assert [p for _, p, _ in topics[FRAMES]] == want_ns
    # the Imu quaternion is the decoded frame's, stamped with its receive time
    imus = topics[m.IMU]
    assert len(imus) == len(dec.frames)
    for (t, _, imu), tf in zip(imus, dec.frames):
        w, x, y, z = tf.frame.quat
        o = imu.orientation
        assert (o.w, o.x, o.y, o.z) == (w, x, y, z)
        assert t == ns(tf.host_time_s)
        assert imu.header.stamp.sec * 10**9 + imu.header.stamp.nanosec == t
        assert imu.header.frame_id == m.HAT_FRAME_ID
        assert imu.angular_velocity_covariance[0] == -1.0
    # the head moved: not all orientations are alike
    qs = np.array([[i.orientation.x, i.orientation.y] for _, _, i in imus])
    assert np.ptp(qs, axis=0).min() > 0.2


def test_commands_equal_an_independent_replay_and_the_live_session(demo):
    live, cap, res, (topics, _, _, _) = demo
    session, rec = session_from_capture(cap, warn=False)
    twists, joints = topics[CMD_VEL], topics[JOINT_VELOCITIES]
    n = len(rec.tick_t)
    assert n > 400 and len(twists) == n and len(joints) == n
    origin = capture.read(cap)
    dec_origin = next(r.host_time_s for r in origin if r.kind == "event" and r.event.get("event") == "session")
    assert [t for t, _, _ in twists] == [ns(dec_origin + t) for t in rec.tick_t]
    lin = np.array([tw.linear.x for _, _, tw in twists])
    ang = np.array([tw.angular.z for _, _, tw in twists])
    np.testing.assert_array_equal(lin, rec.velocities["base_translate"])
    np.testing.assert_array_equal(ang, rec.velocities["base_rotate"])
    # the live session gave the robot the same commands
    np.testing.assert_array_equal(lin, live.record.velocities["base_translate"])
    np.testing.assert_array_equal(ang, live.record.velocities["base_rotate"])
    # the blanket task (sim/motion.py): turn left, later back up at full speed (head up)
    vmax = rec.limits["base_translate"]
    assert lin.min() == pytest.approx(-vmax) and ang.max() > 0
    names = list(m.JOINT_NAMES.values())
    for (t, _, js), k in zip(joints, range(n)):
        assert list(js.name) == names
        assert list(js.velocity) == [rec.velocities[a][k] for a in m.JOINT_NAMES]
        assert js.header.stamp.sec * 10**9 + js.header.stamp.nanosec == t
    lift = np.array([js.velocity[0] for _, _, js in joints])
    arm = np.array([js.velocity[1] for _, _, js in joints])
    grip = np.array([js.velocity[4] for _, _, js in joints])
    # ... extend the arm (tilt right), open and close the gripper, raise the lift
    assert arm.max() > 0 and lift.max() > 0 and grip.max() > 0 and grip.min() < 0
    np.testing.assert_array_equal(lift, live.record.velocities["lift"])
    # nothing moves outside 'active'
    active = np.array([s == "active" for s in rec.tick_state])
    assert not np.any(lin[~active]) and not np.any(lift[~active])


def test_mode_state_decisions_and_events(demo):
    _, cap, res, (topics, _, _, _) = demo
    session, rec = session_from_capture(cap, warn=False)
    modes = [msg.data for _, _, msg in topics[m.MODE]]
    assert modes == ["drive"] + [b for _, _, b in session.mode_switches]
    assert modes == ["drive", "arm", "gripper", "arm", "drive"]
    changes = [s for i, s in enumerate(rec.tick_state) if i == 0 or s != rec.tick_state[i - 1]]
    assert [msg.data for _, _, msg in topics[m.STATE]] == changes
    assert "switching" in changes and "active" in changes
    # every event record of the capture, verbatim, at its host time
    events = [(ns(r.host_time_s), r.event) for r in capture.read(cap) if r.kind == "event"]
    got = [(t, json.loads(msg.data)) for t, _, msg in topics[EVENTS]]
    assert sorted(got, key=lambda e: (e[0], json.dumps(e[1], sort_keys=True))) == sorted(
        events, key=lambda e: (e[0], json.dumps(e[1], sort_keys=True))
    )
    assert {e["event"] for _, e in got} >= {"connected", "session", "teleop", "end"}
    # the decisions the re-run applied are the capture's teleop events
    recorded = [(e["action"], e["mode"], e["t_s"]) for _, e in events if e["event"] == "teleop"]
    applied = [json.loads(msg.data) for _, _, msg in topics[DECISIONS]]
    assert [(d["action"], d["mode"], d["t_s"]) for d in applied] == recorded
    assert res.operator == "recorded" and res.profile == "paper"


def test_gate_and_diagnostics_follow_the_replay(demo):
    _, cap, res, (topics, _, _, _) = demo
    session, _ = session_from_capture(cap, warn=False)
    gate = [json.loads(msg.data) for _, _, msg in topics[GATE]]
    assert [(g["t_s"], g["reason"]) for g in gate] == session.interventions
    diags = topics[m.DIAGNOSTICS]
    span_s = (res.last_ns - res.first_ns) / 1e9
    assert abs(len(diags) - span_s) <= 3  # one a second of session time
    last = {s.name: s for s in diags[-1][2].status}
    vals = {kv.key: kv.value for kv in last["hatlink: safety gate"].values}
    assert vals["interventions"] == str(session.gate.interventions)
    # the gate held the stale end of the session: its reasons are counted
    assert int(vals.get("zeroed_stale", "0")) == session.gate.by_reason.get("stale", 0)
    calib = {kv.key: kv.value for kv in last["hatlink: calibration"].values}
    f = session.last_frame
    assert calib == {"system": str(f.calib_sys), "gyro": str(f.calib_gyro), "accel": str(f.calib_accel), "mag": str(f.calib_mag)}


def _all_types(cls, seen):
    """Every message type a message class uses, from rosidl's own field table (pkg/Type)."""
    for t in cls.get_fields_and_field_types().values():
        for name in re.findall(r"([a-z_]+)/([A-Za-z0-9_]+)", t):
            key = "/".join(name)
            if key not in seen:
                seen.add(key)
                _all_types(getattr(importlib.import_module(f"{name[0]}.msg"), name[1]), seen)
    return seen


def test_schemas_are_complete_ros2msg_definitions(demo):
    _, _, _, (_, _, schemas, channels) = demo
    assert set(channels) == set(TOPICS)
    # playing the file must drive no robot: no topic a robot listens on
    assert m.CMD_VEL not in channels and m.JOINT_VELOCITIES not in channels
    for topic, type_name in TOPICS.items():
        ch, sc = channels[topic], schemas[topic]
        assert ch.message_encoding == "cdr" and sc.encoding == "ros2msg" and sc.name == type_name
        blocks = sc.data.decode().split(f"\n{DELIMITER}\nMSG: ")
        assert blocks[0] == msg_file(type_name).read_text()  # the type's own .msg first
        deps = {}
        for b in blocks[1:]:
            name, _, body = b.partition("\n")
            assert re.fullmatch(r"[a-z_]+/[A-Za-z0-9_]+", name), name
            pkg, typ = name.split("/")
            assert body == msg_file(f"{pkg}/msg/{typ}").read_text()
            deps[name] = body
        assert len(deps) == len(blocks) - 1  # each once
        assert set(deps) == _all_types(msg_class(type_name), set()), topic
    # the nested ones really are there
    imu = schemas[m.IMU].data.decode()
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion", "geometry_msgs/Vector3"):
        assert f"{DELIMITER}\nMSG: {dep}\n" in imu
    assert "MSG: std_msgs/MultiArrayDimension" in schemas[FRAMES].data.decode()


def test_foxglove_s_own_parser_reads_every_message(demo):
    """mcap_ros2 (Foxglove's Python ROS 2 support) parses each schema's ros2msg text itself
    and decodes the CDR without rclpy: every message decodes, to the same values."""
    from mcap_ros2.decoder import DecoderFactory

    _, _, res, (topics, _, _, _) = demo
    got: dict[str, list] = {t: [] for t in TOPICS}
    with open(res.path, "rb") as f:
        for _, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got[ch.topic].append((msg.log_time, dec))
    assert {t: len(v) for t, v in got.items()} == {t: len(v) for t, v in topics.items()}
    assert sum(len(v) for v in got.values()) == res.messages
    for (t, fox), (t2, _, ros) in zip(got[m.IMU], topics[m.IMU]):
        assert t == t2
        assert (fox.orientation.w, fox.orientation.x, fox.orientation.y, fox.orientation.z) == (
            ros.orientation.w, ros.orientation.x, ros.orientation.y, ros.orientation.z)
        assert fox.header.stamp.nanosec == ros.header.stamp.nanosec and fox.header.frame_id == ros.header.frame_id
    assert [d.linear.x for _, d in got[CMD_VEL]] == [r.linear.x for _, _, r in topics[CMD_VEL]]
    assert [list(d.velocity) for _, d in got[JOINT_VELOCITIES]] == [list(r.velocity) for _, _, r in topics[JOINT_VELOCITIES]]
    assert [bytes(d.data) for _, d in got[FRAMES]] == [bytes(r.data) for _, _, r in topics[FRAMES]]
    assert [d.data for _, d in got[EVENTS]] == [r.data for _, _, r in topics[EVENTS]]
    fox_diag = got[m.DIAGNOSTICS][-1][1]
    ros_diag = topics[m.DIAGNOSTICS][-1][2]
    assert [(s.name, s.level, [(kv.key, kv.value) for kv in s.values]) for s in fox_diag.status] == [
        (s.name, ord(s.level), [(kv.key, kv.value) for kv in s.values]) for s in ros_diag.status]


def test_profile_option_changes_the_commands(demo, tmp_path):
    _, cap, _, _ = demo
    res = export_capture(cap, tmp_path / "study.mcap", profile="study")
    assert res.profile == "study"
    topics, *_ = read_mcap(tmp_path / "study.mcap")
    _, rec = session_from_capture(cap, profile="study", warn=False)
    lin = np.array([tw.linear.x for _, _, tw in topics[CMD_VEL]])
    np.testing.assert_array_equal(lin, rec.velocities["base_translate"])
    _, paper = session_from_capture(cap, warn=False)
    assert not np.array_equal(lin, paper.velocities["base_translate"])


T0 = 1_765_750_000.0


def serial_capture(path, seconds=12.0, lost_at=6.0):
    """A serial link's capture: frames cut across chunks, a status frame each second
    (3900 mV), and the link lost and reconnected at ``lost_at`` s (cutting a frame)."""
    stream = []
    seq, ms = 0, 1000
    for i in range(int(seconds * 20)):
        stream.append(encode(Frame(seq, ms % TIME_MOD, 16384, 0, 0, 0, 0xFF, 0)))
        seq += 1
        if i % 20 == 19:
            stream.append(encode(Status(seq, ms % TIME_MOD, 3900, 5, 0, 0x10, 20, 0, 0, 0)))
            seq += 1
        ms += 50
    raw = b"".join(stream)
    with capture.CaptureWriter(path, capture.CaptureHeader(url="serial:/dev/ttyUSB0", transport="serial", device={})) as w:
        w.write_event(T0, "connected", device={"port": "/dev/ttyUSB0"})
        size = 47
        lost = False
        for k, i in enumerate(range(0, len(raw), size)):
            t = T0 + 0.1 + i / 420.0
            if not lost and t > T0 + lost_at:
                w.write_event(t, "lost")
                w.write_event(t + 0.5, "connected", device={"port": "/dev/ttyUSB0"})
                lost = True
            w.write(t + (0.5 if lost else 0.0), raw[i : i + size])
        w.write_event(t + 1.0, "gate", reason="stale", teleop_state="active", t_s=7.0)
    return path


def test_a_serial_capture_with_a_reconnect(tmp_path):
    cap = serial_capture(tmp_path / "ser.hcap")
    res = export_capture(cap, tmp_path / "ser.mcap")
    dec = capture.decode(cap)
    topics, *_ = read_mcap(tmp_path / "ser.mcap")
    assert res.counts[FRAMES] == len(dec.frames) and 200 < len(dec.frames) < 240
    assert [bytes(x.data) for _, _, x in topics[FRAMES]] == [encode(tf.frame) for tf in dec.frames]
    assert [t for t, _, _ in topics[m.IMU]] == [ns(tf.host_time_s) for tf in dec.frames]
    assert res.frames_lost == dec.stats.lost >= 1
    names = [json.loads(x.data)["event"] for _, _, x in topics[EVENTS]]
    assert names == ["connected", "lost", "connected", "gate"]
    assert res.operator == "assumed"
    # battery from the status frames, link state from the events
    first, last = topics[m.DIAGNOSTICS][0][2], topics[m.DIAGNOSTICS][-1][2]
    st = {s.name: s for s in last.status}
    assert {kv.key: kv.value for kv in st["hatlink: battery"].values} == {"battery_mv": "3900"}
    assert st["hatlink: link"].message == "connected"
    assert {kv.key: kv.value for kv in st["hatlink: link"].values}["frames_lost"] == str(dec.stats.lost)
    assert any(s.message == "lost" for _, _, d in topics[m.DIAGNOSTICS] for s in d.status if s.name == "hatlink: link")
    assert {s.name: s for s in first.status}["hatlink: link"].message == "connected"


# -- the command ----------------------------------------------------------------


def test_cli_shows_progress_and_writes_the_file(demo, tmp_path, capsys):
    _, cap, res, _ = demo
    out = tmp_path / "cli.mcap"
    assert main(["export", str(cap), "-o", str(out)]) == 0
    io = capsys.readouterr()
    lines = [ln for ln in io.err.splitlines() if ln.startswith("hatlink export:")]
    pcts = [int(re.search(r"(\d+) %", ln).group(1)) for ln in lines]
    assert pcts == list(range(10, 101, 10))
    assert f"{res.counts[FRAMES]} frames" in io.out and "decisions recorded" in io.out
    topics, *_ = read_mcap(out)
    assert len(topics[FRAMES]) == res.counts[FRAMES]
    assert [p.name for p in tmp_path.iterdir()] == ["cli.mcap"]  # no partial file left
    assert oct(out.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    u = os.umask(0)
    os.umask(u)
    return u


def test_cli_quiet_and_default_name(demo, tmp_path, capsys):
    _, cap, _, _ = demo
    src = tmp_path / "copy.hcap"
    src.write_bytes(cap.read_bytes())
    assert main(["export", str(src), "--quiet"]) == 0
    assert "hatlink export:" not in capsys.readouterr().err
    assert (tmp_path / "copy.mcap").stat().st_size > 10000


def test_cli_keeps_an_existing_file_unless_overwrite(demo, tmp_path, capsys):
    _, cap, res, _ = demo
    out = tmp_path / "old.mcap"
    out.write_bytes(b"keep me")
    assert main(["export", str(cap), "-o", str(out), "-q"]) == 1
    assert "exists" in capsys.readouterr().err and out.read_bytes() == b"keep me"
    assert main(["export", str(cap), "-o", str(out), "-q", "--overwrite"]) == 0
    topics, *_ = read_mcap(out)
    assert len(topics[FRAMES]) == res.counts[FRAMES]
    # never over the capture itself, even with --overwrite, under any name
    link = tmp_path / "alias.mcap"
    os.link(cap, link)
    before = cap.read_bytes()
    assert main(["export", str(cap), "-o", str(link), "-q", "--overwrite"]) == 1
    assert "capture being exported" in capsys.readouterr().err and cap.read_bytes() == before


def test_cli_bad_input_is_a_clear_error(demo, tmp_path, capsys):
    _, cap, res, _ = demo
    assert main(["export", str(tmp_path / "nope.hcap"), "-o", str(tmp_path / "x.mcap")]) == 1
    assert "no capture file" in capsys.readouterr().err
    junk = tmp_path / "junk.hcap"
    junk.write_bytes(b"this is not a capture at all" * 10)
    assert main(["export", str(junk), "-o", str(tmp_path / "x.mcap")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("hatlink export: error:") and "Traceback" not in err
    assert main(["export", str(cap), "-o", str(tmp_path / "no" / "dir" / "x.mcap")]) == 1
    assert "create it first" in capsys.readouterr().err
    assert main(["export", str(cap), "-o", str(tmp_path / "x.mcap"), "--profile", "no-such-profile"]) == 1
    assert "error:" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists() and not list(tmp_path.glob("*.partial"))
    # a capture with frames in no record: nothing to export, nothing written
    empty = tmp_path / "empty.hcap"
    with capture.CaptureWriter(empty, capture.CaptureHeader(url="ble:HAT-1", transport="ble", device={})) as w:
        w.write_event(T0, "connected", device={})
    with pytest.raises(CaptureError, match="no orientation frames"):
        export_capture(empty, tmp_path / "e.mcap")
    assert list(tmp_path.glob("e.mcap*")) == [] and not list(tmp_path.glob(".e.mcap*"))
    # times before 1970 cannot be MCAP log times: an error, not a traceback from the writer
    early = tmp_path / "early.hcap"
    with capture.CaptureWriter(early, capture.CaptureHeader(url="ble:HAT-1", transport="ble", device={})) as w:
        w.write_event(-5.0, "connected", device={})
        w.write(-4.9, encode(Frame(0, 1000, 16384, 0, 0, 0, 0xFF, 0)))
    with pytest.raises(CaptureError, match="before 1970"):
        export_capture(early, tmp_path / "early.mcap")
    assert not list(tmp_path.glob("*early.mcap*"))


def test_a_truncated_capture_exports_what_came_before(demo, tmp_path, capsys):
    _, cap, res, _ = demo
    cut = tmp_path / "cut.hcap"
    data = cap.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert main(["export", str(cut), "-o", str(tmp_path / "cut.mcap"), "-q"]) == 0
    assert "damaged" in capsys.readouterr().err
    topics, *_ = read_mcap(tmp_path / "cut.mcap")
    n = len(capture.decode(cut, warn=False).frames)
    assert 0 < n < res.counts[FRAMES] and len(topics[FRAMES]) == n


def test_cli_help():
    proc = subprocess.run([sys.executable, "-m", "hatlink", "export", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0
    for word in ("--overwrite", "--profile", "--quiet", "MCAP", "ros2"):
        assert word in proc.stdout


def test_without_the_ros2_extra_hatlink_imports_and_export_says_what_to_install(demo, tmp_path):
    _, cap, _, _ = demo
    script = textwrap.dedent(
        f"""
        import sys
        BLOCK = ("rclpy", "mcap", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs", "builtin_interfaces")

        class Blocker:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCK:
                    raise ImportError(f"No module named {{name!r}} (blocked by the test)")
                return None

        sys.meta_path.insert(0, Blocker())
        import hatlink, hatlink.cli
        rc = hatlink.cli.main(["export", {str(cap)!r}, "-o", {str(tmp_path / "x.mcap")!r}])
        sys.exit(rc)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 1, proc.stderr
    assert "pip install -e '.[ros2]'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_a_gate_intervention_reaches_the_gate_topic_and_diagnostics(tmp_path):
    """The recorded sessions above have no intervention (there should be none), so their
    /hatlink/gate comparison is between two empty lists: here the exporter's observer gets the
    "gate" event exactly as Session._command emits it, and must write it at its host time."""
    from mcap.writer import Writer

    from hatlink.ros2.mcap_export import McapObserver
    from hatlink.session import Session
    from hatlink.switching import ScriptedOperator

    path = tmp_path / "gate.mcap"
    origin = 1_700_000_000.0
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        obs = McapObserver(w, Session(operator=ScriptedOperator(0.5, [])), origin)
        obs.on_event(2.5, "gate", {"reason": "stale", "teleop_state": "active"})
        w.finish()
    topics, _, _, _ = read_mcap(path)
    assert len(topics[GATE]) == 1
    t, _, msg = topics[GATE][0]
    assert t == ns(origin + 2.5)
    assert json.loads(msg.data) == {"t_s": 2.5, "reason": "stale", "teleop_state": "active"}
    (dt, _, diag), = topics[m.DIAGNOSTICS]  # one at once, at the intervention's time
    assert dt == t
    gate = {s.name: s for s in diag.status}["hatlink: safety gate"]
    assert {kv.key: kv.value for kv in gate.values}["blocked"] == "stale"
