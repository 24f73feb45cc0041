"""What the pilot sees: where the lever is, where it should be, what to do and how far the run
has got — for the service's ``/pilot`` page and the lab's lidia ``rpctask`` display.

:class:`PilotDisplay` taps the encoder's frames as the CAN layer files them (not when a run
polls its blocks, so the display lags the rig by a CAN batch, not by a clock step) and makes
one *display sample* every ``1/rate_hz`` s of rig time: at sample index
``k_n = ⌊n·fs/rate⌋``, the lever's angle ``θ0 + θ_cd`` as the encoder measured it at that
sample. Each display sample goes out as one datagram to the UDP display (if any), updates the
page's latest view, and, while a run holds the display, is written into the run's recording
(``/pilot_display``: what the pilot was shown, at which sample).

A run tells the display its test, task and states (:meth:`PilotDisplay.begin_run`,
:meth:`PilotDisplay.on_event`, :meth:`PilotDisplay.end_run`); the cue it shows follows
:data:`PHASE_OF_STATE`. The display is not in the safety chain: a display that cannot be
reached (the UDP display's host answers with ICMP errors; no page open for
``page_timeout_s`` while a pilot test acquires, where the page counts) is said once per run
through ``notify`` and counted in rig seconds (what :meth:`PilotDisplay.end_run` returns);
the run goes on.
"""

from __future__ import annotations

import math
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any, Callable, Iterator

import numpy as np
from numpy.typing import NDArray

import icd
from analysis.lever import LeverParams
from analysis.pilot_model import PilotTask
from drivers.can_layer import DATA_IDS, CanLayer, DataFrames
from drivers.config import PilotDisplayConfig
from drivers.rpctask import UdpDisplay, rpctask_datagrams
from icd.calibration import Calibration
from protocols.definition import TestDefinition
from protocols.states import RunState

__all__ = ["LET_GO", "PHASE_OF_STATE", "PILOT_INSTRUCTIONS", "Cue", "PilotDisplay",
           "PilotPhase"]


class PilotPhase(StrEnum):
    """Where a run is, as the pilot is told."""

    STANDBY = "standby"  #: no run: the lever alone
    WAITING = "waiting"  #: set-up, tare, preconditions: nothing moves yet
    RAMPING = "ramping"  #: the excitation ramps up and the control converges
    ACQUIRING = "acquiring"  #: the records that make the FRF
    STOPPING = "stopping"  #: the excitation ramps down, the platform parks
    DONE = "done"
    ABORTED = "aborted"  #: aborted or failed: the run is over without its FRF


#: The pilot's phase for each run state.
PHASE_OF_STATE: dict[RunState, PilotPhase] = {
    RunState.IDLE: PilotPhase.WAITING,
    RunState.PREPARING: PilotPhase.WAITING,
    RunState.TARED: PilotPhase.WAITING,
    RunState.RAMPING: PilotPhase.RAMPING,
    RunState.CONVERGING: PilotPhase.RAMPING,
    RunState.ACQUIRING: PilotPhase.ACQUIRING,
    RunState.RAMPING_DOWN: PilotPhase.STOPPING,
    RunState.RAMP_DOWN_ERROR: PilotPhase.STOPPING,
    RunState.DONE: PilotPhase.DONE,
    RunState.ABORTED: PilotPhase.ABORTED,
    RunState.FAILED: PilotPhase.ABORTED,
}

#: The task's instruction in one line, as the pilot reads it on the display.
PILOT_INSTRUCTIONS: dict[PilotTask, str] = {
    PilotTask.POSITION: "Hold the lever at the mark",
    PilotTask.RELAX: "Relax your arm, keep holding",
    PilotTask.FORCE: "Let the lever move you",
}
#: What a test that asks the hand off says (CD, the grip's tare) — and every run's end.
LET_GO = "Let go of the grip"
_OVER = frozenset({PilotPhase.DONE, PilotPhase.ABORTED})
#: how long a run's end stays on the display before it shows the lever alone, s (wall)
_END_SHOWN_S = 30.0
#: a UDP display counts as lost this long (rig time) after its host last refused a datagram
_UDP_LOST_S = 1.0


@dataclass(frozen=True)
class Cue:
    """What the display tells the pilot besides the lever's position."""

    phase: PilotPhase = PilotPhase.STANDBY
    instruction: str = ""
    target_deg: float | None = None  #: θ0 (None: no run, the lever alone)
    band_deg: float | None = None  #: the task's tolerance about θ0 (None: no band)
    run_id: str | None = None
    test: str | None = None
    task: str | None = None
    pilot_test: bool = False  #: the pilot holds the grip for the measurement
    acquire_at_k: int | None = None  #: earliest sample acquisition can start (ramping)
    acquire_from_k: int | None = None  #: where acquisition started
    acquire_s: float | None = None  #: how long it lasts at most, rig s (every average)
    averages: int | None = None
    of: int | None = None
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"phase": str(self.phase), "instruction": self.instruction,
                "target_deg": self.target_deg, "band_deg": self.band_deg,
                "run_id": self.run_id, "test": self.test, "task": self.task,
                "averages": self.averages, "of": self.of, "detail": self.detail}

    def timing(self, k: int, fs_hz: float) -> dict[str, float | None]:
        """At sample ``k``: the rig seconds to the measurement (ramping), the share of it
        done and the rig seconds left (acquiring; a precision stop may end it sooner)."""
        countdown = progress = left = None
        if self.phase is PilotPhase.RAMPING and self.acquire_at_k is not None:
            countdown = max(0.0, (self.acquire_at_k - k) / fs_hz)
        elif self.phase is PilotPhase.ACQUIRING and self.acquire_s and \
                self.acquire_from_k is not None:
            done_s = max(0.0, (k - self.acquire_from_k) / fs_hz)
            progress, left = min(1.0, done_s / self.acquire_s), max(0.0, self.acquire_s - done_s)
        return {"countdown_s": countdown, "progress": progress, "rig_s_left": left}


class PilotDisplay:
    """The pilot's display of one rig connection (see the module docstring)."""

    def __init__(self, layer: CanLayer, calibration: Calibration, lever: LeverParams,
                 config: PilotDisplayConfig, fs_hz: int, *, page_required: bool = False,
                 notify: Callable[[str], None] | None = None, batch_s: float = 0.0) -> None:
        """``batch_s``: in virtual time, how much rig time of encoder frames to take before
        making their display samples (0: as they are filed, for a display watched live)."""
        self.layer = layer
        self.cal = calibration
        self.lever = lever
        self.config = config
        self.fs_hz = int(fs_hz)
        self.page_required = page_required
        self.notify = notify or (lambda message: None)
        self.udp = UdpDisplay(config.udp) if config.udp else None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._cue = Cue()
        self._cue_doc = self._cue.to_dict()
        self._marks: tuple[float, float, float] | None = None  # target, low, up on the travel
        self._enc_stream = DATA_IDS.index(icd.ENC_DATA)
        self._deg_per_count = math.degrees(calibration.angle_rad_per_count)
        self._n_next = 0  # the next display sample: k = ⌊n·fs/rate⌋
        self._last_k = -1  # the last one made
        self._batch_n = round(batch_s * fs_hz)
        self._frames: list[tuple[NDArray[np.int64], NDArray[np.int16]]] = []
        self._frames_lock = threading.Lock()  # taken before ``_lock``, never after
        self._view: dict[str, Any] | None = None
        self.version = 0
        # the run holding the display, and its samples not yet recorded: k and four columns
        self._recorder = None
        self._pending: tuple[list[int], list[float], list[float], list[float], list[float]] \
            = ([], [], [], [], [])
        self._lost_samples = 0
        self._said: set[str] = set()
        self._on_event: Callable[[dict], None] | None = None
        self._udp_lost_until_k = -1
        self._ended_wall: float | None = None
        # the page's clients
        self._clients = 0
        self._last_client_wall = time.monotonic()
        layer.add_data_tap(self._on_frames)

    def close(self) -> None:
        self.layer.remove_data_tap(self._on_frames)
        if self.udp is not None:
            self.udp.close()

    # -- the run's side (its thread) ---------------------------------------------------------

    def begin_run(self, run_id: str, definition: TestDefinition, task: PilotTask | None,
                  recorder=None, on_event: Callable[[dict], None] | None = None) -> None:
        """A run takes the display: its test and task, and the recording that keeps what the
        pilot is shown (``/pilot_display``)."""
        self._show_frames()  # what came before the run, with what was shown then
        pilot_test = definition.needs_task and task is not None
        band = self.config.band_deg if pilot_test and task is PilotTask.POSITION else None
        with self._lock:
            self._set_cue(Cue(
                PilotPhase.WAITING, self._instruction(definition, task, hands_off=True),
                target_deg=self.cal.theta0_deg, band_deg=band, run_id=run_id,
                test=definition.name, task=None if task is None else str(task),
                pilot_test=pilot_test))
            self._definition, self._task = definition, task
            self._frame_n = round(max(p.control.frame_s for p in definition.parts)
                                  * self.fs_hz)  # a control frame, samples
            self._recorder, self._pending = recorder, ([], [], [], [], [])
            self._lost_samples, self._said = 0, set()
            self._on_event = on_event
            self._ended_wall = None
            self._udp_lost_until_k = -1
            self._touch()

    def _instruction(self, d: TestDefinition, task: PilotTask | None, *,
                     hands_off: bool) -> str:
        if task is None or not d.needs_task or (hands_off and d.tares_grip):
            return LET_GO
        return PILOT_INSTRUCTIONS[task]

    def on_event(self, e: dict[str, Any]) -> None:
        """A run event (state, control, progress): the cue follows it (a new state from the
        samples after the ones already filed)."""
        kind = e.get("type")
        if kind == "state":
            self._show_frames()
        with self._lock:
            cue = self._cue
            if cue.run_id is None:
                return
            if kind == "state":
                state = RunState(e["state"])
                phase = PHASE_OF_STATE[state]
                changes: dict[str, Any] = {"phase": phase, "detail": str(e.get("detail", ""))}
                if state is RunState.TARED or phase in (PilotPhase.RAMPING,):
                    changes["instruction"] = self._instruction(self._definition, self._task,
                                                               hands_off=False)
                if state is RunState.ACQUIRING:
                    changes["acquire_from_k"] = int(e.get("k", self._last_k))
                if state is RunState.RAMPING:  # the ramp's frames, then one to converge
                    frames = self._definition.excitation.ramp_frames + 1
                    changes["acquire_at_k"] = int(e.get("k", self._last_k)) \
                        + frames * self._frame_n
                if phase in _OVER:
                    changes["instruction"] = LET_GO
                    self._ended_wall = time.monotonic()
                self._set_cue(replace(cue, **changes))
            elif kind == "control" and cue.phase is PilotPhase.RAMPING \
                    and not e.get("converged", False):
                at = max(cue.acquire_at_k or 0, self._last_k + self._frame_n)
                self._set_cue(replace(cue, acquire_at_k=at))
            elif kind == "progress":
                n, of, left = e.get("averages"), e.get("of"), e.get("rig_s_left")
                total = cue.acquire_s
                if total is None and None not in (n, of, left) and of > n:
                    total = left * of / (of - n)  # every average's rig time
                self._set_cue(replace(cue, averages=n, of=of, acquire_s=total))
            else:
                return
            self._touch()

    def record_pending(self, k_from: int = 0, k_to: int = 0) -> None:
        """Write the display samples made since the last call into the run's recording, as
        one message (a clock hook: on the run's thread, which owns the recorder)."""
        with self._lock:
            pending, self._pending = self._pending, ([], [], [], [], [])
            recorder = self._recorder
        ks, coll, target, low, up = pending
        if recorder is None or not ks:
            return
        recorder.write("/pilot_display", ks[0], {
            "k": ks, "collective": coll, "target": target, "low": low, "up": up})

    def end_run(self) -> float:
        """The run lets the display go: its last samples recorded; the rig seconds it spent
        with the pilot's display lost."""
        self._show_frames()
        self.record_pending()
        with self._lock:
            self._recorder, self._on_event = None, None
            return self._lost_samples / self.config.rate_hz

    # -- the page's side ---------------------------------------------------------------------

    @contextmanager
    def page_client(self) -> Iterator[None]:
        """A page showing this display, for as long as the block lasts."""
        with self._lock:
            self._clients += 1
        try:
            yield
        finally:
            with self._lock:
                self._clients -= 1
                self._last_client_wall = time.monotonic()

    def view(self) -> tuple[int, dict[str, Any] | None]:
        """The latest display sample and cue, as the page's event, with its version."""
        with self._lock:
            return self.version, self._view

    def wait_newer(self, version: int, timeout_s: float) -> tuple[int, dict[str, Any] | None]:
        """The latest view once it is newer than ``version`` (or after ``timeout_s``)."""
        with self._changed:
            self._changed.wait_for(lambda: self.version != version, timeout_s)
            return self.version, self._view

    def _set_cue(self, cue: Cue) -> None:
        """Show ``cue`` from now on (the lock held)."""
        self._cue, self._cue_doc = cue, cue.to_dict()
        if cue.target_deg is None:
            self._marks = None
        else:
            lo, hi = self.lever.travel_range_deg
            band = cue.band_deg
            edges = (lo, hi) if band is None else (cue.target_deg - band, cue.target_deg + band)
            self._marks = tuple(float(self.lever.travel_fraction(a))
                                for a in (cue.target_deg, *edges))

    def _touch(self) -> None:
        """A new view (the lock held): the latest sample with the latest cue."""
        if self._view is not None:
            self._view = {**self._view, **self._cue_doc,
                          **self._cue.timing(self._view["k"], self.fs_hz)}
        self.version += 1
        self._changed.notify_all()

    # -- the display samples (the filing thread) ---------------------------------------------

    def _on_frames(self, frames: DataFrames) -> None:
        """Take the batch's encoder frames: at once in real time; in virtual time, kept until
        they span ``batch_s`` of rig time (or a cue changes, or the run ends), so that the
        work per display sample, the datagrams' system calls among it, is shared."""
        at = np.flatnonzero(frames.stream == self._enc_stream)
        if not at.size:
            return
        with self._frames_lock:
            self._frames.append((frames.k[at], frames.v[at]))
            if int(frames.k[at[-1]]) - int(self._frames[0][0][0]) >= self._batch_n:
                self._show_taken()

    def _show_frames(self) -> None:
        """The display samples the encoder frames taken so far hold (the run's thread: before
        a new state, and at its end)."""
        with self._frames_lock:
            self._show_taken()

    def _show_taken(self) -> None:
        """The display samples of the encoder frames taken (``_frames_lock`` held: the filing
        thread takes frames while the run's shows them)."""
        chunks, self._frames = self._frames, []
        if not chunks:
            return
        k = np.concatenate([c[0] for c in chunks]) if len(chunks) > 1 else chunks[0][0]
        v = np.concatenate([c[1] for c in chunks]) if len(chunks) > 1 else chunks[0][1]
        if k.size > 1 and (k[1:] < k[:-1]).any():
            order = np.argsort(k, kind="stable")
            k, v = k[order], v[order]
        fs, rate = self.fs_hz, self.config.rate_hz
        k_hi = int(k[-1]) + 2  # an encoder frame carries three samples
        n_lo = max(self._n_next, -((-int(k[0]) * rate) // fs))  # ⌈k0·rate/fs⌉
        n_hi = ((k_hi + 1) * rate - 1) // fs  # the last n with ⌊n·fs/rate⌋ ≤ k_hi
        if n_hi < n_lo:
            return
        self._n_next = n_hi + 1
        ticks = np.arange(n_lo, n_hi + 1, dtype=np.int64) * fs // rate
        frame = np.searchsorted(k, ticks, side="right") - 1
        offset = ticks - k[frame]
        held = offset <= 2  # a tick in a frame that did not arrive is not shown
        if not held.all():
            ticks, frame, offset = ticks[held], frame[held], offset[held]
        if ticks.size:
            self._emit(ticks, v[frame, offset] * self._deg_per_count)

    def _emit(self, ks: NDArray[np.int64], angles_deg: NDArray[np.float64]) -> None:
        coll = self.lever.travel_fraction(angles_deg)
        with self._lock:
            self._expire_end()
            marks = self._marks
            if marks is None:  # the lever alone: no target, no band
                target, low, up = coll, 0.0, 1.0
            else:
                target, low, up = marks
            if self._recorder is not None:
                n = ks.size
                for column, values in zip(self._pending, (
                        ks.tolist(), coll.tolist(), np.broadcast_to(target, n).tolist(),
                        [low] * n, [up] * n)):
                    column.extend(values)
            k_last = self._last_k = int(ks[-1])
            self._view = {"type": "pilot", "k": k_last, "t_rig_s": k_last / self.fs_hz,
                          "angle_deg": float(angles_deg[-1]),
                          "theta0_deg": self.cal.theta0_deg,
                          "scale_deg": self.config.scale_deg,
                          "travel_deg": list(self.lever.travel_range_deg), **self._cue_doc,
                          **self._cue.timing(k_last, self.fs_hz), "lost": False}
        sent_ok = True
        if self.udp is not None:
            sent_ok = self.udp.send(rpctask_datagrams(coll, target, low, up))
        self._account(ks, sent_ok)

    def _expire_end(self) -> None:
        """A run's end shown long enough: back to the lever alone (the lock held)."""
        if self._ended_wall is not None and self._recorder is None and \
                time.monotonic() - self._ended_wall > _END_SHOWN_S:
            self._set_cue(Cue())
            self._ended_wall = None

    def _account(self, ks: NDArray[np.int64], sent_ok: bool) -> None:
        """Count the run's samples shown on no display, and say each loss once."""
        said: list[str] = []
        with self._lock:
            if not sent_ok:
                self._udp_lost_until_k = int(ks[-1]) + round(_UDP_LOST_S * self.fs_hz)
            cue = self._cue
            in_run = self._recorder is not None
            lost = 0
            last_lost = False  # the newest sample, for the page
            if self.udp is not None:
                lost = int(np.count_nonzero(ks <= self._udp_lost_until_k))
                last_lost = int(ks[-1]) <= self._udp_lost_until_k
                if not sent_ok and in_run and "udp" not in self._said:
                    self._said.add("udp")
                    said.append(f"pilot display {self.udp.url}: its host refuses the datagrams "
                                "(ICMP unreachable); the run goes on")
            if self.page_required and cue.pilot_test and cue.phase is PilotPhase.ACQUIRING \
                    and self._clients == 0 and \
                    time.monotonic() - self._last_client_wall >= self.config.page_timeout_s:
                lost, last_lost = ks.size, True
                if in_run and "page" not in self._said:
                    self._said.add("page")
                    said.append(f"pilot page: no /pilot page open for "
                                f"{self.config.page_timeout_s:g} s while the pilot test "
                                "acquires; the run goes on")
            if in_run:
                self._lost_samples += lost
            if self._view is not None:
                self._view["lost"] = last_lost
            self._touch()
            on_event = self._on_event
        for message in said:
            self.notify(message)
            if on_event is not None:
                on_event({"type": "display", "display_lost": message})
