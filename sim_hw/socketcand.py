"""A socketcand server (linux-can ASCII protocol over TCP) in front of the simulated rig.

Enough of the protocol for python-can's ``socketcand`` interface to connect unchanged: the
server greets ``< hi >``, answers ``< open CHANNEL >`` and ``< rawmode >`` with ``< ok >`` (one
reply per read), then sends every rig frame to every client in raw mode as
``< frame ID SECS.USECS HEXDATA >`` and accepts ``< send ID LEN B0 B1 … >``. A frame a client
sends reaches the rig and every other client. Binds to loopback unless told otherwise.
"""

from __future__ import annotations

import logging
import queue
import re
import socket
import threading

import can
from numpy.typing import NDArray

from icd.frame_ring import frames_waiting
from icd.defaults import LOOPBACK, SOCKETCAND_PORT

__all__ = ["SocketcandServer", "format_frame", "parse_send"]

log = logging.getLogger(__name__)

_SEND = re.compile(r"^< send ([0-9A-Fa-f]{1,8}) ([0-9A-Fa-f]) ?((?:[0-9A-Fa-f]{1,2} ?)*)>$")
#: delay between the rawmode ``< ok >`` and the first frame, so the reply arrives alone
_RAWMODE_GRACE_S = 0.05


def format_frame(msg: can.Message) -> str:
    """``< frame ID SECS.USECS HEXDATA >`` with a 3-digit ID for standard frames."""
    ts = max(msg.timestamp, 0.0)
    secs = int(ts)
    usecs = int(round((ts - secs) * 1e6)) % 1_000_000
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"< frame {ident} {secs}.{usecs:06d} {bytes(msg.data).hex().upper()} >"


def parse_send(command: str) -> can.Message:
    """A ``< send ID LEN B0 … >`` command as a message; ``ValueError`` says what is wrong."""
    m = _SEND.match(command.strip())
    if not m:
        raise ValueError(f"not a socketcand send command: {command!r}")
    ident, length = m.group(1), int(m.group(2), 16)
    data = bytes(int(b, 16) for b in m.group(3).split())
    if length != len(data) or length > 8:
        raise ValueError(f"send command declares {length} bytes but carries {len(data)}")
    return can.Message(arbitration_id=int(ident, 16), data=data, is_extended_id=len(ident) > 3)


class _Client:
    def __init__(self, sock: socket.socket, address) -> None:
        self.sock = sock
        self.address = address
        self.raw = threading.Event()
        self.lock = threading.Lock()

    def send_text(self, text: str) -> bool:
        try:
            with self.lock:
                self.sock.sendall(text.encode("ascii"))
            return True
        except OSError:
            return False


class SocketcandServer:
    """Accepts socketcand clients; ``recv``/``send`` give the rig a bus-like interface."""

    def __init__(self, host: str = LOOPBACK, port: int = SOCKETCAND_PORT, channel: str = "can0"):
        self.channel = channel
        self._listener = socket.create_server((host, port), reuse_port=False)
        self._listener.settimeout(0.2)
        self.address = self._listener.getsockname()
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._rx: queue.Queue[can.Message] = queue.Queue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.malformed = 0
        t = threading.Thread(target=self._accept_loop, name="socketcand-accept", daemon=True)
        t.start()
        self._threads.append(t)

    @property
    def port(self) -> int:
        return int(self.address[1])

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, addr = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock, addr)
            with self._lock:
                self._clients.append(client)
            t = threading.Thread(target=self._serve, args=(client,), daemon=True,
                                 name=f"socketcand-{addr[1]}")
            t.start()
            self._threads.append(t)

    def _serve(self, client: _Client) -> None:
        sock = client.sock
        sock.settimeout(0.2)
        client.send_text("< hi >")
        buffer = ""
        try:
            while not self._stop.is_set():
                try:
                    chunk = sock.recv(4096)
                except TimeoutError:
                    continue
                if not chunk:
                    break
                buffer += chunk.decode("ascii", errors="replace")
                while True:
                    start = buffer.find("<")
                    end = buffer.find(">", start + 1)
                    if start < 0 or end < 0:
                        buffer = buffer[start:] if start >= 0 else ""
                        break
                    self._command(client, buffer[start : end + 1])
                    buffer = buffer[end + 1 :]
        except OSError:
            pass
        finally:
            with self._lock:
                if client in self._clients:
                    self._clients.remove(client)
            sock.close()

    def _command(self, client: _Client, command: str) -> None:
        body = command[1:-1].split()
        if not body:
            return
        verb = body[0]
        if verb == "open":
            if len(body) == 2 and body[1] == self.channel:
                client.send_text("< ok >")
            else:
                client.send_text(f"< error could not open bus '{' '.join(body[1:])}' >")
        elif verb == "rawmode":
            client.send_text("< ok >")
            threading.Timer(_RAWMODE_GRACE_S, client.raw.set).start()
        elif verb == "send":
            try:
                msg = parse_send(command)
            except ValueError as exc:
                self.malformed += 1
                log.warning("socketcand client %s: %s", client.address, exc)
                return
            self._rx.put(msg)
            text = format_frame(msg)
            for other in self._snapshot():
                if other is not client and other.raw.is_set():
                    other.send_text(text)
        else:
            client.send_text(f"< error unknown command '{verb}' >")

    def _snapshot(self) -> list[_Client]:
        with self._lock:
            return list(self._clients)

    # -- bus-like interface for the rig runner -------------------------------------------------

    def recv(self, timeout: float | None = None) -> can.Message | None:
        try:
            return self._rx.get(timeout=timeout) if timeout else self._rx.get_nowait()
        except queue.Empty:
            return None

    def recv_frames(self, timeout: float) -> NDArray:
        return frames_waiting(self.recv, timeout)

    def send_many(self, msgs: list[can.Message]) -> None:
        if not msgs:
            return
        text = "".join(format_frame(m) for m in msgs)
        for client in self._snapshot():
            if client.raw.is_set():
                client.send_text(text)

    def send(self, msg: can.Message) -> None:
        self.send_many([msg])

    def shutdown(self) -> None:
        self._stop.set()
        self._listener.close()
        for client in self._snapshot():
            try:
                client.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for t in self._threads:
            t.join(timeout=1.0)
