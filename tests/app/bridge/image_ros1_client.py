"""A ROS 1 subscriber of the bridge's endoscope images, run by Debian's /usr/bin/python3 (rospy): it
takes ``count`` messages of ``/NS/left/image_raw/compressed`` and one ``/NS/left/camera_info``, and
prints one JSON object: the first image's bytes (base64), its format and frame_id, the stamps, and
the CameraInfo's fields.

    /usr/bin/python3 image_ros1_client.py NS '{"count": 3, "timeout": 60}'
"""

import base64
import json
import sys
import threading
import time

import rospy
from sensor_msgs.msg import CameraInfo, CompressedImage


def main():
    ns, args = sys.argv[1], json.loads(sys.argv[2])
    rospy.init_node("vfi_image_test_client", anonymous=True, disable_signals=True)
    images, infos, done = [], [], threading.Event()

    def on_image(msg):
        images.append(msg)
        if len(images) >= args["count"] and infos:
            done.set()

    def on_info(msg):
        infos.append(msg)
        if len(images) >= args["count"]:
            done.set()

    rospy.Subscriber(f"/{ns}/left/image_raw/compressed", CompressedImage, on_image, queue_size=10)
    rospy.Subscriber(f"/{ns}/left/camera_info", CameraInfo, on_info, queue_size=10)
    if not done.wait(args.get("timeout", 60)):
        print(json.dumps({"failed": f"{len(images)} images, {len(infos)} camera_info in time"}), flush=True)
        return
    first, info = images[0], infos[-1]
    print(json.dumps({
        "jpeg": base64.b64encode(bytes(first.data)).decode(), "format": first.format,
        "frame": first.header.frame_id, "stamps": [m.header.stamp.to_sec() for m in images],
        "now": time.time(), "info": {"width": info.width, "height": info.height, "K": list(info.K),
                                     "P": list(info.P), "D": list(info.D), "R": list(info.R),
                                     "distortion_model": info.distortion_model, "frame": info.header.frame_id}}),
          flush=True)


if __name__ == "__main__":
    main()
