"""The ROS 2 node hatlink uses: its own context, an explicit domain id, a narrow discovery range.

:class:`RosNode` owns one rclpy ``Context`` (not rclpy's default one, so no
ROS signal handlers are installed and hatlink's Ctrl-C stays its own), one
node, and an executor spinning on a background thread (for service replies).
The robot and the hat topics share one :class:`RosNode`; it is opened and
closed by reference count.

Network safety (docs/ros2.md, "Network safety"): the discovery range is
``localhost`` unless asked otherwise, so by default nothing off this computer
can see or command through hatlink's node; the domain id is always given
explicitly to rcl.  rclpy 9 has no Python option for the range: rcl reads
``ROS_AUTOMATIC_DISCOVERY_RANGE`` (and ``ROS_STATIC_PEERS``) from the
environment when a context is initialised (rcl's ``rcl_init`` →
``rcl_get_automatic_discovery_range``), so :meth:`RosNode.open` sets them for
the duration of ``Context.init`` and restores them afterwards.
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterator

from ..errors import ConfigError
from . import require_rclpy

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

log = logging.getLogger(__name__)

__all__ = ["RANGES", "RosNode", "RosOptions", "default_domain_id"]

#: discovery ranges (``--ros-range``) → rcl's ROS_AUTOMATIC_DISCOVERY_RANGE values.
RANGES = {"localhost": "LOCALHOST", "subnet": "SUBNET", "off": "OFF", "system_default": "SYSTEM_DEFAULT"}
#: ROS 2 domain ids that map to valid DDS ports on every platform (ROS 2's "Domain ID" docs: 0..101; up to 232 on Linux).
MAX_DOMAIN_ID = 232


def default_domain_id() -> int:
    """``ROS_DOMAIN_ID`` from the environment, else 0 (ROS 2's own default)."""
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        return check_domain_id(int(raw))
    except ValueError:
        raise ConfigError(f"ROS_DOMAIN_ID={raw!r} is not a number: set it to 0..{MAX_DOMAIN_ID} or unset it") from None


def check_domain_id(domain_id: int) -> int:
    """``domain_id`` if it is a usable ROS 2 domain id, else :class:`~hatlink.ConfigError`."""
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ConfigError(f"ROS domain id {domain_id}: give 0..{MAX_DOMAIN_ID} (the same as the robot's ROS_DOMAIN_ID)")
    return domain_id


@dataclass(frozen=True)
class RosOptions:
    """How hatlink joins a ROS 2 graph.

    ``domain_id``: None means ``ROS_DOMAIN_ID`` or 0; ``discovery_range``: a
    key of :data:`RANGES` (default ``localhost``: only this computer);
    ``static_peers``: host names or addresses to reach beyond the range
    (``ROS_STATIC_PEERS``); ``node_name``/``namespace``: the node's name.
    """

    domain_id: int | None = None
    discovery_range: str = "localhost"
    static_peers: tuple[str, ...] = ()
    node_name: str = "hatlink"
    namespace: str = ""

    def resolved_domain_id(self) -> int:
        """The domain id to use (the explicit one, else :func:`default_domain_id`)."""
        return default_domain_id() if self.domain_id is None else check_domain_id(self.domain_id)

    def check(self) -> None:
        """:class:`~hatlink.ConfigError` for a bad range or domain id."""
        if self.discovery_range not in RANGES:
            raise ConfigError(
                f"ROS discovery range {self.discovery_range!r}: give one of {', '.join(RANGES)} "
                "(localhost keeps hatlink's node on this computer)"
            )
        self.resolved_domain_id()


class _Env:
    """Set environment variables for a block, then put back what was there."""

    def __init__(self, values: dict[str, str | None]) -> None:
        self.values = values
        self.saved: dict[str, str | None] = {}

    def __enter__(self) -> None:
        for k, v in self.values.items():
            self.saved[k] = os.environ.get(k)
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

    def __exit__(self, *exc: object) -> None:
        for k, v in self.saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class RosNode:
    """One rclpy context and node with a spinning executor thread (see the module docstring).

    :meth:`open` / :meth:`close` count references: the first open starts ROS,
    the last close stops it.
    """

    def __init__(self, options: RosOptions | None = None) -> None:
        self.options = options if options is not None else RosOptions()
        self.options.check()
        self.domain_id = self.options.resolved_domain_id()
        self._refs = 0
        self._lock = threading.Lock()
        self._context: "Context | None" = None
        self._node: "Node | None" = None
        self._executor: "SingleThreadedExecutor | None" = None
        self._thread: threading.Thread | None = None

    @property
    def node(self) -> "Node":
        """The rclpy node (only while open)."""
        if self._node is None:
            from ..errors import RobotError

            raise RobotError("the ROS 2 node is not open: call RosNode.open() first")
        return self._node

    @property
    def is_open(self) -> bool:
        """True between the first :meth:`open` and the last :meth:`close`."""
        return self._node is not None

    def env(self) -> dict[str, str | None]:
        """The environment rcl reads at start-up for these options."""
        peers = ";".join(self.options.static_peers)
        return {
            "ROS_AUTOMATIC_DISCOVERY_RANGE": RANGES[self.options.discovery_range],
            "ROS_STATIC_PEERS": peers or None,
            # deprecated since Jazzy, and it would narrow a wider range asked for here
            "ROS_LOCALHOST_ONLY": None,
        }

    def open(self) -> "RosNode":
        """Start ROS 2 (first call) and return self; :class:`~hatlink.ros2.Ros2Unavailable` without rclpy."""
        with self._lock:
            self._refs += 1
            if self._node is not None:
                return self
            try:
                self._start()
            except BaseException:
                self._refs -= 1
                self._stop()
                raise
            return self

    def _start(self) -> None:
        require_rclpy()
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        ctx = Context()
        with _Env(self.env()):
            ctx.init([], domain_id=self.domain_id)
        self._context = ctx
        self._node = Node(self.options.node_name, namespace=self.options.namespace or None, context=ctx)
        self._executor = SingleThreadedExecutor(context=ctx)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="hatlink-ros2", daemon=True)
        self._thread.start()
        log.info(
            "ROS 2 node %s on domain %d, discovery range %s",
            self._node.get_fully_qualified_name(),
            self.domain_id,
            self.options.discovery_range,
        )

    def _spin(self) -> None:
        ex, ctx = self._executor, self._context
        assert ex is not None and ctx is not None
        from rclpy.executors import ExternalShutdownException

        try:
            while ctx.ok():
                ex.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass
        except Exception:  # noqa: BLE001 - the thread must not die silently
            if ctx.ok():
                log.exception("the ROS 2 executor stopped")

    def close(self) -> None:
        """Drop one reference; the last one shuts the node and its context down."""
        with self._lock:
            if self._refs > 0:
                self._refs -= 1
            if self._refs == 0:
                self._stop()

    def _stop(self) -> None:
        ctx, node, ex, th = self._context, self._node, self._executor, self._thread
        self._context = self._node = self._executor = self._thread = None
        if ctx is not None and ctx.ok():
            ctx.try_shutdown()
        if th is not None:
            th.join(timeout=2.0)
        if ex is not None:
            ex.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        if ctx is not None:
            ctx.destroy()

    def __enter__(self) -> "RosNode":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def topics(self) -> Iterator[tuple[str, list[str]]]:
        """The graph's topics and their types, as this node sees them (for checks and tests)."""
        names: Any = self.node.get_topic_names_and_types()
        yield from names
