"""A ROS 2 subscriber of the bridge's endoscope images (zenoh-ros2-sdk, ``app/tools/crtk_ros2_client.py``'s
Client): ``count`` messages of ``/NS/left/image_raw/compressed`` and one ``/NS/left/camera_info``; one
JSON object printed (as ``image_ros1_client.py``'s).

    python image_ros2_client.py images PORT NS '{"count": 3, "timeout": 60}'
"""

import base64
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from app.tools.crtk_ros2_client import Client, main  # noqa: E402


def scenario_images(c: Client, args: dict) -> dict:
    images = []
    c.sub("left/image_raw/compressed", "sensor_msgs/msg/CompressedImage", images.append)
    c.sub("left/camera_info", "sensor_msgs/msg/CameraInfo")
    c.wait(lambda: len(images) >= args["count"] and "left/camera_info" in c.latest, args.get("timeout", 60),
           "no images")
    first, info = images[0], c.latest["left/camera_info"]

    def stamp(m):
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    return {"jpeg": base64.b64encode(bytes(first.data)).decode(), "format": first.format,
            "frame": first.header.frame_id, "stamps": [stamp(m) for m in images], "now": time.time(),
            "info": {"width": info.width, "height": info.height, "K": list(info.k), "P": list(info.p),
                     "D": list(info.d), "R": list(info.r), "distortion_model": info.distortion_model,
                     "frame": info.header.frame_id}}


if __name__ == "__main__":
    main({"images": scenario_images})
