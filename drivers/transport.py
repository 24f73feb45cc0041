"""CAN transport URLs to python-can buses.

``socketcan://can0`` (the real rig), ``virtual://NAME`` (python-can's in-process bus),
``inproc://NAME`` (the in-process frame-array bus ``bdft_inproc``), ``ring://NAME`` (a rig in
another process over shared-memory rings, ``bdft_ring``) and
``socketcand://HOST:PORT/CHANNEL`` (a socketcand server, e.g. the standalone simulated rig).
"""

from __future__ import annotations

from urllib.parse import urlparse

import can

__all__ = ["open_can"]


def open_can(url: str) -> can.BusABC:
    """Open the bus a CAN URL names (see the module docstring)."""
    p = urlparse(url)
    channel = p.netloc or p.path.strip("/")
    if p.scheme == "socketcan":
        return can.Bus(interface="socketcan", channel=channel)
    if p.scheme == "virtual":
        return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    if p.scheme == "inproc":
        return can.Bus(interface="bdft_inproc", channel=channel)
    if p.scheme == "ring":
        from drivers.ring_bus import RingBus
        return RingBus(channel=channel)
    if p.scheme == "socketcand":
        if not p.hostname or not p.port:
            raise ValueError(f"CAN URL {url!r}: expected socketcand://HOST:PORT/CHANNEL")
        return can.Bus(interface="socketcand", host=p.hostname, port=p.port,
                       channel=p.path.strip("/") or "can0")
    raise ValueError(f"CAN URL {url!r}: unknown scheme {p.scheme!r}")
