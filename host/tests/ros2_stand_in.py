"""A stand-in for stretch_driver in its own process, for the ROS 2 tests.

It has stretch_driver's names and types (stretch_core/stretch_driver.py and
its launch file in hello-robot/stretch_ros2): it subscribes to
``/stretch/cmd_vel`` (geometry_msgs/Twist) and serves the std_srvs/Trigger
services ``/switch_to_navigation_mode`` and ``/stop_the_robot``.  Unlike the
driver it answers navigation mode with success only if ``--refuse`` is not
given (and serves a refusing one, ``/refusing/switch_to_navigation_mode``), and it also listens to hatlink's own topics (``/hatlink/...``,
``/diagnostics``).  Everything it gets goes to stdout as one JSON object a
line; ``{"ready": true}`` first, once every subscription and service exists.

Run: ``python ros2_stand_in.py --domain-id N [--depth D] [--refuse]
[--no-services] [--range R]``.  The discovery range is LOCALHOST unless ``--range`` says
otherwise (set before rclpy starts).
It ends on EOF on stdin (the test closing the pipe) or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--domain-id", type=int, required=True)
    ap.add_argument("--depth", type=int, default=1, help="keep-last depth of the subscriptions (stretch_driver: 1)")
    ap.add_argument("--refuse", action="store_true", help="answer navigation mode with success=False")
    ap.add_argument("--no-services", action="store_true", help="serve no services (stretch_driver absent)")
    ap.add_argument("--service-delay", type=float, default=0.0, help="seconds before each service answers")
    ap.add_argument("--range", default="LOCALHOST", help="ROS_AUTOMATIC_DISCOVERY_RANGE (default: LOCALHOST)")
    a = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = a.range
    os.environ.pop("ROS_LOCALHOST_ONLY", None)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    out_lock = threading.Lock()

    def emit(obj: dict) -> None:
        with out_lock:
            sys.stdout.write(json.dumps(obj) + "\n")
            sys.stdout.flush()

    ctx = rclpy.context.Context()
    ctx.init([], domain_id=a.domain_id)
    node = rclpy.create_node("stretch_driver_stand_in", context=ctx)
    reliable = QoSProfile(depth=a.depth, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=a.depth, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    # stretch_driver's own subscription: create_subscription(Twist, "cmd_vel", cb, 1), i.e. reliable depth 1
    node.create_subscription(
        Twist, "/stretch/cmd_vel",
        lambda m: emit({"topic": "cmd_vel", "linear": [m.linear.x, m.linear.y, m.linear.z],
                        "angular": [m.angular.x, m.angular.y, m.angular.z]}),
        reliable)
    node.create_subscription(
        JointState, "/hatlink/joint_velocities",
        lambda m: emit({"topic": "joints", "name": list(m.name), "velocity": list(m.velocity),
                        "position": list(m.position), "stamp": m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                        "got": time.time()}),
        reliable)
    node.create_subscription(
        Imu, "/hatlink/imu",
        lambda m: emit({"topic": "imu", "q": [m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z],
                        "frame_id": m.header.frame_id,
                        "stamp": m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, "got": time.time(),
                        "cov": [m.orientation_covariance[0], m.angular_velocity_covariance[0],
                                m.linear_acceleration_covariance[0]]}),
        reliable)
    for name in ("mode", "state"):
        node.create_subscription(String, f"/hatlink/{name}", lambda m, name=name: emit({"topic": name, "data": m.data}), latched)
    node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: emit({"topic": "diagnostics", "status": [
            {"name": s.name, "level": s.level[0] if isinstance(s.level, bytes) else int(s.level), "message": s.message,
             "values": {kv.key: kv.value for kv in s.values}} for s in m.status]}),
        reliable)

    def service(name: str, success: bool, message: str):
        def cb(request, response):
            if a.service_delay:
                time.sleep(a.service_delay)
            emit({"service": name})
            response.success = success
            response.message = message
            return response
        return cb

    if not a.no_services:
        node.create_service(Trigger, "/switch_to_navigation_mode",
                            service("/switch_to_navigation_mode", not a.refuse,
                                    "cannot switch: robot not homed" if a.refuse else "Now in navigation mode."))
        node.create_service(Trigger, "/stop_the_robot", service("/stop_the_robot", True, "Stopped the robot."))
        # a navigation-mode service that refuses, as stretch_driver does when it cannot switch
        node.create_service(Trigger, "/refusing/switch_to_navigation_mode",
                            service("/refusing/switch_to_navigation_mode", False, "cannot switch: robot not homed"))

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=lambda: (sys.stdin.read(), ctx.try_shutdown()), daemon=True).start()
    emit({"ready": True, "pid": os.getpid()})
    try:
        while ctx.ok():
            ex.spin_once(timeout_sec=0.05)
    except Exception:  # noqa: BLE001 - shutting down
        pass
    finally:
        ctx.try_shutdown()


if __name__ == "__main__":
    main()


# --- for the tests: the stand-in as a child process -------------------------------------------

#: a random domain id per test run (valid: 0..232 on Linux; away from the default 0), so
#: that the tests neither see nor disturb other ROS traffic; each module adds its own offset
DOMAIN_BASE = __import__("random").SystemRandom().randint(120, 220)


def domain_id(offset: int) -> int:
    """This test run's domain id for one test module (``offset`` 0..9)."""
    return DOMAIN_BASE + offset


def poll(cond, timeout_s: float) -> bool:
    """Wait until ``cond()`` is true (True) or ``timeout_s`` (s, monotonic) passes (False), checking every 20 ms."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


class StandIn:
    """Runs this file in another process and collects what it reports (a list of dicts)."""

    def __init__(self, domain_id: int, *args: str) -> None:
        import subprocess

        self.domain_id = domain_id
        self.lines: list[dict] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--domain-id", str(domain_id), *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if not self.wait(lambda got: any(x.get("ready") for x in got), 30.0):
            self.close()
            raise RuntimeError("the ROS 2 stand-in did not start within 30 s")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(json.loads(line))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait(self, done, timeout_s: float) -> bool:
        """Wait until ``done(lines)`` is true (True) or ``timeout_s`` passes (False)."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while not done(self.lines):
                left = end - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    return bool(done(self.lines))
                self._cond.wait(left)
            return True

    def mark(self) -> int:
        """The number of lines so far (to take only what comes after)."""
        with self._cond:
            return len(self.lines)

    def since(self, mark: int, topic: str | None = None, service: str | None = None) -> list[dict]:
        with self._cond:
            got = self.lines[mark:]
        if topic is not None:
            got = [x for x in got if x.get("topic") == topic]
        if service is not None:
            got = [x for x in got if x.get("service") == service]
        return got

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(10)
            except Exception:  # noqa: BLE001
                self.proc.kill()
                self.proc.wait(5)
        self._reader.join(5)
