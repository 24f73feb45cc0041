"""The simulated rig: rig side of the interface control document.

Lever, shaker, pilot and motion-platform physics as linear state-space models, the CAN nodes
(hub, sensors, safety node, shaker output module), a socketcand server, the MAVLink motion
platform, and real-time or virtual-time pacing. It replaces the hardware in CI and on laptops
and speaks the same wire protocols as the real rig.
"""
