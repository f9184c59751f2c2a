"""Camera sources for the web view's camera pane (``--camera SOURCE``).

A camera hands each new compressed image to a callback, on its own thread,
with its receive time on the host's monotonic clock; the web view keeps only
the newest one and marks the pane stale when none came for a while.

Sources (:func:`open_camera`):

* ``ros2:<topic>[?domain_id=N&range=localhost|subnet|system_default&rotate=90]``:
  a ``sensor_msgs/CompressedImage`` topic.  Stretch's head camera (a RealSense
  D435i started by ``stretch_core/launch/stretch_realsense.launch.py``, camera
  name ``camera``) publishes ``/camera/color/image_raw``, and image_transport's
  compressed plugin republishes it as :data:`STRETCH_HEAD_CAMERA`.  The D435i
  is mounted on its side, so its image arrives rotated: ``rotate=90`` turns it
  upright on the page.  The node's domain id and discovery range work as for
  ``--robot ros2`` (docs/ros2.md): unless the text gives them, they are the
  command's ``--ros-domain-id``, ``--ros-range`` and ``--ros-peer`` (the
  robot's graph), and the range is ``localhost`` unless asked.
* ``opencv:<index|device path>`` (or a bare ``/dev/video…`` path): a local
  camera through OpenCV, which hatlink does not install:
  ``pip install opencv-python-headless``.

Images are passed on as the bytes they came as (JPEG or PNG: what a browser
shows); anything else is dropped with one warning.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable
from urllib.parse import parse_qsl

from ..errors import ConfigError

log = logging.getLogger(__name__)

__all__ = [
    "STRETCH_HEAD_CAMERA",
    "CameraImage",
    "CameraSource",
    "OpenCvCamera",
    "Ros2Camera",
    "image_type",
    "open_camera",
]

#: The compressed image topic of Stretch's head camera (see the module docstring).
STRETCH_HEAD_CAMERA = "/camera/color/image_raw/compressed"

OPENCV_HINT = "pip install opencv-python-headless (hatlink does not install OpenCV)"


@dataclass(frozen=True)
class CameraImage:
    """One compressed image: ``data`` (its bytes), ``mime`` (``image/jpeg`` or
    ``image/png``), ``t_s`` (host monotonic time it arrived, s) and ``seq``
    (1, 2, … per source)."""

    data: bytes
    mime: str
    t_s: float
    seq: int


ImageHandler = Callable[[CameraImage], None]


def image_type(data: bytes) -> str | None:
    """The MIME type of compressed image bytes a browser can show, by their magic
    number (JPEG ``FF D8 FF``, PNG ``89 'PNG'``), else None."""
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    return None


class CameraSource:
    """A camera that calls ``on_image`` with each new image (on its own thread).

    ``spec``: the ``--camera`` text it was made from; ``rotate_deg``: how far
    the page turns the image clockwise to show it upright (0, 90, 180, 270).
    :attr:`images` counts the images passed on; :attr:`latest` is the newest.
    """

    def __init__(self, spec: str, *, rotate_deg: int = 0) -> None:
        self.spec = spec
        self.rotate_deg = rotate_deg
        self.images = 0
        self.latest: CameraImage | None = None
        self._handlers: list[ImageHandler] = []
        self._warned_format = False

    def subscribe(self, on_image: ImageHandler) -> None:
        """Call ``on_image(image)`` for every image from now on (on the camera's thread)."""
        self._handlers.append(on_image)

    def start(self) -> None:
        """Start receiving; errors that the user must fix raise :class:`~hatlink.ConfigError`."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop receiving (idempotent)."""
        raise NotImplementedError

    def deliver(self, data: bytes) -> None:
        """Pass on one received image (JPEG or PNG bytes; anything else is dropped with a warning):
        what a source calls for each image, on its own thread."""
        mime = image_type(data)
        if mime is None:
            if not self._warned_format:
                self._warned_format = True
                log.warning("camera %s: an image that is neither JPEG nor PNG (%d bytes); such images are dropped",
                            self.spec, len(data))
            return
        self.images += 1
        img = CameraImage(data, mime, time.monotonic(), self.images)
        self.latest = img
        for h in self._handlers:
            h(img)

    def __enter__(self) -> "CameraSource":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _parse_rotate(text: str) -> int:
    try:
        deg = int(text)
    except ValueError:
        deg = -1
    if deg not in (0, 90, 180, 270):
        raise ConfigError(f"camera rotate={text!r}: give 0, 90, 180 or 270 (degrees clockwise)")
    return deg


class Ros2Camera(CameraSource):
    """A ``sensor_msgs/CompressedImage`` topic (sensor-data QoS: best effort, the newest few).

    ``domain_id``: None for ``ROS_DOMAIN_ID`` (or 0); ``discovery_range``: as
    ``--ros-range`` (default ``localhost``).  Uses hatlink's
    :class:`~hatlink.ros2.node.RosNode` (its own rclpy context, no ROS signal
    handlers), named ``hatlink_camera``.
    """

    def __init__(
        self,
        topic: str = STRETCH_HEAD_CAMERA,
        *,
        domain_id: int | None = None,
        discovery_range: str = "localhost",
        static_peers: tuple[str, ...] = (),
        rotate_deg: int = 0,
        spec: str | None = None,
    ) -> None:
        if not topic.startswith("/") or topic.endswith("/") or " " in topic:
            raise ConfigError(f"camera topic {topic!r}: give an absolute ROS 2 topic name, e.g. ros2:{STRETCH_HEAD_CAMERA}")
        super().__init__(spec or f"ros2:{topic}", rotate_deg=rotate_deg)
        self.topic = topic
        self.domain_id = domain_id
        self.discovery_range = discovery_range
        self.static_peers = tuple(static_peers)
        self._ros: Any = None
        self._sub: Any = None

    def start(self) -> None:
        from ..ros2 import Ros2Unavailable
        from ..ros2.node import RosNode, RosOptions

        try:
            ros = RosNode(RosOptions(domain_id=self.domain_id, discovery_range=self.discovery_range,
                                     static_peers=self.static_peers, node_name="hatlink_camera")).open()
            from rclpy.qos import qos_profile_sensor_data
            from sensor_msgs.msg import CompressedImage
        except (Ros2Unavailable, ConfigError) as e:  # no rclpy; a bad domain id or range
            raise ConfigError(f"--camera {self.spec}: {e}") from e
        except ImportError as e:  # sensor_msgs without the rest
            raise ConfigError(f"--camera {self.spec} needs sensor_msgs ({e}): pip install -e '.[ros2]'") from e
        self._ros = ros
        self._sub = ros.node.create_subscription(CompressedImage, self.topic, self._on_msg, qos_profile_sensor_data)
        log.info("camera: subscribed to %s (sensor_msgs/CompressedImage) on ROS domain %d", self.topic, ros.domain_id)

    def _on_msg(self, msg: Any) -> None:
        # msg.data is an array.array of bytes (rosidl's uint8[]); copy it out once
        data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
        self.deliver(data)

    def close(self) -> None:
        ros, self._ros = self._ros, None
        if ros is not None:
            try:
                if self._sub is not None:
                    ros.node.destroy_subscription(self._sub)
            finally:
                self._sub = None
                ros.close()


class OpenCvCamera(CameraSource):
    """A local camera read with OpenCV on a thread, each image JPEG-encoded
    (``quality`` 0–100) at most ``max_hz`` times a second."""

    def __init__(self, device: "int | str", *, max_hz: float = 15.0, quality: int = 80,
                 rotate_deg: int = 0, spec: str | None = None) -> None:
        super().__init__(spec or f"opencv:{device}", rotate_deg=rotate_deg)
        self.device = device
        self.max_hz = max_hz
        self.quality = quality
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._cap: Any = None

    def start(self) -> None:
        try:
            import cv2  # type: ignore[import-not-found, unused-ignore]
        except ImportError as e:
            raise ConfigError(f"--camera {self.spec} reads a local camera through OpenCV, which is not "
                              f"installed ({e}): {OPENCV_HINT}") from e
        cap = cv2.VideoCapture(self.device)
        if not cap.isOpened():
            cap.release()
            raise ConfigError(f"--camera {self.spec}: OpenCV cannot open camera {self.device!r}; check that it is "
                              "plugged in and not used by another program (ls /dev/video*)")
        self._cap = cap
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(cv2,), name="hatlink-camera", daemon=True)
        self._thread.start()

    def _run(self, cv2: Any) -> None:
        period = 1.0 / self.max_hz
        params = [int(cv2.IMWRITE_JPEG_QUALITY), int(self.quality)]
        warned = False
        while not self._stop.is_set():
            t0 = time.monotonic()
            ok, img = self._cap.read()
            if not ok:
                if not warned:
                    warned = True
                    log.warning("camera %s: no image from the camera (unplugged?); the pane shows stale", self.spec)
                self._stop.wait(0.5)
                continue
            warned = False
            ok, buf = cv2.imencode(".jpg", img, params)
            if ok:
                self.deliver(buf.tobytes())
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def open_camera(
    spec: str,
    *,
    domain_id: int | None = None,
    discovery_range: str = "localhost",
    static_peers: tuple[str, ...] = (),
) -> CameraSource:
    """The camera for a ``--camera`` text (see the module docstring); nothing is opened yet.

    ``domain_id``, ``discovery_range``, ``static_peers``: where a ``ros2:``
    camera joins the ROS 2 graph unless its text says otherwise
    (``?domain_id=``, ``?range=``): the command's ``--ros-domain-id``,
    ``--ros-range`` and ``--ros-peer``, so the camera is on the same graph
    as the robot.  Raises :class:`~hatlink.ConfigError` for a text that
    names no camera.
    """
    text = spec.strip()
    scheme, sep, rest = text.partition(":")
    if not sep and text.startswith("/dev/"):
        scheme, rest = "opencv", text
    target, _, query = rest.partition("?")
    opts = dict(parse_qsl(query, keep_blank_values=True))
    rotate = _parse_rotate(opts.pop("rotate")) if "rotate" in opts else 0
    if scheme == "ros2":
        domain = domain_id
        if "domain_id" in opts:
            raw = opts.pop("domain_id")
            try:
                domain = int(raw)
            except ValueError:
                raise ConfigError(f"--camera {spec}: domain_id={raw!r} is not a number (0..232)") from None
        rng = opts.pop("range", discovery_range)
        if opts:
            raise ConfigError(f"--camera {spec}: unknown option(s) {', '.join(sorted(opts))}; "
                              "ros2: takes domain_id, range and rotate")
        return Ros2Camera(target or STRETCH_HEAD_CAMERA, domain_id=domain, discovery_range=rng,
                          static_peers=tuple(static_peers), rotate_deg=rotate, spec=text)
    if scheme == "opencv":
        if opts:
            raise ConfigError(f"--camera {spec}: unknown option(s) {', '.join(sorted(opts))}; opencv: takes rotate")
        if not target:
            raise ConfigError(f"--camera {spec}: give a camera number or device, e.g. opencv:0 or /dev/video0")
        device: int | str = int(target) if target.isdigit() else target
        return OpenCvCamera(device, rotate_deg=rotate, spec=text)
    raise ConfigError(
        f"--camera {spec!r}: give ros2:TOPIC (a sensor_msgs/CompressedImage topic, e.g. "
        f"ros2:{STRETCH_HEAD_CAMERA}?rotate=90 for Stretch's head camera), opencv:0 or a /dev/video path"
    )
