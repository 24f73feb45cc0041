"""The rig's nameplate defaults, each defined once: what the host and the simulated rig both
assume where a configuration says nothing else.

Where the simulated rig's *truth* and the host's *calibration* take the same number (the crank
radius, the drive's volts per count), they are deliberately two instances of it — a host may
be miscalibrated against a rig — and both start from the value here.
"""

from __future__ import annotations

__all__ = ["CONTROL_PORT", "DEFAULT_CAN_URL", "DEFAULT_MAVLINK_URL", "DRIVE_V_PER_COUNT",
           "FS_HZ", "LOOPBACK", "MAVLINK_PORT", "R_CRANK_M", "SOCKETCAND_PORT", "THETA0_DEG"]

#: The rig's sample clock, Hz (ICD §2): every node samples on it, ``k`` counts it.
FS_HZ = 512
#: The lever's reference angle above horizontal, degrees (the angle the encoder is zeroed to).
THETA0_DEG = 22.0
#: The shaker crank's radius, m: stinger force × radius is the torque on the lever.
R_CRANK_M = 0.100
#: The shaker drive's scale, V per count of the SHK_DRIVE frame.
DRIVE_V_PER_COUNT = 0.001

#: The address the standalone simulated rig serves on, and the only one tests use.
LOOPBACK = "127.0.0.1"
#: socketcand's TCP port (CAN), the platform's MAVLink UDP port, the rig's control endpoint.
SOCKETCAND_PORT = 29536
MAVLINK_PORT = 14560
CONTROL_PORT = 29537
#: How a host reaches a standalone rig on this machine with every default.
DEFAULT_CAN_URL = f"socketcand://{LOOPBACK}:{SOCKETCAND_PORT}/can0"
DEFAULT_MAVLINK_URL = f"udpout:{LOOPBACK}:{MAVLINK_PORT}"
