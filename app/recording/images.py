"""The endoscope's channels of a recording: JPEG images and their CameraInfo, as the dVRK's video pipeline names them.

    /endoscope/left/image_raw/compressed    sensor_msgs/msg/CompressedImage   JPEG (format "jpeg")
    /endoscope/left/camera_info             sensor_msgs/msg/CameraInfo        K, D, R, P (``app.render.intrinsics``)
    /endoscope/right/...                    the same, for a stereo camera (its P has Tx = -fx b)

The names: the dVRK's ``dvrk_video`` launch files start one camera driver (gscam) per eye in the
namespace ``<rig_name>/left`` and ``<rig_name>/right``, each publishing ``image_raw`` and
``camera_info``, and image_transport's compressed plugin adds ``image_raw/compressed``; the rig
here is the scene's ``[camera]``, named ``endoscope`` (a mono camera is its left eye). An image's
header stamp and log time are its period's time on the control clock (ns), its MCAP sequence the
period's step, as every other message of the period; its frame is ``endoscope_<eye>_optical_frame``
(OpenCV axes, as CameraInfo's K). Foxglove's image panel opens the images (ros2msg schema
``sensor_msgs/msg/CompressedImage``, CDR, format ``jpeg``) and, with the camera_info, their calibration.

The CDR is laid out from the ``.msg`` files (``ros2.CdrTemplate``): a CompressedImage's ``data`` is its
last field, so the template of an empty image ends with the sequence's count, which is replaced by
the JPEG's length and bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from . import ros2
from .channels import Channel

CAMERA_NAME = "endoscope"
EYES = ("left", "right")
IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
FORMAT = "jpeg"
INFO_SLOTS = {"height": "height", "width": "width", "d": "d", "k": "k", "r": "r", "p": "p"}


def image_topic(eye: int) -> str:
    return f"/{CAMERA_NAME}/{EYES[eye]}/image_raw/compressed"


def info_topic(eye: int) -> str:
    return f"/{CAMERA_NAME}/{EYES[eye]}/camera_info"


def frame_id(eye: int) -> str:
    return f"{CAMERA_NAME}_{EYES[eye]}_optical_frame"


@dataclass(frozen=True)
class RecordedImage:
    """A CompressedImage read back: its header stamp (ns), frame, format and bytes."""

    stamp_ns: int
    frame_id: str
    format: str
    data: bytes


class ImageChannels:
    """The image and camera_info channels of a camera whose eyes have ``infos`` (``CameraInfo``, left first)."""

    def __init__(self, infos):
        self.infos = tuple(infos)
        self.channels: list[Channel] = []
        self._images: list[ros2.CdrTemplate] = []
        self._info: list[tuple[ros2.CdrTemplate, dict]] = []
        for eye, info in enumerate(self.infos):
            head = {"header": {"frame_id": frame_id(eye)}}
            image = ros2.CdrTemplate(IMAGE_TYPE, {**head, "format": FORMAT})
            cam = ros2.CdrTemplate(INFO_TYPE, {**head, "distortion_model": info.distortion_model, "d": len(info.D)},
                                   INFO_SLOTS)
            values = {"height": info.height, "width": info.width, "d": info.D, "k": info.K, "r": info.R, "p": info.P}
            self._images.append(image)
            self._info.append((cam, values))
            self.channels += [Channel(image_topic(eye), IMAGE_TYPE, image), Channel(info_topic(eye), INFO_TYPE, cam)]

    @property
    def topics(self) -> list[str]:
        return [c.topic for c in self.channels]

    def encode(self, step: int, ns: int, jpegs) -> list[tuple[int, int, int, bytes]]:
        """(channel index, log time ns, sequence = step, CDR bytes): per eye, its image then its camera_info."""
        stamp = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
        out = []
        for eye, jpeg in enumerate(jpegs):
            empty = self._images[eye].message(stamp)
            out.append((2 * eye, ns, step, empty[:-4] + struct.pack("<I", len(jpeg)) + bytes(jpeg)))
            cam, values = self._info[eye]
            out.append((2 * eye + 1, ns, step, cam.message({**values, **stamp})))
        return out


def read_image(data) -> RecordedImage:
    """A CompressedImage's CDR (``ImageChannels.encode``; any rmw's: plain little-endian CDR)."""
    data = bytes(data)
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    at, frame = _string(data, 12)
    at, fmt = _string(data, at)
    at += -(at - 4) % 4
    n = struct.unpack_from("<I", data, at)[0]
    return RecordedImage(sec * 1_000_000_000 + nanosec, frame, fmt, data[at + 4:at + 4 + n])


def _string(data: bytes, at: int) -> tuple[int, str]:
    """(the offset after it, the text) of the CDR string at ``at`` (aligned to 4 after the encapsulation)."""
    at += -(at - 4) % 4
    n = struct.unpack_from("<I", data, at)[0]
    return at + 4 + n, data[at + 4:at + 4 + n - 1].decode()
