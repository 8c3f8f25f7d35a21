"""Input devices for a vfi-teleop server: a client of a master's device stream and a simulated device.

``DeviceClient`` connects to ``/api/sessions/{id}/masters/{name}/device`` (the session's
operator token), sends samples (pose, jaw, clutch) and reads each control period's reply: the
force of eq. (7), the follow state, the tool tip, the active constraints. ``SimulatedHand`` and
``stream`` drive a master from a simulated haptic device (``python -m app.device.example``).
This package talks to the server over the socket only: it imports nothing of the server, so it
can be copied next to a device's driver.

Wiring a haptic device (untested here: no device on this machine). A Geomagic Touch through its
Python bindings (e.g. pyOpenHaptics over OpenHaptics' HD API) runs a servo callback at 1 kHz;
in it read the stylus position (mm: divide by 1000), its orientation and the buttons, send
them, and output the latest force::

    dev = DeviceClient(server, session, "left", token)
    def servo(state):                       # the SDK's 1 kHz callback
        p = [x / 1000.0 for x in state.position]          # mm -> m, the device's frame
        dev.send(p, state.wxyz, clutch=state.buttons[1], jaw=gripper_angle(state))
        f = dev.force                                       # N, master (= device) coordinates
        state.force = clamp(f, MAX_CONTINUOUS_N)            # the Touch: about 0.9 N continuous

Give the master ``registration_wxyz`` in the scene so the device's axes map to the world's or
the camera's (the Touch: x right, y up, z toward the user; the camera: x right, y down, z
forward: a half turn about x), and a ``motion_scale`` for its workspace. The force is in the
master's own coordinates, so it goes to the device as it is; scale or clamp it to what the
device can render.
"""

from .client import DeviceClient, DeviceError, Period, device_url
from .simulated import SimulatedHand, stream

__all__ = ["DeviceClient", "DeviceError", "Period", "SimulatedHand", "device_url", "stream"]
