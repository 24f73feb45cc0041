"""Starting the simulated rig's process before its configuration is known.

A fresh interpreter takes about as long to import the rig (≈ 0.6 s) as the host takes to
import the service. A command that will run the embedded rig in a process of its own calls
:func:`prestart` first, before its own heavy imports, so that both import at once on two
cores; :class:`~sim_hw.process.RigProcess` then :func:`take` s that child and hands it its
configuration. Without a prestart, :func:`take` starts one there and then.

Standard library only: importing this module must cost nothing. A child never configured
(the command failed first, or the host died) reads end of file on its standard input and
exits; the host's interpreter ends its spare at exit.
"""

from __future__ import annotations

import atexit
import socket
import subprocess
import sys
import threading

__all__ = ["RigChild", "prestart", "take"]

_END_TIMEOUT_S = 5.0


class RigChild:
    """A started ``python -m sim_hw.process`` waiting for its configuration on standard input,
    with both ends of its ring socket and of its command pipe (the child's are inherited at
    the same descriptor numbers, :attr:`child_fds`)."""

    def __init__(self) -> None:
        self.host_sock, self.rig_sock = socket.socketpair()
        self.cmd_sock, self.child_cmd_sock = socket.socketpair()
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "sim_hw.process"], stdin=subprocess.PIPE,
                pass_fds=(self.rig_sock.fileno(), self.child_cmd_sock.fileno()))
        except BaseException:
            self._close_sockets()
            raise

    @property
    def child_fds(self) -> dict[str, int]:
        """The child's descriptors of its ring socket and command pipe."""
        return {"ring_fd": self.rig_sock.fileno(), "cmd_fd": self.child_cmd_sock.fileno()}

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def configure(self, payload: bytes) -> None:
        """Write the child's pickled configuration and let go of the child's ends."""
        assert self.process.stdin is not None
        self.process.stdin.write(payload)
        self.process.stdin.close()
        self.rig_sock.close()
        self.child_cmd_sock.close()

    def kill(self) -> None:
        """End the child now, and close every socket."""
        self.process.kill()
        self.process.wait()
        self._close_sockets()

    def discard(self) -> None:
        """End a child that was never configured: end of file on its input, then by force."""
        try:
            assert self.process.stdin is not None
            self.process.stdin.close()
            self.process.wait(timeout=_END_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired):
            self.process.kill()
            self.process.wait()
        self._close_sockets()

    def _close_sockets(self) -> None:
        for s in (self.host_sock, self.rig_sock, self.cmd_sock, self.child_cmd_sock):
            s.close()


_lock = threading.Lock()
_spare: RigChild | None = None


def prestart() -> RigChild:
    """Start a child for the next :func:`take`, unless one is waiting already; that child."""
    global _spare
    with _lock:
        if _spare is None:
            _spare = RigChild()
            atexit.register(_discard_spare)
        return _spare


def take() -> RigChild:
    """The prestarted child if there is one still alive, else a child started now."""
    global _spare
    with _lock:
        child, _spare = _spare, None
    if child is not None and child.alive:
        return child
    if child is not None:
        child.discard()
    return RigChild()


def _discard_spare() -> None:
    global _spare
    with _lock:
        child, _spare = _spare, None
    if child is not None:
        child.discard()
