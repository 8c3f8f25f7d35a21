"""Real arms behind the QP: CRTK arms and masters reached over ROS, and what keeps them safe.

The other direction of the bridge (``app.bridge.core`` makes a session look like a dVRK; this
package makes a dVRK, or any CRTK arm, a session's robot):

``gate``: an arm's handshake (operating state, homed), stale and bad measurements, the latch only
the operator clears; ``command``: the bound on every ``servo_jp``; ``force``: a remote master's
force (saturated, rate-limited, per device class); ``operator``: the operator going away (the
master stops as a clutch does); ``claims``: one owner per arm; ``arm``: a link's part that no
middleware changes (``ArmLink``, ``MasterLink``); ``ros1`` and ``ros2``: the CRTK link on ROS 1 and on
ROS 2 in rmw_zenoh's format (``RemoteArm``, ``RemoteMaster``, one interface); ``faults``: a fault
injector between an arm and the link (``Relay`` on ROS 1, ``Ros2Relay`` on ROS 2); ``link``: a session's
remote arms and masters behind its QP (``RemoteLink``), with ``spec`` (the command line's arguments, the
machine's claims) and ``teleop`` (``vfi-teleop teleop``); ``status``: what the console and the API read.
See README "Real arms behind the QP".
"""
