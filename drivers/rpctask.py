"""The pilot's instrument display over UDP: lidia's ``rpctask`` datagram.

Rotorcraft-pilot-coupling labs show the pilot the controls' positions and targets with lidia
(``lidia rpctask`` listens on UDP, port 5004 by default, and draws them on its ``/controls``
page). One datagram is 14 big-endian IEEE-754 doubles, in this order (:data:`RPCTASK_FIELDS`):

====  ===============  =================================================================
 0–2  pitch, roll,     the controls' positions: the cyclic on 0…1 in each axis (0.5 is
      pwr ``_ctrl``    centred), the collective (``pwr``) on 0…1 of its travel
 3–5  ``*_target``     where each should be
 6–7  cyc_ftr,         the trim (force trim release) buttons: 1 pressed, 0 not
      coll_ftr
8–11  cyclic borders   up, low, right, left (0…1)
12–13 collective       up, low (0…1 of the travel)
====  ===============  =================================================================

The bench has a collective only: the cyclic fields hold 0.5 with borders 0 and 1, the trim
buttons 0. :class:`UdpDisplay` sends on a connected socket, so an ICMP "port unreachable"
from the display's host surfaces as an error on a later send, which it reports; a batch of
datagrams goes out in one sendmmsg(2) call where the kernel has it (Linux), the loopback's
per-call cost being most of a datagram's.
"""

from __future__ import annotations

import ctypes
import errno
import os
import socket
import struct
import sys
from typing import Annotated
from urllib.parse import urlsplit

import numpy as np
from numpy.typing import ArrayLike
from pydantic import AfterValidator

__all__ = ["RPCTASK", "RPCTASK_FIELDS", "RPCTASK_PORT", "UdpDisplay", "UdpUrl", "parse_udp_url",
           "rpctask_datagrams"]

RPCTASK_FIELDS: tuple[str, ...] = (
    "pitch_ctrl", "roll_ctrl", "pwr_ctrl", "pitch_target", "roll_target", "pwr_target",
    "cyc_ftr", "coll_ftr", "up_bdr_cyc", "low_bdr_cyc", "right_bdr_cyc", "left_bdr_cyc",
    "up_bdr_coll", "low_bdr_coll")
#: One datagram: 14 big-endian float64.
RPCTASK = struct.Struct(">14d")
#: The port ``lidia rpctask`` listens on unless told otherwise.
RPCTASK_PORT = 5004

#: the fields a collective-only bench sends as constants: the cyclic centred inside its full
#: borders, no trim button pressed
_CONSTANT = {"pitch_ctrl": 0.5, "roll_ctrl": 0.5, "pitch_target": 0.5, "roll_target": 0.5,
             "cyc_ftr": 0.0, "coll_ftr": 0.0, "up_bdr_cyc": 1.0, "low_bdr_cyc": 0.0,
             "right_bdr_cyc": 1.0, "left_bdr_cyc": 0.0}
_COLLECTIVE = ("pwr_ctrl", "pwr_target", "low_bdr_coll", "up_bdr_coll")
_TEMPLATE = np.array([_CONSTANT.get(name, 0.0) for name in RPCTASK_FIELDS])
_SLOTS = [RPCTASK_FIELDS.index(name) for name in _COLLECTIVE]


def rpctask_datagrams(collective: ArrayLike, target: ArrayLike, low: ArrayLike,
                      up: ArrayLike) -> bytes:
    """Datagrams back to back (``RPCTASK.size`` bytes each), one per value of
    ``collective``: the collective's position, its target and its low and up borders (each
    on 0…1 of the lever's travel, broadcast), the cyclic centred, no trim."""
    coll = np.atleast_1d(np.asarray(collective, dtype=float))
    rows = np.empty((coll.size, len(RPCTASK_FIELDS)), dtype=">f8")
    rows[:] = _TEMPLATE
    for slot, values in zip(_SLOTS, (coll, target, low, up)):
        rows[:, slot] = values
    return rows.tobytes()


class _Iovec(ctypes.Structure):
    _fields_ = [("iov_base", ctypes.c_void_p), ("iov_len", ctypes.c_size_t)]


class _Msghdr(ctypes.Structure):
    _fields_ = [("msg_name", ctypes.c_void_p), ("msg_namelen", ctypes.c_uint32),
                ("msg_iov", ctypes.POINTER(_Iovec)), ("msg_iovlen", ctypes.c_size_t),
                ("msg_control", ctypes.c_void_p), ("msg_controllen", ctypes.c_size_t),
                ("msg_flags", ctypes.c_int)]


class _Mmsghdr(ctypes.Structure):
    _fields_ = [("msg_hdr", _Msghdr), ("msg_len", ctypes.c_uint)]


def _libc_sendmmsg():
    """Linux's sendmmsg(2) (many datagrams, one system call), or None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).sendmmsg
    except (OSError, AttributeError):
        return None
    fn.argtypes = (ctypes.c_int, ctypes.POINTER(_Mmsghdr), ctypes.c_uint, ctypes.c_int)
    fn.restype = ctypes.c_int
    return fn


_SENDMMSG = _libc_sendmmsg()
_REFUSED = (errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH, errno.ENETUNREACH)


class _Batch:
    """sendmmsg's vectors for up to ``capacity`` datagrams of ``size`` bytes in one buffer."""

    def __init__(self, capacity: int, size: int) -> None:
        self.capacity, self.size = capacity, size
        self.buffer = ctypes.create_string_buffer(capacity * size)
        self.iov = (_Iovec * capacity)()
        self.msgs = (_Mmsghdr * capacity)()
        base = ctypes.addressof(self.buffer)
        for i in range(capacity):
            self.iov[i].iov_base, self.iov[i].iov_len = base + i * size, size
            self.msgs[i].msg_hdr.msg_iov = ctypes.pointer(self.iov[i])
            self.msgs[i].msg_hdr.msg_iovlen = 1


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` (or ``HOST:PORT``) as (host, port); ``ValueError`` naming the
    address and what is wrong with it."""
    text = url.strip()
    if "://" not in text:
        text = f"udp://{text}"
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError as exc:
        raise ValueError(f"pilot display {url!r}: {exc} (expected udp://HOST:PORT)") from None
    if parts.scheme != "udp":
        raise ValueError(f"pilot display {url!r}: the scheme must be udp (udp://HOST:PORT)")
    if not parts.hostname:
        raise ValueError(f"pilot display {url!r}: the host is missing (udp://HOST:PORT)")
    if port is None or port == 0:
        raise ValueError(f"pilot display {url!r}: the port must be 1–65535 (lidia rpctask "
                         f"listens on {RPCTASK_PORT} by default)")
    if parts.path.strip("/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"pilot display {url!r}: only udp://HOST:PORT, nothing after it")
    return parts.hostname, port


def _checked_udp_url(url: str) -> str:
    parse_udp_url(url)
    return url


#: A configuration field holding a display's address, refused (naming it) unless
#: :func:`parse_udp_url` reads it.
UdpUrl = Annotated[str, AfterValidator(_checked_udp_url)]


class UdpDisplay:
    """A lidia ``rpctask`` display at ``udp://HOST:PORT``: datagrams go out on a connected,
    non-blocking UDP socket (a full send buffer drops the datagram: the display only needs
    the latest); :meth:`send` says whether the display's host refused them (ICMP)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.address = parse_udp_url(url)
        try:
            infos = socket.getaddrinfo(*self.address, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise ValueError(f"pilot display {url!r}: host {self.address[0]!r} cannot be "
                             f"resolved ({exc.strerror})") from None
        family, _, _, _, sockaddr = infos[0]
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._sock.connect(sockaddr)
        self.sent = 0
        self.refused = 0
        self._batch = _Batch(64, RPCTASK.size)

    def send(self, datagrams: bytes) -> bool:
        """Send the datagrams ``datagrams`` holds back to back (:func:`rpctask_datagrams`),
        in one system call where the kernel has sendmmsg(2); False if the display's host
        refused one (ICMP port or host unreachable, reported by the kernel on a send after it
        arrived)."""
        size = RPCTASK.size
        n = len(datagrams) // size
        if _SENDMMSG is None:
            return self._send_each(memoryview(datagrams), n)
        ok, done = True, 0
        fd = self._sock.fileno()
        while done < n:
            count = min(n - done, self._batch.capacity)
            ctypes.memmove(self._batch.buffer, datagrams[done * size:(done + count) * size],
                           count * size)
            sent = _SENDMMSG(fd, self._batch.msgs, count, socket.MSG_DONTWAIT)
            if sent < 0:
                err = ctypes.get_errno()
                if err in _REFUSED:  # that datagram is lost; the rest still go
                    ok = False
                    self.refused += 1
                    done += 1
                    continue
                if err in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS):
                    return ok  # a full buffer: the display only needs the latest
                raise OSError(err, f"pilot display {self.url}: {os.strerror(err)}")
            self.sent += sent
            done += sent
        return ok

    def _send_each(self, datagrams: memoryview, n: int) -> bool:
        ok, size = True, RPCTASK.size
        for i in range(n):
            try:
                self._sock.send(datagrams[i * size:(i + 1) * size])
                self.sent += 1
            except BlockingIOError:
                pass
            except OSError as exc:
                if exc.errno not in _REFUSED:
                    raise
                ok = False
                self.refused += 1
        return ok

    def close(self) -> None:
        self._sock.close()
