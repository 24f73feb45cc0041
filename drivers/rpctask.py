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
from the display's host surfaces as an error on a later send, which it reports.
"""

from __future__ import annotations

import errno
import socket
import struct
from urllib.parse import urlsplit

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["RPCTASK", "RPCTASK_FIELDS", "RPCTASK_PORT", "UdpDisplay", "collective_rows",
           "pack_rows", "parse_udp_url"]

RPCTASK_FIELDS: tuple[str, ...] = (
    "pitch_ctrl", "roll_ctrl", "pwr_ctrl", "pitch_target", "roll_target", "pwr_target",
    "cyc_ftr", "coll_ftr", "up_bdr_cyc", "low_bdr_cyc", "right_bdr_cyc", "left_bdr_cyc",
    "up_bdr_coll", "low_bdr_coll")
#: One datagram: 14 big-endian float64.
RPCTASK = struct.Struct(">14d")
#: The port ``lidia rpctask`` listens on unless told otherwise.
RPCTASK_PORT = 5004

_COL = {name: i for i, name in enumerate(RPCTASK_FIELDS)}
#: a datagram with the cyclic centred inside its full borders and no trim pressed
_IDLE_ROW = np.zeros(len(RPCTASK_FIELDS))
for _name, _value in (("pitch_ctrl", 0.5), ("roll_ctrl", 0.5), ("pitch_target", 0.5),
                      ("roll_target", 0.5), ("up_bdr_cyc", 1.0), ("right_bdr_cyc", 1.0)):
    _IDLE_ROW[_COL[_name]] = _value


def collective_rows(collective: ArrayLike, target: ArrayLike, low: ArrayLike,
                    up: ArrayLike) -> NDArray[np.float64]:
    """Datagram rows, (n, 14): the collective's position, target and low/up borders (each on
    0…1 of its travel, broadcast to n), the cyclic centred, no trim."""
    coll = np.atleast_1d(np.asarray(collective, dtype=float))
    rows = np.repeat(_IDLE_ROW[None, :], coll.size, axis=0)
    rows[:, _COL["pwr_ctrl"]] = coll
    rows[:, _COL["pwr_target"]] = target
    rows[:, _COL["low_bdr_coll"]] = low
    rows[:, _COL["up_bdr_coll"]] = up
    return rows


def pack_rows(rows: NDArray[np.float64]) -> list[bytes]:
    """Each row of ``rows`` (n, 14) as one datagram (:data:`RPCTASK`), in one conversion."""
    if rows.ndim != 2 or rows.shape[1] != len(RPCTASK_FIELDS):
        raise ValueError(f"rpctask rows are (n, {len(RPCTASK_FIELDS)}), got {rows.shape}")
    raw = np.ascontiguousarray(rows, dtype=">f8").tobytes()
    size = RPCTASK.size
    return [raw[i:i + size] for i in range(0, len(raw), size)]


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

    def send(self, datagrams: list[bytes]) -> bool:
        """Send every datagram; False if the display's host refused one (ICMP port or host
        unreachable, reported by the kernel on a send after it arrived)."""
        ok = True
        for data in datagrams:
            try:
                self._sock.send(data)
                self.sent += 1
            except (ConnectionRefusedError, ConnectionResetError):
                ok = False
                self.refused += 1
            except BlockingIOError:
                pass
            except OSError as exc:
                if exc.errno not in (errno.EHOSTUNREACH, errno.ENETUNREACH):
                    raise
                ok = False
                self.refused += 1
        return ok

    def close(self) -> None:
        self._sock.close()
