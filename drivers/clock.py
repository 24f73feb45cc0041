"""The run's one clock: the only code that knows whether rig time is simulated.

Protocol code never sleeps; it asks the clock to :meth:`RigClock.advance` by a number of
samples, or to :meth:`RigClock.wait_until` a condition holds, with a timeout in rig seconds.
Before each grant the clock runs the registered *hooks* ``hook(k_from, k_to)``: the health
source's heartbeats, and whatever the run must send ahead of the play position (shaker drive,
platform setpoints); then the *flushes* (in virtual time, encoding the setpoints the hooks
queued); then it *holds* what they wrote on a link not ordered with the grants, and
*releases* it as the last thing before the grant (in virtual time, the MAVLink written since
the last hold, sent as one datagram). After each step it runs the *after-hooks*, with the same
arguments: in virtual time, taking what the platform sent during the step off its link; then
the *late hooks*, which work on what the after-hooks took (parsing it): inside
:meth:`RigClock.pipelined` they run once the next step is granted, while the rig simulates it.

- :class:`VirtualClock` follows the simulated rig's sample clock through SIM_GRANT: it grants
  the next span, and the span is over when the CLOCK frame ``k_now = k_until`` arrives.
  Inside :meth:`RigClock.pipelined` it grants one step ahead. The next step's hooks and
  flushes run while the rig still simulates the step granted: what they queue on CAN goes out
  behind that step's grant, and the rig reads CAN frames in order, so it acts on them after
  that step as before; MAVLink travels on a link of its own, not ordered with the grants, so
  it is released only once the step's CLOCK is read, right before the next grant. Then the
  step's frames are filed (:meth:`CanLayer.file_read`; no hook reads them), so the rig
  simulates the next step while the host files and works on the one just finished — as on a
  real rig, the host's answer to what it measured up to ``k`` reaches the rig one step later.
  Consumers then read data only up to the CLOCK of the step they are at
  (``SensorStreams.poll(until_clock_k=clock.k)``).
  A step limit (the platform's, while its setpoints stream) shortens the grants, not the
  pipelined step: the step is then granted in parts of at most the limit, each with its own
  hooks, CAN frames and held MAVLink, and each part after the first is granted once the CLOCK
  of the one before is read — the second right after the last step is filed, the others when
  the host waits for the step's end. So the host works once per step, whatever the limit,
  while what reaches the rig in each grant is what a clock stepping by the limit would send.
- :class:`RealClock` follows the wall clock: a span is over when the hub's CLOCK frames say the
  rig has reached it.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from contextlib import contextmanager
from typing import Any, Callable, Iterator, NamedTuple

import icd
from drivers.can_layer import CanLayer, RigLinkLost

__all__ = ["ClockStalled", "HealthSource", "HeartbeatThread", "RealClock", "RigClock",
           "VirtualClock"]

Hook = Callable[[int, int], None]


class ClockStalled(RigLinkLost):
    """The rig's sample clock did not reach the expected index in time (hub or link lost)."""


class HealthSource:
    """One source of liveness for HOST_HB (10 Hz) and the MAVLink HEARTBEAT (1 Hz).

    Heartbeats go out only while the service loop keeps calling :meth:`feed`: when the loop
    stalls for ``stall_s`` of wall time, both stop and the rig's watchdogs take over.
    """

    def __init__(self, layer: CanLayer, send_mavlink_heartbeat: Callable[[], None] | None,
                 fs_hz: float, stall_s: float | None = 0.25) -> None:
        self.layer = layer
        self.send_mavlink_heartbeat = send_mavlink_heartbeat
        self.fs_hz = fs_hz
        self.stall_s = stall_s
        self.host_state = icd.HostState.IDLE
        self.counter = 0
        self._fed = time.monotonic()
        self._next_hb_k: int | None = None
        self._next_mav_k: int | None = None

    def feed(self) -> None:
        self._fed = time.monotonic()

    @property
    def healthy(self) -> bool:
        """Fed recently (always, with ``stall_s=None``: in virtual time a stalled loop grants
        no time, so the rig cannot tell)."""
        return self.stall_s is None or time.monotonic() - self._fed < self.stall_s

    def tick(self, k_from: int, k_to: int) -> None:
        """Send the heartbeats due in rig samples ``[k_from, k_to)`` (a clock hook)."""
        if not self.healthy:
            return
        hb_period = self.fs_hz / 10.0
        if self._next_hb_k is None or self._next_hb_k < k_from:
            self._next_hb_k = k_from
        while self._next_hb_k < k_to:
            self.counter += 1
            self.layer.send(icd.HOST_HB,
                            icd.HostHeartbeat(self.counter, int(self.host_state)).encode())
            self._next_hb_k += int(round(hb_period))
        if self.send_mavlink_heartbeat is not None:
            if self._next_mav_k is None or self._next_mav_k < k_from:
                self._next_mav_k = k_from
            while self._next_mav_k < k_to:
                self.send_mavlink_heartbeat()
                self._next_mav_k += int(self.fs_hz)


class RigClock(ABC):
    """Rig time for protocol code (see the module docstring)."""

    def __init__(self, layer: CanLayer, fs_hz: float, step_s: float = 0.1) -> None:
        self.layer = layer
        self.fs_hz = float(fs_hz)
        self._step_n = max(1, int(round(step_s * fs_hz)))
        self.step_limits: list[Callable[[], float | None]] = []
        self.hooks: list[Hook] = []
        self.after_hooks: list[Hook] = []
        self.late_hooks: list[Hook] = []
        self.flushes: list[Callable[[], None]] = []
        self.releases: list[tuple[Callable[[], Any], Callable[[Any], None]]] = []
        self.k = 0  # the sample index the clock has reached

    @property
    def step_n(self) -> int:
        """Samples per step: the clock's own step, or less while a step limit asks for less."""
        n = self._step_n
        for limit in self.step_limits:
            limit_s = limit()
            if limit_s is not None:
                n = min(n, max(1, int(limit_s * self.fs_hz)))
        return n

    def add_step_limit(self, limit: Callable[[], float | None]) -> None:
        """Keep each step within ``limit()`` rig seconds whenever it returns a number (a link
        that asks for short grants for a while: the platform while its setpoints stream)."""
        self.step_limits.append(limit)

    def add_hook(self, hook: Hook) -> None:
        """Run ``hook`` before each step. A hook sends or queues; it reads nothing the CAN
        layer files and nothing the after-hooks take (a pipelined virtual clock runs the next
        step's hooks before the step granted is over, and files that step's frames later)."""
        self.hooks.append(hook)

    def remove_hook(self, hook: Hook) -> None:
        if hook in self.hooks:
            self.hooks.remove(hook)

    def add_after_hook(self, hook: Hook) -> None:
        self.after_hooks.append(hook)

    def add_late_hook(self, hook: Hook) -> None:
        self.late_hooks.append(hook)

    def add_flush(self, flush: Callable[[], None]) -> None:
        """Run ``flush`` after the hooks, before each step (it works on what they queued)."""
        self.flushes.append(flush)

    def add_release(self, hold: Callable[[], Any], release: Callable[[Any], None]) -> None:
        """After each grant's flushes, ``held = hold()`` takes what was written for it; right
        before that grant, once the grant before is over, ``release(held)`` sends it: for what
        must not reach the rig earlier and travels on a link not ordered with the grants."""
        self.releases.append((hold, release))

    def seconds(self, s: float) -> int:
        return int(round(s * self.fs_hz))

    def _prepare(self, k_from: int, k_to: int) -> None:
        for hook in list(self.hooks):
            hook(k_from, k_to)
        for flush in self.flushes:
            flush()

    def _hold(self) -> list[Any]:
        return [hold() for hold, _ in self.releases]

    def _release(self, held: list[Any]) -> None:
        for (_, release), item in zip(self.releases, held):
            release(item)

    def _run_hooks(self, k_from: int, k_to: int) -> None:
        self._prepare(k_from, k_to)
        self._release(self._hold())

    def advance(self, n_samples: int) -> int:
        """Let ``n_samples`` of rig time pass; return the sample index reached."""
        end = self.k + n_samples
        while self.k < end:
            nxt = min(end, self.k + self.step_n)
            k_from = self.k
            self._run_hooks(k_from, nxt)
            self._step_to(nxt)
            self.k = nxt
            for hook in self.after_hooks + self.late_hooks:
                hook(k_from, nxt)
        return self.k

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Advance step by step until ``predicate()`` holds or ``timeout_s`` of rig time pass."""
        end = self.k + self.seconds(timeout_s)
        while not predicate():
            if self.k >= end:
                return predicate()
            self.advance(min(self.step_n, end - self.k))
        return True

    @contextmanager
    def pipelined(self) -> Iterator[None]:
        """Steps granted one ahead while inside (virtual time; nothing changes in real time);
        the step still granted is waited for on the way out."""
        yield

    @abstractmethod
    def _step_to(self, k: int) -> None: ...

    @abstractmethod
    def start(self) -> None:
        """Synchronise with the rig's clock."""


class _Grant(NamedTuple):
    """A grant prepared and not yet sent: its end, its CAN frames, what its releases hold."""

    k_until: int
    frames: list  # CAN frame arrays, from CanLayer.hold_outbox
    held: list[Any]  # one item per release


class VirtualClock(RigClock):
    """Rig time granted with SIM_GRANT: nothing moves until the host grants it."""

    simulated = True

    def __init__(self, layer: CanLayer, fs_hz: float, step_s: float = 0.1,
                 wall_timeout_s: float = 10.0) -> None:
        super().__init__(layer, fs_hz, step_s)
        self.wall_timeout_s = wall_timeout_s
        self._pipelined_n: int | None = None  # the step, fixed while granting ahead
        self._grant_n: int | None = None  # and its grants' longest span
        self._ahead: int | None = None  # the end of the step granted and not yet waited for
        self._queued: deque[_Grant] = deque()  # the rest of that step's grants, not yet sent
        self._granted: int | None = None  # the end of the last grant sent
        self._late: tuple[int, int] | None = None  # the step whose late hooks are due

    @property
    def step_n(self) -> int:
        """As for any clock; inside :meth:`pipelined`, the step fixed on entry, whose grants
        may be shorter."""
        return super().step_n if self._pipelined_n is None else self._pipelined_n

    @contextmanager
    def pipelined(self) -> Iterator[None]:
        """Inside, every step and grant has the length it had on entry: the clock's own step
        (in whole grants), granted in parts no longer than a step limit asked for."""
        grant_n = self.step_n
        self._pipelined_n = max(1, self._step_n // grant_n) * grant_n
        self._grant_n = grant_n
        try:
            yield
        finally:
            self._pipelined_n = self._grant_n = None
            self.sync()

    def sync(self) -> None:
        """Wait for the step granted ahead, if any."""
        if self._ahead is not None:
            self._complete()
            self._run_late_hooks()

    def advance(self, n_samples: int) -> int:
        if self._pipelined_n is None:
            self.sync()
            return super().advance(n_samples)
        end = self.k + n_samples
        while self.k < end:
            if self._ahead is None:
                first = self._prepare_step(self.k, self.k + self.step_n)
                self._grant_step(self.k + self.step_n, first)
            k_ahead = self._ahead
            assert k_ahead is not None
            if k_ahead > end:
                raise ValueError("a pipelined clock advances by whole steps "
                                 f"({self.step_n} samples), asked {n_samples}")
            k_next = k_ahead + self.step_n
            following = self._prepare_step(k_ahead, k_next)  # while the rig works on its step
            self._complete(defer=True)
            try:
                self._grant_step(k_next, following)  # the rig works on it while the host works
            finally:
                self.layer.file_read()  # filed even if the grant fails (a lost link)
            self._run_late_hooks()
            if self._queued:  # the step's second grant, as soon as its first is over
                self._grant_queued()
        return self.k

    def _prepare_step(self, k_from: int, k_to: int) -> deque[_Grant]:
        """Each grant of the step ``[k_from, k_to)``: its hooks and flushes run, and what they
        sent (CAN frames, held releases) is kept for it."""
        grants: deque[_Grant] = deque()
        grant_n = self._grant_n or k_to - k_from
        for a in range(k_from, k_to, grant_n):
            b = min(a + grant_n, k_to)
            self._prepare(a, b)
            grants.append(_Grant(b, self.layer.hold_outbox(), self._hold()))
        return grants

    def _run_late_hooks(self) -> None:
        if self._late is not None:
            k_from, k = self._late
            self._late = None
            for hook in self.late_hooks:
                hook(k_from, k)

    def _grant_step(self, k_until: int, grants: deque[_Grant]) -> None:
        """Send the first grant of the step that ends at ``k_until``; keep the others."""
        self._queued = grants
        self._send_grant()
        self._ahead = k_until

    def _send_grant(self) -> None:
        """Send the next grant prepared, with its CAN frames, once its releases are out (the
        grant before it is over); on failure nothing more of the step is granted."""
        grant = self._queued.popleft()
        try:
            self.layer.release_outbox(grant.frames)
            self._release(grant.held)
            self.layer.send(icd.SIM_GRANT, icd.encode_grant(grant.k_until))
        except BaseException:
            self._abandon_step()
            raise
        self._granted = grant.k_until

    def _grant_queued(self) -> None:
        """Grant the next part of the step ahead as soon as the part before is over."""
        assert self._granted is not None
        try:
            self._wait(self._granted, defer=True)
        except BaseException:
            self._abandon_step()
            raise
        self._send_grant()

    def _abandon_step(self) -> None:
        """A grant of the step ahead failed or was not confirmed: nothing more of the step is
        granted, and nothing of it is waited for."""
        self._queued.clear()
        self._ahead = None

    def _complete(self, defer: bool = False) -> None:
        """Wait for the step granted ahead (granting the rest of it on the way); ``defer``: its
        frames are filed by the caller (:meth:`CanLayer.file_read`), after the next grant."""
        k, k_from = self._ahead, self.k
        assert k is not None
        while self._queued:
            self._grant_queued()
        self._ahead = None
        self._wait(k, defer)
        self.k = k
        for hook in self.after_hooks:
            hook(k_from, k)
        self._late = (k_from, k)

    def start(self) -> None:
        # the rig reports where it is with the CLOCK frame that closes a grant of nothing
        self.layer.send(icd.SIM_GRANT, icd.encode_grant(0))
        if not self.layer.wait_clock(0, min(self.wall_timeout_s, 3.0)):
            raise ClockStalled("no CLOCK frame from the simulated rig's hub")
        self.k = int(self.layer.k_now or 0)

    def _step_to(self, k: int) -> None:
        self.layer.send(icd.SIM_GRANT, icd.encode_grant(k))
        self._wait(k)

    def _wait(self, k: int, defer: bool = False) -> None:
        if not self.layer.wait_clock(k, self.wall_timeout_s, defer=defer):
            self.layer.file_read()  # what arrived before the stall is kept
            if self.layer.link_error is not None:
                raise ClockStalled(f"CAN link to the rig lost: {self.layer.link_error}")
            raise ClockStalled(f"hub did not confirm the grant up to sample {k} within "
                               f"{self.wall_timeout_s} s")


class RealClock(RigClock):
    """Rig time that passes by itself; the clock waits for the hub to report it."""

    simulated = False

    def __init__(self, layer: CanLayer, fs_hz: float, step_s: float = 0.1,
                 slack_s: float = 1.0) -> None:
        super().__init__(layer, fs_hz, step_s)
        self.slack_s = slack_s

    def start(self) -> None:
        if not self.layer.wait_clock(0, 2.0):
            raise ClockStalled("no CLOCK frame from the hub within 2 s")
        self.k = int(self.layer.k_now or 0)

    def advance(self, n_samples: int) -> int:
        # rig time passed by itself while nobody asked: count from where the rig is now
        self.k = max(self.k, int(self.layer.k_now or 0))
        return super().advance(n_samples)

    def _step_to(self, k: int) -> None:
        wait = (k - (self.layer.k_now or 0)) / self.fs_hz + self.slack_s
        if not self.layer.wait_clock(k, max(wait, self.slack_s)):
            if self.layer.link_error is not None:
                raise ClockStalled(f"CAN link to the rig lost: {self.layer.link_error}")
            raise ClockStalled(f"hub clock did not reach sample {k} in time")


class HeartbeatThread:
    """Real time only: ticks the health source from the wall clock while it is fed."""

    def __init__(self, health: HealthSource, period_s: float = 0.02) -> None:
        self.health = health
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="heartbeats")

    def start(self) -> HeartbeatThread:
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = time.monotonic()
        fs = self.health.fs_hz
        last = 0
        while not self._stop.wait(self.period_s):
            now = int((time.monotonic() - t0) * fs) + 1
            self.health.tick(last, now)
            last = now

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
