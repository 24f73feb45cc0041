"""The simulated rig in a process of its own, supervised by the host that started it.

:class:`RigProcess` starts a :class:`~sim_hw.rig.SimRig` with its :class:`~sim_hw.pacing.
SimRigRunner` in a child process (a fresh interpreter, ``python -m sim_hw.process``, given its
configuration on standard input and its two sockets as inherited descriptors; never a fork of
a host with threads; started ahead of its configuration by :mod:`sim_hw.spawn` when a command
asks), so rig and host run on two cores. CAN
frames cross both ways through shared-memory rings (:mod:`icd.frame_ring`), encoded by the rig
and decoded by the host per the ICD; MAVLink stays MAVLink over UDP on 127.0.0.1, encoded and
parsed by pymavlink on both sides. The host opens the bus as ``ring://NAME``.

The operator's and the tests' hands on the rig (set-up, e-stop, faults, a look at its state)
go through :attr:`RigProcess.rig`, a small proxy that calls the child over a pipe and waits
for the answer, so a change lands between the same two grants as in one process.

Supervision: the shared memory is unlinked as soon as the child has mapped it, so nothing is
left in ``/dev/shm`` however either side ends. The child exits when the host's end of the
ring socket or of the command pipe closes (the host exited, cleanly or not), and it ignores
SIGINT (an interrupted host stops it). The host sees the child's death as end of file on the
ring socket: the CAN layer's reader notices within its 50 ms poll, and every clock wait ends.
"""

from __future__ import annotations

import itertools
import logging
import pickle
import signal
import socket
import subprocess
import sys
import threading
from collections import deque
from multiprocessing import resource_tracker, shared_memory
from multiprocessing.connection import Connection
from typing import Any, Literal

from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from icd import frame_ring
from sim_hw import spawn
from sim_hw.model.linear import PhysicalSetup
from sim_hw.rig import FaultRequest, SimRig, SimRigConfig, power_up_setup
from sim_hw.pacing import SimRigRunner, open_platform_link

__all__ = ["RigProcess", "RigProxy", "RingLink"]

log = logging.getLogger(__name__)

_CAPACITY = 1 << 15  # records per ring: ≈ 15 s of rig → host traffic
_START_TIMEOUT_S = 30.0
_CALL_TIMEOUT_S = 10.0
_CALLS = ("set_setup", "set_estop", "inject")
_names = itertools.count()


class RingLink:
    """The rig's CAN link over the ring: frame arrays both ways."""

    def __init__(self, endpoint: frame_ring.RingEndpoint) -> None:
        self.endpoint = endpoint

    def recv_frames(self, timeout: float) -> NDArray:
        return self.endpoint.receive(timeout)

    def send_frames(self, frames: NDArray) -> None:
        self.endpoint.send(frames)

    def send_many(self, msgs: list) -> None:
        self.endpoint.send(frame_ring.frames_from_messages(msgs))

    def shutdown(self) -> None:
        self.endpoint.close()


def _serve(config: SimRigConfig, shm_name: str, capacity: int, sock: socket.socket,
           cmd: Connection, mavlink_port: int, mode: str, setup: PhysicalSetup | None) -> None:
    """The child: run the rig until the host goes away or says stop."""
    shm = shared_memory.SharedMemory(name=shm_name)
    # the host created the block and unlinks it; this process's tracker must not (Python < 3.13)
    resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    endpoint = frame_ring.RingEndpoint(shm, capacity, sock, "rig")
    mav = open_platform_link(mavlink_port)
    rig = SimRig(config, mav.mav, setup)
    runner = SimRigRunner(rig, RingLink(endpoint), mav, mode).start()  # type: ignore[arg-type]
    cmd.send(("ready", None))
    try:
        while runner.alive:
            if not cmd.poll(0.1):
                continue
            try:
                kind, name, args, kwargs = cmd.recv()
            except (EOFError, OSError):
                break
            if kind == "stop":
                break
            try:
                if kind == "call" and name in _CALLS:
                    value = getattr(rig, name)(*args, **kwargs)
                elif kind == "get":
                    with rig.lock:
                        value = rig
                        for part in name.split("."):
                            value = getattr(value, part)
                        value = _plain(value)
                else:
                    raise ValueError(f"unknown rig request {kind} {name!r}")
                cmd.send(("ok", value))
            except Exception as exc:  # noqa: BLE001 - the caller re-raises it
                cmd.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        runner.stop()
        if runner.error is not None and not isinstance(runner.error, frame_ring.PeerGone):
            log.error("simulated rig stopped on an error: %r", runner.error)
        endpoint.close()
        mav.close()


def _plain(value: Any) -> Any:
    """A copy, taken under the rig's lock, of what the host asked to see: the rig keeps
    appending to its lists and deques while the answer is pickled."""
    if isinstance(value, (list, tuple, deque)):
        return list(value)
    if isinstance(value, set):
        return set(value)
    if isinstance(value, dict):
        return dict(value)
    return value


class RigProxy:
    """The host's hands on the rig in the child (the methods of :class:`~sim_hw.rig.SimRig`
    that an operator or a test uses)."""

    def __init__(self, owner: RigProcess) -> None:
        self._owner = owner

    def set_setup(self, **kwargs: bool | str | None) -> None:
        self._owner.request("call", "set_setup", **kwargs)

    def set_estop(self, pressed: bool) -> None:
        self._owner.request("call", "set_estop", pressed)

    def inject(self, fault: FaultRequest) -> None:
        self._owner.request("call", "inject", fault)

    def get(self, path: str) -> Any:
        """An attribute of the rig by dotted path, e.g. ``"platform.arrivals_k"``."""
        return self._owner.request("get", path)

    @property
    def pilot(self):
        """The pilot drawn at the last hand-on (as :attr:`SimRig.pilot`)."""
        return self.get("pilot")


class RigProcess:
    """The simulated rig in a supervised child process (see the module docstring).

    ``with RigProcess(SimRigConfig(), mavlink_port=port) as sim:`` starts it; the host opens
    ``ring://`` + :attr:`channel` and ``udpout:127.0.0.1:PORT``.
    """

    def __init__(self, config: SimRigConfig = SimRigConfig(), *, mavlink_port: int,
                 mode: Literal["virtual", "realtime"] = "virtual",
                 setup: PhysicalSetup | None = None, channel: str | None = None) -> None:
        self.channel = channel or f"rig-process-{next(_names)}"
        self.mavlink_port = mavlink_port
        child = spawn.take()  # started ahead by spawn.prestart(), or now
        self._cmd = Connection(child.cmd_sock.detach())
        self._cmd_lock = threading.Lock()
        self.process: subprocess.Popen = child.process
        try:
            shm = shared_memory.SharedMemory(create=True,
                                             size=frame_ring.ring_block_size(_CAPACITY))
        except BaseException:
            child.kill()
            self._cmd.close()
            raise
        try:
            child.configure(pickle.dumps({
                "config": config, "shm_name": shm.name, "capacity": _CAPACITY,
                **child.child_fds, "mavlink_port": mavlink_port, "mode": mode,
                "setup": setup or power_up_setup()}))  # the child never reads definitions
            if not self._cmd.poll(_START_TIMEOUT_S):
                raise RuntimeError("the simulated rig process did not start within "
                                   f"{_START_TIMEOUT_S:.0f} s")
            self._cmd.recv()
        except BaseException:
            child.kill()
            self._cmd.close()
            shm.close()
            shm.unlink()
            raise
        host_sock = child.host_sock
        shm.unlink()  # both sides have it mapped; the name is no longer needed
        self.endpoint = frame_ring.RingEndpoint(shm, _CAPACITY, host_sock, "host")
        frame_ring.publish(self.channel, self.endpoint)
        self.rig = RigProxy(self)
        self._closed = False

    @property
    def url(self) -> str:
        return f"ring://{self.channel}"

    @property
    def pid(self) -> int:
        return self.process.pid

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def request(self, kind: str, name: str, *args: Any, **kwargs: Any) -> Any:
        with self._cmd_lock:
            if not self.alive:
                raise RuntimeError(f"the simulated rig process has ended "
                                   f"(exit code {self.process.returncode})")
            self._cmd.send((kind, name, args, kwargs))
            if not self._cmd.poll(_CALL_TIMEOUT_S):
                raise TimeoutError(f"the simulated rig process did not answer {name!r}")
            status, value = self._cmd.recv()
        if status != "ok":
            raise RuntimeError(f"simulated rig: {value}")
        return value

    def __enter__(self) -> RigProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the child (politely, then by force) and release everything."""
        if self._closed:
            return
        self._closed = True
        frame_ring.withdraw(self.channel)
        try:
            with self._cmd_lock:
                self._cmd.send(("stop", "", (), {}))
        except (OSError, ValueError):
            pass
        try:
            self.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=5.0)
        self._cmd.close()
        self.endpoint.close()



def _main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an interrupted host stops us itself
    # the rig's products are small (a 64-sample modal chunk at most): a pool of BLAS threads
    # would only spin after each one, on the core the host works on
    threadpool_limits(limits=1, user_api="blas")
    try:
        args = pickle.load(sys.stdin.buffer)
    except EOFError:  # a prestarted child nobody configured (sim_hw.spawn)
        return
    sock = socket.socket(fileno=args["ring_fd"])
    cmd = Connection(args["cmd_fd"])
    _serve(args["config"], args["shm_name"], args["capacity"], sock, cmd,
           args["mavlink_port"], args["mode"], args["setup"])


if __name__ == "__main__":
    _main()
