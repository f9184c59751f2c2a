"""A stand-in for a robot's camera: publishes synthetic JPEGs as sensor_msgs/CompressedImage.

Run in its own process by the web view's tests (host/tests/test_web_view.py), on
the domain in ROS_DOMAIN_ID with the discovery range in ROS_AUTOMATIC_DISCOVERY_RANGE
(the test sets LOCALHOST).  Image k is a WIDTH x HEIGHT picture whose left half is
grey level COLOURS[k % len(COLOURS)] and whose right half is white, so a page that
shows the newest image shows a left half that changes from image to image.
It prints "ready" once its publisher exists, then publishes at --rate Hz until
it is killed or --count images are out.

    python host/tests/ros2_jpeg_publisher.py /topic --rate 10
"""

from __future__ import annotations

import argparse
import io
import sys
import time

import rclpy
from PIL import Image
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage

WIDTH, HEIGHT = 160, 120
COLOURS = (0, 255)  # black and white alternate: far apart after JPEG's rounding


def jpeg(k: int) -> bytes:
    img = Image.new("RGB", (WIDTH, HEIGHT), (255, 255, 255))
    g = COLOURS[k % len(COLOURS)]
    img.paste((g, g, g), (0, 0, WIDTH // 2, HEIGHT))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("topic")
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--count", type=int, default=0, help="stop after this many images (0: never)")
    args = ap.parse_args()
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("fake_head_camera", context=ctx)
    pub = node.create_publisher(CompressedImage, args.topic, 10)
    frames = [jpeg(0), jpeg(1)]
    print("ready", flush=True)
    k = 0
    try:
        while args.count == 0 or k < args.count:
            msg = CompressedImage()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = "camera_color_optical_frame"
            msg.format = "jpeg"
            msg.data = frames[k % 2]
            pub.publish(msg)
            k += 1
            time.sleep(1.0 / args.rate)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
